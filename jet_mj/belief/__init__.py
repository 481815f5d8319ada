"""Beliefs: robot localisation, tracked-OI filters and the untracked-OI Gaussian mixture."""

from jet_mj.belief.untracked import UntrackedBelief
from jet_mj.gaussians import GaussianMixture

__all__ = ["GaussianMixture", "UntrackedBelief"]
