"""Compiled path functions (jet_mj.codegen): same results, a cache, and safe fallbacks.

Compilation is a speed change only, so the checks are of identity: a compiled
and an interpreted path optimiser return bit-identical plans on the same
sequence of problems, and an episode's metrics digest is the same either way.
The fallbacks (no compiler, a failing compiler, a corrupt cached library, the
switch turned off) must leave the interpreted functions working, never raise.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from jet_mj import codegen
from jet_mj.episode import run_episode
from jet_mj.planning.jet import JetPlanner
from jet_mj.scenario import load_scenario


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("JET_MJ_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("JET_MJ_CODEGEN", raising=False)
    return tmp_path / "cache"


def _square() -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("square_sum", [x], [ca.sumsqr(ca.sin(x))])


needs_cc = pytest.mark.skipif(codegen._compiler() is None, reason="no C compiler on PATH")


@needs_cc
def test_compiles_once_then_reuses_the_library(cache: Path) -> None:
    f = _square()
    compiled, why = codegen.compile_functions([f], "t")
    assert why == "compiled" and compiled is not None
    x = np.array([0.3, -1.2, 2.5])
    assert float(compiled["square_sum"](x)) == float(f(x))  # bit for bit
    again, why2 = codegen.compile_functions([f], "t")
    assert why2 == "cached" and again is not None
    assert len(list(cache.glob("t_*.so"))) == 1
    assert not [p for p in cache.iterdir() if p.is_dir()]  # no temporary folder left


@needs_cc
def test_a_corrupt_library_is_reported_and_rebuilt(cache: Path) -> None:
    f = _square()
    codegen.compile_functions([f], "t")
    (lib,) = cache.glob("t_*.so")
    lib.write_bytes(b"not a shared library")
    compiled, why = codegen.compile_functions([f], "t")
    assert compiled is None and why.startswith(f"loading {lib.name} failed")
    assert not lib.exists()
    compiled, why = codegen.compile_functions([f], "t")
    assert why == "compiled" and compiled is not None


def test_fallbacks_give_a_reason_and_never_raise(cache: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    f = _square()
    monkeypatch.setenv("JET_MJ_CODEGEN", "off")
    assert codegen.compile_functions([f], "t") == (None, "JET_MJ_CODEGEN is off")
    monkeypatch.setenv("JET_MJ_CODEGEN", "1")
    monkeypatch.setenv("CC", "false")  # a compiler that always fails
    compiled, why = codegen.compile_functions([f], "t")
    assert compiled is None and why.startswith("false failed"), why
    monkeypatch.setenv("CC", "")
    monkeypatch.setenv("PATH", "")
    assert codegen.compile_functions([f], "t") == (None,
                                                   "no C compiler (cc, gcc or $CC) on PATH")
    # The planner then runs on the interpreted functions.
    planner = JetPlanner(load_scenario("paper-multi"))
    assert planner.paths[0].codegen.startswith("no C compiler")


@needs_cc
def test_duplicate_names_are_refused(cache: Path) -> None:
    with pytest.raises(ValueError, match="distinct"):
        codegen.compile_functions([_square(), _square()], "t")


def _plans(monkeypatch: pytest.MonkeyPatch, switch: str) -> tuple[str, list[np.ndarray]]:
    """The reference states of every path solve of a short paper-multi episode."""
    monkeypatch.setenv("JET_MJ_CODEGEN", switch)
    states: list[np.ndarray] = []

    class Keep:
        def log_step(self, snap) -> None:
            states.extend(np.asarray(r.states) for r in snap.references)

        def on_tick(self, *_a) -> None: ...
        def close(self) -> None: ...
        def abort(self) -> None: ...

    result = run_episode(load_scenario("paper-multi", ["duration_s=3"]), recorders=[Keep()])
    return result.metrics["digest"], states


@pytest.mark.slow
@needs_cc
def test_compiled_and_interpreted_plans_are_bit_identical(cache: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    assert JetPlanner(load_scenario("paper-multi")).paths[0].codegen in ("compiled", "cached")
    digest_on, on = _plans(monkeypatch, "1")
    digest_off, off = _plans(monkeypatch, "0")
    assert len(on) == len(off) > 100
    assert all(np.array_equal(a, b) for a, b in zip(on, off, strict=True))
    assert digest_on == digest_off
