"""Monte Carlo sweeps: many seeded episodes, crash-safe, resumable, in parallel.

Every run is one episode of one planner with one child seed. Child seeds come
from the root seed by :meth:`numpy.random.SeedSequence.spawn`, so run ``k``
has the same seed for every planner (paired comparisons) and adding runs
never changes the earlier ones.

``DIR/runs.jsonl`` gets one line per finished run, appended and fsynced as it
finishes: a killed sweep loses at most the runs in flight, and running the
same command again resumes it. A damaged line is reported, kept and its run
done again, never skipped silently (:mod:`jet_mj.experiments.run_lines`).

``DIR/manifest.json`` says what the sweep is, and a resume is checked against
it: what must match and what may differ is in
:mod:`jet_mj.experiments.sweep_manifest`. ``--force-new`` moves the old sweep to
``DIR/previous-<n>/``.

A planner given twice is refused: it would run every episode twice.

``DIR/summary.json`` (atomic) aggregates the runs; ``DIR/comparison.md`` and
``DIR/comparison.png`` (atomic, rewritten with it) set the planners side by side.

Backends: ``process`` (a local process pool) and ``ray`` (optional extra,
``pip install jet-mj[ray]``; connects to a running cluster when
``RAY_ADDRESS`` is set, else starts a local one).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj import interrupts
from jet_mj.atomic_io import write_json_atomic
from jet_mj.experiments.comparison import COMPARISON_MD, COMPARISON_PNG, write_comparison
from jet_mj.experiments.run_lines import (
    DAMAGED_FILE,
    RUNS_FILE,
    append_line,
    is_int,
    read_runs,
    set_damage_aside,
)
from jet_mj.experiments.sweep_manifest import (
    MANIFEST_FILE,
    check_manifest,
    merged_manifest,
    move_aside,
    sweep_manifest,
)
from jet_mj.planning.registry import check_planner_spec
from jet_mj.scenario import ScenarioError, load_scenario

SUMMARY_FILE = "summary.json"
#: The files of one sweep; ``--force-new`` moves them aside together.
SWEEP_FILES = (MANIFEST_FILE, RUNS_FILE, DAMAGED_FILE, SUMMARY_FILE, COMPARISON_MD,
               COMPARISON_PNG)
#: The most runs per planner a sweep takes (the child seeds are made up front).
MAX_RUNS = 100_000
# Per-planner summary fields made of the runs' timings (machine-dependent).
SUMMARY_TIMING_FIELDS = ("planner_ms_p50_median", "realtime_factor_median")


def summary_without_timings(summary: dict[str, Any]) -> dict[str, Any]:
    """``summary`` without its timing fields and its ``resume`` and ``provenance``
    sections: what a sweep must reproduce exactly, whether it ran in one go or was
    killed and resumed."""
    out = {k: v for k, v in summary.items() if k not in ("resume", "provenance")}
    out["planners"] = {p: {k: v for k, v in row.items() if k not in SUMMARY_TIMING_FIELDS}
                       for p, row in summary["planners"].items()}
    return out


@dataclass(frozen=True, kw_only=True)
class RunSpec:
    """One episode of a sweep.

    Attributes
    ----------
    scenario : bundled name or path.
    planner : planner spec (:mod:`jet_mj.planning.registry`).
    index : run index ``k`` within the sweep.
    seed : the child seed of run ``k``.
    overrides : ``KEY=VALUE`` scenario overrides.
    """

    scenario: str
    planner: str
    index: int
    seed: int
    overrides: tuple[str, ...] = ()

    @property
    def key(self) -> tuple[str, int]:
        return (self.planner, self.index)


def child_seeds(root_seed: int, runs: int) -> list[int]:
    """``runs`` independent episode seeds from ``root_seed`` (SeedSequence.spawn)."""
    children = np.random.SeedSequence(root_seed).spawn(runs)
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run one episode; returns the line for ``runs.jsonl`` (errors are values)."""
    from jet_mj.episode import run_episode

    base = {"planner": spec.planner, "index": spec.index, "seed": spec.seed}
    try:
        scenario = load_scenario(spec.scenario, [*spec.overrides, f"seed={spec.seed}",
                                                 f'planner.name="{spec.planner}"'])
        result = run_episode(scenario)
    except ScenarioError:
        raise
    except Exception as exc:  # counted in the summary, never lost
        interrupted = interrupts.as_interrupt(exc) if interrupts.received() else None
        if interrupted is not None:  # a library's error made of a Ctrl-C is the Ctrl-C
            raise interrupted from None
        return {**base, "status": "error", "error": f"{type(exc).__name__}: {exc}"}
    return {**base, "status": "ok", "metrics": result.metrics}


