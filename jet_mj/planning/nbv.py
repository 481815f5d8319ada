"""The Next-Best-View (NBV) problem: terminal positions ``x_i^K`` at ``t0 + T``.

The NLP, in the paper's notation (eqs. Apx_Obj_Highlevel, Coarse_Dynamics,
ProbDetect_Constr_Assigned, ExplorationSeparation):

    max_{x^K}  sum_i P(O_i^K = 1)        (every robot, assigned ones explore with their slack)
    s.t.       x_i^K in E_i               reachable disc, jet_mj.planning.reachability
               x_i^K in arena shrunk by a margin (goal_boxes), outside every obstacle grown
                                           by a margin
               P(O_ij^K = 1) >= 1 - alpha  for each assigned pair (Prop. 4.1 / Jensen bound)
               ||x_i^K - x_k^K|| >= M      for unassigned i != k (M_ik < M where the
                                           discs cannot reach M: required_separation)

``P(O_i^K = 1)`` is the exact closed form of eq. intProbDetect against the
untracked GM predicted to ``t0 + T``: for components ``N(mu_j, S_j)`` (plus the
process covariance ``Q(T)``), robot position covariance ``Sigma_i`` and detector
mixands ``(zeta_l, c_l, S_Ol)``,

    P_i = s_u sum_j gamma_j sum_l zeta_l sqrt(|S_Ol| / |S~_jl|) exp(-1/2 e' S~_jl^-1 e),
    S~_jl = R S_Ol R' + S_j + Q + Sigma_i,   e = mu_j - x_i - R c_l,

(``s_u`` the belief's in-arena scale). The chance constraint is the detector's
own convex quadratic (:meth:`DetectionModel.chance_constraint`: exact for
``n_s = 1``, the Jensen inner bound for ``n_s > 1``), reduced to one ellipse
``(x - x0)' A (x - x0) <= rho``.

Look-ahead (beyond the paper; ``planner.nbv_lookahead_m = L``, 0 by default).
The objective above sees only the mass an explorer can reach within one
horizon: once the mass around it has been swept (reshaped by its own
non-detections), ``P_i`` is flat, the solver leaves the goal where it started,
and the explorer idles in a cleared region while the undetected OIs sit in
heavy mass further away (measured on paper-multi: three explorers stayed 6-10 m
from the one remaining heavy region for 15 s). With ``L > 0`` every robot's
objective also gets, for the ``lookahead_terms`` heaviest components by their
bound over its disc, the same closed form with
``S~_jl + L^2 I`` in place of ``S~_jl``: the detection probability of an OI
displaced by a further ``N(0, L^2 I)``. It is a smooth, never-flat guide
towards mass, and small where the exact terms are not: its peak is
``sqrt(|S~| / |S~ + L^2 I|)`` of theirs, 0.04 for the ring sensor, a 0.3 m^2
component and ``L = 4`` m. Assigned robots get the terms too: they explore
with their slack, as in the paper (restricted to explorers, 20 paper-multi
seeds gave a lower horizon detection rate, 0.595 against 0.622, within the
noise). The constraints are unchanged; ``NBVSolution.objective`` stays the
paper's exact sum.

Terminal heading. For a rotation-invariant detector (every ``c_l = 0``,
isotropic ``S_Ol``, the ``paper`` ring) the heading does not enter ``P`` and is
not a variable; the discs are the position-only reachable sets. Otherwise the
heading is a decision variable for exploring robots (the camera should face
the belief mass), and for an assigned robot it is fixed to the bearing from
its current position to the predicted OI, because Prop. 4.1's convexity holds
at a fixed heading; the discs must then be ``any_heading`` ones, in which
every terminal heading is reachable.

Obstacles: each box grown by the margin ``m`` is enclosed in the superellipse
``((x - cx) / ax)^p + ((y - cy) / ay)^p = 1`` through its corners
(``ax = (hx + m) 2^(1/p)``), and goals are kept outside it. Smooth, and exact
in the direction that matters: every feasible goal is at least ``m`` from the
box (conservative by ``(2^(1/p) - 1)(h + m)`` on the faces, 9 % of the grown
half-size for ``p = 8``).

The problem is non-convex (separation, the objective). It is built once per
shape (robots ``n``, padded component count, obstacle count, detector) with
everything else a parameter, and solved from several starts: the previous
solution and greedy placements on the belief's heaviest components projected
into each reachable set. The best feasible point (solutions and the starts
themselves) is kept. A failed solve is a value: the previous goals clipped
into the new sets, or the greedy start.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import casadi as ca
import numpy as np

from jet_mj import interrupts
from jet_mj.gaussians import GaussianMixture, det, inv
from jet_mj.planning.assignment import (
    AssignmentResult,
    PredictedTarget,
    min_quadratic_on_disc,
    pair_heading,
    rotation_invariant,
)
from jet_mj.planning.build_cache import BuildCache, array_key
from jet_mj.planning.reachability import ReachableDisc
from jet_mj.scenario import Obstacle, PlannerConfig
from jet_mj.sensing.detector import DetectionModel, QuadraticConstraint

__all__ = [
    "NBVParams",
    "NBVProblem",
    "NBVSolution",
    "NBVSolver",
    "PairFeasibility",
    "check_feasibility",
    "constraint_residuals",
    "goal_boxes",
    "required_separation",
]

_EXPLORE, _TRACK, _PURSUIT = "explore", "track", "pursuit"


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------------
# Inputs and outputs
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class NBVParams:
    """Parameters of the NBV problem and its solver.

    Attributes
    ----------
    alpha : chance-constraint level, ``P >= 1 - alpha`` (paper: 0.35).
    separation_m : ``M`` of eq. ExplorationSeparation, metres.
    arena_margin_m : goals stay this far inside the walls, metres.
    obstacle_margin_m : goals stay this far from every obstacle box, metres.
    obstacle_power : even exponent ``p`` of the superellipse exclusion.
    n_starts : IPOPT solves per call (the previous solution counts as one).
    n_candidates : heaviest components per robot used to build the starts.
    prune_tol : a (robot, component) term whose bound on its contribution
        over the robot's disc is below this is dropped (probability units).
    min_terms : floor of the padded per-robot component count. The NLP is cached
        per ``(n, padded count, obstacle count)``, the count a power of two; set
        this to the mixture size (e.g. 64) to build exactly one NLP per ``n``.
    feas_tol : constraint violation accepted in a returned point.
    max_iter : IPOPT iteration limit per start.
    lookahead_m : ``L`` of the look-ahead terms (module notes), metres; 0 is the
        paper's objective.
    lookahead_terms : look-ahead terms per robot: the heaviest components by their
        bound over the robot's disc (never pruned).
    """

    alpha: float = 0.35
    separation_m: float = 2.0
    arena_margin_m: float = 0.3
    obstacle_margin_m: float = 0.3
    obstacle_power: int = 8
    n_starts: int = 4
    n_candidates: int = 8
    prune_tol: float = 1e-5
    min_terms: int = 1
    feas_tol: float = 1e-6
    max_iter: int = 200
    lookahead_m: float = 0.0
    lookahead_terms: int = 16

    def __post_init__(self) -> None:
        if not 0 < self.alpha < 1:
            raise ValueError(f"alpha: must be in (0, 1), got {self.alpha!r}")
        for name in ("separation_m", "arena_margin_m", "obstacle_margin_m", "prune_tol",
                     "feas_tol", "lookahead_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a non-negative finite number, got {v!r}")
        if not (isinstance(self.obstacle_power, int) and self.obstacle_power >= 2
                and self.obstacle_power % 2 == 0):
            raise ValueError(f"obstacle_power: must be an even integer >= 2, "
                             f"got {self.obstacle_power!r}")
        for name in ("n_starts", "n_candidates", "max_iter", "min_terms", "lookahead_terms"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name}: must be a positive integer, got {v!r}")

    @classmethod
    def from_config(cls, planner: PlannerConfig, **overrides: object) -> NBVParams:
        """``alpha``, ``separation_m`` and ``lookahead_m`` from a scenario's ``[planner]``."""
        kw: dict[str, object] = {"alpha": float(planner.alpha),
                                 "separation_m": float(planner.separation_m),
                                 "lookahead_m": float(planner.nbv_lookahead_m)}
        kw.update(overrides)
        return cls(**kw)  # type: ignore[arg-type]


