"""Scenario text: encodings, nesting, and the resolved scenario.toml round trip.

- A scenario file that is not UTF-8 is exit 2 naming the file.
- Tables or arrays nested deeper than :data:`jet_mj.scenario_toml.MAX_NESTING`, in a
  file or a ``--set`` value, are exit 2 (never a ``RecursionError``, also not
  from the copy ``apply_overrides`` makes).
- :func:`jet_mj.scenario.dump_scenario` escapes every control character, so
  ``name`` and ``description`` with any Unicode text load back unchanged
  (a property test over arbitrary text).
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_cli_errors import VALID

from jet_mj.atomic_io import write_text_atomic
from jet_mj.cli import main
from jet_mj.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    dump_scenario,
    load_scenario,
    scenario_from_dict,
)
from jet_mj.scenario_toml import MAX_NESTING


def _cli(args: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(args)
    return code, err.getvalue()


def _run(path: Path, tmp_path: Path, *extra: str) -> tuple[int, str]:
    return _cli(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-rerun",
                 "--planner", "placeholder", *extra])


@pytest.mark.parametrize("data", [
    VALID.replace('"tiny"', '"caf\xe9"').encode("latin-1"),
    b"\xff\xfe" + VALID.encode("utf-16-le"),
    VALID.encode() + b"\n# \x80\n",
], ids=["latin-1", "utf-16", "stray byte"])
def test_a_file_that_is_not_utf8_is_exit_2_naming_it(data: bytes, tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_bytes(data)
    code, err = _run(path, tmp_path)
    assert code == 2 and err.count("\n") == 1, err
    assert str(path) in err and "not UTF-8" in err
    assert not (tmp_path / "out" / "metrics.json").exists()


DEEP = 100_000


@pytest.mark.parametrize("text", [
    "x = " + "[" * DEEP + "]" * DEEP,
    "x = " + "{a = " * DEEP + "1" + "}" * DEEP,
    "[" + ".".join(["a"] * 5000) + "]\nb = 1",
    "name = \"t\"\n[robots]\nposes = " + "[" * (MAX_NESTING + 2) + "]" * (MAX_NESTING + 2),
], ids=["arrays", "inline tables", "dotted tables", "just past the limit"])
def test_deep_nesting_in_a_file_is_exit_2(text: str, tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(VALID + "\n" + text if not text.startswith("name") else text)
    code, err = _run(path, tmp_path)
    assert code == 2 and err.count("\n") == 1, err[-400:]
    assert "nested" in err and str(path) in err


@pytest.mark.parametrize("value", ["[" * DEEP + "]" * DEEP, "[" * 40 + "]" * 40])
def test_deep_nesting_in_a_set_value_is_exit_2(value: str, tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(VALID)
    code, err = _run(path, tmp_path, "--set", f"robots.poses={value}")
    assert code == 2 and err.count("\n") == 1 and "nested" in err, err[-400:]
    code, err = _run(path, tmp_path, "--set", ".".join(["a"] * 5000) + "=1")
    assert code == 2 and err.count("\n") == 1 and "nested" in err, err[-400:]


def test_apply_overrides_refuses_a_table_too_deep_to_copy() -> None:
    table: dict = {}
    node = table
    for _ in range(DEEP):
        node["a"] = {}
        node = node["a"]
    with pytest.raises(ScenarioError, match="nested deeper"):
        apply_overrides(table, ["seed=1"])


def test_text_with_a_lone_surrogate_is_refused() -> None:
    """``--set name=...`` from argv bytes that are not UTF-8 (surrogate escapes)."""
    with pytest.raises(ScenarioError, match="name"):
        scenario_from_dict({"name": "ab\udcff"})


CONTROL = "".join(chr(c) for c in [*range(0x20), 0x7F])


def test_every_control_character_is_escaped_and_loads_back(tmp_path: Path) -> None:
    s = Scenario(name=f'a"b\\c{CONTROL}', description=f"{CONTROL}\u2028\x85\U0001F600")
    text = dump_scenario(s)
    assert not any(c in text for c in CONTROL.replace("\n", "")), "a raw control character"
    path = tmp_path / "scenario.toml"
    path.write_text(text, encoding="utf-8")
    assert load_scenario(str(path)) == s


@settings(max_examples=200, deadline=None, derandomize=True)
@given(name=st.text(), description=st.text())
def test_any_unicode_name_and_description_round_trip(name: str, description: str) -> None:
    s = Scenario(name=name, description=description)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scenario.toml"
        write_text_atomic(path, dump_scenario(s))
        back = load_scenario(str(path))
    assert back.name == name and back.description == description
    assert back == s
