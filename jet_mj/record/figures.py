"""Figures (matplotlib Agg, PNG and SVG) of a run and of the paper's studies.

* :func:`plot_run` redraws a run from its trajectory file
  (:mod:`jet_mj.record.trajectory`), as ``jet-mj plot DIR`` does;
  :func:`save_run_figures` draws a trajectory already loaded.
* Figure functions on plain inputs (arrays, :class:`StepSnapshot` lists,
  dicts), for the paper's studies, which are built elsewhere:

  - :func:`plot_single_robot` -- Fig. SingleRobot: prior heat map, the robot's
    realised path (blue), the OI's path (red), planned paths (green) every
    0.5 s, one panel per control authority;
  - :func:`plot_multi_robot` -- Fig. MultiRob: snapshots (t in {0, 2, 8} s)
    with the belief, robots, planned paths, NBV triangles, true OIs (red) and
    predicted OI positions at ``t + T`` (yellow);
  - :func:`plot_covariance_distribution` -- Fig. SigmaSS: PMF and CDF of
    covariance norms;
  - :func:`plot_monte_carlo` -- planners side by side, each metric with its
    95 % interval (:func:`mean_ci95`).

Every figure is a :class:`matplotlib.figure.Figure` built without pyplot
(no global state, safe in worker processes); :func:`save_figure` writes it
atomically. The bench's figure is :mod:`jet_mj.bench_figure`'s; the images under
``docs/images/`` are :mod:`jet_mj.docs_images`'s.
"""

from __future__ import annotations

import io
import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jet_mj.atomic_io import write_bytes_atomic
from jet_mj.record import (
    OBSTACLE_COLOUR,
    ROLE_COLOURS,
    ROLE_DESCRIPTIONS,
    ROLE_KINDS,
    HeatmapGrid,
    belief_heatmap,
    covariance_norm,
    hex_colour,
    planned_paths,
    robot_colour,
    role_kind,
)
from jet_mj.record.snapshot import StepSnapshot
from jet_mj.record.trajectory import Trajectory, load_trajectory
from jet_mj.scenario import Scenario

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

# Paper colours: realised robot path blue, OI path red, planned paths green,
# predicted OI positions yellow.
PAPER_BLUE, PAPER_RED, PAPER_GREEN, PAPER_YELLOW = "#1f5fd1", "#d62728", "#2ca02c", "#ffd700"
ROLE_MPL = {kind: hex_colour(rgb) for kind, rgb in ROLE_COLOURS.items()}


# ---------------------------------------------------------------------------
# Drawing helpers
# ---------------------------------------------------------------------------


