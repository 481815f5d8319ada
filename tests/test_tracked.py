"""Tracked-OI Kalman filter: closed forms, covariance invariants, NEES consistency."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from jet_mj.belief.tracked import (
    H_POSITION,
    Track,
    TrackedTarget,
    TrackFilterParams,
    TrackStatus,
    _cv_matrices,
    reflect_at_walls,
    rotation,
    rotation_derivative,
    world_measurement,
)

# ---------------------------------------------------------------------------
# Closed-form checks
# ---------------------------------------------------------------------------


def test_cv_matrices_by_hand():
    # dt = 0.5, q = 0.2: dt^3/3 = 1/24, dt^2/2 = 1/8, dt = 1/2, all times q.
    F, Q = _cv_matrices(0.2, 0.5)
    F_hand = np.array([[1, 0, 0.5, 0], [0, 1, 0, 0.5], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    a, b, c = 0.2 / 24.0, 0.2 / 8.0, 0.2 / 2.0
    Q_hand = np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]])
    np.testing.assert_allclose(F, F_hand, rtol=0, atol=1e-15)
    np.testing.assert_allclose(Q, Q_hand, rtol=1e-14, atol=0)


def test_one_predict_by_hand():
    mean = np.array([1.0, -2.0, 0.4, 0.2])
    cov = np.diag([0.1, 0.2, 0.05, 0.03])
    tt = TrackedTarget(mean, cov, TrackFilterParams(accel_noise_q=0.2))
    tt.predict(0.5)
    np.testing.assert_allclose(tt.mean, [1.2, -1.9, 0.4, 0.2], atol=1e-15)
    # Per axis: [[p + dt^2 v + q dt^3/3, dt v + q dt^2/2], [., v + q dt]].
    a, b, c = 0.2 / 24.0, 0.2 / 8.0, 0.2 / 2.0
    P_hand = np.array([
        [0.1 + 0.25 * 0.05 + a, 0, 0.5 * 0.05 + b, 0],
        [0, 0.2 + 0.25 * 0.03 + a, 0, 0.5 * 0.03 + b],
        [0.5 * 0.05 + b, 0, 0.05 + c, 0],
        [0, 0.5 * 0.03 + b, 0, 0.03 + c],
    ])
    np.testing.assert_allclose(tt.cov, P_hand, rtol=1e-13, atol=1e-16)


def test_one_update_by_hand():
    # x axis block [[p, c], [c, v]] = [[1, .5], [.5, 2]], r = 1:
    #   K = [p, c] / (p + r) = [.5, .25];  p' = p r/(p+r) = .5;  c' = c r/(p+r) = .25;
    #   v' = v - c^2/(p+r) = 1.875;  innovation 2 -> dx = 1, dvx = .5.
    # y axis block diag(4, 1), no cross term, r = 4: K = .5, p' = 2, v' = 1, innovation -2 -> -1.
    cov = np.array([[1.0, 0, 0.5, 0], [0, 4.0, 0, 0], [0.5, 0, 2.0, 0], [0, 0, 0, 1.0]])
    tt = TrackedTarget(np.zeros(4), cov)
    tt.update(np.array([2.0, -2.0]), np.diag([1.0, 4.0]))
    np.testing.assert_allclose(tt.mean, [1.0, -1.0, 0.5, 0.0], atol=1e-15)
    P_hand = np.array([[0.5, 0, 0.25, 0], [0, 2.0, 0, 0], [0.25, 0, 1.875, 0], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(tt.cov, P_hand, atol=1e-15)
    np.testing.assert_allclose(tt.kf.K, [[0.5, 0], [0, 0.5], [0.25, 0], [0, 0]], atol=1e-15)


def test_from_detection_and_accessors():
    R = np.array([[0.04, 0.01], [0.01, 0.09]])
    tt = TrackedTarget.from_detection([3.0, 4.0], R, TrackFilterParams(
        initial_velocity_std_m_s=0.3))
    np.testing.assert_array_equal(tt.mean, [3.0, 4.0, 0.0, 0.0])
    np.testing.assert_array_equal(tt.position_cov(), R)
    np.testing.assert_allclose(tt.cov[2:, 2:], 0.09 * np.eye(2))
    np.testing.assert_array_equal(tt.cov[:2, 2:], 0.0)
    # Reading returns copies: writing to them does not touch the filter.
    tt.mean[0] = 99.0
    tt.cov[0, 0] = 99.0
    assert tt.mean[0] == 3.0 and tt.cov[0, 0] == 0.04


def test_predicted_matches_predict_and_does_not_mutate():
    tt = TrackedTarget.from_detection([0.0, 0.0], 0.01 * np.eye(2))
    m0, P0 = tt.mean, tt.cov
    m2, P2 = tt.predicted(2.0)
    np.testing.assert_array_equal(tt.mean, m0)
    np.testing.assert_array_equal(tt.cov, P0)
    tt.predict(2.0)
    np.testing.assert_allclose(tt.mean, m2, atol=1e-15)
    np.testing.assert_allclose(tt.cov, P2, atol=1e-15)


def test_nonfinite_update_raises_and_leaves_state():
    tt = TrackedTarget.from_detection([0.0, 0.0], 0.01 * np.eye(2))
    m0, P0 = tt.mean, tt.cov
    for z, R in [([np.nan, 0.0], np.eye(2)), ([0.0, np.inf], np.eye(2)),
                 ([0.0, 0.0], np.full((2, 2), np.nan))]:
        with pytest.raises(ValueError):
            tt.update(z, R)
    np.testing.assert_array_equal(tt.mean, m0)
    np.testing.assert_array_equal(tt.cov, P0)


def test_track_delegates_to_filter():
    tt = TrackedTarget.from_detection([1.0, 2.0], 0.01 * np.eye(2))
    tr = Track(id=7, filter=tt, status=TrackStatus.CONFIRMED, last_seen_s=1.5, born_s=1.5)
    tr.predict(1.0)
    tr.update([1.0, 2.0], 0.01 * np.eye(2))
    np.testing.assert_array_equal(tr.mean, tt.mean)
    np.testing.assert_array_equal(tr.position_cov(), tt.position_cov())
    assert tr.confirmed and tr.scans == 1


def test_params_validation_names_field():
    with pytest.raises(ValueError, match="accel_noise_q"):
        TrackFilterParams(accel_noise_q=-1.0)
    with pytest.raises(ValueError, match="initial_velocity_std_m_s"):
        TrackFilterParams(initial_velocity_std_m_s=0.0)


def test_wall_box_validation_names_field():
    for box in [(1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, math.inf, 0.0, 1.0)]:
        with pytest.raises(ValueError, match="wall_box_m"):
            TrackFilterParams(wall_box_m=box)


def test_reflect_at_walls_by_hand():
    # 0.1 m past the east wall at x = 5.85, moving east: back to 5.75, moving west.
    mean = np.array([5.95, 1.0, 0.5, 0.2])
    a = np.arange(16.0).reshape(4, 4)
    cov = a @ a.T + np.eye(4)
    x, P = reflect_at_walls(mean, cov, (-5.85, 5.85, -5.85, 5.85))
    np.testing.assert_allclose(x, [5.75, 1.0, -0.5, 0.2], atol=1e-15)
    J = np.diag([-1.0, 1.0, -1.0, 1.0])
    np.testing.assert_array_equal(P, J @ cov @ J.T)
    assert P[0, 2] == cov[0, 2] and P[0, 1] == -cov[0, 1]  # same-axis terms keep their sign
    inside = np.array([0.0, 0.0, 0.5, 0.5])
    x, P = reflect_at_walls(inside, cov, (-5.85, 5.85, -5.85, 5.85))
    np.testing.assert_array_equal(x, inside)
    np.testing.assert_array_equal(P, cov)
    # Both walls of a corner at once, and a state too far out to fold is clipped.
    x, _ = reflect_at_walls(np.array([-6.0, -9.0, -0.3, -0.4]), cov, (-5.85, 5.85, -5.85, 5.85))
    np.testing.assert_allclose(x, [-5.7, -2.7, 0.3, 0.4], atol=1e-12)
    x, _ = reflect_at_walls(np.array([20.0, 0.0, 1.0, 0.0]), cov, (-1.0, 1.0, -1.0, 1.0))
    assert x[0] == -1.0 and x[2] == -1.0


def test_track_with_walls_bounces_and_matches_its_prediction():
    """A track heading east at 0.5 m/s from x = 5.6 is, after 1 s, back at 5.6 heading
    west (0.25 m to the wall at 5.85 and 0.25 m back); without the box it runs on to
    6.1. The filter's covariance stays symmetric positive definite."""
    box = (-5.85, 5.85, -5.85, 5.85)
    start = np.array([5.6, 0.0, 0.5, 0.0])
    cov = np.diag([0.01, 0.01, 0.01, 0.01])
    free = TrackedTarget(start, cov, TrackFilterParams(accel_noise_q=0.01))
    walled = TrackedTarget(start, cov, TrackFilterParams(accel_noise_q=0.01, wall_box_m=box))
    ahead = walled.predicted(0.8)
    for _ in range(10):
        free.predict(0.1)
        walled.predict(0.1)
    assert free.mean[0] == pytest.approx(6.1)
    np.testing.assert_allclose(walled.mean, [5.6, 0.0, -0.5, 0.0], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(walled.cov) > 0)
    np.testing.assert_array_equal(walled.cov, walled.cov.T)
    # predicted() folds the same way (0.15 m past the wall after 0.8 s).
    np.testing.assert_allclose(ahead[0], [5.7, 0.0, -0.5, 0.0], atol=1e-12)


