"""Property-based tests: random valid scenarios run cleanly, random invalid ones exit 2.

Valid scenarios are drawn as ``--set``-style overrides (arena size, n robots,
m <= n OIs, speeds, noise, alpha, T, obstacles, sensor, planner) applied to
the defaults, built by the public scenario API, and run for 5 simulated
seconds. Each must finish without an exception, without a NaN or inf in any
state or metric, and with every covariance symmetric positive definite: the
robots' pose covariances (EpisodeResult.estimated_covs and every step's
snapshot), the confirmed tracks' and the untracked mixture's.

Invalid scenarios take a small valid file and break exactly one field (a bad
value, a wrong type, or an unknown key); ``jet-mj run`` must exit 2 with one
line on stderr naming that field, and write nothing.

``derandomize=True`` makes the examples the same on every run (reproducible in
CI); ``deadline=None`` because an episode takes seconds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import typing
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from spd import is_spd
from test_cli_errors import VALID

from jet_mj.cli import main
from jet_mj.episode import run_episode
from jet_mj.record.snapshot import StepSnapshot
from jet_mj.scenario import PLANNERS, Scenario, apply_overrides, scenario_from_dict

# --------------------------------------------------------------------------------------
# Valid scenarios
# --------------------------------------------------------------------------------------


def _r(x: float, digits: int = 2) -> float:
    return round(x, digits)


PLANNERS_DRAWN = ["jet", "jet", "lawnmower", "explore-then-track", "greedy-nbv"]


@st.composite
def valid_overrides(draw: st.DrawFn) -> list[str]:
    """``KEY=VALUE`` overrides of the defaults that make a valid 5 s scenario."""
    w = _r(draw(st.floats(6.0, 14.0)), 1)
    h = _r(draw(st.floats(6.0, 14.0)), 1)
    n = draw(st.integers(1, 4))
    m = draw(st.integers(0, n))
    dt = 0.1
    horizon_steps = draw(st.integers(2, 30))
    lo = _r(draw(st.floats(0.0, 0.4)))
    t_max = _r(draw(st.floats(max(lo, 0.2), 0.8)))
    hi = _r(draw(st.floats(lo, t_max)))
    planner = draw(st.sampled_from(PLANNERS_DRAWN))
    presets = ["paper", "forward-camera"]
    out = [
        f"seed={draw(st.integers(0, 2**16))}",
        "duration_s=5.0",
        f"arena.size_m=[{w}, {h}]",
        f"robots.count={n}",
        f"robots.max_speed_m_s={_r(draw(st.floats(0.5, 1.5)))}",
        f"targets.count={m}",
        "targets.min_robot_distance_m=1.5",
        f"targets.max_speed_m_s={t_max}",
        f"targets.initial_speed_m_s=[{lo}, {hi}]",
        f"targets.accel_noise_q={_r(draw(st.floats(0.0, 0.2)), 3)}",
        f"targets.initially_tracked={str(draw(st.booleans())).lower()}",
        f'sensor.preset="{draw(st.sampled_from(presets))}"',
        f"sensor.range_m={_r(draw(st.floats(1.0, 3.0)))}",
        f"sensor.fov_deg={_r(draw(st.floats(60.0, 360.0)), 1)}",
        f"sensor.sigma_m={_r(draw(st.floats(0.3, 1.0)))}",
        f"sensor.noise_range_m={_r(draw(st.floats(0.0, 0.2)), 3)}",
        f"sensor.noise_bearing_rad={_r(draw(st.floats(0.0, 0.1)), 3)}",
        f"sensor.clutter_rate={_r(draw(st.floats(0.0, 0.5)))}",
        f'planner.name="{planner}"',
        f"planner.dt_s={dt}",
        f"planner.horizon_s={_r(horizon_steps * dt, 1)}",
        f"planner.alpha={_r(draw(st.floats(0.05, 0.95)))}",
        f"planner.separation_m={_r(draw(st.floats(0.5, 3.0)))}",
        f"planner.nbv_lookahead_m={draw(st.sampled_from([0.0, 4.0]))}",
        f"estimation.wheel_speed_noise_std_rad_s={_r(draw(st.floats(0.05, 0.5)))}",
        f"estimation.fix_std_m={_r(draw(st.floats(0.01, 0.3)))}",
        f"estimation.fix_rate_hz={draw(st.sampled_from([0.0, 1.0, 5.0, 10.0]))}",
        f"estimation.untracked_max_components={draw(st.sampled_from([16, 32, 64]))}",
    ]
    obstacles = []
    for _ in range(draw(st.integers(0, 2))):
        hx, hy = _r(draw(st.floats(0.2, 1.0))), _r(draw(st.floats(0.2, 1.0)))
        cx = _r(draw(st.floats(-w / 2 + hx + 0.1, w / 2 - hx - 0.1)))
        cy = _r(draw(st.floats(-h / 2 + hy + 0.1, h / 2 - hy - 0.1)))
        obstacles.append(f"{{center_m = [{cx}, {cy}], half_size_m = [{hx}, {hy}]}}")
    if obstacles:
        out.append(f"obstacles=[{', '.join(obstacles)}]")
    return out


class _Checker:
    """Checks every planning step: finite states, SPD covariances."""

    def __init__(self) -> None:
        self.problems: list[str] = []
        self.steps = 0

    def _bad(self, what: str) -> None:
        if len(self.problems) < 10:
            self.problems.append(what)

    def log_step(self, snap: StepSnapshot) -> None:
        self.steps += 1
        t = snap.t_s
        for name in ("robot_poses_true", "robot_poses_est", "target_states_true",
                     "tracking_error_m"):
            if not np.all(np.isfinite(getattr(snap, name))):
                self._bad(f"t={t:.1f}: {name} not finite")
        for i, p in enumerate(snap.robot_covs):
            if not is_spd(p):
                self._bad(f"t={t:.1f}: robot {i} pose covariance not SPD: {p.tolist()}")
        for tr in snap.tracks:
            if not np.all(np.isfinite(tr.mean)):
                self._bad(f"t={t:.1f}: track {tr.id} mean not finite")
            if not is_spd(tr.cov):
                self._bad(f"t={t:.1f}: track {tr.id} covariance not SPD: {tr.cov.tolist()}")
        mix = snap.untracked
        if not (np.all(np.isfinite(mix.weights)) and np.all(np.isfinite(mix.means))):
            self._bad(f"t={t:.1f}: untracked mixture not finite")
        for j, s in enumerate(np.asarray(mix.covs)):
            if not is_spd(s):
                self._bad(f"t={t:.1f}: untracked component {j} not SPD")
        if not (math.isfinite(snap.untracked_scale) and math.isfinite(snap.expected_untracked)):
            self._bad(f"t={t:.1f}: untracked scale or expected count not finite")

    def on_tick(self, world, t_s: float) -> None:
        pass

    def close(self) -> None:
        pass

    def abort(self) -> None:
        pass


def _finite_metrics(metrics: dict) -> list[str]:
    bad = []
    for name, value in metrics.items():
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, float) and not math.isfinite(v):
                bad.append(name)
    return bad


@pytest.mark.slow
@settings(max_examples=12, deadline=None, derandomize=True, print_blob=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(overrides=valid_overrides())
def test_random_valid_scenarios_run_cleanly(overrides: list[str]) -> None:
    scenario = scenario_from_dict(apply_overrides({}, overrides))
    checker = _Checker()
    result = run_episode(scenario, recorders=[checker])
    note = f"overrides: {overrides}"
    assert checker.steps == round(scenario.duration_s / scenario.planner.dt_s), note
    assert not checker.problems, (note, checker.problems)
    assert _finite_metrics(result.metrics) == [], note
    for name in ("times_s", "robot_poses", "estimated_poses", "estimated_covs",
                 "target_states", "reference_positions"):
        assert np.all(np.isfinite(getattr(result, name))), (note, name)
    for k, covs in enumerate(result.estimated_covs):
        for i, p in enumerate(covs):
            assert is_spd(p), (note, f"estimated_covs[{k}, {i}]")
    json.dumps(result.metrics, allow_nan=False)  # what metrics.json needs


def test_jet_with_the_forward_camera_runs() -> None:
    """Found by the property test: JET once refused the forward camera's discs."""
    scenario = scenario_from_dict(apply_overrides({}, [
        "duration_s=1.0", "robots.count=2", "targets.count=1",
        'sensor.preset="forward-camera"', "sensor.fov_deg=90.0", 'planner.name="jet"']))
    result = run_episode(scenario)
    assert _finite_metrics(result.metrics) == []