@dataclass(frozen=True, kw_only=True)
class NBVProblem:
    """One NBV instance: everything known at ``t0`` about ``t0 + T``.

    Attributes
    ----------
    discs : (n,) reachable sets over the time left to ``t0 + T``.
    robot_covs : (n, 2, 2) (or (n, 3, 3)) robot position covariances ``Sigma_i`` at
        ``t0 + T``, m^2.
    bounds : arena ``(xmin, xmax, ymin, ymax)``, metres (``ArenaConfig.bounds``).
    obstacles : axis-aligned boxes.
    targets : tracked OIs predicted to ``t0 + T``.
    assignment : robots to tracks (``None``: nobody is assigned).
    untracked : GM over an untracked OI's position (at ``t0`` or already
        predicted; ``process_cov`` is added to every component).
    untracked_scale : factor of the belief's pdf over ``untracked.pdf`` in the arena.
    process_cov : (2, 2) ``Q(T)`` added to every component covariance, m^2
        (``None``: zero, the mixture is already predicted).
    previous_goals : (n, 2) the last solution, a start and the fallback.
    """

    discs: tuple[ReachableDisc, ...]
    robot_covs: np.ndarray
    bounds: tuple[float, float, float, float]
    obstacles: tuple[Obstacle, ...] = ()
    targets: tuple[PredictedTarget, ...] = ()
    assignment: AssignmentResult | None = None
    untracked: GaussianMixture | None = None
    untracked_scale: float = 1.0
    process_cov: np.ndarray | None = None
    previous_goals: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.discs)
        if n < 1:
            raise ValueError("discs: need at least one robot")
        covs = np.asarray(self.robot_covs, float)
        if covs.ndim != 3 or covs.shape[0] != n or covs.shape[1] < 2:
            raise ValueError(f"robot_covs: expected ({n}, 2, 2), got {covs.shape}")
        object.__setattr__(self, "robot_covs", _frozen(covs[:, :2, :2]))
        q = np.zeros((2, 2)) if self.process_cov is None else np.asarray(self.process_cov, float)
        if q.shape != (2, 2):
            raise ValueError(f"process_cov: expected (2, 2), got {q.shape}")
        object.__setattr__(self, "process_cov", _frozen(q))
        if self.previous_goals is not None:
            g = np.asarray(self.previous_goals, float)
            if g.shape != (n, 2):
                raise ValueError(f"previous_goals: expected ({n}, 2), got {g.shape}")
            object.__setattr__(self, "previous_goals", _frozen(g))
        if self.assignment is not None:
            if len(self.assignment.track_of_robot) != n:
                raise ValueError("assignment: one entry per robot expected")
            known = {int(t.id) for t in self.targets}
            missing = sorted(t for t in self.assignment.track_of_robot if t >= 0 and t not in known)
            if missing:
                raise ValueError(f"targets: assigned track ids {missing} have no prediction")
        if not (math.isfinite(self.untracked_scale) and self.untracked_scale >= 0):
            raise ValueError(f"untracked_scale: must be >= 0, got {self.untracked_scale!r}")

    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.discs)

    def predicted_mixture(self) -> GaussianMixture | None:
        """The untracked GM at ``t0 + T``: every covariance plus ``process_cov``."""
        if self.untracked is None:
            return None
        u = self.untracked
        return GaussianMixture(u.weights, u.means, u.covs + self.process_cov)


@dataclass(frozen=True, kw_only=True)
class PairFeasibility:
    """The feasibility check of one assigned pair (before the NLP).

    Attributes
    ----------
    track_id, robot : the pair.
    feasible : the chance constraint can be met inside the robot's free reachable set.
    reason : ``ok``, ``rhs<=0`` (no position satisfies it), ``out-of-reach``
        (its ellipse misses the disc inside the arena), ``obstacles``
        (only obstacles block it), or ``no-free-space``.
    rhs : right-hand side of the detector's constraint (Prop. 4.1 / Jensen).
    margin : ``rho - min q`` over the free reachable set, ``>= 0`` iff feasible
        (``rho`` the reduced ellipse's right-hand side), dimensionless.
    best_point : (2,) the point maximising the constraint's detection bound
        there (the pursuit point if infeasible), metres.
    heading_rad : terminal heading used for the pair.
    constraint : the detector's quadratic constraint used (Jensen weights included).
    """

    track_id: int
    robot: int
    feasible: bool
    reason: str
    rhs: float
    margin: float
    best_point: np.ndarray
    heading_rad: float
    constraint: QuadraticConstraint
    ellipse_centre: np.ndarray = field(repr=False)
    ellipse_matrix: np.ndarray = field(repr=False)
    ellipse_rhs: float = field(repr=False)


@dataclass(frozen=True, kw_only=True)
class NBVSolution:
    """Result of :meth:`NBVSolver.solve`.

    Attributes
    ----------
    goals : (n, 2) terminal positions ``x_i^K``, metres.
    headings : (n,) terminal headings, rad (variables only for a heading-dependent
        detector; otherwise the bearing of travel, informative only).
    roles : (n,) ``explore``, ``track`` (chance-constrained) or ``pursuit`` (hybrid).
    pair_prob : track id -> ``P(O_ij^K = 1)`` at the goal (exact closed form).
    pair_slack : track id -> ``P - (1 - alpha)``.
    objective : ``sum_i P(O_i^K = 1)`` for an untracked OI (exact, all components).
    objective_nlp : the same with the pruned terms the NLP maximises (it ranks the
        starts and solutions; within ``pruned_bound`` of ``objective``).
    explore_prob : (n,) each robot's term of the objective.
    infeasible : ids of tracks whose pair failed the feasibility check.
    infeasible_pairs : the same as ``(robot, track id)`` pairs; those robots pursue.
    feasibility : the check of every assigned pair.
    status : IPOPT's return status of the kept solve, or ``seed``,
        ``fallback-previous``, ``fallback-seed``, ``forced-failure``, ``all-fixed``.
    success : a feasible point was found by the NLP (or nothing was free).
    solve_ms : wall time of the call without building, ms.
    build_ms : time spent getting the NLP in this call, ms: building it, or taking it
        from the process-wide cache; 0 when this solver already held it.
    n_starts : IPOPT solves run.
    n_terms : GM terms per robot in the NLP after pruning (padded).
    pruned_bound : upper bound on the objective lost by pruning.
    residual : largest constraint violation of ``goals``.
    start_objectives : ``objective_nlp`` at each start, NaN when the start is infeasible.
    source : which candidate was kept (``ipopt:k``, ``seed:k`` or a fallback).
    """

    goals: np.ndarray
    headings: np.ndarray
    roles: tuple[str, ...]
    pair_prob: Mapping[int, float]
    pair_slack: Mapping[int, float]
    objective: float
    objective_nlp: float
    explore_prob: np.ndarray
    infeasible: tuple[int, ...]
    infeasible_pairs: tuple[tuple[int, int], ...]
    feasibility: tuple[PairFeasibility, ...]
    status: str
    success: bool
    solve_ms: float
    build_ms: float
    n_starts: int
    n_terms: int
    pruned_bound: float
    residual: float
    start_objectives: tuple[float, ...]
    source: str


# ---------------------------------------------------------------------------
# Geometry helpers (numpy)
# ---------------------------------------------------------------------------


