"""``jet-mj compare-solvers``: the paired statistics on hand-made runs, the gate at its
boundaries, the report table, and a tiny paired sweep end to end."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from jet_mj.cli import EXIT_BAD_INPUT, EXIT_OK, main
from jet_mj.experiments.run_lines import read_runs
from jet_mj.experiments.solvers import (
    GATE_CRITERIA,
    SOLVERS_FILE,
    SOLVERS_PNG,
    gate_verdicts,
    newcombe_difference,
    override_for,
    paired_median_difference,
    paired_statistics,
    paired_t,
    run_compare_solvers,
    sweep_dir_name,
)
from jet_mj.report import ReportError, gate_lines, kind_of, render
from jet_mj.scenario import PlannerConfig, ScenarioError

T_975_DF2 = 4.302652729749464  # Student t, 97.5 % quantile, 2 degrees of freedom


def metrics(*, rate: float | None = 0.7, checks: int = 10, tracked: tuple[bool, ...] = (True,),
            t_all: float | None = 10.0, duration: float = 20.0, loss: float = 0.0,
            fails: int = 0, solves: int = 1000, **extra: object) -> dict:
    """The run metrics the comparison and the sweep summary read."""
    return {"horizon_detect_rate": rate, "horizon_checks": checks, "tracked_at_end": list(tracked),
            "all_discovered_time_s": t_all, "duration_s": duration,
            "track_loss_rate_per_min": loss, "track_losses": 0, "solver_failures": fails,
            "solver_solves": solves, "cov_norm_mean_m2": None, "planner_ms_p50": 1.0,
            "realtime_factor": 1.0, **extra}


def test_paired_t_known_differences() -> None:
    d = [-0.02, 0.02, -0.05]
    out = paired_t(d)
    sd = math.sqrt(sum((x - (-0.05 / 3)) ** 2 for x in d) / 2)
    half = T_975_DF2 * sd / math.sqrt(3)
    assert out["pairs"] == 3
    assert out["mean"] == pytest.approx(-0.05 / 3)
    assert out["ci95"] == pytest.approx([-0.05 / 3 - half, -0.05 / 3 + half])
    assert paired_t([0.1])["ci95"] == [None, None]  # one pair: no interval
    assert paired_t([])["mean"] is None


def test_horizon_rate_is_the_mean_of_per_run_paired_differences() -> None:
    pairs = [(metrics(rate=0.7), metrics(rate=0.72)), (metrics(rate=0.8), metrics(rate=0.78)),
             (metrics(rate=0.6), metrics(rate=0.65)),
             # a run without checks leaves its pair out
             (metrics(rate=None, checks=0), metrics(rate=0.9))]
    h = paired_statistics(pairs)["horizon_detect_rate"]
    assert h["pairs"] == 3
    assert h["mean"] == pytest.approx((-0.02 + 0.02 - 0.05) / 3)
    assert h["ci95"] == pytest.approx(paired_t([0.7 - 0.72, 0.8 - 0.78, 0.6 - 0.65])["ci95"])


def test_tracked_at_end_counts_and_the_loss_rate_difference() -> None:
    pairs = [(metrics(tracked=(True, True), loss=0.5), metrics(tracked=(True, True), loss=0.0)),
             (metrics(tracked=(True, True), loss=1.0), metrics(tracked=(True, False), loss=0.5)),
             (metrics(tracked=(False, True), loss=0.0), metrics(tracked=(False, False), loss=0.0))]
    p = paired_statistics(pairs)
    t = p["all_tracked_at_end"]
    assert (t["rti_runs"], t["ipopt_runs"], t["pairs"]) == (2, 1, 3)
    assert t["mean"] == pytest.approx(1 / 3)
    assert p["track_loss_rate_per_min"]["mean"] == pytest.approx((0.5 + 0.5 + 0.0) / 3)


def test_a_run_that_never_finds_all_is_censored_at_its_duration() -> None:
    pairs = [(metrics(t_all=10.0), metrics(t_all=11.0)),
             (metrics(t_all=None, duration=20.0), metrics(t_all=13.0)),
             (metrics(t_all=12.0), metrics(t_all=14.0))]
    med = paired_statistics(pairs)["all_discovered_time_s_median"]
    # rti: 10, 20 (censored), 12 -> 12; ipopt: 11, 13, 14 -> 13
    assert med["rti_median_s"] == 12.0 and med["ipopt_median_s"] == 13.0
    assert med["difference"] == -1.0
    assert (med["rti_censored_runs"], med["ipopt_censored_runs"]) == (1, 0)
    assert not med["rti_median_censored"]
    lo, hi = med["ci95"]
    assert math.isfinite(lo) and math.isfinite(hi) and lo <= -1.0 <= hi
    # Two of three censored: the median is the duration, a lower bound, and said so.
    pairs[0] = (metrics(t_all=None, duration=20.0), metrics(t_all=11.0))
    med = paired_statistics(pairs)["all_discovered_time_s_median"]
    assert med["rti_median_s"] == 20.0 and med["rti_median_censored"]
    assert med["difference"] == 7.0


def test_the_median_bootstrap_resamples_pairs_with_a_fixed_seed() -> None:
    a, b = [10.0, 20.0, 12.0, 9.0], [11.0, 13.0, 14.0, 9.5]
    one, two = paired_median_difference(a, b), paired_median_difference(a, b)
    assert one == two  # deterministic
    assert one["difference"] == float(np.median(a) - np.median(b))
    # The same shift in every pair: every resample gives it, a zero-width interval.
    same = paired_median_difference([1.0, 2.0, 3.0], [0.5, 1.5, 2.5])
    assert same["ci95"] == [0.5, 0.5]


def test_solver_failures_are_pooled_over_solves() -> None:
    pairs = [(metrics(fails=1, solves=2000), metrics(fails=0, solves=1000)),
             (metrics(fails=0, solves=2000), metrics(fails=3, solves=1000))]
    f = paired_statistics(pairs)["solver_failure_share"]
    assert f["rti"]["share"] == 1 / 4000 and f["ipopt"]["share"] == 3 / 2000
    assert f["difference"] == pytest.approx(1 / 4000 - 3 / 2000)
    expected = newcombe_difference(1, 4000, 3, 2000)
    assert f["ci95"] == pytest.approx(expected["ci95"])
    assert f["ci95"][0] < f["difference"] < f["ci95"][1]


def test_path_rti_fallbacks_are_optional() -> None:
    assert paired_statistics([(metrics(), metrics())])["path_rti_fallback_share"] is None
    pairs = [(metrics(path_rti_fallbacks=5, solves=1000),
              metrics(path_rti_fallbacks=0, solves=1000))]
    fb = paired_statistics(pairs)["path_rti_fallback_share"]
    assert fb["denominator"] == "solver_solves" and fb["rti"]["share"] == 0.005
    pairs = [(metrics(path_rti_fallbacks=5, path_solves=500),
              metrics(path_rti_fallbacks=0, path_solves=400))]
    fb = paired_statistics(pairs)["path_rti_fallback_share"]
    assert fb["denominator"] == "path_solves" and fb["rti"]["share"] == 0.01


def _paired(*, h_mean: float | None = 0.0, h_lo: float | None = -0.01, tracked=(5, 5),
            loss_lo: float | None = -0.1, med_lo: float | None = -1.0, fails: int = 0,
            solves: int = 1000) -> dict:
    """A hand-made :func:`paired_statistics` result for the gate."""
    return {
        "horizon_detect_rate": {"mean": h_mean, "ci95": [h_lo, 0.05], "pairs": 5},
        "all_tracked_at_end": {"rti_runs": tracked[0], "ipopt_runs": tracked[1], "pairs": 5},
        "track_loss_rate_per_min": {"mean": 0.0, "ci95": [loss_lo, 0.2], "pairs": 5},
        "all_discovered_time_s_median": {"difference": 0.0, "ci95": [med_lo, 2.0], "pairs": 5},
        "solver_failure_share": {"rti": {"share": fails / solves if solves else None,
                                         "solver_failures": fails, "solver_solves": solves}},
    }


def _holds(**kw: object) -> dict:
    return {k: c["holds"] for k, c in gate_verdicts(_paired(**kw))["criteria"].items()}


def test_the_gate_passes_when_every_criterion_holds() -> None:
    gate = gate_verdicts(_paired())
    assert gate["passed"] and list(gate["criteria"]) == list(GATE_CRITERIA)


@pytest.mark.parametrize(("kw", "name", "holds"), [
    ({"h_mean": -0.02}, "horizon_detect_rate", True),        # at most 0.02 below: on it
    ({"h_mean": -0.0201}, "horizon_detect_rate", False),
    ({"h_lo": -0.0299}, "horizon_detect_rate", True),
    ({"h_lo": -0.03}, "horizon_detect_rate", False),         # must lie above -0.03
    ({"h_lo": None}, "horizon_detect_rate", None),           # too few pairs
    ({"tracked": (5, 5)}, "all_tracked_at_end", True),       # no fewer runs
    ({"tracked": (4, 5)}, "all_tracked_at_end", False),
    ({"loss_lo": 0.0}, "track_loss_rate_per_min", True),     # interval touches 0
    ({"loss_lo": 1e-6}, "track_loss_rate_per_min", False),   # wholly above 0: worse
    ({"med_lo": 0.0}, "all_discovered_time_s_median", True),
    ({"med_lo": 0.1}, "all_discovered_time_s_median", False),
    ({"fails": 1, "solves": 1000}, "solver_failure_share", True),   # 0.1 %: on it
    ({"fails": 2, "solves": 1000}, "solver_failure_share", False),
    ({"fails": 0, "solves": 0}, "solver_failure_share", None),
])
def test_the_gate_at_its_boundaries(kw: dict, name: str, holds: bool | None) -> None:
    assert _holds(**kw)[name] is holds
    assert gate_verdicts(_paired(**kw))["passed"] is (holds is True)


def test_a_boundary_reached_through_rounding_is_on_the_boundary() -> None:
    """0.5 - 0.52 is -0.020000000000000018 in binary; it is 0.02 below, not more."""
    pairs = [(metrics(rate=0.5), metrics(rate=0.52)) for _ in range(4)]
    gate = gate_verdicts(paired_statistics(pairs))["criteria"]["horizon_detect_rate"]
    assert gate["difference"] < -0.02 and gate["holds"] is True


def _doc(pairs: list) -> dict:
    paired = paired_statistics(pairs)
    return {"comparison": "solvers", "scenario": "paper-multi", "key": "planner.path_solver",
            "values": ["rti", "ipopt"], "planner": "jet", "runs_per_sweep": len(pairs),
            "root_seeds": [0], "overrides": [], "duration_s": 20.0, "sweeps": [],
            "solvers": {"rti": {"runs": len(pairs), "errors": 0, "horizon_detect_rate": 0.7,
                                "track_loss_rate_per_min_mean": 0.1},
                        "ipopt": {"runs": len(pairs), "errors": 0, "horizon_detect_rate": 0.71,
                                  "track_loss_rate_per_min_mean": 0.1}},
            "paired": paired, "gate": gate_verdicts(paired),
            "provenance": {"command": "jet-mj compare-solvers paper-multi --runs 3 --out x",
                           "commit": "abc1234", "date": "2026-01-01T00:00:00+00:00"}}


def test_the_report_renders_the_paired_table_and_the_verdicts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pairs = [(metrics(rate=0.7, t_all=None), metrics(rate=0.72)),
             (metrics(rate=0.8), metrics(rate=0.78)), (metrics(rate=0.6), metrics(rate=0.65))]
    doc = _doc(pairs)
    path = tmp_path / SOLVERS_FILE
    path.write_text(json.dumps(doc, sort_keys=True))  # as write_json_atomic writes it
    assert kind_of(doc) == "compare-solvers"
    text = render([path])
    assert text == render([path], table="solvers")
    lines = text.splitlines()
    assert "| horizon detect rate | 0.700 | 0.710 | -0.017 |" in text
    assert "| runs with every OI tracked at end | 3 of 3 | 3 of 3 | +0.000 |" in text
    assert "1 runs censored" in text  # the run that never found every OI
    assert "| path RTI fallbacks / path solves | n/a |" in text
    # The gate rows in their fixed order, whatever the file's key order.
    head = lines.index("| criterion | numbers | verdict |")
    gate_rows = lines[head + 2:head + 2 + len(GATE_CRITERIA)]
    assert all(ln.endswith(("| holds |", "| fails |", "| n/a |")) for ln in gate_rows)
    assert lines[head + 2 + len(GATE_CRITERIA)] == ""
    assert "horizon detection rate" in gate_rows[0] and "solver failures" in gate_rows[-1]
    assert ("The gate passes." in text) is doc["gate"]["passed"]
    assert "Produced by `jet-mj compare-solvers paper-multi" in lines[-1]
    with pytest.raises(ReportError, match="no table 'tracking'"):
        render([path], table="tracking")
    assert main(["report", str(path)]) == EXIT_OK
    assert capsys.readouterr().out == text
    plain = gate_lines(json.loads(path.read_text()))
    assert [ln.split(":")[0].split()[-1] for ln in plain[:-1]] == list(GATE_CRITERIA)


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    cases = [(["--runs", "0"], "--runs 0"), (["--runs", "2", "--seed", "3", "--seed", "3"],
                                             "--seed 3: given twice"),
             (["--runs", "2", "--seed", "-1"], "--seed"),
             (["--runs", "2", "--workers", "0"], "--workers 0"),
             (["--runs", "2", "--set", "planner.path_solver=rti"], "planner.path_solver")]
    for extra, needle in cases:
        code = main(["compare-solvers", "paper-single", *extra, "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip()
        assert code == EXIT_BAD_INPUT, err
        assert len(err.splitlines()) == 1 and needle in err, err


def test_override_values_are_toml() -> None:
    assert override_for("planner.path_solver", "rti") == 'planner.path_solver="rti"'
    assert override_for("planner.separation_m", 1.5) == "planner.separation_m=1.5"


def test_a_tiny_paired_sweep_end_to_end(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """Two runs of 1 s per side, one root seed; the compared key is one that main knows."""
    out = tmp_path / "cmp"
    kw = {"runs": 2, "seeds": [3], "out_dir": out, "overrides": ["duration_s=1.0"],
          "key": "planner.separation_m", "values": (1.5, 2.5)}
    doc = run_compare_solvers("paper-single", **kw)
    a, b = (read_runs(out / sweep_dir_name(v, 3) / "runs.jsonl").done for v in ("1.5", "2.5"))
    assert sorted(a) == sorted(b) == [("jet", 0), ("jet", 1)]
    # The pairing: run k has the same child seed on both sides, and the sides differ only
    # in the compared key.
    assert [a[k]["seed"] for k in sorted(a)] == [b[k]["seed"] for k in sorted(b)]
    assert a[("jet", 0)]["seed"] != a[("jet", 1)]["seed"]
    assert doc["paired"]["pairs"] == 2 and doc["solvers"]["1.5"]["runs"] == 2
    assert doc["solvers"]["1.5"]["solver_solves"] > 0
    on_disk = json.loads((out / SOLVERS_FILE).read_text())
    assert on_disk["provenance"]["command"] is None and on_disk["provenance"]["commit"]
    assert on_disk["gate"] == json.loads(json.dumps(doc["gate"]))
    assert (out / SOLVERS_PNG).stat().st_size > 0
    # Resumed as montecarlo resumes: nothing runs again, the same numbers.
    again = run_compare_solvers("paper-single", **kw)
    assert [s["reused_runs"] for s in again["sweeps"]] == [2, 2]
    assert again["paired"] == doc["paired"]
    # Another duration is another sweep: refused, naming the folder and the field.
    with pytest.raises(ScenarioError, match="duration_s"):
        run_compare_solvers("paper-single", **{**kw, "overrides": ["duration_s=2.0"]})
    assert main(["report", str(out / SOLVERS_FILE)]) == EXIT_OK
    assert "`planner.separation_m` 1.5 against 2.5" in capsys.readouterr().out


@pytest.mark.skipif("path_solver" not in {f.name for f in dataclasses.fields(PlannerConfig)},
                    reason="planner.path_solver is not a scenario field in this checkout")
def test_the_command_compares_the_path_solvers(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cmp"
    assert main(["compare-solvers", "paper-single", "--runs", "1", "--seed", "0",
                 "--duration", "1", "--out", str(out), "--quiet"]) == EXIT_OK
    printed = capsys.readouterr().out
    assert f"{out}/{SOLVERS_FILE}" in printed and "gate: " in printed
    for solver in ("rti", "ipopt"):
        assert (out / sweep_dir_name(solver, 0) / "summary.json").is_file()
    doc = json.loads((out / SOLVERS_FILE).read_text())
    assert doc["values"] == ["rti", "ipopt"] and doc["paired"]["pairs"] == 1
