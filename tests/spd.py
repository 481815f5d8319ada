"""Shared check: is a covariance symmetric positive definite?"""

from __future__ import annotations

import numpy as np

# Relative asymmetry allowed: the bound jet_mj.gaussians.GaussianMixture enforces.
SYMMETRY_RTOL = 1e-9


def is_spd(p: np.ndarray) -> bool:
    """Finite, symmetric to round-off (relative ``SYMMETRY_RTOL``), and Cholesky succeeds."""
    p = np.asarray(p, dtype=float)
    if p.ndim != 2 or p.shape[0] != p.shape[1] or not np.all(np.isfinite(p)):
        return False
    scale = max(float(np.abs(p).max()), 1e-300)
    if float(np.abs(p - p.T).max()) > SYMMETRY_RTOL * scale:
        return False
    try:
        np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        return False
    return True
