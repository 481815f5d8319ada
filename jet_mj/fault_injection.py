"""Fault injection as a component of the episode step.

An :class:`~jet_mj.episode.Episode` calls its injector at the named points of
every step, always, in this order:

==================  ======================================================================
point               what a :class:`ScheduledFaults` injector does there
==================  ======================================================================
``begin``           asks the :class:`~jet_mj.faults.FaultSchedule` what is active now
``targets``         moves extra OIs in or out, multiplies burst OIs' velocities
``sensing``         drops the scans of robots whose camera is out (``sensor_dropout``)
``fixes``           drops lost position fixes (``fix_loss``), corrupts the due ones
``measurements``    adds corrupt detections (``measurement_corruption``)
``estimated``       follows each ``odometry_bias`` robot's position error
``planning``        tells the planner which robots can move and which solves must fail
``planned``         counts forced solver failures and follows orphaned tracks
``motors``          zeroes the wheel commands of failed robots (``robot_failure``)
``odometry``        adds the wheel-speed bias (``odometry_bias``)
==================  ======================================================================

:class:`FaultInjector` itself, the injector of a scenario without ``[[faults]]``, leaves
everything as it is and draws nothing, so those episodes are the same with or
without this module. What each fault kind means: :mod:`jet_mj.faults`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from jet_mj.belief.team_belief import Measurement
from jet_mj.faults import ActiveFaults, FaultSchedule, world_scenario
from jet_mj.planning.base import Plan, Planner, PlanningInfo
from jet_mj.scenario import Scenario

if TYPE_CHECKING:
    from jet_mj.sensing.camera import Detection
    from jet_mj.targets import TargetDriver
    from jet_mj.world import World


class FaultInjector:
    """The points of the step where faults act; this base class injects none.

    It is the injector of a fault-free episode: every point passes its input
    through and draws nothing. :class:`ScheduledFaults` overrides the points.
    """

    labels: tuple[str, ...] = ()

    def physical_scenario(self, scenario: Scenario) -> Scenario:
        """The scenario the physics is built from (the same one)."""
        return scenario

    def prepare_world(self, world: World) -> None:
        """Set up the world before the first step (nothing to do)."""

    def begin(self, t_s: float) -> None:
        """Start the step at ``t_s``."""

    def targets(self, world: World, driver: TargetDriver) -> None:
        """Command the OIs: the driver's draw, unchanged."""
        driver.drive(world)

    def sensing(self, detections: list[Detection], t_s: float) -> list[Detection]:
        """The detections that reach the team (all of them)."""
        return detections

    @property
    def sensing_mask(self) -> np.ndarray | None:
        """(n,) bool, the robots that looked this step; None: all of them."""
        return None

    @property
    def targets_present(self) -> np.ndarray | None:
        """(m,) bool, the OIs in the arena this step (the truth the tracking metrics
        score); None: all of them."""
        return None

    def fixes(self, fixes_xy_m: np.ndarray, t_s: float
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """The due position fixes (n, 2) and which arrived (None: all)."""
        return fixes_xy_m, None

    def measurements(self, measurements: list[Measurement], template_cov_m2: np.ndarray
                     ) -> list[Measurement]:
        """The measurements the belief fuses (these ones)."""
        return measurements

    def estimated(self, t_s: float, position_error_m: np.ndarray) -> None:
        """See the robots' position errors (n,) after the estimation step."""

    def planning(self, info: PlanningInfo) -> PlanningInfo:
        """What the planner is told (``info`` itself)."""
        return info

    def before_planning(self, planner: Planner) -> None:
        """Just before the planner is asked."""

    def planned(self, planner: Planner, t_s: float, previous: Mapping[int, int] | None,
                plan: Plan, track_ids: set[int]) -> None:
        """See the plan the team follows this step."""

    def motors(self, wheels_rad_s: np.ndarray) -> np.ndarray:
        """The wheel commands (n, 2) that reach the motors (these ones)."""
        return wheels_rad_s

    def odometry(self, measured_rad_s: np.ndarray) -> np.ndarray:
        """The measured wheel speeds (n, 2) the localisers integrate (these ones)."""
        return measured_rad_s

    def report(self, oi_events: list[tuple[float, int, str]]) -> list[dict[str, Any]]:
        """The ``faults`` entry of the metrics (empty)."""
        return []


class ScheduledFaults(FaultInjector):
    """The injector of a scenario's ``[[faults]]``.

    Parameters
    ----------
    scenario : a resolved scenario with faults.
    rng : the episode's ``faults`` stream.
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.schedule = FaultSchedule(scenario, rng)
        self.active: ActiveFaults | None = None
        self._forced_before = 0.0

    @property
    def labels(self) -> tuple[str, ...]:  # type: ignore[override]
        """One label per fault active at this step."""
        return self.active.labels if self.active is not None else ()

    def _robot(self, i: int) -> np.ndarray:
        return np.arange(self.schedule.n) == i

    def physical_scenario(self, scenario: Scenario) -> Scenario:
        """The scenario with the extra OIs as OI bodies (the team is not told of them)."""
        return world_scenario(scenario, self.schedule)

    def prepare_world(self, world: World) -> None:
        """Raise burst OIs' speed limits and park the extra OIs outside the arena."""
        s = self.scenario
        for f in s.faults:
            if f.kind == "target_burst":
                world.set_target_speed_limit(f.target, f.factor * s.targets.max_speed_m_s)
        for j in range(self.schedule.m, self.schedule.m_total):
            world.place_target(j, self.schedule.parking_state(j))

    def begin(self, t_s: float) -> None:
        """Look up what is faulty at ``t_s``."""
        self.active = self.schedule.at(t_s)

    def targets(self, world: World, driver: TargetDriver) -> None:
        """Move extra OIs in or out, and command the OIs with any burst applied.

        The driver draws exactly what it would without faults; a burst multiplies
        the OI's drawn velocity (then reflected at walls for the faster speed),
        and parked extra OIs are held still.
        """
        schedule, active = self.schedule, self.active
        enter, leave = schedule.changes(active)
        for j in leave:
            world.place_target(j, schedule.parking_state(j))
        for j in enter:
            others = np.delete(world.target_positions(), j, axis=0)[
                np.delete(active.present, j)]
            world.place_target(j, schedule.entry_state(world.robot_poses()[:, :2], others))
        if not active.moves_targets:
            driver.drive(world)
            return
        xy = world.target_positions()
        v = driver.next_velocities(xy, world.target_velocities())
        v = driver.reflect(xy, v * active.speed_factor[:, None])
        v[~active.present] = 0.0
        world.set_target_velocity_commands(v)

    def sensing(self, detections: list[Detection], t_s: float) -> list[Detection]:
        """Drop (and count) the detections of robots whose camera is out."""
        sensing = self.active.sensing
        if sensing.all():
            return detections
        for d in detections:
            if not sensing[d.robot]:
                self.schedule.count("sensor_dropout", "detections_dropped", 1, t_s=t_s,
                                    robots=self._robot(d.robot))
        return [d for d in detections if sensing[d.robot]]

    @property
    def sensing_mask(self) -> np.ndarray | None:
        """(n,) bool, False where a robot's camera is out."""
        return self.active.sensing

    @property
    def targets_present(self) -> np.ndarray | None:
        """(m,) bool, False for the extra OIs parked outside the arena."""
        return self.active.present

    def fixes(self, fixes_xy_m: np.ndarray, t_s: float
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """Count the lost fixes; corrupt the arriving ones of corrupted robots."""
        available = self.active.fixes
        for i in np.flatnonzero(~available):
            self.schedule.count("fix_loss", "fixes_dropped", 1, t_s=t_s, robots=self._robot(i))
        return self.schedule.corrupt_fixes(self.active, fixes_xy_m), available

    def measurements(self, measurements: list[Measurement], template_cov_m2: np.ndarray
                     ) -> list[Measurement]:
        """Add one corrupt detection per corrupted robot."""
        return measurements + [
            Measurement(robot=i, z_rel_m=z, cov_rel_m2=r) for i, z, r in
            self.schedule.corrupt_detections(self.active, template_cov_m2)]

    def estimated(self, t_s: float, position_error_m: np.ndarray) -> None:
        """Keep the largest position error of every ``odometry_bias`` robot."""
        self.schedule.localization_error(t_s, position_error_m)

    def planning(self, info: PlanningInfo) -> PlanningInfo:
        """Add which solves must fail and, when a robot has failed, which robots can move."""
        active = self.active
        told: dict[str, Any] = {"forced_solver_failures": active.forced_solver_failures}
        if not active.motors.all():
            told["robot_active"] = tuple(bool(a) for a in active.motors)
        return dataclasses.replace(info, **told)

    def before_planning(self, planner: Planner) -> None:
        """Note the planner's forced-failure count before it plans."""
        self._forced_before = planner.summary().get("forced_failures", 0)

    def planned(self, planner: Planner, t_s: float, previous: Mapping[int, int] | None,
                plan: Plan, track_ids: set[int]) -> None:
        """Count this step's forced failures; follow tracks a failed robot was serving."""
        self.schedule.count("solver_failure", "forced_failures", int(
            planner.summary().get("forced_failures", 0) - self._forced_before), t_s=t_s)
        self.schedule.reassignment(t_s, previous, plan.assignment, track_ids)

    def motors(self, wheels_rad_s: np.ndarray) -> np.ndarray:
        """Zero the wheel commands of failed robots (they brake and stay put)."""
        motors = self.active.motors
        if motors.all():
            return wheels_rad_s
        return np.where(motors[:, None], wheels_rad_s, 0.0)

    def odometry(self, measured_rad_s: np.ndarray) -> np.ndarray:
        """Add the active wheel-speed bias."""
        return measured_rad_s + self.active.wheel_bias_rad_s

    def report(self, oi_events: list[tuple[float, int, str]]) -> list[dict[str, Any]]:
        """Settle the burst outcomes from the OI events; one entry per fault."""
        self.schedule.burst_outcome(oi_events)
        return self.schedule.report()


def fault_injector(scenario: Scenario, rng: np.random.Generator) -> FaultInjector:
    """The injector for ``scenario``: :class:`ScheduledFaults` if it lists faults."""
    return ScheduledFaults(scenario, rng) if scenario.faults else FaultInjector()


__all__ = ["FaultInjector", "ScheduledFaults", "fault_injector"]
