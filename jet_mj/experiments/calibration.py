"""Calibration of the chance constraint: nominal ``1 - alpha`` against physics.

For each nominal level ``L`` the closed loop runs in physics with
``planner.alpha = 1 - L`` through the Monte Carlo machinery
(:func:`jet_mj.experiments.montecarlo.run_montecarlo`), one sweep per level in
``DIR/level-<L>/`` (its own ``manifest.json``, ``runs.jsonl`` and
``summary.json``, resumable). ``<L>`` is the level exactly as Python writes the
float (``repr``): ``level-0.5`` and ``level-0.5000001`` are two folders. Levels
closer than 1e-12 run with the same ``alpha`` (:func:`alpha_for`) and are
refused as one level given twice. Every level uses the same child seeds, so
the levels are paired.

The empirical level is the *pooled* horizon detection rate: the detections
at the horizon checks of every run, divided by the number of checks
(``sum(hits) / sum(horizon_checks)``), with its 95 % Wilson interval. The
Wilson interval treats the checks as independent Bernoulli trials; checks of
one run share a robot, a track and a trajectory, so it is an optimistic
(narrow) interval, and ``calibration.json`` also gives the run-clustered one
(the ratio estimator's linearised standard error over runs).

``DIR/calibration.json`` holds one row per level, ``DIR/calibration.png``
the plot (nominal against empirical, the diagonal, the Wilson bars).

The scenario (with the overrides, before the per-level alpha) is written
once to ``DIR/scenario.toml`` and every level runs from that file, so a
bundled scenario edited while a long calibration runs cannot mix two
scenarios in one result. A resume is checked before anything runs: another
scenario, duration, root seed or planner is refused with one line naming the
field, as for a sweep (each level's manifest); ``--force-new`` moves the
earlier calibration to ``DIR/previous-<n>/`` and starts afresh.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj.atomic_io import write_json_atomic
from jet_mj.experiments.montecarlo import (
    MAX_RUNS,
    bootstrap_mean_interval,
    hybrid_split,
    run_montecarlo,
    wilson_interval,
)
from jet_mj.experiments.run_lines import RUNS_FILE, read_runs
from jet_mj.experiments.sweep_manifest import check_manifest, move_aside, sweep_manifest
from jet_mj.planning.registry import check_planner_spec
from jet_mj.scenario import ScenarioError, load_scenario, scenario_difference

CALIBRATION_FILE = "calibration.json"
CALIBRATION_PLOT = "calibration.png"
SCENARIO_SNAPSHOT = "scenario.toml"
DEFAULT_LEVELS = (0.5, 0.65, 0.8, 0.9)


def level_dir_name(level: float) -> str:
    """``level-0.65``: the sub-folder of one nominal level, named by its exact ``repr``
    (``level-0.5000001`` is not ``level-0.5``)."""
    return f"level-{float(level)!r}"


def _calibration_entries(out_dir: Path) -> list[str]:
    """The names in ``out_dir`` that belong to a calibration (moved by ``--force-new``)."""
    fixed = [CALIBRATION_FILE, CALIBRATION_PLOT, SCENARIO_SNAPSHOT]
    return fixed + sorted(p.name for p in out_dir.glob("level-*") if p.is_dir())


def alpha_for(level: float) -> float:
    """``1 - level`` without the binary noise (``1 - 0.65`` is 0.35000000000000003)."""
    return round(1.0 - level, 12)


def check_levels(levels: Sequence[float]) -> list[float]:
    """Validate and sort the nominal levels; raises :class:`ScenarioError` naming ``--levels``."""
    if not levels:
        raise ScenarioError("--levels: give at least one level in (0, 1)")
    out: list[float] = []
    for level in levels:
        if not (isinstance(level, int | float) and math.isfinite(level) and 0.0 < level < 1.0):
            raise ScenarioError(f"--levels {level}: each level must lie in the open interval "
                                "(0, 1)")
        if any(abs(level - seen) < 1e-12 for seen in out):
            raise ScenarioError(f"--levels {level!r}: given twice (levels closer than 1e-12 "
                                "run with the same alpha)")
        out.append(float(level))
    return sorted(out)


def _run_clustered_se(hits: Sequence[int], checks: Sequence[int]) -> float | None:
    """Standard error of ``sum(hits) / sum(checks)`` from the run-to-run spread."""
    pairs = [(h, c) for h, c in zip(hits, checks, strict=True) if c > 0]
    n = len(pairs)
    if n < 2:
        return None
    total_c = sum(c for _, c in pairs)
    rate = sum(h for h, _ in pairs) / total_c
    cbar = total_c / n
    resid_sq = sum(((h - rate * c) / cbar) ** 2 for h, c in pairs)
    return math.sqrt(resid_sq / (n * (n - 1)))


def _level_row(level: float, planner: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r["metrics"] for r in rows if r["status"] == "ok"]
    hits = [round(m["horizon_detect_rate"] * m["horizon_checks"]) if m["horizon_checks"] else 0
            for m in ok]
    checks = [int(m["horizon_checks"]) for m in ok]
    n_hits, n_checks = sum(hits), sum(checks)
    lo, hi = wilson_interval(n_hits, n_checks)
    rate = n_hits / n_checks if n_checks else None
    se = _run_clustered_se(hits, checks)
    return {
        "nominal": level,
        "alpha": alpha_for(level),
        "planner": planner,
        "runs": len(rows),
        "errors": len(rows) - len(ok),
        "horizon_hits": n_hits,
        "horizon_checks": n_checks,
        "empirical": rate,
        "wilson_ci95": [lo, hi] if n_checks else [None, None],
        "run_clustered_se": se,
        "run_clustered_ci95": ([rate - 1.959964 * se, rate + 1.959964 * se]
                               if rate is not None and se is not None else [None, None]),
        "nominal_inside_wilson": (bool(lo <= level <= hi) if n_checks else None),
        "per_run_hits": hits,
        "per_run_checks": checks,
        "constraint_slack_min": min((m["constraint_slack_min"] for m in ok
                                     if m["constraint_slack_min"] is not None), default=None),
        "hybrid_fallbacks": sum(int(m["hybrid_fallbacks"]) for m in ok),
        **_split_row(ok, n_hits, n_checks),
        **_gospa_row(ok),
    }


def _gospa_row(ok: list[dict[str, Any]]) -> dict[str, Any]:
    """The level's mean over the runs of each run's ``gospa_mean_m``, m, with its 95 %
    bootstrap interval (the sweep summary's); empty when a run predates the tracking
    metrics."""
    if not ok or any(m.get("gospa_mean_m") is None for m in ok):
        return {}
    values = [float(m["gospa_mean_m"]) for m in ok]
    lo, hi = bootstrap_mean_interval(values, np.random.default_rng(2))
    return {"gospa_mean_m": float(np.mean(values)), "gospa_mean_m_ci95": [lo, hi]}


def _split_row(ok: list[dict[str, Any]], n_hits: int, n_checks: int) -> dict[str, Any]:
    """The level's checks split into the chance-constrained pairs and JET's hybrid pursuits.

    The constrained pairs are those the guarantee is planned for; a pair whose
    constraint was infeasible at the last NBV solve is pursued instead (hybrid).
    The pooling is the sweep summary's (:func:`~jet_mj.experiments.montecarlo.hybrid_split`);
    empty when a run predates the split.
    """
    split = hybrid_split(ok, n_hits, n_checks)
    if not split:
        return {}
    h_checks = split["horizon_checks_hybrid"]
    return {
        "hybrid_checks": h_checks,
        "hybrid_empirical": split["horizon_detect_rate_hybrid"],
        "constrained_checks": n_checks - h_checks,
        "constrained_empirical": split["horizon_detect_rate_constrained"],
        "constrained_wilson_ci95": split["horizon_detect_rate_constrained_ci95"],
    }


def plot_calibration(rows: Sequence[dict[str, Any]], *, title: str = ""):
    """Nominal ``1 - alpha`` against the empirical horizon detection rate."""
    from jet_mj.record.figures import new_figure

    fig = new_figure(5.0, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([0, 1], [0, 1], color="0.5", ls="--", lw=1, label="empirical = nominal")
    xs = [r["nominal"] for r in rows if r["empirical"] is not None]
    ys = [r["empirical"] for r in rows if r["empirical"] is not None]
    lo = [r["empirical"] - r["wilson_ci95"][0] for r in rows if r["empirical"] is not None]
    hi = [r["wilson_ci95"][1] - r["empirical"] for r in rows if r["empirical"] is not None]
    ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o-", color="C0", capsize=4, lw=1.5,
                label="pooled horizon detection rate\n(95 % Wilson interval)")
    split = [r for r in rows if r.get("constrained_empirical") is not None]
    if split:
        ys_c = [r["constrained_empirical"] for r in split]
        ci = [r["constrained_wilson_ci95"] for r in split]
        ax.errorbar([r["nominal"] + 0.006 for r in split], ys_c,
                    yerr=[[y - c[0] for y, c in zip(ys_c, ci, strict=True)],
                          [c[1] - y for y, c in zip(ys_c, ci, strict=True)]],
                    fmt="s--", color="C1", capsize=3, lw=1.2,
                    label="chance-constrained pairs only\n(hybrid pursuits left out)")
    for r in rows:
        if r["empirical"] is not None:
            ax.annotate(f"{r['horizon_checks']}", (r["nominal"], r["empirical"]),
                        textcoords="offset points", xytext=(6, -12), fontsize=7, color="0.3")
    nominal = [r["nominal"] for r in rows] or [0.5]
    ax.set_xlim(max(0.0, min(nominal) - 0.1), min(1.0, max(nominal) + 0.1))
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("nominal 1 - alpha")
    ax.set_ylabel("empirical P(detect at t = kT)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    if title:
        ax.set_title(title, fontsize=9)
    return fig


def run_calibration(scenario: str, *, levels: Sequence[float], runs: int, out_dir: Path,
                    root_seed: int = 0, workers: int = 1, backend: str = "process",
                    ray_address: str | None = None, planner: str | None = None,
                    overrides: Sequence[str] = (),
                    progress: Callable[[int, int], None] | None = None,
                    command: str | None = None, force_new: bool = False) -> dict[str, Any]:
    """Run (or resume) one Monte Carlo sweep per level; write the JSON and the plot.

    Parameters
    ----------
    scenario : bundled name or path.
    levels : nominal ``1 - alpha`` values in (0, 1).
    runs : episodes per level.
    out_dir : output folder; ``out_dir/level-<L>/`` holds each level's sweep.
    root_seed, workers, backend, ray_address : as for :func:`run_montecarlo`.
    planner : planner spec (:mod:`jet_mj.planning.registry`; default: the scenario's).
    overrides : scenario overrides for every run (``planner.alpha`` is set per level).
    progress : called with (finished, total) over all levels.
    command : the command line, for the report's ``provenance`` section.
    force_new : move a calibration already in ``out_dir`` to ``out_dir/previous-<n>/``
        and start afresh, instead of resuming it.

    Returns
    -------
    The calibration report (also ``out_dir / calibration.json``).
    """
    from jet_mj.experiments.provenance import provenance

    origin = provenance(command)
    levels = check_levels(levels)
    if runs < 1:
        raise ScenarioError(f"--runs {runs}: must be at least 1")
    if runs > MAX_RUNS:
        raise ScenarioError(f"--runs {runs}: at most {MAX_RUNS} runs per level")
    if any(o.split("=", 1)[0].strip() == "planner.alpha" for o in overrides):
        raise ScenarioError("--set planner.alpha: calibrate sets it from --levels")
    from jet_mj.atomic_io import write_text_atomic
    from jet_mj.scenario import dump_scenario

    base = load_scenario(scenario, list(overrides))
    name = planner or base.planner.name
    for level in levels:  # every level's scenario must load before anything runs
        load_scenario(scenario, [*overrides, f"planner.alpha={alpha_for(level)}",
                                 f'planner.name="{name}"'])
    check_planner_spec(name)
    out_dir.mkdir(parents=True, exist_ok=True)
    if force_new:
        move_aside(out_dir, _calibration_entries(out_dir))
    snapshot = out_dir / SCENARIO_SNAPSHOT
    text = dump_scenario(base)
    # Compared as scenarios, not as text: a field added to the schema since (at
    # its default) is the same scenario.
    if snapshot.exists():
        diff = scenario_difference(load_scenario(str(snapshot)), base)
        if diff is not None:
            raise ScenarioError(f"--out {out_dir} holds a calibration ({snapshot.name}) with "
                                f"{diff}; use --force-new to start afresh (the old one moves "
                                f"to {out_dir}/previous-<n>/)")
    else:
        write_text_atomic(snapshot, text)
    # Every level's sweep must be this one before any level runs.
    for level in levels:
        alpha = f"planner.alpha={alpha_for(level)}"
        check_manifest(out_dir / level_dir_name(level), sweep_manifest(
            str(snapshot), load_scenario(str(snapshot), [alpha, f'planner.name="{name}"']),
            runs=runs, planners=[name], root_seed=root_seed), top=out_dir)
    total = runs * len(levels)
    report_rows = []
    for i, level in enumerate(levels):
        offset = i * runs

        def level_progress(done: int, _total: int, offset: int = offset) -> None:
            if progress is not None:
                progress(offset + done, total)

        level_out = out_dir / level_dir_name(level)
        run_montecarlo(str(snapshot), runs=runs, planners=[name], out_dir=level_out,
                       root_seed=root_seed, workers=workers, backend=backend,
                       ray_address=ray_address, overrides=[f"planner.alpha={alpha_for(level)}"],
                       progress=level_progress, command=command)
        state = read_runs(level_out / RUNS_FILE)
        rows = [state.done[(name, k)] for k in range(runs) if (name, k) in state.done]
        report_rows.append(_level_row(level, name, rows))
    report = {"scenario": scenario, "scenario_file": str(snapshot), "planner": name,
              "runs_per_level": runs, "root_seed": root_seed, "overrides": list(overrides),
              "code": origin["commit"],
              "empirical_definition": "sum of horizon detections / sum of horizon_checks, "
                                      "pooled over the runs of a level",
              "levels": report_rows, "provenance": origin}
    write_json_atomic(out_dir / CALIBRATION_FILE, report)
    from jet_mj.record.figures import save_figure

    fig = plot_calibration(report_rows, title=f"{scenario}, {name}, {runs} runs per level")
    save_figure(fig, out_dir / Path(CALIBRATION_PLOT).stem, formats=("png",))
    return report


def _rate_cell(row: dict[str, Any], kind: str) -> str:
    rate, checks = row.get(f"{kind}_empirical"), row.get(f"{kind}_checks", 0)
    if rate is None:
        return f"n/a ({checks})"
    ci = row.get(f"{kind}_wilson_ci95")
    band = f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci and ci[0] is not None else ""
    return f"{rate:.3f}{band} ({checks})"


def format_table(report: dict[str, Any]) -> str:
    """The calibration as a markdown table (the hybrid split and the mean GOSPA as columns
    where every level has them)."""
    split = all(r.get("constrained_checks") is not None for r in report["levels"])
    gospa = all(r.get("gospa_mean_m") is not None for r in report["levels"])
    head = ("| nominal 1 - alpha | empirical (pooled) | 95 % Wilson | run-clustered 95 % | "
            "checks | runs |")
    rule = "|---|---|---|---|---|---|"
    if split:
        head += " constrained pairs: empirical [Wilson] (checks) | hybrid pursuits: rate (checks) |"
        rule += "---|---|"
    if gospa:
        head += " mean GOSPA (m) [95 % bootstrap] |"
        rule += "---|"
    lines = [head, rule]
    for r in report["levels"]:
        emp = "n/a" if r["empirical"] is None else f"{r['empirical']:.3f}"
        wil = ("n/a" if r["empirical"] is None
               else f"[{r['wilson_ci95'][0]:.3f}, {r['wilson_ci95'][1]:.3f}]")
        clu = ("n/a" if r["run_clustered_ci95"][0] is None
               else f"[{r['run_clustered_ci95'][0]:.3f}, {r['run_clustered_ci95'][1]:.3f}]")
        line = (f"| {float(r['nominal'])!r} | {emp} | {wil} | {clu} | {r['horizon_checks']} | "
                f"{r['runs']} ({r['errors']} errors) |")
        if split:
            line += f" {_rate_cell(r, 'constrained')} | {_rate_cell(r, 'hybrid')} |"
        if gospa:
            lo, hi = r["gospa_mean_m_ci95"]
            line += f" {r['gospa_mean_m']:.2f} [{lo:.2f}, {hi:.2f}] |"
        lines.append(line)
    return "\n".join(lines)
