"""Path solves in worker processes (``path_workers``): the same plans, clear failures."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import DiffDriveLimits
from jet_mj.cli import main
from jet_mj.episode import run_episode
from jet_mj.metrics import metrics_digest
from jet_mj.planning.jet import JetPlanner
from jet_mj.planning.path import PathParams
from jet_mj.planning.path_pool import PathSolverPool, PathWorkerError
from jet_mj.scenario import load_scenario
from jet_mj.sensing.detector import DetectionModel


@pytest.mark.parametrize("workers", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_pooled_paths_give_the_serial_episode_bit_for_bit(workers: int) -> None:
    """Robot i's optimiser lives in one process all episode, so nothing may change.

    4 s of paper-multi: two horizons, a first detection and the retargets that
    come with it, so warm starts and fallbacks are exercised in the workers.
    """
    scenario = load_scenario("paper-multi", ["duration_s=4.0"])
    serial = run_episode(scenario)
    pooled = run_episode(scenario, path_workers=workers)
    assert metrics_digest(pooled.metrics) == metrics_digest(serial.metrics)
    np.testing.assert_array_equal(pooled.reference_positions, serial.reference_positions)
    np.testing.assert_array_equal(pooled.robot_poses, serial.robot_poses)
    assert serial.metrics["solver_solves"] > 100  # the solves happened, in both runs


def _pool(workers: int = 2) -> PathSolverPool:
    s = load_scenario("paper-multi")
    return PathSolverPool(PathParams(), DiffDriveLimits.from_robots_config(s.robots),
                          DetectionModel.from_config(s.sensor), n_robots=3, workers=workers)


def test_a_worker_error_names_its_cause_and_the_pool_stops() -> None:
    pool = _pool()
    assert sorted(pool.local) == [0, 2] and pool.workers == 2
    procs = list(pool.processes)
    bad = {"t0_s": 0.0, "start_pose": np.zeros(3), "start_cov_xy": np.eye(2),
           "goal_xy": np.array([np.nan, 0.0]), "time_to_go_s": 2.0, "mixture": None}
    with pytest.raises(PathWorkerError, match="ValueError"):
        pool.solve({1: bad})
    assert all(p.poll() is not None for p in procs)  # the pool stopped its workers
    pool.close()  # idempotent


def test_close_stops_the_workers() -> None:
    pool = _pool(3)
    procs = list(pool.processes)
    assert len(procs) == 2 and all(p.poll() is None for p in procs)
    pool.close()
    assert all(p.poll() == 0 for p in procs)


def test_path_workers_must_be_a_positive_integer(capsys: pytest.CaptureFixture[str]) -> None:
    s = load_scenario("paper-multi")
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="path_workers"):
            JetPlanner(s, path_workers=bad)
    assert main(["run", "paper-multi", "--path-workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--path-workers: 0 must be >= 1" in err[0], err
