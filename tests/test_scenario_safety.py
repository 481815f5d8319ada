"""Scenario files are data, not code, and cannot make the testbed read or write elsewhere.

- Nothing in a scenario is evaluated: TOML is parsed by :mod:`tomllib`, every
  value is type-checked, and strings that look like Python stay strings (a
  free-text field) or are refused with a one-line error (an enumerated field,
  a number).
- No scenario field names a file. The MJCF models are always the bundled
  ones (:func:`jet_mj.paths.models_dir`); keys that would name a model are
  unknown keys (exit 2), and every string field of the schema is either free
  text used only as a label or an enumerated choice.
- The free-text ``name`` only labels outputs: the default output folder is
  built from a sanitised form of it, so ``name = "../x"`` cannot place files
  outside ``out/``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import sys
import typing
from pathlib import Path

import numpy as np
import pytest

from jet_mj.cli import main
from jet_mj.paths import models_dir
from jet_mj.scenario import Scenario, ScenarioError, load_scenario, resolve, scenario_from_dict

PAYLOADS = [
    "__import__('pathlib').Path('PWNED').touch()",
    "$(touch PWNED)",
    "`touch PWNED`",
    "{{ ''.__class__.__mro__ }}",
    "!!python/object/apply:os.system ['touch PWNED']",
]

TINY = """
name = {name}
description = {description}
duration_s = 0.2
[robots]
count = 2
poses = [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
[targets]
count = 1
states = [[0.0, 3.0, 0.3, 0.0]]
[planner]
name = "placeholder"
"""


def _cli(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(args)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("payload", PAYLOADS)
def test_code_in_free_text_fields_stays_text(payload: str, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "s.toml"
    path.write_text(TINY.format(name=json.dumps(payload), description=json.dumps(payload)))
    scenario = load_scenario(str(path))
    assert scenario.name == payload and scenario.description == payload
    code, _, err = _cli(["run", str(path), "--out", str(tmp_path / "o"), "--quiet",
                         "--no-rerun"])
    assert code == 0, err
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["scenario"] == payload
    assert not list(tmp_path.rglob("PWNED"))


@pytest.mark.parametrize("field", ["sensor.preset", "planner.name", "planner.assignment_cost",
                                   "prior.kind", "planner.alpha", "robots.count", "seed",
                                   "arena.size_m"])
@pytest.mark.parametrize("payload", PAYLOADS[:2])
def test_code_in_other_fields_is_a_clean_error(field: str, payload: str, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "s.toml"
    path.write_text(TINY.format(name='"t"', description='""'))
    for value in (json.dumps(payload), payload):  # a TOML string, and bare (not TOML)
        code, _, err = _cli(["run", str(path), "--out", str(tmp_path / "o"), "--quiet",
                             "--set", f"{field}={value}"])
        assert code == 2, err
        assert field in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.rglob("PWNED")) and not (tmp_path / "o" / "metrics.json").exists()


def _string_fields(cls: type, prefix: str = "") -> list[str]:
    """Dotted paths of every ``str`` field in the schema, list sections included."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint, path = hints[f.name], f"{prefix}{f.name}"
        if hint is str:
            out.append(path)
        elif dataclasses.is_dataclass(hint):
            out += _string_fields(hint, f"{path}.")
        elif typing.get_origin(hint) is tuple:
            for arg in typing.get_args(hint):
                if dataclasses.is_dataclass(arg):
                    out += _string_fields(arg, f"{path}[].")
    return out


# Every string a scenario holds. Only name and description are free text, and
# they are labels; the others are enumerated choices. A new string field could
# name a file: give it containment (no escape from models_dir() or the
# scenario's folder, symlinks resolved) and a test before adding it here.
FREE_TEXT = {"name", "description"}
CHOICES = {"sensor.preset", "planner.name", "planner.assignment_cost", "planner.path_solver",
           "prior.kind",
           "faults[].kind", "faults[].mode", "faults[].channel", "faults[].solver"}


def test_no_scenario_field_can_name_a_file() -> None:
    fields = set(_string_fields(Scenario))
    assert fields <= FREE_TEXT | CHOICES, fields - FREE_TEXT - CHOICES
    assert not any(typing.get_type_hints(Scenario)[f.name] is Path
                   for f in dataclasses.fields(Scenario))


@pytest.mark.parametrize("field", ["sensor.preset", "planner.name", "planner.assignment_cost",
                                   "prior.kind"])
def test_enumerated_strings_refuse_a_path(field: str) -> None:
    section, key = field.split(".")
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        scenario_from_dict({section: {key: str(models_dir() / "diff_drive" / "robot.xml")}})


@pytest.mark.parametrize("key", ["mjcf", "model", "model_path", "robots.mjcf",
                                 "robots.model_xml", "arena.model", "targets.mjcf",
                                 "physics.model_path", "include"])
def test_a_scenario_cannot_name_an_mjcf_file(key: str, tmp_path: Path) -> None:
    target = tmp_path / "evil.xml"
    target.write_text("<mujoco/>")
    path = tmp_path / "s.toml"
    path.write_text(TINY.format(name='"t"', description='""'))
    code, _, err = _cli(["run", str(path), "--out", str(tmp_path / "o"), "--quiet",
                         "--set", f"{key}={json.dumps(str(target))}"])
    assert code == 2 and f"{key}: unknown key" in err, err


def test_the_world_reads_only_the_bundled_models(tmp_path: Path) -> None:
    """Every file Python opens while composing the MJCF lies in models_dir()."""
    from jet_mj.world import World

    payload = "../../../etc/passwd"
    scenario = resolve(scenario_from_dict({
        "name": payload, "description": payload, "robots": {"count": 2}, "targets": {"count": 1},
        "obstacles": [{"center_m": [2.0, 2.0], "half_size_m": [0.5, 0.5]}]}),
        np.random.default_rng(0))
    poses = np.asarray(scenario.robots.poses)
    states = np.asarray(scenario.targets.states)
    World.from_scenario(scenario, poses, states)  # warm-up: imports open their own files
    opened: list[str] = []
    recording = [True]

    def hook(event: str, args: tuple) -> None:
        if recording[0] and event == "open" and isinstance(args[0], str | bytes | Path):
            opened.append(str(args[0]))

    sys.addaudithook(hook)  # audit hooks cannot be removed; the flag switches it off
    try:
        World.from_scenario(scenario, poses, states)
    finally:
        recording[0] = False
    root = models_dir().resolve()
    assert opened, "expected the model files to be opened"
    outside = [p for p in opened if not Path(p).resolve().is_relative_to(root)]
    assert outside == []


def test_the_default_output_folder_stays_under_out(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    path = work / "s.toml"
    path.write_text(TINY.format(name='"../../escaped/x"', description='""'))
    code, _, err = _cli(["run", str(path), "--quiet", "--no-rerun"])
    assert code == 0, err
    written = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("metrics.json"))
    assert written == [Path("a/b/out/escaped_x-seed0/metrics.json")]
