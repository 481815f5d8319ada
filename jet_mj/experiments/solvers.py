"""The path-solver quality gate: paired Monte Carlo sweeps of ``rti`` against ``ipopt``.

``jet-mj compare-solvers`` runs, for every root seed ``S``, one Monte Carlo sweep
(:func:`jet_mj.experiments.montecarlo.run_montecarlo`) with
``planner.path_solver="rti"`` in ``DIR/rti-seed<S>/`` and one with
``planner.path_solver="ipopt"`` in ``DIR/ipopt-seed<S>/``. Each is an ordinary
sweep folder (``manifest.json``, ``runs.jsonl``, ``summary.json``), resumed as
``jet-mj montecarlo`` resumes. Both sweeps of a root seed give run ``k`` the same
child seed, so run ``k`` of ``rti`` and run ``k`` of ``ipopt`` are one *pair*: the
same scenario draw, the same noise, only the path solver differs. A pair in which
either run ended in an error is left out of the paired statistics (the errors are
counted per solver).

``DIR/solvers.json`` holds, per solver, the runs pooled over the root seeds and
summarised as a sweep summarises them
(:func:`jet_mj.experiments.montecarlo.summarise`), and the paired differences
``rti - ipopt`` with 95 % intervals:

- ``horizon_detect_rate``: the mean over the pairs of the difference of the two
  runs' horizon detection rates, with a Student t interval (``n - 1`` degrees of
  freedom). A pair in which either run has no horizon check is left out.
- ``all_tracked_at_end``: the runs with every OI tracked at the end, counted for
  each solver, and the mean of the paired differences of the 0/1 outcomes (the
  difference of the two shares), with a Student t interval.
- ``track_loss_rate_per_min``: the mean paired difference of each run's track
  losses per tracked-OI minute, with a Student t interval.
- ``all_discovered_time_s_median``: the difference of the two medians of the time
  to find every OI, with a 95 % percentile-bootstrap interval over the pairs
  (resampled together, generator seed :data:`BOOTSTRAP_SEED`). A run that never
  finds every OI is *censored at its duration*: it counts as
  ``duration_s``. Below half censored runs the median is the uncensored median; at
  or above half it is the duration (``median_censored``), a lower bound. Censoring
  rather than ``+inf`` keeps the difference of two medians and its interval
  finite (``inf - inf`` has no value).
- ``solver_failure_share``: ``solver_failures / solver_solves`` pooled over each
  solver's runs, with its Wilson interval, and the difference of the two shares
  with Newcombe's hybrid score interval (the solves are not paired one to one).
- ``path_rti_fallback_share``: ``path_rti_fallbacks`` pooled over the runs,
  divided by ``path_solves`` when the runs carry it, else by ``solver_solves``
  (the field ``denominator`` says which), as the solver failures; null when a run
  has no ``path_rti_fallbacks``.

The gate (:func:`gate_verdicts`) reads the acceptance text: the horizon detection
rate of ``rti`` is at most 0.02 below ``ipopt``'s and the 95 % interval of the
paired difference lies above -0.03; every OI is tracked at the end in no fewer
runs; the track-loss rate and the median time to find all OIs are not worse
beyond their 95 % intervals (the interval of ``rti - ipopt`` does not lie wholly
above 0); ``rti``'s solver failures are at most 0.1 % of its solves. A value
within :data:`TOLERANCE` of a threshold counts as on it. A verdict that cannot be
computed (too few pairs, no solves) is null, and the gate does not pass.

The compared field is a parameter (``key``, ``values``) of
:func:`run_compare_solvers`; the command compares ``planner.path_solver``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jet_mj.atomic_io import write_json_atomic
from jet_mj.experiments.montecarlo import MAX_RUNS, run_montecarlo, summarise, wilson_interval
from jet_mj.experiments.run_lines import RUNS_FILE, read_runs
from jet_mj.experiments.sweep_manifest import check_manifest, sweep_manifest
from jet_mj.scenario import ScenarioError, load_scenario

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.figure import Figure

SOLVERS_FILE = "solvers.json"
SOLVERS_PNG = "solvers.png"
SOLVER_KEY = "planner.path_solver"
SOLVER_VALUES = ("rti", "ipopt")
DEFAULT_SEEDS = (0, 1)
BOOTSTRAP_SEED = 0
BOOTSTRAP_RESAMPLES = 2000
#: The gate's thresholds (the acceptance text).
HORIZON_MAX_DROP = 0.02
HORIZON_CI_FLOOR = -0.03
FAILURE_SHARE_MAX = 0.001
#: The gate's criteria, in the order the report gives them.
GATE_CRITERIA = ("horizon_detect_rate", "all_tracked_at_end", "track_loss_rate_per_min",
                 "all_discovered_time_s_median", "solver_failure_share")
#: A value this close to a threshold counts as on it (binary rounding of differences).
TOLERANCE = 1e-12


def sweep_dir_name(value: Any, seed: int) -> str:
    """``rti-seed0``: the sub-folder of the sweep of ``value`` with root seed ``seed``."""
    return f"{value}-seed{seed}"


def override_for(key: str, value: Any) -> str:
    """``key=value`` as a ``--set`` override, a string value quoted as TOML."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, int | float):
        text = repr(value)
    else:
        text = '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'
    return f"{key}={text}"


