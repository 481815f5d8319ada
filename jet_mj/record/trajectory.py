"""The run's trajectory file, ``DIR/trajectory.npz``.

:class:`TrajectoryRecorder` writes it during ``jet-mj run``: everything
``jet-mj plot DIR`` needs to redraw a run without re-simulating;
:func:`load_trajectory` reads it back into a :class:`Trajectory`
(:mod:`jet_mj.record.figures` draws it).
"""

from __future__ import annotations

import io
import os
import time
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj.atomic_io import write_bytes_atomic
from jet_mj.record import (
    HeatmapGrid,
    belief_heatmap,
    planned_paths,
    primary_components,
)
from jet_mj.record.snapshot import StepSnapshot
from jet_mj.scenario import Scenario
from jet_mj.sensing.detector import DetectionModel
from jet_mj.tracking_metrics import TrackingScore

TRAJECTORY_VERSION = 1
# The tracking series (jet_mj.tracking_metrics): a file written before them lacks them.
_STEP_SERIES = ("gospa_m", "gospa_localisation", "gospa_missed", "gospa_false", "ospa_m")
_ADDED_LATER = frozenset({*_STEP_SERIES, "oi_present", "oi_track", "track_oi"})


class TrajectoryError(ValueError):
    """A trajectory file is missing, unreadable or malformed (one-line message)."""


@dataclass(frozen=True, kw_only=True)
class Trajectory:
    """A run's saved history (``DIR/trajectory.npz``); K steps, n robots, m OIs.

    Attributes
    ----------
    scenario_name, seed : which run.
    dt_s, horizon_s : planning period and horizon ``T``, s.
    arena_bounds : (xmin, xmax, ymin, ymax), m.
    obstacles : (O, 4) boxes (cx, cy, hx, hy), m.
    sensor_range_m, sensor_fov_rad : the camera's hard gates.
    t_s : (K,) step times, s.
    robot_pose_true, robot_pose_est : (K, n, 3) poses (x m, y m, theta rad).
    robot_cov : (K, n, 3, 3) pose covariances.
    target_state : (K, m, 4) true OI states (px, py, vx, vy).
    plan_xy : (K, n, S, 2) each robot's reference sampled over ``[t, t + T]``, m.
    roles : (K, n) role labels.
    nbv_goals : (K, n, 2) NBV points, NaN when the planner has none, m.
    assignment : (K, n) assigned track id, -1 for none.
    tracking_error_m : (K, n) distance of each robot from its reference, m.
    track_step, track_id : (N,) step index and id of each (step, track) row.
    track_mean, track_cov : (N, 4), (N, 4, 4) the tracks' states.
    det_step, det_robot, det_source : (D,) detections: step, robot, true OI (-1 clutter).
    det_xy : (D, 2) detections in the world, m.
    expected_untracked, components_primary, components_total : (K,) belief summaries.
    heat_t_s : (H,) times of the saved heat maps, s.
    heat : (H, ny, nx) untracked-OI density, m^-2, row 0 at ``ymin``.
    heat_extent : (xmin, xmax, ymin, ymax) the heat maps cover, m.
    stats_keys : (S,) numeric planner statistics; ``stats`` (K, S), NaN when missing.
    gospa_m, gospa_localisation, gospa_missed, gospa_false : (K,) GOSPA per step, m, and
        its parts, m^p (:mod:`jet_mj.tracking_metrics`).
    ospa_m : (K,) OSPA per step, m.
    oi_present : (K, m) the OIs in the arena at each step (the truth the metrics score).
    oi_track : (K, m) the id of each OI's associated track, -1 for none.
    track_oi : (N,) per (step, track) row, the OI the track is associated with, -1 for
        a spurious track.

    The tracking series are None in a file written before they existed.
    """

    scenario_name: str
    seed: int
    dt_s: float
    horizon_s: float
    arena_bounds: np.ndarray
    obstacles: np.ndarray
    sensor_range_m: float
    sensor_fov_rad: float
    t_s: np.ndarray
    robot_pose_true: np.ndarray
    robot_pose_est: np.ndarray
    robot_cov: np.ndarray
    target_state: np.ndarray
    plan_xy: np.ndarray
    roles: np.ndarray
    nbv_goals: np.ndarray
    assignment: np.ndarray
    tracking_error_m: np.ndarray
    track_step: np.ndarray
    track_id: np.ndarray
    track_mean: np.ndarray
    track_cov: np.ndarray
    det_step: np.ndarray
    det_robot: np.ndarray
    det_source: np.ndarray
    det_xy: np.ndarray
    expected_untracked: np.ndarray
    components_primary: np.ndarray
    components_total: np.ndarray
    heat_t_s: np.ndarray
    heat: np.ndarray
    heat_extent: np.ndarray
    stats_keys: np.ndarray
    stats: np.ndarray
    gospa_m: np.ndarray | None = None
    gospa_localisation: np.ndarray | None = None
    gospa_missed: np.ndarray | None = None
    gospa_false: np.ndarray | None = None
    ospa_m: np.ndarray | None = None
    oi_present: np.ndarray | None = None
    oi_track: np.ndarray | None = None
    track_oi: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        """K."""
        return int(len(self.t_s))

    @property
    def n_robots(self) -> int:
        """n."""
        return int(self.robot_pose_true.shape[1])

    @property
    def n_targets(self) -> int:
        """m."""
        return int(self.target_state.shape[1])

    def step_at(self, t_s: float) -> int:
        """Index of the step nearest to ``t_s``."""
        return int(np.argmin(np.abs(self.t_s - t_s)))


