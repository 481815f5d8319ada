"""The benchmark (jet_mj.bench): a quick run writes a complete bench.json.

Timings are never asserted (the machine is shared); what is checked is that
every figure is there and finite (or null with a reason where an optional part
is missing), that the goals are reported, and that the DRAKE + SNOPT program
is the same problem as ours: its transcription reproduces our objective, and
at tight tolerances both solvers reach the same optimum. Ours is JET's default
path solver (real-time iterations); its IPOPT twin and the objective gap
between them are reported beside it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jet_mj.bench import (
    GOALS,
    NULLABLE_KEYS,
    REQUIRED_KEYS,
    DrakePathOCP,
    drake_status,
    format_table,
    run_bench,
)

DRAKE_OK, DRAKE_REASON = drake_status()
needs_drake = pytest.mark.skipif(
    not DRAKE_OK, reason=f"DRAKE comparison skipped: {DRAKE_REASON} "
    "(install the bench extra: pip install -e '.[bench]')")


def _get(d: dict, dotted: str):
    for part in dotted.split("."):
        d = d[part]
    return d


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict, tuple[bytes, str]]:
    """The quick bench's dict, its bench.json, and its figure (PNG head, SVG text)."""
    out = tmp_path_factory.mktemp("bench")
    said: list[str] = []
    bench = run_bench(out, quick=True, progress=said.append)
    # `jet-mj bench` prints these as it goes: every part says when it starts.
    for part in ("cycle", "path OCP", "belief", "episode", "montecarlo"):
        assert any(m.lower().startswith(part.lower()) for m in said), (part, said)
    on_disk = json.loads((out / "bench.json").read_text())
    leftovers = sorted(p.name for p in out.iterdir())
    assert leftovers == ["bench.json", "bench.png", "bench.svg"], \
        f"missing outputs or temporary files left behind: {leftovers}"
    figure = (out / "bench.png").read_bytes()[:8], (out / "bench.svg").read_text()
    return bench, on_disk, figure