def _finite(v: float | None) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def paired_t(differences: Sequence[float]) -> dict[str, Any]:
    """Mean of paired differences with its 95 % Student t interval.

    Parameters
    ----------
    differences : one difference per pair.

    Returns
    -------
    ``pairs``, ``mean`` (null without pairs), ``ci95`` (null ends below two pairs)
    and ``method``.
    """
    d = np.asarray(differences, dtype=float)
    n = len(d)
    out: dict[str, Any] = {"pairs": n, "mean": float(np.mean(d)) if n else None,
                           "ci95": [None, None],
                           "method": "mean of the paired differences, Student t interval "
                                     "(n - 1 degrees of freedom)"}
    if n >= 2:
        from scipy.stats import t as student_t

        half = float(student_t.ppf(0.975, n - 1)) * float(np.std(d, ddof=1)) / math.sqrt(n)
        out["ci95"] = [out["mean"] - half, out["mean"] + half]
    return out


def paired_median_difference(a: Sequence[float], b: Sequence[float], *,
                             seed: int = BOOTSTRAP_SEED,
                             n_boot: int = BOOTSTRAP_RESAMPLES) -> dict[str, Any]:
    """``median(a) - median(b)`` with a 95 % percentile-bootstrap interval over the pairs.

    Parameters
    ----------
    a, b : one finite value per pair, pair ``i`` being ``(a[i], b[i])``.
    seed : the bootstrap generator's seed (the interval is part of the file's
        determinism).
    n_boot : resamples; each draws pair indices with replacement, the same for ``a``
        and ``b``.

    Returns
    -------
    ``pairs``, ``difference``, ``ci95`` (null without pairs) and ``method``.
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = len(x)
    out: dict[str, Any] = {"pairs": n, "difference": None, "ci95": [None, None],
                           "method": f"difference of the medians, 95 % percentile bootstrap "
                                     f"over the pairs ({n_boot} resamples, seed {seed})"}
    if n == 0:
        return out
    idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    stats = np.median(x[idx], axis=1) - np.median(y[idx], axis=1)
    out["difference"] = float(np.median(x) - np.median(y))
    out["ci95"] = [float(np.percentile(stats, 2.5)), float(np.percentile(stats, 97.5))]
    return out


def newcombe_difference(k1: int, n1: int, k2: int, n2: int) -> dict[str, Any]:
    """``k1/n1 - k2/n2`` with Newcombe's hybrid score interval (from the Wilson intervals)."""
    if n1 == 0 or n2 == 0:
        return {"difference": None, "ci95": [None, None]}
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(k1, n1)
    l2, u2 = wilson_interval(k2, n2)
    d = p1 - p2
    return {"difference": d,
            "ci95": [d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2),
                     d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)]}


def _pooled_share(ok: Sequence[Mapping[str, Any]], numerator: str,
                  denominator: str) -> dict[str, Any]:
    k = int(sum(m[numerator] for m in ok))
    n = int(sum(m[denominator] for m in ok))
    return {numerator: k, denominator: n, "share": k / n if n else None,
            "ci95": [_finite(v) for v in wilson_interval(k, n)]}


