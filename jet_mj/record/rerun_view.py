"""What the Rerun recording looks like: the default blueprint and the arena view's layout.

* :func:`default_blueprint` -- the arena view with its legend beside a grid of time
  series, one unit per panel, each panel named by what it shows and its unit;
* :func:`planner_unit` -- the unit folder of a planner statistic
  (``plots/planner/<unit>/<key>``), read from the suffix of its name;
* :func:`top_components` and :func:`clip_polylines` -- the belief components the
  arena view draws: the top-weighted ones centred inside the walls, their
  ellipses cut at the walls;
* :func:`place_labels` -- label positions beside their markers that do not
  overlap each other or the other markers (a deterministic greedy layout).

Numpy and the Rerun blueprint API only; :mod:`jet_mj.record.rerun_log` writes
the recording.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import rerun.blueprint as rrb

from jet_mj.scenario import Scenario

# (suffix of a statistic's name, unit folder), the first match wins.
_UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_ms", "ms"), ("_m2", "m2"), ("_m", "m"), ("_s", "s"), ("_rad", "rad"))
_COUNT_SUFFIXES = ("_failures", "_count", "_dropped", "_retargets", "_solves", "_fallbacks",
                   "_pairs")

#: Unit folder of ``plots/planner`` -> panel name (with the unit).
PLANNER_PANELS: dict[str, str] = {
    "ms": "planner compute time (ms)",
    "s": "planner times (s)",
    "m": "planner distances (m)",
    "m2": "planner areas (m^2)",
    "rad": "planner angles (rad)",
    "count": "planner counts (per step)",
    "1": "planner dimensionless values",
}

#: The planner panels of the blueprint a recording starts with (JET's statistics);
#: :meth:`jet_mj.record.rerun_log.RerunRecorder.close` sends one with the panels
#: that hold data.
DEFAULT_PLANNER_UNITS: tuple[str, ...] = ("ms", "s", "count", "1")


def planner_unit(key: str) -> str:
    """The unit folder of the planner statistic ``key`` (a name, or a ``/``-path).

    ``nbv_ms`` -> ``ms``; ``time_left_s`` -> ``s``; ``path_failures`` -> ``count``;
    a name without a known suffix (``constraint_slack_min``, ``sweeping``) -> ``1``
    (dimensionless). See :data:`PLANNER_PANELS`.
    """
    name = key.rsplit("/", 1)[-1].lower()
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    if name.endswith(_COUNT_SUFFIXES) or name.startswith("n_"):
        return "count"
    return "1"


# -- belief components ----------------------------------------------------------


def top_components(weights: np.ndarray, means: np.ndarray, covs: np.ndarray, count: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``count`` heaviest components, heaviest first (ties: the lower index first).

    Parameters
    ----------
    weights : (k,) component weights.
    means : (k, 2) means, m.
    covs : (k, 2, 2) covariances, m^2.
    count : how many to keep (0 keeps none).

    Returns
    -------
    weights, means, covs of the kept components.
    """
    w = np.asarray(weights, dtype=float)
    order = np.argsort(-w, kind="stable")[:max(0, int(count))]
    return w[order], np.asarray(means)[order], np.asarray(covs)[order]