def new_figure(width_in: float, height_in: float) -> Figure:
    """A pyplot-free Agg figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, stem: str | os.PathLike[str],
                formats: Sequence[str] = ("png", "svg"), dpi: int = 150) -> list[Path]:
    """Write ``stem.<fmt>`` for each format atomically; returns the paths."""
    out = []
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=dpi)
        out.append(write_bytes_atomic(Path(f"{stem}.{fmt}"), buf.getvalue()))
    return out


def draw_arena(ax: Axes, bounds: Sequence[float], obstacles: np.ndarray | Sequence = ()) -> None:
    """Walls, obstacles, equal aspect and limits in metres."""
    from matplotlib.patches import Rectangle

    xmin, xmax, ymin, ymax = bounds
    ax.add_patch(Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, lw=1.5,
                           ec="0.3", zorder=3, gid="_arena"))
    for cx, cy, hx, hy in np.asarray(obstacles, dtype=float).reshape(-1, 4):
        ax.add_patch(Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy,
                               fc=hex_colour(OBSTACLE_COLOUR), ec="0.2", zorder=3,
                               gid="obstacle"))
    pad = 0.02 * max(xmax - xmin, ymax - ymin)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def draw_heatmap(ax: Axes, heat: np.ndarray, extent: Sequence[float], *,
                 cmap: str = "inferno", alpha: float = 1.0, colorbar: bool = False) -> Any:
    """The belief density (row 0 at ymin) as an image registered to world coordinates."""
    im = ax.imshow(np.asarray(heat), origin="lower", extent=tuple(extent), cmap=cmap,
                   alpha=alpha, interpolation="nearest", zorder=0)
    if colorbar:
        ax.figure.colorbar(im, ax=ax, shrink=0.8, label="density (m$^{-2}$)")
    return im


def _triangle(ax: Axes, xy: np.ndarray, heading: float, size: float, **kw: Any) -> None:
    from matplotlib.patches import Polygon

    c, s = math.cos(heading), math.sin(heading)
    local = np.array([[1.0, 0.0], [-0.6, 0.55], [-0.6, -0.55]]) * size
    pts = local @ np.array([[c, s], [-s, c]]) + xy
    ax.add_patch(Polygon(pts, closed=True, **kw))


# ---------------------------------------------------------------------------
# A run: top-down trajectory plot and time series
# ---------------------------------------------------------------------------

START_LABEL = "start: robot, OI"
END_LABEL = "end: robot (heading), OI"


def _legend_below(fig: Figure, handles: Sequence[Any], labels: Sequence[str],
                  ncol: int = 3) -> Any:
    """A figure legend under the axes (outside the data), with tuple handles side by side."""
    from matplotlib.legend_handler import HandlerTuple

    return fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=7,
                      frameon=False, handler_map={tuple: HandlerTuple(ndivide=None, pad=0.6)})


def plot_run_trajectory(traj: Trajectory, *, plan_every_s: float = 0.5) -> Figure:
    """Top-down view of a whole run, with a legend of every glyph under the axes.

    The last saved belief heat map in the background (grey, darker = likelier,
    with its colour bar); each robot's realised path in its identity colour
    (:func:`jet_mj.record.robot_colour`) from a hollow square (start) to a
    filled triangle along its final heading (end); its planned paths every
    ``plan_every_s`` (thin, dashed, the robot's colour) and its NBV goals
    (hollow diamonds, the robot's colour; planners that have them); true OI
    paths (red, from a hollow circle to a filled one); confirmed tracks'
    means (yellow dots) and detections (black crosses); obstacles (brown).
    Every artist's ``gid`` is its legend label (``_arena`` for the walls,
    ``_heatmap`` for the image the colour bar explains).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig = new_figure(7.2, 7.0)
    ax = fig.add_subplot()
    entries: dict[str, Any] = {}
    if len(traj.heat):
        im = draw_heatmap(ax, traj.heat[-1], traj.heat_extent, cmap="Greys", alpha=0.85)
        im.set_gid("_heatmap")
        fig.colorbar(im, ax=ax, shrink=0.8, label=f"untracked-OI density at t = "
                                                  f"{traj.heat_t_s[-1]:.1f} s (m$^{{-2}}$)")
    draw_arena(ax, traj.arena_bounds, traj.obstacles)
    if len(np.asarray(traj.obstacles).reshape(-1, 4)):
        entries["obstacle"] = Patch(fc=hex_colour(OBSTACLE_COLOUR), ec="0.2")
    colours = [hex_colour(robot_colour(i)) for i in range(traj.n_robots)]
    every = max(1, int(round(plan_every_s / traj.dt_s)))
    plan_label = f"planned paths every {plan_every_s:g} s (dashed, robot's colour)"
    for k in range(0, traj.n_steps, every):
        for i, path in enumerate(traj.plan_xy[k]):
            ax.plot(path[:, 0], path[:, 1], color=colours[i], lw=0.6, ls=(0, (3, 2)),
                    alpha=0.7, zorder=4, gid=plan_label)
    if traj.n_steps:
        entries[plan_label] = tuple(Line2D([], [], color=c, lw=0.8, ls=(0, (3, 2)))
                                    for c in colours[:3])
    nbv_label = "NBV goals (robot's colour)"
    for i in range(traj.n_robots):
        goals = traj.nbv_goals[:, i] if traj.n_steps else np.zeros((0, 2))
        goals = goals[np.all(np.isfinite(goals), axis=1)]
        if len(goals):
            new = np.r_[True, np.any(np.diff(goals, axis=0) != 0, axis=1)]
            ax.scatter(goals[new, 0], goals[new, 1], marker="D", s=22, fc="none",
                       ec=colours[i], lw=1.0, zorder=6, gid=nbv_label)
            entries[nbv_label] = Line2D([], [], ls="", marker="D", ms=5, mfc="none",
                                        mec="0.3")
    robot_entries: dict[str, Any] = {}
    for i in range(traj.n_robots):
        p = traj.robot_pose_true[:, i]
        if not len(p):
            continue
        label = f"robot {i}"
        ax.plot(p[:, 0], p[:, 1], color=colours[i], lw=1.6, zorder=5, gid=label)
        robot_entries[label] = Line2D([], [], color=colours[i], lw=1.6)
        ax.plot(*p[0, :2], "s", mfc="none", mec=colours[i], mew=1.5, ms=7, zorder=6,
                gid=START_LABEL)
        _triangle(ax, p[-1, :2], p[-1, 2], 0.25, fc=colours[i], ec="k", lw=0.5, zorder=6,
                  gid=END_LABEL)
    oi_label = "true OI paths"
    for j in range(traj.n_targets):
        q = traj.target_state[:, j]
        if not len(q):
            continue
        ax.plot(q[:, 0], q[:, 1], color=PAPER_RED, lw=1.4, zorder=5, gid=oi_label)
        ax.plot(*q[0, :2], "o", mfc="none", mec=PAPER_RED, mew=1.5, ms=6, zorder=6,
                gid=START_LABEL)
        ax.plot(*q[-1, :2], "o", color=PAPER_RED, mec="k", mew=0.5, ms=6, zorder=6,
                gid=END_LABEL)
        entries[oi_label] = Line2D([], [], color=PAPER_RED, lw=1.4)
    if traj.n_steps:
        robot_marks = (Line2D([], [], ls="", marker="s", mfc="none", mec="0.3", mew=1.5, ms=6),
                       Line2D([], [], ls="", marker="^", mfc="0.5", mec="k", mew=0.5, ms=7))
        oi_marks = (Line2D([], [], ls="", marker="o", mfc="none", mec=PAPER_RED, mew=1.5, ms=6),
                    Line2D([], [], ls="", marker="o", color=PAPER_RED, mec="k", mew=0.5, ms=6))
        entries[START_LABEL] = (robot_marks[0], oi_marks[0]) if traj.n_targets else \
            robot_marks[0]
        entries[END_LABEL] = (robot_marks[1], oi_marks[1]) if traj.n_targets else \
            robot_marks[1]
    track_label = "confirmed tracks' means"
    if len(traj.track_mean):
        ax.scatter(traj.track_mean[:, 0], traj.track_mean[:, 1], s=6, color=PAPER_YELLOW,
                   ec="0.2", lw=0.2, zorder=5, gid=track_label)
        entries[track_label] = Line2D([], [], ls="", marker="o", color=PAPER_YELLOW, mec="0.2",
                                      mew=0.4, ms=4)
    det_label = "detections"
    if len(traj.det_xy):
        ax.scatter(traj.det_xy[:, 0], traj.det_xy[:, 1], s=8, marker="x", color="k", lw=0.6,
                   zorder=6, gid=det_label)
        entries[det_label] = Line2D([], [], ls="", marker="x", color="k", mew=0.8, ms=5)
    order = {**robot_entries, **entries}
    _legend_below(fig, list(order.values()), list(order), ncol=3)
    t_end = traj.t_s[-1] if traj.n_steps else 0.0
    ax.set_title(f"{traj.scenario_name}, seed {traj.seed}: 0-{t_end:.1f} s")
    return fig


_UNIT_GROUPS = (("_ms", "Planner: computation time", "time (ms)"),
                ("_s", "Planner: times", "time (s)"),
                ("_m", "Planner: distances", "distance (m)"))
"""Planner statistics by the unit their key ends in; the rest share one panel."""


def _panel(ax: Axes, title: str, ylabel: str) -> None:
    ax.set_title(title, loc="left", fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)


def _legend_right(ax: Axes, **kw: Any) -> None:
    """The axes' legend right of its data (outside the plot area)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, frameon=False,
                  borderaxespad=0.0, **kw)


def _role_spans(roles: np.ndarray, t: np.ndarray, dt_s: float
                ) -> dict[str, list[tuple[float, float]]]:
    """Role kind -> (start s, duration s) of each run of steps with that kind."""
    kinds = [role_kind(str(r)) for r in roles]
    out: dict[str, list[tuple[float, float]]] = {}
    start = 0
    for k in range(1, len(kinds) + 1):
        if k == len(kinds) or kinds[k] != kinds[start]:
            end = t[k] if k < len(kinds) else t[-1] + dt_s
            out.setdefault(kinds[start], []).append((float(t[start]), float(end - t[start])))
            start = k
    return out


def _plot_tracking_scores(ax_m: Axes, ax_parts: Axes, traj: Trajectory) -> None:
    """GOSPA and OSPA per step (m), and GOSPA^p split into its parts (m^p), stacked."""
    t = traj.t_s
    ax_m.plot(t, traj.gospa_m, color="k", lw=1.0, label="GOSPA")
    if traj.ospa_m is not None:
        ax_m.plot(t, traj.ospa_m, color="0.5", lw=1.0, ls="--", label="OSPA")
    _panel(ax_m, "Tracking: GOSPA and OSPA between the true OIs and the confirmed tracks",
           "distance (m)")
    _legend_right(ax_m)
    parts = [(traj.gospa_localisation, "localisation", "#0072B2"),
             (traj.gospa_missed, "missed OIs", "#D55E00"),
             (traj.gospa_false, "false tracks", "#CC79A7")]
    ax_parts.stackplot(t, *[p for p, _, _ in parts], labels=[lab for _, lab, _ in parts],
                       colors=[c for _, _, c in parts], step="post", lw=0)
    _panel(ax_parts, "Tracking: GOSPA^p in its parts (they sum to GOSPA^p)",
           "GOSPA$^p$ (m$^p$)")
    _legend_right(ax_parts)


def plot_run_timeseries(traj: Trajectory) -> Figure:
    """Time series of a run, one quantity (one unit) per panel, each panel titled.

    Panels: localisation and track uncertainty (covariance norm, m^2), the
    controller's reference error (distance of each robot from its planned
    reference, m), each robot's role over time, the untracked belief
    (expected number of untracked OIs; mixture components), detections and
    confirmed tracks per step, GOSPA and OSPA (m) and GOSPA's parts (m^p) when
    the file has them, then the planner's statistics grouped by unit
    (``*_ms``, ``*_s``, ``*_m`` and the rest). Robots keep their identity
    colours (:func:`jet_mj.record.robot_colour`) throughout; roles use the
    role colours; legends sit right of the panels.
    """
    from matplotlib.patches import Patch

    keys = [str(k) for k in traj.stats_keys]
    groups: list[tuple[str, str, list[int]]] = []
    taken: set[int] = set()
    for suffix, title, ylabel in _UNIT_GROUPS:
        cols = [j for j, k in enumerate(keys) if k.endswith(suffix) and j not in taken]
        taken.update(cols)
        if cols:
            groups.append((title, ylabel, cols))
    rest = [j for j in range(len(keys)) if j not in taken]
    if rest:
        groups.append(("Planner: other statistics", "value (no unit)", rest[:8]))
    gospa = traj.gospa_m is not None
    n_fixed = 8 if gospa else 6
    n_axes = n_fixed + len(groups)
    fig = new_figure(9.0, 1.55 * n_axes + 0.6)
    axes = fig.subplots(n_axes, 1, sharex=True)
    t = traj.t_s
    colours = [hex_colour(robot_colour(i)) for i in range(traj.n_robots)]
    ax = axes[0]
    for i in range(traj.n_robots):
        ax.plot(t, covariance_norm(traj.robot_cov[:, i]), lw=0.8, color=colours[i],
                label=f"robot {i}")
    for n, tid in enumerate(np.unique(traj.track_id)):
        rows = traj.track_id == tid
        ax.plot(t[traj.track_step[rows]], covariance_norm(traj.track_cov[rows]), lw=1.0,
                ls="--", color="0.25", label="tracks (one dashed line each)" if n == 0 else None)
    ax.set_yscale("log")
    _panel(ax, "Localisation and track uncertainty: largest eigenvalue of the position "
               "covariance", "cov. norm (m$^2$)")
    _legend_right(ax)
    ax = axes[1]
    for i in range(traj.n_robots):
        ax.plot(t, traj.tracking_error_m[:, i], lw=0.8, color=colours[i], label=f"robot {i}")
    _panel(ax, "Controller: distance of each robot from its planned reference",
           "reference error (m)")
    _legend_right(ax)
    ax = axes[2]
    present: list[str] = []
    for i in range(traj.n_robots):
        for kind, spans in _role_spans(traj.roles[:, i], t, traj.dt_s).items():
            ax.broken_barh(spans, (i - 0.4, 0.8), facecolors=hex_colour(ROLE_COLOURS[kind]))
            present.append(kind)
    ax.set_yticks(range(traj.n_robots), [f"robot {i}" for i in range(traj.n_robots)],
                  fontsize=6)
    ax.set_ylim(traj.n_robots - 0.5, -0.5)
    _panel(ax, "Roles (the planner's label per robot)", "")
    ax.legend([Patch(fc=hex_colour(ROLE_COLOURS[k])) for k in ROLE_KINDS if k in present],
              [ROLE_DESCRIPTIONS[k] for k in ROLE_KINDS if k in present],
              loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, frameon=False,
              borderaxespad=0.0)
    ax = axes[3]
    ax.plot(t, traj.expected_untracked, color="k", lw=1.0, label="E[untracked OIs]")
    _panel(ax, "Belief: expected number of untracked OIs", "OIs")
    ax = axes[4]
    ax.plot(t, traj.components_primary, color="k", lw=1.0, label="primary components")
    ax.plot(t, traj.components_total, color="0.5", lw=1.0, ls="--",
            label="with mirror images")
    _panel(ax, "Belief: untracked-OI mixture size", "components")
    _legend_right(ax)
    ax = axes[5]
    counts = np.bincount(traj.det_step, minlength=traj.n_steps)[:traj.n_steps]
    ax.step(t, counts, where="post", lw=0.8, color="k", label="detections per step")
    tracked = np.bincount(traj.track_step, minlength=traj.n_steps)[:traj.n_steps]
    ax.plot(t, tracked, color=PAPER_YELLOW, lw=1.4, label="confirmed tracks")
    _panel(ax, "Detections and confirmed tracks", "count")
    _legend_right(ax)
    if gospa:
        _plot_tracking_scores(axes[6], axes[7], traj)
    for ax, (title, ylabel, cols) in zip(axes[n_fixed:], groups, strict=True):
        for j in cols:  # markers: stages like NBV run only every T
            ax.plot(t, traj.stats[:, j], lw=0.8, marker=".", ms=3, label=keys[j])
        _panel(ax, title, ylabel)
        _legend_right(ax)
    axes[-1].set_xlabel("simulated time (s)")
    fig.suptitle(f"{traj.scenario_name}, seed {traj.seed}", fontsize=10)
    return fig


def plot_run(run_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None,
             formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Redraw a run's figures from ``run_dir/trajectory.npz`` into ``out_dir`` (default
    ``run_dir/figures``): ``trajectory.*`` and ``timeseries.*``. Raises
    :class:`~jet_mj.record.trajectory.TrajectoryError`."""
    traj = load_trajectory(run_dir)
    return save_run_figures(traj, out_dir if out_dir is not None else Path(run_dir) / "figures",
                            formats)