def _time_to_all(m: Mapping[str, Any]) -> tuple[float, bool]:
    """The run's time to find every OI, censored at its duration; (value, censored)."""
    t = m.get("all_discovered_time_s")
    return (float(m["duration_s"]), True) if t is None else (float(t), False)


def _fallback_denominator(metrics: Sequence[Mapping[str, Any]]) -> str | None:
    """``path_solves`` when every run has it, else ``solver_solves``; None when a run
    has no ``path_rti_fallbacks``."""
    if not metrics or any(m.get("path_rti_fallbacks") is None for m in metrics):
        return None
    return ("path_solves" if all(m.get("path_solves") is not None for m in metrics)
            else "solver_solves")


def paired_statistics(pairs: Sequence[tuple[Mapping[str, Any], Mapping[str, Any]]],
                      names: Sequence[str] = SOLVER_VALUES) -> dict[str, Any]:
    """The paired differences ``names[0] - names[1]`` over pairs of run metrics.

    Parameters
    ----------
    pairs : ``(metrics of names[0], metrics of names[1])`` per pair, both runs ok
        (the ``metrics`` of a ``runs.jsonl`` line).
    names : the two values compared, the first minus the second.

    Returns
    -------
    One entry per statistic of the module notes.
    """
    a_name, b_name = names
    a = [p[0] for p in pairs]
    b = [p[1] for p in pairs]
    with_checks = [(x, y) for x, y in pairs if x["horizon_checks"] and y["horizon_checks"]
                   and x["horizon_detect_rate"] is not None
                   and y["horizon_detect_rate"] is not None]
    horizon = paired_t([x["horizon_detect_rate"] - y["horizon_detect_rate"]
                        for x, y in with_checks])
    horizon["note"] = "pairs in which either run has no horizon check are left out"
    tracked_a = [bool(all(m["tracked_at_end"])) for m in a]
    tracked_b = [bool(all(m["tracked_at_end"])) for m in b]
    tracked = paired_t([float(x) - float(y) for x, y in zip(tracked_a, tracked_b,
                                                            strict=True)])
    tracked.update({f"{a_name}_runs": sum(tracked_a), f"{b_name}_runs": sum(tracked_b),
                    "note": "mean of the paired differences of the 0/1 outcomes (every OI "
                            "tracked at the end): the difference of the two shares"})
    losses = paired_t([x["track_loss_rate_per_min"] - y["track_loss_rate_per_min"]
                       for x, y in pairs])
    times_a = [_time_to_all(m) for m in a]
    times_b = [_time_to_all(m) for m in b]
    median = paired_median_difference([t for t, _ in times_a], [t for t, _ in times_b])
    for name, times in ((a_name, times_a), (b_name, times_b)):
        values = [t for t, _ in times]
        censored = sum(c for _, c in times)
        median[f"{name}_median_s"] = float(np.median(values)) if values else None
        median[f"{name}_censored_runs"] = censored
        median[f"{name}_median_censored"] = bool(values) and 2 * censored >= len(values)
    median["note"] = ("a run that never finds every OI is censored at its duration "
                      "(counts as duration_s); a median at or above half censored runs is "
                      "the duration, a lower bound")
    failures = {name: _pooled_share(ms, "solver_failures", "solver_solves")
                for name, ms in ((a_name, a), (b_name, b))}
    failures.update(newcombe_difference(failures[a_name]["solver_failures"],
                                        failures[a_name]["solver_solves"],
                                        failures[b_name]["solver_failures"],
                                        failures[b_name]["solver_solves"]))
    failures["method"] = ("solver_failures / solver_solves pooled over each side's runs "
                          "(Wilson intervals); the difference with Newcombe's hybrid score "
                          "interval")
    denominator = _fallback_denominator([*a, *b])
    if denominator is None:
        fallbacks: dict[str, Any] | None = None
    else:
        fallbacks = {name: _pooled_share(ms, "path_rti_fallbacks", denominator)
                     for name, ms in ((a_name, a), (b_name, b))}
        fallbacks.update(newcombe_difference(
            fallbacks[a_name]["path_rti_fallbacks"], fallbacks[a_name][denominator],
            fallbacks[b_name]["path_rti_fallbacks"], fallbacks[b_name][denominator]))
        fallbacks["denominator"] = denominator
    return {"difference": f"{a_name} - {b_name}", "pairs": len(pairs),
            "horizon_detect_rate": horizon, "all_tracked_at_end": tracked,
            "track_loss_rate_per_min": losses, "all_discovered_time_s_median": median,
            "solver_failure_share": failures, "path_rti_fallback_share": fallbacks}


