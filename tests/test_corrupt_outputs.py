"""Damaged outputs: runs.jsonl lines and metrics.json files that are truncated or corrupt.

A Monte Carlo resume reports every damaged ``runs.jsonl`` line as
``file:line: why``, moves it to ``runs.jsonl.damaged``, and runs what it held
again (the run's key is missing from the good lines, so it is to do): it
neither crashes nor skips a run. ``metrics.json`` is never read back by the
package itself (plot reads ``trajectory.npz``, the studies and sweeps keep
their results in memory and in ``runs.jsonl``); :func:`jet_mj.metrics.load_metrics`
is the one reader (used by the determinism tests), and it refuses a damaged
file with a one-line reason.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from jet_mj.bench import reference_code_digest
from jet_mj.cli import main
from jet_mj.experiments.montecarlo import run_montecarlo, summary_without_timings
from jet_mj.experiments.run_lines import read_runs
from jet_mj.metrics import (
    PATH_HEALTH_METRICS,
    TRACKING_METRICS,
    WALL_STAGES,
    MetricsFileError,
    deterministic_part,
    load_metrics,
    metrics_digest,
)

QUICK = ["duration_s=0.5"]
RUNS = 3


@pytest.fixture(scope="module")
def clean_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted 3-run placeholder sweep (0.5 s each)."""
    out = tmp_path_factory.mktemp("clean")
    run_montecarlo("paper-multi", runs=RUNS, planners=["placeholder"], out_dir=out,
                   overrides=QUICK)
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _lines(out: Path) -> list[str]:
    return (out / "runs.jsonl").read_text().splitlines()


def _mutate_metrics(line: str, fn) -> str:
    row = json.loads(line)
    fn(row)
    return json.dumps(row, sort_keys=True)


