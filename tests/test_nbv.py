"""Reachable set, chance constraint and the NBV problem, each checked independently."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import DiffDriveLimits, unicycle_step, unicycle_to_wheels, wrap_angle
from jet_mj.gaussians import GaussianMixture
from jet_mj.planning.assignment import PredictedTarget, assign
from jet_mj.planning.nbv import (
    NBVParams,
    NBVProblem,
    NBVSolver,
    check_feasibility,
    constraint_residuals,
    goal_boxes,
    required_separation,
)
from jet_mj.planning.reachability import (
    disc_shape,
    reachable_disc,
    reachable_discs,
    turn_then_drive_time,
)
from jet_mj.scenario import Obstacle, PlannerConfig
from jet_mj.sensing.detector import DetectionModel

V_MAX, W_MAX, T = 1.0, 2.0 / 0.3, 2.0
ALPHA = 0.35
BOUNDS = (-6.0, 6.0, -6.0, 6.0)
RING = DetectionModel.preset("paper")
CAMERA = DetectionModel.preset("forward-camera")
OBSTACLES = (Obstacle(center_m=(1.0, 1.0), half_size_m=(0.5, 0.8)),
             Obstacle(center_m=(-3.0, 2.0), half_size_m=(0.4, 0.4)))
TOL = 1e-6


@pytest.fixture(scope="module")
def ring_solver() -> NBVSolver:
    return NBVSolver(RING, NBVParams(alpha=ALPHA))


@pytest.fixture(scope="module")
def camera_solver() -> NBVSolver:
    return NBVSolver(CAMERA, NBVParams(alpha=ALPHA))


# ---------------------------------------------------------------------------
# Reachable set
# ---------------------------------------------------------------------------


def _manoeuvre(pose, point, heading, limits: DiffDriveLimits, reverse: bool):
    """Turn in place, drive straight (backwards if shorter and allowed), wait, turn to heading.

    Integrated with the planner's exact unicycle step at wheel speeds checked
    against the limit. Returns the final pose and the time used.
    """
    v, w = limits.max_speed_m_s, limits.max_turn_rate_rad_s
    d = np.asarray(point) - pose[:2]
    dist = math.hypot(*d)
    p = np.array(pose, float)
    t_used = 0.0
    sign = 1.0
    if dist > 0:
        phi = wrap_angle(math.atan2(d[1], d[0]) - pose[2])
        if reverse and abs(phi) > math.pi / 2:
            phi, sign = wrap_angle(phi + math.pi), -1.0
        for v_cmd, w_cmd, dt in ((0.0, math.copysign(w, phi), abs(phi) / w),
                                 (sign * v, 0.0, dist / v)):
            wheels = unicycle_to_wheels(v_cmd, w_cmd, limits, saturate=False)
            assert np.max(np.abs(wheels)) <= limits.max_wheel_speed_rad_s * (1 + 1e-12)
            p = unicycle_step(p, v_cmd, w_cmd, dt)
            t_used += dt
    if heading is not None:
        dth = wrap_angle(heading - p[2])
        p = unicycle_step(p, 0.0, math.copysign(w, dth), abs(dth) / w)
        t_used += abs(dth) / w
    return p, t_used


def test_every_point_of_the_disc_is_reachable() -> None:
    rng = np.random.default_rng(0)
    for case in range(150):
        limits = DiffDriveLimits(wheel_radius_m=0.05, track_width_m=rng.uniform(0.15, 0.6),
                                 max_wheel_speed_rad_s=rng.uniform(0.3, 2.0) / 0.05)
        horizon = float(rng.uniform(0.3, 3.0))
        any_heading = bool(case % 2)
        reverse = bool(case % 3 == 0)
        pose = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi)])
        disc = reachable_disc(pose, horizon, max_speed_m_s=limits.max_speed_m_s,
                              max_turn_rate_rad_s=limits.max_turn_rate_rad_s,
                              any_heading=any_heading, allow_reverse=reverse)
        # Interior points and points on the circle itself.
        rr = disc.radius_m * np.concatenate([np.sqrt(rng.uniform(size=10)), np.ones(10)])
        ang = rng.uniform(0, 2 * math.pi, 20)
        pts = disc.center_m + np.column_stack([rr * np.cos(ang), rr * np.sin(ang)])
        # Too short to turn round: only the current position is promised (documented).
        short = any_heading and horizon < math.pi / limits.max_turn_rate_rad_s
        assert not short or disc.radius_m == 0.0
        for q in pts:
            heading = float(rng.uniform(-math.pi, math.pi)) if any_heading and not short else None
            final, used = _manoeuvre(pose, q, heading, limits, reverse)
            assert used <= horizon + 1e-9, (case, used, horizon)
            np.testing.assert_allclose(final[:2], q, atol=1e-9)
            if heading is not None:
                assert abs(wrap_angle(final[2] - heading)) < 1e-9


def test_disc_is_tight_and_matches_the_documented_numbers() -> None:
    disc = reachable_disc(np.zeros(3), T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    assert disc.radius_m == pytest.approx(1.739, abs=1e-3)
    assert disc.center_m[0] == pytest.approx(0.2105, abs=1e-3)
    ang = np.linspace(0, 2 * math.pi, 3601)
    ring = disc.center_m + disc.radius_m * np.column_stack([np.cos(ang), np.sin(ang)])
    times = turn_then_drive_time(np.zeros(3), ring, max_speed_m_s=V_MAX,
                                 max_turn_rate_rad_s=W_MAX)
    assert times.max() <= T and times.max() >= 0.999 * T  # it touches the exact set F(T)
    off, rad = disc_shape(0.075)
    assert (off, rad) == pytest.approx((0.1053, 0.8696), abs=1e-3)
    # Rotates with the heading.
    d2 = reachable_disc(np.array([1.0, 2.0, math.pi / 2]), T, max_speed_m_s=V_MAX,
                        max_turn_rate_rad_s=W_MAX)
    np.testing.assert_allclose(d2.center_m, [1.0, 2.0 + 0.2105], atol=1e-3)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(kappa=st.floats(0.01, 5.0), reverse=st.booleans(), ang=st.floats(0.0, 2 * math.pi))
def test_normalised_disc_lies_in_the_exact_set(kappa: float, reverse: bool, ang: float) -> None:
    """Every boundary point of the fitted disc satisfies r <= 1 - kappa psi(phi) (eq. 3)."""
    off, rad = disc_shape(kappa, allow_reverse=reverse)
    q = np.array([off + rad * math.cos(ang), rad * math.sin(ang)])
    r, phi = math.hypot(*q), abs(math.atan2(q[1], q[0]))
    psi = min(phi, math.pi - phi) if reverse and kappa * math.pi / 2 < 1 else phi
    assert r <= 1.0 - kappa * psi + 1e-12
    assert rad > 0


def test_degenerate_horizons() -> None:
    d = reachable_disc(np.array([1.0, 1.0, 0.3]), 0.1, max_speed_m_s=V_MAX,
                       max_turn_rate_rad_s=W_MAX, any_heading=True)
    assert d.radius_m == 0.0 and np.allclose(d.center_m, [1.0, 1.0])
    assert reachable_disc(np.zeros(3), 0.0, max_speed_m_s=1, max_turn_rate_rad_s=1).radius_m == 0
    with pytest.raises(ValueError, match="horizon_s"):
        reachable_disc(np.zeros(3), -1.0, max_speed_m_s=1, max_turn_rate_rad_s=1)
    with pytest.raises(ValueError, match="max_speed_m_s"):
        reachable_disc(np.zeros(3), 1.0, max_speed_m_s=0.0, max_turn_rate_rad_s=1)


# ---------------------------------------------------------------------------
# Chance constraint: closed form and feasibility check against Monte Carlo
# ---------------------------------------------------------------------------

N_MC = 100_000


def _mc_prob(detector: DetectionModel, robot_xy, theta, robot_cov, target_mean, target_cov,
             rng: np.random.Generator) -> tuple[float, float]:
    """Monte Carlo of eq. intProbDetect: mean of P(O | x, a) over x, a; (estimate, SE)."""
    x = rng.multivariate_normal(robot_xy, robot_cov + 1e-15 * np.eye(2), N_MC)
    a = rng.multivariate_normal(target_mean, target_cov, N_MC)
    # The detector depends on a - x and the heading only.
    p = detector.prob(np.array([0.0, 0.0, theta]), a - x)
    return float(p.mean()), float(p.std(ddof=1) / math.sqrt(N_MC))


def _random_pair(rng: np.random.Generator, scale: float = 1.0):
    m = rng.normal(size=(2, 2)) * scale
    target_cov = m @ m.T * rng.uniform(0.02, 0.3) + 0.005 * np.eye(2)
    robot_cov = np.diag(rng.uniform(0.0, 0.05, 2))
    return robot_cov, target_cov


@pytest.mark.parametrize("detector", [RING, CAMERA], ids=["ring", "camera"])
def test_closed_form_probability_matches_monte_carlo(detector: DetectionModel) -> None:
    rng = np.random.default_rng(21)
    worst = 0.0
    for _ in range(6):
        robot_cov, target_cov = _random_pair(rng)
        xy, theta = rng.uniform(-1, 1, 2), float(rng.uniform(-math.pi, math.pi))
        target = xy + rng.uniform(-1.5, 1.5, 2)
        p = detector.expected_prob(np.array([*xy, theta]), robot_cov, target, target_cov)
        p_mc, se = _mc_prob(detector, xy, theta, robot_cov, target, target_cov, rng)
        assert abs(p - p_mc) <= 3 * se, (p, p_mc, se)
        worst = max(worst, abs(p - p_mc) / se)
    assert worst < 3


def _one_pair_problem(pose, target: PredictedTarget, robot_cov, detector, obstacles=()):
    discs = reachable_discs(np.array([pose]), T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX,
                            any_heading=detector is CAMERA)
    a = assign(discs, [target])
    return NBVProblem(discs=discs, robot_covs=np.array([robot_cov]), bounds=BOUNDS,
                      obstacles=obstacles, targets=(target,), assignment=a)


@pytest.mark.parametrize("detector", [RING, CAMERA], ids=["ring", "camera"])
def test_feasible_points_have_the_required_probability(detector: DetectionModel) -> None:
    """A point the check calls feasible has MC probability >= 1 - alpha (3 SE)."""
    rng = np.random.default_rng(3)
    params = NBVParams(alpha=ALPHA)
    n_checked = 0
    while n_checked < 5:
        robot_cov, target_cov = _random_pair(rng, 0.5)
        pose = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi)])
        target = PredictedTarget(id=1, mean_m=pose[:2] + rng.uniform(-2.5, 2.5, 2),
                                 cov_m2=target_cov)
        prob = _one_pair_problem(pose, target, robot_cov, detector)
        (f,) = check_feasibility(prob, detector, params)
        if not f.feasible:
            continue
        n_checked += 1
        disc = prob.discs[0]
        # The best point, and random points of ellipse ∩ disc (the feasible set).
        pts = [f.best_point]
        cand = disc.project(f.ellipse_centre + rng.normal(scale=1.0, size=(400, 2)))
        e = cand - f.ellipse_centre
        inside = np.einsum("pi,ij,pj->p", e, f.ellipse_matrix, e) <= f.ellipse_rhs
        pts += list(cand[inside][:2])
        for q in pts:
            p_mc, se = _mc_prob(detector, q, f.heading_rad, robot_cov, target.mean_m,
                                target.cov_m2, rng)
            assert p_mc >= 1 - ALPHA - 3 * se, (p_mc, se, f)


def test_ring_constraint_boundary_is_exactly_one_minus_alpha() -> None:
    """n_s = 1: on the ellipse P = 1 - alpha exactly (closed form and MC)."""
    rng = np.random.default_rng(4)
    robot_cov, target_cov = np.diag([0.01, 0.02]), np.array([[0.1, 0.03], [0.03, 0.05]])
    target = PredictedTarget(id=1, mean_m=np.array([0.8, 0.2]), cov_m2=target_cov)
    (f,) = check_feasibility(_one_pair_problem(np.zeros(3), target, robot_cov, RING), RING,
                             NBVParams(alpha=ALPHA))
    assert f.feasible and f.rhs > 0
    w, u = np.linalg.eigh(f.ellipse_matrix)
    for ang in (0.3, 2.0, 4.1):
        q = f.ellipse_centre + u @ (np.array([math.cos(ang), math.sin(ang)])
                                    * np.sqrt(f.ellipse_rhs / w))
        p = RING.expected_prob(q, robot_cov, target.mean_m, target_cov)
        assert p == pytest.approx(1 - ALPHA, abs=1e-12)
        p_mc, se = _mc_prob(RING, q, 0.0, robot_cov, target.mean_m, target_cov, rng)
        assert abs(p_mc - (1 - ALPHA)) <= 3 * se


def test_negative_rhs_is_infeasible_everywhere() -> None:
    rng = np.random.default_rng(5)
    params = NBVParams(alpha=ALPHA)
    for k in range(3):
        target_cov = (0.8 + 0.5 * k) * np.eye(2) + 0.1 * np.array([[1, 0.5], [0.5, 1]])
        robot_cov = 0.02 * np.eye(2)
        target = PredictedTarget(id=1, mean_m=rng.uniform(-0.5, 0.5, 2), cov_m2=target_cov)
        prob = _one_pair_problem(np.zeros(3), target, robot_cov, RING)
        (f,) = check_feasibility(prob, RING, params)
        assert f.rhs < 0 and not f.feasible and f.reason == "rhs<=0"
        # Best possible point (on the OI) and a spread of others: all below 1 - alpha.
        pts = np.vstack([target.mean_m, rng.uniform(-1.5, 1.5, (3, 2))])
        for q in pts:
            p = RING.expected_prob(q, robot_cov, target.mean_m, target_cov)
            p_mc, se = _mc_prob(RING, q, 0.0, robot_cov, target.mean_m, target_cov, rng)
            assert p < 1 - ALPHA and p_mc < 1 - ALPHA, (p, p_mc, se)


def test_out_of_reach_pair_is_infeasible_and_its_pursuit_point_is_the_closest() -> None:
    target = PredictedTarget(id=1, mean_m=np.array([0.0, 4.0]), cov_m2=0.05 * np.eye(2))
    prob = _one_pair_problem(np.zeros(3), target, 0.01 * np.eye(2), RING)
    (f,) = check_feasibility(prob, RING, NBVParams(alpha=ALPHA))
    assert not f.feasible and f.reason == "out-of-reach" and f.rhs > 0
    np.testing.assert_allclose(f.best_point, prob.discs[0].project(target.mean_m), atol=1e-9)
    p = RING.expected_prob(f.best_point, 0.01 * np.eye(2), target.mean_m, target.cov_m2)
    assert p < 1 - ALPHA


# ---------------------------------------------------------------------------
# The NBV problem
# ---------------------------------------------------------------------------


def _gm(rng: np.random.Generator, n_comp: int) -> GaussianMixture:
    sd = rng.uniform(0.3, 1.2, n_comp)
    return GaussianMixture(rng.uniform(0.2, 1.0, n_comp), rng.uniform(-6, 6, (n_comp, 2)),
                           np.eye(2)[None] * sd[:, None, None] ** 2)


def _random_problem(rng, n, r, detector=RING, obstacles=OBSTACLES, previous=False):
    poses = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    discs = reachable_discs(poses, T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX,
                            any_heading=detector is CAMERA)
    targets = tuple(PredictedTarget(id=10 + j, mean_m=poses[j, :2] + rng.uniform(-1.5, 1.5, 2),
                                    cov_m2=np.eye(2) * rng.uniform(0.01, 0.15))
                    for j in range(r))
    covs = np.stack([np.eye(2) * rng.uniform(0.0, 0.03) for _ in range(n)])
    a = assign(discs, targets)
    prev = poses[:, :2] + rng.normal(scale=0.5, size=(n, 2)) if previous else None
    return NBVProblem(discs=discs, robot_covs=covs, bounds=BOUNDS, obstacles=obstacles,
                      targets=targets, assignment=a, untracked=_gm(rng, 64),
                      process_cov=0.2 * np.eye(2), previous_goals=prev)


def _check_solution(prob: NBVProblem, sol, detector: DetectionModel, params: NBVParams) -> None:
    """Every constraint, evaluated without the solver's own code.

    With look-ahead terms the NLP's objective is not the paper's sum, so only the
    exact objective and the ranking against the starts are checked.
    """
    g = np.asarray(sol.goals)
    assert g.shape == (prob.n, 2) and np.all(np.isfinite(g))
    xmin, xmax, ymin, ymax = prob.bounds
    m = params.arena_margin_m
    for i, d in enumerate(prob.discs):
        if sol.roles[i] == "pursuit":
            continue  # fixed by the pursuit rule
        # Inside the shrunk arena, or where the disc misses it, no further out than its centre.
        lo = np.array([xmin + m, ymin + m])
        hi = np.array([xmax - m, ymax - m])
        c = np.asarray(d.center_m)
        if np.linalg.norm(np.clip(c, lo, hi) - c) > d.radius_m:
            lo, hi = np.minimum(lo, c), np.maximum(hi, c)
        assert np.all(g[i] >= lo - TOL) and np.all(g[i] <= hi + TOL), (i, g[i], lo, hi)
    for i, d in enumerate(prob.discs):
        # Reachability by the manoeuvre's time, not by the disc.
        budget = d.horizon_s - (math.pi / W_MAX if d.any_heading else 0.0)
        t = turn_then_drive_time(d.pose, g[i], max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
        assert t <= budget + TOL, (i, t, budget)
    for ob in prob.obstacles:
        assert not np.any(ob.contains(g, params.obstacle_margin_m - TOL))
    ex = [i for i, r in enumerate(sol.roles) if r == "explore"]
    for a_ in ex:
        for b_ in ex:
            if a_ < b_:
                # M, or where the discs cannot reach M, the distance of their centres.
                da, db = prob.discs[a_], prob.discs[b_]
                centres = float(np.linalg.norm(da.center_m - db.center_m))
                need = (params.separation_m
                        if centres + da.radius_m + db.radius_m >= params.separation_m
                        else centres)
                assert np.linalg.norm(g[a_] - g[b_]) >= need - TOL
    infeasible = set(sol.infeasible)
    targets = {t.id: t for t in prob.targets}
    owners = (-1,) * prob.n if prob.assignment is None else prob.assignment.track_of_robot
    for i, tid in enumerate(owners):
        if tid < 0:
            assert sol.roles[i] == "explore"
            continue
        t = targets[tid]
        p = detector.expected_prob(np.array([g[i, 0], g[i, 1], sol.headings[i]]),
                                   prob.robot_covs[i], t.mean_m, t.cov_m2)
        assert sol.pair_prob[tid] == pytest.approx(p, abs=1e-12)
        if tid in infeasible:
            assert sol.roles[i] == "pursuit"
        else:
            assert sol.roles[i] == "track"
            assert p >= 1 - params.alpha - TOL
            assert sol.pair_slack[tid] == pytest.approx(p - (1 - params.alpha), abs=1e-12)
    # Objective: exact, per robot, and at least that of every feasible start.
    gm = prob.predicted_mixture()
    ep = [prob.untracked_scale * detector.expected_prob_mixture(
        np.array([g[i, 0], g[i, 1], sol.headings[i]]), prob.robot_covs[i], gm)
        for i in range(prob.n)]
    np.testing.assert_allclose(sol.explore_prob, ep, atol=1e-12)
    assert sol.objective == pytest.approx(sum(ep), abs=1e-12)
    if params.lookahead_m == 0:
        assert abs(sol.objective - sol.objective_nlp) <= sol.pruned_bound + 1e-9
    starts = [s for s in sol.start_objectives if not math.isnan(s)]
    if starts:
        assert sol.objective_nlp >= max(starts) * (1 - 1e-6) - 1e-9
    assert sol.residual <= TOL


@pytest.mark.parametrize("n, r, seed", [(1, 0, 0), (1, 1, 1), (3, 1, 2), (5, 2, 3), (5, 0, 4),
                                        (8, 3, 5)])
def test_ring_solutions_satisfy_every_constraint(ring_solver, n, r, seed) -> None:
    rng = np.random.default_rng(100 + seed)
    prob = _random_problem(rng, n, r, previous=seed % 2 == 0)
    sol = ring_solver.solve(prob)
    assert sol.success, sol.status
    _check_solution(prob, sol, RING, ring_solver.params)
    res = constraint_residuals(prob, sol.goals, ring_solver.params, sol.feasibility, sol.roles)
    assert max(res.values()) <= TOL


@pytest.mark.parametrize("n, r, seed", [(1, 1, 0), (4, 2, 1)])
def test_camera_solutions_satisfy_every_constraint(camera_solver, n, r, seed) -> None:
    rng = np.random.default_rng(200 + seed)
    prob = _random_problem(rng, n, r, detector=CAMERA)
    sol = camera_solver.solve(prob)
    assert sol.success, sol.status
    _check_solution(prob, sol, CAMERA, camera_solver.params)
    for f in sol.feasibility:  # assigned robots face their OI from where they are now
        assert sol.headings[f.robot] == pytest.approx(f.heading_rad)


def test_camera_needs_any_heading_discs(camera_solver) -> None:
    rng = np.random.default_rng(7)
    prob = _random_problem(rng, 2, 0)  # position-only discs
    with pytest.raises(ValueError, match="any_heading"):
        camera_solver.solve(prob)


def test_required_separation_is_m_where_reachable_else_the_centre_distance() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    short = reachable_discs(poses, 0.1, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    need = required_separation(short, 2.0)
    c01 = float(np.linalg.norm(short[0].center_m - short[1].center_m))
    assert short[0].radius_m + short[1].radius_m + c01 < 2.0  # M is out of reach
    assert need[0, 1] == need[1, 0] == pytest.approx(c01, abs=1e-12)
    assert need[0, 2] == need[1, 2] == 2.0  # 5 m and 4 m apart already
    long = reachable_discs(poses, T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    assert np.all(required_separation(long, 2.0)[~np.eye(3, dtype=bool)] == 2.0)


def test_explorers_closer_than_m_with_a_short_horizon_still_solve(ring_solver) -> None:
    """greedy-nbv's case: T = dt, explorers 1 m apart. The paper's ``>= M`` has no
    solution there; the relaxed pair keeps its distance and the NLP converges."""
    poses = np.array([[-2.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                      [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    discs = reachable_discs(poses, 0.1, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    gm = GaussianMixture(np.ones(2), np.array([[0.0, 1.5], [0.0, -1.5]]),
                         np.array([0.3 * np.eye(2), 0.3 * np.eye(2)]))
    prob = NBVProblem(discs=discs, robot_covs=np.zeros((5, 2, 2)), bounds=BOUNDS, untracked=gm,
                      previous_goals=poses[:, :2])
    sol = ring_solver.solve(prob)
    assert sol.success, sol.status
    assert sol.status.startswith("Solve_Succeeded"), sol.status
    _check_solution(prob, sol, RING, ring_solver.params)
    # The objective still acts: at least one robot moves towards the mass.
    assert np.max(np.abs(sol.goals[:, 1])) > 0.5 * discs[0].radius_m


def test_goal_box_grows_only_for_a_disc_that_misses_the_arena() -> None:
    box = (-5.7, 5.7, -5.7, 5.7)
    poses = np.array([[0.0, -5.83, 0.0], [0.0, -5.83, 0.0], [5.6, 0.0, 0.0]])
    short = reachable_discs(poses[:1], 0.1, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    long = reachable_discs(poses[1:], T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    b = goal_boxes((*short, *long), box)
    assert short[0].radius_m < 0.13  # 0.13 m outside the box: out of reach in 0.1 s
    np.testing.assert_array_equal(b[0], [-5.7, 5.7, short[0].center_m[1], 5.7])
    np.testing.assert_array_equal(b[1:], np.tile(box, (2, 1)))  # reachable: unchanged


def test_a_robot_nearer_the_wall_than_the_margin_with_a_short_horizon_still_solves(
        ring_solver) -> None:
    """greedy-nbv's second case: a robot 0.17 m from the wall (inside the NBV's 0.3 m
    margin) cannot reach the shrunk arena within dt; its goal may stay where it is."""
    poses = np.array([[0.0, -5.83, 0.0], [3.0, 0.0, 0.0]])
    discs = reachable_discs(poses, 0.1, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    gm = GaussianMixture(np.ones(1), np.array([[0.0, 0.0]]), np.array([0.5 * np.eye(2)]))
    prob = NBVProblem(discs=discs, robot_covs=np.zeros((2, 2, 2)), bounds=BOUNDS, untracked=gm)
    sol = ring_solver.solve(prob)
    assert sol.status.startswith("Solve_Succeeded"), sol.status
    _check_solution(prob, sol, RING, ring_solver.params)
    assert sol.goals[0, 1] > poses[0, 1]  # it moves in, towards the mass


def test_exploring_robots_go_towards_belief_mass(ring_solver) -> None:
    poses = np.array([[-1.0, -3.0, 0.0], [1.0, -3.0, math.pi], [0.0, 3.0, 0.0]])
    discs = reachable_discs(poses, T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    blob = np.array([0.0, -0.5])
    gm = GaussianMixture(np.ones(2), np.array([blob, [0.0, 5.0]]),
                         np.array([0.3 * np.eye(2), 0.5 * np.eye(2)]))
    prob = NBVProblem(discs=discs, robot_covs=np.zeros((3, 2, 2)), bounds=BOUNDS, untracked=gm)
    sol = ring_solver.solve(prob)
    assert sol.success
    _check_solution(prob, sol, RING, ring_solver.params)
    for i in (0, 1):  # both head for the blob between them but stay M apart
        assert np.linalg.norm(sol.goals[i] - blob) < np.linalg.norm(poses[i, :2] - blob) - 0.5
    assert np.linalg.norm(sol.goals[0] - sol.goals[1]) >= 2.0 - TOL
    assert np.linalg.norm(sol.goals[2] - [0.0, 5.0]) < 1.0
    stay = [RING.expected_prob_mixture(p, np.zeros((2, 2)), gm) for p in poses]
    assert np.all(sol.explore_prob > np.asarray(stay))


def _far_blob_problem() -> tuple[NBVProblem, np.ndarray, np.ndarray]:
    """One robot whose disc holds no belief mass; a heavy blob 9 m away behind it."""
    blob = np.array([3.0, 3.0])
    pose = np.array([-3.0, -3.5, -2.0])  # facing away from the blob
    discs = reachable_discs(pose[None], T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    gm = GaussianMixture(np.ones(1), blob[None], 0.3 * np.eye(2)[None])
    prob = NBVProblem(discs=discs, robot_covs=np.zeros((1, 2, 2)), bounds=BOUNDS, untracked=gm)
    return prob, pose, blob


def test_without_look_ahead_an_explorer_with_no_mass_in_reach_idles(ring_solver) -> None:
    """The paper's objective is flat there: the goal does not move towards the far mass."""
    prob, pose, blob = _far_blob_problem()
    sol = ring_solver.solve(prob)
    assert sol.explore_prob[0] < 1e-6
    radius = prob.discs[0].radius_m
    assert np.linalg.norm(sol.goals[0] - blob) > np.linalg.norm(pose[:2] - blob) - 0.5 * radius


