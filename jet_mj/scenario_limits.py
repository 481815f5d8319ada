"""The numeric bounds of a scenario: every field's range, and budgets over several fields.

:data:`LIMITS` gives the accepted range of each numeric field, and the ``MAX_*``
budgets bound the work a whole scenario asks for (planning steps, MuJoCo steps,
horizon steps, prior components, OIs at once, obstacles, false alarms, faults).
:func:`check_number` is the one range check of the schema; :func:`check_budgets`
and :func:`check_extra_targets` check the budgets of a built
:class:`jet_mj.scenario.Scenario`. Together they keep every accepted scenario to
bounded time and memory.

:class:`ScenarioError` lives here, below :mod:`jet_mj.scenario`, so that every
scenario module raises it; :func:`fail` raises it with the field path and the bad
value. This module imports nothing of :mod:`jet_mj.scenario`: the budget checks
read the scenario they are given.
"""

from __future__ import annotations

import math
import re
import typing
from typing import Any


class ScenarioError(ValueError):
    """A scenario field is missing, malformed or out of range.

    The message names the field path (``planner.alpha``) and the bad value.
    """


def fail(path: str, value: Any, why: str) -> typing.NoReturn:
    """Raise :class:`ScenarioError`: ``path = value: why``."""
    raise ScenarioError(f"{path} = {value!r}: {why}")


#: The accepted range of every numeric field, inclusive, by its path without
#: indices (``faults[2].start_s`` is ``faults.start_s``). Each range is what a
#: person would expect of a small indoor testbed, and together with the budgets
#: below it keeps every accepted scenario to bounded time and memory (a 50 m
#: arena is a 2500-cell prior lattice; a 1e6 m one would be 1e12). The section
#: docstrings repeat them beside each field.
LIMITS: dict[str, tuple[float, float]] = {
    "duration_s": (0.0, 3600.0),
    "seed": (0, 2**63 - 1),
    "arena.size_m": (1.0, 50.0),
    "arena.wall_height_m": (0.0, 5.0),
    "arena.wall_thickness_m": (0.0, 2.0),
    "obstacles.center_m": (-25.0, 25.0),
    "obstacles.half_size_m": (0.0, 25.0),
    "robots.count": (1, 32),
    "robots.poses.theta": (-2 * math.pi, 2 * math.pi),
    "robots.min_spacing_m": (0.0, 50.0),
    "robots.max_speed_m_s": (0.0, 5.0),
    "robots.wheel_radius_m": (0.005, 0.5),
    "robots.track_width_m": (0.05, 2.0),
    "robots.footprint_radius_m": (0.05, 2.0),
    "robots.guard_clearance_m": (0.0, 2.0),
    "robots.guard_braking_distance_m": (0.0, 10.0),
    "targets.count": (0, 64),
    "targets.initial_speed_m_s": (0.0, 5.0),
    "targets.accel_noise_q": (0.0, 10.0),
    "targets.max_speed_m_s": (0.0, 5.0),
    "targets.radius_m": (0.01, 2.0),
    "targets.min_robot_distance_m": (0.0, 50.0),
    "sensor.range_m": (0.0, 50.0),
    "sensor.fov_deg": (1.0, 360.0),
    "sensor.sigma_m": (0.0, 10.0),
    "sensor.noise_range_m": (0.0, 1.0),
    "sensor.noise_range_per_m": (0.0, 1.0),
    "sensor.noise_bearing_rad": (0.0, 1.0),
    "sensor.clutter_rate": (0.0, 20.0),
    "planner.dt_s": (0.0, 2.0),
    "planner.horizon_s": (0.0, 60.0),
    "planner.separation_m": (0.0, 50.0),
    "planner.nbv_lookahead_m": (0.0, 50.0),
    "planner.path_accel_limit_m_s2": (0.0, 50.0),
    "planner.path_lateral_accel_limit_m_s2": (0.0, 50.0),
    "physics.sim_dt_s": (1e-4, 0.02),
    "physics.control_dt_s": (1e-4, 0.5),
    "estimation.wheel_speed_noise_std_rad_s": (0.0, 10.0),
    "estimation.fix_std_m": (0.0, 10.0),
    "estimation.fix_rate_hz": (0.0, 100.0),
    "estimation.slip_noise_xy_m2_s": (0.0, 1.0),
    "estimation.slip_noise_theta_rad2_s": (0.0, 1.0),
    "estimation.loss_threshold_m2": (0.0, 100.0),
    "estimation.loss_timeout_s": (0.0, 3600.0),
    "estimation.untracked_max_components": (1, 256),
    "estimation.untracked_diffusion_m2_s": (0.0, 10.0),
    "prior.exclusion_radius_m": (0.0, 50.0),
    "prior.expected_count": (-1e6, 100.0),
    "prior.components.weight": (0.0, 1e6),
    "prior.components.mean_m": (-1e3, 1e3),
    "prior.components.cov_m2": (1e-6, 1e4),
    "metrics.gospa_c_m": (0.0, 50.0),
    "metrics.gospa_p": (1.0, 10.0),
    "metrics.gospa_alpha": (0.0, 2.0),
    "metrics.ospa_c_m": (0.0, 50.0),
    "metrics.ospa_p": (1.0, 10.0),
    "metrics.siap_association_m": (0.0, 50.0),
    "faults.start_s": (0.0, 3600.0),
    "faults.duration_s": (0.0, 1e6),
    "faults.factor": (1.0, 100.0),
    "faults.count": (1, 64),
    "faults.bias_rad_s": (-100.0, 100.0),
}

