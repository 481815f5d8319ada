"""Physical plausibility: every numeric field has bounds, and budgets keep runs finite.

:data:`jet_mj.scenario_limits.LIMITS` gives each numeric field the range a person would
expect (documented beside the field); budgets bound the planning and MuJoCo
steps, the horizon's steps, the prior's components, the OIs at once and the
clutter per step. So every accepted scenario runs to its end in bounded time
and memory, or is exit 2 naming the field and the value.

- A property test draws, for every field of ``LIMITS``, values across and
  beyond its range (the ends, just past them, 0, +-1e308, subnormals, any
  finite float; any integer for counts), validates them in-process (and
  resolves the scenario, which draws poses and OIs) and asserts that the
  validator accepts or raises :class:`~jet_mj.scenario.ScenarioError` with one
  line, naming the field whenever the value is outside its range.
- A handful of extreme accepted values run for real (``jet-mj run``, JET, 1 s):
  exit 0 or 2, never 1, within a time budget.
- The cases of the issue: ``targets.radius_m = 7`` names ``targets.radius_m``;
  OIs inside a robot or on one another, a duration shorter than ``dt``, and
  ``--out ''`` are exit 2.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jet_mj.cli import main
from jet_mj.scenario import (
    ScenarioError,
    apply_overrides,
    read_scenario_table,
    resolve,
    scenario_from_dict,
)
from jet_mj.scenario_limits import LIMITS

BASE = read_scenario_table("paper-multi")
INTEGER_FIELDS = {"seed", "robots.count", "targets.count",
                  "estimation.untracked_max_components", "faults.count"}
POSES = [[-2.0, -1.0, 1.5708], [-1.0, -1.0, 1.5708], [0.0, -1.0, 1.5708],
         [1.0, -1.0, 1.5708], [2.0, -1.0, 1.5708]]


def _toml(v: float) -> str:
    return repr(v) if isinstance(v, float) else str(v)


def _overrides(field: str, v: float) -> list[str]:
    """``--set`` texts that put ``v`` into ``field`` of paper-multi (with what it needs)."""
    x = _toml(v)
    comp = "weight = 1.0, mean_m = [3.0, 3.0], cov_m2 = [[0.5, 0.0], [0.0, 0.5]]"
    if field == "arena.size_m":
        return [f"arena.size_m=[{x}, {x}]", "robots.poses=[]"]
    if field == "obstacles.center_m":
        return [f"obstacles=[{{center_m = [{x}, 4.0], half_size_m = [0.5, 0.5]}}]"]
    if field == "obstacles.half_size_m":
        return [f"obstacles=[{{center_m = [0.0, 4.0], half_size_m = [{x}, 0.5]}}]"]
    if field == "robots.poses.theta":
        poses = [[p[0], p[1], v] for p in POSES]
        return [f"robots.poses={poses!r}".replace("'", "")]
    if field == "targets.initial_speed_m_s":
        return [f"targets.initial_speed_m_s=[0.0, {x}]", "targets.max_speed_m_s=5.0"]
    if field.startswith("prior.components."):
        name = field.rsplit(".", 1)[1]
        value = {"weight": x, "mean_m": f"[{x}, 0.0]",
                 "cov_m2": f"[[{x}, 0.0], [0.0, {x}]]"}[name]
        text = comp.replace(f"{name} = " + {"weight": "1.0", "mean_m": "[3.0, 3.0]",
                                             "cov_m2": "[[0.5, 0.0], [0.0, 0.5]]"}[name],
                            f"{name} = {value}")
        return ["prior.uniform_weight=0.5", f"prior.components=[{{{text}}}]"]
    if field.startswith("faults."):
        name = field.split(".", 1)[1]
        fault = {"start_s": f'kind = "fix_loss", robot = 0, start_s = {x}, duration_s = 1.0',
                 "duration_s": f'kind = "fix_loss", robot = 0, start_s = 0.0, duration_s = {x}',
                 "factor": f'kind = "target_burst", target = 0, start_s = 0.0, '
                           f'duration_s = 1.0, factor = {x}',
                 "count": f'kind = "extra_targets", start_s = 0.5, duration_s = 1.0, '
                          f'count = {x}',
                 "bias_rad_s": f'kind = "odometry_bias", robot = 0, start_s = 0.0, '
                               f'duration_s = 1.0, bias_rad_s = [{x}, 0.1]'}[name]
        return [f"faults=[{{{fault}}}]"]
    return [f"{field}={x}"]


def _values(field: str) -> st.SearchStrategy:
    lo, hi = LIMITS[field]
    if field in INTEGER_FIELDS:
        return st.one_of(st.integers(int(lo) - 20, int(min(hi, 10**6)) + 20),
                         st.sampled_from([int(lo), int(hi), int(hi) + 1, int(lo) - 1, 0, -1,
                                          10**15, -(10**15), 2**63 - 1]))
    span = hi - lo
    edges = [lo, hi, math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf), 0.0, -0.0,
             1.0, -1.0, 1e308, -1e308, 5e-324, 1e-9, lo + span / 2]
    return st.one_of(st.sampled_from(edges),
                     st.floats(lo - span, hi + span, allow_nan=False, allow_infinity=False),
                     st.floats(allow_nan=False, allow_infinity=False))


@st.composite
def field_value(draw: st.DrawFn) -> tuple[str, float]:
    field = draw(st.sampled_from(sorted(LIMITS)))
    return field, draw(_values(field))


def _named(field: str) -> str:
    """How the error names ``field`` (``faults[0].start_s``, ``robots.poses[0]``)."""
    if field == "robots.poses.theta":
        return "robots.poses[0]"
    if field.startswith("faults."):
        return field.replace("faults.", "faults[0].")
    return field


def _outside(field: str, v: float) -> bool:
    lo, hi = LIMITS[field]
    return not (lo <= v <= hi)


@settings(max_examples=800, deadline=None, derandomize=True)
@given(case=field_value())
def test_every_numeric_field_is_accepted_or_a_clear_error(case: tuple[str, float]) -> None:
    field, v = case
    overrides = _overrides(field, v)
    try:
        scenario = scenario_from_dict(apply_overrides(BASE, overrides))
        resolve(scenario, np.random.default_rng(0))
    except ScenarioError as exc:
        msg = str(exc)
        assert "\n" not in msg, msg
        if _outside(field, v):
            assert _named(field) in msg, (overrides, msg)
        return
    assert not _outside(field, v) or field == "prior.expected_count" and v < 0, overrides


def test_every_limit_names_a_field_of_the_schema() -> None:
    """No stale entries: each range is used by a field the property test can set."""
    geometric = {"obstacles.half_size_m": 0.5, "obstacles.center_m": 1.0,
                 "robots.poses.theta": 1.0, "targets.radius_m": 0.3,
                 "robots.footprint_radius_m": 0.3, "robots.min_spacing_m": 1.5,
                 "robots.count": 5, "targets.count": 3, "faults.count": 3,
                 "prior.exclusion_radius_m": 3.0, "duration_s": 60.0,
                 "physics.sim_dt_s": 0.001, "physics.control_dt_s": 0.01,
                 "planner.dt_s": 0.2, "planner.horizon_s": 4.0, "faults.factor": 2.0,
                 "sensor.clutter_rate": 5.0}
    for field in LIMITS:
        lo, hi = LIMITS[field]
        mid = int((lo + min(hi, 10**6)) // 2) if field in INTEGER_FIELDS else (lo + hi) / 2
        value = geometric.get(field, mid)
        assert LIMITS[field][0] <= value <= LIMITS[field][1], field
        # A value inside the range is valid; the override reaches the field.
        scenario = scenario_from_dict(apply_overrides(BASE, _overrides(field, value)))
        assert repr(value) in repr(scenario) or str(value) in repr(scenario), field


# The issue's cases --------------------------------------------------------------------


def _cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(args)
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize(("overrides", "needle"), [
    (["targets.radius_m=7.0"], "targets.radius_m = 7.0"),
    (["targets.radius_m=1.9", "arena.size_m=[3.0, 3.0]", "robots.poses=[]",
      "robots.count=1", "targets.allow_more_than_robots=true"], "targets.radius_m = 1.9"),
    (["targets.states=[[-2.0, -1.1, 0.0, 0.0], [4.0, 4.0, 0.0, 0.0], [3.0, 3.0, 0.0, 0.0]]"],
     "targets.states[0]"),
    (["targets.states=[[4.0, 4.0, 0.0, 0.0], [4.0, 4.1, 0.0, 0.0], [3.0, 3.0, 0.0, 0.0]]"],
     "targets.states[1]"),
    (["duration_s=0.05"], "duration_s = 0.05"),
    (["duration_s=1e9"], "duration_s = 1000000000.0"),
    (["physics.sim_dt_s=1e-9"], "physics.sim_dt_s"),
    (["duration_s=3600", "physics.sim_dt_s=0.001", "physics.control_dt_s=0.02"],
     "MuJoCo steps"),
    (["sensor.clutter_rate=1e6"], "sensor.clutter_rate"),
    (["sensor.clutter_rate=20.0", "robots.count=6", "robots.poses=[]"],
     "false alarms per step"),
    (["arena.size_m=[1e308, 1e308]"], "arena.size_m[0]"),
    (["robots.max_speed_m_s=1e308"], "robots.max_speed_m_s"),
    (["estimation.untracked_max_components=1000000000000000"],
     "estimation.untracked_max_components"),
    (["planner.separation_m=1e308"], "planner.separation_m"),
    (["planner.nbv_lookahead_m=1e308"], "planner.nbv_lookahead_m"),
    (["planner.horizon_s=20.0"], "planner.horizon_s"),
    (["prior.exclusion_radius_m=40.0"], "prior.exclusion_radius_m"),
    (["prior.uniform_weight=0.5",
      "prior.components=[{weight = 1.0, mean_m = [0.0, 0.0], cov_m2 = [[1e308, 0.0], "
      "[0.0, 1e308]]}]"], "prior.components.cov_m2"),
    (['faults=[{kind = "extra_targets", start_s = 1.0, duration_s = 1.0, count = 64}]'],
     "faults[0].count"),
    (['faults=[{kind = "extra_targets", start_s = 1.0, duration_s = 1.0, count = 40}]',
      "targets.radius_m=1.0"], "do not fit"),
], ids=["OI radius 7", "OI radius in a small arena", "OI inside a robot", "OIs overlap",
        "duration below dt", "duration 1e9", "sim dt 1e-9", "physics steps", "clutter 1e6",
        "clutter per step", "arena 1e308", "speed 1e308", "components 1e15",
        "separation 1e308", "look-ahead 1e308", "horizon steps", "exclusion of everything",
        "prior covariance 1e308", "extra OIs at once", "extra OIs do not fit"])
def test_the_issue_cases_are_exit_2_naming_the_field(
        overrides: list[str], needle: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    args = ["run", "paper-multi", "--out", str(tmp_path / "o"), "--quiet", "--no-rerun"]
    for o in overrides:
        args += ["--set", o]
    code, err = _cli(args, capsys)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert needle in err, err
    assert not (tmp_path / "o" / "metrics.json").exists()


@pytest.mark.parametrize("argv", [
    ["run", "paper-multi", "--out", ""],
    ["run", "paper-multi", "--out", "  "],
    ["montecarlo", "paper-multi", "--runs", "1", "--out", ""],
    ["calibrate", "paper-multi", "--runs", "1", "--out", ""],
], ids=["run", "run blank", "montecarlo", "calibrate"])
def test_an_empty_out_is_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _cli([*argv, "--quiet"], capsys)
    assert code == 2 and "--out" in err and len(err.splitlines()) == 1, err


def test_a_drawn_robot_keeps_clear_of_a_given_oi() -> None:
    table = apply_overrides(BASE, ["robots.poses=[]", "robots.count=8",
                                   "targets.states=[[0.0, 0.0, 0.0, 0.0], [2.0, 2.0, 0.0, 0.0],"
                                   " [-2.0, 2.0, 0.0, 0.0]]"])
    for seed in range(20):  # resolve re-validates: an overlap would raise
        resolve(scenario_from_dict(table), np.random.default_rng(seed))


def test_a_drawn_oi_keeps_clear_of_the_robots() -> None:
    """Even with ``targets.min_robot_distance_m = 0`` a solid OI never starts inside a robot."""
    table = apply_overrides(BASE, ["targets.min_robot_distance_m=0", "targets.count=5"])
    for seed in range(100):
        resolve(scenario_from_dict(table), np.random.default_rng(seed))


# Extreme accepted values, run for real ------------------------------------------------

EXTREMES = [
    ["arena.size_m=[50.0, 50.0]"],
    ["robots.count=32", "robots.poses=[]", "arena.size_m=[20.0, 20.0]"],
    ["robots.max_speed_m_s=5.0", "targets.max_speed_m_s=5.0",
     "targets.initial_speed_m_s=[5.0, 5.0]"],
    ["sensor.range_m=50.0", "sensor.sigma_m=10.0"],
    ["sensor.clutter_rate=20.0"],
    ["estimation.untracked_max_components=256"],
    ["physics.sim_dt_s=0.0001", "physics.control_dt_s=0.0001"],
    ["planner.horizon_s=10.0", "planner.nbv_lookahead_m=50.0", "planner.separation_m=50.0"],
    ["targets.radius_m=1.0", "robots.footprint_radius_m=0.45"],
    ["prior.uniform_weight=0.5", "prior.components=[{weight = 1e6, mean_m = [1000.0, -1000.0],"
     " cov_m2 = [[10000.0, 0.0], [0.0, 10000.0]]}]"],
    ['faults=[{kind = "extra_targets", start_s = 0.2, duration_s = 1.0, count = 61}]'],
]


@pytest.mark.slow
@pytest.mark.parametrize("overrides", EXTREMES, ids=[e[0].split("=")[0] for e in EXTREMES])
def test_extreme_accepted_values_run_to_the_end(overrides: list[str], tmp_path: Path) -> None:
    args = [sys.executable, "-m", "jet_mj.cli", "run", "paper-multi", "--planner", "jet",
            "--duration", "1", "--quiet", "--no-rerun", "--out", str(tmp_path / "o")]
    for o in overrides:
        args += ["--set", o]
    tic = time.monotonic()
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert proc.returncode in (0, 2), proc.stderr[-2000:]
    assert "internal error" not in proc.stderr
    assert time.monotonic() - tic < 600
