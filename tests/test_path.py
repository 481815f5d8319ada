"""Low-level path OCP (jet_mj.planning.path): constraints, objective, warm starts, fallbacks.

The objective is checked against an independent integral of
``DetectionModel.expected_prob_mixture`` along the returned reference, with
the tolerance the module docstring states for Simpson's rule.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import DiffDriveLimits, KanayamaTracker, Reference, unicycle_step, wrap_angle
from jet_mj.gaussians import GaussianMixture
from jet_mj.planning.path import PathOptimizer, PathParams
from jet_mj.sensing.detector import DetectionModel

LIMITS = DiffDriveLimits(wheel_radius_m=0.05, track_width_m=0.3, max_wheel_speed_rad_s=20.0)
RING = DetectionModel.preset("paper")
CAMERA = DetectionModel.preset("forward-camera")
S_X = 0.05**2 * np.eye(2)  # robot position covariance, m^2


def _wheels(v: np.ndarray, omega: np.ndarray) -> np.ndarray:
    half = 0.5 * LIMITS.track_width_m
    return np.stack([(v - omega * half), (v + omega * half)], -1) / LIMITS.wheel_radius_m


def _belief(rng: np.random.Generator, n: int, half_size_m: float = 5.5) -> GaussianMixture:
    means = rng.uniform(-half_size_m, half_size_m, (n, 2))
    sd = rng.uniform(0.4, 1.5, (n, 2))
    rho = rng.uniform(-0.5, 0.5, n)
    covs = np.empty((n, 2, 2))
    covs[:, 0, 0], covs[:, 1, 1] = sd[:, 0] ** 2, sd[:, 1] ** 2
    covs[:, 0, 1] = covs[:, 1, 0] = rho * sd[:, 0] * sd[:, 1]
    return GaussianMixture(rng.uniform(0.1, 1.0, n), means, covs)


def _heavy_beside_the_line() -> GaussianMixture:
    """A heavy, tight component 1 m to the left of the segment (0, 0) -> (2, 0)."""
    return GaussianMixture(np.array([0.7, 0.3]), np.array([[1.0, 1.0], [3.0, -3.0]]),
                           np.stack([0.04 * np.eye(2), np.eye(2)]))


def _integral(ref: Reference, mixture: GaussianMixture, detector: DetectionModel,
              n: int = 1001) -> float:
    """J_LL along ``ref`` by the trapezoid rule on ``n`` points, from the detector itself."""
    t = np.linspace(ref.t_start_s, ref.t_end_s, n)
    poses = ref.sample(t)[:, :3]
    p = np.array([detector.expected_prob_mixture(x, S_X, mixture) for x in poses])
    return float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)))


def _simpson_bound(sol, mixture: GaussianMixture, detector: DetectionModel,
                   horizon_s: float, n_knots: int) -> float:
    """The module docstring's Simpson error bound, T h^4/960 (u/sigma)^4 sum of heights."""
    h = horizon_s / n_knots
    u = LIMITS.max_speed_m_s + LIMITS.max_turn_rate_rad_s * float(
        np.max(np.hypot(*detector.offsets.T)))
    eig_o = np.linalg.eigvalsh(detector.covs)[:, 0]
    eig_k = np.linalg.eigvalsh(mixture.covs + S_X)[:, 0]
    sigma = math.sqrt(eig_o.min() + eig_k.min())
    heights = np.sum(mixture.weights[:, None] * detector.weights[None] * np.sqrt(
        np.linalg.det(detector.covs)[None]
        / np.linalg.det(detector.covs[None] + mixture.covs[:, None] + S_X)))
    return horizon_s * h**4 / 960.0 * (u / sigma) ** 4 * float(heights)


@pytest.fixture(scope="module")
def ring() -> PathOptimizer:
    return PathOptimizer(PathParams(), LIMITS, RING)


def _solve(opt: PathOptimizer, **kw):
    args = dict(t0_s=0.0, start_pose=np.array([0.0, 0.0, 0.0]), start_cov_xy=S_X,
                goal_xy=np.array([2.0, 0.0]), time_to_go_s=3.0,
                mixture=_heavy_beside_the_line())
    args.update(kw)
    return opt.solve(**args)


