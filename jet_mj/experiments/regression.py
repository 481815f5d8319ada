"""Regression checks on tracking-loss rates against golden Monte Carlo summaries.

A *golden file* (``tests/golden/<planner>.json``) holds a small seeded sweep
of one planner on ``paper-multi``: its configuration (scenario, root seed,
runs, duration), the per-run values of every compared statistic, and their
summary. ``tests/regression/`` runs the same sweep again and compares.

Runs are deterministic, so on one machine with unchanged code every value
repeats exactly. The tolerances are for *legitimate small changes* (another
machine's floating point, a refactor that perturbs a trajectory): any such
change decorrelates a closed-loop episode within seconds, so the new sweep is
treated as a fresh sample from the planner's distribution and each statistic
gets a two-sample test of "same distribution" at a stated level:

* means of per-run values (``track_loss_rate_per_min``, the restricted mean
  discovery times, ``tracking_rmse_m``, ``gospa_mean_m``):
  ``|mean_new - mean_golden| <= z * SE``
  with ``SE = s * sqrt(1/n_golden + 1/n_new)``, ``s`` the standard deviation
  of both samples pooled together (ddof 1). Under the null both are one
  sample, and this is the standard deviation of the difference of means under
  random relabelling (the permutation test's), so it is not zero when one of
  the samples happens to be constant.
* the pooled horizon detection rate ``sum(hits) / sum(checks)``: a
  two-proportion test whose variance is estimated from the run-to-run spread
  (each sample's ratio-estimator variance about the common pooled rate),
  because the checks of one run share a robot, a track and a trajectory and
  are not independent Bernoulli trials. The binomial standard error is
  reported beside it.

``z`` is Bonferroni-corrected for a family-wise false-alarm rate of 5 % over
all comparisons of all golden files: ``z = Phi^-1(1 - 0.05 / (2 K))``
(``K = 24``: ``z = 3.08``).

Discovery times are censored (an OI never found has no time), so the
compared statistics are *restricted* means: a time is capped at the
episode's duration, and an OI never found counts as found at the end.

Regenerate the goldens with ``scripts/regen-golden`` (this module's ``main``).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import platform
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj.environment import numerical_environment
from jet_mj.experiments.provenance import code_version

GOLDEN_SCHEMA = 1
SCENARIO = "paper-multi"
ROOT_SEED = 0
FAMILY_ALPHA = 0.05


@dataclass(frozen=True, kw_only=True)
class Case:
    """One planner's regression sweep."""

    planner: str
    runs: int
    duration_s: float
    overrides: tuple[str, ...] = ()


# 12 runs x 20 s for every planner. greedy-nbv runs at about real time thanks to the
# NBV's relaxations where the paper's constraints have no solution
# (jet_mj.planning.nbv.required_separation and goal_boxes); without them its NBV
# solves are infeasible from the usual start.
CASES: tuple[Case, ...] = (
    Case(planner="jet", runs=12, duration_s=20.0),
    Case(planner="lawnmower", runs=12, duration_s=20.0),
    Case(planner="explore-then-track", runs=12, duration_s=20.0),
    Case(planner="greedy-nbv", runs=12, duration_s=20.0),
)

# statistic -> (kind, description). kind "mean": per-run values; "ratio":
# per-run (hits, checks).
STATISTICS: dict[str, tuple[str, str]] = {
    "horizon_detect_rate": ("ratio", "pooled: sum of horizon detections / sum of checks"),
    "track_loss_rate_per_min": ("mean", "per-run track losses per tracked-OI minute"),
    "discovery_time_restricted_s": ("mean", "per run, mean over OIs of the discovery time "
                                            "capped at the duration (never found = duration)"),
    "all_discovered_time_restricted_s": ("mean", "per run, all_discovered_time_s capped at "
                                                 "the duration (never all found = duration)"),
    "tracking_rmse_m": ("mean", "per run with at least one confirmed track"),
    "gospa_mean_m": ("mean", "per-run mean GOSPA between the true OIs and the confirmed "
                             "tracks (missed OIs and false tracks included)"),
}
#: Statistics a golden file made before they existed may lack: such a file is read,
#: and the comparison of the statistic fails until scripts/regen-golden rewrites it.
ADDED_LATER = frozenset({"gospa_mean_m"})


