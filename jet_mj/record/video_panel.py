"""The video's side panel: the belief heat map, its colour scale and the legend.

Numpy only (no MuJoCo): :class:`SidePanel` composes the panel beside the
rendered scene of :mod:`jet_mj.record.video`; :class:`HeatScale` fixes the top
of the heat map's colour scale; :func:`panel_legend` says what the legend
lists, so a test can read it without rendering.

What the legend explains (every glyph the frame draws):

* the role kinds, by fill colour (:data:`jet_mj.record.ROLE_COLOURS`):
  JET's ``exploring``, ``tracking`` and ``pursuit`` always, any other kind
  when a robot has it;
* each robot (``rK``, its identity) with its role as the planner names it;
* the marks: true OIs, tracks (mean and 3-sigma ellipse), this step's
  detections, the robot-to-track assignment, planned paths, fields of view
  and (planners that have them) NBV goals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from jet_mj.record import (
    ASSIGNMENT_COLOUR,
    DETECTION_COLOUR,
    HEAT_LUT,
    ROLE_COLOURS,
    ROLE_DESCRIPTIONS,
    ROLE_KINDS,
    TRACK_COLOUR,
    TRUE_OI_COLOUR,
    ellipse_polylines,
    parse_heat_scale,
    role_colour,
    role_kind,
    role_text,
)
from jet_mj.record.raster import (
    Colour,
    TextRenderer,
    diamond,
    disc,
    polyline,
    ring,
)

EPISODE_HEADROOM = 4.0
"""``heat_scale = "episode"``: the top of the scale is this many times the first
heat map's peak (the prior's, at t = 0), fixed for the episode. The untracked
belief's mass gathers where the robots have not looked, so its peak grows as
they explore; with this headroom the paper-multi scale saturates only in the
few cells where the mass piles up late in a 60 s run."""

JET_ROLE_KINDS = ("exploring", "tracking", "pursuit")
"""Role kinds the legend always lists (what JET's planner assigns)."""

BACKGROUND: Colour = (26, 26, 30)
TEXT: Colour = (230, 230, 230)
DIM_TEXT: Colour = (170, 170, 178)
OUTLINE: Colour = (20, 20, 20)
NEUTRAL_SAMPLE: Colour = (205, 205, 210)
"""Legend samples of the glyphs drawn in the robot's role colour."""


class HeatScale:
    """The top of the heat map's colour scale (``VideoParams.heat_scale``).

    Parameters
    ----------
    mode : ``"episode"`` (fixed at :data:`EPISODE_HEADROOM` times the first
        positive peak, then constant), ``"frame"`` (each map's own peak) or a
        density, m^-2 (fixed at that value).
    """

    def __init__(self, mode: str | float = "episode") -> None:
        self.mode = parse_heat_scale(mode)
        self._fixed: float | None = self.mode if isinstance(self.mode, float) else None

    def top(self, peak: float) -> float:
        """The scale's top for a heat map whose largest density is ``peak``, m^-2."""
        peak = float(peak)
        if self.mode == "frame":
            return peak
        if self._fixed is None and peak > 0:
            self._fixed = EPISODE_HEADROOM * peak
        return self._fixed if self._fixed is not None else peak

    @property
    def fixed_top(self) -> float | None:
        """The fixed top, m^-2 (None for ``frame``, or before a positive peak)."""
        return None if self.mode == "frame" else self._fixed

    def caption(self) -> str:
        """One line under the colour bar saying how the scale was chosen."""
        if self.mode == "frame":
            return "scale: each map's own peak"
        if self.mode == "episode":
            return f"scale fixed: {EPISODE_HEADROOM:g} × the peak at t = 0"
        return "scale fixed (heat_scale)"


@dataclass(frozen=True)
class LegendMark:
    """One entry of the legend's marks: a glyph kind, its text and its colour."""

    glyph: str  # "oi", "track", "detection", "line", "path", "fov", "nbv"
    label: str
    colour: Colour


@dataclass(frozen=True)
class PanelLegend:
    """What the panel's legend lists.

    Attributes
    ----------
    role_kinds : the role kinds of the key (fill colours), in :data:`ROLE_KINDS` order.
    robots : per robot, (``rK``, its role as shown, its role colour).
    marks : the other glyphs of the frame.
    """

    role_kinds: tuple[str, ...]
    robots: tuple[tuple[str, str, Colour], ...]
    marks: tuple[LegendMark, ...]

    def labels(self) -> list[str]:
        """Every text of the legend, in drawing order."""
        return ([ROLE_DESCRIPTIONS[k] for k in self.role_kinds]
                + [f"{name}  {text}" for name, text, _ in self.robots]
                + [m.label for m in self.marks])


def panel_legend(roles: Sequence[str], *, has_nbv: bool = True) -> PanelLegend:
    """The legend of a frame whose robots have ``roles``.

    Parameters
    ----------
    roles : one role label per robot (``""`` for none yet).
    has_nbv : the planner gives NBV goals (the frame draws their diamonds).
    """
    present = {role_kind(r) for r in roles if r}
    kinds = tuple(k for k in ROLE_KINDS if k in JET_ROLE_KINDS or k in present)
    robots = tuple((f"r{i}", role_text(r) if r else "no plan yet", role_colour(r))
                   for i, r in enumerate(roles))
    marks = [LegendMark("oi", "true OI", TRUE_OI_COLOUR),
             LegendMark("track", "track: mean, 3σ ellipse", TRACK_COLOUR),
             LegendMark("detection", "detection (this step)", DETECTION_COLOUR),
             LegendMark("line", "assignment robot → track", ASSIGNMENT_COLOUR),
             LegendMark("path", "planned path (rest of horizon)", NEUTRAL_SAMPLE),
             LegendMark("fov", "field of view", NEUTRAL_SAMPLE)]
    if has_nbv:
        marks.append(LegendMark("nbv", "NBV goal", NEUTRAL_SAMPLE))
    return PanelLegend(role_kinds=kinds, robots=robots, marks=tuple(marks))


@dataclass(frozen=True)
class PanelMarks:
    """The moving marks of one frame on the panel's heat map (copied at the frame's time).

    Attributes
    ----------
    poses : (n, 3) robot poses, m and rad.
    roles : one role label per robot.
    targets_xy : (m, 2) true OI positions, m.
    track_means : (k, 2) track means, m.
    track_covs : (k, 2, 2) track position covariances, m^2.
    """

    poses: np.ndarray
    roles: tuple[str, ...]
    targets_xy: np.ndarray
    track_means: np.ndarray
    track_covs: np.ndarray


class SidePanel:
    """The panel right of the scene: heat map, colour bar and legend.

    Parameters
    ----------
    width, height : panel size, pixels.
    px : body text size, pixels per em.
    title : first line (scenario and seed).
    bounds : (xmin, xmax, ymin, ymax) of the arena the heat map covers, m.
    text : the text renderer to draw with.
    """

    def __init__(self, width: int, height: int, px: int, title: str,
                 bounds: Sequence[float], text: TextRenderer) -> None:
        self.width, self.height, self.px = width, height, px
        self.title = title
        self.bounds = tuple(float(b) for b in bounds)
        self.text = text
        self.map_box: tuple[int, int, int] | None = None  # (x, y, side) of the heat map
        self.legend: PanelLegend | None = None
        self._key: tuple | None = None
        self._cache: np.ndarray | None = None

    # -- the static part -----------------------------------------------------

    def static(self, roles: tuple[str, ...], heat_img: np.ndarray | None, heat_top: float,
               saturated: bool, caption: str, heat_version: int, has_nbv: bool
               ) -> np.ndarray:
        """The panel without the moving marks, rebuilt when the roles or the map change."""
        key = (roles, heat_version, has_nbv)
        if self._key != key or self._cache is None:
            self._cache = self._build(roles, heat_img, heat_top, saturated, caption, has_nbv)
            self._key = key
        return self._cache

    def _sizes(self) -> tuple[int, int, int, int]:
        """(pad, legend text px, legend row height, column width)."""
        pad = max(6, self.width // 24)
        small = max(8, int(round(0.85 * self.px)))
        return pad, small, int(round(1.4 * small)), (self.width - 2 * pad) // 2

    def _role_key_lines(self, kinds: Sequence[str], small: int, avail: int) -> list[list[str]]:
        """The role key's entries wrapped into lines of at most ``avail`` pixels."""
        lines: list[list[str]] = [[]]
        used = 0
        for k in kinds:
            w = int(1.3 * small) + self.text.width(ROLE_DESCRIPTIONS[k], small) + small
            if lines[-1] and used + w > avail:
                lines.append([])
                used = 0
            lines[-1].append(k)
            used += w
        return lines

    def _build(self, roles: tuple[str, ...], heat_img: np.ndarray | None, heat_top: float,
               saturated: bool, caption: str, has_nbv: bool) -> np.ndarray:
        pw, h, px = self.width, self.height, self.px
        pad, small, row, col_w = self._sizes()
        text = self.text
        legend = panel_legend(roles, has_nbv=has_nbv)
        self.legend = legend
        panel = np.empty((h, pw, 3), dtype=np.uint8)
        panel[:] = BACKGROUND
        y = pad + int(1.2 * px)
        text.draw(panel, self.title, pad, y, int(1.1 * px), TEXT)
        # The legend's height decides how large the heat map can be.
        two_columns = col_w >= 11 * small
        key_lines = self._role_key_lines(legend.role_kinds, small, pw - 2 * pad)
        n_rows = (max(len(legend.robots), len(legend.marks)) + 1 if two_columns
                  else len(legend.robots) + len(legend.marks) + 2)
        legend_h = (len(key_lines) + 1 + n_rows) * row + int(0.8 * small)
        bar_h = max(4, px // 2)
        map_top = y + int(1.9 * px)
        side = min(pw - 2 * pad, h - map_top - bar_h - int(2.6 * small) - legend_h - pad)
        self.map_box = None
        if heat_img is not None and side > 16:
            text.draw(panel, "untracked-OI belief density", pad, map_top - int(0.4 * px), px,
                      TEXT)
            ny, nx = heat_img.shape[:2]
            rows = np.minimum((np.arange(side) * ny) // side, ny - 1)
            cols = np.minimum((np.arange(side) * nx) // side, nx - 1)
            panel[map_top:map_top + side, pad:pad + side] = heat_img[rows][:, cols]
            self.map_box = (pad, map_top, side)
            y = map_top + side + int(0.4 * px)
            bar = HEAT_LUT[np.linspace(0, 255, side).astype(int)]
            panel[y:y + bar_h, pad:pad + side] = bar[None]
            y += bar_h + int(1.1 * small)
            text.draw(panel, "0", pad, y, small, TEXT)
            label = f"{'≥ ' if saturated else ''}{heat_top:.3g} m⁻²"
            text.draw(panel, label, pad + side - text.width(label, small), y, small, TEXT)
            y += int(1.2 * small)
            text.draw(panel, caption, pad, y, small, DIM_TEXT)
        else:
            y = map_top
        # The role key: fill colour of each role kind, on as many lines as it needs.
        y += int(0.6 * small) + row
        text.draw(panel, "roles (fill colour)", pad, y, small, DIM_TEXT)
        for line in key_lines:
            y += row
            x = pad
            for k in line:
                disc(panel, x + small // 2, y - small // 3, small / 2.4, ROLE_COLOURS[k])
                x += int(1.3 * small)
                x += text.draw(panel, ROLE_DESCRIPTIONS[k], x, y, small, TEXT) + small
        # Robots (label = identity, disc = role) and marks, side by side or one after another.
        y += row
        x_marks, y_marks = (pad + col_w, y) if two_columns else (pad, None)
        text.draw(panel, "robots", pad, y, small, DIM_TEXT)
        for name, shown, colour in legend.robots:
            if y + row > h - pad // 2:
                break
            y += row
            disc(panel, pad + small // 2, y - small // 3, small / 2.4, colour,
                 ring=(255, 255, 255))
            x = pad + int(1.3 * small)
            x += text.draw(panel, name, x, y, small, (255, 255, 255)) + small // 2
            text.draw(panel, shown, x, y, small, TEXT)
        y = y + row if y_marks is None else y_marks
        text.draw(panel, "marks", x_marks, y, small, DIM_TEXT)
        for mark in legend.marks:
            if y + row > h - pad // 2:
                break
            y += row
            self._sample(panel, mark, x_marks + small // 2, y - small // 3, small)
            text.draw(panel, mark.label, x_marks + int(1.3 * small), y, small, TEXT)
        return panel

    @staticmethod
    def _sample(panel: np.ndarray, mark: LegendMark, cx: int, cy: int, size: int) -> None:
        """The legend's sample of ``mark`` centred on (cx, cy), about ``size`` px across."""
        r = size / 2.4
        c = mark.colour
        if mark.glyph == "oi":
            disc(panel, cx, cy, 0.8 * r, c, ring=OUTLINE)
        elif mark.glyph == "track":
            polyline(panel, ellipse_polylines(np.array([[cx, cy]]),
                                              np.diag([(1.2 * r) ** 2, (0.6 * r) ** 2])[None],
                                              n_sigma=1.0)[0], c)
            disc(panel, cx, cy, 0.45 * r, c)
        elif mark.glyph == "detection":
            disc(panel, cx, cy, 0.55 * r, c)
        elif mark.glyph == "line":
            polyline(panel, np.array([[cx - r, cy + 0.5 * r], [cx + r, cy - 0.5 * r]]), c)
        elif mark.glyph == "path":
            xs = np.linspace(-1.0, 1.0, 9)
            polyline(panel, np.column_stack([cx + 1.2 * r * xs,
                                             cy - 0.5 * r * np.sin(np.pi * xs)]), c, 2.0)
        elif mark.glyph == "fov":
            disc(panel, cx, cy, 1.2 * r, c, alpha=0.35)
            ring(panel, cx, cy, 1.2 * r, c)
        elif mark.glyph == "nbv":
            diamond(panel, cx, cy, r, c)

    # -- the moving marks ---------------------------------------------------------

    def map_px(self, xy: np.ndarray) -> np.ndarray:
        """World (x, y), m -> panel pixel (u, v) on the heat map (needs :attr:`map_box`)."""
        x_map, y_map, side = self.map_box
        xmin, xmax, ymin, ymax = self.bounds
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.column_stack([x_map + (xy[:, 0] - xmin) / (xmax - xmin) * side,
                                y_map + (ymax - xy[:, 1]) / (ymax - ymin) * side])

    def draw_marks(self, panel: np.ndarray, marks: PanelMarks) -> None:
        """Mark the tracks (ellipse, mean), true OIs and robots (role fill, label) on the map."""
        if self.map_box is None:
            return
        dot = max(2.0, self.map_box[2] / 90)
        if len(marks.track_means):
            # 3-sigma ellipses in metres, mapped to pixels (the map's v axis points down).
            ell = ellipse_polylines(marks.track_means, marks.track_covs, n_sigma=3.0)
            for poly in ell:
                polyline(panel, self.map_px(poly), TRACK_COLOUR)
        for u, v in self.map_px(marks.track_means):
            disc(panel, u, v, dot, TRACK_COLOUR, ring=OUTLINE)
        for u, v in self.map_px(marks.targets_xy):
            disc(panel, u, v, 0.9 * dot, TRUE_OI_COLOUR, ring=OUTLINE)
        small = max(8, int(round(0.7 * self.px)))
        for i, (u, v) in enumerate(self.map_px(marks.poses[:, :2])):
            role = marks.roles[i] if i < len(marks.roles) else ""
            disc(panel, u, v, 1.3 * dot, role_colour(role), ring=(255, 255, 255))
            self.text.draw(panel, str(i), int(u + 1.4 * dot + 1), int(v + 0.4 * small), small,
                           (255, 255, 255))


__all__ = ["EPISODE_HEADROOM", "HeatScale", "LegendMark", "PanelLegend", "PanelMarks",
           "SidePanel", "panel_legend"]
