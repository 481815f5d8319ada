"""The shared Gaussian-mixture belief over the position of every untracked OI.

Every OI that is not yet detected has the same distribution ``p(a)`` (eq.
GM_Unknown): a Gaussian mixture that only ever receives *negative*
measurements, ``p(a) <- p(a) prod_i (1 - P(O=1 | x_i, a))`` (eq. GM_Sensor),
and diffuses between them.

The walled arena (docs/design.md, "Modelling choices")
------------------------------------------------------
OIs cannot leave the arena, so the motion model reflects at the walls. The
belief is held by the **method of images**: a mixture ``f`` of *primary*
components, all centred inside the arena, whose density inside the arena is
``b(a) = sum_R f(R a)``, the sum running over ``f`` and its mirror images
across the walls (first-order images, and the corner image; components more
than ``image_sigmas`` standard deviations from a wall need none).

* **Predict** adds ``Q dt`` (isotropic, so reflection-invariant) to every
  covariance; the image sum of a convolution is the convolution of the image
  sum, so the reflected random walk is exact.
* **Negative update.** ``b(a) L(a)`` with ``L = prod_i (1 - P_d(x_i, .))`` is
  the image sum of ``f(u) L(fold(u))``: every image region is updated with
  the robots *reflected into that region*, never with every image of every
  robot (which would count a robot near a wall twice).
  Only components some detector reaches (expected detection >= ``reach_tol``)
  are touched. They are **split** (moment-preserving five-way splits along
  the major axis) while a piece is larger than ``split_std_ratio`` detector
  standard deviations and either its mass at stake (weight x expected
  detection) is at least ``split_tol`` or it is coarser than
  ``coarse_std_ratio`` detector standard deviations; at most
  ``max_pieces_ratio * max_components`` pieces per scan. Each piece is
  updated in closed form (exact zeroth, first and second moments of
  ``N(a; mu, S) (1 - sum_l zeta_l exp(-1/2 d' S_Ol^-1 d))``, robot after
  robot); a piece whose tail beyond a wall a *reflected* robot reaches is
  updated with the folded likelihood ``L(fold(u))`` by a 5 x 5 Gauss-Hermite
  rule instead. The pieces are then **merged back** by Runnalls' cost
  (batched over nearest-neighbour candidate pairs, vectorised; see
  :func:`jet_mj.gaussians.reduce_runnalls`) to at most ``max_components``.
* Obstacles (small boxes) hold no mass: :meth:`UntrackedBelief.pdf` is zero
  inside them and is renormalised over the free floor, and
  :meth:`UntrackedBelief.detection_prob` subtracts their share (box
  quadrature). The components themselves diffuse through obstacles, which
  keeps the mass an obstacle would reflect (the walk is not absorbed); the
  test against a grid whose walk reflects off the box agrees to 5e-4 in
  detection probability next to it.
* **Mass floor.** A scan that rules out almost all the belief (surviving
  fraction below ``mass_floor``) means the model was wrong: the posterior is
  re-inflated towards a uniform mixture over the arena (weight
  ``mass_floor - surviving``, before normalising), so the belief always stays
  a valid, finite distribution.

Every operation is deterministic (no sampling anywhere).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from jet_mj.gaussians import (
    GaussianMixture,
    det,
    gaussian_pdf,
    quad_form,
    reduce_runnalls,
)
from jet_mj.sensing.detector import DetectionModel

__all__ = ["UntrackedBelief", "UntrackedParams"]

# Moment-preserving five-way split of N(0, 1) along one axis: children
# N(o_k, 0.6^2) with weights w_k. The weights and offsets minimise the L1
# distance to N(0, 1) under the constraint sum w_k o_k^2 = 1 - 0.6^2 (mean and
# variance exact); the mixture is within TV 0.0017 of N(0, 1), seven times
# closer than the three-way L2-optimal split (DeMars, Bishop and Jah 2013) made
# variance-preserving (TV 0.012), for the same number of pieces per factor of
# standard deviation removed.
_SPLIT_W = np.array([0.042459, 0.248658, 0.417767, 0.248658, 0.042459])
_SPLIT_W = _SPLIT_W / _SPLIT_W.sum()
_SPLIT_O = np.array([-1.814345, -0.851362, 0.0, 0.851362, 1.814345])
_SPLIT_O = _SPLIT_O * np.sqrt((1 - 0.6**2) / (_SPLIT_W @ _SPLIT_O**2))  # exact variance
_SPLIT_VAR = 0.6**2

# 5-point Gauss-Hermite rule for N(0, 1) (probabilists'), tensorised to 2-D.
_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(5)
_GH_W = _GH_W / _GH_W.sum()
_GH2_X = np.stack(np.meshgrid(_GH_X, _GH_X, indexing="ij"), -1).reshape(-1, 2)
_GH2_W = np.outer(_GH_W, _GH_W).ravel()

# Pieces that a mirrored robot reaches by at least this take the folded-likelihood
# quadrature; below it the closed form's error on the tail is smaller still.
_QUAD_TOL = 1e-3
_MIN_VAR_M2 = 1e-6  # covariance eigenvalue floor, (1 mm)^2


@dataclass(frozen=True, kw_only=True)
class UntrackedParams:
    """Parameters of :class:`UntrackedBelief` (defaults from docs/belief.md).

    Attributes
    ----------
    max_components : mixture size after every reduction (primaries, images not counted).
    diffusion_m2_s : variance rate of the random walk of an untracked OI,
        per axis: ``Q dt = diffusion_m2_s * dt * I``, m^2/s.
    split_std_ratio : a reached piece is split until its largest standard
        deviation is at most this times the detector's smallest one.
    split_tol : a piece is split if its mass at stake, its weight times a
        robot's expected detection of it (``gamma_j int P_d N_j``), is at least
        this (dimensionless; the weights sum to one) ...
    coarse_std_ratio : ... or if its largest standard deviation exceeds this
        times the detector's smallest one and a robot reaches it at all
        (``reach_tol``): coarse pieces are never updated whole.
    reach_tol : components whose expected detection is below this for every
        robot are left untouched by a scan.
    prune_weight : pieces whose weight falls below this fraction of the
        total are dropped before merging.
    image_sigmas : a component gets a mirror image across a wall closer than
        this many standard deviations.
    mass_floor : surviving-mass fraction below which a scan re-inflates the
        belief towards uniform.
    max_split_rounds : bound on the splitting recursion.
    max_pieces_ratio : a scan creates at most this many pieces per component
        of the budget (``max_pieces_ratio * max_components``); past it only
        the pieces with the largest stake are split. Bounds the cost when a
        coarse mixture meets a large detector.
    """

    max_components: int = 256
    diffusion_m2_s: float = 0.1
    split_std_ratio: float = 0.5
    split_tol: float = 3e-5
    coarse_std_ratio: float = 1.0
    reach_tol: float = 1e-3
    prune_weight: float = 1e-10
    image_sigmas: float = 4.0
    mass_floor: float = 1e-9
    max_split_rounds: int = 16
    max_pieces_ratio: int = 4

    def __post_init__(self) -> None:
        if not (isinstance(self.max_components, int) and self.max_components >= 1):
            raise ValueError(f"max_components: must be a positive integer, "
                             f"got {self.max_components!r}")
        if not (isinstance(self.max_pieces_ratio, int) and self.max_pieces_ratio >= 1):
            raise ValueError(f"max_pieces_ratio: must be a positive integer, "
                             f"got {self.max_pieces_ratio!r}")
        if not (isinstance(self.max_split_rounds, int) and self.max_split_rounds >= 0):
            raise ValueError(f"max_split_rounds: must be a non-negative integer, "
                             f"got {self.max_split_rounds!r}")
        for name in ("diffusion_m2_s", "prune_weight", "reach_tol", "split_tol", "mass_floor"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a non-negative finite number, got {v!r}")
        for name in ("split_std_ratio", "coarse_std_ratio", "image_sigmas"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive finite number, got {v!r}")
        if not self.mass_floor < 1:
            raise ValueError(f"mass_floor: must be below 1, got {self.mass_floor!r}")


def _validate_bounds(bounds: Sequence[float]) -> tuple[float, float, float, float]:
    try:
        b = tuple(float(v) for v in bounds)
    except (TypeError, ValueError):
        raise ValueError(f"bounds: expected (xmin, xmax, ymin, ymax), got {bounds!r}") from None
    if len(b) != 4 or not all(math.isfinite(v) for v in b) or not (b[0] < b[1] and b[2] < b[3]):
        raise ValueError(f"bounds: expected finite (xmin, xmax, ymin, ymax) with "
                         f"xmin < xmax and ymin < ymax, got {bounds!r}")
    return b  # type: ignore[return-value]


def _validate_obstacles(obstacles: Sequence[Sequence[float]]) -> np.ndarray:
    arr = np.asarray(obstacles, dtype=float).reshape(-1, 4) if len(obstacles) else np.zeros(
        (0, 4))
    if arr.shape[1] != 4 or not np.all(np.isfinite(arr)) or np.any(arr[:, 2:] <= 0):
        raise ValueError("obstacles: expected (cx, cy, hx, hy) boxes with positive half sizes")
    return arr


def _fold(v: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Reflect coordinates into [lo, hi]; returns folded values and the flip parity."""
    w = hi - lo
    y = np.mod(v - lo, 2.0 * w)
    flip = y > w
    return lo + np.where(flip, 2.0 * w - y, y), flip


