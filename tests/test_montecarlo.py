"""Monte Carlo sweeps: seeding, resumption after damage, summary statistics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from jet_mj.cli import main
from jet_mj.experiments.comparison import COMPARISON_MD, COMPARISON_PNG, write_comparison
from jet_mj.experiments.montecarlo import (
    bootstrap_mean_interval,
    child_seeds,
    run_montecarlo,
    wilson_interval,
)
from jet_mj.experiments.run_lines import read_runs
from jet_mj.metrics import deterministic_part
from jet_mj.scenario import ScenarioError

QUICK = ["duration_s=0.5"]


def test_child_seeds_are_stable_and_distinct() -> None:
    a, b = child_seeds(7, 10), child_seeds(7, 12)
    assert a == b[:10]  # adding runs never changes the earlier ones
    assert len(set(b)) == 12
    assert child_seeds(8, 10) != a


def test_median_interval_with_runs_that_never_got_there() -> None:
    """A median whose resamples can be inf: the interval's end is inf, never NaN."""
    times = [5.0, 6.0, 7.0, 8.0, math.inf, math.inf]
    lo, hi = bootstrap_mean_interval(times, np.random.default_rng(0), statistic=np.median)
    assert 5.0 <= lo <= 7.5 and hi == math.inf
    lo, hi = bootstrap_mean_interval(times[:4], np.random.default_rng(0), statistic=np.median)
    assert 5.0 <= lo <= hi <= 8.0


def test_wilson_interval_known_value() -> None:
    lo, hi = wilson_interval(65, 100)
    # Wilson 95 % interval for 65/100 (textbook value 0.5525 .. 0.7364).
    assert abs(lo - 0.5525) < 5e-4 and abs(hi - 0.7364) < 5e-4


def test_sweep_resumes_after_a_damaged_line(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mc"
    first = run_montecarlo("paper-multi", runs=3, planners=["placeholder"], out_dir=out,
                           overrides=QUICK)
    assert first["planners"]["placeholder"]["runs"] == 3
    runs = out / "runs.jsonl"
    lines = runs.read_text().splitlines()
    original = {json.loads(x)["index"]: json.loads(x) for x in lines}
    # A crash mid-write leaves a truncated last line.
    runs.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2] + "\n")
    assert read_runs(runs).damaged == (3,)
    again = run_montecarlo("paper-multi", runs=3, planners=["placeholder"], out_dir=out,
                           overrides=QUICK)
    assert "damaged lines [3]" in capsys.readouterr().err
    assert again["resume"] == {"reused_runs": 2, "damaged_lines": [3]}
    state = read_runs(runs)
    assert state.damaged == () and len(state.done) == 3
    lost = ({0, 1, 2} - {json.loads(x)["index"] for x in lines[:-1]}).pop()
    redone = state.done[("placeholder", lost)]
    # The run done again gives the same metrics as the one whose line was damaged.
    assert deterministic_part(redone["metrics"]) == deterministic_part(
        original[lost]["metrics"])


def test_a_different_root_seed_does_not_mix_with_old_runs(tmp_path: Path) -> None:
    run_montecarlo("paper-multi", runs=1, planners=["placeholder"], out_dir=tmp_path,
                   overrides=QUICK)
    with pytest.raises(ScenarioError, match="seed"):
        run_montecarlo("paper-multi", runs=1, planners=["placeholder"], out_dir=tmp_path,
                       root_seed=5, overrides=QUICK)


