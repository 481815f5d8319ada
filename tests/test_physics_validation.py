"""MuJoCo tests of the differential-drive physics and the tracker: ``jet_mj.physics_validation``.

The thresholds live in ``jet_mj.physics_validation.THRESHOLDS`` with the reason for each;
these tests require every one of them, plus zero MuJoCo warnings, and check that the
checks can fail.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from controllers import DiffDriveLimits, unicycle_to_wheels  # noqa: E402
from jet_mj.physics_validation import (  # noqa: E402
    HEADROOM_MAX_SPEED_M_S,
    THRESHOLDS,
    circle_test_reference,
    drive_wheel_commands,
    figure_eight_test_reference,
    fit_circle,
    track_in_physics,
    validate_physics,
    validation_scenario,
)

SECTIONS = ("constant_command_circles", "straight_line_drift", "unicycle_vs_physics",
            "tracking_accuracy", "wheel_lift", "mujoco_warnings")


@pytest.fixture(scope="module")
def report():
    return validate_physics()


def _figures(node, path=""):
    """Every ``{"value", "threshold", "unit", "pass"}`` figure below ``node``, with its path."""
    if isinstance(node, dict):
        if "value" in node and "pass" in node:
            return [(path, node)]
        return [f for k, v in node.items() for f in _figures(v, f"{path}.{k}")]
    if isinstance(node, list):
        return [f for i, v in enumerate(node) for f in _figures(v, f"{path}[{i}]")]
    return []


def test_report_is_json_and_complete(report):
    json.dumps(report, allow_nan=False)  # what the CLI writes to physics.json
    for section in SECTIONS:
        assert section in report, section
    figures = _figures(report)
    for path, fig in figures:
        assert set(fig) >= {"value", "threshold", "unit", "pass"}, path
        assert math.isfinite(fig["value"]), path
    judged = [p for p, f in figures if f["pass"] is not None]
    informational = [p for p, f in figures if f["pass"] is None]
    # 5 circles + 4 lines x 3 + 2 divergences + 2 paths x 2 + warnings; a section that
    # silently lost its figures would pass vacuously otherwise.
    assert len(judged) == 5 + 12 + 2 + 4 + 1
    # The saturated runs are reported without a verdict, and only those.
    assert informational and all("saturated_default_limit" in p for p in informational)
    tracking = report["tracking_accuracy"]
    assert tracking["headroom"]["max_speed_m_s"] == HEADROOM_MAX_SPEED_M_S
    assert tracking["saturated_default_limit"]["max_speed_m_s"] == 1.0
    # Recorded, not judged: speed is a benchmark (docs/benchmarks.md), never a timed assertion.
    assert math.isfinite(report["runtime_s"]) and report["runtime_s"] > 0


@pytest.mark.parametrize("section", SECTIONS)
def test_every_threshold_passes(report, section):
    failing = [(p, f["value"], f["threshold"]) for p, f in _figures(report[section])
               if f["pass"] is False]
    assert not failing, f"{section}: {failing}"


def test_all_pass_and_no_mujoco_warnings(report):
    assert report["mujoco_warnings"]["value"] == 0, report["mujoco_warnings"]["by_kind"]
    assert report["all_pass"] is True


@pytest.mark.parametrize("path", ["circle", "figure_eight"])
def test_tracking_accuracy_at_1_m_s(path):
    # Run directly (not through the report) so the brief's numbers are pinned on their own:
    # 1.0 m/s, 50 Hz controller, 2 ms physics, RMS <= 0.05 m and max <= 0.15 m after 2 s.
    scenario = validation_scenario(max_speed_m_s=HEADROOM_MAX_SPEED_M_S)
    assert scenario.physics.control_dt_s == 0.02 and scenario.physics.sim_dt_s == 0.002
    ref = (circle_test_reference(duration_s=9.0) if path == "circle"
           else figure_eight_test_reference(duration_s=17.5))
    x, y, th = ref.sample(0.0)[:3]
    pose0 = np.array([x - 0.1 * math.sin(th), y + 0.1 * math.cos(th), th + 0.1])
    run = track_in_physics(scenario, ref, initial_pose=pose0)
    after = run.times_s >= 2.0
    err = run.position_errors_m[after]
    assert np.sqrt(np.mean(err**2)) <= THRESHOLDS["tracking_rms_m"]
    assert np.max(err) <= THRESHOLDS["tracking_max_m"]
    assert sum(run.warnings.values()) == 0, run.warnings
    # Not a vacuous pass: the robot really drove the path at the reference speed (within
    # 2 %, the servo's steady-state error) and started off it (0.1 m, 0.1 rad).
    assert np.mean(run.body_velocities[after, 0]) == pytest.approx(1.0, rel=0.02)
    assert run.position_errors_m[0] == pytest.approx(0.1, abs=1e-6)


def test_saturation_at_the_default_limit_is_reported_and_real(report):
    tracking = report["tracking_accuracy"]
    sat = tracking["saturated_default_limit"]["circle_r1m"]
    ok = tracking["headroom"]["circle_r1m"]
    # At the 1.0 m/s limit the outer wheel caps the circle speed at 1 / 1.15 = 0.87 m/s
    # (less while the controller also corrects), so the robot falls behind the reference.
    assert sat["mean_speed_m_s"] < 0.9
    assert sat["peak_wheel_command_rad_s"] <= 20.0 + 1e-9
    assert sat["rms_position_error"]["value"] > 10 * ok["rms_position_error"]["value"]


def test_circle_check_detects_a_track_width_error():
    # Mixing with a track width 10 % too large turns 10 % faster than asked, so the radius
    # check (3 %) must fail; if it passed, the check could not see a geometry error.
    scenario = validation_scenario()
    wrong = DiffDriveLimits(wheel_radius_m=0.05, track_width_m=0.33, max_wheel_speed_rad_s=20.0)
    wheels = unicycle_to_wheels(0.5, 0.5, wrong)
    n = int(round((1.0 + 4.0 * math.pi) / scenario.physics.control_dt_s))
    run = drive_wheel_commands(scenario, np.zeros(3), np.tile(wheels, (n, 1)))
    _, radius = fit_circle(run.poses[run.times_s >= 1.0, :2])
    assert abs(radius - 1.0) > THRESHOLDS["circle_radius_rel_error"]


def test_fit_circle_exact_and_noisy():
    rng = np.random.default_rng(3)
    phi = np.linspace(0, 5, 200)
    xy = np.column_stack([2 + 1.5 * np.cos(phi), -1 + 1.5 * np.sin(phi)])
    centre, radius = fit_circle(xy)
    np.testing.assert_allclose(centre, [2, -1], atol=1e-12)
    assert radius == pytest.approx(1.5, abs=1e-12)
    _, radius = fit_circle(xy + rng.normal(scale=0.005, size=xy.shape))
    assert radius == pytest.approx(1.5, abs=5e-3)  # 5 mm noise, 200 points: ~1 mm error


def test_wheel_lift_starts_above_the_lateral_limit_study_1_uses(report):
    """At 4 m/s^2 (study 1's path_lateral_accel_limit_m_s2) no wheel leaves the floor at
    any speed; at 2.5 m/s, 6 m/s^2 does. Resting on all contacts the chassis tilts by
    about 0.03 deg (measured), a lifted wheel by degrees."""
    tilt = {(c["v_m_s"], c["centripetal_m_s2"]): c["max_tilt_deg"]
            for c in report["wheel_lift"]["cases"]}
    assert len(tilt) == 9
    assert all(t < 0.5 for (v, a), t in tilt.items() if a == 4.0), tilt
    assert tilt[(2.5, 6.0)] > 2.0, tilt