def test_solution_meets_terminal_wheel_and_dynamics_constraints(ring: PathOptimizer) -> None:
    ring.reset()
    rng = np.random.default_rng(3)
    start, goal = np.array([-1.0, 0.5, 2.5]), np.array([0.2, -0.4])
    sol = ring.solve(t0_s=4.0, start_pose=start, start_cov_xy=S_X, goal_xy=goal,
                     time_to_go_s=2.0, mixture=_belief(rng, 64), arena_bounds_m=(-6, 6, -6, 6))
    assert sol.status == "solved" and sol.success, sol.solver_status
    xs, us = sol.knot_states, sol.knot_controls
    assert np.max(np.abs(xs[-1, :2] - goal)) <= 1e-6
    w = _wheels(us[:, 0], us[:, 1])
    assert np.all(np.abs(w) <= LIMITS.max_wheel_speed_rad_s + 1e-6)
    assert np.all(us[:, 0] >= -1e-6)  # forward only, for the Kanayama tracker
    # Knots follow the exact unicycle arcs.
    h = 2.0 / (xs.shape[0] - 1)
    nxt = unicycle_step(xs[:-1], us[:, 0], us[:, 1], h)
    assert np.max(np.abs(nxt[:, :2] - xs[1:, :2])) <= 1e-7
    assert np.max(np.abs(wrap_angle(nxt[:, 2] - xs[1:, 2]))) <= 1e-7
    # The reference spans [t0, t0 + T], starts at the start pose and ends at the goal.
    ref = sol.reference
    assert ref.t_start_s == 4.0 and ref.t_end_s == pytest.approx(6.0, abs=1e-12)
    assert np.allclose(np.diff(ref.times_s)[:-1], 0.1)
    assert np.allclose(ref.states[0, :3], [start[0], start[1], wrap_angle(start[2])],
                       atol=1e-12)
    assert np.max(np.abs(ref.states[-1, :2] - goal)) <= 1e-6
    # Every sample is wheel-feasible: |v| + |omega| L / 2 <= max speed.
    v, om = ref.states[:, 3], ref.states[:, 4]
    assert np.all(np.abs(v) + np.abs(om) * LIMITS.track_width_m / 2
                  <= LIMITS.max_speed_m_s * (1 + 1e-6))
    assert sol.n_components == 24 and sol.pruned_bound_s >= 0.0


@pytest.mark.parametrize("detector", [RING, pytest.param(CAMERA, marks=pytest.mark.slow)],
                         ids=["ring", "forward-camera"])
def test_objective_matches_independent_integral(detector: DetectionModel) -> None:
    opt = PathOptimizer(PathParams(), LIMITS, detector)
    rng = np.random.default_rng(11)
    mixture = _belief(rng, 12, half_size_m=2.5)  # fewer than max_components: nothing pruned
    sol = opt.solve(t0_s=0.0, start_pose=np.array([-0.5, 0.3, 1.0]), start_cov_xy=S_X,
                    goal_xy=np.array([0.6, -0.2]), time_to_go_s=2.0, mixture=mixture,
                    mixture_scale=1.7, dt_out_s=0.002)
    assert sol.success, sol.solver_status
    assert sol.pruned_bound_s == 0.0
    reference_j = 1.7 * _integral(sol.reference, mixture, detector)
    bound = 1.7 * _simpson_bound(sol, mixture, detector, 2.0, 20)
    # 1001-point trapezoid and 2 ms linear interpolation of the reference: both ~1e-7 s.
    assert abs(sol.objective - reference_j) <= bound + 1e-6 * reference_j
    assert sol.objective > 0.0


def test_pruning_drops_at_most_its_bound(ring: PathOptimizer) -> None:
    ring.reset()
    mixture = _belief(np.random.default_rng(5), 64)
    sol = ring.solve(t0_s=0.0, start_pose=np.array([1.0, 1.0, 0.0]), start_cov_xy=S_X,
                     goal_xy=np.array([2.0, 1.5]), time_to_go_s=2.0, mixture=mixture,
                     dt_out_s=0.002)
    assert sol.success and sol.n_components == 24
    full = _integral(sol.reference, mixture, RING)
    quad = _simpson_bound(sol, mixture, RING, 2.0, 20) + 1e-6 * full
    assert -quad <= full - sol.objective <= sol.pruned_bound_s + quad
    assert full - sol.objective < 0.05 * full  # the kept components carry the objective


