"""A sweep knows what it is: DIR/manifest.json beside runs.jsonl, checked on resume.

A resume whose scenario (after the overrides), duration, root seed or planners
differ from the manifest is exit 2 with one line naming the field; ``--force-new``
moves the old sweep to ``DIR/previous-<n>/``. More runs extend a sweep. A planner
given twice, and a count of runs no machine finishes, are exit 2. Calibration
levels are folders named by their exact value, and a calibration resume is
checked the same way before any level runs.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jet_mj.cli import main
from jet_mj.experiments.calibration import check_levels, level_dir_name
from jet_mj.experiments.run_lines import RUNS_FILE, read_runs
from jet_mj.experiments.sweep_manifest import MANIFEST_FILE
from jet_mj.scenario import ScenarioError

MC = ["montecarlo", "--planner", "placeholder", "--quiet"]


def _mc(out: Path, scenario: str = "paper-multi", runs: int = 2, duration: str = "0.5",
        *extra: str) -> int:
    return main([*MC, scenario, "--runs", str(runs), "--duration", duration, "--out", str(out),
                 *extra])


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-run placeholder sweep of paper-multi, 0.5 s each."""
    out = tmp_path_factory.mktemp("sweep") / "mc"
    assert _mc(out) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_the_manifest_says_what_the_sweep_is(sweep: Path) -> None:
    manifest = json.loads((sweep / MANIFEST_FILE).read_text())
    assert manifest["manifest_schema"] == 1
    assert manifest["scenario"] == "paper-multi" and manifest["duration_s"] == 0.5
    assert manifest["planners"] == ["placeholder"] and manifest["root_seed"] == 0
    assert manifest["runs"] == 2 and len(manifest["scenario_digest"]) == 16
    assert "alpha = 0.35" in manifest["scenario_toml"]
    assert manifest["code"] and set(manifest["environment"]) >= {"mujoco", "numpy", "casadi"}


@pytest.mark.parametrize(("scenario", "duration", "extra", "needle"), [
    ("paper-multi", "1", ["--set", "planner.alpha=0.2"], "duration_s 0.5, not 1.0"),
    ("paper-multi", "0.5", ["--set", "planner.alpha=0.2"], "planner.alpha 0.35, not 0.2"),
    ("paper-single", "0.5", [], "name 'paper-multi', not 'paper-single'"),
    ("paper-multi", "0.5", ["--seed", "4"], "root_seed 0, not 4"),
    ("paper-multi", "0.5", ["--planner", "lawnmower"],
     "planners ['placeholder'], not ['lawnmower', 'placeholder']"),
], ids=["duration", "alpha", "other scenario", "seed", "planners"])
def test_a_resume_with_other_settings_is_exit_2_naming_the_difference(
        sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], scenario: str,
        duration: str, extra: list[str], needle: str) -> None:
    out = _copy(sweep, tmp_path / "mc")
    before = (out / RUNS_FILE).read_bytes()
    capsys.readouterr()
    assert _mc(out, scenario, 2, duration, *extra) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"--out {out} holds a sweep with {needle}" in err and "--force-new" in err
    assert (out / RUNS_FILE).read_bytes() == before  # nothing ran, nothing rewritten


def test_force_new_moves_the_old_sweep_aside_and_starts_afresh(
        sweep: Path, tmp_path: Path) -> None:
    out = _copy(sweep, tmp_path / "mc")
    old_runs = (out / RUNS_FILE).read_bytes()
    assert _mc(out, "paper-multi", 1, "1", "--force-new") == 0
    assert (out / "previous-1" / RUNS_FILE).read_bytes() == old_runs
    assert json.loads((out / "previous-1" / MANIFEST_FILE).read_text())["duration_s"] == 0.5
    assert json.loads((out / MANIFEST_FILE).read_text())["duration_s"] == 1.0
    assert len(read_runs(out / RUNS_FILE).done) == 1
    assert _mc(out, "paper-multi", 1, "0.5", "--force-new") == 0
    assert (out / "previous-2" / MANIFEST_FILE).exists()  # never overwritten


