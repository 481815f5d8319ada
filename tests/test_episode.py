"""End to end: an episode runs, repeats bit for bit for a seed, and the CLI writes its files."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from jet_mj.cli import main
from jet_mj.episode import run_episode
from jet_mj.metrics import METRIC_NAMES, WALL_STAGES, deterministic_part, wall_breakdown
from jet_mj.scenario import load_scenario, scenario_from_dict


def _short(name: str, seed: int, duration: float = 2.0, planner: str = "jet"):
    return load_scenario(name, [f"seed={seed}", f"duration_s={duration}",
                                f'planner.name="{planner}"'])


def test_same_seed_same_trajectories_and_metrics() -> None:
    a = run_episode(_short("paper-multi", 7))
    b = run_episode(_short("paper-multi", 7))
    assert np.array_equal(a.robot_poses, b.robot_poses)
    assert np.array_equal(a.target_states, b.target_states)
    assert deterministic_part(a.metrics) == deterministic_part(b.metrics)


def test_wall_time_is_split_into_stages_that_sum_to_it() -> None:
    m = run_episode(_short("paper-multi", 0, 1.0)).metrics
    stages = {k: m[f"wall_{k}_s"] for k in WALL_STAGES}
    # "other" is the remainder of wall_time_s: non-negative only if the stages are disjoint.
    assert all(v >= 0.0 for v in stages.values()), stages
    assert all(stages[k] > 0.0 for k in ("sensing", "estimation", "planning", "control",
                                         "physics")), stages
    assert stages["recorders"] == 0.0  # none attached
    assert sum(stages.values()) == pytest.approx(m["wall_time_s"], rel=1e-9), stages
    line = wall_breakdown(m)  # "planning 73 %, estimation 13 %, ...", largest first
    parts = [p.rsplit(" ", 2) for p in line.split(", ")]
    assert all(name in WALL_STAGES and pct == "%" for name, _, pct in parts), line
    shares = [int(v) for _, v, _ in parts]
    assert shares == sorted(shares, reverse=True), line


def test_different_seed_different_run() -> None:
    a = run_episode(_short("paper-multi", 7))
    c = run_episode(_short("paper-multi", 8))
    # The OI start states are drawn from the seed, so they must differ.
    assert not np.array_equal(a.target_states, c.target_states)


@pytest.mark.parametrize("name", ["paper-single", "paper-multi"])
def test_bundled_scenarios_run_without_warnings(name: str) -> None:
    result = run_episode(_short(name, 0, duration=1.0, planner="placeholder"))
    assert result.metrics["mujoco_warnings"] == 0
    assert set(result.metrics) == set(METRIC_NAMES)
    assert np.all(np.isfinite(result.robot_poses))
    # The placeholder circle starts at the robot's pose with a speed ramp, so
    # the tracker stays close; 0.15 m is the controller's max-error budget.
    assert result.metrics["controller_max_error_m"] < 0.15


def test_cli_run_writes_outputs_and_resolved_scenario_repeats(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["run", "paper-multi", "--duration", "1", "--seed", "3", "--out", str(out),
                 "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "paper-multi" and metrics["seed"] == 3
    assert (out / "recording.rrd").stat().st_size > 0
    assert not list(out.glob(".*.tmp"))
    resolved = scenario_from_dict(tomllib.loads((out / "scenario.toml").read_text()))
    assert resolved.targets.states  # the drawn OI states were written out

    again = tmp_path / "again"
    assert main(["run", str(out / "scenario.toml"), "--out", str(again), "--quiet",
                 "--no-rerun"]) == 0
    metrics2 = json.loads((again / "metrics.json").read_text())
    assert deterministic_part(metrics2) == deterministic_part(metrics)
    assert not (again / "recording.rrd").exists()


def test_horizon_checks_split_by_the_role_at_t_minus_dt() -> None:
    """A check counts as hybrid when its robot was pursuing at the previous planning step."""
    from types import SimpleNamespace

    from jet_mj.metrics import EpisodeMetrics
    acc = EpisodeMetrics(n_robots=2, n_targets=2, dt_s=0.5, horizon_s=1.0,
                         initially_tracked=False)
    for tid, xy in ((7, [0.0, 0.0]), (8, [5.0, 5.0])):
        acc.confirmed(0.0, tid, np.array(xy), np.array([[0.0, 0.0], [5.0, 5.0]]))
    # Robot 0 tracks OI 0 (track 7) under the constraint, robot 1 pursues OI 1 (track 8).
    acc.plan(0.5, {0: 7, 1: 8}, 1.0, {}, ("tracking 7", "pursuit 8"))
    acc.horizon_step(2, {(0, 0), (1, 1)})       # both seen
    acc.plan(1.0, {0: 7, 1: 8}, 1.0, {}, ("tracking 7", "pursuit 8"))
    acc.horizon_step(4, {(0, 0)})               # the pursuer missed
    acc.plan(1.5, {0: 7, 1: 8}, 1.0, {}, ("tracking 7", "tracking 8"))
    acc.horizon_step(6, set())                  # both missed; robot 1 is constrained now
    m = acc.finish(header={"schema_version": 1, "scenario": "x", "seed": 0, "planner": "jet",
                           "duration_s": 3.0, "n_robots": 2, "n_targets": 2},
                   track_counters=SimpleNamespace(gated_out=0, confirmed=2, lost=0),
                   planner_summary={}, mujoco_warnings=0, wall_time_s=1.0)
    assert (m["horizon_checks"], m["horizon_detect_rate"]) == (6, 3 / 6)
    assert (m["horizon_checks_hybrid"], m["horizon_detect_rate_hybrid"]) == (2, 1 / 2)
    assert m["horizon_detect_rate_constrained"] == 2 / 4


def test_path_health_counters_come_from_the_planners_paths() -> None:
    """JetPlanner.summary sums its path optimisers' counters, and finish() reports them."""
    from types import SimpleNamespace

    from jet_mj.metrics import EpisodeMetrics
    from jet_mj.planning.jet import JetPlanner
    from jet_mj.scenario import load_scenario

    planner = JetPlanner(load_scenario("paper-multi"))
    for k, path in enumerate(planner.paths):
        path.stats.retargeted, path.stats.keepout_dropped, path.stats.limits_dropped = k, 1, k % 2
    n = len(planner.paths)
    summary = planner.summary()
    assert (summary["goal_retargets"], summary["keepout_dropped"], summary["limits_dropped"]) \
        == (n * (n - 1) / 2, n, n // 2)
    acc = EpisodeMetrics(n_robots=n, n_targets=1, dt_s=0.1, horizon_s=2.0,
                         initially_tracked=False)
    m = acc.finish(header={"schema_version": 1, "scenario": "x", "seed": 0, "planner": "jet",
                           "duration_s": 1.0, "n_robots": n, "n_targets": 1},
                   track_counters=SimpleNamespace(gated_out=0, confirmed=0, lost=0),
                   planner_summary=summary, mujoco_warnings=0, wall_time_s=1.0)
    assert (m["path_goal_retargets"], m["path_keepout_dropped"], m["path_limits_dropped"]) \
        == (n * (n - 1) // 2, n, n // 2)


def test_greedy_nbv_solves_its_nbv_every_step_without_failures() -> None:
    """greedy-nbv (T = dt) from paper-multi's start, robots 1 m apart.

    Before the separation relaxation (jet_mj.planning.nbv.required_separation)
    every one of its NBV solves was infeasible: 30 of 30 steps here fell back.
    """
    result = run_episode(_short("paper-multi", 0, duration=3.0, planner="greedy-nbv"))
    assert result.metrics["solver_failures"] == 0
    assert result.metrics["solver_solves"] >= 30 * (1 + 5)  # an NBV and 5 paths a step