def _numeric_stats(stats: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """The numeric entries of a planner's stats: lists as ``key[i]``, dicts as ``key/sub``."""
    out: dict[str, float] = {}
    for key, value in stats.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_numeric_stats(value, f"{name}/"))
        elif isinstance(value, bool | int | float | np.number | np.bool_):
            out[name] = float(value)
        elif isinstance(value, list | tuple | np.ndarray) and len(value) and all(
                isinstance(v, bool | int | float | np.number | np.bool_) for v in np.ravel(value)):
            for i, v in enumerate(np.ravel(value)):
                out[f"{name}[{i}]"] = float(v)
    return out


class TrajectoryRecorder:
    """Collects every planning step and writes ``trajectory.npz`` on :meth:`close`.

    Parameters
    ----------
    path : final location of the file.
    scenario : the resolved scenario.
    heatmap_every : planning steps between saved belief heat maps.
    heatmap_cell_m : heat-map cell size, m (the same grid as the Rerun
        recorder's shares its evaluation).
    plan_samples : points per saved planned path over ``[t, t + T]``.
    """

    def __init__(self, path: str | os.PathLike[str], scenario: Scenario, *,
                 heatmap_every: int = 5, heatmap_cell_m: float = 0.25,
                 plan_samples: int = 21) -> None:
        if heatmap_every < 1 or plan_samples < 2 or not heatmap_cell_m > 0:
            raise ValueError("TrajectoryRecorder: heatmap_every >= 1, plan_samples >= 2 and "
                             "heatmap_cell_m > 0 are required")
        self._path = Path(path)
        self._scenario = scenario
        self._every = heatmap_every
        self._samples = plan_samples
        self._grid = HeatmapGrid.over(scenario.arena.bounds, heatmap_cell_m)
        self._obstacles = tuple((*ob.center_m, *ob.half_size_m) for ob in scenario.obstacles)
        self._det = DetectionModel.from_config(scenario.sensor)
        self._rows: dict[str, list[Any]] = {}
        self._tracks: list[tuple[int, int, np.ndarray, np.ndarray]] = []
        self._dets: list[tuple[int, int, int, np.ndarray]] = []
        self._track_oi: list[int] = []
        self._score: TrackingScore | None = None  # for steps no episode scored
        self._heat: list[np.ndarray] = []
        self._heat_t: list[float] = []
        self._stats: list[dict[str, float]] = []
        self._k = 0
        self.log_time_s = 0.0  # this recorder's own wall time, s

    def _add(self, name: str, value: Any) -> None:
        self._rows.setdefault(name, []).append(value)

    def log_step(self, snapshot: StepSnapshot) -> None:
        """Keep this step's arrays (references are sampled now, not stored)."""
        t0 = time.perf_counter()
        s, k, n = snapshot, self._k, len(snapshot.roles)
        self._add("t_s", float(s.t_s))
        self._add("robot_pose_true", np.asarray(s.robot_poses_true, dtype=float))
        self._add("robot_pose_est", np.asarray(s.robot_poses_est, dtype=float))
        self._add("robot_cov", np.asarray(s.robot_covs, dtype=float))
        self._add("target_state", np.asarray(s.target_states_true, dtype=float))
        self._add("plan_xy", planned_paths(s.references, s.t_s, self._scenario.planner.horizon_s,
                                           self._samples).astype(np.float32))
        self._add("roles", tuple(s.roles))
        nbv = np.full((n, 2), np.nan)
        if s.nbv_goals is not None:
            g = np.asarray(s.nbv_goals, dtype=float).reshape(-1, 2)
            nbv[:len(g)] = g[:n]
        self._add("nbv_goals", nbv)
        assign = np.full(n, -1, dtype=np.int64)
        for r, tid in s.assignment.items():
            if 0 <= r < n:
                assign[r] = tid
        self._add("assignment", assign)
        self._add("tracking_error_m", np.asarray(s.tracking_error_m, dtype=float))
        self._add("expected_untracked", float(s.expected_untracked))
        w_prim, _, _ = primary_components(s.untracked, self._scenario.arena.bounds)
        self._add("components_primary", len(w_prim))
        self._add("components_total", s.untracked.n_components)
        for tr in s.tracks:
            self._tracks.append((k, tr.id, np.asarray(tr.mean, float), np.asarray(tr.cov, float)))
        self._add_tracking(s)
        for d in s.detections:
            self._dets.append((k, d.robot, d.source, np.asarray(d.xy_m, float)))
        self._stats.append(_numeric_stats(s.stats))
        if k % self._every == 0:
            self._heat.append(np.array(belief_heatmap(s.untracked, s.untracked_scale, self._grid,
                                                      self._obstacles)))
            self._heat_t.append(float(s.t_s))
        self._k += 1
        self.log_time_s += time.perf_counter() - t0

    def _add_tracking(self, s: StepSnapshot) -> None:
        """The step's tracking metrics: the episode's, or scored here from the snapshot
        (all OIs present) when no episode scored it."""
        truth = np.asarray(s.target_states_true, dtype=float).reshape(-1, 4)[:, :2]
        tracking = s.tracking
        if tracking is None:
            if self._score is None:
                self._score = TrackingScore(len(truth), self._scenario.metrics)
            tracking = self._score.step(truth, [tr.id for tr in s.tracks],
                                        np.array([np.asarray(tr.mean)[:2] for tr in s.tracks],
                                                 dtype=float).reshape(-1, 2))
        for name in _STEP_SERIES:
            self._add(name, float(getattr(tracking, name)))
        self._add("oi_present", np.asarray(tracking.oi_present, dtype=bool))
        self._add("oi_track", np.asarray(tracking.oi_track, dtype=np.int64))
        self._track_oi.extend(int(i) for i in tracking.track_oi)

    def on_tick(self, world: Any, t_s: float) -> None:
        """Nothing at the control rate."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The file's arrays (what :meth:`close` writes)."""
        s, r = self._scenario, self._rows
        n, m = s.robots.count, s.targets.count
        k = self._k

        def stack(name: str, shape: tuple[int, ...], dtype: Any = float) -> np.ndarray:
            return np.array(r[name], dtype=dtype) if k else np.zeros((0, *shape), dtype=dtype)

        keys = sorted({key for st in self._stats for key in st})
        stats = np.full((k, len(keys)), np.nan)
        for i, st in enumerate(self._stats):
            for j, key in enumerate(keys):
                stats[i, j] = st.get(key, np.nan)
        grid = self._grid
        out = {
            "version": np.array(TRAJECTORY_VERSION),
            "scenario_name": np.array(s.name), "seed": np.array(s.seed),
            "dt_s": np.array(s.planner.dt_s), "horizon_s": np.array(s.planner.horizon_s),
            "arena_bounds": np.array(s.arena.bounds, dtype=float),
            "obstacles": np.array(self._obstacles, dtype=float).reshape(-1, 4),
            "sensor_range_m": np.array(self._det.range_m),
            "sensor_fov_rad": np.array(self._det.fov_rad),
            "t_s": stack("t_s", ()),
            "robot_pose_true": stack("robot_pose_true", (n, 3)),
            "robot_pose_est": stack("robot_pose_est", (n, 3)),
            "robot_cov": stack("robot_cov", (n, 3, 3)),
            "target_state": stack("target_state", (m, 4)),
            "plan_xy": stack("plan_xy", (n, self._samples, 2), np.float32),
            "roles": np.array(r["roles"], dtype=str) if k else np.zeros((0, n), dtype="<U1"),
            "nbv_goals": stack("nbv_goals", (n, 2)),
            "assignment": stack("assignment", (n,), np.int64),
            "tracking_error_m": stack("tracking_error_m", (n,)),
            "track_step": np.array([t[0] for t in self._tracks], dtype=np.int64),
            "track_id": np.array([t[1] for t in self._tracks], dtype=np.int64),
            "track_mean": np.array([t[2] for t in self._tracks], dtype=float).reshape(-1, 4),
            "track_cov": np.array([t[3] for t in self._tracks], dtype=float).reshape(-1, 4, 4),
            "det_step": np.array([d[0] for d in self._dets], dtype=np.int64),
            "det_robot": np.array([d[1] for d in self._dets], dtype=np.int64),
            "det_source": np.array([d[2] for d in self._dets], dtype=np.int64),
            "det_xy": np.array([d[3] for d in self._dets], dtype=float).reshape(-1, 2),
            "expected_untracked": stack("expected_untracked", ()),
            "components_primary": stack("components_primary", (), np.int64),
            "components_total": stack("components_total", (), np.int64),
            "heat_t_s": np.array(self._heat_t, dtype=float),
            "heat": (np.array(self._heat, dtype=np.float32) if self._heat
                     else np.zeros((0, *grid.shape), dtype=np.float32)),
            "heat_extent": np.array(grid.extent, dtype=float),
            "stats_keys": np.array(keys, dtype=str),
            "stats": stats,
            **{name: stack(name, ()) for name in _STEP_SERIES},
            "oi_present": stack("oi_present", (m,), bool),
            "oi_track": stack("oi_track", (m,), np.int64),
            "track_oi": np.array(self._track_oi, dtype=np.int64),
        }
        return out

    def close(self) -> Path:
        """Write the file atomically."""
        buf = io.BytesIO()
        np.savez_compressed(buf, **self.arrays())
        return write_bytes_atomic(self._path, buf.getvalue())

    def abort(self) -> None:
        """Nothing was written yet; drop what was collected."""
        self._rows.clear()