def _shrunk_box(bounds: Sequence[float], margin: float) -> tuple[float, float, float, float]:
    xmin, xmax, ymin, ymax = (float(b) for b in bounds)
    return (xmin + margin, xmax - margin, ymin + margin, ymax - margin)


def _in_box(x: np.ndarray, box: Sequence[float], tol: float = 1e-12) -> bool:
    return (box[0] - tol <= x[0] <= box[1] + tol) and (box[2] - tol <= x[1] <= box[3] + tol)


def _min_quad_disc_box(a: np.ndarray | None, x0: np.ndarray, centre: np.ndarray, radius: float,
                       box: Sequence[float]) -> np.ndarray | None:
    """``argmin (x - x0)' A (x - x0)`` over disc ``∩`` box (convex); ``None`` if empty.

    ``a = None`` means ``A = I`` (the Euclidean projection).

    If the disc minimiser is outside the box, some box edge is active at the
    optimum (otherwise it would be the disc minimiser, by convexity and
    uniqueness), so the optimum is the best of four 1-D convex problems on the
    edge segments inside the disc.
    """
    if a is None:  # Euclidean projection: the disc part in closed form
        d = x0 - centre
        r = math.hypot(*d)
        xd = centre + d * (radius / r if r > radius else 1.0)
        a = np.eye(2)
    else:
        xd = min_quadratic_on_disc(a, x0, centre, radius)
    if _in_box(xd, box):
        return xd
    best, best_v = None, math.inf
    for k in (0, 1):  # k: the coordinate fixed on the edge
        o = 1 - k
        lo_o, hi_o = (box[2], box[3]) if k == 0 else (box[0], box[1])
        for v in ((box[0], box[1]) if k == 0 else (box[2], box[3])):
            h2 = radius * radius - (v - centre[k]) ** 2
            if h2 < 0:
                continue
            h = math.sqrt(h2)
            lo, hi = max(lo_o, centre[o] - h), min(hi_o, centre[o] + h)
            if lo > hi:
                continue
            y = x0[o] - a[k, o] * (v - x0[k]) / a[o, o]
            x = np.empty(2)
            x[k], x[o] = v, min(max(y, lo), hi)
            d = x - x0
            val = float(d @ a @ d)
            if val < best_v:
                best, best_v = x, val
    return best


def _superellipse(obstacles: Sequence[Obstacle], margin: float, power: int) -> np.ndarray:
    """(n_o, 4) ``cx, cy, 1/ax, 1/ay`` of the exclusion superellipses."""
    out = np.zeros((len(obstacles), 4))
    grow = 2.0 ** (1.0 / power)  # the superellipse passes through the grown box's corners
    for k, ob in enumerate(obstacles):
        out[k] = (ob.center_m[0], ob.center_m[1], 1.0 / ((ob.half_size_m[0] + margin) * grow),
                  1.0 / ((ob.half_size_m[1] + margin) * grow))
    return out


def _superellipse_norm(xy: np.ndarray, obs: np.ndarray, power: int) -> np.ndarray:
    """``(u^p + v^p)^(1/p)`` of points (..., 2) for each obstacle -> (..., n_o)."""
    xy = np.asarray(xy, float)
    u = (xy[..., None, 0] - obs[:, 0]) * obs[:, 2]
    v = (xy[..., None, 1] - obs[:, 1]) * obs[:, 3]
    return (u**power + v**power + 1e-12) ** (1.0 / power)


def _push_out(xy: np.ndarray, obs: np.ndarray, power: int) -> np.ndarray:
    """Move a point radially out of every exclusion it is in (the norm is 1-homogeneous)."""
    x = np.array(xy, float)
    for _ in range(3):  # overlapping exclusions: a few sweeps
        moved = False
        for k in range(len(obs)):
            d = x - obs[k, :2]
            if np.allclose(d, 0.0):
                d = np.array([1.0, 0.0])  # at the centre: any direction will do
            u, v = d * obs[k, 2:4]
            nrm = (u**power + v**power) ** (1.0 / power)  # exact, no smoothing epsilon
            if _superellipse_norm(x, obs[k:k + 1], power)[0] < 1.0:
                x = obs[k, :2] + d / nrm * (1.0 + 1e-9)
                moved = True
        if not moved:
            break
    return x


def _ellipse_of(qc: QuadraticConstraint, target_mean: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """``sum_l pi_l (x + o_l - a)' W_l (x + o_l - a) <= rhs`` as ``(x - x0)' A (x - x0) <= rho``."""
    a = np.einsum("l,lij->ij", qc.pi, qc.inv_covs)
    t = np.asarray(target_mean, float) - qc.offsets_world  # (l, 2)
    b = np.einsum("l,lij,lj->i", qc.pi, qc.inv_covs, t)
    k = float(np.einsum("l,li,lij,lj->", qc.pi, t, qc.inv_covs, t))
    x0 = np.linalg.solve(a, b)
    rho = qc.rhs - (k - float(x0 @ a @ x0))
    return x0, 0.5 * (a + a.T), float(rho)


def _responsibilities(detector: DetectionModel, qc: QuadraticConstraint, x: np.ndarray,
                      target_mean: np.ndarray) -> np.ndarray:
    """Mixand responsibilities at ``x``: the Jensen weights that make the bound tight there."""
    e = x + qc.offsets_world - target_mean
    q = np.einsum("li,lij,lj->l", e, qc.inv_covs, e)
    mass = detector.weights * np.sqrt(det(detector.covs) * det(qc.inv_covs))
    r = mass * np.exp(-0.5 * (q - q.min()))
    return r / r.sum()


# ---------------------------------------------------------------------------
# Feasibility first
# ---------------------------------------------------------------------------


def _targets_by_id(problem: NBVProblem) -> dict[int, PredictedTarget]:
    return {int(t.id): t for t in problem.targets}


def _sample_free(disc: ReachableDisc, box: Sequence[float], obs: np.ndarray, power: int
                 ) -> np.ndarray:
    """Points of the disc inside the box and outside every exclusion (polar grid)."""
    rr = disc.radius_m * np.sqrt(np.linspace(0.0, 1.0, 25))
    ang = np.linspace(0.0, 2 * math.pi, 73)[:-1]
    pts = disc.center_m + np.stack([np.outer(rr, np.cos(ang)).ravel(),
                                    np.outer(rr, np.sin(ang)).ravel()], -1)
    ok = ((pts[:, 0] >= box[0]) & (pts[:, 0] <= box[1]) & (pts[:, 1] >= box[2])
          & (pts[:, 1] <= box[3]))
    if len(obs):
        ok &= np.all(_superellipse_norm(pts, obs, power) >= 1.0, axis=-1)
    return pts[ok]


def check_feasibility(problem: NBVProblem, detector: DetectionModel,
                      params: NBVParams) -> tuple[PairFeasibility, ...]:
    """Check every assigned pair's chance constraint before solving (Sec. VI).

    For each pair: (1) the right-hand side of the detector's constraint must
    be positive (Prop. 4.1: otherwise no position satisfies it); (2) the
    constraint ellipse must meet the robot's reachable disc inside the shrunk
    arena, decided exactly by minimising the convex quadratic over disc
    ``∩`` box (:func:`_min_quad_disc_box`); (3) if that minimiser lies in an
    obstacle's exclusion, a polar grid of the free disc is searched. For
    ``n_s > 1`` the Jensen weights are refined to the responsibilities at the
    best point (each choice is a valid inner bound) up to three times.
    """
    if problem.assignment is None:
        return ()
    targets = _targets_by_id(problem)
    box = _shrunk_box(problem.bounds, params.arena_margin_m)
    obs = _superellipse(problem.obstacles, params.obstacle_margin_m, params.obstacle_power)
    out = []
    for i, tid in enumerate(problem.assignment.track_of_robot):
        if tid < 0:
            continue
        tgt = targets[int(tid)]
        disc = problem.discs[i]
        theta = pair_heading(disc.pose, tgt.mean_m, detector)
        pi = None
        for _ in range(3 if detector.n_mixands > 1 else 1):
            qc = detector.chance_constraint(problem.robot_covs[i], tgt.cov_m2, params.alpha,
                                            heading_rad=theta, pi=pi)
            x0, a, rho = _ellipse_of(qc, tgt.mean_m)
            x = _min_quad_disc_box(a, x0, disc.center_m, disc.radius_m, box)
            if x is None:
                reason, x, margin = "no-free-space", disc.center_m.copy(), -math.inf
                break
            convex_margin = rho - float((x - x0) @ a @ (x - x0))
            if len(obs) and np.any(_superellipse_norm(x, obs, params.obstacle_power) < 1.0):
                pts = _sample_free(disc, box, obs, params.obstacle_power)
                if len(pts) == 0:
                    reason, margin = "no-free-space", -math.inf
                    break
                d = pts - x0
                x = pts[int(np.argmin(np.einsum("pi,ij,pj->p", d, a, d)))]
            margin = rho - float((x - x0) @ a @ (x - x0))
            if rho <= 0:
                reason = "rhs<=0"  # the (bound's) ellipse is empty: nowhere feasible
            elif margin >= 0:
                reason = "ok"
                break
            else:
                reason = "obstacles" if convex_margin >= 0 else "out-of-reach"
            pi = _responsibilities(detector, qc, x, tgt.mean_m)  # tighten Jensen at x
        out.append(PairFeasibility(track_id=int(tid), robot=i, feasible=reason == "ok",
                                   reason=reason, rhs=float(qc.rhs), margin=float(margin),
                                   best_point=_frozen(x), heading_rad=float(theta),
                                   constraint=qc, ellipse_centre=_frozen(x0),
                                   ellipse_matrix=_frozen(a), ellipse_rhs=float(rho)))
    return tuple(out)


# ---------------------------------------------------------------------------
# Residuals (independent numpy evaluation of every constraint)
# ---------------------------------------------------------------------------


def required_separation(discs: Sequence[ReachableDisc], separation_m: float) -> np.ndarray:
    """(n, n) separation each pair of exploring robots must keep at ``t0 + T``, metres.

    ``M`` (eq. ExplorationSeparation) wherever the two reachable discs allow it,
    ``||c_i - c_k|| + r_i + r_k >= M``. Where they do not, the paper's hard
    constraint has no solution, and the pair must only not close in:
    ``||c_i - c_k||``, the distance of the disc centres. Beyond the paper: with
    ``T = dt`` (``greedy-nbv``, discs of 0.085 m) two explorers starting 1 m
    apart made every NBV solve infeasible (measured: 236 of 236 IPOPT runs in
    6 s hit the iteration limit or reported infeasibility, and the planner ran
    on fallbacks). With JET's ``T = 2 s`` the discs' radii are up to 1.7 m and
    ``M`` is reachable; only a re-solve late in a horizon can need the relaxation.
    """
    c = np.array([d.center_m for d in discs], dtype=float).reshape(-1, 2)
    r = np.array([d.radius_m for d in discs], dtype=float)
    dist = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)
    reachable = dist + r[:, None] + r[None, :] >= separation_m
    return np.where(reachable, separation_m, dist)


