"""Physics-fidelity checks of the differential-drive model: ``jet-mj validate-physics``.

:func:`validate_physics` drives one robot in MuJoCo and returns a
JSON-serialisable report. Every figure is a dict
``{"value", "threshold", "unit", "pass"}`` (``pass`` is ``value <= threshold``);
informational figures carry ``"threshold": None, "pass": None`` and do not enter
``all_pass``. The sections:

1. ``constant_command_circles``: constant (v, omega) wheel commands; the
   measured circle radius against ``v / omega`` (relative error).
2. ``straight_line_drift``: equal wheel commands for 10 s; lateral and heading
   drift at several speeds and one diagonal heading.
3. ``unicycle_vs_physics``: one smooth wheel-command sequence replayed on the
   kinematic unicycle (the planner's model) and in physics; position
   divergence after 2 s and 10 s, open loop.
4. ``tracking_accuracy``: the Kanayama tracker at 50 Hz in physics at 1.0 m/s,
   on a circle of radius 1 m and on a figure-eight; RMS and max position error
   after 2 s of settling. 1.0 m/s on R = 1 m needs the outer wheel at
   ``v + omega L / 2 = 1.15`` m/s, above the default 1.0 m/s top speed, so the
   pass/fail runs use a robot with a 1.5 m/s top speed (``headroom``); the
   same runs at the default limit are reported as ``saturated_default_limit``,
   informational only.
5. ``wheel_lift``: steady circles at growing centripetal acceleration ``v omega``
   with a 3 m/s top speed; the chassis' largest tilt once the circle is steady.
   Informational (plain numbers, no verdict): it says where an inner wheel leaves
   the floor, the bound ``planner.path_lateral_accel_limit_m_s2`` keeps fast
   robots under (docs/studies.md, study 1).
6. ``mujoco_warnings``: the MuJoCo warning counters summed over every run, must be 0.

The thresholds and why they are what they are: ``controllers/README.md``
and the comments at :data:`THRESHOLDS`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers import (
    DiffDriveLimits,
    KanayamaGains,
    KanayamaTracker,
    Reference,
    circle_reference,
    figure_eight_reference,
    unicycle_step,
    unicycle_to_wheels,
    wheels_to_unicycle,
    wrap_angle,
)
from jet_mj.scenario import ArenaConfig, Scenario, TargetsConfig

__all__ = [
    "HEADROOM_MAX_SPEED_M_S",
    "THRESHOLDS",
    "PhysicsRun",
    "circle_test_reference",
    "divergence_command_sequence",
    "drive_wheel_commands",
    "figure_eight_test_reference",
    "fit_circle",
    "kinematic_rollout",
    "track_in_physics",
    "validate_physics",
    "validation_scenario",
]

SCHEMA_VERSION = 1

#: Top speed of the robot used for the pass/fail tracking runs, m/s: 1.5 m/s leaves the
#: outer wheel room for 1.0 m/s plus the curvature of the tightest test turn.
HEADROOM_MAX_SPEED_M_S = 1.5

#: Pass thresholds. Every one is an upper bound on the reported value.
THRESHOLDS: Mapping[str, float] = {
    # The planner predicts arcs with the unicycle model; a 3 % radius error on a 2 m arc
    # is 6 cm, a tenth of the detector's sigma (0.6 m).
    "circle_radius_rel_error": 0.03,
    # A tenth of the 0.3 m track over 10 m of travel, and 1 degree of heading: a wheel
    # asymmetry or anisotropic friction that bends straight lines shows up far above this.
    "straight_lateral_drift_m": 0.03,
    "straight_heading_drift_rad": math.radians(1.0),
    # Steady speed against the commanded one (the wheel servo has no integral action).
    "speed_rel_error": 0.02,
    # Open loop over one planning horizon T = 2 s and five horizons; the tracker closes the
    # loop every 20 ms, so these bound how much work feedback must do, not the tracking.
    # 5 cm after T is a twelfth of the detector's sigma; 25 cm after 5 T is 0.4 sigma.
    "divergence_2s_m": 0.05,
    "divergence_10s_m": 0.25,
    # The brief's tracking accuracy (after a 2 s settling time).
    "tracking_rms_m": 0.05,
    "tracking_max_m": 0.15,
    # Any MuJoCo warning (contact buffer, bad qacc, ...) fails validation.
    "mujoco_warnings": 0,
}

_SETTLE_S = 2.0


# ---------------------------------------------------------------------------
# Set-up: scenario, references
# ---------------------------------------------------------------------------


def validation_scenario(*, max_speed_m_s: float = 1.0, base: Scenario | None = None) -> Scenario:
    """One robot, no OIs, in a 30 m x 30 m arena (room for 10 s of straight driving).

    Parameters
    ----------
    max_speed_m_s : robot top speed, m/s (sets the wheel-rate limit).
    base : scenario whose physics and robot geometry to keep (default ``Scenario()``).
    """
    base = base or Scenario()
    robots = dataclasses.replace(base.robots, count=1, poses=(), max_speed_m_s=max_speed_m_s)
    return dataclasses.replace(base, name="physics-validation", robots=robots,
                               targets=TargetsConfig(count=0), obstacles=(),
                               arena=ArenaConfig(size_m=(30.0, 30.0)))


def circle_test_reference(*, speed_m_s: float = 1.0, duration_s: float = 10.0) -> Reference:
    """The tracking test circle: radius 1 m about the origin, counter-clockwise from (1, 0)."""
    return circle_reference(radius_m=1.0, speed_m_s=speed_m_s, duration_s=duration_s)


def figure_eight_test_reference(*, speed_m_s: float = 1.0, duration_s: float = 17.5
                                ) -> Reference:
    """The tracking test figure-eight: 5 m x 2.5 m lemniscate of Gerono, one 15.2 m lap."""
    return figure_eight_reference(speed_m_s=speed_m_s, duration_s=duration_s,
                                  half_length_m=2.5, half_width_m=1.25)


# ---------------------------------------------------------------------------
# Running one robot
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, eq=False)
class PhysicsRun:
    """Time series of one single-robot run, sampled at the control period.

    Attributes
    ----------
    times_s : (K,) sample times, seconds (the pose is read before the command is applied).
    poses : (K, 3) robot pose (x m, y m, theta rad) at ``times_s``.
    body_velocities : (K, 2) forward speed m/s and yaw rate rad/s at ``times_s``.
    wheel_commands : (K, 2) left and right wheel-rate commands applied from ``times_s``, rad/s.
    references : (K, 5) reference states at ``times_s`` (zeros when open loop).
    tilts_deg : (K,) angle between the chassis' up axis and the vertical, degrees.
    warnings : MuJoCo warning counters at the end of the run.
    """

    times_s: np.ndarray
    poses: np.ndarray
    body_velocities: np.ndarray
    wheel_commands: np.ndarray
    references: np.ndarray
    tilts_deg: np.ndarray
    warnings: dict[str, int] = field(default_factory=dict)

    @property
    def position_errors_m(self) -> np.ndarray:
        """(K,) distance between robot and reference position, metres."""
        return np.hypot(*(self.references[:, :2] - self.poses[:, :2]).T)


def _make_world(scenario: Scenario, pose: np.ndarray):
    from jet_mj.world import World  # MuJoCo only here, so importing this module stays cheap

    return World.from_scenario(scenario, np.asarray(pose, float).reshape(1, 3),
                               np.zeros((0, 4)))


def _substeps(world: Any, control_dt_s: float) -> int:
    n = control_dt_s / world.sim_dt_s
    if abs(n - round(n)) > 1e-6 or round(n) < 1:
        raise ValueError(f"control_dt_s = {control_dt_s}: must be a positive multiple of "
                         f"sim_dt_s = {world.sim_dt_s}")
    return int(round(n))


def _run(scenario: Scenario, pose0: np.ndarray, n_ticks: int, control_dt_s: float,
         command) -> PhysicsRun:
    """Closed or open loop: ``command(k, t, pose, velocity) -> (wheels (2,), reference (5,))``."""
    world = _make_world(scenario, pose0)
    n_sub = _substeps(world, control_dt_s)
    times = np.empty(n_ticks)
    poses = np.empty((n_ticks, 3))
    vels = np.empty((n_ticks, 2))
    wheels = np.empty((n_ticks, 2))
    refs = np.zeros((n_ticks, 5))
    tilts = np.empty(n_ticks)
    quat = int(world.robot_qpos_adr[0]) + 3  # the freejoint's (w, x, y, z)
    t0 = world.time_s
    for k in range(n_ticks):
        times[k] = world.time_s - t0
        poses[k] = world.robot_poses()[0]
        _, qx, qy, _ = world.data.qpos[quat:quat + 4]
        tilts[k] = math.degrees(math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (qx * qx + qy * qy)))))
        vels[k] = world.robot_body_velocities()[0]
        wheels[k], refs[k] = command(k, times[k], poses[k], vels[k])
        world.set_wheel_commands(wheels[k].reshape(1, 2))
        world.step(n_sub)
    return PhysicsRun(times_s=times, poses=poses, body_velocities=vels, wheel_commands=wheels,
                      references=refs, tilts_deg=tilts, warnings=dict(world.warnings()))


def drive_wheel_commands(scenario: Scenario, pose0: np.ndarray, wheel_commands: np.ndarray,
                         *, control_dt_s: float | None = None) -> PhysicsRun:
    """Replay a wheel-command sequence open loop in MuJoCo, one command per control period.

    Parameters
    ----------
    scenario : a single-robot scenario (see :func:`validation_scenario`).
    pose0 : (3,) start pose, at rest.
    wheel_commands : (K, 2) left and right wheel rates, rad/s.
    control_dt_s : hold time of each command, seconds (default ``scenario.physics``).
    """
    dt = control_dt_s or scenario.physics.control_dt_s
    w = np.asarray(wheel_commands, dtype=float)
    return _run(scenario, pose0, len(w), dt, lambda k, t, p, v: (w[k], np.zeros(5)))


def track_in_physics(scenario: Scenario, reference: Reference, *,
                     initial_pose: np.ndarray | None = None,
                     tracker: KanayamaTracker | None = None,
                     duration_s: float | None = None,
                     control_dt_s: float | None = None) -> PhysicsRun:
    """Close the loop in MuJoCo: the tracker at the control period, wheel rates saturated.

    Parameters
    ----------
    scenario : a single-robot scenario; its wheel limits saturate the commands.
    reference : the trajectory to follow (time 0 is the start of the run).
    initial_pose : (3,) start pose at rest, default the reference's first pose.
    tracker : default :class:`controllers.KanayamaTracker` with default gains.
    duration_s : run length, seconds (default the reference's end time).
    control_dt_s : controller period, seconds (default ``scenario.physics.control_dt_s``).
    """
    dt = control_dt_s or scenario.physics.control_dt_s
    tracker = tracker or KanayamaTracker()
    limits = DiffDriveLimits.from_robots_config(scenario.robots)
    pose0 = reference.sample(0.0)[:3] if initial_pose is None else np.asarray(initial_pose)
    duration = reference.t_end_s if duration_s is None else duration_s
    n_ticks = int(round(duration / dt))

    def command(k: int, t: float, pose: np.ndarray, vel: np.ndarray):
        r = reference.sample(t)
        return tracker.wheel_command(pose, r, limits), r

    return _run(scenario, pose0, n_ticks, dt, command)


def kinematic_rollout(pose0: np.ndarray, wheel_commands: np.ndarray, limits: DiffDriveLimits,
                      *, control_dt_s: float) -> np.ndarray:
    """The planner's model: each wheel command reached instantly and held for one period.

    Returns
    -------
    (K + 1, 3) poses at the start of every period and after the last one.
    """
    vw = wheels_to_unicycle(np.asarray(wheel_commands, float), limits)
    poses = [np.asarray(pose0, float)]
    for v, omega in vw:
        poses.append(unicycle_step(poses[-1], v, omega, control_dt_s))
    return np.array(poses)


def fit_circle(xy_m: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares circle through points (algebraic Kasa fit).

    Returns
    -------
    (centre (2,), radius) in metres.
    """
    xy = np.asarray(xy_m, dtype=float)
    a = np.column_stack([2.0 * xy, np.ones(len(xy))])
    b = np.sum(xy**2, axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.array([cx, cy]), float(math.sqrt(c + cx * cx + cy * cy))


# ---------------------------------------------------------------------------
# Report helpers
# ---------------------------------------------------------------------------


def _figure(value: float, threshold: float | None, unit: str) -> dict[str, Any]:
    value = float(value)
    if threshold is None:
        return {"value": value, "threshold": None, "unit": unit, "pass": None}
    return {"value": value, "threshold": float(threshold), "unit": unit,
            "pass": bool(value <= threshold)}


def _all_pass(node: Any) -> bool:
    """True when every figure below ``node`` with a boolean ``pass`` passes."""
    if isinstance(node, dict):
        if "value" in node and "pass" in node:
            return node["pass"] is not False  # None: informational, no verdict
        return all(_all_pass(v) for v in node.values())
    if isinstance(node, list):
        return all(_all_pass(v) for v in node)
    return True


def _add_warnings(total: dict[str, int], run: PhysicsRun) -> None:
    for name, count in run.warnings.items():
        total[name] = total.get(name, 0) + int(count)


def _tracking_figures(run: PhysicsRun, reference: Reference, thresholds: bool
                      ) -> dict[str, Any]:
    after = run.times_s >= _SETTLE_S
    err = run.position_errors_m[after]
    # Distance to the reference *path* (nearest sample, ignoring time): a saturated robot
    # falls behind in time yet may stay close to the path.
    gap = run.poses[after, None, :2] - reference.states[None, :, :2]
    path_dist = np.min(np.hypot(gap[..., 0], gap[..., 1]), axis=1)
    speed = run.body_velocities[after, 0]
    rms_t = THRESHOLDS["tracking_rms_m"] if thresholds else None
    max_t = THRESHOLDS["tracking_max_m"] if thresholds else None
    peak_wheel = np.max(np.abs(run.wheel_commands[after]))
    return {
        "rms_position_error": _figure(np.sqrt(np.mean(err**2)), rms_t, "m"),
        "max_position_error": _figure(np.max(err), max_t, "m"),
        "final_position_error_m": float(run.position_errors_m[-1]),
        "max_path_distance_m": float(np.max(path_dist)),
        "mean_speed_m_s": float(np.mean(speed)),
        "peak_wheel_command_rad_s": float(peak_wheel),
        "duration_s": float(run.times_s[-1] + (run.times_s[1] - run.times_s[0])),
    }


# ---------------------------------------------------------------------------
# The sections
# ---------------------------------------------------------------------------


def _section_circles(scenario: Scenario, warnings: dict[str, int]) -> dict[str, Any]:
    limits = DiffDriveLimits.from_robots_config(scenario.robots)
    dt = scenario.physics.control_dt_s
    cases = []
    # (v, omega) pairs within the default wheel limits: radii 0.3 m to 2 m, both senses.
    for v, omega in ((0.5, 0.5), (0.5, 1.0), (0.8, 0.4), (0.3, 1.0), (0.5, -1.0)):
        wheels = unicycle_to_wheels(v, omega, limits, saturate=False)
        assert np.max(np.abs(wheels)) <= limits.max_wheel_speed_rad_s
        # 1 s to reach steady state, then one full lap for the fit.
        lap_s = 2.0 * math.pi / abs(omega)
        n = int(math.ceil((1.0 + lap_s) / dt))
        run = drive_wheel_commands(scenario, np.zeros(3), np.tile(wheels, (n, 1)))
        _add_warnings(warnings, run)
        steady = run.times_s >= 1.0
        _, radius = fit_circle(run.poses[steady, :2])
        expected = v / abs(omega)
        cases.append({
            "v_m_s": v, "omega_rad_s": omega,
            "expected_radius_m": expected,
            "measured_radius_m": radius,
            "radius_rel_error": _figure(abs(radius - expected) / expected,
                                        THRESHOLDS["circle_radius_rel_error"], "1"),
            "measured_v_m_s": float(np.mean(run.body_velocities[steady, 0])),
            "measured_omega_rad_s": float(np.mean(run.body_velocities[steady, 1])),
        })
    return {"settle_s": 1.0, "cases": cases}


#: Wheel-lift grid: forward speeds, m/s, and centripetal accelerations v omega, m/s^2.
WHEEL_LIFT_SPEEDS_M_S = (1.0, 2.0, 2.5)
WHEEL_LIFT_ACCELS_M_S2 = (4.0, 6.0, 8.0)


def _section_wheel_lift(base: Scenario, warnings: dict[str, int]) -> dict[str, Any]:
    scenario = validation_scenario(max_speed_m_s=3.0, base=base)
    limits = DiffDriveLimits.from_robots_config(scenario.robots)
    dt = scenario.physics.control_dt_s
    ramp_s, steady_s, end_s = 1.0, 1.2, 3.0  # commands ramp up over 1 s, then hold
    n = int(round(end_s / dt))
    ramp = np.minimum(np.arange(n) * dt / ramp_s, 1.0)[:, None]
    cases = []
    for v in WHEEL_LIFT_SPEEDS_M_S:
        for a in WHEEL_LIFT_ACCELS_M_S2:
            wheels = unicycle_to_wheels(v, a / v, limits, saturate=False)
            run = drive_wheel_commands(scenario, np.zeros(3), ramp * wheels)
            _add_warnings(warnings, run)
            cases.append({"v_m_s": v, "centripetal_m_s2": a,
                          "max_tilt_deg": float(run.tilts_deg[run.times_s >= steady_s].max())})
    return {"max_speed_m_s": scenario.robots.max_speed_m_s, "ramp_s": ramp_s,
            "tilt_from_s": steady_s, "until_s": end_s, "cases": cases}


def _section_straight(scenario: Scenario, warnings: dict[str, int]) -> dict[str, Any]:
    limits = DiffDriveLimits.from_robots_config(scenario.robots)
    dt = scenario.physics.control_dt_s
    duration = 10.0
    n = int(round(duration / dt))
    cases = []
    for v, heading in ((0.25, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, math.pi / 4)):
        # Start 5 m behind the origin so 10 m of travel stays well inside the 30 m arena.
        pose0 = np.array([-5.0 * math.cos(heading), -5.0 * math.sin(heading), heading])
        wheels = unicycle_to_wheels(v, 0.0, limits)
        run = drive_wheel_commands(scenario, pose0, np.tile(wheels, (n, 1)))
        _add_warnings(warnings, run)
        d = run.poses[:, :2] - pose0[:2]
        along = d @ np.array([math.cos(heading), math.sin(heading)])
        lateral = d @ np.array([-math.sin(heading), math.cos(heading)])
        steady = run.times_s >= 5.0  # the last 5 s, long after the 0.3 s spin-up
        speed = float(np.mean(run.body_velocities[steady, 0]))
        cases.append({
            "v_m_s": v, "heading_rad": heading, "duration_s": duration,
            "distance_travelled_m": float(along[-1]),
            "speed_rel_error": _figure(abs(speed - v) / v, THRESHOLDS["speed_rel_error"], "1"),
            "lateral_drift": _figure(np.max(np.abs(lateral)),
                                     THRESHOLDS["straight_lateral_drift_m"], "m"),
            "heading_drift": _figure(np.max(np.abs(wrap_angle(run.poses[:, 2] - heading))),
                                     THRESHOLDS["straight_heading_drift_rad"], "rad"),
        })
    return {"cases": cases}


def divergence_command_sequence(limits: DiffDriveLimits, *, duration_s: float = 10.0,
                                control_dt_s: float = 0.02) -> np.ndarray:
    """The smooth wheel-command sequence of the unicycle-vs-physics check, (K, 2) rad/s.

    Speed ``0.4 (1 - cos(2 pi t / 4))`` m/s (0 to 0.8 m/s, from rest) and yaw rate
    ``1.0 sin(2 pi t / 3)`` rad/s: a planner-like path with turns both ways.
    """
    t = np.arange(int(round(duration_s / control_dt_s))) * control_dt_s
    v = 0.4 * (1.0 - np.cos(2.0 * math.pi * t / 4.0))
    omega = 1.0 * np.sin(2.0 * math.pi * t / 3.0)
    return unicycle_to_wheels(v, omega, limits)


def _section_divergence(scenario: Scenario, warnings: dict[str, int]) -> dict[str, Any]:
    limits = DiffDriveLimits.from_robots_config(scenario.robots)
    dt = scenario.physics.control_dt_s
    # One period past 10 s, so that a pose is sampled at exactly 10 s.
    wheels = divergence_command_sequence(limits, duration_s=10.0 + dt, control_dt_s=dt)
    pose0 = np.zeros(3)
    run = drive_wheel_commands(scenario, pose0, wheels)
    _add_warnings(warnings, run)
    # kin[k] and run.poses[k] are both the pose when command k starts.
    kin = kinematic_rollout(pose0, wheels, limits, control_dt_s=dt)[: len(run.times_s)]
    dist = np.hypot(*(kin[:, :2] - run.poses[:, :2]).T)
    dheading = np.abs(wrap_angle(kin[:, 2] - run.poses[:, 2]))

    def at(t_s: float) -> int:
        return int(np.argmin(np.abs(run.times_s - t_s)))

    i2, i10 = at(2.0), at(10.0)
    path = np.sum(np.hypot(*np.diff(kin[:, :2], axis=0).T))
    return {
        "command": "v = 0.4 (1 - cos(2 pi t / 4)) m/s, omega = sin(2 pi t / 3) rad/s, "
                   "from rest, open loop",
        "path_length_m": float(path),
        "divergence_2s": _figure(dist[i2], THRESHOLDS["divergence_2s_m"], "m"),
        "divergence_10s": _figure(dist[i10], THRESHOLDS["divergence_10s_m"], "m"),
        "t_2s_s": round(float(run.times_s[i2]), 9), "t_10s_s": round(float(run.times_s[i10]), 9),
        "heading_divergence_2s_rad": float(dheading[i2]),
        "heading_divergence_10s_rad": float(dheading[i10]),
    }


def _section_tracking(base: Scenario, gains: KanayamaGains, warnings: dict[str, int]
                      ) -> dict[str, Any]:
    tracker = KanayamaTracker(gains=gains)
    references = {
        "circle_r1m": circle_test_reference(duration_s=_SETTLE_S + 2.0 * math.pi + 0.5),
        "figure_eight": figure_eight_test_reference(duration_s=_SETTLE_S + 15.3),
    }

    def runs(max_speed: float, thresholds: bool) -> dict[str, Any]:
        scenario = validation_scenario(max_speed_m_s=max_speed, base=base)
        out: dict[str, Any] = {"max_speed_m_s": max_speed}
        for name, ref in references.items():
            # Start at rest, 0.1 m to the left of and 0.1 rad off the reference pose.
            x, y, th = ref.sample(0.0)[:3]
            pose0 = np.array([x - 0.1 * math.sin(th), y + 0.1 * math.cos(th), th + 0.1])
            run = track_in_physics(scenario, ref, initial_pose=pose0, tracker=tracker)
            _add_warnings(warnings, run)
            out[name] = _tracking_figures(run, ref, thresholds)
        return out

    return {
        "reference_speed_m_s": 1.0,
        "settle_s": _SETTLE_S,
        "control_dt_s": base.physics.control_dt_s,
        "initial_offset": {"lateral_m": 0.1, "heading_rad": 0.1, "at_rest": True},
        "gains": dataclasses.asdict(gains),
        "headroom": {
            **runs(HEADROOM_MAX_SPEED_M_S, True),
            "note": "1.0 m/s on R = 1 m needs the outer wheel at 1.15 m/s, above the default "
                    "1.0 m/s top speed; this robot's 1.5 m/s top speed leaves headroom",
        },
        "saturated_default_limit": {
            **runs(base.robots.max_speed_m_s, False),
            "note": "informational: at the default top speed the reference is infeasible "
                    "(wheel saturation, curvature kept, so the robot falls behind)",
        },
    }


def validate_physics(*, base: Scenario | None = None, gains: KanayamaGains | None = None
                     ) -> dict[str, Any]:
    """Run every physics-fidelity check and return the JSON-serialisable report.

    Parameters
    ----------
    base : scenario whose robot geometry and physics settings to validate
        (default ``Scenario()``; arena, robots' count and OIs are replaced).
    gains : tracker gains (default :class:`controllers.KanayamaGains`).

    Returns
    -------
    A dict with ``schema_version``, ``config``, one entry per section, ``mujoco_warnings``,
    ``runtime_s`` and ``all_pass``.
    """
    import mujoco

    start = time.perf_counter()
    base = base or Scenario()
    gains = gains or KanayamaGains()
    scenario = validation_scenario(max_speed_m_s=base.robots.max_speed_m_s, base=base)
    warnings: dict[str, int] = {}
    report: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "config": {
            "mujoco_version": mujoco.__version__,
            "sim_dt_s": scenario.physics.sim_dt_s,
            "control_dt_s": scenario.physics.control_dt_s,
            "robot": dataclasses.asdict(scenario.robots)
            | {"max_wheel_speed_rad_s": scenario.robots.max_wheel_speed_rad_s},
        },
        "constant_command_circles": _section_circles(scenario, warnings),
        "straight_line_drift": _section_straight(scenario, warnings),
        "unicycle_vs_physics": _section_divergence(scenario, warnings),
        "tracking_accuracy": _section_tracking(scenario, gains, warnings),
        "wheel_lift": _section_wheel_lift(base, warnings),
    }
    report["mujoco_warnings"] = {
        **_figure(sum(warnings.values()), THRESHOLDS["mujoco_warnings"], "count"),
        "by_kind": {k: v for k, v in sorted(warnings.items()) if v},
    }
    report["all_pass"] = _all_pass({k: v for k, v in report.items() if k != "config"})
    report["runtime_s"] = round(time.perf_counter() - start, 3)
    return report
