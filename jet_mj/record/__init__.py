"""Recorders of an episode: the Rerun recording, the video, the trajectory file and figures.

* :mod:`jet_mj.record.snapshot` -- what recorders see (:class:`StepSnapshot`, ``Recorder``);
* :mod:`jet_mj.record.rerun_log` -- ``DIR/recording.rrd``;
* :mod:`jet_mj.record.video` -- ``DIR/video.mp4`` (the only recorder that imports MuJoCo),
  with :mod:`~jet_mj.record.video_scene` (overlays in the 3-D scene),
  :mod:`~jet_mj.record.video_panel` (heat map and legend),
  :mod:`~jet_mj.record.raster` (text and shapes in frames),
  :mod:`~jet_mj.record.video_gl` (OpenGL) and :mod:`~jet_mj.record.video_encoder` (ffmpeg);
* :mod:`jet_mj.record.trajectory` -- ``DIR/trajectory.npz``;
* :mod:`jet_mj.record.figures` -- the run's and the paper's figures.

This module holds what they share, all numpy only (no MuJoCo, Rerun or
matplotlib): role and robot colours, covariance ellipses and the belief heat
map on a grid. The choice of an off-screen OpenGL backend is :mod:`jet_mj.gl_backend`'s
(re-exported here as :func:`choose_gl_backend`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from jet_mj.gaussians import GaussianMixture
from jet_mj.gl_backend import choose_gl_backend

__all__ = [
    "ASSIGNMENT_COLOUR",
    "DETECTION_COLOUR",
    "HEAT_LUT",
    "HeatmapGrid",
    "ROBOT_PALETTE",
    "ROLE_COLOURS",
    "ROLE_DESCRIPTIONS",
    "ROLE_KINDS",
    "TRACK_COLOUR",
    "TRUE_OI_COLOUR",
    "belief_heatmap",
    "colourise",
    "choose_gl_backend",
    "covariance_norm",
    "ellipse_polylines",
    "hex_colour",
    "parse_heat_scale",
    "parse_camera",
    "parse_video_size",
    "planned_paths",
    "primary_components",
    "robot_colour",
    "role_colour",
    "role_kind",
    "role_text",
]

# Role colours (RGB, 0-255), shared by Rerun, the video and the figures: the
# Okabe-Ito palette, told apart with the common colour-vision deficiencies, and
# none of them the red of true OIs or the yellow of tracks. A
# role is shown by fill (field of view, planned path, NBV goal, marker); a
# robot's identity by its label ``rK`` (the chassis are all one neutral grey,
# jet_mj.world), so no robot colour reads as a role.
ROLE_COLOURS: dict[str, tuple[int, int, int]] = {
    "exploring": (86, 180, 233),   # sky blue
    "tracking": (0, 158, 115),     # bluish green
    "pursuit": (204, 121, 167),    # reddish purple
    "fallback": (0, 114, 178),     # blue
    "failed": (120, 120, 120),
    "other": (190, 190, 190),
}
ROLE_KINDS: tuple[str, ...] = tuple(ROLE_COLOURS)
"""The role kinds of :func:`role_kind`, in legend order."""
ROLE_DESCRIPTIONS: dict[str, str] = {
    "exploring": "exploring",
    "tracking": "tracking (chance-constrained)",
    "pursuit": "pursuit (hybrid)",
    "fallback": "fallback",
    "failed": "failed (stopped)",
    "other": "no role",
}
"""Legend text of each role kind."""
TRUE_OI_COLOUR = (240, 60, 40)
"""True OIs: red in every view (MuJoCo draws the OIs red too, ``models/target``)."""
TRACK_COLOUR = (255, 215, 0)
DETECTION_COLOUR = (255, 255, 255)
ASSIGNMENT_COLOUR = (255, 255, 255)
WALL_COLOUR = (110, 110, 110)
OBSTACLE_COLOUR = (140, 107, 77)


def role_kind(role: str) -> str:
    """The kind (one of :data:`ROLE_KINDS`) of a planner's role label.

    Labels look like ``exploring``, ``tracking 3`` (track id 3), ``pursuit 3``
    (JET's hybrid pursuit of track 3), ``fallback`` or ``failed``; anything
    else (``placeholder``) is ``other``.
    """
    head = role.strip().split(" ", 1)[0].lower() if role else ""
    return head if head in ROLE_KINDS and head != "other" else "other"


def role_text(role: str) -> str:
    """A role label as a legend shows it: ``tracking 3`` -> ``tracking track 3``.

    The number in ``tracking k`` and ``pursuit k`` is a track id (not an OI's
    index); other labels are returned as they are.
    """
    kind = role_kind(role)
    parts = role.strip().split()
    if kind in ("tracking", "pursuit") and len(parts) == 2 and parts[1].lstrip("-").isdigit():
        return f"{kind} track {parts[1]}"
    return role.strip() or "no role"


# Robot identity colours of the figures (matplotlib's tab10 without its red,
# which marks the OIs), cycled; also the colour of a robot without a known role.
ROBOT_PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)


def robot_colour(robot: int) -> tuple[int, int, int]:
    """Identity colour of robot ``robot`` in the figures (:data:`ROBOT_PALETTE`, cycled)."""
    return ROBOT_PALETTE[robot % len(ROBOT_PALETTE)]


def role_colour(role: str, robot: int | None = None) -> tuple[int, int, int]:
    """RGB colour of a role label (see :func:`role_kind`).

    A robot without a known role (``other``, e.g. the placeholder planner's)
    gets its identity colour from :data:`ROBOT_PALETTE` when ``robot`` is given.
    """
    kind = role_kind(role)
    if kind == "other" and robot is not None:
        return robot_colour(robot)
    return ROLE_COLOURS[kind]


def hex_colour(rgb: Sequence[int]) -> str:
    """``(255, 215, 0)`` -> ``"#ffd700"`` (for matplotlib)."""
    return "#" + "".join(f"{int(c):02x}" for c in rgb[:3])


def covariance_norm(cov: np.ndarray) -> np.ndarray:
    """Spectral norm (largest eigenvalue) of the position block of covariances, m^2.

    Parameters
    ----------
    cov : (..., d, d) covariances with the position (x, y) first, ``d >= 2``.

    Returns
    -------
    (...) largest eigenvalue of each 2x2 position block (closed form).
    """
    c = np.asarray(cov, dtype=float)
    a, b, d = c[..., 0, 0], c[..., 0, 1], c[..., 1, 1]
    return 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b * b)


@functools.lru_cache(maxsize=8)
def _unit_circle(n_points: int) -> tuple[np.ndarray, np.ndarray]:
    phi = np.linspace(0.0, 2.0 * np.pi, n_points)
    return np.cos(phi), np.sin(phi)


def ellipse_polylines(centres: np.ndarray, covs: np.ndarray, n_sigma: float = 3.0,
                      n_points: int = 33) -> np.ndarray:
    """Closed polylines of the ``n_sigma`` ellipses of 2-D Gaussians.

    Parameters
    ----------
    centres : (k, 2) ellipse centres, m.
    covs : (k, d, d) covariances; the leading 2x2 (position) block is used, m^2.
    n_sigma : Mahalanobis radius (3 -> the "3-sigma" ellipse).
    n_points : points per polyline, the last repeating the first.

    Returns
    -------
    (k, n_points, 2) polylines, m.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    c = np.asarray(covs, dtype=float)[..., :2, :2].reshape(-1, 2, 2)
    # A Cholesky factor maps the unit circle onto the 1-sigma ellipse.
    a = np.sqrt(np.maximum(c[:, 0, 0], 1e-18))
    b = c[:, 1, 0] / a
    d = np.sqrt(np.maximum(c[:, 1, 1] - b * b, 0.0))
    u, v = _unit_circle(n_points)
    x = centres[:, :1] + n_sigma * a[:, None] * u[None]
    y = centres[:, 1:] + n_sigma * (b[:, None] * u[None] + d[:, None] * v[None])
    return np.stack([x, y], axis=-1)


def planned_paths(references: Sequence[Any], t_s: float, horizon_s: float,
                  samples: int) -> np.ndarray:
    """Each reference's (x, y) at ``samples`` times over ``[t_s, t_s + horizon_s]``.

    Linear interpolation of the samples, holding the end points, as
    :meth:`controllers.Reference.sample` does for x and y (without its
    per-call overhead: this runs for every robot at every step).

    Returns
    -------
    (n, samples, 2) positions, m.
    """
    times = t_s + np.linspace(0.0, horizon_s, samples)
    out = np.empty((len(references), samples, 2))
    for i, ref in enumerate(references):
        out[i, :, 0] = np.interp(times, ref.times_s, ref.states[:, 0])
        out[i, :, 1] = np.interp(times, ref.times_s, ref.states[:, 1])
    return out


@dataclass(frozen=True, kw_only=True)
class HeatmapGrid:
    """A regular grid of cell centres over a rectangle.

    Attributes
    ----------
    extent : (xmin, xmax, ymin, ymax) of the covered rectangle, m (the arena).
    shape : (ny, nx) cells; row 0 is at ``ymin`` (matplotlib's ``origin="lower"``).
    """

    extent: tuple[float, float, float, float]
    shape: tuple[int, int]

    def __post_init__(self) -> None:
        xmin, xmax, ymin, ymax = self.extent
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"extent: expected xmin < xmax and ymin < ymax, got {self.extent}")
        if len(self.shape) != 2 or min(self.shape) < 1:
            raise ValueError(f"shape: expected (ny, nx) with positive entries, got {self.shape}")

    @classmethod
    def over(cls, bounds: Sequence[float], cell_m: float) -> HeatmapGrid:
        """Cells of about ``cell_m`` over ``bounds`` (xmin, xmax, ymin, ymax)."""
        xmin, xmax, ymin, ymax = (float(v) for v in bounds)
        nx = max(1, int(round((xmax - xmin) / cell_m)))
        ny = max(1, int(round((ymax - ymin) / cell_m)))
        return cls(extent=(xmin, xmax, ymin, ymax), shape=(ny, nx))

    @property
    def cell_size(self) -> tuple[float, float]:
        """(width, height) of one cell, m."""
        xmin, xmax, ymin, ymax = self.extent
        return (xmax - xmin) / self.shape[1], (ymax - ymin) / self.shape[0]

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates: x (nx,), y (ny,), m."""
        xmin, _, ymin, _ = self.extent
        cw, ch = self.cell_size
        return (xmin + cw * (np.arange(self.shape[1]) + 0.5),
                ymin + ch * (np.arange(self.shape[0]) + 0.5))


# One-entry cache: the Rerun recorder, the video and the trajectory file ask for
# the same step's heat map; the mixture object identifies the step.
_heat_cache: list = [None, None, None]


def _gm_on_grid(mixture: GaussianMixture, x: np.ndarray, y: np.ndarray,
                chunk: int = 128) -> np.ndarray:
    """2-D mixture density at every (x[j], y[i]), shape (ny, nx).

    The quadratic form splits into x-only, y-only and cross terms, so each
    component costs one multiply-add and one exp per cell (float32), about
    20 times faster than evaluating ``mixture.pdf`` on the flattened grid.
    """
    mu, s, w = mixture.means, mixture.covs, mixture.weights
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] ** 2
    a = (0.5 * s[:, 1, 1] / det).astype(np.float32)
    b = (-s[:, 0, 1] / det).astype(np.float32)
    c = (0.5 * s[:, 0, 0] / det).astype(np.float32)
    coef = (w / (2.0 * np.pi * np.sqrt(det))).astype(np.float32)
    out = np.zeros((len(y), len(x)), dtype=np.float32)
    for k0 in range(0, len(w), chunk):  # bounds the (ny, nx, chunk) temporary
        sl = slice(k0, k0 + chunk)
        dx = (x[:, None] - mu[None, sl, 0]).astype(np.float32)
        dy = (y[:, None] - mu[None, sl, 1]).astype(np.float32)
        q = (b[sl] * dx)[None] * dy[:, None, :]
        q += (a[sl] * dx * dx)[None]
        q += (c[sl] * dy * dy)[:, None, :]
        np.exp(-q, out=q)
        out += q @ coef[sl]
    return out


def belief_heatmap(mixture: GaussianMixture, scale: float, grid: HeatmapGrid,
                   obstacles: Sequence[tuple[float, float, float, float]] = ()) -> np.ndarray:
    """The untracked-OI belief density on ``grid``, m^-2.

    Parameters
    ----------
    mixture, scale : the belief is ``scale * mixture.pdf`` inside the arena
        (:attr:`StepSnapshot.untracked`, :attr:`StepSnapshot.untracked_scale`).
    grid : where to evaluate it (cell centres).
    obstacles : (cx, cy, hx, hy) boxes, m; cells whose centre lies inside get 0.

    Returns
    -------
    (ny, nx) float32 densities, row 0 at ``ymin``. Read-only; cached for the
    last (mixture, grid) pair, so several recorders share one evaluation.
    """
    key = (grid, tuple(tuple(o) for o in obstacles), float(scale))
    if _heat_cache[0] is mixture and _heat_cache[1] == key:
        return _heat_cache[2]
    x, y = grid.centres()
    dens = float(scale) * _gm_on_grid(mixture, x, y)
    xx, yy = np.meshgrid(x, y)
    for cx, cy, hx, hy in obstacles:
        dens[(np.abs(xx - cx) < hx) & (np.abs(yy - cy) < hy)] = 0.0
    out = dens.astype(np.float32)
    out.setflags(write=False)
    _heat_cache[:] = [mixture, key, out]
    return out


def primary_components(mixture: GaussianMixture, bounds: Sequence[float]
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mixture's components centred inside ``bounds`` (its mirror images dropped).

    Returns
    -------
    weights (k,), means (k, 2), covs (k, 2, 2) of those components.
    """
    xmin, xmax, ymin, ymax = bounds
    mu = mixture.means
    keep = ((mu[:, 0] >= xmin) & (mu[:, 0] <= xmax) & (mu[:, 1] >= ymin) & (mu[:, 1] <= ymax))
    return mixture.weights[keep], mu[keep], mixture.covs[keep]


# matplotlib's "inferno" sampled at 9 points (warmer = likelier, as in the paper's
# heat maps), interpolated to 256 entries, so the recorders need no matplotlib.
_INFERNO_ANCHORS = np.array([
    (0, 0, 4), (33, 12, 74), (87, 16, 110), (138, 34, 106), (188, 55, 84),
    (228, 90, 49), (249, 142, 9), (249, 203, 53), (252, 255, 164)], dtype=float)
HEAT_LUT = np.stack([np.interp(np.linspace(0, 1, 256), np.linspace(0, 1, 9), _INFERNO_ANCHORS[:, c])
                     for c in range(3)], axis=-1).round().astype(np.uint8)


def colourise(values: np.ndarray, vmax: float | None = None) -> np.ndarray:
    """Map non-negative values to RGB through :data:`HEAT_LUT`.

    Parameters
    ----------
    values : (...) array, e.g. a heat map in m^-2.
    vmax : value shown at the top of the scale (default: the maximum, so the
        map shows relative density).

    Returns
    -------
    (..., 3) uint8 colours.
    """
    v = np.asarray(values, dtype=np.float32)
    top = float(np.max(v)) if vmax is None else float(vmax)
    if not top > 0:
        return HEAT_LUT[np.zeros(v.shape, dtype=np.intp)]
    idx = np.clip(v * (255.0 / top), 0, 255).astype(np.intp)
    return HEAT_LUT[idx]


MAX_VIDEO_SIZE = (3840, 2160)
MIN_VIDEO_SIZE = (160, 120)


def parse_video_size(text: str) -> tuple[int, int]:
    """``"1280x720"`` -> ``(1280, 720)``: even, within the min and max video sizes.

    Raises
    ------
    ValueError
        With a message naming the bad value (H.264 in yuv420p needs even sizes).
    """
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"{text!r} is not WIDTHxHEIGHT, e.g. 1280x720")
    w, h = int(parts[0]), int(parts[1])
    if w % 2 or h % 2:
        raise ValueError(f"{w}x{h}: width and height must be even (H.264, yuv420p)")
    if not (MIN_VIDEO_SIZE[0] <= w <= MAX_VIDEO_SIZE[0]
            and MIN_VIDEO_SIZE[1] <= h <= MAX_VIDEO_SIZE[1]):
        raise ValueError(f"{w}x{h}: must lie between {MIN_VIDEO_SIZE[0]}x{MIN_VIDEO_SIZE[1]} "
                         f"and {MAX_VIDEO_SIZE[0]}x{MAX_VIDEO_SIZE[1]}")
    return w, h


