"""Robot-to-track assignment: brute force, unreachable OIs, more tracks than robots."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from jet_mj.motion_model import ConstantVelocityModel
from jet_mj.planning.assignment import (
    PredictedTarget,
    assign,
    assignment_costs,
    best_detection,
    min_quadratic_on_disc,
    predict_tracks,
)
from jet_mj.planning.base import TrackInfo
from jet_mj.planning.reachability import reachable_discs
from jet_mj.sensing.detector import DetectionModel

V_MAX, W_MAX, T = 1.0, 2.0 / 0.3, 2.0
RING = DetectionModel.preset("paper")
CAMERA = DetectionModel.preset("forward-camera")


def _instance(rng: np.random.Generator, n: int, r: int, spread: float = 3.0):
    poses = np.column_stack([rng.uniform(-spread, spread, (n, 2)),
                             rng.uniform(-math.pi, math.pi, n)])
    discs = reachable_discs(poses, T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    targets = []
    for j in range(r):
        a = rng.normal(size=(2, 2)) * rng.uniform(0.05, 0.5)
        targets.append(PredictedTarget(id=100 + 7 * j,
                                       mean_m=rng.uniform(-spread - 1, spread + 1, 2),
                                       cov_m2=a @ a.T + 0.01 * np.eye(2)))
    covs = np.stack([np.eye(2) * rng.uniform(0.0, 0.05) for _ in range(n)])
    return discs, targets, covs


def _brute_force(cost: np.ndarray, reach: np.ndarray, close: np.ndarray):
    """Lexicographic optimum (non-edges used, summed cost) over every injection."""
    n, r = cost.shape
    tier = np.where(reach, cost, close)
    best = (math.inf, math.inf)
    for perm in itertools.permutations(range(n), r):
        cols = np.arange(r)
        rows = np.array(perm, dtype=int)
        key = (int(np.sum(~reach[rows, cols])), float(np.sum(tier[rows, cols])))
        best = min(best, key)
    return best


@pytest.mark.parametrize("kind", ["euclidean", "detection"])
def test_matches_brute_force(kind: str) -> None:
    rng = np.random.default_rng(11 if kind == "euclidean" else 12)
    for trial in range(40):
        n = int(rng.integers(1, 7))
        r = int(rng.integers(0, n + 1))
        discs, targets, covs = _instance(rng, n, r)
        res = assign(discs, targets, cost=kind, detector=RING, robot_covs=covs)
        if r == 0:
            assert res.track_of_robot == (-1,) * n and res.cost == 0.0
            continue
        c, reach, close = assignment_costs(discs, targets, cost=kind, detector=RING,
                                           robot_covs=covs)
        n_non, total = _brute_force(c, reach, close)
        assert len(res.unreachable) == n_non, trial
        assert res.cost == pytest.approx(total, rel=1e-9, abs=1e-9), trial
        # Consistent views: every track has a distinct robot, and back.
        assert sorted(t for t in res.track_of_robot if t >= 0) == sorted(t.id for t in targets)
        for tid, i in res.robot_of_track.items():
            assert res.track_of_robot[i] == tid
        assert res.unassigned == ()
        for tid in res.unreachable:
            j = [t.id for t in targets].index(tid)
            assert not reach[res.robot_of_track[tid], j]


def test_edges_only_where_reachable_and_euclidean_cost() -> None:
    discs = reachable_discs(np.array([[0.0, 0.0, 0.0], [5.0, 0.0, math.pi]]), T,
                            max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    targets = [PredictedTarget(id=1, mean_m=np.array([1.0, 0.5]), cov_m2=0.1 * np.eye(2)),
               PredictedTarget(id=2, mean_m=np.array([4.0, -0.5]), cov_m2=0.1 * np.eye(2))]
    c, reach, _ = assignment_costs(discs, targets)
    np.testing.assert_array_equal(reach, [[True, False], [False, True]])
    assert c[0, 0] == pytest.approx(math.hypot(1.0, 0.5))
    res = assign(discs, targets)
    assert res.robot_of_track == {1: 0, 2: 1}
    assert res.unreachable == () and res.unassigned == ()
    assert res.exploring_robots == () and res.assigned_robots == (0, 1)


def test_unreachable_target_is_reported_and_goes_to_the_closest_robot() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [-4.0, 0.0, 0.0]])
    discs = reachable_discs(poses, T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    far = PredictedTarget(id=5, mean_m=np.array([4.5, 5.0]), cov_m2=0.05 * np.eye(2))
    near = PredictedTarget(id=6, mean_m=np.array([0.5, 0.0]), cov_m2=0.05 * np.eye(2))
    for kind in ("euclidean", "detection"):
        res = assign(discs, [far, near], cost=kind, detector=RING)
        assert res.unreachable == (5,)
        assert res.robot_of_track[5] == 1  # robot 1's disc gets closest to (4.5, 5)
        assert res.robot_of_track[6] == 0
        assert res.track_of_robot == (6, 5, -1)


def test_more_tracks_than_robots_keeps_the_most_uncertain() -> None:
    rng = np.random.default_rng(3)
    discs, targets, covs = _instance(rng, 3, 0)
    targets = [PredictedTarget(id=k, mean_m=rng.uniform(-3, 3, 2), cov_m2=(0.1 + k) * np.eye(2))
               for k in range(6)]
    for kind in ("euclidean", "detection"):
        res = assign(discs, targets, cost=kind, detector=RING, robot_covs=covs)
        assert res.unassigned == (0, 1, 2)  # smallest covariances wait
        assert sorted(res.track_of_robot) == [3, 4, 5]
        assert all(res.robot_of_track[k] == -1 for k in (0, 1, 2))


def test_no_robot_and_duplicate_ids() -> None:
    res = assign((), [PredictedTarget(id=1, mean_m=np.zeros(2), cov_m2=np.eye(2))])
    assert res.unassigned == (1,) and res.track_of_robot == ()
    discs, _, _ = _instance(np.random.default_rng(0), 2, 0)
    t = PredictedTarget(id=1, mean_m=np.zeros(2), cov_m2=np.eye(2))
    with pytest.raises(ValueError, match="duplicate"):
        assign(discs, [t, t])
    with pytest.raises(ValueError, match="cost"):
        assign(discs, [t], cost="manhattan")  # type: ignore[arg-type]


@pytest.mark.parametrize("detector", [RING, CAMERA], ids=["ring", "camera"])
def test_best_detection_is_the_maximum_over_the_disc(detector: DetectionModel) -> None:
    """Closed-form best P against a dense sampling of the disc (exact for n_s = 1)."""
    rng = np.random.default_rng(5)
    for _ in range(6):
        discs, targets, covs = _instance(rng, 1, 1, spread=1.5)
        disc, tgt = discs[0], targets[0]
        p, x = best_detection(disc, tgt, detector, covs[0])
        assert disc.contains(x, 1e-12)
        # Interior and boundary samples (the maximum is on the circle when the OI is out).
        rr = disc.radius_m * np.concatenate([np.sqrt(rng.uniform(size=600)), np.ones(600)])
        ang = rng.uniform(0, 2 * math.pi, 1200)
        pts = disc.center_m + np.column_stack([rr * np.cos(ang), rr * np.sin(ang)])
        local = disc.project(x + rng.normal(scale=0.05, size=(200, 2)))  # around the optimum
        pts = np.vstack([pts, local])
        d = tgt.mean_m - disc.pose[:2]
        theta = math.atan2(d[1], d[0]) if detector is CAMERA else disc.pose[2]
        sampled = max(detector.expected_prob(np.array([q[0], q[1], theta]), covs[0],
                                             tgt.mean_m, tgt.cov_m2) for q in pts)
        if detector.n_mixands == 1:
            assert sampled <= p + 1e-12
            assert p - sampled < 1e-3 * p
        else:  # an achievable value, close to the sampled best
            assert p >= sampled - 0.05


def test_min_quadratic_on_disc_against_sampling() -> None:
    rng = np.random.default_rng(8)
    for _ in range(50):
        m = rng.normal(size=(2, 2))
        a = m @ m.T + 0.05 * np.eye(2)
        x0, c, s = rng.normal(size=2) * 3, rng.normal(size=2), float(rng.uniform(0.1, 2))
        x = min_quadratic_on_disc(a, x0, c, s)
        assert np.linalg.norm(x - c) <= s * (1 + 1e-12)
        th = rng.uniform(0, 2 * math.pi, 4000)
        rr = s * np.sqrt(rng.uniform(size=4000))
        pts = c + np.column_stack([rr * np.cos(th), rr * np.sin(th)])
        q = np.einsum("pi,ij,pj->p", pts - x0, a, pts - x0)
        assert (x - x0) @ a @ (x - x0) <= q.min() + 1e-10


def test_predict_tracks_composes_with_dt_steps() -> None:
    model = ConstantVelocityModel(q=0.05, dt_s=0.1)
    track = TrackInfo(id=3, mean=np.array([1.0, -2.0, 0.3, 0.4]),
                      cov=np.diag([0.02, 0.03, 0.01, 0.01]))
    (pred,) = predict_tracks([track], model, 2.0)
    m, p = track.mean.copy(), track.cov.copy()
    for _ in range(20):
        m, p = model.F @ m, model.F @ p @ model.F.T + model.Q
    np.testing.assert_allclose(pred.mean_m, m[:2], atol=1e-12)
    np.testing.assert_allclose(pred.cov_m2, p[:2, :2], atol=1e-12)
    (same,) = predict_tracks([track], model, 0.0)
    np.testing.assert_allclose(same.mean_m, track.mean[:2])
