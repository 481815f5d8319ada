"""Drawing into RGB frames with numpy: text, discs, rings, lines and diamonds.

What the video stamps onto its frames after MuJoCo rendered the scene (the
labels, the side panel). Frames are (H, W, 3) uint8 arrays, pixel (u, v) is
column u, row v from the top; every function clips at the frame's edges.
Text is rasterised by matplotlib's FreeType bindings (DejaVu Sans, which has
the ``σ``, ``≥`` and ``⁻²`` glyphs), once per (string, size).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

Colour = tuple[int, int, int]


class TextRenderer:
    """Anti-aliased text stamped into RGB frames; one cached bitmap per (string, size)."""

    def __init__(self) -> None:
        from matplotlib import font_manager, ft2font

        self._font = ft2font.FT2Font(font_manager.findfont("DejaVu Sans"))

    @functools.lru_cache(maxsize=1024)  # noqa: B019 - one renderer per recorder, strings repeat
    def bitmap(self, text: str, px: int) -> tuple[np.ndarray, int]:
        """(alpha (h, w) float32 in 0..1, pixels from the bitmap's top to the baseline)."""
        f = self._font
        f.set_size(px * 0.75, 96)  # points at 96 dpi -> px pixels per em
        f.set_text(text, 0.0)
        f.draw_glyphs_to_bitmap(antialiased=True)
        img = np.asarray(f.get_image(), dtype=np.float32) / 255.0
        descent = int(round(f.get_descent() / 64.0))
        return img, img.shape[0] - descent

    def width(self, text: str, px: int) -> int:
        """Width of ``text`` at ``px`` pixels per em, pixels."""
        return self.bitmap(text, px)[0].shape[1] if text else 0

    def draw(self, frame: np.ndarray, text: str, x: int, baseline: int, px: int,
             colour: Colour = (230, 230, 230)) -> int:
        """Draw ``text`` with its baseline at row ``baseline``; returns its width in pixels."""
        if not text:
            return 0
        alpha, ascent = self.bitmap(text, px)
        y0 = baseline - ascent
        h, w = alpha.shape
        fh, fw = frame.shape[:2]
        xa, ya, xb, yb = max(x, 0), max(y0, 0), min(x + w, fw), min(y0 + h, fh)
        if xa >= xb or ya >= yb:
            return w
        a = alpha[ya - y0:yb - y0, xa - x:xb - x, None]
        region = frame[ya:yb, xa:xb].astype(np.float32)
        region += a * (np.asarray(colour, dtype=np.float32) - region)
        frame[ya:yb, xa:xb] = region.astype(np.uint8)
        return w


@functools.lru_cache(maxsize=64)
def _disc_offsets(r10: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel offsets (dy, dx) of a disc of radius ``r10 / 10`` pixels."""
    r = r10 / 10.0
    k = int(math.ceil(r))
    dy, dx = np.mgrid[-k:k + 1, -k:k + 1]
    keep = np.hypot(dx, dy) <= r
    return dy[keep], dx[keep]


def _stamp(frame: np.ndarray, ys: np.ndarray, xs: np.ndarray, colour: Colour,
           alpha: float = 1.0) -> None:
    """Set (or blend, ``alpha < 1``) the pixels (ys, xs) that lie inside ``frame``."""
    h, w = frame.shape[:2]
    ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
    ys, xs = ys[ok], xs[ok]
    if alpha >= 1.0:
        frame[ys, xs] = colour
        return
    old = frame[ys, xs].astype(np.float32)
    frame[ys, xs] = (old + alpha * (np.asarray(colour, np.float32) - old)).astype(np.uint8)


def disc(frame: np.ndarray, cx: float, cy: float, r: float, colour: Colour,
         ring: Colour | None = None, alpha: float = 1.0) -> None:
    """A filled disc of radius ``r`` px (with an optional 1-px outline) centred on (cx, cy)."""
    for radius, c in (((r + 1.0, ring), (r, colour)) if ring is not None else ((r, colour),)):
        dy, dx = _disc_offsets(int(round(10 * radius)))
        _stamp(frame, dy + int(round(cy)), dx + int(round(cx)), c,
               1.0 if c is ring else alpha)


def polyline(frame: np.ndarray, points: np.ndarray, colour: Colour, width: float = 1.0,
             alpha: float = 1.0) -> None:
    """A polyline through ``points`` (k, 2) pixel (u, v), ``width`` px thick."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) < 2:
        return
    seg = np.diff(pts, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) * 2).astype(int))
    samples = np.concatenate([p0 + np.linspace(0.0, 1.0, k, endpoint=False)[:, None] * d
                              for p0, d, k in zip(pts[:-1], seg, n, strict=True)] + [pts[-1:]])
    dy, dx = _disc_offsets(int(round(10 * max(0.5, width / 2))))
    ys = (np.round(samples[:, 1]).astype(int)[:, None] + dy[None]).ravel()
    xs = (np.round(samples[:, 0]).astype(int)[:, None] + dx[None]).ravel()
    if alpha < 1.0:  # blend each pixel once
        key = np.unique(ys.astype(np.int64) * 65536 + xs)
        ys, xs = key // 65536, key % 65536
    _stamp(frame, ys, xs, colour, alpha)


