"""Fault injection: the schedule of a scenario's ``[[faults]]`` and what each does.

A scenario lists faults (:class:`~jet_mj.scenario.FaultConfig`), each active
on ``[start_s, start_s + duration_s)``. Every planning step the episode asks
:meth:`FaultSchedule.at` what is faulty now (an :class:`ActiveFaults`) and
applies it at the one place each fault lives:

==========================  ==============================================================
kind                        effect
==========================  ==============================================================
``sensor_dropout``          robot ``k``'s scans are discarded; the belief is told that
                            ``k`` did not look (no negative update, no missed scan)
``robot_failure``           ``k``'s wheel commands are zero (it brakes and stays put, a
                            physical obstacle); the planner gets ``robot_active[k] =
                            False``. Its camera and odometry keep working (combine with
                            ``sensor_dropout`` for a robot that is dead altogether)
``solver_failure``          the planner is told to force its path and/or NBV solves to
                            fail (``PlanningInfo.forced_solver_failures``)
``measurement_corruption``  NaN, inf or far-out-of-range values: one extra detection per
                            robot and step, and/or every due position fix replaced
``target_burst``            OI ``j`` is commanded ``factor`` times the model's velocity
``extra_targets``           ``count`` more OIs enter the arena at ``start_s`` (drawn free
                            positions) and leave it at the end; the team is not told
``fix_loss``                robot ``k``'s position fixes do not arrive
``odometry_bias``           ``bias_rad_s`` is added to ``k``'s measured wheel speeds
==========================  ==============================================================

Everything random (corrupt values, where extra OIs enter) is drawn from the
episode's ``faults`` stream, the last of the episode's streams, so a scenario
without faults draws the same numbers as if faults did not exist. The schedule
also keeps per-fault counters, reported in ``metrics.json`` under ``faults``
(:meth:`FaultSchedule.report`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from jet_mj.scenario import FAULT_ALL_ROBOTS, FAULT_KINDS, FaultConfig, Scenario

# Outliers lie this far (uniformly drawn, m) from where the real value would be.
OUTLIER_RANGE_M = (1e3, 1e6)
# Where extra OIs wait outside the arena before they enter and after they leave, m
# beyond the +x wall (and 1 m apart in y, so parked OIs never touch).
PARKING_OFFSET_M = 50.0


@dataclass(frozen=True, kw_only=True)
class Corruption:
    """One active ``measurement_corruption``: which robots, which values, which channel.

    Attributes
    ----------
    fault : index of the fault in ``scenario.faults``.
    robots : (n,) bool, the robots whose measurements are corrupted.
    mode : ``nan``, ``inf`` or ``outlier``.
    detections, fixes : whether detections / position fixes are corrupted.
    """

    fault: int
    robots: np.ndarray
    mode: str
    detections: bool
    fixes: bool


@dataclass(frozen=True, kw_only=True)
class ActiveFaults:
    """What is faulty at one planning step.

    Attributes
    ----------
    t_s : the step's time, s.
    labels : one short description per active fault (for the recording).
    sensing : (n,) False where a robot's camera is out.
    motors : (n,) False where a robot's motors have failed.
    fixes : (n,) False where a robot's position fixes are lost.
    wheel_bias_rad_s : (n, 2) bias added to the measured (left, right) wheel speeds.
    forced_solver_failures : ``"path"`` and/or ``"nbv"``.
    corruptions : active measurement corruptions.
    speed_factor : (m_total,) velocity multiplier per OI (1 without a burst).
    present : (m_total,) False for extra OIs outside their window (parked).
    """

    t_s: float
    labels: tuple[str, ...]
    sensing: np.ndarray
    motors: np.ndarray
    fixes: np.ndarray
    wheel_bias_rad_s: np.ndarray
    forced_solver_failures: frozenset[str]
    corruptions: tuple[Corruption, ...]
    speed_factor: np.ndarray
    present: np.ndarray

    @property
    def any(self) -> bool:
        """Whether any fault is active."""
        return bool(self.labels)

    @property
    def moves_targets(self) -> bool:
        """Whether the OI commands must be changed (a burst, or parked extra OIs)."""
        return bool(np.any(self.speed_factor != 1.0) or not np.all(self.present))


def _robots(fault: FaultConfig, n: int) -> np.ndarray:
    mask = np.zeros(n, dtype=bool)
    if fault.robot == FAULT_ALL_ROBOTS:
        mask[:] = True
    else:
        mask[fault.robot] = True
    return mask


def fault_label(fault: FaultConfig) -> str:
    """``kind`` plus its own fields, e.g. ``sensor_dropout robot=1``."""
    fields = " ".join(f"{name}={getattr(fault, name)}" for name in FAULT_KINDS[fault.kind])
    return f"{fault.kind} {fields}".strip()


class FaultSchedule:
    """The faults of a scenario over an episode, and their counters.

    Parameters
    ----------
    scenario : a resolved scenario (its ``faults`` already validated).
    rng : the episode's ``faults`` stream.
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.faults = tuple(scenario.faults)
        self.rng = rng
        self.n = scenario.robots.count
        self.m = scenario.targets.count
        # Extra OIs take indices m, m + 1, ... in fault order.
        self.extra_slots: dict[int, range] = {}
        first = self.m
        for k, f in enumerate(self.faults):
            if f.kind == "extra_targets":
                self.extra_slots[k] = range(first, first + f.count)
                first += f.count
        self.m_total = first
        self.counters: list[dict[str, Any]] = [self._initial_counters(f) for f in self.faults]
        self._present = np.ones(self.m_total, dtype=bool)
        self._present[self.m:] = False  # extra OIs start parked

    @staticmethod
    def _initial_counters(fault: FaultConfig) -> dict[str, Any]:
        out: dict[str, Any] = {"active_steps": 0}
        out.update({
            "sensor_dropout": {"detections_dropped": 0},
            "robot_failure": {"tracks_orphaned": 0, "tracks_reassigned": 0,
                              "reassign_delay_s_max": None},
            "solver_failure": {"forced_failures": 0},
            "measurement_corruption": {"injected_detections": 0, "injected_fixes": 0},
            "target_burst": {"track_lost_s": None, "refound_s": None},
            "extra_targets": {"entered_s": None, "left_s": None},
            "fix_loss": {"fixes_dropped": 0},
            "odometry_bias": {"localization_error_max_m": 0.0},
        }[fault.kind])
        return out

    # -- the schedule -------------------------------------------------------------

    def at(self, t_s: float) -> ActiveFaults:
        """What is faulty at ``t_s``; counts one active step for each active fault."""
        n = self.n
        sensing, motors, fixes = (np.ones(n, dtype=bool) for _ in range(3))
        bias = np.zeros((n, 2))
        solvers: set[str] = set()
        corruptions: list[Corruption] = []
        factor = np.ones(self.m_total)
        present = np.ones(self.m_total, dtype=bool)
        present[self.m:] = False
        labels: list[str] = []
        for k, f in enumerate(self.faults):
            if not f.active(t_s):
                continue
            labels.append(fault_label(f))
            self.counters[k]["active_steps"] += 1
            if f.kind == "sensor_dropout":
                sensing &= ~_robots(f, n)
            elif f.kind == "robot_failure":
                motors &= ~_robots(f, n)
            elif f.kind == "fix_loss":
                fixes &= ~_robots(f, n)
            elif f.kind == "odometry_bias":
                bias[_robots(f, n)] += np.asarray(f.bias_rad_s, dtype=float)
            elif f.kind == "solver_failure":
                solvers |= {"path", "nbv"} if f.solver == "both" else {f.solver}
            elif f.kind == "measurement_corruption":
                corruptions.append(Corruption(
                    fault=k, robots=_robots(f, n), mode=f.mode,
                    detections=f.channel in ("detections", "both"),
                    fixes=f.channel in ("fixes", "both")))
            elif f.kind == "target_burst":
                factor[f.target] *= f.factor
            elif f.kind == "extra_targets":
                present[list(self.extra_slots[k])] = True
        return ActiveFaults(t_s=t_s, labels=tuple(labels), sensing=sensing, motors=motors,
                            fixes=fixes, wheel_bias_rad_s=bias,
                            forced_solver_failures=frozenset(solvers),
                            corruptions=tuple(corruptions), speed_factor=factor,
                            present=present)

    # -- extra OIs ----------------------------------------------------------------

    def parking_state(self, j: int) -> np.ndarray:
        """Where extra OI ``j`` waits outside the arena (px, py, 0, 0)."""
        xmax = self.scenario.arena.bounds[1]
        return np.array([xmax + PARKING_OFFSET_M, float(j - self.m), 0.0, 0.0])

    def changes(self, active: ActiveFaults) -> tuple[list[int], list[int]]:
        """Extra OIs that enter and that leave at this step (indices into the world's OIs)."""
        enter = [int(j) for j in np.flatnonzero(active.present & ~self._present)]
        leave = [int(j) for j in np.flatnonzero(~active.present & self._present)]
        self._present = active.present.copy()
        for k, slots in self.extra_slots.items():
            c = self.counters[k]
            if c["entered_s"] is None and any(j in enter for j in slots):
                c["entered_s"] = active.t_s
            if c["left_s"] is None and any(j in leave for j in slots):
                c["left_s"] = active.t_s
        return enter, leave

    def entry_state(self, robot_xy: np.ndarray, others_xy: np.ndarray) -> np.ndarray:
        """A drawn (px, py, vx, vy) for an extra OI entering the arena.

        Uniform over the free arena, ``targets.min_robot_distance_m`` from
        every robot (halved until a place is found) and clear of the other
        OIs; speed from ``targets.initial_speed_m_s``, uniform heading.
        """
        s, t = self.scenario, self.scenario.targets
        xmin, xmax, ymin, ymax = s.arena.bounds
        pad = t.radius_m + 0.05
        keep_m = t.min_robot_distance_m
        for attempt in range(10_000):
            if attempt and attempt % 1000 == 0:
                keep_m /= 2.0
            xy = self.rng.uniform([xmin, ymin], [xmax, ymax])
            free = bool(s.arena.contains(xy, pad)) and not any(
                ob.contains(xy, pad) for ob in s.obstacles)
            far = np.all(np.hypot(*(np.asarray(robot_xy) - xy).T)
                         >= max(keep_m, s.robots.footprint_radius_m + pad))
            apart = np.all(np.hypot(*(np.asarray(others_xy).reshape(-1, 2) - xy).T)
                           >= 2 * t.radius_m + 0.1)
            if free and far and apart:
                speed = self.rng.uniform(*t.initial_speed_m_s)
                heading = self.rng.uniform(-math.pi, math.pi)
                return np.array([xy[0], xy[1], speed * math.cos(heading),
                                 speed * math.sin(heading)])
        raise RuntimeError("extra_targets: no free place for an extra OI in the arena")

    # -- measurement corruption --------------------------------------------------------

    def _bad_vector(self, mode: str, near: np.ndarray) -> np.ndarray:
        """A corrupt 2-vector: NaN or inf in one or both coordinates, or a far outlier."""
        if mode == "outlier":
            angle = self.rng.uniform(-math.pi, math.pi)
            dist = self.rng.uniform(*OUTLIER_RANGE_M)
            return np.asarray(near, float) + dist * np.array([math.cos(angle), math.sin(angle)])
        bad = math.nan if mode == "nan" else math.inf * (1 if self.rng.random() < 0.5 else -1)
        out = np.asarray(near, dtype=float).copy()
        which = int(self.rng.integers(3))  # x, y or both
        out[[0] if which == 0 else [1] if which == 1 else [0, 1]] = bad
        return out

    def corrupt_detections(self, active: ActiveFaults, template_cov_m2: np.ndarray
                           ) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """One corrupt ``(robot, z_rel_m, cov_rel_m2)`` per corrupted robot, counted.

        For ``nan`` and ``inf`` a third of the draws corrupt the covariance
        instead of the position (a real sensor can return either).
        """
        out = []
        for c in active.corruptions:
            if not c.detections:
                continue
            for i in np.flatnonzero(c.robots):
                z = self._bad_vector(c.mode, np.array([1.0, 0.0]))
                cov = np.array(template_cov_m2, dtype=float)
                if c.mode != "outlier" and self.rng.random() < 1.0 / 3.0:
                    z = np.array([1.0, 0.0])
                    cov[0, 0] = math.nan if c.mode == "nan" else math.inf
                out.append((int(i), z, cov))
                self.counters[c.fault]["injected_detections"] += 1
        return out

    def corrupt_fixes(self, active: ActiveFaults, fixes_xy_m: np.ndarray) -> np.ndarray:
        """The due fixes (n, 2) with the corrupted robots' rows replaced, counted.

        Only fixes that arrive (``active.fixes``) are corrupted.
        """
        out = np.array(fixes_xy_m, dtype=float)
        for c in active.corruptions:
            if not c.fixes:
                continue
            for i in np.flatnonzero(c.robots & active.fixes):
                out[i] = self._bad_vector(c.mode, out[i])
                self.counters[c.fault]["injected_fixes"] += 1
        return out

    # -- bookkeeping -------------------------------------------------------------------

    def count(self, kind: str, counter: str, amount: float, *, t_s: float,
              robots: np.ndarray | None = None) -> None:
        """Add ``amount`` to ``counter`` of every ``kind`` fault active at ``t_s``.

        With ``robots`` (n,) bool, only faults whose robot is among them.
        """
        for k, f in enumerate(self.faults):
            if f.kind != kind or not f.active(t_s):
                continue
            if robots is not None and not np.any(_robots(f, self.n) & robots):
                continue
            self.counters[k][counter] += amount

    def reassignment(self, t_s: float, previous: Mapping[int, int] | None,
                     assignment: Mapping[int, int], track_ids: set[int]) -> None:
        """Follow the tracks a failed robot was serving until another robot takes them.

        At a ``robot_failure``'s first step the tracks its robot was assigned
        to in the previous plan are *orphaned*; each counts as reassigned (with
        its delay) at the first step at which another robot is assigned to it.
        Orphans that are lost before that are never counted as reassigned.
        """
        for k, f in enumerate(self.faults):
            if f.kind != "robot_failure" or not f.active(t_s):
                continue
            c = self.counters[k]
            if "_orphans" not in c:
                c["_orphans"] = {tid for r, tid in (previous or {}).items() if r == f.robot}
                c["tracks_orphaned"] = len(c["_orphans"])
            served = {tid for r, tid in assignment.items() if r != f.robot}
            for tid in sorted(c["_orphans"] & served & track_ids):
                c["_orphans"].discard(tid)
                c["tracks_reassigned"] += 1
                delay = round(t_s - f.start_s, 9)
                best = c["reassign_delay_s_max"]
                c["reassign_delay_s_max"] = delay if best is None else max(best, delay)

    def localization_error(self, t_s: float, error_m: np.ndarray) -> None:
        """Largest position error (n,) of each ``odometry_bias`` robot during its window."""
        for k, f in enumerate(self.faults):
            if f.kind == "odometry_bias" and f.active(t_s):
                worst = float(np.max(np.asarray(error_m)[_robots(f, self.n)]))
                c = self.counters[k]
                c["localization_error_max_m"] = max(c["localization_error_max_m"], worst)

    def burst_outcome(self, oi_events: list[tuple[float, int, str]]) -> None:
        """For each ``target_burst``: when a track on its OI was first lost after the
        burst began, and when the OI was confirmed again after that.

        ``oi_events`` are ``(t_s, true OI index, "confirmed" | "lost")`` from the
        metrics (the only place that knows which OI a track was on).
        """
        for k, f in enumerate(self.faults):
            if f.kind != "target_burst":
                continue
            c = self.counters[k]
            for t_s, j, what in oi_events:
                if j != f.target or t_s < f.start_s - 1e-9:
                    continue
                if what == "lost" and c["track_lost_s"] is None:
                    c["track_lost_s"] = t_s
                elif (what == "confirmed" and c["track_lost_s"] is not None
                      and c["refound_s"] is None and t_s >= c["track_lost_s"]):
                    c["refound_s"] = t_s

    def report(self) -> list[dict[str, Any]]:
        """One entry per fault: kind, window, its own fields and its counters."""
        out = []
        for f, c in zip(self.faults, self.counters, strict=True):
            entry: dict[str, Any] = {"kind": f.kind, "start_s": f.start_s,
                                     "duration_s": f.duration_s}
            for name in FAULT_KINDS[f.kind]:
                value = getattr(f, name)
                entry[name] = list(value) if isinstance(value, tuple) else value
            entry.update({key: v for key, v in c.items() if not key.startswith("_")})
            out.append(entry)
        return out


def world_scenario(scenario: Scenario, schedule: FaultSchedule) -> Scenario:
    """The scenario the physics is built from: with the extra OIs as OI bodies.

    The extra OIs start at copies of an in-arena state (the world refuses
    states outside the arena) and are parked before the first step. The
    team's belief and planner keep the original scenario (they are not told).
    """
    extra = schedule.m_total - schedule.m
    if extra == 0:
        return scenario
    t = scenario.targets
    states = np.asarray(t.states, dtype=float).reshape(-1, 4)
    if len(states):
        base = tuple(float(v) for v in states[0])
    else:
        base = (0.0, 0.0, 0.0, 0.0)
    return dataclasses.replace(scenario, targets=dataclasses.replace(
        t, count=schedule.m_total, allow_more_than_robots=True,
        states=tuple(t.states) + (base,) * extra))


__all__ = ["ActiveFaults", "Corruption", "FaultSchedule", "fault_label", "world_scenario"]
