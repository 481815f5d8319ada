"""Differential-drive pose EKF: model, Jacobians, NEES consistency, covariance growth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from jet_mj.belief.localization import (
    FixSchedule,
    LocalizationParams,
    RobotLocalizer,
    measure_position_fix,
    measure_wheel_speeds,
    unicycle_jacobians,
    unicycle_step,
    wrap_angle,
)

R_W, L_W = 0.05, 0.3

# ---------------------------------------------------------------------------
# Motion model
# ---------------------------------------------------------------------------


def test_straight_line_and_spin_in_place():
    # Equal wheels: v = r w, straight along theta.
    p = unicycle_step([1.0, 2.0, math.pi / 6], 10.0, 10.0, 0.5, R_W, L_W)
    np.testing.assert_allclose(p, [1.0 + 0.25 * math.cos(math.pi / 6),
                                   2.0 + 0.25 * math.sin(math.pi / 6), math.pi / 6], atol=1e-15)
    # Opposite wheels: v = 0, w = 2 r w / L.
    p = unicycle_step([1.0, 2.0, 0.0], -3.0, 3.0, 0.5, R_W, L_W)
    np.testing.assert_allclose(p, [1.0, 2.0, 2 * R_W * 3.0 / L_W * 0.5], atol=1e-15)


def test_arc_is_exact():
    # Constant (v, w) traces a circle of radius v/w; one full turn in n steps returns home
    # and the half turn lands 2 v/w across, whatever the number of steps.
    wl, wr = 8.0, 12.0
    v, w = R_W * (wr + wl) / 2, R_W * (wr - wl) / L_W
    period = 2 * math.pi / w
    for n in (1, 3, 50):
        p = np.array([0.0, 0.0, 0.0])
        for _ in range(n):
            p = unicycle_step(p, wl, wr, period / 2 / n, R_W, L_W)
        np.testing.assert_allclose(p[:2], [0.0, 2 * v / w], atol=1e-12)
        assert abs(wrap_angle(p[2] - math.pi)) < 1e-12


@pytest.mark.parametrize("wl, wr", [(10.0, 10.0), (10.0, 10.0 + 1e-7), (4.0, 14.0),
                                    (-6.0, 6.0), (20.0, -3.0)])
def test_jacobians_match_finite_differences(wl, wr):
    pose, dt, h = np.array([0.3, -0.4, 2.5]), 0.1, 1e-6
    F, G = unicycle_jacobians(pose, wl, wr, dt, R_W, L_W)

    def f(x, a, b):
        out = unicycle_step(x, a, b, dt, R_W, L_W)
        out[2] = pose[2] + wrap_angle(out[2] - pose[2])  # unwrap for differencing
        return out

    F_fd = np.column_stack([(f(pose + h * e, wl, wr) - f(pose - h * e, wl, wr)) / (2 * h)
                            for e in np.eye(3)])
    G_fd = np.column_stack([
        (f(pose, wl + h, wr) - f(pose, wl - h, wr)) / (2 * h),
        (f(pose, wl, wr + h) - f(pose, wl, wr - h)) / (2 * h),
    ])
    np.testing.assert_allclose(F, F_fd, atol=1e-8)
    np.testing.assert_allclose(G, G_fd, atol=1e-8)


def test_predict_closed_form_straight():
    # Straight motion along x from theta = 0: F = [[1, 0, 0], [0, 1, d], [0, 0, 1]] with
    # d = r w dt, and P = F P0 F' + sigma_w^2 G G' with G written out below.
    p = LocalizationParams(wheel_speed_noise_std_rad_s=0.1, slip_noise_xy_m2_s=0.0,
                           slip_noise_theta_rad2_s=0.0)
    loc = RobotLocalizer(p, [0.0, 0.0, 0.0], np.diag([0.01, 0.01, 0.04]))
    dt, w = 0.1, 10.0
    loc.predict(w, w, dt)
    d = R_W * w * dt
    s2 = 0.1**2
    # G: d(dx)/d(wl) = d(dx)/d(wr) = r dt/2; d(dy)/d(w_R) = -d(dy)/d(w_L) = v dt^2 r/(2 L);
    # d(dtheta)/d(w_R) = -d(dtheta)/d(w_L) = r dt / L.
    v = R_W * w
    G = np.array([[R_W * dt / 2, R_W * dt / 2],
                  [-v * dt**2 * R_W / (2 * L_W), v * dt**2 * R_W / (2 * L_W)],
                  [-R_W * dt / L_W, R_W * dt / L_W]])
    F = np.array([[1, 0, 0], [0, 1, d], [0, 0, 1]])
    P_hand = F @ np.diag([0.01, 0.01, 0.04]) @ F.T + s2 * G @ G.T
    np.testing.assert_allclose(loc.mean, [d, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(loc.cov, P_hand, atol=1e-15)


def test_fix_update_closed_form():
    p = LocalizationParams(fix_std_m=0.1)
    loc = RobotLocalizer(p, [0.0, 0.0, 0.0], np.diag([0.03, 0.01, 0.02]))
    loc.update_fix([0.4, -0.2])
    # Uncorrelated prior: per axis K = s/(s + r), posterior s r / (s + r); theta untouched.
    np.testing.assert_allclose(loc.mean, [0.4 * 0.03 / 0.04, -0.2 * 0.01 / 0.02, 0.0])
    np.testing.assert_allclose(loc.cov, np.diag([0.03 * 0.01 / 0.04, 0.005, 0.02]), atol=1e-16)


def test_params_validation_names_field():
    with pytest.raises(ValueError, match="wheel_radius_m"):
        LocalizationParams(wheel_radius_m=0.0)
    with pytest.raises(ValueError, match="fix_rate_hz"):
        LocalizationParams(fix_rate_hz=-1.0)


def test_fix_schedule_rate():
    dt = 0.02
    for rate, expected in ((5.0, 300), (1.0, 60), (10.0, 600), (0.0, 0)):
        sched = FixSchedule(rate)
        due = [k for k in range(1, 3001) if sched.due(k * dt)]
        assert len(due) == expected
        if expected:
            assert due[0] == round(1 / rate / dt)
            assert set(np.diff(due)) == {round(1 / rate / dt)}


def test_measurement_helpers_are_seeded():
    p = LocalizationParams()
    a = measure_wheel_speeds(1.0, 2.0, p, np.random.default_rng(5))
    b = measure_wheel_speeds(1.0, 2.0, p, np.random.default_rng(5))
    assert a == b and a != (1.0, 2.0)
    np.testing.assert_array_equal(measure_position_fix([1, 2], p, np.random.default_rng(5)),
                                  measure_position_fix([1, 2], p, np.random.default_rng(5)))


# ---------------------------------------------------------------------------
# Consistency
# ---------------------------------------------------------------------------

DT_S = 0.02        # odometry period (the controller rate)
DURATION_S = 60.0
N_RUNS = 20


def _simulate(seed: int, truth_p: LocalizationParams, filter_p: LocalizationParams | None = None,
              fixes: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """One 60 s run; returns NEES (n,) and Sigma_x (n, 3, 3) after each odometry step.

    Truth: exact-arc unicycle driven by smooth true wheel speeds (0.3-0.9 m/s, turning),
    plus white slip noise of the intensities the EKF assumes. The EKF sees the wheel
    speeds with N(0, sigma_w^2) noise and position fixes at fix_rate_hz with N(0, s^2 I).
    """
    filter_p = filter_p or truth_p
    rng = np.random.default_rng(seed)
    n = int(round(DURATION_S / DT_S))
    slip_sd = np.sqrt(np.array([truth_p.slip_noise_xy_m2_s] * 2
                               + [truth_p.slip_noise_theta_rad2_s]) * DT_S)
    slip = rng.normal(size=(n, 3)) * slip_sd
    wheel_noise = rng.normal(0.0, truth_p.wheel_speed_noise_std_rad_s, size=(n, 2))
    fix_noise = rng.normal(0.0, truth_p.fix_std_m, size=(n, 2))
    phase = rng.uniform(0, 2 * math.pi, 2)
    truth = np.array([0.0, 0.0, 0.3])
    est0 = truth + rng.normal(size=3) * np.sqrt(np.diag(truth_p.initial_cov))
    loc = RobotLocalizer(filter_p, est0)
    sched = FixSchedule(truth_p.fix_rate_hz if fixes else 0.0)
    nees, covs = np.empty(n), np.empty((n, 3, 3))
    for k in range(n):
        t = k * DT_S
        wl = 12.0 + 6.0 * math.sin(0.4 * t + phase[0])
        wr = 12.0 + 6.0 * math.sin(0.4 * t + phase[1])
        truth = unicycle_step(truth, wl, wr, DT_S, R_W, L_W) + slip[k]
        loc.predict(wl + wheel_noise[k, 0], wr + wheel_noise[k, 1], DT_S)
        if sched.due(t + DT_S):
            loc.update_fix(truth[:2] + fix_noise[k])
        e = truth - loc.mean
        e[2] = wrap_angle(e[2])
        nees[k] = e @ np.linalg.solve(loc.cov, e)
        covs[k] = loc.cov
    return nees, covs


# Criterion. For N_RUNS independent runs, sum of the runs' NEES at one instant ~ chi2(3 N_RUNS),
# so the run-average at one instant lies in chi2.ppf([.025, .975], 60)/20 = [2.02, 4.16] with
# probability 0.95. We assert (a) the grand mean (runs x 3000 steps, i.e. the average of the
# runs' time-averaged NEES) lies in that interval: time-averaging correlated steps only shrinks
# the variance, so the interval is conservative; and (b) the run-average is inside it at >= 85%
# of the steps (nominal 95%; steps are correlated over ~2 s, so the fraction varies more than a
# binomial would: measured 0.92-0.99 over 6 independent replicate seed sets, grand means
# 2.88-3.09; this seed set: 2.99 and 0.969).
NEES_LO, NEES_HI = chi2.ppf([0.025, 0.975], 3 * N_RUNS) / N_RUNS


@pytest.mark.slow
def test_nees_time_averaged_consistent():
    p = LocalizationParams()
    nees = np.array([_simulate(1000 + s, p)[0] for s in range(N_RUNS)])
    per_step = nees.mean(axis=0)
    inside = np.mean((per_step >= NEES_LO) & (per_step <= NEES_HI))
    grand = nees.mean()
    assert NEES_LO <= grand <= NEES_HI, grand
    assert inside >= 0.85, inside


def test_nees_criterion_detects_overconfident_filter():
    # An EKF that assumes half the wheel noise and a quarter of the slip (Q ~4x too small)
    # must fail criterion (a) even with 5 runs (interval chi2.ppf(., 15)/5 = [1.25, 5.49];
    # measured grand mean ~7).
    truth_p = LocalizationParams()
    filter_p = LocalizationParams(wheel_speed_noise_std_rad_s=0.1, slip_noise_xy_m2_s=2.5e-5,
                                  slip_noise_theta_rad2_s=2.5e-5)
    nees = np.array([_simulate(2000 + s, truth_p, filter_p)[0] for s in range(5)])
    hi = chi2.ppf(0.975, 15) / 5
    assert nees.mean() > hi


def test_covariance_grows_without_fixes_and_stays_bounded_with_them():
    p = LocalizationParams()
    _, c_free = _simulate(7, p, fixes=False)
    _, c_fix = _simulate(7, p, fixes=True)
    # Without fixes: det Sigma never decreases (det F = 1 and Q >= 0), heading variance
    # rises by exactly Q_thth each step, and the position covariance ends >50x its start.
    dets = np.linalg.det(c_free)
    assert np.all(np.diff(dets) >= -1e-15 * dets[:-1])
    assert np.all(np.diff(c_free[:, 2, 2]) > 0)
    pos_norm_free = np.linalg.norm(c_free[:, :2, :2], ord=2, axis=(1, 2))
    assert pos_norm_free[-1] > 50 * p.initial_std_xy_m**2
    # With fixes at 5 Hz: after the first 10 s the position covariance stays below one
    # fix's variance (fusion only reduces it; 0.2 s of odometry adds ~1e-4 m^2), and the
    # heading variance stays below its initial value.
    pos_norm_fix = np.linalg.norm(c_fix[:, :2, :2], ord=2, axis=(1, 2))
    late = slice(int(10.0 / DT_S), None)
    assert pos_norm_fix[late].max() < p.fix_std_m**2
    assert c_fix[late, 2, 2].max() < p.initial_std_theta_rad**2
    assert pos_norm_free[-1] > 100 * pos_norm_fix[-1]


def test_nonfinite_inputs_raise():
    loc = RobotLocalizer(LocalizationParams(), [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        loc.predict(np.nan, 1.0, 0.1)
    with pytest.raises(ValueError):
        loc.update_fix([np.inf, 0.0])