def test_cli_montecarlo_and_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mc"
    assert main(["montecarlo", "paper-single", "--runs", "2", "--planner", "placeholder",
                 "--duration", "0.5", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["planners"]["placeholder"]["runs"] == 2
    capsys.readouterr()
    assert main(["montecarlo", "paper-single", "--runs", "2", "--planner", "jte",
                 "--out", str(out), "--quiet"]) == 2
    assert "planner.name" in capsys.readouterr().err


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _table_rows(md: str) -> dict[str, list[str]]:
    """planner -> its cells, from the markdown table's body rows."""
    rows = [line.strip("|").split(" | ") for line in md.splitlines() if line.startswith("| `")]
    return {cells[0].strip().strip("`"): [c.strip() for c in cells[1:]] for cells in rows}


def test_sweep_writes_the_comparison_table_and_chart(tmp_path: Path) -> None:
    out = tmp_path / "mc"
    planners = ["placeholder", "lawnmower"]
    run_montecarlo("paper-multi", runs=2, planners=planners, out_dir=out,
                   overrides=["duration_s=1"])
    summary = json.loads((out / "summary.json").read_text())
    md = (out / COMPARISON_MD).read_text()
    assert md.splitlines()[0] == "`paper-multi`, root seed 0, 2 runs per planner (1 s each)."
    assert "1 - alpha is 0.65" in md
    rows = _table_rows(md)
    assert sorted(rows) == sorted(planners)  # one row per planner
    for planner, cells in rows.items():
        s = summary["planners"][planner]
        runs, detect, tracked, found, losses, gospa, solver = cells
        assert runs == f"{s['runs'] - s['errors']} / {s['errors']}"
        assert detect.endswith(f"({s['horizon_checks']} checks)")
        lo, hi = s["all_tracked_at_end_ci95"]
        assert tracked == (f"{100 * s['all_tracked_at_end_fraction']:.0f} % "
                           f"[{100 * lo:.0f}, {100 * hi:.0f}]")
        assert found.startswith("not reached" if s["all_discovered_time_s_median"] is None
                                else f"{s['all_discovered_time_s_median']:g} s")
        lo, hi = s["track_loss_rate_per_min_ci95"]
        assert losses == f"{s['track_loss_rate_per_min_mean']:.2f} [{lo:.2f}, {hi:.2f}]"
        lo, hi = s["gospa_mean_m_ci95"]
        assert s["gospa_runs"] == 2
        assert gospa == f"{s['gospa_mean_m_mean']:.2f} [{lo:.2f}, {hi:.2f}]"
        assert solver == f"{100 * s['solver_failure_fraction']:.2f} % ({s['solver_solves']} solves)"
    png = (out / COMPARISON_PNG).read_bytes()
    assert len(png) > len(PNG_MAGIC) and png.startswith(PNG_MAGIC)
    # Resuming (every run reused) writes them again from the summary.
    (out / COMPARISON_MD).unlink()
    (out / COMPARISON_PNG).unlink()
    again = run_montecarlo("paper-multi", runs=2, planners=planners, out_dir=out,
                           overrides=["duration_s=1"])
    assert again["resume"]["reused_runs"] == 4
    assert (out / COMPARISON_MD).read_text() == md
    assert (out / COMPARISON_PNG).read_bytes().startswith(PNG_MAGIC)
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporaries


def test_comparison_formats_the_summary_numbers(tmp_path: Path) -> None:
    """README's number formats; a median past the sweep (null) reads "not reached"."""
    def row(rate: float | None, ci: list, checks: int, median: float | None,
            found: float) -> dict:
        return {"runs": 20, "errors": 1, "horizon_detect_rate": rate,
                "horizon_detect_rate_ci95": ci, "horizon_checks": checks,
                "all_tracked_at_end_fraction": 0.95, "all_tracked_at_end_ci95": [0.755, 0.991],
                "all_discovered_time_s_median": median, "all_discovered_fraction": found,
                "track_loss_rate_per_min_mean": 0.4512,
                "track_loss_rate_per_min_ci95": [0.2311, 0.7149],
                "solver_failure_fraction": 31 / 36988, "solver_solves": 36988}

    summary = {"scenario": "paper-multi", "root_seed": 3, "runs_per_planner": 20,
               "planners": {"jet": row(0.6094, [0.5781, 0.6402], 932, 20.75, 0.95),
                            "greedy-nbv": row(None, [None, None], 0, None, 0.625)}}
    md_path, png_path = write_comparison(summary, tmp_path, duration_s=40.0)
    md = md_path.read_text()
    # A summary without GOSPA (written before the tracking metrics): no GOSPA column.
    assert "GOSPA" not in md
    assert md.splitlines()[0] == "`paper-multi`, root seed 3, 20 runs per planner (40 s each)."
    assert "1 - alpha" not in md  # not known here: not quoted
    rows = _table_rows(md)
    assert rows["jet"] == ["19 / 1", "0.609 [0.578, 0.640] (932 checks)", "95 % [76, 99]",
                           "20.75 s (95 %)", "0.45 [0.23, 0.71]", "0.08 % (36988 solves)"]
    assert rows["greedy-nbv"][1:3] == ["n/a (0 checks)", "95 % [76, 99]"]
    assert rows["greedy-nbv"][3] == "not reached (62.5 %)"
    assert png_path.read_bytes().startswith(PNG_MAGIC)
    # With GOSPA: its column beside the loss rate, a planner without a value reads n/a.
    summary["planners"]["jet"].update(gospa_mean_m_mean=1.3216, gospa_mean_m_ci95=[1.1, 1.55])
    summary["planners"]["greedy-nbv"].update(gospa_mean_m_mean=None,
                                             gospa_mean_m_ci95=[None, None])
    md = write_comparison(summary, tmp_path, duration_s=40.0)[0].read_text()
    assert "bootstrap for the mean loss rate and the mean GOSPA)" in md
    rows = _table_rows(md)
    assert rows["jet"][4:] == ["0.45 [0.23, 0.71]", "1.32 [1.10, 1.55]", "0.08 % (36988 solves)"]
    assert rows["greedy-nbv"][5] == "n/a"


@pytest.fixture(scope="module")
def jet_sweep(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Issue acceptance sweep: 20 seeds of 40 s of JET on paper-multi, pooled."""
    out = tmp_path_factory.mktemp("jet-sweep")
    summary = run_montecarlo("paper-multi", runs=20, planners=["jet"], out_dir=out,
                             workers=2, overrides=["duration_s=40"])
    row = summary["planners"]["jet"]
    print(json.dumps(row, indent=1))
    return row


@pytest.mark.slow
def test_jet_closed_loop_detection_and_solvers(jet_sweep: dict) -> None:
    """Horizon detection >= 1 - alpha - 0.05, solver failures < 1 %, no exceptions."""
    assert jet_sweep["errors"] == 0
    assert jet_sweep["horizon_detect_rate"] >= 0.65 - 0.05
    assert jet_sweep["solver_failure_fraction"] < 0.01


@pytest.mark.slow
def test_jet_closed_loop_tracking_at_end(jet_sweep: dict) -> None:
    """Every OI tracked at the end in >= 90 % of runs."""
    assert jet_sweep["all_tracked_at_end_fraction"] >= 0.9


@pytest.mark.slow
def test_jet_closed_loop_discovery(jet_sweep: dict) -> None:
    """Median time to discover every OI <= 20 s.

    Measured on these seeds: 11.35 s (bootstrap 95 % interval of the median
    [9.30, 17.65] s) with the NBV look-ahead of paper-multi; 14.3 s without it.
    """
    assert jet_sweep["all_discovered_time_s_median"] is not None
    assert jet_sweep["all_discovered_time_s_median"] <= 20.0


def test_summary_splits_hybrid_pursuits_from_constrained_pairs() -> None:
    from jet_mj.experiments.montecarlo import hybrid_split
    runs = [{"horizon_detect_rate": 0.6, "horizon_checks": 10,
             "horizon_detect_rate_hybrid": 0.25, "horizon_checks_hybrid": 4},
            {"horizon_detect_rate": 0.75, "horizon_checks": 4,
             "horizon_detect_rate_hybrid": None, "horizon_checks_hybrid": 0}]
    split = hybrid_split(runs, hits=9, checks=14)
    assert split["horizon_checks_hybrid"] == 4
    assert split["horizon_detect_rate_hybrid"] == 0.25
    assert split["horizon_detect_rate_constrained"] == 8 / 10
    lo, hi = split["horizon_detect_rate_constrained_ci95"]
    assert lo < 0.8 < hi
    # Runs from before the split: no split at all rather than a partial one.
    assert hybrid_split([{"horizon_detect_rate": 0.5, "horizon_checks": 2}], 1, 2) == {}
