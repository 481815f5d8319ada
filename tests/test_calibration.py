"""`jet-mj calibrate`: nominal 1 - alpha against the pooled horizon detection rate."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import jet_mj.experiments.calibration as calibration
from jet_mj.cli import main
from jet_mj.experiments.calibration import alpha_for, check_levels, level_dir_name
from jet_mj.experiments.montecarlo import wilson_interval
from jet_mj.experiments.run_lines import RUNS_FILE, read_runs
from jet_mj.scenario import ScenarioError, load_scenario

# paper-single: its OI starts tracked, so a 4 s run has horizon checks at t = 2 s.
ARGS = ["calibrate", "paper-single", "--levels", "0.5", "0.9", "--runs", "2",
        "--duration", "4", "--quiet"]


def test_calibrate_pools_the_checks_and_resumes(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cal"
    assert main([*ARGS, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| 0.5 |" in printed and "| 0.9 |" in printed
    report = json.loads((out / "calibration.json").read_text())
    assert [r["nominal"] for r in report["levels"]] == [0.5, 0.9]
    assert (out / "calibration.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for row in report["levels"]:
        level_out = out / level_dir_name(row["nominal"])
        runs = read_runs(level_out / RUNS_FILE).done
        assert len(runs) == 2 and row["runs"] == 2 and row["errors"] == 0
        metrics = [r["metrics"] for r in runs.values()]
        checks = sum(m["horizon_checks"] for m in metrics)
        hits = sum(round(m["horizon_detect_rate"] * m["horizon_checks"]) for m in metrics
                   if m["horizon_checks"])
        assert checks > 0 and row["horizon_checks"] == checks and row["horizon_hits"] == hits
        assert row["empirical"] == hits / checks
        assert row["wilson_ci95"] == list(wilson_interval(hits, checks))
        assert row["alpha"] == alpha_for(row["nominal"])
    # Running it again reuses every run and writes the same report.
    assert main([*ARGS, "--out", str(out)]) == 0
    for level in (0.5, 0.9):
        summary = json.loads((out / level_dir_name(level) / "summary.json").read_text())
        assert summary["resume"]["reused_runs"] == 2
    again = json.loads((out / "calibration.json").read_text())
    # The same report; only its provenance (the date of this invocation) may differ.
    assert {k: v for k, v in again.items() if k != "provenance"} == {
        k: v for k, v in report.items() if k != "provenance"}
    assert again["provenance"]["command"] == "jet-mj " + " ".join([*ARGS, "--out", str(out)])
    assert again["provenance"]["commit"] and again["provenance"]["date"]


def test_each_level_runs_with_alpha_one_minus_level(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[str, str, list[str]]] = []

    def fake_montecarlo(scenario: str, *, out_dir: Path, overrides: list[str],
                        **_: object) -> dict:
        seen.append((scenario, out_dir.name, list(overrides)))
        out_dir.mkdir(parents=True)
        return {}

    monkeypatch.setattr(calibration, "run_montecarlo", fake_montecarlo)
    calibration.run_calibration("paper-single", levels=[0.8, 0.65], runs=1, out_dir=tmp_path,
                                overrides=["duration_s=1"])
    snapshot = str(tmp_path / "scenario.toml")
    assert seen == [(snapshot, "level-0.65", ["planner.alpha=0.35"]),
                    (snapshot, "level-0.8", ["planner.alpha=0.2"])]
    # Every level runs from one snapshot of the scenario, overrides applied.
    pinned = load_scenario(snapshot)
    assert pinned == load_scenario("paper-single", ["duration_s=1"])
    # Resuming with a different scenario (an edited file, other options) is refused.
    with pytest.raises(ScenarioError, match="scenario.toml"):
        calibration.run_calibration("paper-single", levels=[0.8, 0.65], runs=1,
                                    out_dir=tmp_path, overrides=["duration_s=2"])


def test_pooling_is_over_checks_not_a_mean_of_run_rates() -> None:
    rows = [{"status": "ok", "metrics": {"horizon_detect_rate": 0.5, "horizon_checks": 10,
                                         "constraint_slack_min": None, "hybrid_fallbacks": 0}},
            {"status": "ok", "metrics": {"horizon_detect_rate": 1.0, "horizon_checks": 2,
                                         "constraint_slack_min": 0.1, "hybrid_fallbacks": 1}},
            {"status": "ok", "metrics": {"horizon_detect_rate": None, "horizon_checks": 0,
                                         "constraint_slack_min": None, "hybrid_fallbacks": 0}},
            {"status": "error", "error": "RuntimeError: x"}]
    row = calibration._level_row(0.65, "jet", rows)
    assert row["horizon_hits"] == 7 and row["horizon_checks"] == 12
    assert row["empirical"] == 7 / 12  # not (0.5 + 1.0) / 2
    assert row["runs"] == 4 and row["errors"] == 1
    # Run-clustered SE of the ratio: residuals (5 - 10 r, 2 - 2 r) / 6 over n = 2 runs.
    r = 7 / 12
    expected = (((5 - 10 * r) / 6) ** 2 + ((2 - 2 * r) / 6) ** 2) / 2
    assert row["run_clustered_se"] == pytest.approx(expected**0.5)


@pytest.mark.parametrize(("args", "names"), [
    (["--levels", "0", "0.5", "--runs", "2"], "--levels"),
    (["--levels", "1", "--runs", "2"], "--levels"),
    (["--levels", "1.5", "--runs", "2"], "--levels"),
    (["--levels", "x", "--runs", "2"], "--levels"),
    (["--levels", "0.5", "0.5", "--runs", "2"], "--levels"),
    (["--levels", "0.5", "--runs", "0"], "--runs"),
    (["--levels", "0.5", "--runs", "-1"], "--runs"),
    (["--levels", "0.5", "--runs", "1", "--set", "planner.alpha=0.2"], "planner.alpha"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          args: list[str], names: str) -> None:
    out = tmp_path / "cal"
    assert main(["calibrate", "paper-single", *args, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and names in err
    assert not (out / "calibration.json").exists()


def test_check_levels_sorts_and_rejects() -> None:
    assert check_levels([0.9, 0.5]) == [0.5, 0.9]
    with pytest.raises(ScenarioError, match="--levels"):
        check_levels([])
    with pytest.raises(ScenarioError, match="--levels"):
        check_levels([float("nan")])


def test_split_into_constrained_pairs_and_hybrid_pursuits() -> None:
    def ok(rate, checks, h_rate, h_checks):
        return {"status": "ok", "metrics": {
            "horizon_detect_rate": rate, "horizon_checks": checks,
            "horizon_detect_rate_hybrid": h_rate, "horizon_checks_hybrid": h_checks,
            "constraint_slack_min": None, "hybrid_fallbacks": 0}}
    # Run 1: 6 of 10 hits, 1 of 4 hybrid; run 2: 3 of 4 hits, no hybrid check.
    row = calibration._level_row(0.65, "jet", [ok(0.6, 10, 0.25, 4), ok(0.75, 4, None, 0)])
    assert (row["hybrid_checks"], row["hybrid_empirical"]) == (4, 0.25)
    assert row["constrained_checks"] == 10 and row["constrained_empirical"] == 8 / 10
    lo, hi = row["constrained_wilson_ci95"]
    assert lo < 0.8 < hi
    table = calibration.format_table({"levels": [row]})
    assert "0.800 [0.490, 0.943] (10)" in table and "| 0.250 (4) |" in table
    # A run from before the split leaves the row without it, and the table as it was.
    old = ok(0.5, 2, 0.0, 0)
    del old["metrics"]["horizon_checks_hybrid"]
    row_old = calibration._level_row(0.65, "jet", [old])
    assert "constrained_empirical" not in row_old
    assert "constrained pairs" not in calibration.format_table({"levels": [row_old]})
