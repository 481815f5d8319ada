"""Seeded Monte Carlo sweeps compared with the golden summaries in tests/golden/.

Each (planner, statistic) is one test; the tolerance of each is a two-sample
test at a Bonferroni-corrected level (``jet_mj.experiments.regression``).
When a planner's behaviour changes on purpose, regenerate the golden files
with ``scripts/regen-golden`` (README, "Regression tests").
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from jet_mj.experiments.montecarlo import child_seeds
from jet_mj.experiments.regression import (
    CASES,
    ROOT_SEED,
    STATISTICS,
    Case,
    compare,
    load_golden,
    run_case,
)

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"
_SWEEPS: dict[str, dict[str, Any]] = {}


def _sweep(case: Case, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The case's new sweep, run once per pytest run (2 workers: CI has 2 cores)."""
    if case.planner not in _SWEEPS:
        _SWEEPS[case.planner] = run_case(case, tmp_path_factory.mktemp(case.planner),
                                         workers=2)
    return _SWEEPS[case.planner]


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c.planner for c in CASES])
def test_sweep_runs_the_golden_seeds_without_errors(
        case: Case, tmp_path_factory: pytest.TempPathFactory) -> None:
    golden = load_golden(GOLDEN_DIR, case)
    new = _sweep(case, tmp_path_factory)
    assert new["errors"] == 0
    assert new["seed"] == golden["per_run"]["seed"] == child_seeds(ROOT_SEED, case.runs)


@pytest.mark.slow
@pytest.mark.parametrize("statistic", list(STATISTICS))
@pytest.mark.parametrize("case", CASES, ids=[c.planner for c in CASES])
def test_statistic_matches_golden(case: Case, statistic: str,
                                  tmp_path_factory: pytest.TempPathFactory) -> None:
    golden = load_golden(GOLDEN_DIR, case)
    result = compare(golden, _sweep(case, tmp_path_factory), statistic)
    print(f"{case.planner} {result.describe()}")
    assert result.passed, (f"{case.planner} {result.describe()}; if the change is intended, "
                           "regenerate with scripts/regen-golden and put the printed summary "
                           "diff in the commit message")
