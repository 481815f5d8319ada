"""What the recorders see: one snapshot of the episode per planning step.

The episode builds a :class:`StepSnapshot` every ``dt`` (only when a recorder
is attached) and hands it to every :class:`Recorder`; recorders that need a
higher frame rate (video) also get :meth:`Recorder.on_tick` at every control
tick with the live MuJoCo world. Recorders never change the episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from controllers import Reference
from jet_mj.belief.track_info import TrackInfo
from jet_mj.gaussians import GaussianMixture
from jet_mj.tracking_metrics import TrackingStep


@dataclass(frozen=True, kw_only=True)
class DetectionRecord:
    """A detection in world coordinates (from the robot's estimated pose).

    Attributes
    ----------
    robot : robot index.
    xy_m : (2,) world position, m.
    source : true OI index or -1 for clutter (for display and metrics only).
    """

    robot: int
    xy_m: np.ndarray
    source: int


@dataclass(frozen=True, kw_only=True)
class StepSnapshot:
    """Everything known and true at one planning step.

    Attributes
    ----------
    t_s : simulated time, s.
    robot_poses_true : (n, 3) true poses (x m, y m, theta rad).
    robot_poses_est : (n, 3) estimated poses.
    robot_covs : (n, 3, 3) pose covariances.
    target_states_true : (m, 4) true OI states (px, py, vx, vy).
    tracks : confirmed tracks (id, mean, cov).
    untracked : the untracked-OI mixture; its pdf inside the arena is
        ``untracked_scale * untracked.pdf``.
    untracked_scale : see ``untracked``.
    expected_untracked : expected number of untracked OIs.
    references : one planned reference per robot.
    roles : one role label per robot (``exploring``, ``tracking 3``, ``fallback``...).
    nbv_goals : (n, 2) NBV points at ``t0 + T``, or None for planners without them.
    assignment : robot index -> track id.
    detections : this step's detections.
    tracking_error_m : (n,) distance of each robot from its reference, m.
    stats : planner statistics (timings in ms, solver statuses, ...).
    active_faults : one label per fault active at this step (``[[faults]]``).
    tracking : the step's tracking metrics (GOSPA, OSPA, the track-to-OI association)
        as the episode's metrics computed them; None where no episode scored the step.
    """

    t_s: float
    robot_poses_true: np.ndarray
    robot_poses_est: np.ndarray
    robot_covs: np.ndarray
    target_states_true: np.ndarray
    tracks: tuple[TrackInfo, ...]
    untracked: GaussianMixture
    untracked_scale: float
    expected_untracked: float
    references: tuple[Reference, ...]
    roles: tuple[str, ...]
    nbv_goals: np.ndarray | None
    assignment: dict[int, int]
    detections: tuple[DetectionRecord, ...]
    tracking_error_m: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)
    active_faults: tuple[str, ...] = ()
    tracking: TrackingStep | None = None


class Recorder(Protocol):
    """Something that records an episode (Rerun, video, ...)."""

    def log_step(self, snapshot: StepSnapshot) -> None:
        """Record one planning step."""
        ...

    def on_tick(self, world: Any, t_s: float) -> None:
        """Called at every control tick with the live ``jet_mj.world.World``."""
        ...

    def close(self) -> None:
        """Finish and move the output into place."""
        ...

    def abort(self) -> None:
        """Drop partial output (the run failed)."""
        ...