@pytest.mark.parametrize("lookahead_m", [4.0, 8.0])
def test_look_ahead_leads_an_idle_explorer_towards_distant_mass(lookahead_m: float) -> None:
    prob, pose, blob = _far_blob_problem()
    params = NBVParams(alpha=ALPHA, lookahead_m=lookahead_m)
    sol = NBVSolver(RING, params).solve(prob)
    assert sol.success, sol.status
    _check_solution(prob, sol, RING, params)
    # The goal is the point of the reachable disc nearest the blob (to 5 cm).
    disc = prob.discs[0]
    nearest = np.linalg.norm(disc.center_m - blob) - disc.radius_m
    assert np.linalg.norm(sol.goals[0] - blob) <= nearest + 0.05
    assert np.linalg.norm(sol.goals[0] - blob) < np.linalg.norm(pose[:2] - blob) - 1.0


@pytest.mark.parametrize("n, r, seed", [(3, 1, 2), (5, 2, 3), (8, 3, 5)])
def test_look_ahead_keeps_every_constraint(n, r, seed) -> None:
    rng = np.random.default_rng(100 + seed)
    prob = _random_problem(rng, n, r, previous=seed % 2 == 0)
    params = NBVParams(alpha=ALPHA, lookahead_m=4.0)
    sol = NBVSolver(RING, params).solve(prob)
    assert sol.success, sol.status
    _check_solution(prob, sol, RING, params)