def _lower(stat: Mapping[str, Any]) -> float | None:
    ci = stat.get("ci95") or [None, None]
    return ci[0]


def gate_verdicts(paired: Mapping[str, Any],
                  names: Sequence[str] = SOLVER_VALUES) -> dict[str, Any]:
    """The gate's verdicts on :func:`paired_statistics`, each with its numbers.

    Parameters
    ----------
    paired : the output of :func:`paired_statistics`.
    names : the candidate (``rti``) and the reference (``ipopt``).

    Returns
    -------
    ``criteria`` (one entry per criterion: the text, the numbers and ``holds``, true,
    false or null when it cannot be computed) and ``passed`` (every criterion holds).
    """
    new, ref = names
    h = paired["horizon_detect_rate"]
    h_lo = _lower(h)
    horizon_holds = (None if h["mean"] is None or h_lo is None else
                     bool(h["mean"] >= -HORIZON_MAX_DROP - TOLERANCE
                          and h_lo > HORIZON_CI_FLOOR + TOLERANCE))
    t = paired["all_tracked_at_end"]
    tracked_holds = None if t["pairs"] == 0 else bool(t[f"{new}_runs"] >= t[f"{ref}_runs"])

    def not_worse(stat: Mapping[str, Any]) -> bool | None:
        lo = _lower(stat)
        return None if lo is None else bool(lo <= TOLERANCE)

    losses, median = paired["track_loss_rate_per_min"], paired["all_discovered_time_s_median"]
    f = paired["solver_failure_share"][new]
    failure_holds = None if f["share"] is None else bool(
        f["share"] <= FAILURE_SHARE_MAX + TOLERANCE)
    criteria = {
        "horizon_detect_rate": {
            "criterion": f"the horizon detection rate of {new} is at most "
                         f"{HORIZON_MAX_DROP:g} below {ref}'s (mean paired difference >= "
                         f"-{HORIZON_MAX_DROP:g}) and the 95 % interval of the paired "
                         f"difference lies above {HORIZON_CI_FLOOR:g}",
            "difference": h["mean"], "ci95": h["ci95"], "pairs": h["pairs"],
            "holds": horizon_holds},
        "all_tracked_at_end": {
            "criterion": f"every OI tracked at the end in no fewer runs with {new} than "
                         f"with {ref}",
            f"{new}_runs": t[f"{new}_runs"], f"{ref}_runs": t[f"{ref}_runs"],
            "pairs": t["pairs"], "holds": tracked_holds},
        "track_loss_rate_per_min": {
            "criterion": "track losses per tracked-OI minute not worse beyond the 95 % "
                         "interval (the interval of the paired difference does not lie "
                         "above 0)",
            "difference": losses["mean"], "ci95": losses["ci95"], "pairs": losses["pairs"],
            "holds": not_worse(losses)},
        "all_discovered_time_s_median": {
            "criterion": "the median time to find all OIs not worse beyond the 95 % "
                         "interval (the interval of the difference of medians does not lie "
                         "above 0)",
            "difference": median["difference"], "ci95": median["ci95"],
            "pairs": median["pairs"], "holds": not_worse(median)},
        "solver_failure_share": {
            "criterion": f"{new}'s solver failures at most {100 * FAILURE_SHARE_MAX:g} % of "
                         f"its solves",
            "share": f["share"], "solver_failures": f["solver_failures"],
            "solver_solves": f["solver_solves"], "holds": failure_holds},
    }
    return {"criteria": criteria,
            "passed": all(c["holds"] is True for c in criteria.values())}


