"""Planner specs: bundled names, ``module:Attribute`` and entry points; bad specs are exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jet_mj.cli import main
from jet_mj.planning.placeholder import CirclePlanner
from jet_mj.planning.registry import (
    BUNDLED,
    ENTRY_POINT_GROUP,
    PlannerSpecError,
    installed_planners,
    make_planner,
    resolve_planner,
)
from jet_mj.scenario import PLANNERS, ScenarioError, load_scenario, scenario_from_dict

TINY = """
name = "tiny"
duration_s = 0.3
[robots]
count = 2
poses = [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
[targets]
count = 1
states = [[0.0, 3.0, 0.3, 0.0]]
"""

MODULE = '''
from jet_mj.planning.base import Plan, stay_reference


class Still:
    """Every robot holds its pose."""

    name = "still"

    def __init__(self, scenario, workers=1):
        self.scenario, self.workers, self.calls = scenario, workers, 0

    @classmethod
    def from_scenario(cls, scenario, *, path_workers=1):
        return cls(scenario, workers=path_workers)

    def plan(self, info):
        self.calls += 1
        refs = tuple(stay_reference(p, info.t_s) for p in info.robot_poses)
        return Plan(references=refs, roles=("still",) * len(refs))

    def summary(self):
        return {}


class Plain:
    """No from_scenario: built as cls(scenario)."""

    name = "plain"

    def __init__(self, scenario):
        self.scenario = scenario

    plan = Still.plan

    def summary(self):
        return {}


def build(scenario):
    return Still(scenario)


class NoPlan:
    def summary(self):
        return {}


def not_a_planner(scenario):
    return object()


VALUE = 3
'''


@pytest.fixture
def user_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """A planner module, ``user_planners``, importable from ``tmp_path``."""
    (tmp_path / "user_planners.py").write_text(MODULE)
    (tmp_path / "broken_planners.py").write_text("raise RuntimeError('boom')\n")
    (tmp_path / "needs_missing.py").write_text("import no_such_dependency_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return "user_planners"


def _scenario(spec: str):
    return scenario_from_dict({"planner": {"name": spec}})


@pytest.mark.parametrize("name", PLANNERS)
def test_every_bundled_name_builds_its_planner(name: str) -> None:
    assert set(BUNDLED) == set(PLANNERS)
    planner = make_planner(scenario_from_dict({"robots": {"count": 2},
                                               "planner": {"name": name}}))
    assert planner.name == name
    if name == "placeholder":
        assert isinstance(planner, CirclePlanner)
    if hasattr(planner, "close"):
        planner.close()


def test_import_spec_uses_from_scenario_and_passes_path_workers(user_module: str) -> None:
    planner = make_planner(_scenario(f"{user_module}:Still"), path_workers=3)
    assert planner.name == "still" and planner.workers == 3
    assert make_planner(_scenario(f"{user_module}:Plain")).name == "plain"
    assert make_planner(_scenario(f"{user_module}:build")).name == "still"
    assert make_planner(_scenario(f"{user_module}:Still.from_scenario")).name == "still"


@pytest.mark.parametrize(("spec", "reason"), [
    ("no_such_pkg_xyz.planner:P", "module 'no_such_pkg_xyz' not found"),
    ("user_planners:Missing", "has no attribute 'Missing'"),
    ("user_planners:Stil", "did you mean 'Still'"),
    ("user_planners:NoPlan", "not a Planner (no plan method)"),
    ("user_planners:VALUE", "not a Planner class or factory"),
    ("broken_planners:P", "raised RuntimeError: boom"),
    ("needs_missing:P", "No module named 'no_such_dependency_xyz'"),
    ("jte", "did you mean 'jet'"),
])
def test_bad_specs_name_the_spec_and_the_reason(user_module: str, spec: str,
                                                reason: str) -> None:
    with pytest.raises(PlannerSpecError) as exc:
        resolve_planner(spec)
    message = str(exc.value)
    assert message.startswith(f"planner.name = {spec!r}: ") and reason in message, message
    assert "\n" not in message


def test_a_factory_that_builds_no_planner_fails_when_built(user_module: str) -> None:
    factory = resolve_planner(f"{user_module}:not_a_planner")
    with pytest.raises(PlannerSpecError, match="not a Planner"):
        factory(_scenario("jet"))


@pytest.mark.parametrize("spec", ["../x.py", "a/b:C", "mod:", ":C", "mod:C()", "a b"])
def test_the_scenario_refuses_what_is_no_spec(spec: str) -> None:
    with pytest.raises(ScenarioError, match=r"planner\.name"):
        _scenario(spec)


def test_an_entry_point_names_a_planner(user_module: str, tmp_path: Path) -> None:
    dist = tmp_path / "user_planners-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: user-planners\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\nstill = user_planners:Still\nghost = user_planners:Ghost\n")
    assert {"still", "ghost"} <= set(installed_planners())
    assert make_planner(_scenario("still")).name == "still"
    with pytest.raises(PlannerSpecError, match=r"entry point ghost = 'user_planners:Ghost'"):
        resolve_planner("ghost")


def test_cli_runs_an_import_spec_and_its_scenario_file_reruns(
        user_module: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    out = tmp_path / "o"
    spec = f"{user_module}:Still"
    assert main(["run", str(path), "--planner", spec, "--out", str(out), "--quiet",
                 "--no-rerun"]) == 0
    assert load_scenario(str(out / "scenario.toml")).planner.name == spec
    first = json.loads((out / "metrics.json").read_text())
    assert first["planner"] == "still"
    again = tmp_path / "again"
    assert main(["run", str(out / "scenario.toml"), "--out", str(again), "--quiet",
                 "--no-rerun"]) == 0
    assert json.loads((again / "metrics.json").read_text())["digest"] == first["digest"]
    capsys.readouterr()


@pytest.mark.parametrize("command", [
    ["run", "{path}", "--out", "{out}", "--quiet", "--no-rerun"],
    ["montecarlo", "{path}", "--runs", "1", "--out", "{out}", "--quiet"],
    ["calibrate", "{path}", "--runs", "1", "--levels", "0.5", "--out", "{out}", "--quiet"],
])
def test_cli_bad_spec_is_exit_2_with_one_line(command: list[str], tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    args = [a.format(path=path, out=tmp_path / "o") for a in command]
    assert main([*args, "--planner", "no_such_pkg_xyz:Planner"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "'no_such_pkg_xyz:Planner'" in err and "not found" in err, err
    assert not (tmp_path / "o" / "metrics.json").exists()