def test_cv_is_the_truth_model():
    # The filter's F, Q are those of the model that drives the simulated OIs.
    from jet_mj.motion_model import ConstantVelocityModel

    model = ConstantVelocityModel(q=0.05, dt_s=0.1)
    F, Q = _cv_matrices(0.05, 0.1)
    np.testing.assert_array_equal(F, model.F)
    np.testing.assert_array_equal(Q, model.Q)


# ---------------------------------------------------------------------------
# World-frame measurement covariance
# ---------------------------------------------------------------------------


def test_rotation_derivative_is_derivative():
    th, h = 0.7, 1e-6
    fd = (rotation(th + h) - rotation(th - h)) / (2 * h)
    np.testing.assert_allclose(rotation_derivative(th), fd, atol=1e-9)


def test_world_measurement_by_hand():
    # theta = pi/2, z_rel = (1, 0): R z_rel = (0, 1), J = dR/dtheta z_rel = (-1, 0);
    # R diag(a, b) R' = diag(b, a), so R_world = diag(b + s_x + s_th, a + s_y).
    a, b, sx, sy, sth = 0.01, 0.04, 0.002, 0.003, 0.05
    z, Rw = world_measurement([1.0, 0.0], np.diag([a, b]), [2.0, 3.0, math.pi / 2],
                              np.diag([sx, sy, sth]))
    np.testing.assert_allclose(z, [2.0, 4.0], atol=1e-15)
    np.testing.assert_allclose(Rw, np.diag([b + sx + sth, a + sy]), atol=1e-15)
    # A 2x2 pose covariance means a perfectly known heading.
    _, Rw2 = world_measurement([1.0, 0.0], np.diag([a, b]), [2.0, 3.0, math.pi / 2],
                               np.diag([sx, sy]))
    np.testing.assert_allclose(Rw2, np.diag([b + sx, a + sy]), atol=1e-15)