def clip_polylines(strips: np.ndarray, bounds: Sequence[float], *, closed: bool = True
                   ) -> tuple[list[np.ndarray], np.ndarray]:
    """Cut polylines at a rectangle: the parts inside it (Liang-Barsky on each segment).

    Parameters
    ----------
    strips : (k, p, 2) polylines, m; with ``closed`` the last point repeats the first
        (as :func:`jet_mj.record.ellipse_polylines` makes them).
    bounds : (xmin, xmax, ymin, ymax) of the rectangle, m.
    closed : join the piece that ends at the last point to the one that starts at
        the first, when both are inside.

    Returns
    -------
    pieces : the inside parts, each (q, 2) with q >= 2, m, in the order of ``strips``.
    owner : (len(pieces),) index into ``strips`` of each piece's polyline.
    """
    xmin, xmax, ymin, ymax = (float(v) for v in bounds)
    pts = np.asarray(strips, dtype=float).reshape(len(strips), -1, 2)
    pieces: list[np.ndarray] = []
    owner: list[int] = []
    if pts.shape[1] < 2:
        return pieces, np.zeros(0, dtype=int)
    a, b = pts[:, :-1], pts[:, 1:]  # (k, s, 2) segment ends
    d = b - a
    p = np.stack([-d[..., 0], d[..., 0], -d[..., 1], d[..., 1]], axis=-1)
    q = np.stack([a[..., 0] - xmin, xmax - a[..., 0], a[..., 1] - ymin, ymax - a[..., 1]],
                 axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = q / p
    t0 = np.max(np.where(p < 0, r, 0.0), axis=-1).clip(0.0, None)
    t1 = np.min(np.where(p > 0, r, 1.0), axis=-1).clip(None, 1.0)
    parallel_out = np.any((p == 0) & (q < 0), axis=-1)
    keep = (t0 <= t1) & ~parallel_out
    start = a + t0[..., None] * d
    end = a + t1[..., None] * d
    for i in range(len(pts)):
        own: list[list[np.ndarray]] = []
        current: list[np.ndarray] | None = None
        for j in np.flatnonzero(keep[i]):
            joined = (current is not None and t0[i, j] == 0.0 and keep[i, j - 1]
                      and t1[i, j - 1] == 1.0)
            if not joined:
                current = [start[i, j]]
                own.append(current)
            assert current is not None
            current.append(end[i, j])
        if (closed and len(own) > 1 and keep[i, 0] and t0[i, 0] == 0.0
                and keep[i, -1] and t1[i, -1] == 1.0):
            own[0] = own.pop() + own[0][1:]  # the last piece runs on into the first
        for piece in own:
            pieces.append(np.array(piece))
            owner.append(i)
    return pieces, np.array(owner, dtype=int)


# -- labels ---------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class LabelStyle:
    """The size of a Rerun label on screen, in pixels, and the view's scale.

    Rerun draws a point's label in a box centred below the point; the sizes are
    those of the viewer's default font (0.41), measured on its screenshots, with
    2 px of margin around the box. Zooming in only separates labels.

    Attributes
    ----------
    px_per_m : the arena view's scale, px per m (in the default layout).
    char_px : width of one character, px.
    pad_px : the box's width beyond its text, margin included, px.
    height_px : the box's height, margin included, px.
    drop_px : how far below its point Rerun draws the box's centre, px.
    gap_px : clearance between a marker and its label's box, px.
    """

    px_per_m: float
    char_px: float = 7.5
    pad_px: float = 14.0
    height_px: float = 22.0
    drop_px: float = 12.0
    gap_px: float = 4.0

    def __post_init__(self) -> None:
        for name in ("px_per_m", "char_px", "height_px"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LabelStyle.{name} = {v!r}: must be a positive number")


# Unit directions tried for a label, by the kind of its marker (first free one wins).
_ABOVE, _BELOW, _RIGHT, _LEFT = (0, 1), (0, -1), (1, 0), (-1, 0)
_DIAGONALS = ((1, 1), (-1, 1), (1, -1), (-1, -1))
LABEL_DIRECTIONS: dict[str, tuple[tuple[int, int], ...]] = {
    "robot": (_ABOVE, _BELOW, _RIGHT, _LEFT, *_DIAGONALS),
    "oi": (_RIGHT, _LEFT, _BELOW, _ABOVE, *_DIAGONALS),
    "track": (_LEFT, _RIGHT, _ABOVE, _BELOW, *_DIAGONALS),
}


def _overlap(boxes: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Overlap area of each of ``boxes`` (c, 4) with all of ``others`` (k, 4), summed."""
    if len(others) == 0:
        return np.zeros(len(boxes))
    w = (np.minimum(boxes[:, None, 1], others[None, :, 1])
         - np.maximum(boxes[:, None, 0], others[None, :, 0])).clip(0.0, None)
    h = (np.minimum(boxes[:, None, 3], others[None, :, 3])
         - np.maximum(boxes[:, None, 2], others[None, :, 2])).clip(0.0, None)
    return (w * h).sum(axis=1)


def place_labels(anchors: np.ndarray, radii: np.ndarray, texts: Sequence[str],
                 kinds: Sequence[str], style: LabelStyle,
                 view: Sequence[float] | None = None,
                 avoid: np.ndarray | None = None, avoid_radius_m: float = 0.05) -> np.ndarray:
    """Where to log each label's point so that the labels sit beside their markers.

    Greedy and deterministic: in the given order, each label takes the first of
    the directions of :data:`LABEL_DIRECTIONS` (next to its marker, then twice
    as far) whose box overlaps no label placed before it, no other marker and
    no ``avoid`` point, and stays inside ``view``; if none is free, the one with
    the least overlap.

    Parameters
    ----------
    anchors : (k, 2) marker centres, m.
    radii : (k,) marker radii, m.
    texts : the k labels.
    kinds : ``robot``, ``oi`` or ``track`` for each label (its preferred sides).
    style : label size and view scale.
    view : (xmin, xmax, ymin, ymax) the labels should stay inside, m.
    avoid : (a, 2) further points the labels should not cover (e.g. the tips of
        heading arrows), m, each a square of half-side ``avoid_radius_m``.

    Returns
    -------
    (k, 2) positions for the labels' (invisible) points, m: each box's centre is
    ``style.drop_px`` below its point.
    """
    xy = np.asarray(anchors, dtype=float).reshape(-1, 2)
    r = np.asarray(radii, dtype=float).reshape(-1)
    k = len(xy)
    m = 1.0 / style.px_per_m
    half_h = 0.5 * style.height_px * m
    gap = style.gap_px * m
    pts = np.zeros((0, 2)) if avoid is None else np.asarray(avoid, dtype=float).reshape(-1, 2)
    # What a label must not cover: every marker (a label's candidates never touch its
    # own), the avoid points, then the labels placed so far.
    n_fixed = k + len(pts)
    taken = np.empty((n_fixed + k, 4))
    taken[:k] = np.column_stack([xy[:, 0] - r, xy[:, 0] + r, xy[:, 1] - r, xy[:, 1] + r])
    taken[k:n_fixed] = np.column_stack([pts[:, 0] - avoid_radius_m, pts[:, 0] + avoid_radius_m,
                                        pts[:, 1] - avoid_radius_m, pts[:, 1] + avoid_radius_m])
    out = np.empty((k, 2))
    for i in range(k):
        half_w = 0.5 * (style.char_px * len(texts[i]) + style.pad_px) * m
        dirs = np.array(LABEL_DIRECTIONS[kinds[i]], dtype=float)
        reach = np.array([r[i] + gap + half_w, r[i] + gap + half_h])
        centres = np.concatenate([xy[i] + dirs * reach, xy[i] + dirs * (2 * reach)])
        boxes = np.column_stack([centres[:, 0] - half_w, centres[:, 0] + half_w,
                                 centres[:, 1] - half_h, centres[:, 1] + half_h])
        cost = _overlap(boxes, taken[:n_fixed + i])
        if view is not None:
            x0, x1, y0, y1 = view
            inside = ((boxes[:, 0] >= x0) & (boxes[:, 1] <= x1)
                      & (boxes[:, 2] >= y0) & (boxes[:, 3] <= y1))
            cost = cost + np.where(inside, 0.0, 4.0 * half_w * half_h)
        best = int(np.argmin(cost))  # the first of the cheapest
        taken[n_fixed + i] = boxes[best]
        out[i] = centres[best] + (0.0, style.drop_px * m)
    return out


def lighten(rgb: Sequence[int], amount: float = 0.55) -> tuple[int, int, int]:
    """``rgb`` mixed with white by ``amount`` (0: unchanged, 1: white), for label text.

    Rerun draws a label's text in its entity's colour on a dark box, so a
    light tint of a marker's colour reads well over the dark background and
    the heat map.
    """
    a = min(max(float(amount), 0.0), 1.0)
    r, g, b = (int(round(c + a * (255 - c))) for c in rgb[:3])
    return r, g, b


# -- blueprint --------------------------------------------------------------------


def _series(name: str, *paths: str, legend: bool = True,
            y_range: tuple[float, float] | None = None) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        name=name, origin="/plots", contents=[f"+ {p}" for p in paths],
        plot_legend=rrb.PlotLegend(corner="LeftTop", visible=legend),
        axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range, zoom_lock=True))


def plot_panels() -> list[rrb.TimeSeriesView]:
    """The estimation and belief panels, one unit each, in the grid's order (by rows)."""
    return [
        _series("robot position covariance norm (m^2)", "/plots/localization/**"),
        _series("track position covariance norm (m^2)", "/plots/tracks/**"),
        _series("controller: distance to the reference (m)",
                "/plots/controller/tracking_error_m"),
        _series("detections per step (count)", "/plots/detection/count", legend=False),
        _series("assigned OI detected (probability)", "/plots/detection/assigned_seen",
                "/plots/detection/predicted_at_horizon",
                "/plots/detection/realised_at_horizon", y_range=(0.0, 1.05)),
        _series("expected untracked OIs (count)", "/plots/belief/expected_untracked",
                legend=False),
        _series("belief GM components (count)", "/plots/belief/components",
                "/plots/belief/components_total"),
        _series("belief peak density (m^-2)", "/plots/belief/max_density_m-2", legend=False),
    ]


def planner_panels(planner_units: Iterable[str] = DEFAULT_PLANNER_UNITS, *,
                   faults: bool = False) -> list[rrb.TimeSeriesView]:
    """One panel per unit folder of ``plots/planner`` (and the active faults, if any)."""
    panels = [_series(PLANNER_PANELS[unit], f"/plots/planner/{unit}/**")
              for unit in planner_units]
    if faults:
        panels.append(_series("faults active (count)", "/plots/faults/active", legend=False))
    return panels


def arena_bounds_2d(scenario: Scenario, pad_m: float = 0.6) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) the arena view shows: the arena and ``pad_m`` around it, m."""
    xmin, xmax, ymin, ymax = scenario.arena.bounds
    return xmin - pad_m, xmax + pad_m, ymin - pad_m, ymax + pad_m


def default_blueprint(scenario: Scenario,
                      planner_units: Iterable[str] = DEFAULT_PLANNER_UNITS) -> rrb.Blueprint:
    """The arena view (top-down) over its legend, beside a grid of time series.

    Parameters
    ----------
    scenario : the arena's bounds and whether there are faults.
    planner_units : the unit folders of ``plots/planner`` to give a panel each
        (:data:`PLANNER_PANELS`).
    """
    x0, x1, y0, y1 = arena_bounds_2d(scenario)
    # The view is in the flipped frame (y' = -y), see the static ``world`` transform.
    bounds = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])
    arena = rrb.Vertical(
        rrb.Spatial2DView(name="arena, top-down (m)", origin="/",
                          contents=["+ /world/**"], visual_bounds=bounds),
        rrb.TextDocumentView(name="legend and robot roles", origin="/legend"),
        row_shares=[6, 1])
    plots: list[rrb.Container] = [rrb.Grid(*plot_panels(), grid_columns=2)]
    planner = planner_panels(planner_units, faults=bool(scenario.faults))
    if planner:  # tabs: the planner's statistics, one unit each
        plots.append(rrb.Tabs(*planner, name="planner"))
    return rrb.Blueprint(
        rrb.Horizontal(arena, rrb.Vertical(*plots, row_shares=[5, 1][:len(plots)]),
                       column_shares=[5, 6]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="sim_time"),
    )


__all__ = ["DEFAULT_PLANNER_UNITS", "LABEL_DIRECTIONS", "PLANNER_PANELS", "LabelStyle",
           "arena_bounds_2d", "clip_polylines", "default_blueprint", "lighten", "place_labels",
           "planner_panels", "planner_unit", "plot_panels", "top_components"]