def test_more_runs_extend_the_sweep(sweep: Path, tmp_path: Path) -> None:
    out = _copy(sweep, tmp_path / "mc")
    assert _mc(out, "paper-multi", 3) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resume"]["reused_runs"] == 2
    assert json.loads((out / MANIFEST_FILE).read_text())["runs"] == 3
    assert _mc(out, "paper-multi", 1) == 0  # fewer: the first run, summarised
    assert json.loads((out / "summary.json").read_text())["planners"]["placeholder"]["runs"] == 1
    assert json.loads((out / MANIFEST_FILE).read_text())["runs"] == 3


def test_runs_without_a_manifest_are_not_reused(sweep: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = _copy(sweep, tmp_path / "mc")
    (out / MANIFEST_FILE).unlink()
    capsys.readouterr()
    assert _mc(out) == 2
    assert f"holds {RUNS_FILE} without {MANIFEST_FILE}" in capsys.readouterr().err
    (out / MANIFEST_FILE).write_text('{"manifest_schema": 1, "dur')  # damaged
    assert _mc(out) == 2
    assert "manifest.json: damaged" in capsys.readouterr().err
    manifest = json.loads((sweep / MANIFEST_FILE).read_text())
    manifest["scenario_toml"] = manifest["scenario_toml"].replace("alpha = 0.35", "alpha = 5.0")
    (out / MANIFEST_FILE).write_text(json.dumps(manifest))
    assert _mc(out) == 2
    err = capsys.readouterr().err
    assert "its scenario does not load any more" in err and "planner.alpha" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize(("args", "needle"), [
    (["--planner", "placeholder"], "--planner placeholder: given twice"),
    (["--runs", "1000000000"], "--runs 1000000000: at most 100000"),
], ids=["duplicate planner", "too many runs"])
def test_impossible_sweeps_are_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      args: list[str], needle: str) -> None:
    out = tmp_path / "mc"
    argv = [*MC, "paper-multi", "--runs", "1", "--duration", "0.5", "--out", str(out), *args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not (out / RUNS_FILE).exists()


def test_calibration_levels_are_stored_exactly() -> None:
    assert level_dir_name(0.5) == "level-0.5"
    assert level_dir_name(0.65) == "level-0.65"
    assert level_dir_name(0.5000001) == "level-0.5000001" != level_dir_name(0.5)
    assert check_levels([0.5000001, 0.5]) == [0.5, 0.5000001]
    with pytest.raises(ScenarioError, match="given twice"):
        check_levels([0.5, 0.5 + 1e-13])  # the same alpha to 12 digits


CAL = ["calibrate", "paper-single", "--runs", "1", "--planner", "placeholder", "--quiet"]


def test_calibration_resume_is_checked_before_any_level_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cal"
    assert main([*CAL, "--levels", "0.5", "0.5000001", "--duration", "0.5",
                 "--out", str(out)]) == 0
    report = json.loads((out / "calibration.json").read_text())
    assert [r["nominal"] for r in report["levels"]] == [0.5, 0.5000001]
    assert (out / "level-0.5").is_dir() and (out / "level-0.5000001").is_dir()
    capsys.readouterr()
    # Another duration: the snapshot differs.
    assert main([*CAL, "--levels", "0.5", "--duration", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "duration_s 0.5, not 1.0" in err and "--force-new" in err
    # Another root seed, with a new level first: refused before the new level runs.
    assert main([*CAL, "--levels", "0.7", "0.5", "--duration", "0.5", "--seed", "3",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--out {out} holds a sweep (level-0.5) with root_seed 0, not 3" in err
    assert not (out / "level-0.7").exists()
    assert main([*CAL, "--levels", "0.7", "--duration", "1", "--out", str(out),
                 "--force-new"]) == 0
    assert sorted(p.name for p in (out / "previous-1").iterdir()) == [
        "calibration.json", "calibration.png", "level-0.5", "level-0.5000001", "scenario.toml"]
    assert sorted(p.name for p in out.glob("level-*")) == ["level-0.7"]