def _paired_rows(out_dir: Path, names: Sequence[str], seeds: Sequence[int], runs: int,
                 planner: str) -> tuple[dict[str, list[dict[str, Any]]], list[tuple[Any, Any]]]:
    """Each side's ``runs.jsonl`` lines (pooled over the seeds) and the ok pairs."""
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    pairs = []
    for seed in seeds:
        done = {name: read_runs(out_dir / sweep_dir_name(name, seed) / RUNS_FILE).done
                for name in names}
        for k in range(runs):
            side = [done[name].get((planner, k)) for name in names]
            for name, row in zip(names, side, strict=True):
                if row is not None:
                    rows[name].append(row)
            if any(row is None for row in side):
                continue
            if side[0]["seed"] != side[1]["seed"]:  # child_seeds pairs them; never differs
                raise RuntimeError(f"root seed {seed}, run {k}: seeds {side[0]['seed']} and "
                                   f"{side[1]['seed']} differ")
            if all(row["status"] == "ok" for row in side):
                pairs.append((side[0]["metrics"], side[1]["metrics"]))
    return rows, pairs


def check_seeds(seeds: Sequence[int]) -> list[int]:
    """At least one root seed, none given twice; raises :class:`ScenarioError`."""
    if not seeds:
        raise ScenarioError("--seed: give at least one root seed")
    out: list[int] = []
    for s in seeds:
        if s in out:
            raise ScenarioError(f"--seed {s}: given twice (each root seed runs once per "
                                "solver)")
        out.append(int(s))
    return out


def run_compare_solvers(scenario: str, *, runs: int, out_dir: Path,
                        seeds: Sequence[int] = DEFAULT_SEEDS, workers: int = 1,
                        overrides: Sequence[str] = (),
                        progress: Callable[[int, int], None] | None = None,
                        command: str | None = None, key: str = SOLVER_KEY,
                        values: Sequence[Any] = SOLVER_VALUES) -> dict[str, Any]:
    """Run (or resume) the paired sweeps and write ``solvers.json`` and ``solvers.png``.

    Parameters
    ----------
    scenario : bundled name or path.
    runs : episodes per sweep (per value and root seed).
    out_dir : output folder; ``out_dir/<value>-seed<S>/`` holds each sweep.
    seeds : the root seeds; each runs one sweep per value.
    workers : parallel episodes.
    overrides : scenario overrides for every run (``key`` is set per sweep).
    progress : called with (finished, total) over all sweeps.
    command : the command line, for the ``provenance`` section.
    key : the compared scenario field.
    values : the candidate and the reference value of ``key`` (candidate minus
        reference).

    Returns
    -------
    The comparison (also ``out_dir / solvers.json``).
    """
    from jet_mj.experiments.provenance import provenance

    origin = provenance(command)
    if runs < 1:
        raise ScenarioError(f"--runs {runs}: must be at least 1")
    if runs > MAX_RUNS:
        raise ScenarioError(f"--runs {runs}: at most {MAX_RUNS} runs per sweep")
    if workers < 1:
        raise ScenarioError(f"--workers {workers}: must be at least 1")
    seeds = check_seeds(seeds)
    if len(values) != 2 or str(values[0]) == str(values[1]):
        raise ValueError(f"values {list(values)!r}: give two different values")
    names = [str(v) for v in values]
    for o in overrides:
        if o.split("=", 1)[0].strip() == key:
            raise ScenarioError(f"--set {key}: compare-solvers sets it ({names[0]} and "
                                f"{names[1]})")
    planner = load_scenario(scenario, list(overrides)).planner.name
    per_value = {name: [*overrides, override_for(key, v)]
                 for name, v in zip(names, values, strict=True)}
    # Every sweep's scenario must load, and every sweep on disk be this one, first.
    loaded = {name: load_scenario(scenario, [*ovr, f'planner.name="{planner}"'])
              for name, ovr in per_value.items()}
    out_dir.mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        for name in names:
            check_manifest(out_dir / sweep_dir_name(name, seed), sweep_manifest(
                scenario, loaded[name], runs=runs, planners=[planner], root_seed=seed),
                top=out_dir)
    total = runs * len(seeds) * len(names)
    sweeps = []
    for i, (seed, name) in enumerate((s, n) for s in seeds for n in names):
        def sweep_progress(done: int, _total: int, offset: int = i * runs) -> None:
            if progress is not None:
                progress(offset + done, total)

        summary = run_montecarlo(scenario, runs=runs, planners=[planner],
                                 out_dir=out_dir / sweep_dir_name(name, seed), root_seed=seed,
                                 workers=workers, overrides=per_value[name],
                                 progress=sweep_progress, command=command)
        sweeps.append({"value": name, "root_seed": seed, "dir": sweep_dir_name(name, seed),
                       "reused_runs": summary["resume"]["reused_runs"]})
    rows, pairs = _paired_rows(out_dir, names, seeds, runs, planner)
    paired = paired_statistics(pairs, names)
    doc = {
        "comparison": "solvers", "scenario": scenario, "key": key, "values": names,
        "planner": planner, "runs_per_sweep": runs, "root_seeds": seeds,
        "overrides": list(overrides), "duration_s": loaded[names[0]].duration_s,
        "sweeps": sweeps,
        "solvers": {name: next(iter(summarise(rows[name]).values()), {"runs": 0})
                    for name in names},
        "paired": paired,
        "gate": gate_verdicts(paired, names),
        "provenance": origin,
    }
    write_json_atomic(out_dir / SOLVERS_FILE, doc)
    from jet_mj.record.figures import save_figure

    save_figure(plot_solvers(doc), out_dir / Path(SOLVERS_PNG).stem, formats=("png",))
    return doc


