"""Actions: a target point per robot for the next planning step.

Each robot's action is a point in the arena in normalised coordinates,
``a in [-1, 1]^2``: ``a = (-1, -1)`` is the free floor's lower-left corner and
``(1, 1)`` its upper-right one, where the free floor is the arena shrunk by the
robot footprint plus :attr:`ActionParams.wall_margin_m`. The robot is given a
straight-line reference from its *estimated* pose (after the step's sensing and
estimation, where a planner plans) towards that point, at
``speed_fraction`` of its top speed, stopping on it; the trajectory tracker and
the collision guard turn it into wheel commands for the next ``planner.dt_s``,
as they do for a planner's references. A new action replaces it every step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers import Reference
from jet_mj.planning.base import Plan
from jet_mj.scenario import Scenario


@dataclass(frozen=True, kw_only=True)
class ActionParams:
    """How a target point becomes a reference.

    Attributes
    ----------
    speed_fraction : reference speed as a fraction of ``robots.max_speed_m_s``, in (0, 1].
    wall_margin_m : the target points keep this far, plus the footprint, from the walls, m.
    """

    speed_fraction: float = 1.0
    wall_margin_m: float = 0.05

    def __post_init__(self) -> None:
        if not 0.0 < self.speed_fraction <= 1.0:
            raise ValueError(f"ActionParams.speed_fraction = {self.speed_fraction!r}: "
                             "must lie in (0, 1]")
        if not self.wall_margin_m >= 0.0:
            raise ValueError(f"ActionParams.wall_margin_m = {self.wall_margin_m!r}: "
                             "must be >= 0")


def _free_floor(scenario: Scenario, params: ActionParams) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half extents) of the rectangle the actions map onto, m."""
    xmin, xmax, ymin, ymax = scenario.arena.bounds
    pad = scenario.robots.footprint_radius_m + params.wall_margin_m
    return (np.array([(xmin + xmax) / 2, (ymin + ymax) / 2]),
            np.array([(xmax - xmin) / 2 - pad, (ymax - ymin) / 2 - pad]))


def target_points(scenario: Scenario, actions: np.ndarray,
                  params: ActionParams = ActionParams()) -> np.ndarray:
    """Normalised actions (n, 2) in [-1, 1] -> target points (n, 2) on the free floor, m.

    Values outside [-1, 1] are clipped.
    """
    centre, half = _free_floor(scenario, params)
    a = np.clip(np.asarray(actions, dtype=float).reshape(-1, 2), -1.0, 1.0)
    return centre + a * half


def hold_actions(scenario: Scenario, xy: np.ndarray,
                 params: ActionParams = ActionParams()) -> np.ndarray:
    """The actions (n, 2) whose target points are the points ``xy`` (n, 2), clipped to [-1, 1]."""
    centre, half = _free_floor(scenario, params)
    return np.clip((np.asarray(xy, dtype=float).reshape(-1, 2) - centre) / half, -1.0, 1.0)


def point_references(poses: np.ndarray, points: np.ndarray, t_s: float, dt_s: float,
                     speed_m_s: float) -> tuple[Reference, ...]:
    """Straight lines from ``poses`` (n, 3) towards ``points`` (n, 2), sampled every ``dt_s``.

    Each reference starts at ``t_s`` on the pose's position, heads for the point
    at ``speed_m_s`` and stops on it; it covers two steps, so the tracker never
    sees the end of the line within the step it is used for.
    """
    t = np.arange(3) * dt_s
    refs = []
    for pose, goal in zip(np.asarray(poses, dtype=float), np.asarray(points, dtype=float),
                          strict=True):
        d = goal - pose[:2]
        dist = float(np.hypot(*d))
        heading = float(np.arctan2(d[1], d[0])) if dist > 1e-6 else float(pose[2])
        s = np.minimum(speed_m_s * t, dist)
        v = np.where(s < dist, speed_m_s, 0.0)
        xy = pose[:2] + np.outer(s, [np.cos(heading), np.sin(heading)])
        states = np.column_stack([xy, np.full(t.size, heading), v, np.zeros(t.size)])
        refs.append(Reference(times_s=t_s + t, states=states))
    return tuple(refs)


def action_plan(scenario: Scenario, poses: np.ndarray, actions: np.ndarray, t_s: float,
                params: ActionParams = ActionParams()) -> Plan:
    """The :class:`~jet_mj.planning.base.Plan` that ``actions`` (n, 2) give at ``t_s``."""
    refs = point_references(poses, target_points(scenario, actions, params), t_s,
                            scenario.planner.dt_s,
                            params.speed_fraction * scenario.robots.max_speed_m_s)
    return Plan(references=refs, roles=("policy",) * len(refs))