def parse_camera(text: str, n_robots: int) -> str:
    """Validate ``overhead`` or ``robotK`` (``0 <= K < n_robots``); returns it normalised."""
    t = text.strip().lower()
    if t == "overhead":
        return t
    if t.startswith("robot") and t[5:].isdigit() and int(t[5:]) < n_robots:
        return f"robot{int(t[5:])}"
    raise ValueError(f"{text!r}: expected 'overhead' or 'robotK' with K in 0..{n_robots - 1}")


HEAT_SCALES = ("episode", "frame")
"""The named heat-map scales of :func:`parse_heat_scale` (a number is the third kind)."""


def parse_heat_scale(value: str | float) -> str | float:
    """Validate a heat-map colour scale: ``episode``, ``frame`` or a density in m^-2.

    ``episode`` fixes the top of the scale once per episode, ``frame`` takes
    each heat map's own peak, a positive finite number fixes it at that
    density (:class:`jet_mj.record.video.VideoParams`, ``heat_scale``).

    Returns
    -------
    ``"episode"``, ``"frame"`` or the density as a float, m^-2.

    Raises
    ------
    ValueError
        With a message naming the bad value.
    """
    if isinstance(value, str):
        text = value.strip().lower()
        if text in HEAT_SCALES:
            return text
        try:
            number = float(text)
        except ValueError:
            raise ValueError(f"{value!r}: expected 'episode', 'frame' or a density in m^-2 "
                             "(a positive number)") from None
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{value!r}: expected 'episode', 'frame' or a density in m^-2")
    else:
        number = float(value)
    if not (number > 0 and np.isfinite(number)):
        raise ValueError(f"{value!r}: a density scale must be a positive finite number (m^-2)")
    return number