def goal_boxes(discs: Sequence[ReachableDisc], box: Sequence[float]) -> np.ndarray:
    """(n, 4) ``(xmin, xmax, ymin, ymax)`` each robot's goal must lie in, metres.

    The arena shrunk by its margin (``box``), except for a robot whose reachable
    disc misses that box altogether (a robot nearer the wall than the margin,
    with a short horizon): its box grows to take in its disc centre, so it need
    not move further out but is not asked the impossible. Beyond the paper, for
    the same reason as :func:`required_separation`: with ``T = dt`` a robot
    0.17 m from the wall made every NBV solve infeasible (measured on
    ``greedy-nbv``, 426 of 600 steps of one 60 s run).
    """
    lo = np.array([box[0], box[2]], dtype=float)
    hi = np.array([box[1], box[3]], dtype=float)
    out = np.tile([box[0], box[1], box[2], box[3]], (len(discs), 1)).astype(float)
    for i, d in enumerate(discs):
        c = np.asarray(d.center_m, dtype=float)
        if float(np.linalg.norm(np.clip(c, lo, hi) - c)) > d.radius_m:
            out[i] = (min(box[0], c[0]), max(box[1], c[0]), min(box[2], c[1]),
                      max(box[3], c[1]))
    return out


def constraint_residuals(problem: NBVProblem, goals: np.ndarray, params: NBVParams,
                         feasibility: Sequence[PairFeasibility], roles: Sequence[str]
                         ) -> dict[str, float]:
    """Largest violation of each constraint family at ``goals`` (0 when satisfied).

    Keys: ``reach`` (m), ``arena`` (m), ``obstacle`` (superellipse norm
    deficit), ``obstacle_margin`` (m short of the margin to the box),
    ``separation`` (m, exploring robots), ``chance`` (reduced-ellipse units,
    ``q / rho - 1``, feasible tracking pairs).
    """
    g = np.asarray(goals, float)
    box = _shrunk_box(problem.bounds, params.arena_margin_m)
    res = {"reach": 0.0, "arena": 0.0, "obstacle": 0.0, "obstacle_margin": 0.0,
           "separation": 0.0, "chance": 0.0}
    for i, d in enumerate(problem.discs):
        res["reach"] = max(res["reach"], float(d.signed_distance(g[i])))
    # Pursuit goals are fixed by the pursuit rule, not chosen: no arena row.
    chosen = np.array([r != _PURSUIT for r in roles], dtype=bool)
    if chosen.any():
        b, gc = goal_boxes(problem.discs, box)[chosen], g[chosen]
        res["arena"] = float(max(0.0, np.max(b[:, 0] - gc[:, 0]), np.max(gc[:, 0] - b[:, 1]),
                                 np.max(b[:, 2] - gc[:, 1]), np.max(gc[:, 1] - b[:, 3])))
    if problem.obstacles:
        obs = _superellipse(problem.obstacles, params.obstacle_margin_m, params.obstacle_power)
        res["obstacle"] = float(max(0.0, np.max(1.0 - _superellipse_norm(g, obs,
                                                                         params.obstacle_power))))
        for ob in problem.obstacles:
            gap = np.maximum(np.abs(g - np.asarray(ob.center_m)) - np.asarray(ob.half_size_m),
                             0.0)
            res["obstacle_margin"] = max(res["obstacle_margin"], float(np.max(
                params.obstacle_margin_m - np.hypot(gap[:, 0], gap[:, 1]))))
    ex = [i for i, r in enumerate(roles) if r == _EXPLORE]
    need = required_separation(problem.discs, params.separation_m)
    for a_ in range(len(ex)):
        for b_ in range(a_ + 1, len(ex)):
            i, j = ex[a_], ex[b_]
            dist = float(np.linalg.norm(g[i] - g[j]))
            res["separation"] = max(res["separation"], float(need[i, j]) - dist)
    for f in feasibility:
        if f.feasible and roles[f.robot] == _TRACK:
            d = g[f.robot] - f.ellipse_centre
            res["chance"] = max(res["chance"],
                                float(d @ f.ellipse_matrix @ d) / f.ellipse_rhs - 1.0)
    return {k: max(v, 0.0) for k, v in res.items()}


# ---------------------------------------------------------------------------
# The NLP (built once per shape)
# ---------------------------------------------------------------------------


def _bucket(k: int) -> int:
    """Smallest power of two >= k (at least 1): a few NLP shapes cover every mixture size."""
    return 1 if k <= 1 else 1 << (int(k) - 1).bit_length()