def _mc_world_cov(z_rel, R_rel, pose, Sx, n, rng):
    """Sample the OI position given the measured z_rel: a = p + R(theta) (z_rel - v_rel)."""
    poses = rng.multivariate_normal(pose, Sx, size=n)
    v = rng.multivariate_normal(np.zeros(2), R_rel, size=n)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    w = z_rel[None, :] - v
    a = poses[:, :2] + np.stack([c * w[:, 0] - s * w[:, 1], s * w[:, 0] + c * w[:, 1]], 1)
    return a


def test_world_measurement_covariance_matches_monte_carlo():
    rng = np.random.default_rng(20240601)
    z_rel = np.array([1.2, -0.6])
    R_rel = np.array([[0.004, 0.001], [0.001, 0.009]])
    pose = np.array([0.5, -1.0, 0.8])
    s = np.array([0.05, 0.04, 0.05])  # m, m, rad
    corr = np.array([[1.0, 0.2, 0.4], [0.2, 1.0, -0.3], [0.4, -0.3, 1.0]])
    Sx = corr * np.outer(s, s)
    n = 400_000
    a = _mc_world_cov(z_rel, R_rel, pose, Sx, n, rng)
    z_w, R_w = world_measurement(z_rel, R_rel, pose, Sx)
    C = np.cov(a.T)
    # Sampling std of a covariance entry: sqrt((C_ii C_jj + C_ij^2) / n) (Gaussian data).
    # Linearisation error of the heading term is O(sigma_th^4 |z|^2) = 6e-6*1.8 = 1e-5 m^2.
    d = np.sqrt(np.diag(R_w))
    se = np.sqrt((np.outer(d, d) ** 2 + R_w**2) / n)
    lin = s[2] ** 4 * (z_rel @ z_rel)
    assert np.all(np.abs(C - R_w) <= 5 * se + 2 * lin), (C, R_w)
    # The mean is z_world up to E[R(theta)] = R(theta_bar) exp(-s^2/2): |bias| <= s^2/2 |z|.
    bias_bound = 0.5 * s[2] ** 2 * np.linalg.norm(z_rel)
    assert np.all(np.abs(a.mean(0) - z_w) <= 5 * d / math.sqrt(n) + bias_bound)
    # Power: leaving out the heading term J Sigma_th J' is detected by the same bounds.
    _, R_no_heading = world_measurement(z_rel, R_rel, pose, Sx[:2, :2])
    assert np.any(np.abs(C - R_no_heading) > 5 * se + 2 * lin)