def comparisons_count() -> int:
    """K: the number of comparisons made over all golden files."""
    return len(CASES) * len(STATISTICS)


def bonferroni_z(k: int | None = None, family_alpha: float = FAMILY_ALPHA) -> float:
    """Two-sided critical value for ``k`` comparisons at family-wise ``family_alpha``."""
    from scipy.stats import norm

    k = comparisons_count() if k is None else k
    return float(norm.ppf(1.0 - family_alpha / (2 * k)))


def per_run_values(rows: Sequence[dict[str, Any]], duration_s: float) -> dict[str, Any]:
    """The compared statistics of each run of a sweep (``runs.jsonl`` lines, in order)."""
    ok = [r for r in rows if r["status"] == "ok"]
    ms = [r["metrics"] for r in ok]

    def capped(t: float | None) -> float:
        return duration_s if t is None else min(float(t), duration_s)

    return {
        "seed": [int(r["seed"]) for r in ok],
        "errors": len(rows) - len(ok),
        "horizon_hits": [round(m["horizon_detect_rate"] * m["horizon_checks"])
                         if m["horizon_checks"] else 0 for m in ms],
        "horizon_checks": [int(m["horizon_checks"]) for m in ms],
        "track_loss_rate_per_min": [float(m["track_loss_rate_per_min"]) for m in ms],
        "discovery_time_restricted_s": [float(np.mean([capped(t) for t in m["discovery_time_s"]]))
                                        if m["discovery_time_s"] else duration_s for m in ms],
        "all_discovered_time_restricted_s": [capped(m["all_discovered_time_s"]) for m in ms],
        # No value without a credited track: null, or 0.0 with no confirmed track in a
        # run line written before the null. No value, not a perfect one.
        "tracking_rmse_m": [float(m["tracking_rmse_m"])
                            if m["tracks_confirmed"] and m["tracking_rmse_m"] is not None
                            else None for m in ms],
        "gospa_mean_m": [None if m.get("gospa_mean_m") is None else float(m["gospa_mean_m"])
                         for m in ms],
        "wall_time_s": [float(m["wall_time_s"]) for m in ms],  # cost, never compared
    }


def _mean_values(values: Sequence[float | None]) -> np.ndarray:
    return np.asarray([v for v in values if v is not None], dtype=float)


def summarise_values(values: dict[str, Any]) -> dict[str, Any]:
    """The summary of per-run values (what a reviewer diffs)."""
    out: dict[str, Any] = {}
    for name, (kind, _) in STATISTICS.items():
        if kind == "ratio":
            hits, checks = sum(values["horizon_hits"]), sum(values["horizon_checks"])
            out[name] = hits / checks if checks else None
            out["horizon_checks"] = checks
        elif name in values or name not in ADDED_LATER:
            x = _mean_values(values[name])
            out[name] = float(x.mean()) if len(x) else None
            out[f"{name}_sd"] = float(x.std(ddof=1)) if len(x) > 1 else None
            out[f"{name}_n"] = len(x)
    return out


@dataclass(frozen=True, kw_only=True)
class Comparison:
    """One statistic, golden against new."""

    statistic: str
    golden: float | None
    new: float | None
    se: float
    z: float
    tolerance: float
    passed: bool
    note: str = ""

    def describe(self) -> str:
        g = "n/a" if self.golden is None else f"{self.golden:.4g}"
        n = "n/a" if self.new is None else f"{self.new:.4g}"
        return (f"{self.statistic}: golden {g}, new {n}, |diff| allowed {self.tolerance:.4g} "
                f"(z {self.z:.2f} x SE {self.se:.4g}){' ' + self.note if self.note else ''}")


