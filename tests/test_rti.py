"""Real-time iterations for the path OCP (jet_mj.planning.rti, PathParams.solver = "rti").

A receding horizon like an episode's: one cold solve, then a call every 0.1 s from the
plan's own pose plus a few millimetres of noise, the goal and end time fixed. The RTI
optimiser and an IPOPT optimiser see the same calls.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controllers import DiffDriveLimits
from jet_mj.gaussians import GaussianMixture
from jet_mj.planning.path import PathOptimizer, PathParams
from jet_mj.sensing.detector import DetectionModel

LIMITS = DiffDriveLimits(wheel_radius_m=0.05, track_width_m=0.3, max_wheel_speed_rad_s=20.0)
RING = DetectionModel.preset("paper")
S_X = 0.05**2 * np.eye(2)
GOAL = np.array([1.6, 0.8])
HORIZON_S = 2.0


def _belief(seed: int, n: int = 12) -> GaussianMixture:
    rng = np.random.default_rng(seed)
    covs = np.stack([np.diag(rng.uniform(0.2, 1.0, 2)) for _ in range(n)])
    return GaussianMixture(rng.uniform(0.1, 1.0, n), rng.uniform(-3.0, 3.0, (n, 2)), covs)


def _calls(seed: int = 0, steps: int = 15) -> list[dict]:
    """The calls of one horizon, along an IPOPT plan (so both optimisers see the same)."""
    rng = np.random.default_rng(seed)
    mixture = _belief(seed)
    driver = PathOptimizer(PathParams(solver="ipopt"), LIMITS, RING)
    pose = np.array([0.0, 0.0, 0.3])
    calls = []
    for k in range(steps):
        t0 = 0.1 * k
        kw = dict(t0_s=t0, start_pose=pose, start_cov_xy=S_X, goal_xy=GOAL,
                  time_to_go_s=HORIZON_S - t0, mixture=mixture)
        calls.append(kw)
        sol = driver.solve(**kw)
        pose = sol.reference.sample(t0 + 0.1)[:3] + rng.normal(0.0, [0.003, 0.003, 0.009])
    return calls


def _run(params: PathParams, calls: list[dict]):
    opt = PathOptimizer(params, LIMITS, RING)
    return opt, [opt.solve(**kw) for kw in calls]


def test_rti_steps_follow_the_converged_optimum() -> None:
    calls = _calls()
    rti, rti_sols = _run(PathParams(), calls)
    _, ipopt_sols = _run(PathParams(solver="ipopt"), calls)
    assert rti.stats.rti_steps >= 10  # most continuation calls are real-time iterations
    assert rti.stats.rti_steps + rti.stats.rti_fallbacks == rti.stats.warm_starts
    assert rti.stats.failures == 0
    gaps = []
    for a, b in zip(rti_sols, ipopt_sols, strict=True):
        assert a.status in ("solved", "relaxed") and b.status in ("solved", "relaxed")
        gaps.append((b.objective - a.objective) / b.objective)
        end = a.reference.states[-1, :2]
        assert np.hypot(*(end - GOAL)) <= PathParams().relaxed_tolerance_m
    # The acceptance bound on recorded problems: at most 1 % below the optimum's J_LL at
    # the median, 5 % at the worst step (a deterministic horizon, no spread to allow for).
    assert np.median(gaps) <= 0.01 and max(gaps) <= 0.05


def test_accepted_steps_meet_the_kkt_thresholds() -> None:
    params = PathParams()
    _, sols = _run(params, _calls())
    tried = [s for s in sols if s.rti_residual is not None]
    assert len(tried) == len(sols) - 1  # every continuation tried real-time iterations
    for sol in tried:
        primal, dual = sol.rti_residual
        kept = primal <= params.rti_primal_tolerance_m and dual <= params.rti_dual_tolerance
        assert (sol.solver_status == "rti") == kept


def test_more_iterations_converge_to_the_kkt_point() -> None:
    """Full SQP steps from one warm start: eight take the KKT residual below IPOPT's
    constraint tolerance (the clipped Hessian makes the rate linear, not quadratic)."""
    calls = _calls(steps=3)
    residuals = {}
    for k in (1, 8):
        # Thresholds no step meets: every call runs all k iterations (then IPOPT), so
        # both optimisers see the same warm starts.
        params = PathParams(rti_iterations=k, rti_primal_tolerance_m=1e-300,
                            rti_dual_tolerance=1e-300)
        residuals[k] = _run(params, calls)[1][2].rti_residual
    assert residuals[8][0] <= PathParams().constraint_tolerance_m
    assert residuals[8][1] <= 1e-6
    assert residuals[8][0] <= residuals[1][0] and residuals[8][1] <= residuals[1][1]


def test_a_step_that_misses_the_thresholds_falls_back_to_ipopt_exactly() -> None:
    """With thresholds no step meets, every continuation is IPOPT's from the same warm
    start, so the plans are IPOPT's bit for bit, and every fallback is counted."""
    calls = _calls()
    never = PathParams(rti_dual_tolerance=1e-300, rti_primal_tolerance_m=1e-300)
    opt, sols = _run(never, calls)
    _, ref = _run(PathParams(solver="ipopt"), calls)
    assert opt.stats.rti_steps == 0
    assert opt.stats.rti_fallbacks == opt.stats.warm_starts == len(calls) - 1
    for a, b in zip(sols, ref, strict=True):
        assert np.array_equal(a.reference.states, b.reference.states)
        assert a.objective == b.objective


def test_a_new_keepout_disc_starts_from_ipopt() -> None:
    calls = _calls(steps=6)
    disc = np.array([[1.2, 1.5, 0.0, 0.0, 0.3]])
    opt = PathOptimizer(PathParams(), LIMITS, RING)
    statuses = []
    for k, kw in enumerate(calls):
        sol = opt.solve(**kw, keepout=disc if k >= 3 else None)
        statuses.append(sol.solver_status)
    assert statuses[3] != "rti"  # the disc appeared: the active set changed
    assert opt.stats.rti_fallbacks == 0  # that is not a fallback: RTI was not tried
    assert "rti" in statuses[1:3] and "rti" in statuses[4:]


def test_same_calls_give_identical_plans() -> None:
    calls = _calls()
    _, a = _run(PathParams(), calls)
    _, b = _run(PathParams(), calls)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.reference.states, y.reference.states)
        assert x.solver_status == y.solver_status


@pytest.mark.parametrize("field, value", [("rti_iterations", 0), ("rti_primal_tolerance_m", 0.0),
                                          ("rti_dual_tolerance", -1.0),
                                          ("rti_hessian_margin", float("nan")),
                                          ("solver", "sqp")])
def test_bad_rti_parameters_name_the_field(field: str, value) -> None:
    with pytest.raises(ValueError, match=f"PathParams.{field}"):
        replace(PathParams(), **{field: value})