def test_path_bends_towards_a_heavy_component(ring: PathOptimizer) -> None:
    ring.reset()
    mixture = _heavy_beside_the_line()
    sol = _solve(ring, dt_out_s=0.01)
    assert sol.success
    assert sol.knot_states[:, 1].max() > 0.5  # it leaves the line towards (1, 1)
    t = np.linspace(0.0, 3.0, 301)
    straight = Reference(times_s=t, states=np.column_stack(
        [2.0 * t / 3.0, 0 * t, 0 * t, np.full_like(t, 2.0 / 3.0), 0 * t]))
    j_straight = _integral(straight, mixture, RING)
    assert sol.objective > 1.5 * j_straight
    assert _integral(sol.reference, mixture, RING) > 1.5 * j_straight


def test_reference_is_trackable() -> None:
    """A kinematic robot under the Kanayama tracker (50 Hz, wheel saturation) stays on it."""
    opt = PathOptimizer(PathParams(), LIMITS, RING)
    sol = _solve(opt, dt_out_s=0.1)
    tracker = KanayamaTracker()
    pose = sol.reference.states[0, :3].copy()
    worst = 0.0
    for t in np.arange(0.0, 3.0, 0.02):
        ref = sol.reference.sample(t)
        w = tracker.wheel_command(pose[None], ref[None], LIMITS)[0]
        v = 0.5 * LIMITS.wheel_radius_m * (w[0] + w[1])
        om = LIMITS.wheel_radius_m * (w[1] - w[0]) / LIMITS.track_width_m
        pose = unicycle_step(pose, v, om, 0.02)
        worst = max(worst, float(np.hypot(*(pose[:2] - sol.reference.sample(t + 0.02)[:2]))))
    assert worst < 0.02
    assert np.hypot(*(pose[:2] - [2.0, 0.0])) < 0.02


def test_warm_start_reduces_iterations() -> None:
    warm = PathOptimizer(PathParams(), LIMITS, RING)
    cold = PathOptimizer(PathParams(), LIMITS, RING)
    first = _solve(warm)
    assert first.success and not first.warm_started
    pose = first.reference.sample(0.1)[:3] + np.array([0.002, -0.001, 0.003])
    shifted = dict(t0_s=0.1, start_pose=pose, time_to_go_s=2.9)
    w = _solve(warm, **shifted)
    c = _solve(cold, **shifted)
    assert w.success and c.success
    assert w.warm_started and not c.warm_started
    assert w.iterations < c.iterations
    assert w.objective == pytest.approx(c.objective, rel=1e-4)
    assert warm.stats.warm_starts == 1


def test_forced_failure_falls_back_to_a_feasible_reference() -> None:
    opt = PathOptimizer(PathParams(), LIMITS, RING)
    straight = _solve(opt, force_failure=True)
    assert straight.status == "fallback_straight" and not straight.success
    assert straight.solver_status == "forced" and straight.iterations == 0
    ref = straight.reference
    assert ref.t_start_s == 0.0 and ref.t_end_s == pytest.approx(3.0)
    assert np.allclose(ref.states[0, :3], 0.0)
    assert np.max(np.abs(ref.states[-1, :2] - [2.0, 0.0])) <= 1e-9
    assert np.all(np.abs(_wheels(ref.states[:, 3], ref.states[:, 4]))
                  <= LIMITS.max_wheel_speed_rad_s + 1e-9)
    assert math.isfinite(straight.objective)
    # After a good solve, a failure on the continuation reuses the rest of that plan.
    good = _solve(opt)
    again = _solve(opt, t0_s=0.5, start_pose=good.reference.sample(0.5)[:3],
                   time_to_go_s=2.5, force_failure=True)
    assert again.status == "fallback_previous" and not again.success
    assert again.reference.t_start_s == 0.5 and again.reference.t_end_s == pytest.approx(3.0)
    assert np.allclose(again.reference.states[:, :2],
                       good.reference.sample(again.reference.times_s)[:, :2], atol=1e-9)
    assert opt.stats.as_dict() == {
        "solves": 3, "successes": 1, "failures": 2, "forced_failures": 2, "relaxed": 0,
        "retargeted": 0, "keepout_dropped": 0, "limits_dropped": 0, "warm_starts": 0,
        "rti_steps": 0, "rti_fallbacks": 0,
        "fallback_previous": 1, "fallback_straight": 1}


