"""``jet-mj report``: each kind of result file renders, with its provenance; report
blocks in a document are regenerated in place; bad files are one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jet_mj.cli import EXIT_BAD_INPUT, EXIT_OK, main
from jet_mj.report import ReportError, kind_of, regenerate, render, stale_blocks

ORIGIN = {"command": "jet-mj montecarlo paper-multi --runs 2 --out out/x", "commit": "abc1234",
          "date": "2026-01-01T00:00:00+00:00"}

ROW = {"runs": 2, "errors": 0, "horizon_checks": 40, "horizon_detect_rate": 0.625,
       "horizon_detect_rate_ci95": [0.47, 0.76], "all_tracked_at_end_fraction": 0.5,
       "all_tracked_at_end_ci95": [0.09, 0.91], "all_discovered_fraction": 1.0,
       "all_discovered_time_s_median": 12.5, "track_loss_rate_per_min_mean": 0.25,
       "track_loss_rate_per_min_ci95": [0.0, 0.5], "solver_failure_fraction": 0.0,
       "solver_solves": 900}

SUMMARY = {"scenario": "paper-multi", "runs_per_planner": 2, "root_seed": 0,
           "planners": {"jet": ROW, "lawnmower": {**ROW, "horizon_detect_rate": 0.7}},
           "resume": {"reused_runs": 0, "damaged_lines": []}, "provenance": ORIGIN}

LEVEL = {"nominal": 0.65, "empirical": 0.57, "wilson_ci95": [0.52, 0.61],
         "run_clustered_ci95": [0.51, 0.62], "horizon_checks": 487, "runs": 10, "errors": 0}

CALIBRATION = {"scenario": "paper-multi", "planner": "jet", "runs_per_level": 10,
               "root_seed": 0, "overrides": ["planner.chance_margin=0"], "levels": [LEVEL],
               "provenance": {**ORIGIN, "command": "jet-mj calibrate paper-multi --runs 10"}}

STUDY = {"study": "covariance", "quick": True,
         "results": {"0.65": {"fraction_below_0.1": 0.65, "fraction_below_0.27": 0.876,
                              "mean_m2": 0.264}},
         "checks": {"0.65:mean_m2": True}, "passed": True, "provenance": ORIGIN}

BENCH = {"path_ocp": {}, "cpu": "Test CPU", "cpu_count": 2, "quick": False,
         "goals": {"g": {"description": "path OCP p95 <= 10 ms", "key": "path_ocp.p95_ms",
                         "value": 7.4, "op": "<=", "threshold": 10.0, "pass": True}},
         "provenance": ORIGIN}


def _write(tmp_path: Path, name: str, doc: dict) -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_each_kind_is_recognised() -> None:
    assert [kind_of(d) for d in (SUMMARY, CALIBRATION, STUDY, BENCH)] == [
        "montecarlo", "calibrate", "study", "bench"]
    with pytest.raises(ReportError):
        kind_of({"something": 1})


def test_a_summary_renders_every_planner_with_its_provenance(tmp_path: Path) -> None:
    text = render([_write(tmp_path, "summary.json", SUMMARY)])
    assert "| `jet` | 2 / 0 | 0.625 [0.470, 0.760] (40 checks) | 50 % [9, 91] |" in text
    assert "| `lawnmower` |" in text
    assert f"`{ORIGIN['command']}` at commit `abc1234` on 2026-01-01" in text


def test_the_headline_table_keeps_five_columns(tmp_path: Path) -> None:
    text = render([_write(tmp_path, "summary.json", SUMMARY)], headline=True)
    header = next(line for line in text.splitlines() if line.startswith("| planner"))
    assert header.count("|") == 6
    assert "solver failures" not in header


def test_calibration_study_and_bench_render(tmp_path: Path) -> None:
    cal = render([_write(tmp_path, "calibration.json", CALIBRATION)])
    assert "| 0.65 | 0.570 | [0.520, 0.610] | [0.510, 0.620] | 487 | 10 (0 errors) |" in cal
    assert "`--set planner.chance_margin=0`" in cal
    study = render([_write(tmp_path, "study.json", STUDY)])
    assert "| 0.65 | 0.650 | 0.876 | 0.264 |" in study and "| `0.65:mean_m2` | holds |" in study
    bench = render([_write(tmp_path, "bench.json", BENCH)])
    assert "| path OCP p95 <= 10 ms | 7.40 | <= 10 | met |" in bench
    assert "1 of 1 met" in bench
    # every figure follows, as jet-mj bench prints it, in a code block
    table = bench.split("```\n", 2)[1]
    assert table.startswith("jet-mj bench") and "path OCP warm, ours (IPOPT)" in table


def test_a_file_without_provenance_says_so(tmp_path: Path) -> None:
    doc = {k: v for k, v in SUMMARY.items() if k != "provenance"}
    assert "not recorded" in render([_write(tmp_path, "summary.json", doc)])


def test_blocks_are_regenerated_and_checked(tmp_path: Path) -> None:
    _write(tmp_path, "summary.json", SUMMARY)
    doc = tmp_path / "doc.md"
    doc.write_text("# Title\n\n<!-- jet-mj report --headline summary.json -->\nold table\n"
                   "<!-- end jet-mj report -->\n\nAfter.\n")
    assert stale_blocks(doc, tmp_path) == ["--headline summary.json"]
    assert regenerate(doc, tmp_path) is True
    text = doc.read_text()
    assert "old table" not in text and "| `jet` |" in text and text.endswith("\n\nAfter.\n")
    assert stale_blocks(doc, tmp_path) == []
    assert regenerate(doc, tmp_path) is False


def test_cli_report_prints_markdown_and_rejects_bad_files(tmp_path: Path, capsys) -> None:
    path = _write(tmp_path, "summary.json", SUMMARY)
    assert main(["report", str(path)]) == EXIT_OK
    assert "| `jet` |" in capsys.readouterr().out
    assert main(["report", str(tmp_path / "missing.json")]) == EXIT_BAD_INPUT
    assert "missing.json: cannot read" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main(["report", str(bad)]) == EXIT_BAD_INPUT
    assert "not JSON" in capsys.readouterr().err


def test_version_and_plain_help(capsys) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"jet-mj {version('jet-mj')}"
    with pytest.raises(SystemExit):
        main(["--help"])
    description = capsys.readouterr().out.split("\n\n")[1]
    assert "``" not in description and ":func:" not in description
    assert description.startswith("jet-mj:")