def save_run_figures(traj: Trajectory, out_dir: str | os.PathLike[str],
                     formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Draw a loaded run's ``trajectory.*`` and ``timeseries.*`` into ``out_dir``
    (created if needed); returns the paths."""
    out = Path(out_dir)
    paths = save_figure(plot_run_trajectory(traj), out / "trajectory", formats)
    paths += save_figure(plot_run_timeseries(traj), out / "timeseries", formats)
    return paths


# ---------------------------------------------------------------------------
# Study 1: Fig. SingleRobot
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SingleRobotPanel:
    """One panel of Fig. SingleRobot.

    Attributes
    ----------
    title : e.g. ``"Excess authority: 0.3 m/s"``.
    prior : (ny, nx) prior density of the untracked OI, m^-2, row 0 at ``ymin``.
    extent : (xmin, xmax, ymin, ymax) of ``prior`` and of the axes, m.
    robot_xy : (K, 2) the robot's realised path, m.
    oi_xy : (K, 2) the tracked OI's path, m.
    planned : planned paths (each (S, 2), m), e.g. one every 0.5 s.
    obstacles : (O, 4) boxes (cx, cy, hx, hy), m.
    """

    title: str
    prior: np.ndarray
    extent: tuple[float, float, float, float]
    robot_xy: np.ndarray
    oi_xy: np.ndarray
    planned: Sequence[np.ndarray] = ()
    obstacles: np.ndarray | Sequence = ()


def single_robot_panel(traj: Trajectory, title: str, *, robot: int = 0, target: int = 0,
                       every_s: float = 0.5) -> SingleRobotPanel:
    """A :class:`SingleRobotPanel` from a saved run (prior = its first heat map)."""
    every = max(1, int(round(every_s / traj.dt_s)))
    return SingleRobotPanel(
        title=title, prior=traj.heat[0], extent=tuple(traj.heat_extent),
        robot_xy=traj.robot_pose_true[:, robot, :2], oi_xy=traj.target_state[:, target, :2],
        planned=[traj.plan_xy[k, robot] for k in range(0, traj.n_steps, every)],
        obstacles=traj.obstacles)


def plot_single_robot(panels: Sequence[SingleRobotPanel], *, cmap: str = "Greys") -> Figure:
    """Fig. SingleRobot: one panel per control authority.

    The prior heat map (darker = likelier), the robot's realised path in
    blue, the OI's path in red and the planned paths in green.
    """
    if not panels:
        raise ValueError("panels: need at least one panel")
    fig = new_figure(3.6 * len(panels), 3.9)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, p in zip(axes, panels, strict=True):
        draw_heatmap(ax, p.prior, p.extent, cmap=cmap)
        draw_arena(ax, p.extent, p.obstacles)
        for path in p.planned:
            path = np.asarray(path)
            ax.plot(path[:, 0], path[:, 1], color=PAPER_GREEN, lw=0.8, zorder=4)
        ax.plot(p.oi_xy[:, 0], p.oi_xy[:, 1], color=PAPER_RED, lw=1.6, zorder=5, label="OI")
        ax.plot(p.robot_xy[:, 0], p.robot_xy[:, 1], color=PAPER_BLUE, lw=1.6, zorder=5,
                label="robot")
        ax.set_title(p.title, fontsize=9)
    axes[0].plot([], [], color=PAPER_GREEN, label="planned")
    axes[0].legend(fontsize=7, loc="upper left")
    return fig


# ---------------------------------------------------------------------------
# Study 2: Fig. MultiRob
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class MultiRobotSnapshot:
    """One panel of Fig. MultiRob.

    Attributes
    ----------
    t_s : time of the snapshot, s.
    heat : (ny, nx) untracked-OI density, m^-2, row 0 at ``ymin``.
    extent : (xmin, xmax, ymin, ymax), m.
    robot_start_xy : (n, 2) where the robots started (squares), m.
    robot_pose : (n, 3) poses at ``t_s``.
    planned : (n, S, 2) planned paths over ``[t, t + T]``, m.
    nbv_pose : (n, 3) NBV goals with the planned final heading (triangles), or None.
    oi_true : (m, 2) true OI positions (red dots), m.
    oi_predicted : (k, 2) tracks' predicted positions at ``t + T`` (yellow dots), m.
    roles : one label per robot (sets the path colour), optional.
    """

    t_s: float
    heat: np.ndarray
    extent: tuple[float, float, float, float]
    robot_start_xy: np.ndarray
    robot_pose: np.ndarray
    planned: np.ndarray
    nbv_pose: np.ndarray | None
    oi_true: np.ndarray
    oi_predicted: np.ndarray
    roles: Sequence[str] = ()


def _end_heading(path: np.ndarray) -> float:
    d = np.asarray(path[-1]) - np.asarray(path[-2])
    return float(math.atan2(d[1], d[0])) if np.hypot(*d) > 1e-6 else math.pi / 2


def multi_robot_snapshot(traj: Trajectory, t_s: float) -> MultiRobotSnapshot:
    """A :class:`MultiRobotSnapshot` from a saved run at the step nearest ``t_s``."""
    k = traj.step_at(t_s)
    h = int(np.argmin(np.abs(traj.heat_t_s - traj.t_s[k]))) if len(traj.heat) else None
    rows = traj.track_step == k
    means = traj.track_mean[rows]
    nbv = traj.nbv_goals[k]
    nbv_pose = None
    if np.all(np.isfinite(nbv)):
        nbv_pose = np.column_stack([nbv, [_end_heading(p) for p in traj.plan_xy[k]]])
    return MultiRobotSnapshot(
        t_s=float(traj.t_s[k]), heat=traj.heat[h] if h is not None else np.zeros((2, 2)),
        extent=tuple(traj.heat_extent), robot_start_xy=traj.robot_pose_true[0, :, :2],
        robot_pose=traj.robot_pose_true[k], planned=traj.plan_xy[k], nbv_pose=nbv_pose,
        oi_true=traj.target_state[k, :, :2],
        oi_predicted=means[:, :2] + traj.horizon_s * means[:, 2:4],
        roles=tuple(str(r) for r in traj.roles[k]))


def multi_robot_snapshot_from_step(step: StepSnapshot, scenario: Scenario, *,
                                   robot_start_xy: np.ndarray | None = None,
                                   cell_m: float = 0.1, samples: int = 21) -> MultiRobotSnapshot:
    """A :class:`MultiRobotSnapshot` from a live :class:`StepSnapshot` (heat map computed here)."""
    grid = HeatmapGrid.over(scenario.arena.bounds, cell_m)
    obstacles = tuple((*ob.center_m, *ob.half_size_m) for ob in scenario.obstacles)
    heat = np.array(belief_heatmap(step.untracked, step.untracked_scale, grid, obstacles))
    T = scenario.planner.horizon_s
    planned = planned_paths(step.references, step.t_s, T, samples)
    nbv_pose = None
    if step.nbv_goals is not None:
        goals = np.asarray(step.nbv_goals, dtype=float).reshape(-1, 2)
        nbv_pose = np.column_stack([goals, [_end_heading(p) for p in planned[:len(goals)]]])
    means = np.array([tr.mean for tr in step.tracks], dtype=float).reshape(-1, 4)
    start = (np.asarray(robot_start_xy, dtype=float) if robot_start_xy is not None
             else np.asarray(step.robot_poses_true)[:, :2])
    return MultiRobotSnapshot(
        t_s=float(step.t_s), heat=heat, extent=grid.extent, robot_start_xy=start,
        robot_pose=np.asarray(step.robot_poses_true), planned=planned, nbv_pose=nbv_pose,
        oi_true=np.asarray(step.target_states_true)[:, :2],
        oi_predicted=means[:, :2] + T * means[:, 2:4], roles=tuple(step.roles))


def plot_multi_robot(snapshots: Sequence[MultiRobotSnapshot], *, cmap: str = "viridis",
                     obstacles: np.ndarray | Sequence = ()) -> Figure:
    """Fig. MultiRob: one panel per snapshot (the paper uses t in {0, 2, 8} s).

    Warmer colours = likelier untracked OI. Robots red with their start as a
    square, planned paths, NBV goals as triangles along the planned final
    heading, true OIs red dots, predicted OI positions at ``t + T`` yellow.
    """
    if not snapshots:
        raise ValueError("snapshots: need at least one")
    fig = new_figure(4.0 * len(snapshots), 4.3)
    axes = np.atleast_1d(fig.subplots(1, len(snapshots)))
    for ax, s in zip(axes, snapshots, strict=True):
        draw_heatmap(ax, s.heat, s.extent, cmap=cmap)
        draw_arena(ax, s.extent, obstacles)
        for i, path in enumerate(np.asarray(s.planned)):
            role = s.roles[i] if i < len(s.roles) else ""
            ax.plot(path[:, 0], path[:, 1], color=ROLE_MPL[role_kind(role)] if role else "w",
                    lw=1.2, zorder=4)
        ax.scatter(s.robot_start_xy[:, 0], s.robot_start_xy[:, 1], marker="s", s=18,
                   fc="none", ec=PAPER_RED, lw=1.0, zorder=5)
        ax.scatter(s.robot_pose[:, 0], s.robot_pose[:, 1], s=20, color=PAPER_RED, zorder=6)
        if s.nbv_pose is not None:
            for pose in np.asarray(s.nbv_pose):
                _triangle(ax, pose[:2], pose[2], 0.3, fc=PAPER_RED, ec="k", lw=0.5, zorder=6)
        if len(s.oi_true):
            ax.scatter(s.oi_true[:, 0], s.oi_true[:, 1], s=22, color=PAPER_RED, ec="w",
                       lw=0.5, zorder=7)
        if len(s.oi_predicted):
            ax.scatter(s.oi_predicted[:, 0], s.oi_predicted[:, 1], s=22, color=PAPER_YELLOW,
                       ec="k", lw=0.5, zorder=7)
        ax.set_title(f"t = {s.t_s:.1f} s", fontsize=9)
    return fig


# ---------------------------------------------------------------------------
# Study 3: Fig. SigmaSS
# ---------------------------------------------------------------------------


def plot_covariance_distribution(norms: Mapping[str, np.ndarray], *, bins: int = 40,
                                 keep_quantile: float = 0.95,
                                 threshold_m2: float | None = 0.27) -> Figure:
    """Fig. SigmaSS: empirical PMF (left) and CDF (right) of covariance norms.

    Parameters
    ----------
    norms : label (e.g. ``"1 - alpha = 0.65"``) -> samples of a covariance norm,
        m^2 (e.g. :func:`jet_mj.record.covariance_norm` of each run's track
        covariance at ``t = 20 T``).
    bins : histogram bins over the shown range.
    keep_quantile : show only the smallest share of the samples (the paper
        shows 95 % "to avoid poor figure scaling"); statistics use all of them.
    threshold_m2 : a norm marked on the CDF with the share below it (None: none).
    """
    if not norms:
        raise ValueError("norms: need at least one sample set")
    data = {k: np.asarray(v, dtype=float).ravel() for k, v in norms.items()}
    for k, v in data.items():
        if not len(v) or not np.all(np.isfinite(v)):
            raise ValueError(f"norms[{k!r}]: need finite samples")
    top = max(float(np.quantile(v, keep_quantile)) for v in data.values())
    edges = np.linspace(0.0, top, bins + 1)
    fig = new_figure(8.5, 3.4)
    ax_pmf, ax_cdf = fig.subplots(1, 2)
    width = (edges[1] - edges[0]) / (len(data) + 0.5)
    for i, (label, v) in enumerate(data.items()):
        counts, _ = np.histogram(v[v <= top], bins=edges)
        ax_pmf.bar(edges[:-1] + (i + 0.25) * width, counts / len(v), width=width,
                   align="edge", color=f"C{i}", label=f"{label} (mean {v.mean():.3g} m$^2$)")
        xs = np.sort(v)
        cdf = np.arange(1, len(xs) + 1) / len(xs)
        ax_cdf.step(xs, cdf, where="post", color=f"C{i}", label=label)
        if threshold_m2 is not None:
            share = float(np.mean(v < threshold_m2))
            ax_cdf.annotate(f"{100 * share:.1f} %", (threshold_m2, share), fontsize=7,
                            color=f"C{i}", xytext=(4, -10 - 10 * i), textcoords="offset points")
    if threshold_m2 is not None:
        ax_cdf.axvline(threshold_m2, color="0.4", ls="--", lw=0.8)
    ax_pmf.set_xlabel(r"$\|\Sigma\|$ (m$^2$)")
    ax_pmf.set_ylabel("PMF")
    ax_pmf.legend(fontsize=7)
    ax_cdf.set_xlim(0.0, top)
    ax_cdf.set_ylim(0.0, 1.0)
    ax_cdf.set_xlabel(r"$\|\Sigma\|$ (m$^2$)")
    ax_cdf.set_ylabel("CDF")
    ax_cdf.legend(fontsize=7, loc="lower right")
    return fig


# ---------------------------------------------------------------------------
# Monte Carlo comparison
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class MetricSummary:
    """Mean of a metric over runs with its 95 % confidence interval.

    Attributes
    ----------
    mean, low, high : the mean and the interval's ends (metric units).
    n : number of runs with a value.
    """

    mean: float
    low: float
    high: float
    n: int


def mean_ci95(samples: Sequence[float] | np.ndarray) -> MetricSummary:
    """Mean and Student-t 95 % interval of the finite samples (NaN/None dropped)."""
    x = np.asarray([v for v in np.ravel(np.asarray(samples, dtype=object))
                    if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return MetricSummary(mean=math.nan, low=math.nan, high=math.nan, n=0)
    m = float(x.mean())
    if len(x) == 1:
        return MetricSummary(mean=m, low=m, high=m, n=1)
    from scipy import stats

    half = float(stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return MetricSummary(mean=m, low=m - half, high=m + half, n=len(x))


def summarise_runs(runs: Mapping[str, Sequence[Mapping[str, Any]]],
                   metrics: Sequence[str]) -> dict[str, dict[str, MetricSummary]]:
    """planner -> list of per-run metric dicts  ==>  planner -> metric -> :class:`MetricSummary`."""
    return {planner: {m: mean_ci95([r.get(m) for r in rs]) for m in metrics}
            for planner, rs in runs.items()}


def plot_monte_carlo(summary: Mapping[str, Mapping[str, MetricSummary | Sequence[float]]], *,
                     metrics: Sequence[str] | None = None,
                     units: Mapping[str, str] | None = None) -> Figure:
    """Planners side by side, one axes per metric, mean with its 95 % interval.

    Parameters
    ----------
    summary : planner -> metric -> :class:`MetricSummary` or ``(mean, low, high)``.
    metrics : which metrics, in order (default: the first planner's).
    units : metric -> unit for the axis label.
    """
    if not summary:
        raise ValueError("summary: need at least one planner")
    planners = list(summary)
    metrics = list(metrics or next(iter(summary.values())).keys())
    units = dict(units or {})
    cols = min(3, len(metrics))
    rows = math.ceil(len(metrics) / cols)
    fig = new_figure(3.2 * cols, 2.6 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    x = np.arange(len(planners))
    for ax, metric in zip(axes, metrics, strict=False):
        for i, planner in enumerate(planners):
            v = summary[planner].get(metric)
            if v is None:
                continue
            mean, lo, hi = (v.mean, v.low, v.high) if isinstance(v, MetricSummary) else v
            if not math.isfinite(mean):
                continue
            ax.errorbar([i], [mean], yerr=[[mean - lo], [hi - mean]], fmt="o", color=f"C{i}",
                        capsize=4, lw=1.5)
        ax.set_xticks(x, planners, rotation=20, fontsize=8)
        ax.set_title(metric, fontsize=9)
        if metric in units:
            ax.set_ylabel(units[metric])
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[len(metrics):]:
        ax.set_visible(False)
    fig.suptitle("mean and 95 % interval over runs", fontsize=10)
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m jet_mj.record.figures plot RUN_DIR``: redraw a run's figures."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m jet_mj.record.figures")
    sub = parser.add_subparsers(dest="command", required=True)
    plot = sub.add_parser("plot", help="redraw a run's figures (same as `jet-mj plot`)")
    plot.add_argument("run_dir")
    args = parser.parse_args(argv)
    for p in plot_run(args.run_dir):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