def test_unreachable_goal_ends_at_the_closest_reachable_point() -> None:
    """Out of reach, the L1 terminal penalty gives the closest reachable end point."""
    opt = PathOptimizer(PathParams(), LIMITS, RING)
    goal = np.array([-9.0, 4.0])
    sol = _solve(opt, goal_xy=goal, time_to_go_s=2.0)
    assert sol.status == "retargeted" and not sol.success
    assert opt.stats.retargeted == 1 and opt.stats.failures == 0
    ref = sol.reference
    # IPOPT meets bounds to its tolerance; _feasible accepts 10 x constraint_tolerance_m.
    assert np.all(np.abs(_wheels(ref.states[:, 3], ref.states[:, 4]))
                  <= LIMITS.max_wheel_speed_rad_s + 1e-6)
    # The start pose faces +x, away from the goal. The end point can be at most v_max T
    # closer than the start; turn-then-drive gets 1.50 m closer, this solve 1.46 m (its
    # regulariser and J_LL trade against the 100 s/m penalty), so more than 1 m is asserted.
    start_gap = float(np.hypot(9.0, 4.0))
    miss = float(np.hypot(*(sol.knot_states[-1, :2] - goal)))
    assert start_gap - LIMITS.max_speed_m_s * 2.0 - 1e-6 <= miss < start_gap - 1.0
    # The next call keeps the same goal, so it continues the plan (warm start).
    nxt = _solve(opt, t0_s=0.1, start_pose=ref.sample(0.1)[:3], goal_xy=goal, time_to_go_s=1.9)
    assert nxt.warm_started and nxt.status == "retargeted"


def test_multistart_keeps_the_better_local_optimum() -> None:
    """A guess through the off-line component never ends worse than the straight guess."""
    rng = np.random.default_rng(11)
    for trial in range(6):
        mixture = _belief(rng, 30)
        start = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi)])
        goal = start[:2] + rng.uniform(-1.5, 1.5, 2)
        res = {}
        for multi in (False, True):
            opt = PathOptimizer(PathParams(multistart=multi), LIMITS, RING)
            res[multi] = opt.solve(t0_s=0.0, start_pose=start, start_cov_xy=S_X, goal_xy=goal,
                                   time_to_go_s=2.5, mixture=mixture)
        assert res[True].success, trial
        if res[False].success:
            # The objectives differ by the regulariser only (<= 1e-3 s here), hence the slack.
            assert res[True].objective >= res[False].objective - 1e-3, trial


