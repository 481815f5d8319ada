"""Assignment of robots to tracked OIs (the paper's appendix, Algorithm 1 line 9).

The paper's variant of the linear assignment problem: a bipartite graph from
the ``n`` robots to the ``r`` tracked OIs plus ``n - r`` dummy columns of cost
zero (the robots left to explore). An edge joins robot ``i`` and OI ``j``
only when ``i`` can reach ``a_bar_j(t0 + T)``, the OI's expected position at the
end of the horizon, i.e. when it lies in the robot's coarse reachable set
(:mod:`jet_mj.planning.reachability`). Edge costs:

``euclidean`` (the paper's)
    ``||x_bar_i(t0) - a_bar_j(t0 + T)||``, metres.
``detection``
    ``-ln P*_ij``, with ``P*_ij`` the best detection probability robot ``i``
    can achieve at ``t0 + T`` over its reachable disc (eq. intProbDetect in
    closed form with the robot's and the OI's covariances; exact for
    ``n_s = 1``, the best of a few candidate points for ``n_s > 1``).

Departures from the paper, so that nothing fails silently:

* an OI that cannot be given an edge (no robot reaches it, or its reaching
  robots are all needed elsewhere) is still assigned, to the robot that gets
  closest (smallest distance from its disc to the OI, or largest ``P*``), and
  reported in ``unreachable``: the caller switches that robot to pursuit.
  Formally the solver minimises, lexicographically, the number of non-edges
  used and then the summed costs (non-edges cost the distance from the disc,
  or ``-ln P*``);
* with more tracks than robots (``r > n``, outside the paper's ``m <= n``)
  the ``n`` most urgent tracks, largest predicted position covariance
  (trace) first, are assigned and the rest reported in ``unassigned``;
  an unassigned track's covariance grows, so it moves up the order at the
  next assignment (time-sharing);
* robots marked inactive (``active``, a failed robot) get no track; the
  assignment runs on the others alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np
from scipy.optimize import brentq, linear_sum_assignment

from jet_mj.belief.track_info import TrackInfo
from jet_mj.motion_model import ConstantVelocityModel
from jet_mj.planning.reachability import ReachableDisc
from jet_mj.sensing.detector import DetectionModel

__all__ = [
    "AssignmentResult",
    "PredictedTarget",
    "assign",
    "assignment_costs",
    "best_detection",
    "min_quadratic_on_disc",
    "pair_heading",
    "predict_tracks",
    "rotation_invariant",
]

CostKind = Literal["euclidean", "detection"]
_P_FLOOR = 1e-300  # -ln of it is 690: a finite cost for a hopeless pair


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, kw_only=True)
class PredictedTarget:
    """A tracked OI's position belief at the terminal instant ``t0 + T``.

    Attributes
    ----------
    id : track id.
    mean_m : (2,) expected position ``a_bar_j(t0 + T)``, metres.
    cov_m2 : (2, 2) position covariance ``Sigma_j(t0 + T)``, m^2.
    """

    id: int
    mean_m: np.ndarray
    cov_m2: np.ndarray

    def __post_init__(self) -> None:
        m, c = np.asarray(self.mean_m, float), np.asarray(self.cov_m2, float)
        if m.shape != (2,) or c.shape != (2, 2) or not (np.all(np.isfinite(m))
                                                       and np.all(np.isfinite(c))):
            raise ValueError(f"PredictedTarget {self.id}: expected finite mean (2,) and cov "
                             f"(2, 2), got {m.shape} and {c.shape}")
        object.__setattr__(self, "mean_m", _frozen(m))
        object.__setattr__(self, "cov_m2", _frozen(0.5 * (c + c.T)))


def predict_tracks(
    tracks: Sequence[TrackInfo], model: ConstantVelocityModel, horizon_s: float
) -> tuple[PredictedTarget, ...]:
    """Predict every track's position to ``t0 + T`` with the OI motion model.

    ``a(t0 + T) = F(T) a(t)``, ``Sigma(t0 + T) = F(T) Sigma F(T)' + Q(T)``
    with the exact discretisation over ``horizon_s`` (the time left to
    ``t0 + T``; it composes exactly with ``K`` steps of ``dt``).
    """
    if not (math.isfinite(horizon_s) and horizon_s >= 0):
        raise ValueError(f"horizon_s: must be a non-negative finite number, got {horizon_s!r}")
    if horizon_s > 0:
        step = ConstantVelocityModel(q=model.q, dt_s=float(horizon_s))
        f, q = step.F, step.Q
    else:
        f, q = np.eye(4), np.zeros((4, 4))
    out = []
    for t in tracks:
        mean = f @ np.asarray(t.mean, float)
        cov = f @ np.asarray(t.cov, float) @ f.T + q
        out.append(PredictedTarget(id=int(t.id), mean_m=mean[:2], cov_m2=cov[:2, :2]))
    return tuple(out)


def rotation_invariant(detector: DetectionModel) -> bool:
    """True when ``P(O=1 | x, a)`` ignores the heading (all ``c_l = 0``, isotropic ``S_Ol``)."""
    s = detector.covs
    iso = np.allclose(s[:, 0, 1], 0.0, atol=1e-12 * s.max()) and np.allclose(
        s[:, 0, 0], s[:, 1, 1], rtol=1e-12)
    return bool(np.all(detector.offsets == 0.0) and iso)


def pair_heading(pose: np.ndarray, target_mean: np.ndarray, detector: DetectionModel) -> float:
    """Terminal heading used for an assigned robot: facing the OI from the current position.

    Irrelevant (the current heading is returned) for a rotation-invariant
    detector, or when the OI is at the robot.
    """
    p = np.asarray(pose, float)
    d = np.asarray(target_mean, float) - p[:2]
    if rotation_invariant(detector) or math.hypot(*d) < 1e-9:
        return float(p[2])
    return math.atan2(d[1], d[0])


def min_quadratic_on_disc(a: np.ndarray, x0: np.ndarray, centre: np.ndarray,
                          radius: float) -> np.ndarray:
    """``argmin (x - x0)' A (x - x0)`` over the disc ``||x - c|| <= s`` (A > 0, 2 x 2).

    The trust-region subproblem: ``x0`` itself if inside, else
    ``x = c + (A + lambda I)^-1 A (x0 - c)`` with ``lambda >= 0`` the root of
    ``||x - c|| = s`` (monotone in ``lambda``, bracketed, Brent's method).
    """
    a = np.asarray(a, float)
    x0 = np.asarray(x0, float)
    c = np.asarray(centre, float)
    d = x0 - c
    if math.hypot(*d) <= radius:
        return x0.copy()
    if radius <= 0:
        return c.copy()
    ev, u = np.linalg.eigh(a)
    z = ev * (u.T @ d)  # U' A (x0 - c) in the eigenbasis

    def gap(lam: float) -> float:
        return math.hypot(*(z / (ev + lam))) - radius

    hi = float(np.max(np.abs(z))) * math.sqrt(2.0) / radius
    lam = brentq(gap, 0.0, hi, xtol=1e-14, rtol=1e-14) if gap(hi) < 0 else hi
    y = u @ (z / (ev + lam))
    y *= min(1.0, radius / max(math.hypot(*y), 1e-300))  # exactly on the disc
    return c + y


def best_detection(
    disc: ReachableDisc,
    target: PredictedTarget,
    detector: DetectionModel,
    robot_cov: np.ndarray,
) -> tuple[float, np.ndarray]:
    """Best ``P(O_ij = 1)`` over the reachable disc and where it is attained.

    For ``n_s = 1`` ``P`` decreases with the quadratic ``q`` of Prop. 4.1, so
    the maximiser is the minimiser of ``q`` over the disc (exact). For
    ``n_s > 1`` the best of each mixand's minimiser (an achievable lower bound
    on the maximum). The heading is :func:`pair_heading`.

    Returns
    -------
    probability in [0, 1], position (2,) in metres.
    """
    theta = pair_heading(disc.pose, target.mean_m, detector)
    centres, covs = detector.world_mixands(np.array([0.0, 0.0, theta]))
    best_p, best_x = -1.0, disc.center_m.copy()
    for l in range(detector.n_mixands):
        tot = covs[l] + robot_cov + target.cov_m2
        x = min_quadratic_on_disc(np.linalg.inv(tot), target.mean_m - centres[l],
                                  disc.center_m, disc.radius_m)
        p = detector.expected_prob(np.array([x[0], x[1], theta]), robot_cov, target.mean_m,
                                   target.cov_m2)
        if p > best_p:
            best_p, best_x = p, x
    return float(best_p), best_x


@dataclass(frozen=True, kw_only=True)
class AssignmentResult:
    """Outcome of :func:`assign`.

    Attributes
    ----------
    robot_of_track : track id -> robot index, ``-1`` for a track left unassigned.
    track_of_robot : (n,) per robot the track id it follows, ``-1`` when exploring.
    unreachable : ids of tracks assigned without an edge (out of every free
        robot's reachable set): their robots should pursue (hybrid behaviour).
    unassigned : ids of tracks with no robot (only when ``r > n``).
    cost : summed cost of the chosen pairs (metres, or ``-ln P`` summed).
    pair_cost : track id -> cost of its pair (assigned tracks only).
    kind : ``euclidean`` or ``detection``.
    """

    robot_of_track: Mapping[int, int]
    track_of_robot: tuple[int, ...]
    unreachable: tuple[int, ...]
    unassigned: tuple[int, ...]
    cost: float
    pair_cost: Mapping[int, float]
    kind: str

    @property
    def assigned_robots(self) -> tuple[int, ...]:
        """Indices of robots with a track (the set ``A`` of the paper)."""
        return tuple(i for i, t in enumerate(self.track_of_robot) if t >= 0)

    @property
    def exploring_robots(self) -> tuple[int, ...]:
        """Indices of robots without a track."""
        return tuple(i for i, t in enumerate(self.track_of_robot) if t < 0)


def assignment_costs(
    discs: Sequence[ReachableDisc],
    targets: Sequence[PredictedTarget],
    *,
    cost: CostKind = "euclidean",
    detector: DetectionModel | None = None,
    robot_covs: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge costs, the reachability graph and the fallback costs of the non-edges.

    Returns
    -------
    cost (n, r) of every robot-OI pair, reachable (n, r) bool (the graph's
    edges: ``a_bar_j(t0 + T)`` in robot ``i``'s disc), and closeness (n, r):
    the cost that ranks non-edges (distance from the disc in metres for
    ``euclidean``, ``-ln P*`` for ``detection``).
    """
    n, r = len(discs), len(targets)
    if cost not in ("euclidean", "detection"):
        raise ValueError(f"cost: expected 'euclidean' or 'detection', got {cost!r}")
    mean = np.array([t.mean_m for t in targets], float).reshape(r, 2)
    c = np.array([d.center_m for d in discs], float).reshape(n, 2)
    s = np.array([d.radius_m for d in discs], float)
    pos = np.array([d.pose[:2] for d in discs], float).reshape(n, 2)
    gap = np.linalg.norm(mean[None] - c[:, None], axis=-1) - s[:, None]
    reachable = gap <= 0.0
    if cost == "euclidean":
        dist = np.linalg.norm(mean[None] - pos[:, None], axis=-1)
        return dist, reachable, np.maximum(gap, 0.0)
    if detector is None:
        raise ValueError("detector: required for cost='detection'")
    covs = np.zeros((n, 2, 2)) if robot_covs is None else np.asarray(robot_covs, float)
    if covs.shape[0] != n:
        raise ValueError(f"robot_covs: expected {n} covariances, got {covs.shape[0]}")
    covs = covs[:, :2, :2]
    nll = np.empty((n, r))
    for i in range(n):
        for j in range(r):
            p, _ = best_detection(discs[i], targets[j], detector, covs[i])
            nll[i, j] = -math.log(max(p, _P_FLOOR))
    return nll, reachable, nll


def assign(
    discs: Sequence[ReachableDisc],
    targets: Sequence[PredictedTarget],
    *,
    cost: CostKind = "euclidean",
    detector: DetectionModel | None = None,
    robot_covs: np.ndarray | None = None,
    active: Sequence[bool] | np.ndarray | None = None,
) -> AssignmentResult:
    """Assign robots to tracked OIs: linear assignment with dummy columns (Hungarian).

    Parameters
    ----------
    discs : (n,) reachable sets of the robots over the time left to ``t0 + T``.
    targets : (r,) tracks predicted to ``t0 + T`` (:func:`predict_tracks`).
    cost : ``euclidean`` (paper) or ``detection`` (``-ln`` of the best
        achievable detection probability).
    detector : the detection model (``detection`` only).
    robot_covs : (n, 2, 2) or (n, 3, 3) robot pose covariances at ``t0 + T``
        (``detection`` only; zero when omitted).
    active : (n,) bool, robots that may be assigned (default: all); the
        others explore (``track_of_robot`` -1) whatever the tracks.

    Returns
    -------
    AssignmentResult; never raises for an unreachable OI or ``r > n``.
    """
    n = len(discs)
    if active is not None and not all(bool(a) for a in active):
        mask = np.asarray(active, dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"active: expected {n} flags, got {mask.shape}")
        idx = np.flatnonzero(mask)
        covs = None if robot_covs is None else np.asarray(robot_covs, float)[idx]
        sub = assign([discs[i] for i in idx], targets, cost=cost, detector=detector,
                     robot_covs=covs)
        full = [-1] * n
        for k, i in enumerate(idx):
            full[int(i)] = sub.track_of_robot[k]
        return AssignmentResult(
            robot_of_track=MappingProxyType({tid: (int(idx[r]) if r >= 0 else -1)
                                             for tid, r in sub.robot_of_track.items()}),
            track_of_robot=tuple(full), unreachable=sub.unreachable,
            unassigned=sub.unassigned, cost=sub.cost, pair_cost=sub.pair_cost, kind=sub.kind)
    ids = [int(t.id) for t in targets]
    if len(set(ids)) != len(ids):
        raise ValueError(f"targets: duplicate track ids {ids}")
    # r > n: keep the n most urgent (largest predicted covariance trace; ties by id).
    order = sorted(range(len(targets)), key=lambda j: (-float(np.trace(targets[j].cov_m2)),
                                                       ids[j]))
    keep = sorted(order[:n])
    unassigned = tuple(sorted(ids[j] for j in order[n:]))
    kept = [targets[j] for j in keep]
    r = len(kept)
    track_of_robot = [-1] * n
    robot_of_track = {tid: -1 for tid in ids}
    pair_cost: dict[int, float] = {}
    unreachable: list[int] = []
    total = 0.0
    if r > 0:
        c, reach, close = assignment_costs(discs, kept, cost=cost, detector=detector,
                                           robot_covs=robot_covs)
        tier = np.where(reach, c, close)
        # Lexicographic: a non-edge costs more than any full set of pair costs.
        big = (float(np.max(tier)) + 1.0) * (n + 1)
        mat = np.zeros((n, n))
        mat[:, :r] = np.where(reach, c, big + close)
        rows, cols = linear_sum_assignment(mat)
        for i, j in zip(rows, cols, strict=True):
            if j >= r:
                continue
            tid = int(kept[j].id)
            track_of_robot[i] = tid
            robot_of_track[tid] = int(i)
            pair_cost[tid] = float(tier[i, j])
            total += float(tier[i, j])
            if not reach[i, j]:
                unreachable.append(tid)
    return AssignmentResult(robot_of_track=MappingProxyType(robot_of_track),
                            track_of_robot=tuple(track_of_robot),
                            unreachable=tuple(sorted(unreachable)), unassigned=unassigned,
                            cost=total, pair_cost=MappingProxyType(pair_cost), kind=cost)
