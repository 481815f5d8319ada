"""Scenario files: TOML in, validated frozen dataclasses out.

A scenario is data, never code: it is parsed with :mod:`tomllib` and every
field is checked on construction. Any problem raises :class:`ScenarioError`,
whose message is one line naming the field path and the bad value; the
command line turns it into exit code 2.

The resolved scenario (robot poses and OI states drawn, overrides applied)
is written back as TOML by :func:`dump_scenario`; loading that file gives an
identical :class:`Scenario`, so a run can always be repeated.

The numeric range of every field and the budgets over several fields, with
:class:`ScenarioError` itself, are in :mod:`jet_mj.scenario_limits`; the text
rules (nesting depth, writing values as TOML) in :mod:`jet_mj.scenario_toml`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj.paths import scenarios_dir
from jet_mj.scenario_limits import (
    LIMITS,
    MAX_FAULTS,
    MAX_HORIZON_STEPS,
    MAX_PRIOR_COMPONENTS,
    OI_PAD_M,
    ScenarioError,
    check_budgets,
    check_extra_targets,
    check_non_negative,
    check_number,
    check_positive,
    fail,
)
from jet_mj.scenario_toml import MAX_NESTING, check_nesting, table_lines
from jet_mj.tracking_metrics import MetricsConfig

SCHEMA_VERSION = 1


# ---------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Obstacle:
    """An axis-aligned box obstacle standing on the floor.

    Attributes
    ----------
    center_m : (x, y) of the box centre, metres, in [-25, 25]; the box lies in the arena.
    half_size_m : (half width in x, half width in y), metres, in (0, 25].
    """

    center_m: tuple[float, float]
    half_size_m: tuple[float, float]

    def __post_init__(self) -> None:
        check_number("obstacles.center_m[0]", self.center_m[0])
        check_number("obstacles.center_m[1]", self.center_m[1])
        check_positive("obstacles.half_size_m[0]", self.half_size_m[0])
        check_positive("obstacles.half_size_m[1]", self.half_size_m[1])

    def contains(self, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """True where points ``xy`` (..., 2) lie inside the box grown by ``margin_m``."""
        xy = np.asarray(xy, dtype=float)
        d = np.abs(xy - np.asarray(self.center_m)) - np.asarray(self.half_size_m) - margin_m
        return np.all(d < 0.0, axis=-1)


@dataclass(frozen=True, kw_only=True)
class ArenaConfig:
    """A walled rectangle centred at the origin.

    Attributes
    ----------
    size_m : (width along x, height along y) of the free floor inside the walls, metres,
        each in [1, 50] (the untracked prior is a lattice of about 1 m cells: at most
        2500 of them).
    wall_height_m, wall_thickness_m : wall geometry, metres, in (0, 5] and (0, 2].
    """

    size_m: tuple[float, float] = (12.0, 12.0)
    wall_height_m: float = 0.5
    wall_thickness_m: float = 0.1

    def __post_init__(self) -> None:
        check_positive("arena.size_m[0]", self.size_m[0])
        check_positive("arena.size_m[1]", self.size_m[1])
        check_positive("arena.wall_height_m", self.wall_height_m)
        check_positive("arena.wall_thickness_m", self.wall_thickness_m)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the free floor, metres."""
        hx, hy = self.size_m[0] / 2.0, self.size_m[1] / 2.0
        return (-hx, hx, -hy, hy)

    def contains(self, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """True where points ``xy`` (..., 2) lie inside the arena shrunk by ``margin_m``."""
        xy = np.asarray(xy, dtype=float)
        hx, hy = self.size_m[0] / 2.0 - margin_m, self.size_m[1] / 2.0 - margin_m
        return (np.abs(xy[..., 0]) < hx) & (np.abs(xy[..., 1]) < hy)


@dataclass(frozen=True, kw_only=True)
class RobotsConfig:
    """The differential-drive team.

    Attributes
    ----------
    count : number of robots ``n``, in [1, 32].
    poses : optional start poses (x m, y m, theta rad), inside the arena, theta in
        [-2 pi, 2 pi]; drawn when empty.
    min_spacing_m : minimum centre distance between drawn start poses, metres, in (0, 50].
    max_speed_m_s : top speed, set by the wheel-speed limit (wheel radius x max wheel rate),
        in (0, 5].
    wheel_radius_m, track_width_m : wheel radius and distance between wheel centres, metres,
        in [0.005, 0.5] and [0.05, 2] (and they must match the robot model).
    footprint_radius_m : radius of the disc that bounds the chassis, metres, in [0.05, 2].
    collision_guard : slow a robot down before it drives into a teammate or a tracked
        OI (:mod:`controllers.collision_guard`); ``false`` turns it off, and
        ``targets.solid = false`` takes the OIs out of it (the paper's point bodies).
    guard_clearance_m : footprint gap at which the guard stops motion towards a body, m,
        in [0, 2].
    guard_braking_distance_m : the guard's speed cap rises from 0 at the clearance to the
        top speed this much farther out, m, in (0, 10]; the guard uses at least
        ``max_speed_m_s^2 / (2 x 2.5 m/s^2)``, so that a faster robot still stops.
    """

    count: int = 1
    poses: tuple[tuple[float, float, float], ...] = ()
    min_spacing_m: float = 1.0
    max_speed_m_s: float = 1.0
    wheel_radius_m: float = 0.05
    track_width_m: float = 0.3
    footprint_radius_m: float = 0.2
    collision_guard: bool = True
    guard_clearance_m: float = 0.05
    guard_braking_distance_m: float = 0.2

    def __post_init__(self) -> None:
        check_number("robots.count", self.count, integer=True)
        check_positive("robots.min_spacing_m", self.min_spacing_m)
        check_positive("robots.max_speed_m_s", self.max_speed_m_s)
        check_positive("robots.wheel_radius_m", self.wheel_radius_m)
        check_positive("robots.track_width_m", self.track_width_m)
        check_positive("robots.footprint_radius_m", self.footprint_radius_m)
        check_non_negative("robots.guard_clearance_m", self.guard_clearance_m)
        check_positive("robots.guard_braking_distance_m", self.guard_braking_distance_m)
        if self.poses and len(self.poses) != self.count:
            fail("robots.poses", len(self.poses), f"gives {len(self.poses)} poses for "
                 f"robots.count = {self.count}")
        for k, pose in enumerate(self.poses):
            if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
                fail(f"robots.poses[{k}]", list(pose), "must be [x_m, y_m, theta_rad], finite")
            lo, hi = LIMITS["robots.poses.theta"]
            if not lo <= pose[2] <= hi:
                fail(f"robots.poses[{k}]", list(pose), "theta must lie in [-2 pi, 2 pi]")

    @property
    def max_wheel_speed_rad_s(self) -> float:
        """Wheel rate limit that gives ``max_speed_m_s`` when both wheels run forward."""
        return self.max_speed_m_s / self.wheel_radius_m

    @property
    def max_turn_rate_rad_s(self) -> float:
        """Turn rate when the wheels spin at the limit in opposite directions."""
        return 2.0 * self.max_speed_m_s / self.track_width_m


@dataclass(frozen=True, kw_only=True)
class TargetsConfig:
    """The Objects of Interest (OIs) and their stochastic LTI motion.

    The motion model is the near-constant-velocity model, state (px, py, vx, vy),
    driven by white-noise acceleration of spectral intensity ``accel_noise_q``
    (m^2/s^3) and sampled at ``planner.dt_s``.

    Attributes
    ----------
    count : number of OIs ``m`` (the paper's assignment needs ``m <= n``), in [0, 64]; with
        every ``extra_targets`` fault at most 64 at once, and they must fit: the OIs' and
        robots' discs cover at most a quarter of the free floor.
    states : optional initial states (px, py, vx, vy); drawn when empty. Each lies in the
        free arena, at least two radii from every other OI and, with ``solid``, clear of
        every robot's footprint.
    initial_speed_m_s : (min, max) of the drawn initial speed, m/s, in [0, max_speed_m_s].
    accel_noise_q : white-noise acceleration intensity q, m^2/s^3, in [0, 10].
    max_speed_m_s : OI speed cap, m/s, in (0, 5].
    deterministic : if true the OI keeps its initial velocity (study 1); the
        estimator still assumes ``accel_noise_q``.
    radius_m : body radius of the OI, metres, in [0.01, 2], and an OI must fit in the arena.
    min_robot_distance_m : drawn OIs start at least this far from every robot, m, in [0, 50].
    allow_more_than_robots : accept ``m > n`` (outside the paper's guarantee).
    initially_tracked : the OIs start as tracks (study 1), not in the untracked belief.
    solid : if false, robots and OIs pass through each other, as the paper's point
        robots and point OIs do: no contact between them in MuJoCo, and neither the
        collision guard nor JET's path keep-out treats an OI as an obstacle. OIs still
        bounce off walls, obstacles and each other, and robots off everything else.
    """

    count: int = 0
    states: tuple[tuple[float, float, float, float], ...] = ()
    initial_speed_m_s: tuple[float, float] = (0.3, 0.5)
    accel_noise_q: float = 0.05
    max_speed_m_s: float = 0.5
    deterministic: bool = False
    radius_m: float = 0.15
    min_robot_distance_m: float = 3.0
    allow_more_than_robots: bool = False
    initially_tracked: bool = False
    solid: bool = True

    def __post_init__(self) -> None:
        check_number("targets.count", self.count, integer=True)
        lo, hi = self.initial_speed_m_s
        check_non_negative("targets.initial_speed_m_s[0]", lo)
        check_non_negative("targets.initial_speed_m_s[1]", hi)
        if lo > hi:
            fail("targets.initial_speed_m_s", [lo, hi], "min must not exceed max")
        check_non_negative("targets.accel_noise_q", self.accel_noise_q)
        check_positive("targets.max_speed_m_s", self.max_speed_m_s)
        if hi > self.max_speed_m_s:
            fail("targets.initial_speed_m_s[1]", hi,
                 f"exceeds targets.max_speed_m_s = {self.max_speed_m_s}")
        check_positive("targets.radius_m", self.radius_m)
        check_non_negative("targets.min_robot_distance_m", self.min_robot_distance_m)
        if self.states and len(self.states) != self.count:
            fail("targets.states", len(self.states), f"gives {len(self.states)} states for "
                 f"targets.count = {self.count}")
        for k, s in enumerate(self.states):
            if len(s) != 4 or not all(math.isfinite(v) for v in s):
                fail(f"targets.states[{k}]", list(s), "must be [px, py, vx, vy], finite")
            if math.hypot(s[2], s[3]) > self.max_speed_m_s + 1e-9:
                fail(f"targets.states[{k}]", list(s),
                     f"speed exceeds targets.max_speed_m_s = {self.max_speed_m_s}")


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """The forward camera and its detector model.

    Attributes
    ----------
    preset : ``paper`` (ring sensor, one mixand) or ``forward-camera``.
    range_m : hard range cut-off, metres, in (0, 50].
    fov_deg : horizontal field of view, degrees (360 for the ring sensor), in [1, 360].
    sigma_m : standard deviation of each detector mixand, metres, in (0, 10].
    noise_range_m, noise_range_per_m, noise_bearing_rad : range-bearing
        measurement noise, std = noise_range_m + noise_range_per_m * range; each in [0, 1]
        (m, m/m, rad).
    clutter_rate : Poisson false alarms per scan in the field of view, in [0, 20], and at
        most 100 per planning step over the team (``robots.count * clutter_rate``).
    """

    preset: str = "paper"
    range_m: float = 1.8
    fov_deg: float = 360.0
    sigma_m: float = 0.6
    noise_range_m: float = 0.05
    noise_range_per_m: float = 0.02
    noise_bearing_rad: float = 0.02
    clutter_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.preset not in SENSOR_PRESETS:
            fail("sensor.preset", self.preset, f"must be one of {sorted(SENSOR_PRESETS)}")
        check_positive("sensor.range_m", self.range_m)
        check_number("sensor.fov_deg", self.fov_deg)
        check_positive("sensor.sigma_m", self.sigma_m)
        check_non_negative("sensor.noise_range_m", self.noise_range_m)
        check_non_negative("sensor.noise_range_per_m", self.noise_range_per_m)
        check_non_negative("sensor.noise_bearing_rad", self.noise_bearing_rad)
        check_non_negative("sensor.clutter_rate", self.clutter_rate)


SENSOR_PRESETS = ("paper", "forward-camera")


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Timing and parameters of the planner.

    Attributes
    ----------
    name : planner to run, a spec (:mod:`jet_mj.planning.registry`): a bundled name,
        ``jet`` (default), ``greedy-nbv``, ``lawnmower``, ``explore-then-track`` or
        ``placeholder`` (circles, for physics checks); ``package.module:ClassName``;
        or a name registered under the entry-point group ``jet_mj.planners``. The
        file is checked for the form; whether the spec imports is checked when the
        planner is built (:func:`jet_mj.planning.registry.resolve_planner`).
    dt_s : sensing and re-planning period, seconds, in (0, 2]; a multiple of
        ``physics.control_dt_s``, at most ``duration_s``, and the episode is at most 36000
        planning steps (``duration_s / dt_s``).
    horizon_s : NBV horizon ``T``, a positive multiple of ``dt_s``, seconds, in (0, 60] and
        at most 100 steps of ``dt_s``.
    alpha : chance-constraint level; the assigned robot sees its OI at ``t0 + T``
        with probability at least ``1 - alpha``.
    separation_m : NBV separation ``M`` between unassigned robots, metres, in (0, 50].
    chance_margin : JET plans its chance constraint at ``1 - alpha + chance_margin``, a
        constraint tightening that absorbs what the model leaves out (controller
        error, the bodies' keep-out, unmodelled OI accelerations); the guarantee and
        the horizon checks stay at ``1 - alpha``. 0 is the paper. The margin used is
        at most ``alpha / 2``, so the planned level stays below 1 whatever alpha is
        (``jet-mj calibrate`` sweeps alpha with the scenario's margin).
    nbv_lookahead_m : JET's NBV objective also rewards terminal points from which
        belief mass beyond the reachable set is close, through the detection
        probability blurred by ``N(0, L^2 I)`` with ``L`` this length, metres (module
        notes of :mod:`jet_mj.planning.nbv`, "Look-ahead"). 0 is the paper's purely
        terminal objective, under which an explorer with no mass in reach has a
        flat objective and idles. In [0, 50].
    path_accel_limit_m_s2 : JET's path OCP bounds each wheel's acceleration to this, at
        the rim, m/s^2, and starts from the odometry's wheel rates (module notes of
        :mod:`jet_mj.planning.path`, "Acceleration limit"). 0, the default, is the
        paper's kinematic unicycle; the robot model's motors give about 2.8 m/s^2. In [0, 50].
    path_lateral_accel_limit_m_s2 : and keeps its centripetal acceleration ``|v omega|``
        below this, m/s^2 (an inner wheel lifts from about 6 m/s^2). 0, the default,
        leaves turns to the wheel-rate bounds, which cap it at 1.7 m/s^2 at 1 m/s. In [0, 50].
    path_solver : how JET solves its path OCP every ``dt``: ``rti`` (the default), real-time
        iterations from the shifted previous solution, with IPOPT for cold starts and
        for steps whose KKT residual stays too large (:mod:`jet_mj.planning.rti`); or
        ``ipopt``, a converged interior-point solve every step.
    assignment_cost : the cost of JET's assignment edges: ``euclidean`` (the paper: the
        distance to the OI's expected position at ``t0 + T``) or ``detection`` (-ln of
        the best achievable detection probability, which accounts for the robot's
        and the OI's uncertainty; :func:`jet_mj.planning.assignment.assign`).
    """

    name: str = "jet"
    dt_s: float = 0.1
    horizon_s: float = 2.0
    alpha: float = 0.35
    separation_m: float = 2.0
    chance_margin: float = 0.0
    nbv_lookahead_m: float = 0.0
    path_accel_limit_m_s2: float = 0.0
    path_lateral_accel_limit_m_s2: float = 0.0
    path_solver: str = "rti"
    assignment_cost: str = "euclidean"

    def __post_init__(self) -> None:
        if not _is_planner_spec(self.name):
            close = difflib.get_close_matches(self.name, PLANNERS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            fail("planner.name", self.name, f"must be a planner name from {list(PLANNERS)}, "
                 "an entry-point name or package.module:ClassName" + hint)
        check_positive("planner.dt_s", self.dt_s)
        check_positive("planner.horizon_s", self.horizon_s)
        ratio = self.horizon_s / self.dt_s
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            fail("planner.horizon_s", self.horizon_s,
                 f"must be a positive multiple of planner.dt_s = {self.dt_s}")
        if round(ratio) > MAX_HORIZON_STEPS:
            fail("planner.horizon_s", self.horizon_s,
                 f"is {round(ratio)} steps of planner.dt_s = {self.dt_s}, more than "
                 f"{MAX_HORIZON_STEPS}")
        if not (isinstance(self.alpha, int | float) and 0.0 < self.alpha < 1.0):
            fail("planner.alpha", self.alpha, "must lie in the open interval (0, 1)")
        check_positive("planner.separation_m", self.separation_m)
        if not (isinstance(self.chance_margin, int | float)
                and 0.0 <= self.chance_margin < 1.0):
            fail("planner.chance_margin", self.chance_margin, "must lie in [0, 1)")
        check_non_negative("planner.nbv_lookahead_m", self.nbv_lookahead_m)
        check_non_negative("planner.path_accel_limit_m_s2", self.path_accel_limit_m_s2)
        check_non_negative("planner.path_lateral_accel_limit_m_s2",
                           self.path_lateral_accel_limit_m_s2)
        if self.path_solver not in PATH_SOLVERS:
            fail("planner.path_solver", self.path_solver, f"choose from {list(PATH_SOLVERS)}")
        if self.assignment_cost not in ASSIGNMENT_COSTS:
            fail("planner.assignment_cost", self.assignment_cost,
                 f"choose from {list(ASSIGNMENT_COSTS)}")

    @property
    def horizon_steps(self) -> int:
        """``K = T / dt``."""
        return int(round(self.horizon_s / self.dt_s))


ASSIGNMENT_COSTS = ("euclidean", "detection")
PATH_SOLVERS = ("rti", "ipopt")
PLANNERS = ("jet", "greedy-nbv", "lawnmower", "explore-then-track", "placeholder")
# The forms of a planner spec: ``package.module:Attr.ibute`` and an entry-point name.
_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_IMPORT_SPEC = re.compile(rf"{_IDENT}(\.{_IDENT})*:{_IDENT}(\.{_IDENT})*")
_ENTRY_POINT_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


def _is_planner_spec(name: str) -> bool:
    """Whether ``name`` has the form of a planner spec (bundled, import path, entry point)."""
    return name in PLANNERS or bool(_IMPORT_SPEC.fullmatch(name)
                                    or _ENTRY_POINT_NAME.fullmatch(name))


@dataclass(frozen=True, kw_only=True)
class PhysicsConfig:
    """MuJoCo integration settings.

    Attributes
    ----------
    sim_dt_s : MuJoCo time step, seconds, in [1e-4, 0.02]; ``planner.dt_s`` must be a
        multiple of it, and an episode is at most 1.8 million MuJoCo steps
        (``duration_s / sim_dt_s``: an hour at the default 2 ms).
    control_dt_s : trajectory-tracker period, seconds (a multiple of ``sim_dt_s``), in
        [1e-4, 0.5].
    """

    sim_dt_s: float = 0.002
    control_dt_s: float = 0.02

    def __post_init__(self) -> None:
        check_positive("physics.sim_dt_s", self.sim_dt_s)
        check_positive("physics.control_dt_s", self.control_dt_s)
        ratio = self.control_dt_s / self.sim_dt_s
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            fail("physics.control_dt_s", self.control_dt_s,
                 f"must be a positive multiple of physics.sim_dt_s = {self.sim_dt_s}")


@dataclass(frozen=True, kw_only=True)
class EstimationConfig:
    """What the team's estimators assume.

    Attributes
    ----------
    wheel_speed_noise_std_rad_s : std of each odometry wheel-speed reading, rad/s, in (0, 10].
    fix_std_m : std of each coordinate of a position fix, metres, in (0, 10].
    fix_rate_hz : position fixes per second (0: odometry only), in [0, 100].
    slip_noise_xy_m2_s, slip_noise_theta_rad2_s : white-noise intensities the
        EKF adds for what odometry misses (wheel slip, tyre compression), per
        axis, m^2/s and rad^2/s, each in [0, 1]; calibrated against MuJoCo
        (tests/test_estimation_physics.py).
    loss_threshold_m2 : a track whose position covariance has a spectral norm
        above this is lost (the paper's 0.27 m^2 "two sensor radii"), in (0, 100].
    loss_timeout_s : ... or when it has gone unseen this long, seconds, in (0, 3600].
    untracked_max_components : size of the untracked-OI mixture, an integer in [1, 256].
    untracked_diffusion_m2_s : random-walk variance rate of an untracked OI's
        position per axis, m^2/s (the belief has no velocity state), in [0, 10].
    track_walls : if true (default), each track's Kalman prediction is reflected
        at the arena walls (shrunk by ``targets.radius_m``), as the OIs bounce off
        them. False is the paper's unbounded constant-velocity model, whose tracks
        run on through a wall after a bounce, until a duplicate track is confirmed
        on the same OI (docs/studies.md, study 2). The planner's own predictions to
        the horizon end (assignment, NBV) stay unbounded either way.
    """

    wheel_speed_noise_std_rad_s: float = 0.2
    fix_std_m: float = 0.05
    fix_rate_hz: float = 5.0
    slip_noise_xy_m2_s: float = 1e-6
    slip_noise_theta_rad2_s: float = 1e-6
    loss_threshold_m2: float = 0.27
    loss_timeout_s: float = 10.0
    untracked_max_components: int = 64
    untracked_diffusion_m2_s: float = 0.1
    track_walls: bool = True

    def __post_init__(self) -> None:
        check_positive("estimation.wheel_speed_noise_std_rad_s", self.wheel_speed_noise_std_rad_s)
        check_positive("estimation.fix_std_m", self.fix_std_m)
        check_non_negative("estimation.fix_rate_hz", self.fix_rate_hz)
        check_non_negative("estimation.slip_noise_xy_m2_s", self.slip_noise_xy_m2_s)
        check_non_negative("estimation.slip_noise_theta_rad2_s", self.slip_noise_theta_rad2_s)
        check_positive("estimation.loss_threshold_m2", self.loss_threshold_m2)
        check_positive("estimation.loss_timeout_s", self.loss_timeout_s)
        check_number("estimation.untracked_max_components", self.untracked_max_components,
                     integer=True)
        check_non_negative("estimation.untracked_diffusion_m2_s", self.untracked_diffusion_m2_s)


@dataclass(frozen=True, kw_only=True)
class PriorComponent:
    """One Gaussian of a given untracked-OI prior (weights are normalised later).

    Attributes
    ----------
    weight : relative weight, in (0, 1e6].
    mean_m : (x, y) of its mean, metres, each in [-1000, 1000].
    cov_m2 : its 2x2 covariance, m^2: symmetric, eigenvalues in [1e-6, 1e4].
    """

    weight: float
    mean_m: tuple[float, float]
    cov_m2: tuple[tuple[float, float], tuple[float, float]]

    def __post_init__(self) -> None:
        check_positive("prior.components.weight", self.weight)
        check_number("prior.components.mean_m[0]", self.mean_m[0])
        check_number("prior.components.mean_m[1]", self.mean_m[1])
        cov = np.asarray(self.cov_m2, dtype=float)
        lo, hi = LIMITS["prior.components.cov_m2"]
        if cov.shape != (2, 2) or not np.all(np.abs(cov) <= hi) or \
                not np.allclose(cov, cov.T) or np.any(np.linalg.eigvalsh(cov) < lo):
            fail("prior.components.cov_m2", [list(r) for r in self.cov_m2],
                 f"must be a symmetric positive definite 2x2 matrix with eigenvalues in "
                 f"[{lo:g}, {hi:g}] m^2")


@dataclass(frozen=True, kw_only=True)
class PriorConfig:
    """The untracked-OI prior.

    Attributes
    ----------
    kind : ``uniform`` (over the free arena, away from the robots' start), or
        ``mixture`` (only the given components).
    exclusion_radius_m : for ``uniform``, no prior mass within this distance of a start pose,
        m, in [0, 50]; some of the arena must stay outside it.
    components : Gaussians of the prior (at most 256). With ``kind = "uniform"`` they are mixed
        with the uniform part, which keeps the weight ``uniform_weight`` (study 1's
        "nearly uniform except for a peak").
    uniform_weight : weight of the uniform part when components are given, in (0, 1].
    expected_count : prior expected number of OIs (the paper's m is unknown), at most 100;
        negative means "use targets.count".
    """

    kind: str = "uniform"
    exclusion_radius_m: float = 2.0
    components: tuple[PriorComponent, ...] = ()
    uniform_weight: float = 1.0
    expected_count: float = -1.0

    def __post_init__(self) -> None:
        if self.kind not in ("uniform", "mixture"):
            fail("prior.kind", self.kind, "must be 'uniform' or 'mixture'")
        check_non_negative("prior.exclusion_radius_m", self.exclusion_radius_m)
        check_number("prior.expected_count", self.expected_count)
        if len(self.components) > MAX_PRIOR_COMPONENTS:
            fail("prior.components", len(self.components),
                 f"at most {MAX_PRIOR_COMPONENTS} components")
        if not (0.0 < self.uniform_weight <= 1.0):
            fail("prior.uniform_weight", self.uniform_weight, "must lie in (0, 1]")
        if self.kind == "uniform" and self.components and self.uniform_weight == 1.0:
            fail("prior.uniform_weight", self.uniform_weight,
                 "must be below 1 when prior.components are given with kind = 'uniform'")
        if self.kind == "mixture" and not self.components:
            fail("prior.components", [], "prior.kind = 'mixture' needs at least one component")


FAULT_KINDS: dict[str, tuple[str, ...]] = {
    # kind -> its own fields (besides kind, start_s and duration_s)
    "sensor_dropout": ("robot",),
    "robot_failure": ("robot",),
    "solver_failure": ("solver",),
    "measurement_corruption": ("robot", "mode", "channel"),
    "target_burst": ("target", "factor"),
    "extra_targets": ("count",),
    "fix_loss": ("robot",),
    "odometry_bias": ("robot", "bias_rad_s"),
}
FAULT_ALL_ROBOTS = -1


@dataclass(frozen=True, kw_only=True)
class FaultConfig:
    """One injected fault, active on ``[start_s, start_s + duration_s)``.

    Each kind uses only its own fields (:data:`FAULT_KINDS`); giving another
    one a non-default value is an error. What each kind does, and its
    documented outcome, is in :mod:`jet_mj.faults` and ``tests/test_faults.py``.

    Attributes
    ----------
    kind : ``sensor_dropout``, ``robot_failure``, ``solver_failure``,
        ``measurement_corruption``, ``target_burst``, ``extra_targets``,
        ``fix_loss`` or ``odometry_bias``.
    start_s : when the fault starts, seconds of simulated time, in [0, 3600].
    duration_s : how long it lasts, seconds, in (0, 1e6] (it may outlast the episode).
    robot : the robot it hits; ``-1`` (all robots) only for
        ``measurement_corruption`` and ``fix_loss``.
    target : the OI of a ``target_burst``.
    factor : a ``target_burst`` OI moves at ``factor`` times its modelled speed, in (1, 100].
    mode : ``measurement_corruption`` values: ``nan``, ``inf`` or ``outlier``
        (finite, 1e3 to 1e6 m away).
    channel : what ``measurement_corruption`` corrupts: ``detections``
        (one extra corrupt detection per robot and step), ``fixes`` (every due
        position fix replaced) or ``both``.
    solver : which ``solver_failure`` solver fails: ``path``, ``nbv`` or ``both``.
    count : number of extra OIs of ``extra_targets``, in [1, 64]; they enter the
        arena at ``start_s`` and leave it at the end of the window. They must fit
        (``targets.count``).
    bias_rad_s : (left, right) bias added to the measured wheel speeds, rad/s, each in
        [-100, 100].

    A scenario has at most 64 faults.
    """

    kind: str = ""
    start_s: float = 0.0
    duration_s: float = 0.0
    robot: int = FAULT_ALL_ROBOTS
    target: int = -1
    factor: float = 3.0
    mode: str = "nan"
    channel: str = "both"
    solver: str = "both"
    count: int = 1
    bias_rad_s: tuple[float, float] = (0.0, 0.0)

    @property
    def end_s(self) -> float:
        """End of the window (exclusive), seconds."""
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        """Whether the fault is active at ``t_s`` (half-open window, 1 ns tolerance)."""
        return self.start_s - 1e-9 <= t_s < self.end_s - 1e-9


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """Everything that defines one episode. See the section classes for units.

    Attributes
    ----------
    name, description : free text (any Unicode; control characters are escaped when
        written back).
    seed : root seed, an integer >= 0.
    duration_s : simulated seconds, in (0, 3600], at least ``planner.dt_s``; at most 36000
        planning steps and 1.8 million MuJoCo steps.
    obstacles : at most 64 boxes.
    metrics : the parameters of the tracking metrics (GOSPA, OSPA, SIAP), which change
        what is reported and never the run (:class:`jet_mj.tracking_metrics.MetricsConfig`).
    """

    name: str = "custom"
    description: str = ""
    seed: int = 0
    duration_s: float = 30.0
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    obstacles: tuple[Obstacle, ...] = ()
    robots: RobotsConfig = field(default_factory=RobotsConfig)
    targets: TargetsConfig = field(default_factory=TargetsConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    estimation: EstimationConfig = field(default_factory=EstimationConfig)
    prior: PriorConfig = field(default_factory=PriorConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    faults: tuple[FaultConfig, ...] = ()


# ---------------------------------------------------------------------------
# Loading: dict -> dataclasses, with one-line errors naming the field
# ---------------------------------------------------------------------------

_SECTION_TYPES: dict[str, type] = {
    "arena": ArenaConfig,
    "robots": RobotsConfig,
    "targets": TargetsConfig,
    "sensor": SensorConfig,
    "planner": PlannerConfig,
    "physics": PhysicsConfig,
    "estimation": EstimationConfig,
    "prior": PriorConfig,
    "metrics": MetricsConfig,
}


def _type_name(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin is tuple:
        return "array"
    if dataclasses.is_dataclass(hint):
        return "table"
    return getattr(hint, "__name__", str(hint))


def _convert(value: Any, hint: Any, path: str) -> Any:
    """Convert a parsed TOML value to ``hint``, failing with the field path."""
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, Mapping):
            fail(path, value, "must be a table")
        return _build(hint, value, path)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            fail(path, value, f"must be an array, not {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{path}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            fail(path, list(value), f"must have exactly {len(args)} entries")
        return tuple(_convert(v, a, f"{path}[{k}]") for k, (v, a) in
                     enumerate(zip(value, args, strict=True)))
    if origin in (typing.Union, types.UnionType):
        raise TypeError(f"unsupported union hint at {path}")  # not used in the schema
    if hint is bool:
        if not isinstance(value, bool):
            fail(path, value, "must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(path, value, "must be an integer")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            fail(path, value, "must be a number")
        if not math.isfinite(value):
            fail(path, value, "must be finite")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            fail(path, value, "must be a string")
        if any(0xD800 <= ord(c) <= 0xDFFF for c in value):
            fail(path, value, "must be Unicode text (it holds a lone surrogate, as from "
                 "bytes that are not UTF-8)")
        return value
    raise TypeError(f"unsupported type hint {hint!r} at {path}")


def _build(cls: type, table: Mapping[str, Any], path: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in table.items():
        where = f"{path}.{key}" if path else key
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {names}"
            raise ScenarioError(f"{where}: unknown key{hint}")
        kwargs[key] = _convert(value, hints[key], where)
    try:
        return cls(**kwargs)
    except ScenarioError as exc:
        # Section validators name fields relative to the top level already.
        raise exc from None


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from a parsed TOML table."""
    scenario = _build(Scenario, data, "")
    _check_consistency(scenario)
    return scenario


def _check_consistency(s: Scenario) -> None:
    """Checks that span sections."""
    n, m = s.robots.count, s.targets.count
    if m > n and not s.targets.allow_more_than_robots:
        fail("targets.count", m, f"exceeds robots.count = {n}: the paper's assignment needs "
             "m <= n (set targets.allow_more_than_robots = true to run outside the guarantee)")
    steps = s.planner.dt_s / s.physics.control_dt_s
    if abs(steps - round(steps)) > 1e-6 or steps < 1 - 1e-9:
        fail("planner.dt_s", s.planner.dt_s,
             f"must be a multiple of physics.control_dt_s = {s.physics.control_dt_s}")
    check_positive("duration_s", s.duration_s)
    check_number("seed", s.seed, integer=True)
    check_budgets(s)
    margin = s.robots.footprint_radius_m
    for k, ob in enumerate(s.obstacles):
        lo = np.asarray(ob.center_m) - ob.half_size_m
        hi = np.asarray(ob.center_m) + ob.half_size_m
        xmin, xmax, ymin, ymax = s.arena.bounds
        if lo[0] < xmin or lo[1] < ymin or hi[0] > xmax or hi[1] > ymax:
            fail(f"obstacles[{k}].center_m", list(ob.center_m), "obstacle leaves the arena")
    poses = np.asarray(s.robots.poses, dtype=float).reshape(-1, 3)
    for k, p in enumerate(poses):
        where = f"robots.poses[{k}]"
        if not s.arena.contains(p[:2], margin):
            fail(where, p.tolist(), f"is outside the arena (or within the robot footprint "
                 f"{margin} m of a wall)")
        for j, ob in enumerate(s.obstacles):
            if ob.contains(p[:2], margin):
                fail(where, p.tolist(), f"is inside obstacles[{j}] (with the footprint margin)")
    for a in range(len(poses)):
        for b in range(a + 1, len(poses)):
            d = float(np.hypot(*(poses[a, :2] - poses[b, :2])))
            if d < 2 * margin:
                fail(f"robots.poses[{b}]", poses[b].tolist(),
                     f"is {d:.3f} m from robots.poses[{a}], closer than two footprint radii "
                     f"({2 * margin} m)")
    states = np.asarray(s.targets.states, dtype=float).reshape(-1, 4)
    radius = s.targets.radius_m
    for k, st in enumerate(states):
        where = f"targets.states[{k}]"
        if not s.arena.contains(st[:2], radius):
            fail(where, st.tolist(), "is outside the arena")
        for j, ob in enumerate(s.obstacles):
            if ob.contains(st[:2], radius):
                fail(where, st.tolist(), f"is inside obstacles[{j}]")
        for j in range(k):
            d = float(np.hypot(*(st[:2] - states[j, :2])))
            if d < 2 * radius:
                fail(where, st.tolist(), f"is {d:.3f} m from targets.states[{j}], closer than "
                     f"two OI radii ({2 * radius} m)")
        if s.targets.solid:
            for j, p in enumerate(poses):
                d = float(np.hypot(*(st[:2] - p[:2])))
                if d < radius + margin:
                    fail(where, st.tolist(), f"is {d:.3f} m from robots.poses[{j}]: inside "
                         f"the robot (radius {radius} m + footprint {margin} m)")
    _check_exclusion(s, poses)
    _check_faults(s)


def _check_exclusion(s: Scenario, poses: np.ndarray) -> None:
    """A ``uniform`` prior keeps some mass outside ``prior.exclusion_radius_m`` of the
    start poses: the cell centres of its lattice (about 1 m cells,
    :meth:`jet_mj.belief.untracked.UntrackedBelief.uniform_prior`) are not all excluded."""
    p = s.prior
    if p.kind != "uniform" or p.exclusion_radius_m <= 0 or not len(poses):
        return
    xmin, xmax, ymin, ymax = s.arena.bounds
    nx, ny = max(1, round(xmax - xmin)), max(1, round(ymax - ymin))
    gx = xmin + (xmax - xmin) / nx * (np.arange(nx) + 0.5)
    gy = ymin + (ymax - ymin) / ny * (np.arange(ny) + 0.5)
    cells = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    d = np.linalg.norm(cells[:, None] - poses[None, :, :2], axis=-1)
    if not np.any(np.all(d >= p.exclusion_radius_m, axis=1)):
        fail("prior.exclusion_radius_m", p.exclusion_radius_m,
             "excludes the whole arena around the start poses: no prior mass is left")


def _check_faults(s: Scenario) -> None:
    """The ``[[faults]]`` entries: kind, window and the kind's own fields."""
    n, m = s.robots.count, s.targets.count
    defaults = FaultConfig()
    if len(s.faults) > MAX_FAULTS:
        fail("faults", len(s.faults), f"at most {MAX_FAULTS} faults")
    for k, f in enumerate(s.faults):
        where = f"faults[{k}]"
        if f.kind not in FAULT_KINDS:
            close = difflib.get_close_matches(f.kind, list(FAULT_KINDS), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            fail(f"{where}.kind", f.kind, f"must be one of {list(FAULT_KINDS)}" + hint)
        check_non_negative(f"{where}.start_s", f.start_s)
        check_positive(f"{where}.duration_s", f.duration_s)
        own = FAULT_KINDS[f.kind]
        for name in ("robot", "target", "factor", "mode", "channel", "solver", "count",
                     "bias_rad_s"):
            if name not in own and getattr(f, name) != getattr(defaults, name):
                fail(f"{where}.{name}", getattr(f, name),
                     f"not used by kind {f.kind!r} (its fields: {list(own)})")
        if "robot" in own:
            all_ok = f.kind in ("measurement_corruption", "fix_loss")
            lo = FAULT_ALL_ROBOTS if all_ok else 0
            if not lo <= f.robot < n:
                span = "-1 (all) or " if all_ok else ""
                fail(f"{where}.robot", f.robot,
                     f"must be {span}a robot index in [0, {n}) (robots.count = {n})")
        if f.kind == "target_burst":
            if not 0 <= f.target < m:
                fail(f"{where}.target", f.target,
                     f"must be an OI index in [0, {m}) (targets.count = {m})")
            if not (math.isfinite(f.factor) and 1.0 < f.factor <= LIMITS["faults.factor"][1]):
                fail(f"{where}.factor", f.factor,
                     f"must be a finite number in (1, {LIMITS['faults.factor'][1]:g}]")
        if f.kind == "measurement_corruption":
            if f.mode not in ("nan", "inf", "outlier"):
                fail(f"{where}.mode", f.mode, "must be 'nan', 'inf' or 'outlier'")
            if f.channel not in ("detections", "fixes", "both"):
                fail(f"{where}.channel", f.channel,
                     "must be 'detections', 'fixes' or 'both'")
        if f.kind == "solver_failure" and f.solver not in ("path", "nbv", "both"):
            fail(f"{where}.solver", f.solver, "must be 'path', 'nbv' or 'both'")
        if f.kind == "extra_targets":
            check_number(f"{where}.count", f.count, integer=True)
        if f.kind == "odometry_bias":
            check_number(f"{where}.bias_rad_s[0]", f.bias_rad_s[0])
            check_number(f"{where}.bias_rad_s[1]", f.bias_rad_s[1])
            if not any(f.bias_rad_s):
                fail(f"{where}.bias_rad_s", list(f.bias_rad_s), "must not be all zero")
    check_extra_targets(s)

def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``--set key.path=value``; the value is read as a TOML value, else a string."""
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. planner.alpha=0.25")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ScenarioError(f"--set {text!r}: empty key")
    if len(key.split(".")) > MAX_NESTING:
        raise ScenarioError(f"--set {key[:40]!r}...: key nested deeper than {MAX_NESTING} "
                            "levels")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    except RecursionError:
        raise ScenarioError(f"--set {key}: value nested too deeply") from None
    check_nesting(f"--set {key}", value)
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``KEY=VALUE`` override applied."""
    import copy

    check_nesting("scenario", data)  # deepcopy recurses
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for part in parts[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ScenarioError(f"--set {text!r}: {part} is not a table")
            node = nxt
        node[parts[-1]] = value
    return out


def bundled_scenarios() -> dict[str, Path]:
    """Bundled scenario names and their files."""
    return {p.stem: p for p in sorted(scenarios_dir().glob("*.toml"))}


def read_scenario_table(name_or_path: str) -> dict[str, Any]:
    """Read a bundled scenario by name, or a TOML file by path, as a raw table."""
    bundled = bundled_scenarios()
    if name_or_path in bundled:
        path = bundled[name_or_path]
    else:
        path = Path(name_or_path)
        if not path.is_file():
            close = difflib.get_close_matches(name_or_path, list(bundled), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else \
                f"; bundled scenarios: {sorted(bundled)}"
            raise ScenarioError(f"scenario {name_or_path!r}: no such file or bundled scenario"
                                + hint)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start + 1} is "
                            f"0x{raw[exc.start]:02x}); TOML files are UTF-8") from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: tables and arrays nested too deeply") from None
    check_nesting(str(path), table)
    return table


def load_scenario(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Load, override and validate a scenario. Raises :class:`ScenarioError`."""
    table = read_scenario_table(name_or_path)
    if overrides:
        table = apply_overrides(table, overrides)
    return scenario_from_dict(table)


# ---------------------------------------------------------------------------
# Resolution: draw what the file leaves open, so the run is fully specified
# ---------------------------------------------------------------------------


def resolve(scenario: Scenario, rng: np.random.Generator, max_tries: int = 10_000) -> Scenario:
    """Fill in drawn robot poses and OI states.

    Robot positions are drawn uniformly over the free arena (footprint margin
    from walls and obstacles) with ``robots.min_spacing_m`` between them, and
    headings uniformly; OIs uniformly at least ``targets.min_robot_distance_m``
    from every robot, with a speed drawn from ``targets.initial_speed_m_s`` and
    a uniform direction. Raises :class:`ScenarioError` if the constraints
    cannot be met.
    """
    s = scenario
    robots, targets = s.robots, s.targets
    margin = robots.footprint_radius_m
    xmin, xmax, ymin, ymax = s.arena.bounds

    def free(xy: np.ndarray, pad: float) -> bool:
        return bool(s.arena.contains(xy, pad)) and not any(
            ob.contains(xy, pad) for ob in s.obstacles)

    given_ois = np.asarray(targets.states, dtype=float).reshape(-1, 4)[:, :2]

    def clear_of_ois(xy: np.ndarray) -> bool:  # a drawn robot never starts on a given OI
        return not targets.solid or not len(given_ois) or bool(np.all(
            np.hypot(*(given_ois - xy).T) >= margin + targets.radius_m))

    poses = [tuple(p) for p in robots.poses]
    if not poses:
        spacing = max(robots.min_spacing_m, 2 * margin)
        placed: list[np.ndarray] = []
        for _ in range(max_tries):
            xy = rng.uniform([xmin, ymin], [xmax, ymax])
            if free(xy, margin) and all(np.hypot(*(xy - q)) >= spacing for q in placed) \
                    and clear_of_ois(xy):
                placed.append(xy)
                if len(placed) == robots.count:
                    break
        if len(placed) < robots.count:
            fail("robots.min_spacing_m", robots.min_spacing_m,
                 f"cannot place {robots.count} robots this far apart in the free arena")
        poses = [(float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi)))
                 for p in placed]

    states = [tuple(st) for st in targets.states]
    if not states and targets.count:
        robot_xy = np.asarray(poses)[:, :2]
        # Never inside a robot, whatever min_robot_distance_m (a solid OI there is refused).
        keep_m = max(targets.min_robot_distance_m,
                     margin + targets.radius_m if targets.solid else 0.0)
        for _ in range(max_tries):
            xy = rng.uniform([xmin, ymin], [xmax, ymax])
            far = np.all(np.hypot(*(robot_xy - xy).T) >= keep_m)
            apart = all(np.hypot(xy[0] - q[0], xy[1] - q[1]) >= 2 * targets.radius_m + 0.1
                        for q in states)
            if free(xy, targets.radius_m + OI_PAD_M) and far and apart:
                # + 0.0 makes a -0.0 bound 0.0, which numpy's uniform refuses as high < low
                speed = rng.uniform(*(b + 0.0 for b in targets.initial_speed_m_s))
                heading = rng.uniform(-math.pi, math.pi)
                states.append((float(xy[0]), float(xy[1]), float(speed * math.cos(heading)),
                               float(speed * math.sin(heading))))
                if len(states) == targets.count:
                    break
        if len(states) < targets.count:
            fail("targets.min_robot_distance_m", targets.min_robot_distance_m,
                 f"cannot place {targets.count} OIs this far from the robots")
    resolved = dataclasses.replace(
        s,
        robots=dataclasses.replace(robots, poses=tuple(poses)),
        targets=dataclasses.replace(targets, states=tuple(states)),
    )
    _check_consistency(resolved)
    return resolved


# ---------------------------------------------------------------------------
# Dumping: the resolved scenario as TOML, which loads back to the same object
# ---------------------------------------------------------------------------


def to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as plain nested dicts/lists (for metrics and recordings)."""
    return dataclasses.asdict(scenario)


def scenario_difference(old: Scenario, new: Scenario) -> str | None:
    """The first field in which two scenarios differ, as ``path old, not new``, or None.

    Examples
    --------
    >>> scenario_difference(Scenario(duration_s=1.0), Scenario(duration_s=3.0))
    'duration_s 1.0, not 3.0'
    """
    def flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in d.items():
            where = f"{prefix}{k}"
            out.update(flat(v, where + ".") if isinstance(v, Mapping) else {where: v})
        return out

    a, b = flat(to_dict(old)), flat(to_dict(new))
    for key in [*a, *(k for k in b if k not in a)]:
        if a.get(key) != b.get(key):
            return f"{key} {a.get(key)!r}, not {b.get(key)!r}"
    return None


def scenario_from_toml(text: str, where: str) -> Scenario:
    """A scenario from TOML text (a stored snapshot); errors name ``where``."""
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{where}: tables and arrays nested too deeply") from None
    check_nesting(where, table)
    return scenario_from_dict(table)


def dump_scenario(scenario: Scenario) -> str:
    """TOML text for ``scenario``; :func:`scenario_from_dict` of it gives it back."""
    lines = [f"# jet-mj scenario (schema {SCHEMA_VERSION})"]
    lines += table_lines(scenario)
    for section in _SECTION_TYPES:
        sub = getattr(scenario, section)
        lines += ["", f"[{section}]"] + table_lines(sub)
        if section == "prior":
            for comp in sub.components:
                lines += ["", "[[prior.components]]"] + table_lines(comp)
    for ob in scenario.obstacles:
        lines += ["", "[[obstacles]]"] + table_lines(ob)
    for fault in scenario.faults:
        own = ("kind", "start_s", "duration_s", *FAULT_KINDS.get(fault.kind, ()))
        lines += ["", "[[faults]]"] + [line for line in table_lines(fault)
                                       if line.split(" = ", 1)[0] in own]
    return "\n".join(lines) + "\n"
