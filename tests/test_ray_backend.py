"""The Ray backend: same seeds, same per-run metrics as the process backend."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from jet_mj.cli import main
from jet_mj.experiments.montecarlo import run_montecarlo
from jet_mj.experiments.run_lines import RUNS_FILE, read_runs
from jet_mj.metrics import deterministic_part

# Long enough for detections, confirmations and JET's NBV + path solves.
SHORT = ["duration_s=5"]


def _import_ray():
    if os.environ.get("CI"):  # scripts/bootstrap installs the extra: missing is a failure
        import ray

        return ray
    return pytest.importorskip("ray", reason="the ray extra is not installed")


@pytest.mark.slow
def test_ray_backend_matches_the_process_backend(tmp_path: Path) -> None:
    ray = _import_ray()
    process = run_montecarlo("paper-multi", runs=2, planners=["jet"],
                             out_dir=tmp_path / "process", root_seed=3, workers=1,
                             overrides=SHORT)
    assert process["planners"]["jet"]["errors"] == 0
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = run_montecarlo("paper-multi", runs=2, planners=["jet"],
                                out_dir=tmp_path / "ray", root_seed=3, workers=2,
                                backend="ray", overrides=SHORT)
    finally:
        ray.shutdown()
    assert on_ray["planners"]["jet"]["errors"] == 0
    a = read_runs(tmp_path / "process" / RUNS_FILE).done
    b = read_runs(tmp_path / "ray" / RUNS_FILE).done
    assert sorted(a) == sorted(b) == [("jet", 0), ("jet", 1)]
    for key in a:
        assert a[key]["seed"] == b[key]["seed"]
        # Bit-identical: JSON floats round-trip exactly, so == on the parsed values.
        assert deterministic_part(a[key]["metrics"]) == deterministic_part(b[key]["metrics"])
    assert a[("jet", 0)]["metrics"]["solver_solves"] > 0  # the planner really ran


@pytest.mark.slow
def test_a_sweep_that_ends_early_cancels_its_ray_tasks() -> None:
    """On a Ray this process did not start (as a cluster), nothing shuts the tasks down:
    closing the map (what an interrupt does) cancels them and frees their CPUs at once."""
    ray = _import_ray()
    import time

    from jet_mj.experiments.montecarlo import RunSpec, _ray_map

    def spec(index: int, duration_s: float) -> RunSpec:
        return RunSpec(scenario="paper-multi", planner="jet", index=index, seed=index,
                       overrides=(f"duration_s={duration_s}",))

    # One short run, then runs of minutes: one of them runs, the other waits for a CPU.
    specs = [spec(0, 1.0), spec(1, 120.0), spec(2, 120.0)]
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        lines = _ray_map(specs, workers=2)
        first = next(lines)
        assert first["index"] == 0 and first["status"] == "ok", first
        lines.close()
        assert ray.is_initialized()  # not ours to shut down

        @ray.remote(num_cpus=2)
        def both_cpus() -> int:
            return 2

        tic = time.monotonic()
        # Both CPUs free: the long runs were cancelled, not left running for minutes.
        assert ray.get(both_cpus.remote(), timeout=60) == 2
        assert time.monotonic() - tic < 60
    finally:
        ray.shutdown()


def test_without_ray_the_backend_is_one_line_and_exit_2(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError, find_spec -> None
    code = main(["montecarlo", "paper-single", "--runs", "1", "--planner", "placeholder",
                 "--duration", "0.5", "--backend", "ray", "--out", str(tmp_path / "mc"),
                 "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "--backend ray" in err and "[ray]" in err
    assert not (tmp_path / "mc" / RUNS_FILE).exists()  # nothing ran


def test_ray_address_needs_the_ray_backend(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["montecarlo", "paper-single", "--runs", "1", "--planner", "placeholder",
                 "--ray-address", "auto", "--out", str(tmp_path / "mc"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--ray-address" in err