class _NLP:
    """The CasADi/IPOPT NBV problem for one shape.

    Variables: ``xy`` (2n) then, for a heading-dependent detector, ``theta`` (n).
    Parameters: per robot ``6 K`` term numbers, disc ``(cx, cy, 1/s^2)``,
    ellipse ``(x0, y0, A11, A12, A22)`` (normalised by ``rho``); per obstacle
    ``(cx, cy, 1/ax, 1/ay)``; ``1/M^2`` and ``1/J_scale``.
    """

    def __init__(self, n: int, k: int, n_obs: int, detector: DetectionModel,
                 invariant: bool, power: int, max_iter: int) -> None:
        self.n, self.k, self.n_obs, self.invariant = n, k, n_obs, invariant
        ns = detector.n_mixands
        self.n_slots = k * ns if invariant else k
        nt = self.n_slots
        # -- one robot's exploration probability, the same SX for the NLP and the starts
        xs, ts, qs = ca.SX.sym("x", 2), ca.SX.sym("t"), ca.SX.sym("q", 6 * nt)
        w, mx, my = qs[0:nt], qs[nt:2 * nt], qs[2 * nt:3 * nt]
        ca_, cb, cc = qs[3 * nt:4 * nt], qs[4 * nt:5 * nt], qs[5 * nt:6 * nt]
        if invariant:
            dx, dy = mx - xs[0], my - xs[1]
            prob = ca.sum1(w * ca.exp(-0.5 * (ca_ * dx * dx + 2 * cb * dx * dy + cc * dy * dy)))
        else:
            cs, sn = ca.cos(ts), ca.sin(ts)
            prob = 0
            for l in range(ns):
                (p, r), (_, q) = detector.covs[l]
                cx, cy = detector.offsets[l]
                ox, oy = cs * cx - sn * cy, sn * cx + cs * cy
                sa = cs * cs * p - 2 * cs * sn * r + sn * sn * q + ca_
                sb = cs * sn * (p - q) + (cs * cs - sn * sn) * r + cb
                sc = sn * sn * p + 2 * cs * sn * r + cs * cs * q + cc
                dt = sa * sc - sb * sb
                ex, ey = mx - xs[0] - ox, my - xs[1] - oy
                qf = (sc * ex * ex - 2 * sb * ex * ey + sa * ey * ey) / dt
                k_l = float(detector.weights[l] * math.sqrt(p * q - r * r))
                prob = prob + k_l * ca.sum1(w * ca.exp(-0.5 * qf) / ca.sqrt(dt))
        self.pfun = ca.Function("p_explore", [xs, ts, qs], [prob])

        # -- the NLP
        xy = ca.SX.sym("xy", 2, n)
        th = ca.SX.sym("th", 1, n) if not invariant else ca.SX.zeros(1, n)
        pterm = ca.SX.sym("pterm", 6 * nt, n)
        pdisc = ca.SX.sym("pdisc", 3, n)
        pch = ca.SX.sym("pch", 5, n)
        pobs = ca.SX.sym("pobs", 4, n_obs)
        pglob = ca.SX.sym("pglob", 2)
        total = 0
        for i in range(n):
            total = total + self.pfun(xy[:, i], th[0, i], pterm[:, i])
        f = -total * pglob[1]
        g = []
        for i in range(n):  # reachable disc, normalised by s^2
            d = xy[:, i] - pdisc[0:2, i]
            g.append(ca.sumsqr(d) * pdisc[2, i] - 1)
        for i in range(n):  # chance constraint ellipse, normalised by rho
            dx_, dy_ = xy[0, i] - pch[0, i], xy[1, i] - pch[1, i]
            g.append(pch[2, i] * dx_ * dx_ + 2 * pch[3, i] * dx_ * dy_ + pch[4, i] * dy_ * dy_
                     - 1)
        for i in range(n):  # obstacle exclusions
            for o in range(n_obs):
                u = (xy[0, i] - pobs[0, o]) * pobs[2, o]
                v = (xy[1, i] - pobs[1, o]) * pobs[3, o]
                g.append(1 - (u**power + v**power + 1e-12) ** (1.0 / power))
        self.pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        for i, j in self.pairs:  # separation, normalised by M^2
            g.append(1 - ca.sumsqr(xy[:, i] - xy[:, j]) * pglob[0])
        x = ca.vec(xy) if invariant else ca.vertcat(ca.vec(xy), ca.vec(th))
        p_all = ca.vertcat(ca.vec(pterm), ca.vec(pdisc), ca.vec(pch), ca.vec(pobs), pglob)
        self.nx = int(x.numel())
        self.ng = len(g)
        # No lam_p (the multipliers of the parameters): nothing reads them.
        opts = {"print_time": False, "error_on_fail": False, "calc_lam_p": False,
                "no_nlp_grad": True,
                "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-8,
                          "constr_viol_tol": 1e-9, "acceptable_tol": 1e-6,
                          "acceptable_constr_viol_tol": 1e-9, "mu_strategy": "adaptive"}}
        self.solver = ca.nlpsol("nbv", "ipopt", {"x": x, "p": p_all, "f": f,
                                                 "g": ca.vertcat(*g)}, opts)


# ---------------------------------------------------------------------------
# The solver
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class _Terms:
    """Per-robot GM terms after pruning, padded to ``slots``: (n, 6 slots) and bounds."""

    params: np.ndarray
    n_slots: int
    n_comp: int
    scale: float
    pruned_bound: float
    top_points: list  # per robot: (m, 2) component means, heaviest first


#: Built NBV NLPs by shape and detector, shared by every solver of the process
#: (:mod:`jet_mj.planning.build_cache`; paper-multi's three shapes hold 29 MB).
BUILT_NBV_NLPS: BuildCache[_NLP] = BuildCache(size=12)