def check_planners(planners: Sequence[str]) -> None:
    """At least one planner, none given twice; raises :class:`ScenarioError`."""
    if not planners:
        raise ScenarioError("--planner: give at least one planner")
    for k, p in enumerate(planners):
        if p in planners[:k]:
            raise ScenarioError(f"--planner {p}: given twice (each planner runs every seed "
                                "once)")


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion."""
    if trials == 0:
        return (math.nan, math.nan)
    p = successes / trials
    denom = 1 + z**2 / trials
    centre = (p + z**2 / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z**2 / (4 * trials**2)) / denom
    return (centre - half, centre + half)


def bootstrap_mean_interval(values: Sequence[float], rng: np.random.Generator,
                            n_boot: int = 2000, statistic=np.mean) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean (or of ``statistic``, e.g. ``np.median``).

    Values may be ``inf`` (a run that never got there): then the percentiles are
    taken at the nearest resample, so an end of the interval is ``inf``, never NaN.
    """
    x = np.asarray(values, dtype=float)
    if len(x) == 0:
        return (math.nan, math.nan)
    stats = statistic(x[rng.integers(0, len(x), size=(n_boot, len(x)))], axis=1)
    method = "linear" if np.all(np.isfinite(stats)) else "nearest"
    return (float(np.percentile(stats, 2.5, method=method)),
            float(np.percentile(stats, 97.5, method=method)))


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def hybrid_split(ok: list[dict[str, Any]], hits: int, checks: int) -> dict[str, Any]:
    """The pooled horizon checks split into JET's hybrid pursuits and the rest.

    Empty when a run predates the split (``horizon_checks_hybrid`` missing).
    """
    if not ok or any(not is_int(m.get("horizon_checks_hybrid")) for m in ok):
        return {}
    h_checks = sum(m["horizon_checks_hybrid"] for m in ok)
    h_hits = sum(round(m["horizon_detect_rate_hybrid"] * m["horizon_checks_hybrid"])
                 for m in ok if m["horizon_checks_hybrid"])
    c_hits, c_checks = hits - h_hits, checks - h_checks
    return {
        "horizon_checks_hybrid": h_checks,
        "horizon_detect_rate_hybrid": _finite(h_hits / h_checks) if h_checks else None,
        "horizon_detect_rate_hybrid_ci95": [_finite(v) for v in wilson_interval(h_hits,
                                                                                h_checks)],
        "horizon_detect_rate_constrained": _finite(c_hits / c_checks) if c_checks else None,
        "horizon_detect_rate_constrained_ci95": [_finite(v) for v in
                                                 wilson_interval(c_hits, c_checks)],
    }


#: The tracking metrics that :func:`tracking_means` averages over the runs.
TRACKING_MEANS = ("gospa_mean_m", "gospa_localisation_mean", "gospa_missed_mean",
                  "gospa_false_mean", "ospa_mean_m", "siap_completeness", "siap_ambiguity",
                  "siap_spuriousness", "siap_positional_accuracy_m")