# --------------------------------------------------------------------------------------
# Invalid scenarios
# --------------------------------------------------------------------------------------

BASE = VALID  # the tiny valid scenario of the CLI error tests

NON_FINITE = ["nan", "inf", "-inf"]
POSITIVE = ["duration_s", "arena.wall_height_m", "arena.wall_thickness_m",
            "robots.min_spacing_m", "robots.max_speed_m_s", "robots.footprint_radius_m",
            "targets.max_speed_m_s", "targets.radius_m", "sensor.range_m", "sensor.sigma_m",
            "planner.dt_s", "planner.horizon_s", "planner.separation_m", "physics.sim_dt_s",
            "physics.control_dt_s", "estimation.wheel_speed_noise_std_rad_s",
            "estimation.fix_std_m", "estimation.loss_threshold_m2", "estimation.loss_timeout_s"]
NON_NEGATIVE = ["targets.accel_noise_q", "targets.min_robot_distance_m", "sensor.noise_range_m",
                "sensor.noise_range_per_m", "sensor.noise_bearing_rad", "sensor.clutter_rate",
                "estimation.fix_rate_hz", "estimation.slip_noise_xy_m2_s",
                "estimation.untracked_diffusion_m2_s", "prior.exclusion_radius_m",
                "planner.nbv_lookahead_m"]