class NBVSolver:
    """Solves NBV problems for one detector; NLPs are cached by shape.

    Parameters
    ----------
    detector : the detection model shared with the camera and the beliefs.
    params : problem and solver parameters.
    """

    def __init__(self, detector: DetectionModel, params: NBVParams | None = None) -> None:
        self.detector = detector
        self.params = params or NBVParams()
        self.invariant = rotation_invariant(detector)
        self._cache: dict[tuple[int, int, int], _NLP] = {}
        self._slot_cap: int | None = None  # set by prebuild: look-ahead terms stay within it
        # Peak of the detector pattern in the robot frame (for the starts only).
        self._peak = (detector.weights @ detector.offsets) / detector.weights.sum()

    # -- building ---------------------------------------------------------------

    def _nlp(self, n: int, k: int, n_obs: int) -> tuple[_NLP, float]:
        key = (n, k, n_obs)
        if key in self._cache:
            return self._cache[key], 0.0
        t = time.perf_counter()
        det_ = self.detector
        shared = (key, array_key(det_.weights, det_.offsets, det_.covs), self.invariant,
                  self.params.obstacle_power, self.params.max_iter)
        nlp = BUILT_NBV_NLPS.get(shared, lambda: _NLP(
            n, k, n_obs, det_, self.invariant, self.params.obstacle_power,
            self.params.max_iter))
        self._cache[key] = nlp
        return nlp, 1e3 * (time.perf_counter() - t)

    def prebuild(self, n: int, n_obs: int, max_components: int) -> float:
        """Build now every NLP that ``n`` robots and a mixture of ``max_components`` can need.

        Built lazily, a shape is built the first time a robot's pruned term
        count crosses its power of two, which can be minutes into an episode:
        in paper-multi (seed 0) the 256-slot NLP, 16.4 MB of live heap (about
        64 KB per slot for 5 robots), was first needed at t = 152 s, the step
        in the memory of a long run. The cache is bounded (one NLP per power
        of two up to ``max_components``); building it up front puts that memory
        before the first planning step. Returns the build time, ms.
        """
        k = _bucket(self.params.min_terms)
        top = _bucket(max(int(max_components), self.params.min_terms))
        ms = 0.0
        while k <= top:
            ms += self._nlp(n, k, n_obs)[1]
            k *= 2
        # Look-ahead terms only fill what the prebuilt shapes leave (they would
        # otherwise double the largest shape for a few terms).
        self._slot_cap = top * (self.detector.n_mixands if self.invariant else 1)
        return ms

    # -- data -------------------------------------------------------------------

    def _terms(self, problem: NBVProblem) -> _Terms:
        det_ = self.detector
        n = problem.n
        gm = problem.predicted_mixture()
        if gm is None or problem.untracked_scale == 0:
            return _Terms(params=np.zeros((n, 6)), n_slots=1, n_comp=1, scale=1.0,
                          pruned_bound=0.0, top_points=[np.zeros((0, 2))] * n)
        gam = gm.weights * problem.untracked_scale
        mu, s = gm.means, gm.covs
        ns = det_.n_mixands
        kept, bounds_kept, pruned = [], [], 0.0
        for i in range(n):
            disc = problem.discs[i]
            c_i = s + problem.robot_covs[i]  # (j, 2, 2)
            gap = np.maximum(np.linalg.norm(mu - disc.center_m, axis=1) - disc.radius_m, 0.0)
            cols, bound, comp = self._kernel_terms(gam, mu, c_i, gap)
            keep = bound >= self.params.prune_tol
            pruned += float(bound[~keep].sum())
            order = np.argsort(-bound[keep], kind="stable")
            cols, bound, comp = cols[keep][order], bound[keep][order], comp[keep][order]
            n_la = self.params.lookahead_terms
            if self._slot_cap is not None:
                n_la = min(n_la, self._slot_cap - len(cols))
            if self.params.lookahead_m > 0 and n_la > 0:
                la_cols, la_bound, la_comp = self._kernel_terms(
                    gam, mu, c_i + self.params.lookahead_m ** 2 * np.eye(2), gap)
                top = np.argsort(-la_bound, kind="stable")[:n_la]
                la_cols, la_bound, la_comp = la_cols[top], la_bound[top], la_comp[top]
                cols = np.concatenate([cols, la_cols])
                bound = np.concatenate([bound, la_bound])
                comp = np.concatenate([comp, la_comp])
            kept.append(cols)
            bounds_kept.append((bound, comp))
        n_terms = max(1, max(len(k_) for k_ in kept))
        n_comp = _bucket(max(-(-n_terms // ns) if self.invariant else n_terms,
                             self.params.min_terms))
        slots = n_comp * ns if self.invariant else n_comp
        par = np.zeros((n, 6, slots))
        if not self.invariant:
            par[:, 3, :] = 1.0  # padding: unit covariance keeps the determinant positive
            par[:, 5, :] = 1.0
        tops, best = [], []
        for i, cols in enumerate(kept):
            par[i, :, :len(cols)] = cols.T
            b, comp = bounds_kept[i]
            # Heaviest components by their bound, distinct components first.
            order = np.argsort(-b, kind="stable")
            b, comp = b[order], comp[order]
            _, first = np.unique(comp, return_index=True)
            idx = comp[np.sort(first)][: self.params.n_candidates]
            tops.append(mu[idx])
            best.append(float(b[0]) if len(b) else 0.0)
        scale = max(float(np.sum(best)), 1e-12)
        return _Terms(params=par.reshape(n, -1), n_slots=slots, n_comp=n_comp, scale=scale,
                      pruned_bound=pruned, top_points=tops)

    def _kernel_terms(self, gam: np.ndarray, mu: np.ndarray, c: np.ndarray, gap: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One robot's objective terms against components ``(gam_j, mu_j)`` with covariance ``c_j``.

        ``c`` is ``S_j + Q + Sigma_i`` for the exact terms (plus ``L^2 I`` for the
        look-ahead ones), ``gap`` each component's distance beyond the robot's disc.
        Returns the NLP's columns, each term's bound over the disc (for pruning and
        ranking) and the component index of each term.
        """
        det_ = self.detector
        if self.invariant:
            tot = det_.covs[None] + c[:, None]  # (j, l, 2, 2)
            w = gam[:, None] * det_.weights * np.sqrt(det(det_.covs) / det(tot))
            winv = inv(tot)
            lam = np.linalg.eigvalsh(tot)[..., -1]
            bound = (w * np.exp(-0.5 * gap[:, None] ** 2 / lam)).reshape(-1)
            cols = np.stack([w, np.broadcast_to(mu[:, None, 0], w.shape),
                             np.broadcast_to(mu[:, None, 1], w.shape), winv[..., 0, 0],
                             winv[..., 0, 1], winv[..., 1, 1]], -1).reshape(-1, 6)
            return cols, bound, np.repeat(np.arange(len(gam)), det_.n_mixands)
        lam = np.linalg.eigvalsh(det_.covs)[:, -1][None] + np.linalg.eigvalsh(c)[:, -1:]
        reach = np.maximum(gap[:, None] - np.linalg.norm(det_.offsets, axis=1), 0.0)
        bound = gam * np.sum(det_.weights * np.exp(-0.5 * reach**2 / lam), axis=1)
        cols = np.stack([gam, mu[:, 0], mu[:, 1], c[:, 0, 0], c[:, 0, 1], c[:, 1, 1]], -1)
        return cols, bound, np.arange(len(gam))

    # -- the call ---------------------------------------------------------------

    def solve(self, problem: NBVProblem, *, force_failure: bool = False) -> NBVSolution:
        """Check feasibility, then solve the NBV NLP from several starts.

        Infeasible pairs (Sec. VI) switch their robot to pursuit: it is fixed
        at its pursuit point (the reachable free point best placed to detect
        its OI; for the ring sensor the closest one to the predicted OI), and
        reported. Never raises for a solver failure; ``force_failure`` skips
        the solves and returns the fallback (tests, fault injection).
        """
        t_start = time.perf_counter()
        prm, det_ = self.params, self.detector
        n = problem.n
        if not self.invariant and not all(d.any_heading for d in problem.discs):
            raise ValueError("discs: a heading-dependent detector needs any_heading discs "
                             "(reachable_disc(..., any_heading=True))")
        feas = check_feasibility(problem, det_, prm)
        box = _shrunk_box(problem.bounds, prm.arena_margin_m)
        obs = _superellipse(problem.obstacles, prm.obstacle_margin_m, prm.obstacle_power)
        roles = [_EXPLORE] * n
        fixed = np.zeros(n, bool)
        fix_at = np.array([d.center_m for d in problem.discs])
        heading = np.array([d.pose[2] for d in problem.discs], float)
        head_fixed = np.zeros(n, bool)
        pch = np.zeros((n, 5))
        by_robot = {f.robot: f for f in feas}
        for i, f in by_robot.items():
            heading[i], head_fixed[i] = f.heading_rad, True
            if f.feasible:
                roles[i] = _TRACK
                a = f.ellipse_matrix / f.ellipse_rhs
                pch[i] = (*f.ellipse_centre, a[0, 0], a[0, 1], a[1, 1])
            else:
                roles[i] = _PURSUIT
                fixed[i], fix_at[i] = True, f.best_point
        for i, d in enumerate(problem.discs):
            if d.radius_m < 1e-9 and not fixed[i]:
                fixed[i] = True  # nothing to choose: the robot can only wait
                fix_at[i] = d.center_m
        infeasible = tuple(f.track_id for f in feas if not f.feasible)

        terms = self._terms(problem)
        nlp, build_ms = self._nlp(n, terms.n_comp, len(problem.obstacles))

        # Parameters and bounds.
        pdisc = np.array([[d.center_m[0], d.center_m[1],
                           1.0 / max(d.radius_m, 1e-9) ** 2 if not fixed[i] else 0.0]
                          for i, d in enumerate(problem.discs)])
        pglob = np.array([1.0 / max(prm.separation_m, 1e-9) ** 2, 1.0 / terms.scale])
        pvec = np.concatenate([terms.params.ravel(), pdisc.ravel(), pch.ravel(),
                               obs.ravel(), pglob])
        boxes = goal_boxes(problem.discs, box)
        lbx = boxes[:, [0, 2]].ravel()
        ubx = boxes[:, [1, 3]].ravel()
        for i in np.flatnonzero(fixed):
            lbx[2 * i:2 * i + 2] = ubx[2 * i:2 * i + 2] = fix_at[i]
        if not self.invariant:
            lbx = np.concatenate([lbx, np.where(head_fixed, heading, -np.inf)])
            ubx = np.concatenate([ubx, np.where(head_fixed, heading, np.inf)])
        # Active constraints get a hair of margin (normalised units), so that IPOPT's
        # constraint tolerance never shows as a violation; constraints that cannot bind
        # (far pairs, far obstacles, fixed robots) are switched off through their bounds.
        act = -1e-8
        centres = np.array([d.center_m for d in problem.discs])
        radii = np.array([d.radius_m for d in problem.discs])
        ubg = np.full(nlp.ng, np.inf)
        ubg[:n] = np.where(fixed, np.inf, act)
        ubg[n:2 * n] = np.where(np.array(roles) == _TRACK, act, np.inf)
        no = len(problem.obstacles)
        for o in range(no):
            half = 1.0 / obs[o, 2:4]
            gap = np.maximum(np.abs(centres - obs[o, :2]) - half, 0.0)
            near = (np.hypot(gap[:, 0], gap[:, 1]) < radii) & ~fixed
            ubg[2 * n + o:2 * n + n * no:no] = np.where(near, act, np.inf)
        # g = 1 - d^2 / M^2 <= 1 - (M_ik / M)^2: a pair that cannot reach M keeps M_ik.
        need = required_separation(problem.discs, prm.separation_m)
        for k, (i, j) in enumerate(nlp.pairs):
            if (roles[i] == _EXPLORE and roles[j] == _EXPLORE and not (fixed[i] and fixed[j])
                    and np.linalg.norm(centres[i] - centres[j]) < radii[i] + radii[j]
                    + prm.separation_m):
                relax = 0.0 if need[i, j] >= prm.separation_m else (
                    1.0 - (need[i, j] / prm.separation_m) ** 2)
                ubg[2 * n + n * no + k] = relax + act
        lbg = np.full(nlp.ng, -np.inf)

        def explore_values(i: int, pts: np.ndarray, th: np.ndarray) -> np.ndarray:
            return np.asarray(nlp.pfun(pts.T, th[None], terms.params[i])).ravel()

        def nlp_objective(goals: np.ndarray, th: np.ndarray) -> float:
            # What IPOPT maximises (pruned terms): ranks starts and solutions alike.
            return float(np.sum(np.asarray(nlp.pfun(goals.T, th[None], terms.params.T))))

        starts = self._starts(problem, terms, roles, fixed, fix_at, heading, head_fixed, by_robot,
                              box, obs, explore_values)

        def feasible(goals: np.ndarray) -> float:
            r = constraint_residuals(problem, goals, prm, feas, roles)
            return max(r.values())

        cands: list[tuple[float, np.ndarray, np.ndarray, str, str]] = []
        start_obj = []
        for k, (g0, th0) in enumerate(starts):
            if feasible(g0) <= prm.feas_tol:
                val = nlp_objective(g0, th0)
                cands.append((val, g0, th0, f"seed:{k}", "seed"))
                start_obj.append(val)
            else:
                start_obj.append(math.nan)
        n_run, any_ok, status_run = 0, False, "not-run"
        free = not bool(np.all(fixed)) or not (self.invariant or np.all(head_fixed))
        if force_failure:
            cands = []
        elif free:
            tried: list[np.ndarray] = []
            for k, (g0, th0) in enumerate(starts[:prm.n_starts]):
                x0 = g0.ravel() if self.invariant else np.concatenate([g0.ravel(), th0])
                if any(np.allclose(x0, t_, atol=1e-9) for t_ in tried):
                    continue  # the same start twice gives the same local optimum
                tried.append(x0)
                n_run += 1
                try:
                    # A signal during the solve is raised here, never counted as a failure.
                    with interrupts.solving():
                        sol = nlp.solver(x0=x0, p=pvec, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
                    stats = nlp.solver.stats()
                except RuntimeError as err:  # a solver crash is a value too
                    status_run = f"exception: {err}"
                    continue
                status_run = str(stats.get("return_status", "unknown"))
                x = np.asarray(sol["x"]).ravel()
                goals = np.clip(x[:2 * n].reshape(n, 2), boxes[:, [0, 2]], boxes[:, [1, 3]])
                goals[fixed] = fix_at[fixed]
                th = heading.copy() if self.invariant else x[2 * n:]
                if not np.all(np.isfinite(goals)) or feasible(goals) > prm.feas_tol:
                    continue
                any_ok = any_ok or bool(stats.get("success", False))
                cands.append((nlp_objective(goals, th), goals, th, f"ipopt:{k}", status_run))
        if cands:
            # Near-ties (a start that already was the local optimum; IPOPT stops a hair
            # inside the boundary) go to the solver's point.
            obj_nlp, goals, th, source, status = max(cands, key=lambda c: (
                c[0] * (1 + 1e-7) + 1e-10 if c[3].startswith("ipopt") else c[0]))
            success = any_ok or not free
            if not free:
                status = "all-fixed"
            elif not any_ok and status == "seed":
                status = f"seed ({status_run})"
        else:
            goals, th, source = self._fallback(problem, starts, fixed, fix_at, heading, by_robot,
                                               roles, box, obs)
            status = "forced-failure" if force_failure else f"{source} ({status_run})"
            success = False
            obj_nlp = nlp_objective(goals, th)
        if self.invariant:
            th = self._travel_heading(problem, goals)
        gm = problem.predicted_mixture()
        ep = np.zeros(n) if gm is None else problem.untracked_scale * np.array([
            det_.expected_prob_mixture(np.array([goals[i, 0], goals[i, 1], th[i]]),
                                       problem.robot_covs[i], gm) for i in range(n)])
        pair_prob, pair_slack = {}, {}
        targets = _targets_by_id(problem)
        for f in feas:
            t = targets[f.track_id]
            p = det_.expected_prob(np.array([goals[f.robot, 0], goals[f.robot, 1],
                                             th[f.robot]]), problem.robot_covs[f.robot],
                                   t.mean_m, t.cov_m2)
            pair_prob[f.track_id] = float(p)
            pair_slack[f.track_id] = float(p - (1.0 - prm.alpha))
        resid = max(constraint_residuals(problem, goals, prm, feas, roles).values())
        now = time.perf_counter()
        return NBVSolution(
            goals=_frozen(goals), headings=_frozen(th), roles=tuple(roles),
            pair_prob=MappingProxyType(pair_prob), pair_slack=MappingProxyType(pair_slack),
            objective=float(ep.sum()), objective_nlp=float(obj_nlp), explore_prob=_frozen(ep),
            infeasible=infeasible,
            infeasible_pairs=tuple((f.robot, f.track_id) for f in feas if not f.feasible),
            feasibility=feas, status=status,
            success=bool(success), solve_ms=1e3 * (now - t_start) - build_ms,
            build_ms=build_ms, n_starts=n_run, n_terms=terms.n_slots,
            pruned_bound=terms.pruned_bound, residual=float(resid),
            start_objectives=tuple(start_obj), source=source)

    # -- starts and fallback ----------------------------------------------------------

    def _travel_heading(self, problem: NBVProblem, goals: np.ndarray) -> np.ndarray:
        out = np.empty(problem.n)
        for i, d in enumerate(problem.discs):
            v = goals[i] - d.pose[:2]
            out[i] = math.atan2(v[1], v[0]) if math.hypot(*v) > 1e-9 else d.pose[2]
        return out

    def _free_point(self, p: np.ndarray, disc: ReachableDisc, box, obs) -> np.ndarray:
        """A point of disc ∩ box outside every exclusion, near ``p`` (for starts).

        Project into disc ∩ box; if that lands in an exclusion, take the nearest
        admissible point among the exclusion's boundary (32 directions) and, failing
        that, a polar grid of the disc. A start on the wrong side of an obstacle can
        trap IPOPT in a local minimum of infeasibility, so the start must be free.
        """
        x = _min_quad_disc_box(None, p, disc.center_m, disc.radius_m, box)
        x = disc.center_m.copy() if x is None else x
        power = self.params.obstacle_power
        if not len(obs) or np.all(_superellipse_norm(x, obs, power) >= 1.0):
            return x
        ang = np.linspace(0.0, 2 * math.pi, 33)[:-1]
        dirs = np.column_stack([np.cos(ang), np.sin(ang)])
        cands = [_push_out(x, obs, power)]
        for k in np.flatnonzero(_superellipse_norm(x, obs, power) < 1.0):
            u = dirs * obs[k, 2:4]
            nrm = (np.abs(u[:, 0]) ** power + np.abs(u[:, 1]) ** power) ** (1.0 / power)
            cands.extend(obs[k, :2] + dirs / nrm[:, None] * (1.0 + 1e-6))
        cands = np.array(cands)
        ok = (disc.contains(cands) & (cands[:, 0] >= box[0]) & (cands[:, 0] <= box[1])
              & (cands[:, 1] >= box[2]) & (cands[:, 1] <= box[3])
              & np.all(_superellipse_norm(cands, obs, power) >= 1.0, axis=-1))
        if not ok.any():
            cands = _sample_free(disc, box, obs, power)
            ok = np.ones(len(cands), bool)
            if not len(cands):
                return x
        good = cands[ok]
        return good[int(np.argmin(np.linalg.norm(good - x, axis=1)))]

    def _candidates(self, i: int, problem: NBVProblem, terms: _Terms, box, obs
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Start points for robot ``i``: heaviest components projected into its set."""
        disc = problem.discs[i]
        pts, ths = [], []
        for mu in terms.top_points[i]:
            d = mu - disc.pose[:2]
            th = math.atan2(d[1], d[0]) if math.hypot(*d) > 1e-9 else disc.pose[2]
            c, s = math.cos(th), math.sin(th)
            peak = np.array([c * self._peak[0] - s * self._peak[1],
                             s * self._peak[0] + c * self._peak[1]])
            pts.append(self._free_point(mu - peak, disc, box, obs))
            ths.append(th)
        pts.append(self._free_point(disc.center_m, disc, box, obs))
        ths.append(disc.pose[2])
        return np.array(pts), np.array(ths)

    def _starts(self, problem, terms, roles, fixed, fix_at, heading, head_fixed, by_robot,
                box, obs, explore_values) -> list[tuple[np.ndarray, np.ndarray]]:
        n, prm = problem.n, self.params
        cand = [self._candidates(i, problem, terms, box, obs) for i in range(n)]
        vals = [explore_values(i, *cand[i]) for i in range(n)]
        base = np.array([d.center_m for d in problem.discs])
        base_th = heading.copy()
        for i in range(n):
            if fixed[i]:
                base[i] = fix_at[i]
            elif roles[i] == _TRACK:
                f = by_robot[i]
                x_star = f.best_point
                # Move from the best-detection point towards the best candidate as far
                # as the (convex) chance ellipse and disc allow: a feasible start.
                j = int(np.argmax(vals[i]))
                base[i] = self._towards(x_star, cand[i][0][j], f, problem.discs[i], box, obs)
        starts = []
        if problem.previous_goals is not None:
            g = base.copy()
            th = base_th.copy()
            for i in range(n):
                if not fixed[i] and roles[i] == _EXPLORE:
                    g[i] = self._free_point(problem.previous_goals[i], problem.discs[i], box, obs)
                elif roles[i] == _TRACK:
                    g[i] = self._towards(by_robot[i].best_point, problem.previous_goals[i],
                                         by_robot[i], problem.discs[i], box, obs)
            starts.append((g, th))
        n_greedy = max(prm.n_starts - len(starts), 1)
        for k in range(n_greedy):
            rng = np.random.default_rng(k)
            g, th = base.copy(), base_th.copy()
            explorers = [i for i in range(n) if roles[i] == _EXPLORE and not fixed[i]]
            noisy = {i: vals[i] * (1.0 if k == 0 else rng.uniform(0.3, 1.0, vals[i].size))
                     for i in explorers}
            order = sorted(explorers, key=lambda i: -float(np.max(noisy[i])))
            if k > 0:
                order = list(rng.permutation(order))
            placed: list[np.ndarray] = []
            for i in order:
                pts, ths = cand[i]
                if placed:
                    dmin = np.min(np.linalg.norm(pts[:, None] - np.array(placed)[None], axis=-1),
                                  axis=1)
                else:
                    dmin = np.full(len(pts), np.inf)
                ok = dmin >= prm.separation_m
                j = int(np.argmax(np.where(ok, noisy[i], -np.inf))) if ok.any() else int(
                    np.argmax(dmin))
                g[i] = pts[j]
                if not head_fixed[i]:
                    th[i] = ths[j]
                placed.append(g[i])
            # Tiny deterministic jitter: coincident starts make separation gradients vanish.
            for a_ in range(n):
                for b_ in range(a_):
                    if np.allclose(g[a_], g[b_]) and not fixed[a_]:
                        g[a_] = self._free_point(g[a_] + 1e-3 * (a_ + 1), problem.discs[a_],
                                                 box, obs)
            starts.append((g, th))
        return starts

    def _towards(self, x_star: np.ndarray, target: np.ndarray, f: PairFeasibility,
                 disc: ReachableDisc, box, obs) -> np.ndarray:
        """A point on the segment ``x* -> target`` inside the ellipse, disc, box and free space.

        ``x*`` (the pair's best point) satisfies all of them; bisection keeps the
        last admissible point, so the result always does too.
        """
        d = np.asarray(target, float) - x_star
        if not np.all(np.isfinite(d)) or np.allclose(d, 0.0):
            return x_star.copy()

        def ok(t: float) -> bool:
            x = x_star + t * d
            e = x - f.ellipse_centre
            free = not len(obs) or bool(np.all(_superellipse_norm(
                x, obs, self.params.obstacle_power) >= 1.0))
            return (float(e @ f.ellipse_matrix @ e) <= f.ellipse_rhs * (1 - 1e-9)
                    and disc.signed_distance(x) <= 0 and _in_box(x, box, 0.0) and free)

        if ok(1.0):
            return x_star + d
        lo, hi = 0.0, 1.0
        for _ in range(40):
            t = 0.5 * (lo + hi)
            lo, hi = (t, hi) if ok(t) else (lo, t)
        return x_star + lo * d

    def _fallback(self, problem, starts, fixed, fix_at, heading, by_robot, roles, box, obs):
        """Previous goals clipped into the new sets, else the greedy start."""
        if problem.previous_goals is not None:
            g = np.empty((problem.n, 2))
            for i, d in enumerate(problem.discs):
                if fixed[i]:
                    g[i] = fix_at[i]
                elif roles[i] == _TRACK:
                    g[i] = self._towards(by_robot[i].best_point, problem.previous_goals[i],
                                         by_robot[i], d, box, obs)
                else:
                    g[i] = self._free_point(problem.previous_goals[i], d, box, obs)
            return g, heading.copy(), "fallback-previous"
        g0, th0 = starts[0]  # the greedy start (there is no previous one)
        return g0.copy(), th0.copy(), "fallback-seed"