#: Budgets over several fields: the number of planning steps (duration_s / dt_s),
#: of MuJoCo steps (duration_s / sim_dt_s), the horizon's steps (horizon_s / dt_s),
#: the prior's components, the OIs at once (targets.count and every
#: extra_targets), the obstacles, and the false alarms per planning step
#: (robots.count * sensor.clutter_rate).
MAX_PLANNING_STEPS = 36_000
MAX_PHYSICS_STEPS = 1_800_000
MAX_HORIZON_STEPS = 100
MAX_PRIOR_COMPONENTS = 256
MAX_TARGETS_AT_ONCE = 64
MAX_OBSTACLES = 64
MAX_CLUTTER_PER_STEP = 100.0
MAX_FAULTS = 64
# The free floor an OI needs around it when placed (resolve, faults.entry_state).
OI_PAD_M = 0.05


def field_limits(path: str) -> tuple[float, float]:
    """The :data:`LIMITS` of ``path`` (indices dropped), unbounded for a field not listed."""
    return LIMITS.get(re.sub(r"\[\d+\]", "", path), (-math.inf, math.inf))


def check_number(path: str, value: Any, *, positive: bool = False,
                 integer: bool = False) -> None:
    """The one range check of the schema: ``value`` is a finite number (an integer if
    ``integer``) within the :data:`LIMITS` of ``path``, and above 0 if ``positive``.
    Fails with the path, the value and the range."""
    lo, hi = field_limits(path)
    if integer:
        if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
            fail(path, value, f"must be an integer in [{lo}, {hi}]")
        return
    strict = positive and lo <= 0.0
    lo = max(lo, 0.0) if positive else lo
    ok = (isinstance(value, int | float) and not isinstance(value, bool)
          and math.isfinite(value) and (value > lo if strict else value >= lo) and value <= hi)
    if not ok:
        fail(path, value, f"must be a finite number in {'(' if strict else '['}{lo:g}, "
             f"{hi:g}]")


def check_positive(path: str, value: float) -> None:
    """Above 0, within :data:`LIMITS`."""
    check_number(path, value, positive=True)


def check_non_negative(path: str, value: float) -> None:
    """At least 0 (the fields using it have a low limit of 0), within :data:`LIMITS`."""
    check_number(path, value)


def check_budgets(s: Any) -> None:
    """The budgets of :data:`MAX_PLANNING_STEPS` and the others: every accepted scenario
    runs to its end in bounded time and memory. ``s`` is the
    :class:`jet_mj.scenario.Scenario` being validated."""
    dt = s.planner.dt_s
    if s.duration_s < dt - 1e-9:
        fail("duration_s", s.duration_s, f"is shorter than planner.dt_s = {dt}: no planning "
             "step would run")
    if s.duration_s / dt > MAX_PLANNING_STEPS:
        fail("duration_s", s.duration_s, f"is {s.duration_s / dt:.0f} steps of planner.dt_s "
             f"= {dt}, more than {MAX_PLANNING_STEPS}")
    physics_steps = s.duration_s / s.physics.sim_dt_s
    if physics_steps > MAX_PHYSICS_STEPS:
        fail("duration_s", s.duration_s, f"with physics.sim_dt_s = {s.physics.sim_dt_s} is "
             f"{physics_steps:.0f} MuJoCo steps, more than {MAX_PHYSICS_STEPS}")
    if len(s.obstacles) > MAX_OBSTACLES:
        fail("obstacles", len(s.obstacles), f"at most {MAX_OBSTACLES} obstacles")
    clutter = s.robots.count * s.sensor.clutter_rate
    if clutter > MAX_CLUTTER_PER_STEP:
        fail("sensor.clutter_rate", s.sensor.clutter_rate,
             f"gives {clutter:g} false alarms per step over robots.count = {s.robots.count}, "
             f"more than {MAX_CLUTTER_PER_STEP:g}")
    t = s.targets
    half = min(s.arena.size_m) / 2.0
    if t.count and t.radius_m + OI_PAD_M >= half:
        fail("targets.radius_m", t.radius_m, f"leaves no room for an OI in the arena "
             f"(half the smaller side is {half:g} m)")


def check_extra_targets(s: Any) -> None:
    """``extra_targets`` enter mid-run (:meth:`jet_mj.faults.FaultSchedule.entry_state`),
    so they must fit for sure: at most :data:`MAX_TARGETS_AT_ONCE` OIs at once, and the
    floor their centres may take is at least twice what the other OIs and the robots
    keep from a new one (then each random try succeeds with probability above 1/2)."""
    t = s.targets
    extras = [(k, f) for k, f in enumerate(s.faults) if f.kind == "extra_targets"]
    if not extras:
        return
    at_once = t.count + sum(f.count for _, f in extras)
    where, value = f"faults[{extras[-1][0]}].count", extras[-1][1].count
    if at_once > MAX_TARGETS_AT_ONCE:
        fail(where, value, f"makes {at_once} OIs at once, more than {MAX_TARGETS_AT_ONCE}")
    pad = t.radius_m + OI_PAD_M
    width, height = s.arena.size_m
    floor = max(0.0, width - 2 * pad) * max(0.0, height - 2 * pad)
    floor -= sum(4 * (ob.half_size_m[0] + pad) * (ob.half_size_m[1] + pad) for ob in s.obstacles)
    kept = (at_once - 1) * math.pi * (2 * pad) ** 2 + \
        s.robots.count * math.pi * (s.robots.footprint_radius_m + pad) ** 2
    if kept > floor / 2.0:
        fail(where, value, f"{at_once} OIs of targets.radius_m = {t.radius_m} and "
             f"{s.robots.count} robots do not fit: they keep {kept:.1f} m^2 of the "
             f"{max(floor, 0.0):.1f} m^2 an OI may enter, more than half")