def ring(frame: np.ndarray, cx: float, cy: float, r: float, colour: Colour,
         width: float = 1.0) -> None:
    """A circle of radius ``r`` px centred on (cx, cy), ``width`` px thick."""
    phi = np.linspace(0.0, 2 * math.pi, max(16, int(2 * math.pi * r)))
    polyline(frame, np.column_stack([cx + r * np.cos(phi), cy + r * np.sin(phi)]), colour,
             width)


def diamond(frame: np.ndarray, cx: float, cy: float, r: float, colour: Colour,
            outline: Colour | None = None) -> None:
    """A filled diamond (a square on its corner), ``r`` px from centre to corner."""
    k = int(math.ceil(r)) + 1
    dy, dx = np.mgrid[-k:k + 1, -k:k + 1]
    if outline is not None:
        edge = np.abs(dx) + np.abs(dy) <= r + 1.0
        _stamp(frame, (dy[edge] + int(round(cy))), (dx[edge] + int(round(cx))), outline)
    inside = np.abs(dx) + np.abs(dy) <= r
    _stamp(frame, dy[inside] + int(round(cy)), dx[inside] + int(round(cx)), colour)


def fill_rect(frame: np.ndarray, x0: int, y0: int, x1: int, y1: int, colour: Colour,
              alpha: float = 1.0) -> None:
    """Fill the rectangle of columns ``x0..x1 - 1`` and rows ``y0..y1 - 1``."""
    h, w = frame.shape[:2]
    xa, xb, ya, yb = max(x0, 0), min(x1, w), max(y0, 0), min(y1, h)
    if xa >= xb or ya >= yb:
        return
    region = frame[ya:yb, xa:xb]
    if alpha >= 1.0:
        region[:] = colour
    else:
        old = region.astype(np.float32)
        region[:] = (old + alpha * (np.asarray(colour, np.float32) - old)).astype(np.uint8)


def darken(frame: np.ndarray, x0: int, y0: int, x1: int, y1: int, factor: int = 3) -> None:
    """Divide the rectangle's pixels by ``factor`` (a dark box behind a label)."""
    h, w = frame.shape[:2]
    box = frame[max(y0, 0):min(y1, h), max(x0, 0):min(x1, w)]
    box //= factor


def lighter(colour: Sequence[int], amount: float = 0.5) -> Colour:
    """``colour`` moved ``amount`` of the way to white."""
    return tuple(int(round(c + amount * (255 - c))) for c in colour[:3])  # type: ignore[return-value]


__all__ = ["Colour", "TextRenderer", "darken", "diamond", "disc", "fill_rect", "lighter",
           "polyline", "ring"]