def _finite(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@pytest.mark.slow
def test_quick_bench_has_every_required_key(quick: tuple) -> None:
    bench, on_disk, _ = quick
    assert on_disk == bench
    for key in REQUIRED_KEYS:
        value = _get(bench, key)
        if key in NULLABLE_KEYS and value is None:
            reason = bench["path_ocp"].get("reason")
            assert isinstance(reason, str) and reason, f"{key} is null without a reason"
            continue
        assert _finite(value), f"{key} = {value!r}"
    for key in ("date", "cpu"):
        assert isinstance(bench[key], str) and bench[key]
    for mod in ("python", "mujoco", "casadi", "numpy"):
        assert bench["versions"][mod], mod
    assert "drake" in bench["versions"]


@pytest.mark.slow
def test_quick_bench_draws_its_figure(quick: tuple) -> None:
    png_head, svg = quick[2]
    assert png_head == b"\x89PNG\r\n\x1a\n"
    assert svg.startswith("<?xml") and "<svg" in svg  # what it shows: tests/test_figures.py


@pytest.mark.slow
def test_quick_bench_covers_every_part(quick: tuple) -> None:
    bench, *_ = quick
    for n in (1, 5, 10, 20):
        for section in ("cycle", "step"):
            for stat in ("p50_ms", "p95_ms", "max_ms"):
                assert _finite(bench[section][f"n{n}"][stat]), (section, n, stat)
    assert _finite(bench["cycle"]["n20_over_n5"])
    for k in (16, 32, 64, 96):
        assert _finite(bench["belief"][f"k{k}"]["p50_ms"])
    ep = bench["episode"]
    for variant in ("rerun", "video"):
        rtf = ep[variant]["realtime_factor"]
        assert _finite(rtf) or (rtf is None and ep[variant]["reason"]), (variant, ep[variant])
    if _finite(ep["rerun"]["realtime_factor"]):
        assert _finite(ep["rerun"]["overhead_pct"])
    assert _finite(bench["montecarlo"]["speedup"])
    assert bench["montecarlo"]["worker_startup_s"] > 0
    assert bench["montecarlo"]["workers1"]["errors"] == 0
    assert bench["montecarlo"]["workers2"]["errors"] == 0


@pytest.mark.slow
def test_goals_are_reported_not_asserted(quick: tuple) -> None:
    bench, *_ = quick
    assert set(bench["goals"]) == set(GOALS)
    for name, goal in bench["goals"].items():
        assert goal["pass"] in (True, False, None), name
        if goal["value"] is not None:
            assert goal["pass"] is not None, name
    table = format_table(bench)
    assert "goals:" in table
    assert "planning step n=5" in table
    for goal in bench["goals"].values():
        assert goal["description"] in table


@pytest.mark.slow
@needs_drake
def test_drake_solves_the_same_problem(quick: tuple) -> None:
    po = quick[0]["path_ocp"]
    assert po["drake_available"] is True
    assert _finite(po["drake_snopt_median_ms"])
    # Our objective, re-evaluated by the independent NumPy transcription on the DRAKE side.
    assert po["transcription_check_max_rel"] <= 1e-9
    # Both sides at tight tolerances: the same optimum within 1e-4 relative.
    acc = po["accuracy"]
    assert acc["both_solved"] >= 1
    assert acc["tight_rel_diff_max"] <= 1e-4, acc
    assert po["objective_agree"] is True
    # The converged timed solves, at their own tolerances: the typical instance agrees
    # within 1e-4 (ours, the real-time iterations, are judged against IPOPT instead:
    # path_ocp.objective_gap).
    assert po["warm"]["ipopt_objective_rel_diff_median"] <= 1e-4, po["warm"]


@needs_drake
def test_drake_side_derivatives_match_finite_differences() -> None:
    from controllers import DiffDriveLimits
    from jet_mj.gaussians import GaussianMixture
    from jet_mj.planning.jet import JetParams
    from jet_mj.sensing.detector import DetectionModel

    limits = DiffDriveLimits(wheel_radius_m=0.05, track_width_m=0.3, max_wheel_speed_rad_s=20.0)
    ocp = DrakePathOCP(JetParams().path, limits, DetectionModel.preset("paper"))
    rng = np.random.default_rng(3)
    gm = GaussianMixture(rng.uniform(0.1, 1.0, 6), rng.uniform(-2, 2, (6, 2)),
                         np.repeat((0.5 * np.eye(2))[None], 6, axis=0))
    ocp.set_problem(start_pose=np.array([0.0, 0.0, 0.4]), start_cov_xy=0.01 * np.eye(2),
                    goal_xy=np.array([1.0, 0.7]), time_to_go_s=2.0, mixture=gm,
                    mixture_scale=1.0, arena_bounds_m=(-6.0, 6.0, -6.0, 6.0))
    x = ocp.cold_guess()[:5 * ocp.n + 3] + 0.05 * rng.standard_normal(5 * ocp.n + 3)
    _, grad = ocp._j_and_grad(x)
    _, jac = ocp._dyn_and_jac(x)
    eps = 1e-6
    eye = np.eye(x.size)
    grad_fd = np.array([(ocp._j_and_grad(x + eps * e)[0] - ocp._j_and_grad(x - eps * e)[0])
                        / (2 * eps) for e in eye])
    jac_fd = np.array([(ocp._dyn_and_jac(x + eps * e)[0] - ocp._dyn_and_jac(x - eps * e)[0])
                       / (2 * eps) for e in eye]).T
    assert np.allclose(grad, grad_fd, atol=1e-9, rtol=1e-6)
    assert np.allclose(jac, jac_fd, atol=1e-7, rtol=1e-6)


@pytest.mark.slow
def test_bench_checks_that_results_are_unchanged(quick: tuple) -> None:
    # The quick bench's 1 s episode runs the shipped default and repeats the reference
    # digest of its environment: plain, with Rerun, interpreted and pooled.
    from jet_mj.bench import REFERENCE_OVERRIDES, reference_digest

    ep = quick[0]["episode"]
    same = ep["results_unchanged"]
    checked = same["checked_digests"]
    assert ep["overrides"] == list(REFERENCE_OVERRIDES) == []  # the shipped default
    assert same["digests"] and all(d == same["interpreted_digest"] for d in same["digests"])
    assert same["compiled_equals_interpreted"] is True
    assert same["pooled_equals_serial"] is True  # the path solves in worker processes
    assert len(checked) == len(same["digests"]) + 2  # + the interpreted and the pooled run
    assert ep["interpreted"]["sim_s"] == ep["sim_s"]
    pooled = ep["path_workers"]
    assert pooled["workers"] == 2 and pooled["sim_s"] == ep["sim_s"]
    # And every timed path solve, replayed interpreted, gives the same plan bit for bit.
    interp = quick[0]["path_ocp"]["interpreted"]
    assert interp["count"] > 0 and interp["identical_plans"] == interp["count"]
    reference, difference = reference_digest(1.0)
    assert same["environment_difference"] == difference
    if reference is None:
        pytest.skip(f"no reference digest for this numerical environment: {difference} "
                    "(add one with `jet-mj run paper-multi --duration 1 --seed 0`, "
                    "jet_mj.bench.REFERENCE_DIGESTS)")
    assert same["reference_digest"] == reference
    assert all(d == reference for d in checked), checked
    assert same["same_as_reference"] is True


@pytest.mark.slow
def test_quick_bench_compares_rti_with_ipopt(quick: tuple) -> None:
    # Ours is JET's default (real-time iterations); its IPOPT twin solves the same calls.
    po = quick[0]["path_ocp"]
    assert po["problem"]["solver"] == "rti"
    for key in ("median_ms", "ipopt_median_ms", "ipopt_p95_ms", "rti_over_ipopt_median"):
        assert _finite(po[key]), (key, po[key])
    assert 0 < po["ipopt"]["count"] <= po["warm"]["count"]
    gap = po["objective_gap"]
    assert gap["floor_s"] > 0 and 0 < gap["count"] <= po["ipopt"]["count"]
    for stat in ("median", "p95", "max"):
        assert _finite(gap[stat]), (stat, gap)
    assert gap["median"] <= gap["p95"] <= gap["max"]
    rti = po["rti"]
    assert rti["steps"] + rti["fallbacks"] > 0
    assert rti["fallback_share"] == pytest.approx(
        rti["fallbacks"] / (rti["steps"] + rti["fallbacks"]))
    table = format_table(quick[0])
    for row in ("path OCP warm, ours (RTI)", "path OCP warm, IPOPT twin",
                "path OCP objective gap", "of which RTI steps"):
        assert row in table, row


def test_a_reference_digest_from_another_environment_is_reported_as_such() -> None:
    from jet_mj.bench import REFERENCE_DIGESTS, reference_digest

    made = next(r for r in REFERENCE_DIGESTS if r.duration_s == 1.0)
    assert reference_digest(1.0, made.environment) == (made.digest, None)
    newer = {**made.environment, "mujoco": "4.2.0"}
    digest, difference = reference_digest(1.0, newer)
    assert digest is None
    assert difference == f"made on mujoco {made.environment['mujoco']}, running mujoco 4.2.0"
    other_cpu = {**made.environment, "blas_core": "SkylakeX"}
    assert reference_digest(1.0, other_cpu)[1] == (
        f"made on blas_core {made.environment['blas_core']}, running blas_core SkylakeX")
    assert reference_digest(7.0, made.environment) == (None, None)


def test_the_reference_episode_is_the_shipped_default() -> None:
    # The 1 s reference episode, run as the bench runs it (paper-multi at its shipped
    # default, seed 0): its metrics digest is the reference of this environment.
    from jet_mj.bench import REFERENCE_DIGESTS, REFERENCE_OVERRIDES, reference_digest
    from jet_mj.episode import run_episode, spawn_rngs
    from jet_mj.scenario import load_scenario, resolve

    reference, difference = reference_digest(1.0)
    if reference is None:
        pytest.skip(f"no reference digest for this numerical environment: {difference}")
    entry = next(r for r in REFERENCE_DIGESTS if r.digest == reference)
    assert entry.reference_code_digest is None  # this code's own episode
    s = load_scenario("paper-multi", ["duration_s=1.0", *REFERENCE_OVERRIDES])
    assert s.planner.path_solver == "rti"
    metrics = run_episode(resolve(s, spawn_rngs(s.seed)["scenario"])).metrics
    assert metrics["digest"] == reference
