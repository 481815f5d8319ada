"""A nearest-frontier explorer with greedy track following.

Written against jet-mj's public Planner protocol (:mod:`jet_mj.planning.base`):
each confirmed track gets the nearest free robot, which drives to a stand-off
point short of where the track will be in half a horizon; every other robot
drives to the untracked-belief component with the most weight per metre of
distance (one robot per component). References are straight lines at a fixed
speed, re-planned every step.
"""

from __future__ import annotations

import numpy as np

from controllers import Reference
from jet_mj.planning.base import Plan, PlanningInfo, stay_reference
from jet_mj.scenario import Scenario


class MyPlanner:
    """Nearest frontier for explorers, greedy pursuit for trackers."""

    name = "my_planner"

    def __init__(self, scenario: Scenario, *, speed_fraction: float = 0.8,
                 standoff_m: float = 0.8) -> None:
        self.scenario, self.standoff_m = scenario, standoff_m
        self.speed = speed_fraction * scenario.robots.max_speed_m_s
        self.dt, self.horizon = scenario.planner.dt_s, scenario.planner.horizon_s
        xmin, xmax, ymin, ymax = scenario.arena.bounds
        pad = scenario.robots.footprint_radius_m + 0.2
        self.lo, self.hi = np.array([xmin + pad, ymin + pad]), np.array([xmax - pad, ymax - pad])
        self.plans = 0

    @classmethod
    def from_scenario(cls, scenario: Scenario, *, path_workers: int = 1) -> MyPlanner:
        """The constructor jet-mj calls; this planner solves no paths (no workers)."""
        return cls(scenario)

    def plan(self, info: PlanningInfo) -> Plan:
        """One straight-line reference per robot, from the team's estimates only."""
        poses = np.asarray(info.robot_poses)
        free = [int(i) for i in np.flatnonzero(info.active_mask())]
        goals, roles, assignment = {}, ["exploring"] * len(poses), {}
        for track in sorted(info.tracks, key=lambda t: t.id):
            if not free:
                break
            ahead = track.mean[:2] + 0.5 * self.horizon * track.mean[2:]
            i = min(free, key=lambda r: np.hypot(*(poses[r, :2] - ahead)))
            away = poses[i, :2] - ahead
            goals[i] = ahead + self.standoff_m * away / max(np.hypot(*away), 1e-9)
            roles[i], assignment[i] = f"tracking {track.id}", track.id
            free.remove(i)
        if info.untracked is not None:
            means, weights = np.asarray(info.untracked.means), np.asarray(info.untracked.weights)
            taken = np.zeros(len(weights), dtype=bool)
            for i in free:
                score = weights / (1.0 + np.hypot(*(means - poses[i, :2]).T))
                j = int(np.argmax(score if taken.all() else np.where(taken, -np.inf, score)))
                goals[i], taken[j] = means[j], True
        self.plans += 1
        refs = tuple(self._line(poses[i], goals[i], info.t_s) if i in goals
                     else stay_reference(poses[i], info.t_s) for i in range(len(poses)))
        return Plan(references=refs, roles=tuple(roles), assignment=assignment)

    def _line(self, pose: np.ndarray, goal: np.ndarray, t0: float) -> Reference:
        goal = np.clip(goal, self.lo, self.hi)
        d = goal - pose[:2]
        dist = float(np.hypot(*d))
        heading = float(np.arctan2(d[1], d[0])) if dist > 1e-6 else float(pose[2])
        t = np.arange(0.0, self.horizon + self.dt / 2, self.dt)
        s = np.minimum(self.speed * t, dist)
        v = np.where(s < dist, self.speed, 0.0)
        xy = pose[:2] + np.outer(s, [np.cos(heading), np.sin(heading)])
        states = np.column_stack([xy, np.full(t.size, heading), v, np.zeros(t.size)])
        return Reference(times_s=t0 + t, states=states)

    def summary(self) -> dict[str, float]:
        """Counters over the episode: no solver, only the number of plans."""
        return {"plans": float(self.plans)}
