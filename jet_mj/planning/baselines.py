"""Baselines JET must beat, behind the same :class:`~jet_mj.planning.base.Planner` interface.

They see the same estimates (robot poses, tracks, untracked belief) as JET.

- ``lawnmower``: the arena is cut into one vertical strip per robot and each
  robot sweeps its strip boustrophedon, lanes ``lane_spacing_m`` apart. When a
  track exists, the nearest robot (Hungarian on distance) leaves its strip to
  pursue it and returns to the nearest lane point once the track is gone.
- ``explore-then-track``: the two-stage approach the paper argues against. All
  robots sweep until the expected number of OIs has been found (or
  ``explore_budget_s`` has passed); then each track gets one robot (Hungarian)
  and the others keep sweeping. Tracks found during the sweep are not pursued
  until the sweep ends.

``greedy-nbv`` (JET with ``T = dt``, the myopic limit) lives in
:mod:`jet_mj.planning.jet`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from controllers import DiffDriveLimits, Reference
from jet_mj.planning.base import Plan, PlanningInfo, stay_reference
from jet_mj.planning.pursuit import PursuitParams, pursuit_reference, waypoint_reference
from jet_mj.scenario import Scenario


@dataclass(frozen=True, kw_only=True)
class SweepParams:
    """Lawnmower sweep geometry.

    Attributes
    ----------
    lane_spacing_m : distance between sweep lanes; default twice the distance
        at which the paper detector's probability is 1/2 (0.6 m * sqrt(2 ln 2)).
    wall_margin_m : lanes keep this far from the walls, m.
    horizon_s : length of each re-planned reference, s.
    explore_budget_s : ``explore-then-track`` stops sweeping after this long, s.
    """

    lane_spacing_m: float = 2 * 0.6 * math.sqrt(2 * math.log(2))
    wall_margin_m: float = 0.5
    horizon_s: float = 3.0
    explore_budget_s: float = 30.0


def strip_waypoints(bounds: tuple[float, float, float, float], n_strips: int, strip: int,
                    lane_spacing_m: float, margin_m: float) -> np.ndarray:
    """Boustrophedon waypoints (k, 2) covering vertical strip ``strip`` of ``n_strips``."""
    xmin, xmax, ymin, ymax = bounds
    width = (xmax - xmin) / n_strips
    left = xmin + strip * width
    # Enough lanes that no point of the strip is more than half a spacing from one.
    n_lanes = max(1, math.ceil(width / lane_spacing_m - 1e-9))
    xs = np.clip(left + (np.arange(n_lanes) + 0.5) * width / n_lanes, xmin + margin_m,
                 xmax - margin_m)
    y0, y1 = ymin + margin_m, ymax - margin_m
    points = []
    for k, x in enumerate(xs):
        ys = (y0, y1) if k % 2 == 0 else (y1, y0)
        points += [(x, ys[0]), (x, ys[1])]
    return np.array(points)


class SweepPlanner:
    """Lawnmower sweeps with pursuit of tracks (``lawnmower`` and ``explore-then-track``).

    Parameters
    ----------
    scenario : the resolved scenario.
    explore_first : ``True`` gives ``explore-then-track``.
    params : sweep geometry.
    """

    def __init__(self, scenario: Scenario, *, explore_first: bool,
                 params: SweepParams | None = None) -> None:
        self.name = "explore-then-track" if explore_first else "lawnmower"
        self.scenario = scenario
        self.params = params or SweepParams()
        self.explore_first = explore_first
        self.limits = DiffDriveLimits.from_robots_config(scenario.robots)
        n = scenario.robots.count
        starts = np.asarray(scenario.robots.poses, dtype=float).reshape(-1, 3)
        strips = [strip_waypoints(scenario.arena.bounds, n, k, self.params.lane_spacing_m,
                                  self.params.wall_margin_m) for k in range(n)]
        # Robots take strips in order of their start x, so nobody crosses the team.
        order = np.argsort(starts[:, 0], kind="stable")
        self._lanes = [np.empty((0, 2))] * n
        for strip, robot in enumerate(order):
            lanes = strips[strip]
            # Start at whichever end of the strip is nearer.
            if np.hypot(*(lanes[-1] - starts[robot, :2])) < np.hypot(*(lanes[0]
                                                                      - starts[robot, :2])):
                lanes = lanes[::-1]
            self._lanes[robot] = lanes
        self._next = [0] * n
        self._sweeping = True
        self._pursuit = PursuitParams()
        # Pursuers hold off half a metre: close enough to see (P = 0.7 for the paper
        # detector), far enough not to push the OI.
        self._chase = PursuitParams(stop_distance_m=0.5)

    def _pursuers(self, info: PlanningInfo) -> dict[int, int]:
        """robot -> track id, nearest working robot per track (Hungarian on distance)."""
        active = np.flatnonzero(info.active_mask())
        if not info.tracks or not len(active):
            return {}
        robots = np.asarray(info.robot_poses)[active, :2]
        tracks = np.array([t.mean[:2] for t in info.tracks])
        cost = np.hypot(*(robots[:, None, :] - tracks[None, :, :]).transpose(2, 0, 1))
        rows, cols = linear_sum_assignment(cost)
        return {int(active[r]): info.tracks[c].id for r, c in zip(rows, cols, strict=True)}

    def plan(self, info: PlanningInfo) -> Plan:
        """Sweep or pursue, re-planned every call from the estimated poses."""
        s, p = self.scenario, self.params
        if self.explore_first and self._sweeping:
            done = info.expected_untracked is not None and info.expected_untracked <= 0
            self._sweeping = not (done or info.t_s >= p.explore_budget_s)
        pursue = {} if (self.explore_first and self._sweeping) else self._pursuers(info)
        by_id = {t.id: t for t in info.tracks}
        refs: list[Reference] = []
        roles: list[str] = []
        active = info.active_mask()
        for i, pose in enumerate(np.asarray(info.robot_poses)):
            if not active[i]:  # a failed robot stays put
                refs.append(stay_reference(pose, info.t_s))
                roles.append("failed")
                continue
            if i in pursue:
                track = by_id[pursue[i]]
                # Aim where the OI will be in a second, not where it was.
                goal = track.mean[:2] + track.mean[2:] * 1.0
                refs.append(pursuit_reference(pose, goal, t0_s=info.t_s, duration_s=p.horizon_s,
                                              limits=self.limits, params=self._chase,
                                              dt_out_s=s.planner.dt_s))
                roles.append(f"tracking {pursue[i]}")
                # Resume the sweep at the lane point nearest to where the pursuit ends.
                lanes = self._lanes[i]
                self._next[i] = int(np.argmin(np.hypot(*(lanes - pose[:2]).T)))
                continue
            lanes = self._lanes[i]
            # A lane point counts as done once the robot has come within twice the
            # rollout's arrival radius (it moves ~0.1 m per planning step).
            while self._next[i] < len(lanes) and np.hypot(
                    *(lanes[self._next[i]] - pose[:2])) < 2 * self._pursuit.arrive_radius_m:
                self._next[i] += 1
            if self._next[i] >= len(lanes):  # strip done: sweep it again the other way
                self._lanes[i] = lanes = lanes[::-1]
                self._next[i] = 1
            ref, _ = waypoint_reference(pose, lanes[self._next[i]:], t0_s=info.t_s,
                                        duration_s=p.horizon_s, limits=self.limits,
                                        params=self._pursuit, dt_out_s=s.planner.dt_s)
            refs.append(ref)
            roles.append("exploring")
        return Plan(references=tuple(refs), roles=tuple(roles), assignment=pursue,
                    stats={"sweeping": float(self._sweeping)})

    def summary(self) -> dict[str, float]:
        """No solver, no chance constraint: nothing to count."""
        return {}
