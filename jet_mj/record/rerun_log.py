"""The Rerun recording of an episode (``DIR/recording.rrd``).

Layout
------
Time is the ``sim_time`` timeline (seconds of simulated time). Entity paths:

=====================================  ===============  =========================================
path                                   archetype        what
=====================================  ===============  =========================================
``world``                              Transform3D      static y flip (Rerun's 2-D views are y-down)
``world/arena``                        LineStrips2D     static: the walls' inner outline
``world/obstacles``                    Boxes2D          static: box obstacles
``world/robots/estimated``             Points2D         estimated positions in the role colour;
                                                        label ``rN role`` on hover
``world/robots/estimated/heading``     Arrows2D         estimated headings
``world/robots/estimated/covariance``  LineStrips2D     3-sigma position ellipses
``world/robots/true``                  Points2D         true positions
``world/robots/true/heading``          Arrows2D         true headings
``world/robots/fov``                   LineStrips2D     field of view (from the estimated pose)
``world/robots/plan``                  LineStrips2D     planned trajectory over ``[t, t + T]``
``world/robots/nbv``                   Points2D         NBV goals (planners that have them)
``world/assignment``                   LineStrips2D     robot -> assigned track
``world/targets/true``                 Points2D         true OI positions
``world/tracks/mean``                  Points2D         track means
``world/tracks/covariance``            LineStrips2D     3-sigma ellipses of the tracks
``world/detections``                   Points2D         this step's detections (world frame)
``world/labels``                       Points2D         the visible labels ``rN``, ``OIj``, ``Tk``
                                                        beside their markers, placed so that they
                                                        do not overlap (:func:`place_labels`)
``world/belief/heatmap``               Image            untracked-OI density (every k-th step),
                                                        registered to the arena by a static
                                                        Transform3D
``world/belief/components``            LineStrips2D     2-sigma ellipses of the top-weighted
                                                        components centred in the arena, cut at
                                                        the walls (every k-th step)
``legend``                             TextDocument     what the glyphs are and each robot's role
                                                        (when the roles change)
``plots/localization/cov_norm_m2``     Scalars          per robot, see :func:`covariance_norm`
``plots/tracks/cov_norm_m2/track<k>``  Scalars          per track
``plots/controller/tracking_error_m``  Scalars          per robot, distance to the reference
``plots/detection/...``                Scalars          ``count``; ``assigned_seen`` (share of
                                                        assigned robots that saw their OI this
                                                        step); ``predicted_at_horizon`` and
                                                        ``realised_at_horizon`` (at each
                                                        ``t0 + T``, see ``_horizon``)
``plots/belief/...``                   Scalars          ``components`` (primaries),
                                                        ``components_total`` (with mirror
                                                        images), ``expected_untracked``,
                                                        ``max_density_m-2``
``plots/planner/<unit>/<key>``         Scalars          every numeric entry of
                                                        ``StepSnapshot.stats``, in the folder of
                                                        its unit (:func:`planner_unit`; lists
                                                        give one series per element)
``log/planner``                        TextLog          non-numeric stats, when they change
``log/faults``                         TextLog          a fault starting (WARN) or ending (INFO)
``plots/faults/active``                Scalars          number of faults active at each step
``plots/recorder/log_ms``              Scalars          this recorder's own time per step
``meta/scenario``                      TextDocument     static: the resolved scenario (TOML)
=====================================  ===============  =========================================

The default blueprint (:func:`jet_mj.record.rerun_view.default_blueprint`)
shows one unit per time-series panel; the file ends with one whose planner
panels are those that hold data.

Cost
----
A ``log`` call costs about 100 us in the Python SDK, so the per-step data
are buffered and sent with ``send_columns`` every :attr:`RerunParams.flush_every`
steps: one call per entity per flush, robots batched in each row. Only the
heat map and the GM components (every k-th step) go through ``log``. The
file is written to a temporary name and renamed on :meth:`RerunRecorder.close`;
:meth:`RerunRecorder.abort` removes it.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from jet_mj.atomic_io import unique_temp_path
from jet_mj.record import (
    DETECTION_COLOUR,
    OBSTACLE_COLOUR,
    ROLE_COLOURS,
    TRACK_COLOUR,
    TRUE_OI_COLOUR,
    WALL_COLOUR,
    HeatmapGrid,
    belief_heatmap,
    colourise,
    covariance_norm,
    ellipse_polylines,
    planned_paths,
    primary_components,
    role_colour,
)
from jet_mj.record.rerun_view import (
    PLANNER_PANELS,
    LabelStyle,
    arena_bounds_2d,
    clip_polylines,
    default_blueprint,
    lighten,
    place_labels,
    planner_unit,
    top_components,
)
from jet_mj.record.snapshot import StepSnapshot
from jet_mj.scenario import Scenario
from jet_mj.sensing.detector import DetectionModel

TIMELINE = "sim_time"
# Mahalanobis radius^2 of the 99.7 % region of a 2-D Gaussian ("3 sigma" in 2-D).
_GATE_3SIGMA_2D = 11.62
NBV_RADIUS_M = 0.12
COMPONENT_COLOUR = (120, 220, 120)
#: How far label text is mixed with white (:func:`jet_mj.record.rerun_view.lighten`).
LABEL_TINT = 0.7
LEGEND_TEXT = (
    "**rN** robot N in its role's colour: heading, 3-sigma ellipse, field of view, planned "
    "path, NBV goal (small disc); dark dot: true pose. **OIj** true OI. **Tk** track k, "
    "3-sigma. Dots: detections. Green: heaviest belief components (2-sigma). Heat map: "
    "untracked-OI density. Hover for full labels.")
TRACK_RADIUS_M = 0.08
#: The arena view's longer side in the default layout of a 1600x1000 viewer, px
#: (the scale the labels are laid out for).
LABEL_VIEW_PX = 720.0


@dataclass(frozen=True, kw_only=True)
class RerunParams:
    """What the recording holds and how it is written.

    Attributes
    ----------
    heatmap_every : planning steps between belief heat maps and GM component
        ellipses (1 = every step).
    heatmap_cell_m : heat-map cell size, m.
    plan_samples : points per planned trajectory over ``[t, t + T]``.
    flush_every : planning steps buffered before one columnar send per entity
        (a live viewer sees the data in blocks of this many steps).
    robot_sigma, track_sigma, component_sigma : Mahalanobis radii of the
        robot, track and GM-component ellipses.
    belief_components_shown : the most GM components drawn, the heaviest of those
        centred inside the arena (0: none). Their ellipses are cut at the walls.
    spawn : also stream to a Rerun viewer (spawned) when one can be shown.
    """

    heatmap_every: int = 5
    heatmap_cell_m: float = 0.25
    plan_samples: int = 21
    flush_every: int = 50
    robot_sigma: float = 3.0
    track_sigma: float = 3.0
    component_sigma: float = 2.0
    belief_components_shown: int = 16
    spawn: bool = False

    def __post_init__(self) -> None:
        for name in ("heatmap_every", "plan_samples", "flush_every", "belief_components_shown"):
            v = getattr(self, name)
            low = 0 if name == "belief_components_shown" else 1
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"RerunParams.{name} = {v!r}: must be an integer >= {low}")
        if self.plan_samples < 2:
            raise ValueError(f"RerunParams.plan_samples = {self.plan_samples}: must be >= 2")
        for name in ("heatmap_cell_m", "robot_sigma", "track_sigma", "component_sigma"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"RerunParams.{name} = {v!r}: must be a positive number")


def viewer_available() -> bool:
    """True if a Rerun viewer can be spawned here (a ``rerun`` executable and a display)."""
    if shutil.which("rerun") is None:
        return False
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _rgba(rgb: Sequence[int], alpha: int = 255) -> np.ndarray:
    return np.array([*rgb, alpha], dtype=np.uint8)


class _Column:
    """Per-step rows of one entity, sent as columns (``send_columns``) on flush."""

    def __init__(self, archetype: type) -> None:
        self.archetype = archetype
        self.times: list[float] = []
        self.lengths: list[int] = []
        self.fields: dict[str, list[Any]] = {}

    def add(self, t_s: float, length: int, **fields: Any) -> None:
        """One row at ``t_s`` with ``length`` instances; each field has ``length`` entries."""
        self.times.append(t_s)
        self.lengths.append(length)
        for name, value in fields.items():
            self.fields.setdefault(name, []).append(value)

    def flush(self, rec: rr.RecordingStream, path: str) -> None:
        if not self.times:
            return
        cols: dict[str, Any] = {}
        for name, parts in self.fields.items():
            if name == "labels":
                cols[name] = [item for part in parts for item in part]
            elif name == "strips" and len({np.shape(part)[1:] for part in parts}) != 1:
                cols[name] = [strip for part in parts for strip in part]
            else:
                # One (rows, points, 2) array takes Rerun's numpy fast path.
                cols[name] = np.concatenate([np.asarray(part) for part in parts])
        rec.send_columns(
            path, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(self.times))],
            columns=self.archetype.columns(**cols).partition(self.lengths))
        self.times, self.lengths, self.fields = [], [], {}


class RerunRecorder:
    """Writes one episode to an ``.rrd`` file (see the module docstring for the layout).

    Parameters
    ----------
    path : final location of the recording.
    scenario : the resolved scenario (arena, obstacles, counts, sensor).
    params : what to record; defaults are the command line's.
    scenario_toml : the scenario as TOML, stored as ``meta/scenario`` (optional).
    """

    def __init__(self, path: str | os.PathLike[str], scenario: Scenario,
                 params: RerunParams | None = None, *, scenario_toml: str | None = None) -> None:
        self.params = params or RerunParams()
        self._path = Path(path)
        self._tmp = unique_temp_path(self._path)  # never another process's
        self._scenario = scenario
        self._n = scenario.robots.count
        self._dt = scenario.planner.dt_s
        self._horizon_s = scenario.planner.horizon_s
        self._bounds = scenario.arena.bounds
        self._obstacles = tuple((*ob.center_m, *ob.half_size_m) for ob in scenario.obstacles)
        self._grid = HeatmapGrid.over(self._bounds, self.params.heatmap_cell_m)
        self._detector = DetectionModel.from_config(scenario.sensor)
        self._fov_shape = self._fov_outline(self._detector)
        self._accel_q = scenario.targets.accel_noise_q
        self._last_goals: np.ndarray | None = None
        # Horizon under way: (end time s, {(robot, track id): predicted P(detect)}).
        self._pending: tuple[float, dict[tuple[int, int], float]] | None = None
        self._step = 0
        self._last_text: dict[str, str] = {}
        self._faults_before: tuple[str, ...] = ()
        self._columns: dict[str, _Column] = {}
        self._roles_key: tuple[str, ...] | None = None
        self._roles_rgba = np.zeros((0, 4), dtype=np.uint8)
        self._label_colours = np.zeros((0, 4), dtype=np.uint8)
        self._oi_label_rgba = _rgba(lighten(TRUE_OI_COLOUR, LABEL_TINT))
        self._track_label_rgba = _rgba(lighten(TRACK_COLOUR, LABEL_TINT))
        self._legend_roles: tuple[str, ...] | None = None
        self._planner_units: set[str] = set()
        x0, x1, y0, y1 = self._view = arena_bounds_2d(scenario)
        self._label_style = LabelStyle(px_per_m=LABEL_VIEW_PX / max(x1 - x0, y1 - y0))
        self.log_time_s = 0.0  # this recorder's own wall time, s
        self.spawned = False

        self._rec = rr.RecordingStream("jet-mj", recording_id=f"{scenario.name}-{scenario.seed}")
        blueprint = default_blueprint(scenario)
        if self.params.spawn and viewer_available():
            rr.spawn(connect=False, recording=self._rec)
            self._rec.set_sinks(rr.FileSink(self._tmp), rr.GrpcSink(),
                                default_blueprint=blueprint)
            self.spawned = True
        else:
            self._rec.save(self._tmp, default_blueprint=blueprint)
        self._rec.send_recording_name(f"{scenario.name} seed {scenario.seed}")
        self._log_static(scenario_toml)

    # -- static -----------------------------------------------------------

    def _log_static(self, scenario_toml: str | None) -> None:
        rec, s = self._rec, self._scenario
        xmin, xmax, ymin, ymax = self._bounds
        rec.log("world", rr.Transform3D(mat3x3=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]), static=True)
        rec.log("world/arena", rr.LineStrips2D(
            [[[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]]],
            colors=[WALL_COLOUR], radii=[0.05], draw_order=1.0), static=True)
        if s.obstacles:
            rec.log("world/obstacles", rr.Boxes2D(
                centers=[ob.center_m for ob in s.obstacles],
                half_sizes=[ob.half_size_m for ob in s.obstacles],
                colors=[OBSTACLE_COLOUR], draw_order=2.0), static=True)
        # Image pixel (u, v) -> world (xmin + u cw, ymax - v ch): row 0 is the top edge.
        cw, ch = self._grid.cell_size
        rec.log("world/belief/heatmap", rr.Transform3D(
            translation=[xmin, ymax, 0.0], mat3x3=[[cw, 0, 0], [0, -ch, 0], [0, 0, 1]]),
            static=True)
        # Constant styling once, as static components (splatted over the instances).
        rec.log("world/robots/true", rr.Points2D.from_fields(
            radii=[0.06], colors=[(20, 20, 20)], draw_order=31.0), static=True)
        rec.log("world/robots/true/heading", rr.Arrows2D.from_fields(
            colors=[(20, 20, 20)], radii=[0.015], draw_order=31.0), static=True)
        rec.log("world/robots/estimated", rr.Points2D.from_fields(
            radii=[s.robots.footprint_radius_m], show_labels=False, draw_order=30.0),
            static=True)
        rec.log("world/robots/estimated/heading", rr.Arrows2D.from_fields(
            radii=[0.025], draw_order=30.0), static=True)
        rec.log("world/robots/estimated/covariance", rr.LineStrips2D.from_fields(
            radii=[0.015], draw_order=29.0), static=True)
        rec.log("world/robots/fov", rr.LineStrips2D.from_fields(
            radii=[0.02], draw_order=5.0), static=True)
        rec.log("world/robots/plan", rr.LineStrips2D.from_fields(
            radii=[0.03], draw_order=10.0), static=True)
        rec.log("world/robots/nbv", rr.Points2D.from_fields(
            radii=[NBV_RADIUS_M], show_labels=False, draw_order=11.0), static=True)
        rec.log("world/assignment", rr.LineStrips2D.from_fields(
            radii=[0.02], colors=[(255, 255, 255, 160)], show_labels=False, draw_order=12.0),
            static=True)
        rec.log("world/targets/true", rr.Points2D.from_fields(
            radii=[s.targets.radius_m], colors=[TRUE_OI_COLOUR], show_labels=False,
            draw_order=25.0), static=True)
        rec.log("world/tracks/mean", rr.Points2D.from_fields(
            radii=[TRACK_RADIUS_M], colors=[TRACK_COLOUR], show_labels=False,
            draw_order=26.0), static=True)
        rec.log("world/tracks/covariance", rr.LineStrips2D.from_fields(
            radii=[0.025], colors=[TRACK_COLOUR], draw_order=24.0), static=True)
        rec.log("world/detections", rr.Points2D.from_fields(
            radii=[0.07], colors=[DETECTION_COLOUR], show_labels=False, draw_order=27.0),
            static=True)
        # Points of radius 0: only their labels show, above everything else.
        rec.log("world/labels", rr.Points2D.from_fields(
            radii=[0.0], show_labels=True, draw_order=40.0), static=True)
        rec.log("world/belief/components", rr.LineStrips2D.from_fields(
            radii=[0.012], draw_order=4.0), static=True)
        robots = [f"r{i}" for i in range(self._n)]
        for path in ("plots/localization/cov_norm_m2", "plots/controller/tracking_error_m"):
            rec.log(path, rr.SeriesLines(names=robots, colors=self._robot_palette()),
                    static=True)
        if scenario_toml is not None:
            rec.log("meta/scenario", rr.TextDocument(scenario_toml, media_type="text/plain"),
                    static=True)

    def _robot_palette(self) -> list[tuple[int, int, int]]:
        base = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
        return [base[i % len(base)] for i in range(self._n)]

    @staticmethod
    def _fov_outline(det: DetectionModel, n_arc: int = 48) -> np.ndarray:
        """The field of view's outline in the robot frame, (P, 2) m."""
        r = det.range_m if math.isfinite(det.range_m) else 2.0
        if det.fov_rad >= 2 * math.pi - 1e-9:
            phi = np.linspace(0.0, 2 * math.pi, n_arc + 1)
            return np.column_stack([r * np.cos(phi), r * np.sin(phi)])
        phi = np.linspace(-det.fov_rad / 2, det.fov_rad / 2, n_arc // 2 + 1)
        arc = np.column_stack([r * np.cos(phi), r * np.sin(phi)])
        return np.vstack([[0.0, 0.0], arc, [0.0, 0.0]])

    # -- per step ---------------------------------------------------------

    def _colours(self, roles: tuple[str, ...]) -> np.ndarray:
        """(n, 4) RGBA role colours, cached per role tuple (roles rarely change).

        Their light tints, for the robots' labels, are cached beside them.
        """
        if roles != self._roles_key:
            self._roles_key = roles
            rgb = [role_colour(r, i) for i, r in enumerate(roles)]
            self._roles_rgba = np.array([_rgba(c) for c in rgb], dtype=np.uint8).reshape(-1, 4)
            self._label_colours = np.array([_rgba(lighten(c, LABEL_TINT)) for c in rgb],
                                           dtype=np.uint8).reshape(-1, 4)
        return self._roles_rgba

    def _col(self, path: str, archetype: type) -> _Column:
        col = self._columns.get(path)
        if col is None:
            col = self._columns[path] = _Column(archetype)
        return col

    def _scalar(self, path: str, t: float, values: Any) -> None:
        v = np.atleast_1d(np.asarray(values, dtype=float)).ravel()
        self._col(path, rr.Scalars).add(t, len(v), scalars=v)

    def log_step(self, snapshot: StepSnapshot) -> None:
        """Buffer one planning step (and log the heat map on every k-th step)."""
        t0 = time.perf_counter()
        s, p, n, t = snapshot, self.params, self._n, float(snapshot.t_s)
        colours = self._colours(s.roles)
        est, true = np.asarray(s.robot_poses_est), np.asarray(s.robot_poses_true)
        c_est, s_est = np.cos(est[:, 2]), np.sin(est[:, 2])
        heading_est = 0.4 * np.column_stack([c_est, s_est])
        heading_true = 0.3 * np.column_stack([np.cos(true[:, 2]), np.sin(true[:, 2])])
        labels = [f"r{i} {role}" for i, role in enumerate(s.roles)]
        m = len(s.target_states_true)
        oi_xy = np.asarray(s.target_states_true, dtype=float)[:, :2].reshape(m, 2)
        k = len(s.tracks)
        means = np.array([tr.mean[:2] for tr in s.tracks], dtype=float).reshape(k, 2)
        covs = np.array([tr.cov[:2, :2] for tr in s.tracks], dtype=float).reshape(k, 2, 2)

        self._col("world/robots/estimated", rr.Points2D).add(
            t, n, positions=est[:, :2], colors=colours, labels=labels)
        self._col("world/robots/estimated/heading", rr.Arrows2D).add(
            t, n, origins=est[:, :2], vectors=heading_est, colors=colours)
        ell = ellipse_polylines(est[:, :2], s.robot_covs, p.robot_sigma)
        self._col("world/robots/estimated/covariance", rr.LineStrips2D).add(
            t, n, strips=ell, colors=colours)
        self._col("world/robots/true", rr.Points2D).add(t, n, positions=true[:, :2])
        self._col("world/robots/true/heading", rr.Arrows2D).add(
            t, n, origins=true[:, :2], vectors=heading_true)
        rot = np.stack([np.stack([c_est, -s_est], -1), np.stack([s_est, c_est], -1)], -2)
        fov = est[:, None, :2] + np.einsum("nij,pj->npi", rot, self._fov_shape)
        self._col("world/robots/fov", rr.LineStrips2D).add(t, n, strips=fov, colors=colours)
        plans = planned_paths(s.references, t, self._horizon_s, p.plan_samples)
        self._col("world/robots/plan", rr.LineStrips2D).add(t, n, strips=plans, colors=colours)
        if s.nbv_goals is not None:
            goals = np.asarray(s.nbv_goals, dtype=float).reshape(-1, 2)
            self._col("world/robots/nbv", rr.Points2D).add(
                t, len(goals), positions=goals, colors=colours[:len(goals)],
                labels=[f"NBV goal of r{i}" for i in range(len(goals))])

        self._col("world/targets/true", rr.Points2D).add(
            t, m, positions=oi_xy, labels=[f"OI{j} (true)" for j in range(m)])

        tracks = {tr.id: tr for tr in s.tracks}
        self._col("world/tracks/mean", rr.Points2D).add(
            t, k, positions=means, labels=[f"track {tr.id}" for tr in s.tracks])
        avoid = [est[:, :2] + heading_est, est[:, :2] + 0.5 * heading_est]
        if s.nbv_goals is not None:
            avoid.append(np.asarray(s.nbv_goals, dtype=float).reshape(-1, 2))
        self._labels(t, est[:, :2], oi_xy, means, [tr.id for tr in s.tracks],
                     self._label_colours, np.vstack(avoid))
        self._legend(t, s.roles)
        self._col("world/tracks/covariance", rr.LineStrips2D).add(
            t, k, strips=ellipse_polylines(means, covs, p.track_sigma))
        pairs = [(r, tid) for r, tid in sorted(s.assignment.items()) if tid in tracks]
        links = np.array([[est[r, :2], tracks[tid].mean[:2]] for r, tid in pairs],
                         dtype=float).reshape(len(pairs), 2, 2)
        self._col("world/assignment", rr.LineStrips2D).add(
            t, len(pairs), strips=links, labels=[f"r{r} -> track {tid}" for r, tid in pairs])
        d = len(s.detections)
        det_xy = np.array([dr.xy_m for dr in s.detections], dtype=float).reshape(d, 2)
        self._col("world/detections", rr.Points2D).add(
            t, d, positions=det_xy, labels=[f"detection by r{dr.robot}" for dr in s.detections])

        # Time series.
        self._scalar("plots/localization/cov_norm_m2", t, covariance_norm(s.robot_covs))
        self._scalar("plots/controller/tracking_error_m", t, s.tracking_error_m)
        for tr, norm in zip(s.tracks, covariance_norm(covs) if k else (), strict=True):
            self._scalar(f"plots/tracks/cov_norm_m2/track{tr.id}", t, norm)
        self._scalar("plots/detection/count", t, d)
        if pairs:
            self._scalar("plots/detection/assigned_seen", t,
                         np.mean([self._seen(s, r, tracks[tid]) for r, tid in pairs]))
        self._horizon(s, t, pairs, tracks, plans)
        w_prim, _, _ = primary_components(s.untracked, self._bounds)
        self._scalar("plots/belief/components", t, len(w_prim))
        self._scalar("plots/belief/components_total", t, s.untracked.n_components)
        self._scalar("plots/belief/expected_untracked", t, s.expected_untracked)
        self._log_stats(t, s.stats)
        self._log_faults(t, s.active_faults)

        if self._step % p.heatmap_every == 0:
            self._log_belief(t, s)
        self._step += 1
        dt_ms = 1e3 * (time.perf_counter() - t0)
        self._scalar("plots/recorder/log_ms", t, dt_ms)
        if self._step % p.flush_every == 0:
            self._flush()
        self.log_time_s += time.perf_counter() - t0

    @staticmethod
    def _seen(s: StepSnapshot, robot: int, track: Any) -> bool:
        """Did ``robot`` detect something inside ``track``'s 3-sigma gate at this step?"""
        cov = np.asarray(track.cov)[:2, :2]
        for dr in s.detections:
            if dr.robot == robot:
                e = np.asarray(dr.xy_m) - np.asarray(track.mean)[:2]
                if e @ np.linalg.solve(cov, e) <= _GATE_3SIGMA_2D:
                    return True
        return False

    def _predicted(self, s: StepSnapshot, robot: int, track: Any, goal: np.ndarray,
                   heading: float) -> float:
        """P(robot detects track at t + T) from the NBV goal (eq. intProbDetect).

        The track is propagated over T with the near-constant-velocity model
        (white-noise acceleration ``targets.accel_noise_q``); the robot sits at
        its NBV goal with its current position covariance.
        """
        T, q = self._horizon_s, self._accel_q
        i2 = np.eye(2)
        F = np.block([[i2, T * i2], [0 * i2, i2]])
        Q = q * np.block([[T**3 / 3 * i2, T**2 / 2 * i2], [T**2 / 2 * i2, T * i2]])
        mean = F @ np.asarray(track.mean, dtype=float)
        cov = F @ np.asarray(track.cov, dtype=float) @ F.T + Q
        try:
            return self._detector.expected_prob(np.array([goal[0], goal[1], heading]),
                                                np.asarray(s.robot_covs[robot])[:2, :2],
                                                mean[:2], cov[:2, :2])
        except ValueError:
            return math.nan

    def _horizon(self, s: StepSnapshot, t: float, pairs: list[tuple[int, int]],
                 tracks: dict[int, Any], plans: np.ndarray) -> None:
        """Predicted vs realised detection of the assigned OIs at the end of each horizon.

        A horizon starts when the NBV goals change; at ``t0 + T`` the mean
        predicted probability and the share of assigned robots that saw their
        OI are logged side by side (``plots/detection/predicted_at_horizon``,
        ``plots/detection/realised_at_horizon``).
        """
        if self._pending is not None and t >= self._pending[0] - 1e-6:
            _, preds = self._pending
            self._pending = None
            realised = [float(self._seen(s, r, tracks[tid])) for (r, tid) in preds
                        if tid in tracks]
            predicted = [p for p in preds.values() if math.isfinite(p)]
            if predicted:
                self._scalar("plots/detection/predicted_at_horizon", t, np.mean(predicted))
            if realised:
                self._scalar("plots/detection/realised_at_horizon", t, np.mean(realised))
        if s.nbv_goals is None:
            return
        goals = np.asarray(s.nbv_goals, dtype=float).reshape(-1, 2)
        if self._last_goals is not None and np.array_equal(goals, self._last_goals):
            return
        self._last_goals = goals.copy()
        preds = {}
        for r, tid in pairs:
            if r < len(goals):
                d = plans[r, -1] - plans[r, -2]
                heading = math.atan2(d[1], d[0]) if np.hypot(*d) > 1e-9 else 0.0
                preds[(r, tid)] = self._predicted(s, r, tracks[tid], goals[r], heading)
        self._pending = (t + self._horizon_s, preds) if preds else None

    def _log_stats(self, t: float, stats: dict[str, Any], prefix: str = "") -> None:
        for key, value in stats.items():
            name = f"{prefix}{key}"
            if isinstance(value, dict):
                self._log_stats(t, value, prefix=f"{name}/")
                continue
            unit = planner_unit(name)
            path = f"plots/planner/{unit}/" + "/".join(rr.escape_entity_path_part(part)
                                                         for part in name.split("/"))
            if isinstance(value, bool | int | float | np.number | np.bool_):
                self._scalar(path, t, float(value))
                self._planner_units.add(unit)
            elif isinstance(value, list | tuple | np.ndarray) and len(value) and all(
                    isinstance(v, bool | int | float | np.number) for v in np.ravel(value)):
                self._scalar(path, t, np.asarray(value, dtype=float))
                self._planner_units.add(unit)
            else:
                text = f"{name}: {value}"
                if self._last_text.get(name) != text:
                    self._last_text[name] = text
                    self._rec.set_time(TIMELINE, duration=t)
                    self._rec.log("log/planner", rr.TextLog(text, level="INFO"))

    def _log_faults(self, t: float, active: tuple[str, ...]) -> None:
        """A text line when a fault starts or ends, and the count of active faults."""
        before = self._faults_before
        if self._scenario.faults:
            self._scalar("plots/faults/active", t, len(active))
        if tuple(active) != tuple(before):
            self._rec.set_time(TIMELINE, duration=t)
            for label in active:
                if label not in before:
                    self._rec.log("log/faults", rr.TextLog(f"fault starts: {label}",
                                                           level="WARN"))
            for label in before:
                if label not in active:
                    self._rec.log("log/faults", rr.TextLog(f"fault ends: {label}",
                                                           level="INFO"))
        self._faults_before = tuple(active)

    def _log_belief(self, t: float, s: StepSnapshot) -> None:
        rec = self._rec
        rec.set_time(TIMELINE, duration=t)
        dens = belief_heatmap(s.untracked, s.untracked_scale, self._grid, self._obstacles)
        vmax = float(dens.max())
        rgba = np.empty((*dens.shape, 4), dtype=np.uint8)
        rgba[..., :3] = colourise(dens[::-1], vmax)  # row 0 at the top (ymax)
        rgba[..., 3] = 190
        rec.log("world/belief/heatmap", rr.Image(rgba, color_model="RGBA", draw_order=-20.0))
        self._scalar("plots/belief/max_density_m-2", t, vmax)
        w, mu, cov = top_components(*primary_components(s.untracked, self._bounds),
                                    self.params.belief_components_shown)
        strips: list[np.ndarray] = []
        cols = np.zeros((0, 4), dtype=np.uint8)
        if len(w):
            alpha = np.clip(40 + 215 * w / w.max(), 40, 255).astype(np.uint8)
            rgba = np.column_stack([np.tile(COMPONENT_COLOUR, (len(w), 1)), alpha])
            strips, owner = clip_polylines(
                ellipse_polylines(mu, cov, self.params.component_sigma, n_points=33),
                self._bounds)
            cols = rgba[owner].astype(np.uint8)
        # Logged also when empty, so the last step's ellipses do not linger.
        rec.log("world/belief/components", rr.LineStrips2D(strips, colors=cols))

    def _labels(self, t: float, robots: np.ndarray, ois: np.ndarray, tracks: np.ndarray,
                track_ids: Sequence[int], colours: np.ndarray, avoid: np.ndarray) -> None:
        """The visible labels ``rN``, ``OIj``, ``Tk`` beside their markers (``world/labels``)."""
        n, m, k = len(robots), len(ois), len(tracks)
        texts = ([f"r{i}" for i in range(n)] + [f"OI{j}" for j in range(m)]
                 + [f"T{tid}" for tid in track_ids])
        kinds = ["robot"] * n + ["oi"] * m + ["track"] * k
        radii = np.concatenate([np.full(n, self._scenario.robots.footprint_radius_m),
                                np.full(m, self._scenario.targets.radius_m),
                                np.full(k, TRACK_RADIUS_M)])
        anchors = np.vstack([robots, ois, tracks]).reshape(-1, 2)
        xy = place_labels(anchors, radii, texts, kinds, self._label_style, self._view,
                          avoid=avoid, avoid_radius_m=NBV_RADIUS_M)
        rgba = np.vstack([colours, np.tile(self._oi_label_rgba, (m, 1)),
                          np.tile(self._track_label_rgba, (k, 1))])
        self._col("world/labels", rr.Points2D).add(
            t, len(texts), positions=xy, colors=rgba, labels=texts)

    def _legend(self, t: float, roles: tuple[str, ...]) -> None:
        """``legend``: what the glyphs are, and the robots' roles (when they change)."""
        if roles == self._legend_roles:
            return
        self._legend_roles = roles
        who = " · ".join(f"**r{i}** {role}" for i, role in enumerate(roles))
        self._rec.set_time(TIMELINE, duration=t)
        self._rec.log("legend", rr.TextDocument(f"{who}\n\n{LEGEND_TEXT}",
                                                media_type="text/markdown"))

    def _flush(self) -> None:
        for path, col in self._columns.items():
            col.flush(self._rec, path)

    def on_tick(self, world: object, t_s: float) -> None:
        """Nothing at the control rate: the recording samples every planning step."""

    def close(self) -> Path:
        """Send what is buffered and the final blueprint, close and move the file into place.

        The final blueprint has a planner panel for each unit folder that holds
        data (:func:`jet_mj.record.rerun_view.planner_unit`); opening the file
        shows it.
        """
        self._flush()
        units = [u for u in PLANNER_PANELS if u in self._planner_units]
        self._rec.send_blueprint(default_blueprint(self._scenario, units),
                                 make_active=True, make_default=True)
        self._rec.flush()
        self._rec.disconnect()
        os.replace(self._tmp, self._path)
        return self._path

    def abort(self) -> None:
        """Drop the partial recording (the run failed)."""
        self._rec.disconnect()
        self._tmp.unlink(missing_ok=True)


def step_entity_paths() -> tuple[str, ...]:
    """The per-step entity paths every recording has (for checks and docs)."""
    return ("world/robots/estimated", "world/robots/estimated/heading",
            "world/robots/estimated/covariance", "world/robots/true",
            "world/robots/true/heading", "world/robots/fov", "world/robots/plan",
            "world/targets/true", "world/tracks/mean", "world/tracks/covariance",
            "world/assignment", "world/detections", "world/labels")


__all__ = ["ROLE_COLOURS", "RerunParams", "RerunRecorder", "default_blueprint",
           "step_entity_paths", "viewer_available"]
