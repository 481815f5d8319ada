"""Bad input: exit code 2 and one line on stderr naming the field, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from jet_mj.cli import main

VALID = """
name = "tiny"
duration_s = 0.2
[robots]
count = 2
poses = [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
[targets]
count = 1
states = [[0.0, 3.0, 0.3, 0.0]]
[planner]
dt_s = 0.1
horizon_s = 2.0
alpha = 0.35
"""

FAULT = """
[[faults]]
start_s = 0.0
duration_s = 1.0
{}
"""

# (description, TOML text or None for VALID, extra CLI args, text the message must contain)
CASES = [
    ("toml syntax", "name = \n[robots", [], "line"),
    ("unknown key", VALID.replace("count = 2", "cont = 2"), [], "did you mean 'count'"),
    ("unknown section", VALID.replace("[planner]", "[planer]"), [], "did you mean 'planner'"),
    ("wrong type", VALID.replace("count = 2", 'count = "two"'), [], "robots.count"),
    ("alpha above 1", VALID.replace("alpha = 0.35", "alpha = 1.5"), [], "planner.alpha"),
    ("alpha zero", VALID.replace("alpha = 0.35", "alpha = 0.0"), [], "planner.alpha"),
    ("T not a multiple of dt", VALID.replace("horizon_s = 2.0", "horizon_s = 0.25"), [],
     "planner.horizon_s"),
    ("negative radius", VALID + "", ["--set", "targets.radius_m=-0.1"], "targets.radius_m"),
    ("zero speed", VALID, ["--set", "robots.max_speed_m_s=0"], "robots.max_speed_m_s"),
    ("m > n", VALID.replace("count = 1\nstates = [[0.0, 3.0, 0.3, 0.0]]",
                            "count = 3"), [], "m <= n"),
    ("pose outside arena", VALID.replace("[-1.0, 0.0, 0.0]", "[-7.0, 0.0, 0.0]"), [],
     "robots.poses[0]"),
    ("pose in obstacle", VALID + "[[obstacles]]\ncenter_m = [1.0, 0.0]\nhalf_size_m = [0.5, 0.5]\n",
     [], "robots.poses[1]"),
    ("robots overlap", VALID.replace("[1.0, 0.0, 0.0]", "[-0.8, 0.0, 0.0]"), [],
     "robots.poses[1]"),
    ("fov out of range", VALID, ["--set", "sensor.fov_deg=400"], "sensor.fov_deg"),
    ("non-finite", VALID, ["--set", "duration_s=nan"], "duration_s"),
    ("bad preset", VALID, ["--set", 'sensor.preset="lidar"'], "sensor.preset"),
    ("bad override syntax", VALID, ["--set", "planner.alpha"], "KEY=VALUE"),
    ("GOSPA order below 1", VALID, ["--set", "metrics.gospa_p=0.5"], "metrics.gospa_p"),
    ("GOSPA alpha above 2", VALID + "[metrics]\ngospa_alpha = 3.0\n", [],
     "metrics.gospa_alpha"),
    ("no SIAP distance", VALID, ["--set", "metrics.siap_association_m=0"],
     "metrics.siap_association_m"),
    ("unknown planner", VALID, ["--planner", "jte"], "planner.name"),
    ("OI faster than its cap", VALID.replace("0.3, 0.0]]", "0.9, 0.0]]"), [],
     "targets.states[0]"),
    ("negative seed", VALID, ["--seed", "-4"], "--seed"),
    ("negative belief components", VALID, ["--belief-components", "-1"],
     "--belief-components"),
    ("belief components not an integer", VALID, ["--belief-components", "many"],
     "--belief-components"),
    ("fault robot out of range", VALID + FAULT.format('kind = "sensor_dropout"\nrobot = 7'),
     [], "faults[0].robot = 7"),
    ("unknown fault kind", VALID + FAULT.format('kind = "sensor_dropuot"'), [],
     "did you mean 'sensor_dropout'"),
    ("fault field of another kind", VALID + FAULT.format('kind = "fix_loss"\nfactor = 2.0'),
     [], "faults[0].factor"),
    ("fault zero duration", VALID + FAULT.format('kind = "fix_loss"').replace(
        "duration_s = 1.0", "duration_s = 0.0"), [], "faults[0].duration_s"),
    ("fault bad mode", VALID + FAULT.format('kind = "measurement_corruption"\nmode = "zero"'),
     [], "faults[0].mode"),
    ("fault unknown key", VALID + FAULT.format('kind = "fix_loss"\nrobto = 0'), [],
     "faults[0].robto"),
    ("burst factor too small", VALID + FAULT.format(
        'kind = "target_burst"\ntarget = 0\nfactor = 0.5'), [], "faults[0].factor"),
]


@pytest.mark.parametrize(("desc", "text", "extra", "needle"), CASES, ids=[c[0] for c in CASES])
def test_malformed_scenario_exits_2_naming_the_field(
        desc: str, text: str, extra: list[str], needle: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text(text)
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert needle in err
    assert len(err.splitlines()) == 1, err
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", str(tmp_path / "nope.toml"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "nope.toml" in err and "no such file" in err


def test_unwritable_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = main(["run", "paper-multi", "--out", str(blocker / "sub"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "--out" in err and "not writable" in err


def test_console_script_prints_no_traceback(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(VALID.replace("alpha = 0.35", "alpha = 2"))
    proc = subprocess.run([sys.executable, "-m", "jet_mj.cli", "run", str(path), "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "planner.alpha" in proc.stderr


def test_geometry_that_disagrees_with_the_model(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", "paper-multi", "--set", "robots.wheel_radius_m=0.08", "--out",
                 str(tmp_path / "o"), "--quiet", "--no-rerun"])
    err = capsys.readouterr().err
    assert code == 2 and "robots.wheel_radius_m" in err


def test_study_and_bench_are_wired(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["study", "covariance", "--out", str(tmp_path / "s")]) == 0
    assert (tmp_path / "s" / "study.json").is_file()
    capsys.readouterr()
    assert main(["study", "nope", "--out", str(tmp_path / "s")]) == 2
    assert "nope" in capsys.readouterr().err


def test_study_shows_progress_unless_quiet(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["study", "covariance", "--quick", "--out", str(tmp_path / "a")]) == 0
    assert "study covariance" in capsys.readouterr().err
    assert main(["study", "covariance", "--quick", "--quiet", "--out", str(tmp_path / "b")]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(("argv", "needle"), [
    (["montecarlo", "paper-multi", "--runs", "0"], "--runs 0"),
    (["montecarlo", "paper-multi", "--runs", "2", "--workers", "0"], "--workers 0"),
    (["calibrate", "paper-multi", "--levels", "0.5", "--runs", "0"], "--runs"),
], ids=["montecarlo runs", "montecarlo workers", "calibrate runs"])
def test_sweeps_print_one_line_for_bad_input_not_a_progress_bar(
        argv: list[str], needle: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Without --quiet: the runs bar starts only once the input is checked."""
    code = main([*argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and needle in err, err