CHOICES = {"sensor.preset": ("paper", "forward-camera"), "planner.name": PLANNERS,
           "prior.kind": ("uniform", "mixture")}
HOSTILE = "__import__('os').system('touch PWNED')"


def _toml(v: typing.Any) -> str:
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


@st.composite
def bad_value(draw: st.DrawFn) -> tuple[str, str]:
    """(``--set`` text, field the message must name): one field, one bad value."""
    kind = draw(st.sampled_from(["positive", "non_negative", "alpha", "fov", "count",
                                 "choice", "horizon"]))
    if kind == "positive":
        field = draw(st.sampled_from(POSITIVE))
        value = draw(st.one_of(st.sampled_from(["0", "0.0", *NON_FINITE]),
                               st.floats(-1e6, -1e-6).map(repr)))
    elif kind == "non_negative":
        field = draw(st.sampled_from(NON_NEGATIVE))
        value = draw(st.one_of(st.sampled_from(NON_FINITE),
                               st.floats(-1e6, -1e-6).map(repr)))
    elif kind == "alpha":
        field = "planner.alpha"
        value = draw(st.one_of(st.sampled_from(["0.0", "1.0", "nan"]),
                               st.floats(1.0, 1e3).map(repr), st.floats(-1e3, 0.0).map(repr)))
    elif kind == "fov":
        field = "sensor.fov_deg"
        value = draw(st.one_of(st.floats(360.001, 1e4).map(repr),
                               st.floats(-1e4, 0.0).map(repr)))
    elif kind == "count":
        field = draw(st.sampled_from(["robots.count", "targets.count",
                                      "estimation.untracked_max_components", "seed"]))
        low = {"robots.count": 0, "targets.count": -1,
               "estimation.untracked_max_components": 0, "seed": -1}[field]
        value = str(draw(st.integers(-10**6, low)))
    elif kind == "choice":
        field = draw(st.sampled_from(sorted(CHOICES)))
        text = draw(st.one_of(st.just(HOSTILE), st.just("../../models/evil.xml"),
                              st.text(st.characters(codec="ascii", exclude_categories=["Cc"]),
                                      max_size=20)))
        if text in CHOICES[field]:
            text += "x"
        value = _toml(text)
    else:  # horizon: not a multiple of dt = 0.1
        field = "planner.horizon_s"
        k = draw(st.integers(1, 50))
        value = repr(round(k * 0.1 + draw(st.sampled_from([0.03, 0.05, 0.07])), 3))
    return f"{field}={value}", field