def test_infeasible_pairs_switch_to_pursuit(ring_solver) -> None:
    poses = np.array([[0.0, 0.0, 0.0], [3.5, 0.0, 0.0], [-3.0, -3.0, 0.0], [-3.0, 3.0, 0.0]])
    discs = reachable_discs(poses, T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    targets = (PredictedTarget(id=1, mean_m=np.array([0.5, 0.5]), cov_m2=4.0 * np.eye(2)),
               PredictedTarget(id=2, mean_m=np.array([3.5, 5.5]), cov_m2=0.01 * np.eye(2)),
               PredictedTarget(id=3, mean_m=np.array([-2.0, -3.0]), cov_m2=0.05 * np.eye(2)))
    a = assign(discs, targets)
    assert a.unreachable == (2,)
    prob = NBVProblem(discs=discs, robot_covs=np.full((4, 2, 2), 0.0), bounds=BOUNDS,
                      targets=targets, assignment=a, untracked=_gm(np.random.default_rng(0), 32))
    sol = ring_solver.solve(prob)  # must not raise
    assert sol.success
    assert set(sol.infeasible) == {1, 2}
    assert set(sol.infeasible_pairs) == {(0, 1), (1, 2)}
    reasons = {f.track_id: f.reason for f in sol.feasibility}
    assert reasons == {1: "rhs<=0", 2: "out-of-reach", 3: "ok"}
    assert sol.roles == ("pursuit", "pursuit", "track", "explore")
    np.testing.assert_allclose(sol.goals[0], [0.5, 0.5], atol=1e-12)  # on the OI itself
    m = ring_solver.params.arena_margin_m
    closest = discs[1].project(targets[1].mean_m)
    assert closest[1] <= BOUNDS[3] - m  # inside the arena margin already
    np.testing.assert_allclose(sol.goals[1], closest, atol=1e-9)
    _check_solution(prob, sol, RING, ring_solver.params)


def test_failure_is_a_value(ring_solver, monkeypatch) -> None:
    rng = np.random.default_rng(9)
    prob = _random_problem(rng, 4, 1, previous=True)
    sol = ring_solver.solve(prob, force_failure=True)
    assert not sol.success and sol.status == "forced-failure"
    assert sol.source == "fallback-previous" and sol.n_starts == 0
    for i, d in enumerate(prob.discs):  # previous goals clipped into the new sets
        assert d.contains(sol.goals[i], 1e-9)
        if sol.roles[i] == "explore":
            assert np.linalg.norm(sol.goals[i] - d.project(prob.previous_goals[i])) < 1e-9 or any(
                ob.contains(d.project(prob.previous_goals[i]), 0.3) for ob in prob.obstacles)
    no_prev = NBVProblem(discs=prob.discs, robot_covs=prob.robot_covs, bounds=BOUNDS,
                         obstacles=prob.obstacles, targets=prob.targets,
                         assignment=prob.assignment, untracked=prob.untracked)
    sol2 = ring_solver.solve(no_prev, force_failure=True)
    assert sol2.source == "fallback-seed" and not sol2.success

    # A solver that crashes: still a value.
    ring_solver.solve(no_prev)
    for nlp in ring_solver._cache.values():
        def boom(**_kw):
            raise RuntimeError("injected")
        monkeypatch.setattr(nlp, "solver", boom)
    sol3 = ring_solver.solve(no_prev)
    assert not sol3.success and "injected" in sol3.status
    assert np.all(np.isfinite(sol3.goals))


def test_nlp_is_built_once_per_shape() -> None:
    solver = NBVSolver(RING, NBVParams.from_config(PlannerConfig()))
    prob = _random_problem(np.random.default_rng(12), 5, 2)
    first = solver.solve(prob)
    again = [solver.solve(prob) for _ in range(3)]
    assert first.build_ms > 0
    assert all(s.build_ms == 0.0 for s in again)
    assert len(solver._cache) == 1


def test_no_belief_and_all_fixed(ring_solver) -> None:
    rng = np.random.default_rng(13)
    p = _random_problem(rng, 3, 0)
    bare = NBVProblem(discs=p.discs, robot_covs=p.robot_covs, bounds=BOUNDS)
    sol = ring_solver.solve(bare)
    assert sol.success and sol.objective == 0.0
    # Every robot in pursuit: nothing left to optimise.
    t = tuple(PredictedTarget(id=k, mean_m=d.pose[:2], cov_m2=5.0 * np.eye(2))
              for k, d in enumerate(p.discs))
    fixed = NBVProblem(discs=p.discs, robot_covs=p.robot_covs, bounds=BOUNDS, targets=t,
                       assignment=assign(p.discs, t), untracked=p.untracked)
    sol = ring_solver.solve(fixed)
    assert sol.status == "all-fixed" and sol.roles == ("pursuit",) * 3


def test_crowded_start_does_not_raise(ring_solver) -> None:
    poses = np.tile([0.0, 0.0, 0.0], (8, 1)) + np.arange(8)[:, None] * [1e-3, 0, 0]
    discs = reachable_discs(poses, T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    prob = NBVProblem(discs=discs, robot_covs=np.zeros((8, 2, 2)), bounds=BOUNDS,
                      untracked=_gm(np.random.default_rng(1), 16))
    sol = ring_solver.solve(prob)  # 8 robots pairwise 2 m apart inside one 1.74 m disc
    assert not sol.success
    assert np.all(np.isfinite(sol.goals))


def test_obstacles_are_avoided_when_the_mass_is_behind_them(ring_solver) -> None:
    ob = Obstacle(center_m=(1.0, 0.0), half_size_m=(0.4, 0.6))
    poses = np.array([[-0.5, 0.0, 0.0]])
    discs = reachable_discs(poses, T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    gm = GaussianMixture(np.ones(1), np.array([[1.0, 0.0]]), np.array([0.2 * np.eye(2)]))
    prob = NBVProblem(discs=discs, robot_covs=np.zeros((1, 2, 2)), bounds=BOUNDS,
                      obstacles=(ob,), untracked=gm)
    sol = ring_solver.solve(prob)
    assert sol.success
    _check_solution(prob, sol, RING, ring_solver.params)
    res = constraint_residuals(prob, sol.goals, ring_solver.params, (), sol.roles)
    assert res["obstacle"] == 0.0
    # The exclusion is active: the goal sits on the superellipse, next to the box.
    gap = np.maximum(np.abs(sol.goals[0] - ob.center_m) - ob.half_size_m, 0.0)
    assert ring_solver.params.obstacle_margin_m - TOL <= math.hypot(*gap) < 0.45
    # A tracked OI standing on the obstacle: the check looks outside the exclusion.
    t = PredictedTarget(id=4, mean_m=np.array([1.0, 0.0]), cov_m2=0.05 * np.eye(2))
    prob2 = NBVProblem(discs=discs, robot_covs=np.zeros((1, 2, 2)), bounds=BOUNDS,
                       obstacles=(ob,), targets=(t,), assignment=assign(discs, [t]),
                       untracked=gm)
    (f,) = check_feasibility(prob2, RING, ring_solver.params)
    assert not ob.contains(f.best_point, ring_solver.params.obstacle_margin_m)
    assert f.reason in ("ok", "obstacles")
    sol2 = ring_solver.solve(prob2)
    _check_solution(prob2, sol2, RING, ring_solver.params)


def test_assigned_track_without_prediction_is_rejected() -> None:
    discs = reachable_discs(np.zeros((1, 3)), T, max_speed_m_s=V_MAX, max_turn_rate_rad_s=W_MAX)
    t = PredictedTarget(id=4, mean_m=np.zeros(2), cov_m2=np.eye(2))
    with pytest.raises(ValueError, match="no prediction"):
        NBVProblem(discs=discs, robot_covs=np.zeros((1, 2, 2)), bounds=BOUNDS,
                   assignment=assign(discs, [t]))