def compare_means(statistic: str, golden: Sequence[float | None], new: Sequence[float | None],
                  z: float) -> Comparison:
    """Two-sample test of equal means, the variance pooled over both samples."""
    a, b = _mean_values(golden), _mean_values(new)
    if len(a) == 0 or len(b) == 0:
        # No value on one side: the statistic must be absent on both.
        return Comparison(statistic=statistic, golden=float(a.mean()) if len(a) else None,
                          new=float(b.mean()) if len(b) else None, se=0.0, z=z, tolerance=0.0,
                          passed=len(a) == len(b) == 0, note="(no runs with a value)")
    both = np.concatenate([a, b])
    s = float(both.std(ddof=1)) if len(both) > 1 else 0.0
    se = s * math.sqrt(1 / len(a) + 1 / len(b))
    diff = abs(float(b.mean()) - float(a.mean()))
    return Comparison(statistic=statistic, golden=float(a.mean()), new=float(b.mean()), se=se,
                      z=z, tolerance=z * se, passed=diff <= z * se,
                      note=f"(n {len(a)} / {len(b)})")


def _ratio_var(hits: Sequence[int], checks: Sequence[int], rate: float) -> float:
    """Variance of ``sum(hits) / sum(checks)`` about ``rate``, from the runs' residuals."""
    pairs = [(h, c) for h, c in zip(hits, checks, strict=True) if c > 0]
    n = len(pairs)
    if n < 2:
        # One run: no run-to-run spread to measure; fall back on the binomial.
        c = sum(c for _, c in pairs)
        return rate * (1 - rate) / c if c else 0.0
    cbar = sum(c for _, c in pairs) / n
    return sum(((h - rate * c) / cbar) ** 2 for h, c in pairs) / (n * (n - 1))


def compare_ratio(statistic: str, golden_hits: Sequence[int], golden_checks: Sequence[int],
                  new_hits: Sequence[int], new_checks: Sequence[int], z: float) -> Comparison:
    """Two-proportion test of equal pooled rates, with run-clustered variances."""
    hg, cg, hn, cn = sum(golden_hits), sum(golden_checks), sum(new_hits), sum(new_checks)
    if cg == 0 or cn == 0:
        return Comparison(statistic=statistic, golden=hg / cg if cg else None,
                          new=hn / cn if cn else None, se=0.0, z=z, tolerance=0.0,
                          passed=cg == cn == 0, note="(no horizon checks)")
    common = (hg + hn) / (cg + cn)
    se = math.sqrt(_ratio_var(golden_hits, golden_checks, common)
                   + _ratio_var(new_hits, new_checks, common))
    binom = math.sqrt(common * (1 - common) * (1 / cg + 1 / cn))
    diff = abs(hn / cn - hg / cg)
    return Comparison(statistic=statistic, golden=hg / cg, new=hn / cn, se=se, z=z,
                      tolerance=z * se, passed=diff <= z * se,
                      note=f"(checks {cg} / {cn}; binomial SE {binom:.4g})")


def compare(golden: dict[str, Any], new: dict[str, Any], statistic: str,
            z: float | None = None) -> Comparison:
    """Compare one statistic of a golden file's per-run values with a new sweep's."""
    z = bonferroni_z() if z is None else z
    kind, _ = STATISTICS[statistic]
    g, n = golden["per_run"], new
    if statistic not in g and statistic in ADDED_LATER:
        return Comparison(statistic=statistic, golden=None, new=None, se=0.0, z=z,
                          tolerance=0.0, passed=False,
                          note="(the golden file predates it: regenerate with "
                               "scripts/regen-golden)")
    if kind == "ratio":
        return compare_ratio(statistic, g["horizon_hits"], g["horizon_checks"],
                             n["horizon_hits"], n["horizon_checks"], z)
    return compare_means(statistic, g[statistic], n[statistic], z)


# ---------------------------------------------------------------------------
# Running a case, golden files
# ---------------------------------------------------------------------------