# ---------------------------------------------------------------------------
# Invariants
# ---------------------------------------------------------------------------


def _spd_2x2(draw_eig, draw_angle):
    c, s = math.cos(draw_angle), math.sin(draw_angle)
    U = np.array([[c, -s], [s, c]])
    return U @ np.diag(draw_eig) @ U.T


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(
        st.tuples(
            st.floats(0.0, 5.0),                                     # dt, s
            st.booleans(),                                           # measure?
            st.tuples(st.floats(1e-8, 1e2), st.floats(1e-8, 1e2)),  # R eigenvalues, m^2
            st.floats(0.0, math.pi),                                 # R orientation
            st.tuples(st.floats(-50, 50), st.floats(-50, 50)),       # z, m
        ),
        min_size=1, max_size=40),
    q=st.floats(1e-6, 10.0),
)
def test_covariance_stays_symmetric_positive_definite(steps, q):
    tt = TrackedTarget.from_detection([0.0, 0.0], 0.01 * np.eye(2), TrackFilterParams(
        accel_noise_q=q))
    for dt, measure, eig, ang, z in steps:
        tt.predict(dt)
        if measure:
            tt.update(np.array(z), _spd_2x2(eig, ang))
        P = tt.cov
        assert np.array_equal(P, P.T)
        assert np.all(np.isfinite(P))
        assert np.linalg.eigvalsh(P).min() > 0.0


# ---------------------------------------------------------------------------
# NEES consistency over Monte Carlo runs
# ---------------------------------------------------------------------------

N_RUNS = 50
N_STEPS = 200
DT_S = 0.1
P_DETECT = 0.3  # per-step detection probability (intermittent measurements)
Q_TRUE = 0.05   # m^2/s^3, the scenario default
SV_TRUE = 0.3   # m/s, velocity prior std = truth's initial-velocity spread
R_REL = np.diag([0.05**2, 0.08**2])  # camera noise in the robot frame, m^2
SIGMA_X = np.array([[9e-4, 0.0, 2.7e-4], [0.0, 9e-4, 0.0], [2.7e-4, 0.0, 9e-4]])  # pose cov