#: The paired differences of the figure: (key in ``paired``, estimate, axis label, gate
#: line or None).
FIGURE_PANELS = (
    ("horizon_detect_rate", "mean", "horizon detect rate", HORIZON_CI_FLOOR),
    ("all_tracked_at_end", "mean", "share of runs, all OIs tracked at end", None),
    ("track_loss_rate_per_min", "mean", "track losses per tracked-OI minute (1/min)", 0.0),
    ("all_discovered_time_s_median", "difference", "median time to find all (s)", 0.0),
)


def plot_solvers(doc: Mapping[str, Any]) -> Figure:
    """The paired differences with their 95 % intervals, one panel each.

    Parameters
    ----------
    doc : the ``solvers.json`` contents.

    Returns
    -------
    The figure: each panel a point (the difference) with its interval, zero drawn
    solid and the gate's line (the horizon floor, zero for "not worse") dashed.
    """
    from jet_mj.record.figures import new_figure

    paired = doc["paired"]
    fig = new_figure(2.6 * len(FIGURE_PANELS), 2.8)
    axes = fig.subplots(1, len(FIGURE_PANELS))
    for i, (ax, (name, field, label, line)) in enumerate(zip(axes, FIGURE_PANELS,
                                                           strict=True)):
        stat = paired[name]
        value, ci = stat.get(field), stat.get("ci95") or [None, None]
        ax.axhline(0.0, color="0.5", lw=1)
        if line is not None and line != 0.0:
            ax.axhline(line, ls="--", color="0.3", lw=1, label=f"gate {line:g}")
            ax.legend(fontsize=7, loc="best")
        if value is None:
            ax.annotate("n/a", (0, 0.5), xycoords=("data", "axes fraction"), ha="center",
                        va="center", fontsize=8, color="0.4")
        else:
            yerr = None
            if ci[0] is not None and ci[1] is not None:
                yerr = [[max(0.0, value - ci[0])], [max(0.0, ci[1] - value)]]
            ax.errorbar([0], [value], yerr=yerr, fmt="o", color=f"C{i}", capsize=4, lw=1.5)
        ax.set_xlim(-1.0, 1.0)
        ax.set_xticks([0], [paired["difference"]], fontsize=8)
        ax.set_ylabel(label)
        ax.yaxis.label.set_fontsize(8)
        ax.grid(axis="y", alpha=0.3)
    verdict = "passes" if doc["gate"]["passed"] else "does not pass"
    fig.suptitle(f"{doc['scenario']}: {doc['key']} {paired['difference']}, "
                 f"{paired['pairs']} pairs, 95 % intervals; the gate {verdict}", fontsize=10)
    return fig