def tracking_means(metrics: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The runs' tracking metrics (:mod:`jet_mj.tracking_metrics`), averaged over runs.

    Each of :data:`TRACKING_MEANS` is the mean over the runs that have a value
    (a SIAP ratio is null in a run with nothing to count; a run line written
    before the tracking metrics has none), ``None`` if none has;
    ``id_switches_per_run`` and ``fragmentations_per_run`` are the mean over
    the runs of each run's total over its OIs; ``runs`` counts the runs with
    the tracking metrics.
    """
    scored = [m for m in metrics if m.get("gospa_mean_m") is not None]
    out: dict[str, Any] = {"runs": len(scored)}
    for name in TRACKING_MEANS:
        values = [m[name] for m in scored if m.get(name) is not None]
        out[name] = float(np.mean(values)) if values else None
    for name in ("id_switches", "fragmentations"):
        totals = [sum(m[name]) for m in scored if m.get(name) is not None]
        out[f"{name}_per_run"] = float(np.mean(totals)) if totals else None
    return out


def summarise(rows: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Per planner: pooled rates with Wilson intervals, means with bootstrap intervals.

    ``gospa_mean_m_mean`` is the mean over the runs of each run's ``gospa_mean_m``
    (``gospa_runs`` of them), with its 95 % bootstrap interval ``gospa_mean_m_ci95``;
    ``tracking`` holds the other tracking metrics' means (:func:`tracking_means`).
    """
    by_planner: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_planner.setdefault(row["planner"], []).append(row)
    out: dict[str, Any] = {}
    for planner, prs in sorted(by_planner.items()):
        ok = [r["metrics"] for r in prs if r["status"] == "ok"]
        rng = np.random.default_rng(0)  # the bootstrap is part of the summary's determinism
        hits = sum(round(m["horizon_detect_rate"] * m["horizon_checks"]) for m in ok
                   if m["horizon_checks"])
        checks = sum(m["horizon_checks"] for m in ok)
        tracked = sum(all(m["tracked_at_end"]) for m in ok)
        hybrid = hybrid_split(ok, hits, checks)
        disc = [m["all_discovered_time_s"] for m in ok]
        disc_found = [d for d in disc if d is not None]
        fails = sum(m["solver_failures"] for m in ok)
        solves = sum(m["solver_solves"] for m in ok)
        losses = [m["track_loss_rate_per_min"] for m in ok]
        # Each run's mean GOSPA (a run line written before the tracking metrics has none).
        gospa = [m["gospa_mean_m"] for m in ok if m.get("gospa_mean_m") is not None]
        cov = [m["cov_norm_mean_m2"] for m in ok if m["cov_norm_mean_m2"] is not None]
        summary = {
            "runs": len(prs),
            "errors": len(prs) - len(ok),
            "horizon_detect_rate": _finite(hits / checks) if checks else None,
            "horizon_detect_rate_ci95": [_finite(v) for v in wilson_interval(hits, checks)],
            "horizon_checks": checks,
            **hybrid,
            "all_tracked_at_end_fraction": tracked / len(ok) if ok else None,
            "all_tracked_at_end_ci95": [_finite(v) for v in wilson_interval(tracked, len(ok))],
            # Runs that never discover every OI count as +inf: the median stays honest.
            "all_discovered_time_s_median": (float(np.median([d if d is not None else np.inf
                                                              for d in disc]))
                                             if disc else None),
            "all_discovered_fraction": len(disc_found) / len(ok) if ok else None,
            # null ends: the resampled median was a run that never found every OI.
            "all_discovered_time_s_median_ci95": [_finite(v) for v in bootstrap_mean_interval(
                [d if d is not None else np.inf for d in disc], np.random.default_rng(1),
                statistic=np.median)],
            "track_loss_rate_per_min_mean": float(np.mean(losses)) if losses else None,
            "track_loss_rate_per_min_ci95": [_finite(v) for v in
                                             bootstrap_mean_interval(losses, rng)],
            "track_losses_total": int(sum(m["track_losses"] for m in ok)),
            "solver_failure_fraction": fails / solves if solves else 0.0,
            "solver_solves": solves,
            "gospa_mean_m_mean": float(np.mean(gospa)) if gospa else None,
            "gospa_mean_m_ci95": [_finite(v) for v in bootstrap_mean_interval(
                gospa, np.random.default_rng(2))],
            "gospa_runs": len(gospa),
            "tracking": tracking_means(ok),
            # Over the runs with a confirmed track (the others have no value).
            "cov_norm_mean_m2": float(np.mean(cov)) if cov else None,
            "planner_ms_p50_median": float(np.median([m["planner_ms_p50"] for m in ok])) if ok
            else None,
            "realtime_factor_median": float(np.median([m["realtime_factor"] for m in ok])) if ok
            else None,
        }
        if summary["all_discovered_time_s_median"] == math.inf:
            summary["all_discovered_time_s_median"] = None
        out[planner] = summary
    return out


RAY_MISSING = ("--backend ray: Ray is not installed; install the extra with "
               "pip install -e '.[ray]' (or pip install 'jet-mj[ray]')")


def require_ray() -> None:
    """Raise :class:`ScenarioError` (one line naming the extra) when Ray is missing."""
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise ScenarioError(RAY_MISSING)


def _ray_map(specs: list[RunSpec], workers: int,
             address: str | None = None) -> Iterator[dict[str, Any]]:
    """Run the specs as Ray tasks, yielding each line as it finishes.

    Uses a Ray instance already initialised in this process as it is; else
    connects to ``address`` (``auto``, ``host:port``, ``ray://host:port``), or
    ``RAY_ADDRESS``, or starts a local instance with ``workers`` CPUs (shut
    down again at the end). Results are keyed by (planner, index), so their
    order of arrival does not matter. When the generator ends early (an
    interrupt, an error, or :meth:`close`), the tasks not yet collected are
    cancelled, so none runs on in a cluster, and a Ray started here is shut down.
    """
    try:
        import ray
    except ImportError:
        raise ScenarioError(RAY_MISSING) from None
    started, pending = False, []
    if not ray.is_initialized():
        address = address or os.environ.get("RAY_ADDRESS") or None
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_one)
        pending = [remote.remote(s) for s in specs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        with interrupts.deferred():  # a second signal does not stop the clean-up
            if started:  # ends every task with the instance
                ray.shutdown()
            else:  # force: kill a running episode (it writes nothing)
                for ref in pending:
                    with contextlib.suppress(Exception):
                        ray.cancel(ref, force=True)


def run_montecarlo(scenario: str, *, runs: int, planners: Sequence[str], out_dir: Path,
                   root_seed: int = 0, workers: int = 1, backend: str = "process",
                   ray_address: str | None = None, overrides: Sequence[str] = (),
                   progress: Callable[[int, int], None] | None = None,
                   command: str | None = None, force_new: bool = False) -> dict[str, Any]:
    """Run (or resume) a sweep and write ``runs.jsonl``, ``summary.json`` and, from the
    summary, ``comparison.md`` and ``comparison.png`` (:mod:`jet_mj.experiments.comparison`).

    Parameters
    ----------
    scenario : bundled name or path (validated before anything runs).
    runs : episodes per planner.
    planners : planner specs (:mod:`jet_mj.planning.registry`); every planner runs the
        same ``runs`` seeds.
    out_dir : output folder.
    root_seed : the sweep's root seed.
    workers : parallel episodes.
    backend : ``process`` or ``ray``.
    ray_address : Ray cluster to use (``auto``, ``host:port``); default
        ``RAY_ADDRESS``, else a local instance with ``workers`` CPUs.
    overrides : scenario overrides applied to every run.
    progress : called with (finished, total) after every run.
    command : the command line that started the sweep, for the summary's
        ``provenance`` section (:mod:`jet_mj.experiments.provenance`).
    force_new : move a sweep already in ``out_dir`` to ``out_dir/previous-<n>/`` and
        start afresh, instead of resuming it (a resume must match its manifest).

    Returns
    -------
    The summary (also written to ``out_dir / summary.json``), with a
    ``resume`` section saying what was found on disk and a ``provenance``
    section (command, commit and date at the start of this invocation).
    """
    if runs < 1:
        raise ScenarioError(f"--runs {runs}: must be at least 1")
    if runs > MAX_RUNS:
        raise ScenarioError(f"--runs {runs}: at most {MAX_RUNS} runs per planner")
    check_planners(planners)
    if workers < 1:
        raise ScenarioError(f"--workers {workers}: must be at least 1")
    if backend not in ("process", "ray"):
        raise ScenarioError(f"--backend {backend!r}: must be 'process' or 'ray'")
    if backend == "ray":
        require_ray()
    elif ray_address is not None:
        raise ScenarioError(f"--ray-address {ray_address!r}: needs --backend ray")
    from jet_mj.experiments.provenance import provenance

    origin = provenance(command)  # the commit the runs start from
    # Fail on bad input before spending any time.
    loaded = [load_scenario(scenario, [*overrides, f'planner.name="{planner}"'])
              for planner in planners]
    for s in loaded:
        check_planner_spec(s.planner.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    if force_new:
        move_aside(out_dir, SWEEP_FILES)
    manifest = sweep_manifest(scenario, loaded[0], runs=runs, planners=planners,
                              root_seed=root_seed)
    old_manifest = check_manifest(out_dir, manifest)
    runs_path = out_dir / RUNS_FILE
    state = read_runs(runs_path)
    write_json_atomic(out_dir / MANIFEST_FILE, merged_manifest(old_manifest, manifest,
                                                               out_dir))
    set_damage_aside(runs_path, state)
    seeds = child_seeds(root_seed, runs)
    specs = [RunSpec(scenario=scenario, planner=p, index=k, seed=seeds[k],
                     overrides=tuple(overrides)) for p in planners for k in range(runs)]
    for spec in specs:  # a line from another sweep (other seed) is not ours to reuse
        row = state.done.get(spec.key)
        if row is not None and int(row["seed"]) != spec.seed:
            raise ScenarioError(f"{runs_path}: run {spec.key} has seed {row['seed']}, this "
                                f"sweep gives {spec.seed}; use another --out or the same --seed")
    todo = [s for s in specs if s.key not in state.done]
    total, finished = len(specs), len(specs) - len(todo)
    if progress is not None:
        progress(finished, total)
    if todo:
        if backend == "ray":
            # closing: an interrupt between two lines cancels the remaining tasks at once.
            with contextlib.closing(_ray_map(todo, workers, ray_address)) as results:
                for row in results:
                    append_line(runs_path, row)
                    finished += 1
                    if progress is not None:
                        progress(finished, total)
        elif workers == 1:
            for spec in todo:
                append_line(runs_path, run_one(spec))
                finished += 1
                if progress is not None:
                    progress(finished, total)
        else:
            # spawn: no MuJoCo or GL state is inherited through fork.
            # The workers ignore SIGINT and SIGTERM: on either, this process stops them.
            pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"),
                                       initializer=interrupts.ignore)
            try:
                futures = [pool.submit(run_one, s) for s in todo]
                for fut in as_completed(futures):
                    append_line(runs_path, fut.result())
                    finished += 1
                    if progress is not None:
                        progress(finished, total)
            except BaseException as exc:
                # The killed workers' episodes write nothing; the finished runs are in
                # runs.jsonl already.
                interrupts.stop_pool(pool)
                interrupted = interrupts.as_interrupt(exc) if interrupts.received() else None
                if interrupted is not None and interrupted is not exc:
                    raise interrupted from None  # a pool broken by the same signal
                raise
            pool.shutdown()
    final = read_runs(runs_path)
    wanted = {s.key for s in specs}
    rows = [row for key, row in sorted(final.done.items()) if key in wanted]
    summary = {"scenario": scenario, "runs_per_planner": runs, "root_seed": root_seed,
               "planners": summarise(rows),
               "resume": {"reused_runs": total - len(todo), "damaged_lines": list(state.damaged)},
               "provenance": origin}
    write_json_atomic(out_dir / SUMMARY_FILE, summary)
    durations = {s.duration_s for s in loaded}
    levels = {1.0 - s.planner.alpha for s in loaded}
    write_comparison(summary, out_dir,
                     duration_s=durations.pop() if len(durations) == 1 else None,
                     nominal_detect_rate=levels.pop() if len(levels) == 1 else None)
    return summary