def _nees_runs(filter_q: float, seed0: int = 7) -> np.ndarray:
    """NEES e' Sigma^-1 e at every step of N_RUNS independent runs: (N_RUNS, N_STEPS + 1).

    Truth: the CV model with the filter's (F, Q). Each step the OI is detected with
    probability P_DETECT by a robot at a random pose within 1.2 m; the robot's pose
    estimate errs by N(0, SIGMA_X); the camera noise is N(0, R_REL) in the robot frame.
    The world-frame measurement and its covariance come from world_measurement.
    """
    F, Q = _cv_matrices(Q_TRUE, DT_S)
    LQ, LR, LS = (np.linalg.cholesky(M) for M in (Q, R_REL, SIGMA_X))
    params = TrackFilterParams(accel_noise_q=filter_q, initial_velocity_std_m_s=SV_TRUE)
    out = np.empty((N_RUNS, N_STEPS + 1))
    for run, ss in enumerate(np.random.SeedSequence(seed0).spawn(N_RUNS)):
        rng = np.random.default_rng(ss)

        def measure(a, rng=rng):
            p_true = a[:2] + rng.uniform(-1.2, 1.2, 2)
            th_true = rng.uniform(-math.pi, math.pi)
            z_rel = rotation(th_true).T @ (a[:2] - p_true) + LR @ rng.normal(size=2)
            pose_hat = np.r_[p_true, th_true] + LS @ rng.normal(size=3)
            return world_measurement(z_rel, R_REL, pose_hat, SIGMA_X)

        a = np.r_[rng.uniform(-3, 3, 2), rng.normal(0.0, SV_TRUE, 2)]
        tt = TrackedTarget.from_detection(*measure(a), params)
        for k in range(N_STEPS + 1):
            if k > 0:
                a = F @ a + LQ @ rng.normal(size=4)
                tt.predict(DT_S)
                if rng.random() < P_DETECT:
                    tt.update(*measure(a))
            e = a - tt.mean
            out[run, k] = e @ np.linalg.solve(tt.cov, e)
    return out


NEES_LO, NEES_HI = chi2.ppf([0.025, 0.975], N_RUNS * 4) / N_RUNS  # [3.25, 4.82]
# Criterion (both must hold):
#  (a) the run-averaged NEES lies inside [NEES_LO, NEES_HI] at >= 85% of the 201 steps.
#      Nominal coverage is 95%. The per-step averages are correlated in time, so the
#      binomial sd (1.5%) understates the spread: over 20 independent replicate seeds
#      of this very test the fraction was 0.896-0.985 (mean 0.948), so 0.85 is well below
#      the spread, while a 10x wrong q gives 0.00-0.03.
#  (b) the grand mean (runs x steps) lies inside [NEES_LO, NEES_HI]. Averaging over
#      correlated steps only shrinks the variance of a single-step average, so this
#      interval is conservative (replicates: 3.85-4.10; this seed: 3.87, 95.5% inside).


def test_nees_consistent_over_50_runs():
    nees = _nees_runs(Q_TRUE)
    per_step = nees.mean(axis=0)
    inside = np.mean((per_step >= NEES_LO) & (per_step <= NEES_HI))
    grand = nees.mean()
    assert inside >= 0.85, f"only {inside:.3f} of steps inside [{NEES_LO:.2f}, {NEES_HI:.2f}]"
    assert NEES_LO <= grand <= NEES_HI, grand


@pytest.mark.parametrize("filter_q", [Q_TRUE / 10.0, Q_TRUE * 10.0])
def test_nees_criterion_detects_mismatched_q(filter_q):
    # The same criterion must reject a filter whose q is off by 10x either way.
    nees = _nees_runs(filter_q)
    per_step = nees.mean(axis=0)
    inside = np.mean((per_step >= NEES_LO) & (per_step <= NEES_HI))
    grand = nees.mean()
    assert inside < 0.85 or not (NEES_LO <= grand <= NEES_HI)


def test_h_position_is_position_block():
    np.testing.assert_array_equal(H_POSITION @ np.arange(4.0), [0.0, 1.0])
