"""The regression tests' statistics and the golden files themselves (fast)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from jet_mj.experiments.montecarlo import child_seeds
from jet_mj.experiments.regression import (
    ADDED_LATER,
    CASES,
    ROOT_SEED,
    STATISTICS,
    bonferroni_z,
    compare,
    compare_means,
    compare_ratio,
    comparisons_count,
    load_golden,
    per_run_values,
    summarise_values,
)

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"


def test_bonferroni_z_for_the_family() -> None:
    assert comparisons_count() == len(CASES) * len(STATISTICS) == 24
    assert bonferroni_z(20) == pytest.approx(3.0233, abs=1e-3)
    assert bonferroni_z(24) == pytest.approx(3.0788, abs=1e-3)
    assert bonferroni_z(1) == pytest.approx(1.95996, abs=1e-4)


def test_mean_test_variance_is_the_permutation_variance() -> None:
    # The SE used is exactly the standard deviation of mean(b) - mean(a) over
    # every relabelling of the pooled values.
    rng = np.random.default_rng(4)
    a, b = rng.exponential(1.0, 4), rng.exponential(1.0, 5)
    both = np.concatenate([a, b])
    diffs = [both[list(set(range(9)) - set(idx))].mean() - both[list(idx)].mean()
             for idx in itertools.combinations(range(9), 4)]
    result = compare_means("x", list(a), list(b), z=2.0)
    assert result.se == pytest.approx(float(np.std(diffs)), rel=1e-12)


def test_mean_test_passes_same_distribution_and_fails_a_shift() -> None:
    rng = np.random.default_rng(0)
    a = list(rng.normal(1.0, 0.3, 12))
    assert compare_means("x", a, a, z=3.0).passed
    assert compare_means("x", a, list(rng.normal(1.0, 0.3, 12)), z=3.0).passed
    assert not compare_means("x", a, [v + 1.0 for v in a], z=3.0).passed
    # A constant golden sample (no losses at all) still has a non-zero tolerance.
    one_loss = compare_means("x", [0.0] * 12, [0.0] * 11 + [2.0], z=3.0)
    assert one_loss.se > 0 and one_loss.passed
    # No value on either side is a pass only when both lack it.
    assert compare_means("x", [None], [None], z=3.0).passed
    assert not compare_means("x", [None], [1.0], z=3.0).passed


def test_ratio_test_uses_the_run_to_run_spread() -> None:
    # All-or-nothing runs: far more spread than independent checks would give.
    hits, checks = [10, 0, 10, 0, 10, 0], [10] * 6
    same = compare_ratio("r", hits, checks, hits, checks, z=3.0)
    assert same.passed and same.new == same.golden == 0.5
    binomial_se = math.sqrt(0.5 * 0.5 * (2 / 60))
    assert same.se > 2 * binomial_se
    homogeneous = [5] * 6
    shifted = compare_ratio("r", homogeneous, checks, [9] * 6, checks, z=3.0)
    assert not shifted.passed  # 0.5 -> 0.9 with little spread
    assert compare_ratio("r", [], [], [], [], z=3.0).passed
    assert not compare_ratio("r", [1], [2], [], [], z=3.0).passed


def test_per_run_values_restrict_the_censored_times() -> None:
    def run(disc: list, all_t, rmse: float | None, confirmed: int, **more) -> dict:
        return {"status": "ok", "seed": 1, "metrics": {
            "horizon_detect_rate": 0.5, "horizon_checks": 4, "track_loss_rate_per_min": 1.0,
            "discovery_time_s": disc, "all_discovered_time_s": all_t,
            "tracking_rmse_m": rmse, "tracks_confirmed": confirmed, "wall_time_s": 3.0,
            **more}}

    values = per_run_values([run([2.0, None, 30.0], None, 0.0, 0),  # a line without GOSPA
                             run([4.0, 6.0, 8.0], 8.0, 0.2, 3, gospa_mean_m=1.25),
                             run([4.0, 6.0, 8.0], 8.0, None, 1, gospa_mean_m=2.0),
                             {"status": "error", "seed": 2}], duration_s=20.0)
    assert values["errors"] == 1 and values["seed"] == [1, 1, 1]
    assert values["discovery_time_restricted_s"] == [pytest.approx(14.0), pytest.approx(6.0),
                                                     pytest.approx(6.0)]
    assert values["all_discovered_time_restricted_s"] == [20.0, 8.0, 8.0]
    # No value, not a perfect one: without a (credited) confirmed track.
    assert values["tracking_rmse_m"] == [None, 0.2, None]
    assert values["gospa_mean_m"] == [None, 1.25, 2.0]
    assert values["horizon_hits"] == [2, 2, 2]


def test_a_golden_file_without_a_statistic_is_read_and_fails_its_comparison() -> None:
    golden = load_golden(GOLDEN_DIR, CASES[0])
    per_run = {k: v for k, v in golden["per_run"].items() if k != "gospa_mean_m"}
    summary = summarise_values(per_run)
    assert "gospa_mean_m" not in summary and "tracking_rmse_m" in summary
    result = compare({"per_run": per_run}, {**per_run, "gospa_mean_m": [1.0] * 12},
                     "gospa_mean_m", z=3.0)
    assert not result.passed and "regen-golden" in result.describe()


@pytest.mark.parametrize("case", CASES, ids=[c.planner for c in CASES])
def test_golden_file_is_consistent(case) -> None:
    golden = load_golden(GOLDEN_DIR, case)  # raises if made for another configuration
    per_run = golden["per_run"]
    assert per_run["errors"] == 0
    assert per_run["seed"] == child_seeds(ROOT_SEED, case.runs)
    for name in ("horizon_hits", "horizon_checks", *[s for s in STATISTICS
                                                     if STATISTICS[s][0] == "mean"]):
        if name in ADDED_LATER and name not in per_run:
            continue  # a golden file made before the statistic (scripts/regen-golden)
        assert len(per_run[name]) == case.runs, name
    assert golden["summary"] == summarise_values(per_run)
