"""A confirmed track as the team's belief hands it out (to planners and recorders)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class TrackInfo:
    """A confirmed track as the planner sees it.

    Attributes
    ----------
    id : track id (stable over the track's life).
    mean : (4,) state estimate (px m, py m, vx m/s, vy m/s).
    cov : (4, 4) state covariance.
    """

    id: int
    mean: np.ndarray
    cov: np.ndarray


__all__ = ["TrackInfo"]
