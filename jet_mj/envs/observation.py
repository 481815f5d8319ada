"""Observations: what the team knows, in fixed-size arrays.

Everything comes from the team belief (:class:`~jet_mj.belief.team_belief.TeamBelief`),
never from the truth. The team observation (:class:`~jet_mj.envs.team.TeamEnv`)
is a :class:`gymnasium.spaces.Dict`:

``poses`` (n, 3)
    every robot's estimated pose (x m, y m, theta rad);
``pose_covs`` (n, 3, 3)
    their covariances;
``tracks`` (K, 4), ``track_covs`` (K, 4, 4), ``track_mask`` (K,)
    the confirmed tracks' states (px, py, vx, vy) and covariances, oldest
    track first, padded with zeros to ``K = max_tracks``; ``track_mask`` is 1
    on the rows that hold a track (tracks past ``K`` are left out);
``untracked`` (G, G)
    the untracked belief on a coarse grid over the arena: the expected number
    of not-yet-tracked OIs in each cell (row 0 at ``ymin``, column 0 at ``xmin``);
    it sums to about ``expected_untracked``;
``t_s`` (1,)
    the simulated time, s.

A robot's own observation (:class:`~jet_mj.envs.parallel.TeamParallelEnv`) adds
``pose`` (3,) and ``pose_cov`` (3, 3), that robot's own estimate, and ``agent``
(n,), a one-hot vector of its index: the team shares one belief, so the rest
is the same for every robot. All arrays are float32 except ``track_mask``
(int8).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from jet_mj.record import HeatmapGrid, belief_heatmap
from jet_mj.scenario import Scenario

_SUBSAMPLES = 4  # density samples per coarse cell and axis


@dataclass(frozen=True, kw_only=True)
class ObservationParams:
    """The fixed sizes of an observation.

    Attributes
    ----------
    max_tracks : rows of ``tracks`` (``K``); more confirmed tracks are left out.
    grid_cells : cells per side of the ``untracked`` grid (``G``).
    """

    max_tracks: int = 8
    grid_cells: int = 8

    def __post_init__(self) -> None:
        for name in ("max_tracks", "grid_cells"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ObservationParams.{name} = {value!r}: must be an integer "
                                 ">= 1")


def _box(*shape: int, low: float = -np.inf) -> spaces.Box:
    return spaces.Box(low=low, high=np.inf, shape=shape, dtype=np.float32)


def team_space(n_robots: int, params: ObservationParams) -> spaces.Dict:
    """The space of :meth:`Observer.team`."""
    k, g = params.max_tracks, params.grid_cells
    return spaces.Dict({
        "poses": _box(n_robots, 3), "pose_covs": _box(n_robots, 3, 3),
        "tracks": _box(k, 4), "track_covs": _box(k, 4, 4), "track_mask": spaces.MultiBinary(k),
        "untracked": _box(g, g, low=0.0), "t_s": _box(1, low=0.0)})


def agent_space(n_robots: int, params: ObservationParams) -> spaces.Dict:
    """The space of :meth:`Observer.agent`."""
    team = dict(team_space(n_robots, params).spaces)
    return spaces.Dict({**team, "pose": _box(3), "pose_cov": _box(3, 3),
                        "agent": spaces.Box(0.0, 1.0, shape=(n_robots,), dtype=np.float32)})


class Observer:
    """Builds observations from an episode's team belief.

    Parameters
    ----------
    scenario : the scenario (arena and team size).
    params : the fixed sizes.
    """

    def __init__(self, scenario: Scenario, params: ObservationParams) -> None:
        self.params = params
        g = params.grid_cells * _SUBSAMPLES
        self._grid = HeatmapGrid(extent=scenario.arena.bounds, shape=(g, g))
        self._obstacles = tuple((*ob.center_m, *ob.half_size_m) for ob in scenario.obstacles)
        cw, ch = self._grid.cell_size
        self._cell_area = cw * ch

    def untracked_grid(self, belief: Any) -> np.ndarray:
        """(G, G) expected untracked OIs per cell."""
        g = self.params.grid_cells
        dens = belief_heatmap(belief.untracked.mixture, belief.untracked.mixture_scale,
                              self._grid, self._obstacles).astype(np.float64)
        mass = dens.reshape(g, _SUBSAMPLES, g, _SUBSAMPLES).sum(axis=(1, 3)) * self._cell_area
        count = belief.expected_untracked
        return (mass * (1.0 if count is None else float(count))).astype(np.float32)

    def team(self, belief: Any, t_s: float) -> dict[str, np.ndarray]:
        """The team observation of ``belief`` at ``t_s`` (new arrays every call)."""
        k = self.params.max_tracks
        tracks = np.zeros((k, 4), dtype=np.float32)
        covs = np.zeros((k, 4, 4), dtype=np.float32)
        mask = np.zeros(k, dtype=np.int8)
        for row, track in enumerate(sorted(belief.tracks.confirmed_tracks,
                                           key=lambda t: t.id)[:k]):
            tracks[row], covs[row], mask[row] = track.mean, track.cov, 1
        return {"poses": np.asarray(belief.robot_poses(), dtype=np.float32),
                "pose_covs": np.asarray(belief.robot_covs(), dtype=np.float32),
                "tracks": tracks, "track_covs": covs, "track_mask": mask,
                "untracked": self.untracked_grid(belief),
                "t_s": np.array([t_s], dtype=np.float32)}

    @staticmethod
    def agent(team: dict[str, np.ndarray], robot: int) -> dict[str, np.ndarray]:
        """Robot ``robot``'s observation, from the team observation."""
        n = len(team["poses"])
        one_hot = np.zeros(n, dtype=np.float32)
        one_hot[robot] = 1.0
        return {**{key: value.copy() for key, value in team.items()},
                "pose": team["poses"][robot].copy(), "pose_cov": team["pose_covs"][robot].copy(),
                "agent": one_hot}
