"""Pure tests of controllers/: wheel mixing, references, the Kanayama tracker (no MuJoCo)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import (
    DiffDriveLimits,
    KanayamaGains,
    KanayamaTracker,
    Reference,
    circle_reference,
    figure_eight_reference,
    saturate_wheels,
    tracking_error,
    unicycle_step,
    unicycle_to_wheels,
    wheels_to_unicycle,
    wrap_angle,
)

# The default robot of jet_mj.scenario.RobotsConfig: r = 0.05 m, L = 0.3 m, 1.0 m/s.
LIMITS = DiffDriveLimits(wheel_radius_m=0.05, track_width_m=0.3, max_wheel_speed_rad_s=20.0)


# ---------------------------------------------------------------------------
# Wheel mixing
# ---------------------------------------------------------------------------


def test_limits_derived_figures_and_scenario_config():
    from jet_mj.scenario import RobotsConfig

    limits = DiffDriveLimits.from_robots_config(RobotsConfig())
    assert limits == LIMITS
    assert limits.max_speed_m_s == pytest.approx(1.0)
    assert limits.max_turn_rate_rad_s == pytest.approx(RobotsConfig().max_turn_rate_rad_s)


@pytest.mark.parametrize("field", ["wheel_radius_m", "track_width_m", "max_wheel_speed_rad_s"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan])
def test_limits_reject_bad_values(field, bad):
    kwargs = dict(wheel_radius_m=0.05, track_width_m=0.3, max_wheel_speed_rad_s=20.0)
    kwargs[field] = bad
    with pytest.raises(ValueError, match=field):
        DiffDriveLimits(**kwargs)


def test_mixing_known_values_and_round_trip():
    # v = 0.5 m/s, omega = 1 rad/s: wheels (0.5 -+ 0.15) / 0.05 = 7 and 13 rad/s.
    w = unicycle_to_wheels(0.5, 1.0, LIMITS)
    np.testing.assert_allclose(w, [7.0, 13.0])
    np.testing.assert_allclose(wheels_to_unicycle(w, LIMITS), [0.5, 1.0])
    # Straight ahead at top speed is exactly at the limit and is not scaled.
    np.testing.assert_array_equal(unicycle_to_wheels(1.0, 0.0, LIMITS), [20.0, 20.0])


def test_mixing_saturation_example_from_the_circle_test():
    # 1 m/s on R = 1 m needs the outer wheel at 1.15 m/s: both wheels scale by 1/1.15.
    w = unicycle_to_wheels(1.0, 1.0, LIMITS)
    np.testing.assert_allclose(w, [0.85 / 1.15 * 20.0, 20.0])
    v, omega = wheels_to_unicycle(w, LIMITS)
    assert omega / v == pytest.approx(1.0)  # same circle, driven at 0.87 m/s
    assert v == pytest.approx(1.0 / 1.15)


def test_mixing_vectorised_shapes_and_errors():
    v = np.linspace(-2, 2, 6).reshape(2, 3)
    assert unicycle_to_wheels(v, 0.5, LIMITS).shape == (2, 3, 2)
    assert wheels_to_unicycle(np.zeros((4, 2)), LIMITS).shape == (4, 2)
    with pytest.raises(ValueError, match="left, right"):
        wheels_to_unicycle(np.zeros(3), LIMITS)
    with pytest.raises(ValueError, match="left, right"):
        saturate_wheels(np.zeros((2, 3)), 1.0)


finite = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(v=finite, omega=finite, limit=st.floats(min_value=0.5, max_value=100.0))
def test_saturation_keeps_curvature_and_respects_limits(v, omega, limit):
    limits = DiffDriveLimits(wheel_radius_m=0.05, track_width_m=0.3,
                             max_wheel_speed_rad_s=limit)
    raw = unicycle_to_wheels(v, omega, limits, saturate=False)
    sat = unicycle_to_wheels(v, omega, limits)
    # Limit respected (relative 1e-12 for the division in the scale factor).
    assert np.max(np.abs(sat)) <= limit * (1 + 1e-12)
    v_s, omega_s = wheels_to_unicycle(sat, limits)
    # Same direction of (v, omega) (curvature and sense of travel kept): the 2-D cross
    # product vanishes and the dot product is non-negative.
    scale = max(abs(v), abs(omega), 1e-12)
    assert abs(v * omega_s - omega * v_s) <= 1e-9 * scale * max(abs(v_s), abs(omega_s), 1.0)
    assert v * v_s + omega * omega_s >= -1e-12
    if np.max(np.abs(raw)) <= limit:
        np.testing.assert_array_equal(sat, raw)  # inside the limit: untouched
    else:
        # The common factor is the largest that fits: one wheel sits on the limit.
        assert np.max(np.abs(sat)) == pytest.approx(limit, rel=1e-12)


def test_unicycle_step_straight_arc_and_full_circle():
    p = unicycle_step(np.array([1.0, 2.0, 0.0]), 0.5, 0.0, 2.0)
    np.testing.assert_allclose(p, [2.0, 2.0, 0.0])
    # Quarter circle of radius 1 about (0, 1) from the origin heading +x.
    p = unicycle_step(np.zeros(3), 1.0, 1.0, math.pi / 2)
    np.testing.assert_allclose(p, [1.0, 1.0, math.pi / 2], atol=1e-12)
    # A full lap in 100 exact steps closes on itself (no discretisation drift).
    p = np.zeros(3)
    for _ in range(100):
        p = unicycle_step(p, 1.0, 1.0, 2 * math.pi / 100)
    np.testing.assert_allclose(p, [0.0, 0.0, 0.0], atol=1e-12)


# ---------------------------------------------------------------------------
# Reference
# ---------------------------------------------------------------------------


def _ref(times, states):
    return Reference(times_s=np.asarray(times, float), states=np.asarray(states, float))


def test_reference_linear_interpolation_and_hold():
    ref = _ref([0.0, 1.0, 3.0], [[0, 0, 0, 1, 0], [1, 0, 0, 1, 0.5], [1, 2, 1, 2, 1]])
    np.testing.assert_allclose(ref.sample(0.5), [0.5, 0, 0, 1, 0.25])
    np.testing.assert_allclose(ref.sample(2.0), [1, 1, 0.5, 1.5, 0.75])
    np.testing.assert_allclose(ref.sample(-1.0), [0, 0, 0, 1, 0])  # before: first state
    np.testing.assert_allclose(ref.sample(3.0), [1, 2, 1, 2, 1])  # at the end: as sampled
    np.testing.assert_allclose(ref.sample(10.0), [1, 2, 1, 0, 0])  # past: stop and hold
    assert ref.sample(0.2).shape == (5,)
    assert ref.sample(np.zeros((2, 3))).shape == (2, 3, 5)
    assert (ref.t_start_s, ref.t_end_s, ref.duration_s) == (0.0, 3.0, 3.0)


def test_reference_angle_unwrapping_takes_the_short_way():
    # 3.1 rad -> -3.1 rad is a 0.083 rad turn through pi, not 6.2 rad back through 0.
    ref = _ref([0.0, 1.0], [[0, 0, 3.1, 1, 0], [1, 0, -3.1, 1, 0]])
    mid = ref.sample(0.5)[2]
    assert abs(wrap_angle(mid - math.pi)) < 1e-12
    quarter = ref.sample(0.25)[2]
    assert quarter == pytest.approx(3.1 + 0.25 * (2 * math.pi - 6.2))
    # Every sampled angle is wrapped to [-pi, pi).
    th = ref.sample(np.linspace(0, 1, 101))[:, 2]
    assert np.all((th >= -math.pi) & (th < math.pi))
    # Several turns in a row (a spinning reference) interpolate monotonically.
    t = np.arange(50) * 0.1
    spin = _ref(t, np.column_stack([0 * t, 0 * t, wrap_angle(2.0 * t), 0 * t, 0 * t + 2]))
    fine = np.linspace(0, 4.9, 491)
    np.testing.assert_allclose(np.unwrap(spin.sample(fine)[:, 2]), 2.0 * fine, atol=1e-12)


def test_reference_is_read_only_copy():
    states = np.zeros((2, 5))
    ref = _ref([0, 1], states)
    states[0, 0] = 9.0
    assert ref.states[0, 0] == 0.0
    with pytest.raises(ValueError):
        ref.states[0, 0] = 1.0


@pytest.mark.parametrize(("times", "states", "match"), [
    ([0.0, 0.0], np.zeros((2, 5)), r"times_s\[1\].*strictly increasing"),
    ([0.0, 1.0], np.zeros((2, 4)), r"states has shape \(2, 4\)"),
    ([0.0, 1.0], np.zeros((3, 5)), r"states has shape \(3, 5\)"),
    ([], np.zeros((0, 5)), r"times_s has shape"),
    ([[0.0, 1.0]], np.zeros((2, 5)), r"times_s has shape"),
    ([0.0, math.nan], np.zeros((2, 5)), r"non-finite"),
    ([0.0, 1.0], [[0, 0, 0, 0, 0], [0, math.inf, 0, 0, 0]], r"states\[1, 1\]"),
])
def test_reference_validation(times, states, match):
    with pytest.raises(ValueError, match=match):
        _ref(times, states)


def test_reference_sample_rejects_nan_time():
    with pytest.raises(ValueError, match="finite"):
        _ref([0, 1], np.zeros((2, 5))).sample(math.nan)


def _check_consistent(ref, speed, tol_pos, tol_omega):
    """Finite differences of the positions agree with the stated heading, speed and yaw."""
    t, s = ref.times_s, ref.states
    vel = np.gradient(s[:, :2], t, axis=0)[1:-1]
    np.testing.assert_allclose(np.hypot(vel[:, 0], vel[:, 1]), speed, rtol=tol_pos)
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    assert np.max(np.abs(wrap_angle(heading - s[1:-1, 2]))) < tol_pos
    np.testing.assert_allclose(np.gradient(np.unwrap(s[:, 2]), t)[1:-1], s[1:-1, 4],
                               atol=tol_omega)
    np.testing.assert_allclose(s[:, 3], speed)


def test_circle_reference_geometry():
    ref = circle_reference(radius_m=1.0, speed_m_s=1.0, duration_s=7.0, center_m=(1.0, -2.0))
    np.testing.assert_allclose(np.hypot(ref.states[:, 0] - 1.0, ref.states[:, 1] + 2.0), 1.0)
    np.testing.assert_allclose(ref.states[:, 4], 1.0)
    # Central differences on 0.01 s samples: relative errors ~ (v dt / R)^2 / 6 ~ 2e-5.
    _check_consistent(ref, 1.0, 1e-4, 1e-6)
    cw = circle_reference(radius_m=2.0, speed_m_s=0.5, duration_s=3.0, counter_clockwise=False)
    np.testing.assert_allclose(cw.states[:, 4], -0.25)
    _check_consistent(cw, 0.5, 1e-4, 1e-6)


def test_figure_eight_reference_geometry():
    ref = figure_eight_reference(speed_m_s=1.0, duration_s=16.0)
    lap_s = 15.243  # lap length 15.243 m at 1 m/s (trapezoid on 200k points)
    x, y = ref.states[:, 0], ref.states[:, 1]
    assert np.max(np.abs(x)) == pytest.approx(2.5, abs=1e-4)
    assert np.max(np.abs(y)) == pytest.approx(1.25, abs=1e-4)
    # Tightest turn radius 0.52 m (kappa max 1.916 1/m); sampled on 0.01 s, so 1e-3 slack.
    assert np.max(np.abs(ref.states[:, 4])) == pytest.approx(1.916, abs=1e-3)
    # Closes after one lap; speed constant to the arc-length table's accuracy; the yaw rate
    # is analytic, the finite difference of heading has O((v dt)^2 kappa'') error ~ 1e-3.
    np.testing.assert_allclose(ref.sample(lap_s)[:2], [0, 0], atol=2e-3)
    _check_consistent(ref, 1.0, 1e-3, 5e-3)


def test_from_positions_recovers_circle():
    circle = circle_reference(radius_m=1.0, speed_m_s=1.0, duration_s=3.0)
    ref = Reference.from_positions(times_s=circle.times_s, xy_m=circle.states[:, :2])
    # Second-order differences inside (1e-4 tolerance), first order at the two ends.
    np.testing.assert_allclose(ref.states[2:-2], circle.states[2:-2], atol=1e-4)


def test_from_positions_holds_heading_when_at_rest():
    t = np.arange(5.0)
    xy = np.array([[0, 0], [1, 1], [2, 2], [2, 2], [2, 2]], float)
    ref = Reference.from_positions(times_s=t, xy_m=xy)
    np.testing.assert_allclose(ref.states[:, 2], math.pi / 4)
    assert ref.states[-1, 3] == 0.0


# ---------------------------------------------------------------------------
# Kanayama tracker on the ideal kinematic unicycle
# ---------------------------------------------------------------------------


def test_tracking_error_signs():
    pose = np.array([0.0, 0.0, math.pi / 2])  # facing +y
    e = tracking_error(pose, np.array([0.0, 1.0, math.pi / 2, 0, 0]))
    np.testing.assert_allclose(e, [1.0, 0.0, 0.0], atol=1e-15)  # ahead: e_x > 0
    e = tracking_error(pose, np.array([-1.0, 0.0, math.pi, 0, 0]))
    np.testing.assert_allclose(e, [0.0, 1.0, math.pi / 2], atol=1e-15)  # left: e_y > 0


def test_gains_validation_and_damping():
    assert KanayamaGains().damping_ratio == pytest.approx(1.0)  # critically damped default
    with pytest.raises(ValueError, match="k_y_per_m2"):
        KanayamaGains(k_y_per_m2=0.0)
    with pytest.raises(ValueError, match="k_x_per_s"):
        KanayamaGains(k_x_per_s=math.nan)


def test_command_is_feedforward_at_zero_error_and_vectorised():
    tracker = KanayamaTracker()
    ref = figure_eight_reference(speed_m_s=1.0, duration_s=16.0)
    states = ref.sample(np.linspace(0, 15, 7))
    np.testing.assert_allclose(tracker.command(states[:, :3], states), states[:, 3:],
                               atol=1e-12)
    rng = np.random.default_rng(0)
    poses = states[:, :3] + rng.normal(scale=0.3, size=(7, 3))
    batch = tracker.command(poses, states)
    assert batch.shape == (7, 2)
    for k in range(7):
        np.testing.assert_allclose(tracker.command(poses[k], states[k]), batch[k])
    wheels = tracker.wheel_command(poses, states, LIMITS)
    assert wheels.shape == (7, 2) and np.max(np.abs(wheels)) <= 20.0 + 1e-12
    with pytest.raises(ValueError, match="reference_state"):
        tracker.command(poses, states[:, :3])


def _simulate(ref, pose0, *, limits=None, duration_s, control_dt_s=0.02, substeps=10,
              tracker=None):
    """Closed loop on the ideal unicycle: zero-order-hold command, exact arc integration."""
    limits = limits or DiffDriveLimits(wheel_radius_m=0.05, track_width_m=0.3,
                                       max_wheel_speed_rad_s=1000.0)
    tracker = tracker or KanayamaTracker()
    pose = np.asarray(pose0, float)
    times, errors = [], []
    for k in range(int(round(duration_s / control_dt_s))):
        t = k * control_dt_s
        r = ref.sample(t)
        times.append(t)
        errors.append(tracking_error(pose, r))
        v, omega = wheels_to_unicycle(tracker.wheel_command(pose, r, limits), limits)
        for _ in range(substeps):
            pose = unicycle_step(pose, v, omega, control_dt_s / substeps)
    return np.array(times), np.array(errors)


def test_zero_error_stays_zero_on_the_circle():
    ref = circle_reference(radius_m=1.0, speed_m_s=1.0, duration_s=12.0)
    _, e = _simulate(ref, ref.states[0, :3], duration_s=10.0)
    # The commanded arc is exactly the reference arc: only rounding remains.
    assert np.max(np.abs(e)) < 1e-9


def test_zero_error_stays_small_on_the_figure_eight():
    ref = figure_eight_reference(speed_m_s=1.0, duration_s=16.0)
    _, e = _simulate(ref, ref.states[0, :3], duration_s=15.0)
    # The curvature varies within a 20 ms hold, so the held arc leaves ~kappa' v^3 dt^2 / 2
    # (~1e-4 m) per period, which feedback removes; measured 0.56 mm, 2 mm leaves margin.
    assert np.max(np.hypot(e[:, 0], e[:, 1])) < 2e-3


@pytest.mark.parametrize("which", ["line", "circle"])
def test_converges_exponentially_from_an_offset(which):
    if which == "line":
        t = np.array([0.0, 20.0])
        ref = _ref(t, [[0, 0, 0, 1, 0], [20, 0, 0, 1, 0]])
    else:
        ref = circle_reference(radius_m=1.0, speed_m_s=1.0, duration_s=12.0)
    pose0 = ref.states[0, :3] + np.array([-0.2, 0.3, 0.4])  # behind, to the side, askew
    times, e = _simulate(ref, pose0, duration_s=6.0)
    norm = np.linalg.norm(e, axis=1)
    # Kanayama's Lyapunov function V = (e_x^2 + e_y^2)/2 + (1 - cos e_theta)/K_y never rises
    # (up to the 20 ms sample-and-hold, which only perturbs it at the 1e-4 level).
    V = 0.5 * (e[:, 0] ** 2 + e[:, 1] ** 2) + (1 - np.cos(e[:, 2])) / KanayamaGains().k_y_per_m2
    assert np.all(np.diff(V) <= 1e-4 * V[0])
    # Exponential decay: the linearised rates are K_x = 5/s and a critically damped pair at
    # 5 rad/s; (1 + 5t) e^{-5t} decays at 5 - 5/(1 + 5t) >= 3.3/s from t = 1 s on. Require a
    # fitted rate of at least 3/s between 1 s and 3 s (measured 3.8 to 4.1/s), and a 1e-4
    # reduction by 3 s (theory 5e-6, measured 2e-5 on the line: nonlinear start).
    window = (times >= 1.0) & (times <= 3.0)
    rate = -np.polyfit(times[window], np.log(norm[window]), 1)[0]
    assert rate >= 3.0
    assert norm[times >= 3.0].max() < 1e-4 * norm[0]


def test_controllers_import_neither_mujoco_nor_jet_mj():
    # controllers/ sits at the bottom of the import graph (docs/design.md).
    import subprocess
    import sys

    code = ("import sys, controllers; bad = [m for m in ('mujoco', 'dm_control', 'jet_mj') "
            "if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