def run_case(case: Case, out_dir: Path, *, workers: int = 2,
             progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run one case's sweep into ``out_dir``; returns its per-run values."""
    from jet_mj.experiments.montecarlo import run_montecarlo
    from jet_mj.experiments.run_lines import RUNS_FILE, read_runs

    run_montecarlo(SCENARIO, runs=case.runs, planners=[case.planner], out_dir=out_dir,
                   root_seed=ROOT_SEED, workers=workers,
                   overrides=[*case.overrides, f"duration_s={case.duration_s}"],
                   progress=progress)
    done = read_runs(out_dir / RUNS_FILE).done
    rows = [done[(case.planner, k)] for k in range(case.runs)]
    return per_run_values(rows, case.duration_s)


def golden_path(golden_dir: Path, planner: str) -> Path:
    return golden_dir / f"{planner}.json"


def golden_document(case: Case, values: dict[str, Any]) -> dict[str, Any]:
    return {
        "golden_schema": GOLDEN_SCHEMA,
        "planner": case.planner,
        "scenario": SCENARIO,
        "root_seed": ROOT_SEED,
        "runs": case.runs,
        "duration_s": case.duration_s,
        "overrides": list(case.overrides),
        "statistics": {k: d for k, (_, d) in STATISTICS.items()},
        "summary": summarise_values(values),
        "per_run": values,
        "generated": {"date": _dt.date.today().isoformat(), "code": code_version(),
                      "machine": f"{platform.machine()} {platform.system()}, "
                                 f"python {platform.python_version()}",
                      "numerical_environment": numerical_environment()},
    }


def load_golden(golden_dir: Path, case: Case) -> dict[str, Any]:
    """A golden file, checked against the case it should describe."""
    doc = json.loads(golden_path(golden_dir, case.planner).read_text())
    want = {"golden_schema": GOLDEN_SCHEMA, "planner": case.planner, "scenario": SCENARIO,
            "root_seed": ROOT_SEED, "runs": case.runs, "duration_s": case.duration_s,
            "overrides": list(case.overrides)}
    got = {k: doc.get(k) for k in want}
    if got != want:
        raise ValueError(f"{golden_path(golden_dir, case.planner)}: made for {got}, the case "
                         f"is {want}; regenerate with scripts/regen-golden")
    return doc


def summary_diff(old: dict[str, Any] | None, new: dict[str, Any]) -> str:
    """Lines ``name: old -> new`` for a commit message."""
    def fmt(v: Any) -> str:
        return "n/a" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))

    lines = []
    for key, value in new.items():
        before = None if old is None else old.get(key)
        if before != value:
            lines.append(f"  {key}: {fmt(before)} -> {fmt(value)}")
    return "\n".join(lines) if lines else "  (unchanged)"


def main(argv: Sequence[str] | None = None) -> int:
    """``scripts/regen-golden``: run every case and rewrite the golden files."""
    from jet_mj.atomic_io import write_json_atomic

    parser = argparse.ArgumentParser(prog="regen-golden", description=main.__doc__)
    parser.add_argument("--golden-dir", default="tests/golden", help="default tests/golden")
    parser.add_argument("--planner", dest="planners", action="append",
                        choices=[c.planner for c in CASES], help="only these (repeatable)")
    parser.add_argument("--workers", type=int, default=2, help="parallel episodes (default 2)")
    args = parser.parse_args(argv)
    if args.workers < 1:
        print("regen-golden: --workers must be at least 1", file=sys.stderr)
        return 2
    golden_dir = Path(args.golden_dir)
    golden_dir.mkdir(parents=True, exist_ok=True)
    for case in CASES:
        if args.planners and case.planner not in args.planners:
            continue
        print(f"regen-golden: {case.planner}: {case.runs} runs x {case.duration_s:g} s",
              file=sys.stderr)
        with tempfile.TemporaryDirectory(prefix=f"golden-{case.planner}-") as tmp:
            values = run_case(case, Path(tmp), workers=args.workers)
        if values["errors"]:
            print(f"regen-golden: {case.planner}: {values['errors']} runs raised; golden file "
                  "not written", file=sys.stderr)
            return 1
        path = golden_path(golden_dir, case.planner)
        old = json.loads(path.read_text())["summary"] if path.exists() else None
        doc = golden_document(case, values)
        write_json_atomic(path, doc)
        print(f"{path} ({sum(values['wall_time_s']):.0f} episode-seconds of wall time):\n"
              f"{summary_diff(old, doc['summary'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