def _principal(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest eigenvalue and its unit eigenvector of symmetric 2x2 matrices."""
    a, b, c = s[..., 0, 0], s[..., 0, 1], s[..., 1, 1]
    half = 0.5 * (a - c)
    lam = 0.5 * (a + c) + np.hypot(half, b)
    phi = 0.5 * np.arctan2(2.0 * b, a - c)
    return lam, np.stack([np.cos(phi), np.sin(phi)], -1)


def _floor_cov(s: np.ndarray) -> np.ndarray:
    """Symmetrise and floor the eigenvalues of 2x2 covariances at ``_MIN_VAR_M2``."""
    s = 0.5 * (s + np.swapaxes(s, -1, -2))
    a, b, c = s[..., 0, 0], s[..., 0, 1], s[..., 1, 1]
    lo = 0.5 * (a + c) - np.hypot(0.5 * (a - c), b)
    bad = lo < _MIN_VAR_M2
    if np.any(bad):
        s = s.copy()
        s[bad] += (_MIN_VAR_M2 - lo[bad])[:, None, None] * np.eye(2)
    return s


class UntrackedBelief:
    """GM belief over the position of an untracked OI in a walled arena.

    Parameters
    ----------
    prior : GaussianMixture over OI position (2-D). Its components (folded
        into the arena if centred outside) become the primaries: the prior
        density inside the arena is the prior plus its mirror images, i.e.
        mass the prior puts beyond a wall is reflected back in, as the walls
        would do. Reduced to ``max_components`` if larger.
    detector : the :class:`~jet_mj.sensing.DetectionModel` of every robot.
    bounds : (xmin, xmax, ymin, ymax) of the free floor, metres.
    max_components, diffusion_m2_s, ... : see :class:`UntrackedParams`.
    obstacles : sequence of (cx, cy, hx, hy) boxes (centre and half sizes, m).
    """

    def __init__(
        self,
        prior: GaussianMixture,
        detector: DetectionModel,
        bounds: Sequence[float],
        *,
        max_components: int = UntrackedParams.max_components,
        diffusion_m2_s: float = UntrackedParams.diffusion_m2_s,
        obstacles: Sequence[Sequence[float]] = (),
        split_std_ratio: float = UntrackedParams.split_std_ratio,
        split_tol: float = UntrackedParams.split_tol,
        coarse_std_ratio: float = UntrackedParams.coarse_std_ratio,
        reach_tol: float = UntrackedParams.reach_tol,
        prune_weight: float = UntrackedParams.prune_weight,
        image_sigmas: float = UntrackedParams.image_sigmas,
        mass_floor: float = UntrackedParams.mass_floor,
        max_split_rounds: int = UntrackedParams.max_split_rounds,
        max_pieces_ratio: int = UntrackedParams.max_pieces_ratio,
    ) -> None:
        if not isinstance(prior, GaussianMixture) or prior.dim != 2:
            raise ValueError("prior: expected a 2-D GaussianMixture")
        if not isinstance(detector, DetectionModel):
            raise ValueError("detector: expected a DetectionModel")
        self.bounds = _validate_bounds(bounds)
        self.params = UntrackedParams(
            max_components=max_components, diffusion_m2_s=diffusion_m2_s,
            split_std_ratio=split_std_ratio, split_tol=split_tol,
            coarse_std_ratio=coarse_std_ratio, reach_tol=reach_tol,
            prune_weight=prune_weight, image_sigmas=image_sigmas, mass_floor=mass_floor,
            max_split_rounds=max_split_rounds, max_pieces_ratio=max_pieces_ratio)
        self.detector = detector
        self.obstacles = _validate_obstacles(obstacles)
        self._obs_pts, self._obs_area = self._obstacle_quadrature()
        # Split target: a fraction of the detector's narrowest standard deviation.
        det_var = float(np.linalg.eigvalsh(detector.covs).min())
        self._split_var = self.params.split_std_ratio**2 * det_var
        self._coarse_var = self.params.coarse_std_ratio**2 * det_var
        xmin, xmax, ymin, ymax = self.bounds
        # Re-inflation mixture (see update_negative): the default uniform lattice.
        self._uniform = self.uniform_prior(self.bounds)
        self.log_evidence = 0.0  # sum of log P(no detection) over the scans, for diagnostics
        self.n_reinflations = 0
        w, mu, s = self._fold_components(prior.weights, prior.means, prior.covs)
        self._set(*reduce_runnalls(w, mu, s, self.params.max_components))

    # ------------------------------------------------------------------ priors

    @staticmethod
    def uniform_prior(
        bounds: Sequence[float],
        n_x: int | None = None,
        n_y: int | None = None,
        exclude_points: np.ndarray | None = None,
        exclusion_radius_m: float = 2.0,
        *,
        spacing_m: float = 1.0,
        sigma_ratio: float = 0.7,
    ) -> GaussianMixture:
        """A lattice mixture whose image sum is uniform over the arena (study 2's prior).

        ``n_x * n_y`` equal Gaussians at the cell centres of an ``n_x`` by
        ``n_y`` grid (default: cells of about ``spacing_m``, 1 m, i.e. 12 x 12
        in the 12 m arena), standard deviation ``sigma_ratio`` times the cell
        size along each axis. With the mirror images the lattice continues
        across the walls, so the in-arena density is flat to a relative
        ripple of about ``2 exp(-2 pi^2 sigma_ratio^2)`` (1e-4 for 0.7).
        Components centred within ``exclusion_radius_m`` of any of
        ``exclude_points`` (k, 2) are dropped: no prior mass near the robots'
        start (the hole's edge is soft, about one cell wide).

        A lattice near the detector's scale matters: measured in
        docs/belief.md, a 1.5 m lattice (8 x 8) costs the belief about twice
        the TV error of the 1 m one, because every coarse component must be
        split again wherever a robot first reaches it.
        """
        xmin, xmax, ymin, ymax = _validate_bounds(bounds)
        if not (isinstance(spacing_m, int | float) and math.isfinite(spacing_m)
                and spacing_m > 0):
            raise ValueError(f"spacing_m: must be positive, got {spacing_m!r}")
        if n_x is None:
            n_x = max(1, round((xmax - xmin) / spacing_m))
        if n_y is None:
            n_y = max(1, round((ymax - ymin) / spacing_m))
        for name, n in (("n_x", n_x), ("n_y", n_y)):
            if not (isinstance(n, int | np.integer) and not isinstance(n, bool) and n >= 1):
                raise ValueError(f"{name}: must be a positive integer, got {n!r}")
        if not (isinstance(exclusion_radius_m, int | float) and math.isfinite(exclusion_radius_m)
                and exclusion_radius_m >= 0):
            raise ValueError(f"exclusion_radius_m: must be non-negative, got "
                             f"{exclusion_radius_m!r}")
        if not (isinstance(sigma_ratio, int | float) and sigma_ratio > 0):
            raise ValueError(f"sigma_ratio: must be positive, got {sigma_ratio!r}")
        hx, hy = (xmax - xmin) / n_x, (ymax - ymin) / n_y
        gx = xmin + hx * (np.arange(n_x) + 0.5)
        gy = ymin + hy * (np.arange(n_y) + 0.5)
        means = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        keep = np.ones(len(means), dtype=bool)
        if exclude_points is not None:
            pts = np.asarray(exclude_points, dtype=float).reshape(-1, 2)
            if not np.all(np.isfinite(pts)):
                raise ValueError("exclude_points: contains NaN or infinite entries")
            d = np.linalg.norm(means[:, None] - pts[None], axis=-1)
            keep = np.all(d >= exclusion_radius_m, axis=1)
            if not keep.any():
                raise ValueError("exclude_points: the exclusion removes the whole arena")
        covs = np.zeros((int(keep.sum()), 2, 2))
        covs[:, 0, 0] = (sigma_ratio * hx) ** 2
        covs[:, 1, 1] = (sigma_ratio * hy) ** 2
        return GaussianMixture(np.ones(int(keep.sum())), means[keep], covs)

    # ------------------------------------------------------------------ state

    def _set(self, w: np.ndarray, mu: np.ndarray, s: np.ndarray) -> None:
        total = w.sum()
        self._w = w / total
        self._mu = mu
        self._s = _floor_cov(s)
        self._cache: dict[str, object] = {}

    @property
    def n_components(self) -> int:
        """Number of primary components (mirror images not counted)."""
        return int(self._w.size)

    @property
    def primaries(self) -> GaussianMixture:
        """The primary mixture ``f`` (means inside the arena, images not included)."""
        return GaussianMixture(self._w, self._mu, self._s)

    def _fold_components(self, w, mu, s):
        """Replace components centred outside the arena by their mirror images."""
        xmin, xmax, ymin, ymax = self.bounds
        fx, flipx = _fold(mu[:, 0], xmin, xmax)
        fy, flipy = _fold(mu[:, 1], ymin, ymax)
        odd = flipx ^ flipy
        s = np.array(s, dtype=float, copy=True)
        s[odd, 0, 1] *= -1.0
        s[odd, 1, 0] *= -1.0
        return np.array(w, dtype=float), np.stack([fx, fy], -1), s

    def _images(self, w, mu, s):
        """Primaries plus their mirror images across nearby walls (and corners)."""
        xmin, xmax, ymin, ymax = self.bounds
        k = self.params.image_sigmas
        sx, sy = np.sqrt(s[:, 0, 0]), np.sqrt(s[:, 1, 1])
        # For each axis: (mask, reflected coordinate) for identity, low wall, high wall.
        ox = [(np.ones(w.size, bool), mu[:, 0], False),
              (mu[:, 0] - xmin < k * sx, 2 * xmin - mu[:, 0], True),
              (xmax - mu[:, 0] < k * sx, 2 * xmax - mu[:, 0], True)]
        oy = [(np.ones(w.size, bool), mu[:, 1], False),
              (mu[:, 1] - ymin < k * sy, 2 * ymin - mu[:, 1], True),
              (ymax - mu[:, 1] < k * sy, 2 * ymax - mu[:, 1], True)]
        ws, mus, ss = [w], [mu], [s]
        for ix, (mx, cx, fx) in enumerate(ox):
            for iy, (my, cy, fy) in enumerate(oy):
                if ix == 0 and iy == 0:
                    continue
                m = mx & my
                if not m.any():
                    continue
                ws.append(w[m])
                mus.append(np.stack([cx[m], cy[m]], -1))
                si = s[m].copy()
                if fx != fy:
                    si[:, 0, 1] *= -1.0
                    si[:, 1, 0] *= -1.0
                ss.append(si)
        return np.concatenate(ws), np.concatenate(mus), np.concatenate(ss)

    def _full(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if "full" not in self._cache:
            self._cache["full"] = self._images(self._w, self._mu, self._s)
        return self._cache["full"]  # type: ignore[return-value]

    def _rect_mass(self, mu: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Mass of N(mu, S) inside the arena (exact marginals; product at corners)."""
        xmin, xmax, ymin, ymax = self.bounds
        sx, sy = np.sqrt(s[..., 0, 0]), np.sqrt(s[..., 1, 1])
        px = ndtr((xmax - mu[..., 0]) / sx) - ndtr((xmin - mu[..., 0]) / sx)
        py = ndtr((ymax - mu[..., 1]) / sy) - ndtr((ymin - mu[..., 1]) / sy)
        return px * py

    def _obstacle_quadrature(self, n: int = 12) -> tuple[np.ndarray, float]:
        if len(self.obstacles) == 0:
            return np.zeros((0, 2)), 0.0
        t = (np.arange(n) + 0.5) / n * 2.0 - 1.0
        u = np.stack(np.meshgrid(t, t, indexing="ij"), -1).reshape(-1, 2)
        pts = (self.obstacles[:, None, :2] + u[None] * self.obstacles[:, None, 2:]).reshape(-1, 2)
        area = np.repeat(4.0 * self.obstacles[:, 2] * self.obstacles[:, 3] / n**2, n * n)
        return pts, area  # type: ignore[return-value]

    def _free_mass(self) -> float:
        """In-arena, out-of-obstacle mass ``Z`` of the image-augmented mixture."""
        if "Z" not in self._cache:
            w, mu, s = self._full()
            z = float(w @ self._rect_mass(mu, s))
            if len(self._obs_pts):
                z -= float(self._mixture_pdf(self._obs_pts) @ self._obs_area)
            self._cache["Z"] = max(z, 1e-300)
        return self._cache["Z"]  # type: ignore[return-value]

    def _mixture_pdf(self, pts: np.ndarray) -> np.ndarray:
        w, mu, s = self._full()
        return gaussian_pdf(pts[:, None, :], mu[None], s[None]) @ w

    # ------------------------------------------------------------------ public views

    @property
    def mixture(self) -> GaussianMixture:
        """Normalised GM (primaries and mirror images) whose pdf inside the arena is the belief.

        Up to a constant: inside the free arena ``pdf(a) = mixture_scale *
        mixture.pdf(a)``. (A Gaussian mixture cannot have unit mass inside a
        box and weights summing to one at once; ``mixture_scale`` is the
        images' extra weight over the in-arena mass, typically 1.2-2.)
        """
        w, mu, s = self._full()
        return GaussianMixture(w, mu, s)

    @property
    def mixture_scale(self) -> float:
        """Factor with ``pdf(a) = mixture_scale * mixture.pdf(a)`` inside the free arena."""
        w, _, _ = self._full()
        return float(w.sum() / self._free_mass())

    def process_cov(self, dt: float) -> np.ndarray:
        """``Q dt = diffusion_m2_s * dt * I`` (2x2, m^2), what :meth:`predict` convolves with."""
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt: must be a non-negative finite number of seconds, got {dt!r}")
        return self.params.diffusion_m2_s * float(dt) * np.eye(2)

    def pdf(self, points: np.ndarray) -> np.ndarray:
        """Belief density (m^-2) at ``points`` (p, 2); zero outside the arena and in obstacles."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points: expected shape (p, 2), got {pts.shape}")
        xmin, xmax, ymin, ymax = self.bounds
        inside = ((pts[:, 0] >= xmin) & (pts[:, 0] <= xmax)
                  & (pts[:, 1] >= ymin) & (pts[:, 1] <= ymax))
        for cx, cy, hx, hy in self.obstacles:
            inside &= ~((np.abs(pts[:, 0] - cx) < hx) & (np.abs(pts[:, 1] - cy) < hy))
        out = np.zeros(len(pts))
        if inside.any():
            out[inside] = self._mixture_pdf(pts[inside]) / self._free_mass()
        return out

    def mean(self) -> np.ndarray:
        """Mean of the primaries (2,), metres: a cheap summary (ignores the images' fold)."""
        return self._w @ self._mu

    def detection_prob(self, robot_pose: np.ndarray) -> float | np.ndarray:
        """P(an untracked OI is detected by a robot at ``robot_pose``), eq. intProbDetect.

        The exact integral over the arena of the detector GM against the
        belief: every mixand-component product is a Gaussian whose in-arena
        mass is taken from its marginals (exact at a wall, a product of the
        two marginals at a corner), images included; obstacles are
        subtracted by quadrature. ``robot_pose`` (3,) gives a float, (k, 3)
        an array (k,).
        """
        pose = self.detector._pose(robot_pose)
        single = pose.ndim == 1
        pose = np.atleast_2d(pose)
        # Chunks of poses bound the (poses x mixands x components) temporaries.
        val = np.concatenate([self._detection_prob(pose[i:i + 128])
                              for i in range(0, len(pose), 128)])
        return float(val[0]) if single else val

    def _detection_prob(self, pose: np.ndarray) -> np.ndarray:
        w, mu, s = self._full()
        centres, covs = self.detector.world_mixands(pose)  # (k, l, 2), (k, l, 2, 2)
        zeta = self.detector.weights
        c = centres[:, :, None, :]
        so = covs[:, :, None, :, :]
        tot = so + s
        gain = s @ _inv2(tot)  # (k, l, n, 2, 2)
        mass = zeta[None, :, None] * np.sqrt(det(so) / det(tot)) * np.exp(
            -0.5 * quad_form(mu - c, tot))
        m = mu + np.einsum("...ij,...j->...i", gain, c - mu)
        p = s - gain @ s
        val = np.einsum("kln,n->k", mass * self._rect_mass(m, p), w)
        if len(self._obs_pts):
            val = val - self.detector.prob(pose, self._obs_pts) @ (
                self._mixture_pdf(self._obs_pts) * self._obs_area)
        return np.clip(val / self._free_mass(), 0.0, 1.0)

    # ------------------------------------------------------------------ dynamics

    def predict(self, dt: float) -> None:
        """Random-walk prediction over ``dt`` seconds: every covariance += :meth:`process_cov`."""
        q = self.process_cov(dt)
        self._set(self._w, self._mu, self._s + q)

    def absorb(self, mean: np.ndarray, cov: np.ndarray, weight: float) -> None:
        """Mix a Gaussian back in: ``p <- (1 - weight) p + weight N(mean, cov)``.

        For a lost track handed back to the untracked belief; ``weight`` in (0, 1].
        """
        m = np.asarray(mean, dtype=float)
        if m.shape != (2,) or not np.all(np.isfinite(m)):
            raise ValueError(f"mean: expected a finite (2,) array, got {mean!r}")
        if not (isinstance(weight, int | float) and 0 < weight <= 1):
            raise ValueError(f"weight: must be in (0, 1], got {weight!r}")
        try:
            g = GaussianMixture(np.ones(1), m[None], np.asarray(cov, dtype=float)[None])
        except ValueError as err:
            raise ValueError(f"cov: {err}") from None
        w, mu, s = self._fold_components(np.array([1.0]), g.means, g.covs)
        w = np.concatenate([(1.0 - weight) * self._w, weight * w])
        keep = w > 0
        mu = np.concatenate([self._mu, mu])[keep]
        s = np.concatenate([self._s, s])[keep]
        self._set(*reduce_runnalls(w[keep], mu, s, self.params.max_components))

    def update_negative(self, robot_poses: np.ndarray) -> float:
        """Condition on "no untracked OI seen" by robots at ``robot_poses`` (k, 3).

        ``p(a) <- p(a) prod_i (1 - P_d(x_i, a)) / evidence``, re-approximated
        to at most ``max_components`` components. Only components that some
        robot's detector reaches are split and updated.

        Returns
        -------
        The evidence ``P(no detection)`` of this scan under the prior belief
        (before any re-inflation).
        """
        pose = np.asarray(robot_poses, dtype=float)
        if pose.ndim == 1 and pose.shape == (3,):
            pose = pose[None]
        if pose.ndim != 2 or pose.shape[1] != 3:
            raise ValueError(f"robot_poses: expected shape (k, 3), got {pose.shape}")
        if not np.all(np.isfinite(pose)):
            raise ValueError("robot_poses: contains NaN or infinite entries")
        if len(pose) == 0:
            return 1.0
        prm = self.params
        centres, covs = self.detector.world_mixands(pose)  # (k, l, 2), (k, l, 2, 2)
        zeta = self.detector.weights
        w, mu, s = self._w, self._mu, self._s

        reach = self._reach(mu, s, centres, covs, zeta)  # (n, k)
        touched = reach.max(axis=1) >= prm.reach_tol
        if not touched.any():
            return 1.0
        keep_w, keep_mu, keep_s = w[~touched], mu[~touched], s[~touched]
        pw, pmu, ps = self._split(w[touched], mu[touched], s[touched], centres, covs, zeta)
        pw, pmu, ps = self._fold_components(pw, pmu, ps)
        pw, pmu, ps = self._update_pieces(pw, pmu, ps, pose, centres, covs, zeta)

        evidence = float(keep_w.sum() + pw.sum())  # previous weights sum to one
        w = np.concatenate([keep_w, pw])
        mu = np.concatenate([keep_mu, pmu])
        s = np.concatenate([keep_s, ps])
        if evidence < prm.mass_floor or not math.isfinite(evidence):
            # The scan ruled out (almost) everything the belief held: re-inflate.
            self.n_reinflations += 1
            u = self._uniform
            extra = prm.mass_floor - (evidence if math.isfinite(evidence) else 0.0)
            if not math.isfinite(evidence):
                w, mu, s = np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2, 2))
            w = np.concatenate([w, extra * u.weights])
            mu = np.concatenate([mu, u.means])
            s = np.concatenate([s, u.covs])
        keep = w > prm.prune_weight * w.sum()
        self.log_evidence += math.log(max(evidence, 1e-300))
        self._set(*reduce_runnalls(w[keep], mu[keep], s[keep], prm.max_components))
        return evidence

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _reach(mu, s, centres, covs, zeta) -> np.ndarray:
        """Expected detection ``int P_d(x_i, a) N(a; mu_j, S_j) da`` (n, k), closed form.

        :func:`jet_mj.gaussians.unnormalised_integral`, written out in 2x2
        components because it runs on every piece of every scan.
        """
        oa, ob, oc = covs[..., 0, 0], covs[..., 0, 1], covs[..., 1, 1]  # (k, l)
        big_a = oa + s[:, 0, 0, None, None]  # (n, k, l)
        big_b = ob + s[:, 0, 1, None, None]
        big_c = oc + s[:, 1, 1, None, None]
        d = big_a * big_c - big_b * big_b
        ex = mu[:, 0, None, None] - centres[..., 0]
        ey = mu[:, 1, None, None] - centres[..., 1]
        q = (big_c * ex * ex - 2.0 * big_b * ex * ey + big_a * ey * ey) / d
        val = zeta * np.sqrt((oa * oc - ob * ob) / d) * np.exp(-0.5 * q)
        return val.sum(axis=-1)

    def _split(self, w, mu, s, centres, covs, zeta):
        """Split reached pieces along their major axis until small against the detector."""
        prm = self.params
        done_w, done_mu, done_s = [], [], []
        n_done = 0
        cap = prm.max_pieces_ratio * prm.max_components
        m = _SPLIT_W.size
        for _ in range(prm.max_split_rounds):
            lam, v = _principal(s)
            need = lam > self._split_var
            if need.any():
                # Split only where the mass at stake (weight x expected detection,
                # the weights summing to one) is worth the pieces...
                e = self._reach(mu[need], s[need], centres, covs, zeta).max(axis=1)
                stake = w[need] * e
                # ...and wherever a piece too coarse for the detector is reached at all.
                coarse = lam[need] > self._coarse_var
                ok = (stake >= prm.split_tol) | (coarse & (e >= prm.reach_tol))
                # Bounded cost: beyond the piece budget split the largest stakes only.
                room = (cap - n_done - w.size) // (m - 1)
                if ok.sum() > room:
                    rank = np.argsort(-np.where(ok, stake, -1.0), kind="stable")
                    ok = np.zeros_like(ok)
                    ok[rank[:max(room, 0)]] = True
                need[need] = ok
            if not need.any():
                break
            n_done += int((~need).sum())
            done_w.append(w[~need])
            done_mu.append(mu[~need])
            done_s.append(s[~need])
            w, mu, s, lam, v = w[need], mu[need], s[need], lam[need], v[need]
            off = np.sqrt(lam)[:, None] * v  # one standard deviation along the major axis
            s_child = s - ((1.0 - _SPLIT_VAR) * lam)[:, None, None] * (
                v[:, :, None] * v[:, None, :])
            w = (w[None, :] * _SPLIT_W[:, None]).ravel()
            mu = (mu[None] + _SPLIT_O[:, None, None] * off[None]).reshape(-1, 2)
            s = np.broadcast_to(s_child[None], (m, *s_child.shape)).reshape(-1, 2, 2)
        done_w.append(w)
        done_mu.append(mu)
        done_s.append(s)
        return np.concatenate(done_w), np.concatenate(done_mu), np.concatenate(done_s)

    def _mirror_mixands(self, centres, covs, margin):
        """Detector mixands reflected across the walls and corners, if within ``margin``.

        Returns (m, l, 2) centres and (m, l, 2, 2) shapes of the mirrored
        robots whose mixand centres lie within ``margin`` metres of the arena.
        """
        xmin, xmax, ymin, ymax = self.bounds
        out_c, out_s = [], []
        for rx in (None, xmin, xmax):
            for ry in (None, ymin, ymax):
                if rx is None and ry is None:
                    continue
                c = centres.copy()
                if rx is not None:
                    c[..., 0] = 2 * rx - c[..., 0]
                if ry is not None:
                    c[..., 1] = 2 * ry - c[..., 1]
                dx = np.maximum(np.maximum(xmin - c[..., 0], c[..., 0] - xmax), 0.0)
                dy = np.maximum(np.maximum(ymin - c[..., 1], c[..., 1] - ymax), 0.0)
                near = np.any(np.hypot(dx, dy) < margin, axis=-1)
                if not near.any():
                    continue
                sc = covs[near].copy()
                if (rx is None) != (ry is None):  # one reflection flips the correlation
                    sc[..., 0, 1] *= -1.0
                    sc[..., 1, 0] *= -1.0
                out_c.append(c[near])
                out_s.append(sc)
        if not out_c:
            return centres[:0], covs[:0]
        return np.concatenate(out_c), np.concatenate(out_s)

    def _update_pieces(self, w, mu, s, pose, centres, covs, zeta):
        """Multiply each piece by prod_i (1 - P_d(x_i, .)) and moment-match.

        A piece (centred inside) sees the real robots; its tail beyond a wall
        must see the robots reflected there. Where a reflected robot reaches
        the piece, the folded likelihood is integrated by quadrature; elsewhere
        the closed form with the real robots is exact.
        """
        reach = self._reach(mu, s, centres, covs, zeta)  # (n, k)
        # A mirrored mixand farther than 4 (detector + largest piece) standard
        # deviations from the arena reaches no piece.
        margin = 4.0 * (math.sqrt(np.linalg.eigvalsh(covs).max())
                        + math.sqrt(float(_principal(s)[0].max())))
        mc, ms = self._mirror_mixands(centres, covs, margin)
        quad = np.zeros(len(w), dtype=bool)
        if len(mc):
            quad = self._reach(mu, s, mc, ms, zeta).max(axis=1) >= _QUAD_TOL
        w = w.copy()
        mu = mu.copy()
        s = s.copy()
        cf = ~quad
        if cf.any():
            w[cf], mu[cf], s[cf] = self._closed_form(w[cf], mu[cf], s[cf], centres, covs, zeta,
                                                     reach[cf])
        if quad.any():
            # Robots that reach none of these pieces leave the likelihood at one.
            near = reach[quad].max(axis=0) >= 1e-9
            w[quad], mu[quad], s[quad] = self._quadrature(w[quad], mu[quad], s[quad],
                                                          centres[near], covs[near], zeta)
        ok = w > 0
        return w[ok], mu[ok], _floor_cov(s[ok])

    @staticmethod
    def _closed_form(w, mu, s, centres, covs, zeta, reach):
        """Exact moments of N(mu, S)(1 - P_d), applied robot after robot.

        ``reach`` (n, k) selects, per robot, the pieces it reaches at all.
        """
        w, mu, s = w.copy(), mu.copy(), s.copy()
        for i in range(centres.shape[0]):
            sel = reach[:, i] > 1e-9
            if not sel.any():
                continue
            w[sel], mu[sel], s[sel] = _one_robot(w[sel], mu[sel], s[sel], centres[i], covs[i],
                                                 zeta)
        return w, mu, s

    def _quadrature(self, w, mu, s, centres, covs, zeta):
        """Moments of N(mu, S) L(fold(u)) by a 5x5 Gauss-Hermite rule (pieces at walls)."""
        xmin, xmax, ymin, ymax = self.bounds
        # 2x2 Cholesky factor in closed form: [[l00, 0], [l10, l11]].
        l00 = np.sqrt(s[:, 0, 0])
        l10 = s[:, 1, 0] / l00
        l11 = np.sqrt(np.maximum(s[:, 1, 1] - l10**2, 0.0))
        u = np.empty((len(w), _GH2_X.shape[0], 2))
        u[..., 0] = mu[:, None, 0] + l00[:, None] * _GH2_X[:, 0]
        u[..., 1] = mu[:, None, 1] + l10[:, None] * _GH2_X[:, 0] + l11[:, None] * _GH2_X[:, 1]
        fx, _ = _fold(u[..., 0], xmin, xmax)
        fy, _ = _fold(u[..., 1], ymin, ymax)
        lik = np.ones(fx.shape)
        if len(centres):
            ic = _inv2(covs)  # (k, l, 2, 2)
            ex = fx[None, :, :, None] - centres[:, None, None, :, 0]  # (k, n, q, l)
            ey = fy[None, :, :, None] - centres[:, None, None, :, 1]
            q = (ic[:, None, None, :, 0, 0] * ex * ex + 2.0 * ic[:, None, None, :, 0, 1] * ex * ey
                 + ic[:, None, None, :, 1, 1] * ey * ey)
            pd = np.minimum(np.exp(-0.5 * q) @ zeta, 1.0)  # (k, n, q)
            lik = np.prod(1.0 - pd, axis=0)
        g = lik * _GH2_W  # (n, q)
        mass = g.sum(axis=1)
        safe = np.where(mass > 1e-14, mass, 1.0)
        m1 = np.einsum("nq,nqi->ni", g, u) / safe[:, None]
        d = u - m1[:, None]
        m2 = np.einsum("nq,nqi,nqj->nij", g, d, d) / safe[:, None, None]
        good = mass > 1e-14
        return (w * np.where(good, mass, 0.0), np.where(good[:, None], m1, mu),
                np.where(good[:, None, None], m2, s))


def _one_robot(w, mu, s, centres, covs, zeta):
    """``N(mu, S) (1 - sum_l zeta_l exp(-1/2 d' S_Ol^-1 d))`` moment-matched, exactly.

    With ``zeta_l exp(...) N(a; mu, S) = m_l N(a; mu_l, P_l)``
    (:func:`jet_mj.gaussians.unnormalised_product`: ``K = S (S + S_O)^-1``,
    ``mu_l = mu + K (c_l - mu)``, ``P_l = S - K S``), the product is
    ``N - sum_l m_l N_l``: mass ``1 - sum m_l``, and first and second moments
    by linearity. It is a non-negative function (``P_d <= 1``), so the
    matched covariance is positive semi-definite; it is floored. Written out
    in 2x2 components (the hot loop of every scan).
    """
    a, b, c = s[:, 0, 0, None], s[:, 0, 1, None], s[:, 1, 1, None]  # (n, 1)
    oa, ob, oc = covs[:, 0, 0], covs[:, 0, 1], covs[:, 1, 1]  # (l,)
    big_a, big_b, big_c = a + oa, b + ob, c + oc  # (n, l): S + S_O
    d = big_a * big_c - big_b * big_b
    mux, muy = mu[:, 0, None], mu[:, 1, None]
    ex = centres[:, 0] - mux
    ey = centres[:, 1] - muy
    q = (big_c * ex * ex - 2.0 * big_b * ex * ey + big_a * ey * ey) / d
    m_l = zeta * np.sqrt((oa * oc - ob * ob) / d) * np.exp(-0.5 * q)
    k00 = (a * big_c - b * big_b) / d
    k01 = (b * big_a - a * big_b) / d
    k10 = (b * big_c - c * big_b) / d
    k11 = (c * big_a - b * big_b) / d
    mx = mux + k00 * ex + k01 * ey
    my = muy + k10 * ex + k11 * ey
    p00 = a - (k00 * a + k01 * b)
    p01 = b - (k00 * b + k01 * c)
    p11 = c - (k10 * b + k11 * c)
    mass = np.maximum(1.0 - m_l.sum(axis=1), 0.0)
    good = mass > 1e-14
    safe = np.where(good, mass, 1.0)
    m1x = (mux[:, 0] - (m_l * mx).sum(1)) / safe
    m1y = (muy[:, 0] - (m_l * my).sum(1)) / safe
    exx = (a[:, 0] + mux[:, 0] ** 2 - (m_l * (p00 + mx * mx)).sum(1)) / safe
    exy = (b[:, 0] + mux[:, 0] * muy[:, 0] - (m_l * (p01 + mx * my)).sum(1)) / safe
    eyy = (c[:, 0] + muy[:, 0] ** 2 - (m_l * (p11 + my * my)).sum(1)) / safe
    new_s = np.empty_like(s)
    new_s[:, 0, 0] = exx - m1x * m1x
    new_s[:, 0, 1] = new_s[:, 1, 0] = exy - m1x * m1y
    new_s[:, 1, 1] = eyy - m1y * m1y
    new_mu = np.stack([m1x, m1y], -1)
    return (w * np.where(good, mass, 0.0), np.where(good[:, None], new_mu, mu),
            np.where(good[:, None, None], _floor_cov(new_s), s))


def _inv2(a: np.ndarray) -> np.ndarray:
    d = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    out = np.empty_like(a)
    out[..., 0, 0] = a[..., 1, 1] / d
    out[..., 1, 1] = a[..., 0, 0] / d
    out[..., 0, 1] = -a[..., 0, 1] / d
    out[..., 1, 0] = -a[..., 1, 0] / d
    return out