def load_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """Read ``trajectory.npz`` (or a run folder holding one).

    Raises
    ------
    TrajectoryError
        With a one-line message naming the path, if the file is missing, is not
        an ``.npz`` archive, has another version or lacks or misshapes a field.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "trajectory.npz"
    if not p.is_file():
        raise TrajectoryError(f"{p}: no such file (run `jet-mj run ... --out DIR` first)")
    if not zipfile.is_zipfile(p):
        raise TrajectoryError(f"{p}: not a trajectory file (not an .npz archive)")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile, pickle refusal, truncation: all "corrupt"
        raise TrajectoryError(f"{p}: not a readable trajectory file ({type(exc).__name__}: "
                              f"{exc})".splitlines()[0]) from None
    version = int(data.get("version", -1))
    if version != TRAJECTORY_VERSION:
        raise TrajectoryError(f"{p}: trajectory version {version}, expected {TRAJECTORY_VERSION}")
    kwargs: dict[str, Any] = {}
    for f in fields(Trajectory):
        if f.name not in data and f.name in _ADDED_LATER:
            continue  # a file written before the field existed: None
        if f.name not in data:
            raise TrajectoryError(f"{p}: field {f.name!r} missing")
        v = data[f.name]
        if f.type in ("str",):
            v = str(v)
        elif f.type in ("int",):
            v = int(v)
        elif f.type in ("float",):
            v = float(v)
        kwargs[f.name] = v
    traj = Trajectory(**kwargs)
    k, n = traj.n_steps, traj.robot_pose_true.shape[1] if traj.robot_pose_true.ndim == 3 else -1
    checks = {"robot_pose_est": (k, n, 3), "robot_cov": (k, n, 3, 3), "roles": (k, n),
              "assignment": (k, n), "nbv_goals": (k, n, 2), "tracking_error_m": (k, n)}
    if any(getattr(traj, name) is not None for name in _ADDED_LATER):  # all or none
        m = traj.target_state.shape[1] if traj.target_state.ndim == 3 else -1
        checks.update({name: (k,) for name in _STEP_SERIES})
        checks.update({"oi_present": (k, m), "oi_track": (k, m),
                       "track_oi": traj.track_id.shape})
    for name, shape in checks.items():
        if getattr(traj, name) is None:
            raise TrajectoryError(f"{p}: field {name!r} missing")
        if getattr(traj, name).shape != shape:
            raise TrajectoryError(f"{p}: field {name!r} has shape {getattr(traj, name).shape}, "
                                  f"expected {shape}")
    if traj.heat.ndim != 3 or len(traj.heat) != len(traj.heat_t_s):
        raise TrajectoryError(f"{p}: heat maps and their times disagree")
    return traj


__all__ = ["TRAJECTORY_VERSION", "Trajectory", "TrajectoryError", "TrajectoryRecorder",
           "load_trajectory"]