def test_keepout_disc_is_respected_at_every_knot() -> None:
    """A moving body placed on the free path: every knot stays out of its disc."""
    free = _solve(PathOptimizer(PathParams(), LIMITS, RING), time_to_go_s=3.0)
    n = free.knot_states.shape[0] - 1
    t = np.arange(n + 1) * 3.0 / n
    # The body is on the free path's middle knot at t = 1.5 s, moving at 0.2 m/s.
    velocity = np.array([0.0, 0.2])
    at_t0 = free.knot_states[n // 2, :2] - 1.5 * velocity
    body = np.array([*at_t0, *velocity, 0.4])
    sol = _solve(PathOptimizer(PathParams(), LIMITS, RING), keepout=body[None],
                 time_to_go_s=3.0)
    assert sol.status in ("solved", "relaxed")
    centre = at_t0 + t[:, None] * velocity
    assert np.min(np.hypot(*(free.knot_states[:, :2] - centre).T)) < 1e-9
    assert np.all(np.hypot(*(sol.knot_states[1:, :2] - centre[1:]).T) >= 0.4 - 1e-6)


def test_infeasible_keepout_is_dropped_not_failed() -> None:
    """An OI driving head-on at a robot that cannot reverse: plan without the keep-out."""
    opt = PathOptimizer(PathParams(), LIMITS, RING)
    body = np.array([0.45, 0.0, -0.5, 0.0, 0.4])  # 0.45 m ahead, closing at 0.5 m/s
    sol = _solve(opt, keepout=body[None], time_to_go_s=2.0)
    assert opt.stats.keepout_dropped == 1
    assert sol.status in ("solved", "relaxed") and opt.stats.failures == 0


def test_goal_just_out_of_reach_is_relaxed() -> None:
    opt = PathOptimizer(PathParams(), LIMITS, RING)
    sol = _solve(opt, goal_xy=np.array([2.01, 0.0]), time_to_go_s=2.0)
    assert sol.status == "relaxed" and not sol.success
    miss = np.hypot(*(sol.knot_states[-1, :2] - [2.01, 0.0]))
    assert 0.005 < miss < 0.02
    assert np.all(np.abs(_wheels(sol.knot_controls[:, 0], sol.knot_controls[:, 1]))
                  <= LIMITS.max_wheel_speed_rad_s + 1e-6)
    assert opt.stats.relaxed == 1 and opt.stats.failures == 0


def test_arena_bounds_keep_interior_knots_inside() -> None:
    opt = PathOptimizer(PathParams(arena_margin_m=0.3), LIMITS, RING)
    # The heavy component sits outside the box y <= 0.5: the path must stay below 0.2 m.
    sol = _solve(opt, arena_bounds_m=(-6.0, 6.0, -6.0, 0.5))
    assert sol.success
    assert sol.knot_states[:, 1].max() <= 0.2 + 1e-6


@settings(max_examples=12, deadline=None)
@given(x=st.floats(-5.0, 5.0), y=st.floats(-5.0, 5.0), theta=st.floats(-3.2, 3.2),
       bearing=st.floats(-3.2, 3.2), dist=st.floats(0.0, 2.5),
       horizon=st.floats(0.1, 2.0), seed=st.integers(0, 1000))
def test_any_call_returns_a_wheel_feasible_reference(ring: PathOptimizer, x: float, y: float,
                                                     theta: float, bearing: float,
                                                     dist: float, horizon: float,
                                                     seed: int) -> None:
    """Reachable or not, every call returns a reference over [t0, t0 + T] within the limits."""
    ring.reset()
    start = np.array([x, y, theta])
    goal = start[:2] + dist * np.array([math.cos(bearing), math.sin(bearing)])
    sol = ring.solve(t0_s=1.0, start_pose=start, start_cov_xy=S_X, goal_xy=goal,
                     time_to_go_s=horizon, mixture=_belief(np.random.default_rng(seed), 30))
    ref = sol.reference
    assert ref.t_start_s == 1.0 and ref.t_end_s == pytest.approx(1.0 + horizon, abs=1e-12)
    assert np.all(np.abs(_wheels(ref.states[:, 3], ref.states[:, 4]))
                  <= LIMITS.max_wheel_speed_rad_s + 1e-6)
    assert np.allclose(ref.states[0, :2], start[:2], atol=1e-9)
    assert sol.success == (sol.status == "solved")
    if sol.success:
        assert np.max(np.abs(ref.states[-1, :2] - goal)) <= 1e-6
    if dist > LIMITS.max_speed_m_s * horizon + 0.05:
        assert sol.status in ("retargeted", "fallback_straight")


def test_same_inputs_give_identical_outputs() -> None:
    rng = np.random.default_rng(8)
    mixture = _belief(rng, 40)
    outs = []
    for _ in range(2):
        opt = PathOptimizer(PathParams(), LIMITS, RING)
        a = opt.solve(t0_s=1.0, start_pose=np.array([0.5, -1.0, -2.0]), start_cov_xy=S_X,
                      goal_xy=np.array([1.5, 0.0]), time_to_go_s=2.0, mixture=mixture)
        b = opt.solve(t0_s=1.1, start_pose=a.reference.sample(1.1)[:3], start_cov_xy=S_X,
                      goal_xy=np.array([1.5, 0.0]), time_to_go_s=1.9, mixture=mixture)
        outs.append((a, b))
    for x, y in zip(outs[0], outs[1], strict=True):
        assert np.array_equal(x.reference.times_s, y.reference.times_s)
        assert np.array_equal(x.reference.states, y.reference.states)
        assert (x.objective, x.iterations, x.status) == (y.objective, y.iterations, y.status)


@pytest.mark.parametrize("detector", [RING, pytest.param(CAMERA, marks=pytest.mark.slow)],
                         ids=["ring", "forward-camera"])
def test_closed_form_derivatives_match_finite_differences(detector: DetectionModel) -> None:
    """The hand-assembled gradient and Hessian given to IPOPT are the true ones."""
    opt = PathOptimizer(PathParams(n_knots=4, max_components=5), LIMITS, detector)
    rng = np.random.default_rng(2)
    mixture = _belief(rng, 5, half_size_m=1.5)
    start, goal = np.array([0.1, 0.2, 0.3]), np.array([0.5, 0.5])
    cols, _, _ = opt._prune(start, goal, 2.0, S_X, mixture, 1.3)
    # Two active keep-out discs, so their constraint Hessians are checked too.
    bodies = np.array([[0.6, 0.1, 0.2, -0.1, 0.3], [-0.2, 0.6, 0.0, 0.3, 0.4]])
    keep = opt._keepout_params(start, 2.0, bodies)
    assert np.all(keep.reshape(-1, 5)[:, 4] > 0)
    par = np.concatenate([[0.4], goal, start, cols.ravel(order="F"), keep])
    solver = opt._solver_cold
    f, grad_f = solver.get_function("nlp_f"), solver.get_function("nlp_grad_f")
    hess_l, jac_g = solver.get_function("nlp_hess_l"), solver.get_function("nlp_jac_g")
    w = np.concatenate([rng.normal(scale=0.5, size=opt._nw - 4), rng.uniform(size=4)])
    lam = rng.normal(size=opt._ng)
    eps, eye = 1e-6, np.eye(opt._nw)
    fd = np.array([(float(f(w + eps * e, par)) - float(f(w - eps * e, par))) / (2 * eps)
                   for e in eye])
    g = np.asarray(grad_f(w, par)[1]).ravel()
    assert np.max(np.abs(g - fd)) <= 1e-7 * max(1.0, np.abs(fd).max())

    def grad_l(x: np.ndarray) -> np.ndarray:
        return (np.asarray(grad_f(x, par)[1]).ravel()
                + np.asarray(jac_g(x, par)[1]).T @ lam)

    fd_h = np.array([(grad_l(w + eps * e) - grad_l(w - eps * e)) / (2 * eps) for e in eye])
    h = np.asarray(hess_l(w, par, 1.0, lam).full())
    h = h + np.triu(h, 1).T
    assert np.max(np.abs(h - fd_h)) <= 1e-6 * max(1.0, np.abs(fd_h).max())
    # The integrand at a pose is the detector's own closed form (scaled).
    pose = np.array([0.3, -0.1, 0.7])
    p = float(opt._prob_fb(np.tile(pose, (opt._n_fb, 1)), par)[0])
    assert p == pytest.approx(1.3 * detector.expected_prob_mixture(pose, S_X, mixture),
                              rel=1e-12)


def test_bad_inputs_raise_value_errors(ring: PathOptimizer) -> None:
    with pytest.raises(ValueError, match="time_to_go_s"):
        _solve(ring, time_to_go_s=0.0)
    with pytest.raises(ValueError, match="start_pose"):
        _solve(ring, start_pose=np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="n_knots"):
        PathParams(n_knots=1)
    with pytest.raises(ValueError, match="solver"):
        PathParams(solver="snopt")  # type: ignore[arg-type]


ACCEL_RAD_S2 = 2.8 / LIMITS.wheel_radius_m  # the robot model's torque-limited 2.8 m/s^2


def _wheel_steps(sol, start_rates: np.ndarray, horizon_s: float) -> np.ndarray:
    """|w_k - w_{k-1}| / h per stage and wheel, with w_{-1} the start rates, rad/s^2."""
    w = _wheels(sol.knot_controls[:, 0], sol.knot_controls[:, 1])
    h = horizon_s / sol.knot_controls.shape[0]
    return np.abs(np.diff(np.vstack([start_rates, w]), axis=0)) / h


def test_acceleration_limit_bounds_every_stage_from_the_measured_rates() -> None:
    """From rest towards a goal 1.8 m away in 2 s: the kinematic plan jumps to speed."""
    goal, horizon = np.array([1.8, 0.0]), 2.0
    rest = np.zeros(2)
    free = _solve(PathOptimizer(PathParams(), LIMITS, RING), goal_xy=goal,
                  time_to_go_s=horizon)
    limited_opt = PathOptimizer(PathParams(wheel_accel_max_rad_s2=ACCEL_RAD_S2), LIMITS, RING)
    limited = _solve(limited_opt, goal_xy=goal, time_to_go_s=horizon,
                     start_wheel_rates_rad_s=rest)
    # The check can fail: the unlimited plan breaks the bound on its first stage.
    assert _wheel_steps(free, rest, horizon)[0].max() > 2 * ACCEL_RAD_S2
    assert limited.status in ("solved", "relaxed"), limited.solver_status
    assert _wheel_steps(limited, rest, horizon).max() <= ACCEL_RAD_S2 * (1 + 1e-6)
    # Still a unicycle path that meets its goal and wheel bounds.
    assert np.hypot(*(limited.knot_states[-1, :2] - goal)) <= 0.05
    w = _wheels(limited.knot_controls[:, 0], limited.knot_controls[:, 1])
    assert np.all(np.abs(w) <= LIMITS.max_wheel_speed_rad_s + 1e-6)


def test_acceleration_limit_continues_from_a_moving_start() -> None:
    """Driving at 0.8 m/s, the first stage may not stop the robot; warm calls hold too."""
    opt = PathOptimizer(PathParams(wheel_accel_max_rad_s2=ACCEL_RAD_S2), LIMITS, RING)
    cruise = np.full(2, 0.8 / LIMITS.wheel_radius_m)
    goal = np.array([1.2, 0.4])
    for k, ttg in enumerate((2.0, 1.9, 1.8)):
        sol = _solve(opt, t0_s=0.1 * k, goal_xy=goal, time_to_go_s=ttg,
                     start_wheel_rates_rad_s=cruise)
        assert sol.status in ("solved", "relaxed", "retargeted"), sol.solver_status
        assert sol.warm_started == (k > 0)
        assert _wheel_steps(sol, cruise, ttg).max() <= ACCEL_RAD_S2 * (1 + 1e-6)
        cruise = _wheels(*sol.knot_controls[0])  # the robot flew the first stage


def test_acceleration_limit_off_leaves_the_problem_unchanged() -> None:
    """Without a limit the NLP has no extra rows, and unknown rates leave stage 0 free."""
    plain = PathOptimizer(PathParams(), LIMITS, RING)
    limited = PathOptimizer(PathParams(wheel_accel_max_rad_s2=ACCEL_RAD_S2), LIMITS, RING)
    n = PathParams().n_knots
    assert limited._ng - plain._ng == 2 * n
    ignored = _solve(plain, start_wheel_rates_rad_s=np.zeros(2))
    again = _solve(PathOptimizer(PathParams(), LIMITS, RING))
    assert np.array_equal(ignored.knot_controls, again.knot_controls)
    free_start = _solve(limited, goal_xy=np.array([1.8, 0.0]), time_to_go_s=2.0)
    assert free_start.status in ("solved", "relaxed")
    with pytest.raises(ValueError, match="wheel_accel_max_rad_s2"):
        PathParams(wheel_accel_max_rad_s2=0.0)
    with pytest.raises(ValueError, match="start_wheel_rates_rad_s"):
        _solve(limited, start_wheel_rates_rad_s=np.array([np.nan, 0.0]))


def test_acceleration_limit_arrives_able_to_stop_inside_the_margin() -> None:
    """At 2.5 m/s, a goal 2 cm inside the 0.3 m wall margin: the last stage can brake in 2 cm.

    Without it a plan ends at the goal at speed, and the next horizon, held to the
    same limit, cannot stop before the wall (study 1 at 2.3 m/s, seed 7: 2.2 m/s
    into the east wall at a horizon's end, docs/studies.md). At 1 m/s a stop fits in
    the margin and the bound is off.
    """
    fast = DiffDriveLimits(wheel_radius_m=0.05, track_width_m=0.3, max_wheel_speed_rad_s=50.0)
    start, goal = np.array([3.18, 0.0, 0.0]), np.array([5.68, 0.0])
    rest = np.zeros(2)
    w_end = np.sqrt(2.0 * ACCEL_RAD_S2 * 0.02 / fast.wheel_radius_m)
    limited = PathParams(wheel_accel_max_rad_s2=ACCEL_RAD_S2)
    free = _solve(PathOptimizer(limited, fast, RING), start_pose=start, goal_xy=goal,
                  time_to_go_s=2.0, start_wheel_rates_rad_s=rest)
    assert np.abs(_wheels(*free.knot_controls[-1])).max() > 1.5 * w_end  # the check can fail
    opt = PathOptimizer(limited, fast, RING)
    sol = _solve(opt, start_pose=start, goal_xy=goal, time_to_go_s=2.0,
                 arena_bounds_m=(-6, 6, -6, 6), start_wheel_rates_rad_s=rest)
    assert sol.status in ("solved", "relaxed"), sol.solver_status
    assert opt.stats.limits_dropped == 0
    assert np.abs(_wheels(*sol.knot_controls[-1])).max() <= w_end * (1 + 1e-6)
    assert np.hypot(*(sol.knot_states[-1, :2] - goal)) <= 0.05
    # At 1 m/s (a stop takes 0.18 m of the 0.3 m margin) the terminal speed stays free.
    slow = _solve(PathOptimizer(limited, LIMITS, RING), start_pose=np.array([3.88, 0.0, 0.0]),
                  goal_xy=goal, time_to_go_s=2.0, arena_bounds_m=(-6, 6, -6, 6),
                  start_wheel_rates_rad_s=rest)
    assert np.abs(_wheels(*slow.knot_controls[-1])).max() > 1.5 * w_end


def test_limits_that_cannot_be_met_are_dropped_not_failed() -> None:
    """0.9 m/s straight at the arena margin 5 cm ahead: it cannot brake within 2.8 m/s^2."""
    opt = PathOptimizer(PathParams(wheel_accel_max_rad_s2=ACCEL_RAD_S2), LIMITS, RING)
    cruise = np.full(2, 0.9 / LIMITS.wheel_radius_m)
    sol = _solve(opt, start_pose=np.array([5.65, 0.0, 0.0]), goal_xy=np.array([4.5, 0.0]),
                 time_to_go_s=2.0, arena_bounds_m=(-6, 6, -6, 6),
                 start_wheel_rates_rad_s=cruise)
    assert opt.stats.limits_dropped == 1 and opt.stats.failures == 0
    assert sol.status in ("solved", "relaxed", "retargeted"), sol.solver_status
    assert np.all(sol.knot_states[1:-1, 0] <= 5.7 + 1e-6)  # the margin still holds
    # The same start at 0.3 m/s can brake in time: the limits stay.
    slow = PathOptimizer(PathParams(wheel_accel_max_rad_s2=ACCEL_RAD_S2), LIMITS, RING)
    _solve(slow, start_pose=np.array([5.65, 0.0, 0.0]), goal_xy=np.array([4.5, 0.0]),
           time_to_go_s=2.0, arena_bounds_m=(-6, 6, -6, 6),
           start_wheel_rates_rad_s=np.full(2, 0.3 / LIMITS.wheel_radius_m))
    assert slow.stats.limits_dropped == 0 and slow.stats.failures == 0