def _leaf_fields() -> list[tuple[str, typing.Any]]:
    """(dotted path, type hint) of every scalar or fixed-length field of the schema."""
    out = []
    for f in dataclasses.fields(Scenario):
        hint = typing.get_type_hints(Scenario)[f.name]
        if dataclasses.is_dataclass(hint):
            for g in dataclasses.fields(hint):
                sub = typing.get_type_hints(hint)[g.name]
                out.append((f"{f.name}.{g.name}", sub))
        else:
            out.append((f.name, hint))
    return out


LEAVES = _leaf_fields()
WRONG = {
    float: ['"1.5"', "true", "[1.0]", "{x = 1.0}"],
    int: ["1.5", '"2"', "true", "[1]"],
    bool: ["1", '"yes"', "[true]", "0.0"],
    str: ["1", "true", '["a"]', "{a = 1}"],
    "tuple": ["1.0", '"1.0"', "true", "{a = 1}"],
    "table": ["1", '"x"', "[1, 2]", "true"],
}


@st.composite
def wrong_type(draw: st.DrawFn) -> tuple[str, str]:
    path, hint = draw(st.sampled_from(LEAVES))
    if dataclasses.is_dataclass(hint):
        key = "table"
    elif typing.get_origin(hint) is tuple:
        key = "tuple"
    else:
        key = hint
    return f"{path}={draw(st.sampled_from(WRONG[key]))}", path


ANY_VALUE = ["1", "1.5", "true", '"x"', "[1]", "{a = 1}"]


@st.composite
def unknown_key(draw: st.DrawFn) -> tuple[str, str]:
    sections = [f.name for f in dataclasses.fields(Scenario)
                if dataclasses.is_dataclass(typing.get_type_hints(Scenario)[f.name])]
    section = draw(st.sampled_from(["", *sections]))
    names = ({f.name for f in dataclasses.fields(Scenario)} if not section else
             {f.name for f in dataclasses.fields(typing.get_type_hints(Scenario)[section])})
    key = draw(st.from_regex(r"[a-z][a-z0-9_]{0,15}", fullmatch=True).filter(
        lambda k: k not in names))
    path = f"{section}.{key}" if section else key
    return f"{path}={draw(st.sampled_from(ANY_VALUE))}", f"{path}: unknown key"


@pytest.fixture(scope="module")
def base_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("invalid") / "s.toml"
    path.write_text(BASE)
    return path


def _run_cli(args: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(args)
    return code, err.getvalue()


def test_the_base_of_the_invalid_cases_is_valid(base_file: Path, tmp_path: Path) -> None:
    code, err = _run_cli(["run", str(base_file), "--out", str(tmp_path / "o"), "--quiet",
                          "--no-rerun", "--planner", "placeholder"])
    assert code == 0, err


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=st.one_of(bad_value(), wrong_type(), unknown_key()))
def test_random_invalid_scenarios_exit_2_naming_the_field(case: tuple[str, str],
                                                          base_file: Path) -> None:
    override, field = case
    out = base_file.parent / "out"
    code, err = _run_cli(["run", str(base_file), "--out", str(out), "--quiet", "--no-rerun",
                          "--set", override])
    lines = err.strip().splitlines()
    assert code == 2, (override, err)
    assert len(lines) == 1, (override, err)
    assert field in lines[0], (override, err)
    assert "Traceback" not in err and "internal error" not in err
    assert not (out / "metrics.json").exists()
