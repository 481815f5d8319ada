"""The planner interface every planner implements.

A planner sees what the team knows at time ``t`` (never the truth) and returns
one time-parameterised reference per robot, plus what it decided, for the
recorder. The JET planner (assignment + NBV + path OCP) and the baselines
implement the same :class:`Planner` protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from controllers import Reference
from jet_mj.belief.track_info import TrackInfo
from jet_mj.gaussians import GaussianMixture
from jet_mj.scenario import Scenario
from jet_mj.sensing.detector import DetectionModel


@dataclass(frozen=True, kw_only=True)
class PlanningInfo:
    """Everything known at planning time (estimates only, never the truth).

    Attributes
    ----------
    t_s : current time, seconds.
    robot_poses : (n, 3) estimated poses x_bar_i (x m, y m, theta rad).
    robot_covs : (n, 3, 3) pose covariances Sigma_i (m^2, rad^2).
    tracks : the confirmed tracks, set T of the paper.
    untracked : GM over an untracked OI's position; inside the arena its pdf
        is ``untracked_scale * untracked.pdf`` (mirror images included).
    untracked_scale : see ``untracked``.
    expected_untracked : expected number of OIs not yet tracked (a weight on
        the exploration objective; None when unknown).
    new_track : a track was confirmed at this step (Algorithm 1, line 6).
    detector : the detection model shared with the camera.
    scenario : arena, obstacles, robot limits and planner parameters.
    robot_active : per robot, whether it can move; empty means all can. A
        planner must not assign a track to an inactive robot, and its
        reference is to stay where it is (a ``robot_failure`` fault).
    forced_solver_failures : ``"path"`` and/or ``"nbv"``: solves of these kinds
        must skip the solver and take their failure fallback (a
        ``solver_failure`` fault).
    wheel_speeds_rad_s : (n, 2) the latest odometry wheel rates (left, right), rad/s;
        ``None`` when unknown. Acceleration-limited paths start from them.
    """

    t_s: float
    robot_poses: np.ndarray
    robot_covs: np.ndarray
    tracks: tuple[TrackInfo, ...] = ()
    untracked: GaussianMixture | None = None
    untracked_scale: float = 1.0
    expected_untracked: float | None = None
    new_track: bool = False
    detector: DetectionModel | None = None
    scenario: Scenario | None = None
    robot_active: tuple[bool, ...] = ()
    forced_solver_failures: frozenset[str] = frozenset()
    wheel_speeds_rad_s: np.ndarray | None = None

    def active_mask(self) -> np.ndarray:
        """(n,) bool: ``robot_active``, all True when it is empty."""
        n = len(np.asarray(self.robot_poses).reshape(-1, 3))
        if not self.robot_active:
            return np.ones(n, dtype=bool)
        if len(self.robot_active) != n:
            raise ValueError(f"robot_active has {len(self.robot_active)} entries for {n} robots")
        return np.array(self.robot_active, dtype=bool)


@dataclass(frozen=True, kw_only=True)
class Plan:
    """A planner's output.

    Attributes
    ----------
    references : one :class:`controllers.Reference` per robot.
    roles : one label per robot (``exploring``, ``tracking k``, ``fallback``...).
    nbv_goals : (n, 2) Next-Best-View points at ``t0 + T``, m (None if the
        planner has none).
    assignment : robot index -> id of the track it is assigned to.
    stats : solver statistics and timings for the recorder.
    """

    references: tuple[Reference, ...]
    roles: tuple[str, ...]
    nbv_goals: np.ndarray | None = None
    assignment: dict[int, int] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)


def stay_reference(pose: np.ndarray, t_s: float) -> Reference:
    """Hold ``pose`` (x m, y m, theta rad) from ``t_s`` on: the reference of a failed robot."""
    p = np.asarray(pose, dtype=float).reshape(3)
    return Reference(times_s=np.array([float(t_s)]),
                     states=np.array([[p[0], p[1], p[2], 0.0, 0.0]]))


class Planner(Protocol):
    """Anything with a name and a ``plan`` verb."""

    name: str

    def plan(self, info: PlanningInfo) -> Plan:
        """Return one reference per robot for the situation in ``info``."""
        ...

    def summary(self) -> dict[str, float]:
        """Counters over the episode (``solver_solves``, ``solver_failures``,
        ``hybrid_fallbacks``, ``infeasible_pairs``, ``goal_retargets``, ``keepout_dropped``,
        ``limits_dropped``); missing keys count as 0."""
        ...


__all__ = ["Plan", "Planner", "PlanningInfo", "TrackInfo", "stay_reference"]