# (id, how line 2 is damaged, what the reason must say)
DAMAGE = [
    ("truncated", lambda s: s[: len(s) // 2], "truncated JSON"),
    ("garbled", lambda s: s[:40] + "\x00\xff}{" + s[44:], "not valid JSON"),
    ("nan", lambda s: s.replace('"horizon_checks": ', '"horizon_checks": NaN, "x": ', 1),
     "NaN is not valid"),
    ("overflow", lambda s: _mutate_metrics(s, lambda r: r["metrics"].update(
        cov_norm_mean_m2="@@")).replace('"@@"', "1e999"), "not finite"),
    ("missing metric", lambda s: _mutate_metrics(s, lambda r: r["metrics"].pop(
        "horizon_checks")), "metrics.horizon_checks missing"),
    ("wrong type", lambda s: _mutate_metrics(s, lambda r: r["metrics"].update(
        horizon_checks="7")), "metrics.horizon_checks = '7' is not an integer"),
    ("bad status", lambda s: _mutate_metrics(s, lambda r: r.update(status="running")),
     "status 'running'"),
    ("no seed", lambda s: _mutate_metrics(s, lambda r: r.pop("seed")), "seed missing"),
    ("no metrics", lambda s: _mutate_metrics(s, lambda r: r.pop("metrics")),
     "without a metrics object"),
    ("array", lambda s: "[" + s + "]", "not an object"),
    ("negative count", lambda s: _mutate_metrics(s, lambda r: r["metrics"].update(
        horizon_checks=-3)), "metrics.horizon_checks = -3 is not a non-negative integer"),
    ("rate above 1", lambda s: _mutate_metrics(s, lambda r: r["metrics"].update(
        horizon_detect_rate=5.0)), "metrics.horizon_detect_rate = 5.0 is not a rate in [0, 1]"),
    ("negative time", lambda s: _mutate_metrics(s, lambda r: r["metrics"].update(
        cov_norm_mean_m2=-1.0)), "metrics.cov_norm_mean_m2 = -1.0 is not a non-negative"),
    ("fractional count", lambda s: _mutate_metrics(s, lambda r: r["metrics"].update(
        detections=2.5)), "metrics.detections = 2.5 is not a non-negative integer"),
    ("more failures than solves", lambda s: _mutate_metrics(s, lambda r: r["metrics"].update(
        solver_failures=r["metrics"]["solver_solves"] + 1)), "exceeds metrics.solver_solves"),
    ("unknown metric", lambda s: _mutate_metrics(s, lambda r: r["metrics"].update(bogus=1)),
     "metrics.bogus is not a metric"),
    ("negative seed", lambda s: _mutate_metrics(s, lambda r: r.update(seed=-1)),
     "is not a child seed"),
    ("deeply nested", lambda s: s[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}",
     "nested"),
    ("nested", lambda s: s[:-1] + ', "x": ' + "[" * 40 + "]" * 40 + "}", "nested deeper"),
]


@pytest.mark.parametrize(("why", "damage", "needle"), DAMAGE, ids=[d[0] for d in DAMAGE])
def test_each_kind_of_damaged_line_is_found_with_its_reason(
        why: str, damage, needle: str, clean_sweep: Path, tmp_path: Path) -> None:
    out = _copy(clean_sweep, tmp_path / "mc")
    lines = _lines(out)
    lines[1] = damage(lines[1])
    (out / "runs.jsonl").write_text("\n".join(lines) + "\n")
    state = read_runs(out / "runs.jsonl")
    assert state.damaged == (2,)
    assert needle in state.reasons[2], state.reasons
    assert len(state.done) == RUNS - 1


def test_damaged_lines_are_kept_as_their_original_bytes(
        clean_sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A line that is not UTF-8 and one nested past any recursion limit are damaged lines
    (exit 0, the runs done again), and runs.jsonl.damaged holds their exact bytes."""
    out = _copy(clean_sweep, tmp_path / "mc")
    raw = (out / "runs.jsonl").read_bytes().split(b"\n")
    raw[0] = raw[0][:30] + b"\xff\xfe\x80" + raw[0][30:]
    raw[2] = b'{"a": ' + b"[" * 200_000 + b"]" * 200_000 + b"}"
    (out / "runs.jsonl").write_bytes(b"\n".join(raw))
    state = read_runs(out / "runs.jsonl")
    assert state.damaged == (1, 3) and "not UTF-8" in state.reasons[1]
    assert "nested" in state.reasons[3]
    assert main(["montecarlo", "paper-multi", "--runs", str(RUNS), "--planner", "placeholder",
                 "--duration", "0.5", "--out", str(out), "--quiet"]) == 0
    assert "damaged lines [1, 3]" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resume"] == {"reused_runs": RUNS - 2, "damaged_lines": [1, 3]}
    assert (out / "runs.jsonl.damaged").read_bytes() == raw[0] + b"\n" + raw[2] + b"\n"
    assert read_runs(out / "runs.jsonl").damaged == ()


def test_a_repeated_run_line_is_reported_and_the_first_kept(clean_sweep: Path,
                                                            tmp_path: Path) -> None:
    out = _copy(clean_sweep, tmp_path / "mc")
    lines = _lines(out)
    edited = _mutate_metrics(lines[0], lambda r: r["metrics"].update(track_losses=99))
    (out / "runs.jsonl").write_text("\n".join([*lines, edited]) + "\n")
    state = read_runs(out / "runs.jsonl")
    assert state.damaged == (RUNS + 1,)
    assert "repeats run" in state.reasons[RUNS + 1] and "line 1" in state.reasons[RUNS + 1]
    key = (json.loads(lines[0])["planner"], json.loads(lines[0])["index"])
    assert state.done[key] == json.loads(lines[0])


def test_resume_reports_file_line_and_reason_and_reruns_the_damaged_runs(
        clean_sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = _copy(clean_sweep, tmp_path / "mc")
    reference = json.loads((clean_sweep / "summary.json").read_text())
    lines = _lines(out)
    lost = {json.loads(lines[0])["index"], json.loads(lines[2])["index"]}
    lines[0] = _mutate_metrics(lines[0], lambda r: r["metrics"].pop("tracked_at_end"))
    lines[2] = lines[2][:-7]  # a crash mid-write
    (out / "runs.jsonl").write_text("\n".join(lines))  # and no final newline
    summary = run_montecarlo("paper-multi", runs=RUNS, planners=["placeholder"], out_dir=out,
                             overrides=QUICK)
    err = capsys.readouterr().err
    runs_path = out / "runs.jsonl"
    assert f"{runs_path}:1: metrics.tracked_at_end missing" in err
    assert f"{runs_path}:3: truncated JSON" in err
    assert summary["resume"] == {"reused_runs": RUNS - 2, "damaged_lines": [1, 3]}
    # The damaged lines are kept aside, the file reads clean and holds every run once.
    kept = (out / "runs.jsonl.damaged").read_text().splitlines()
    assert kept == [lines[0], lines[2]]
    state = read_runs(runs_path)
    assert state.damaged == () and not state.unterminated
    assert sorted(k[1] for k in state.done) == list(range(RUNS))
    redone = {k[1]: r for k, r in state.done.items() if k[1] in lost}
    original = {json.loads(x)["index"]: json.loads(x) for x in _lines(clean_sweep)}
    for index, row in redone.items():
        assert deterministic_part(row["metrics"]) == deterministic_part(
            original[index]["metrics"])
    assert summary_without_timings(summary) == summary_without_timings(reference)


def test_a_good_last_line_without_its_newline_is_kept_and_the_file_repaired(
        clean_sweep: Path, tmp_path: Path) -> None:
    """Killed between the JSON and the newline: the run is done, the next append is safe."""
    out = _copy(clean_sweep, tmp_path / "mc")
    text = (out / "runs.jsonl").read_text()
    (out / "runs.jsonl").write_text(text.rstrip("\n"))
    state = read_runs(out / "runs.jsonl")
    assert state.damaged == () and state.unterminated and len(state.done) == RUNS
    summary = run_montecarlo("paper-multi", runs=RUNS + 1, planners=["placeholder"],
                             out_dir=out, overrides=QUICK)
    assert summary["resume"]["reused_runs"] == RUNS
    again = read_runs(out / "runs.jsonl")
    assert again.damaged == () and len(again.done) == RUNS + 1


# --- metrics.json ----------------------------------------------------------------


@pytest.fixture(scope="module")
def metrics_text(clean_sweep: Path) -> str:
    row = json.loads(_lines(clean_sweep)[0])
    return json.dumps(row["metrics"], indent=2, sort_keys=True) + "\n"


BAD_METRICS = [
    ("empty", lambda s: "", "empty file"),
    ("truncated", lambda s: s[: len(s) // 3], "truncated"),
    ("not json", lambda s: "metrics: " + s, "not valid JSON"),
    ("nan", lambda s: s.replace('"track_losses": 0', '"track_losses": NaN'),
     "NaN is not allowed"),
    ("array", lambda s: "[" + s + "]", "expected a JSON object"),
    ("edited", lambda s: s.replace('"track_losses": 0', '"track_losses": 5'),
     "does not match the contents"),
    ("unknown name", lambda s: s.replace("{", '{"bogus": 1,', 1), "undefined names ['bogus']"),
    ("missing name", lambda s: s.replace('  "track_losses": 0,\n', ""),
     "missing names ['track_losses']"),
]


@pytest.mark.parametrize(("why", "damage", "needle"), BAD_METRICS,
                         ids=[b[0] for b in BAD_METRICS])
def test_a_damaged_metrics_json_is_refused_with_its_reason(
        why: str, damage, needle: str, metrics_text: str, tmp_path: Path) -> None:
    assert '"track_losses": 0' in metrics_text  # the edits below rely on it
    path = tmp_path / "metrics.json"
    path.write_text(damage(metrics_text))
    with pytest.raises(MetricsFileError) as info:
        load_metrics(path)
    msg = str(info.value)
    assert str(path) in msg and needle in msg and len(msg.splitlines()) == 1, msg


def test_truncated_metrics_json_names_line_and_column(metrics_text: str, tmp_path: Path) -> None:
    path = tmp_path / "metrics.json"
    cut = metrics_text[: len(metrics_text) // 2]
    path.write_text(cut)
    with pytest.raises(MetricsFileError, match=rf"{path}:\d+:\d+: truncated"):
        load_metrics(path)


def test_a_good_metrics_json_loads_and_its_digest_checks(metrics_text: str,
                                                         tmp_path: Path) -> None:
    path = tmp_path / "metrics.json"
    path.write_text(metrics_text)
    values = load_metrics(path)
    assert values["digest"] == metrics_digest(values)
    assert load_metrics(path) == json.loads(metrics_text)


def test_a_metrics_json_from_before_the_stage_timings_still_loads(metrics_text: str,
                                                                 tmp_path: Path) -> None:
    old = {k: v for k, v in json.loads(metrics_text).items()
           if not (k.startswith("wall_") and k != "wall_time_s")}
    assert len(old) == len(json.loads(metrics_text)) - len(WALL_STAGES)
    path = tmp_path / "metrics.json"
    path.write_text(json.dumps(old))
    assert load_metrics(path) == old  # the digest leaves timings out, so it still matches


def test_a_metrics_json_from_before_the_path_counters_loads_and_digests_alike(
        metrics_text: str, tmp_path: Path) -> None:
    """Files written before the path-health counters (and so before the tracking
    metrics) still load, and the digest they recorded is the new file's digest without
    either: ``jet_mj.bench.reference_code_digest`` turns an episode's metrics into the
    digest such a file recorded (``jet_mj.bench.REFERENCE_DIGESTS``)."""
    new = json.loads(metrics_text)
    gone = (*PATH_HEALTH_METRICS, *TRACKING_METRICS)
    old = {k: v for k, v in new.items() if k not in gone}
    assert len(old) == len(new) - len(gone)
    # Such a file says 0.0 where the metrics say null: there was no track.
    old.update({k: 0.0 for k in ("tracking_rmse_m", "cov_norm_mean_m2", "cov_norm_p95_m2")
                if old[k] is None})
    old["digest"] = metrics_digest(old)
    path = tmp_path / "metrics.json"
    path.write_text(json.dumps(old))
    assert load_metrics(path) == old
    assert reference_code_digest(new) == old["digest"]
    assert metrics_digest(new, without=PATH_HEALTH_METRICS) != old["digest"]


def test_a_metrics_json_from_before_the_tracking_metrics_loads(metrics_text: str,
                                                              tmp_path: Path) -> None:
    new = json.loads(metrics_text)
    old = {k: v for k, v in new.items() if k not in TRACKING_METRICS}
    old["digest"] = metrics_digest(old)
    path = tmp_path / "metrics.json"
    path.write_text(json.dumps(old))
    assert load_metrics(path) == old
    assert metrics_digest(new, without=TRACKING_METRICS) == old["digest"]


def test_run_replaces_a_corrupt_metrics_json_in_its_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A stale, truncated metrics.json in --out is never read; the new one replaces it whole."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text('{"schema_version": 1, "scen')
    assert main(["run", "paper-multi", "--planner", "placeholder", "--duration", "0.5",
                 "--out", str(out), "--quiet", "--no-rerun"]) == 0
    stdout = capsys.readouterr().out
    values = load_metrics(out / "metrics.json")
    assert f"digest {values['digest']}  (metrics without timings)" in stdout
    assert not list(out.glob(".*.tmp"))
