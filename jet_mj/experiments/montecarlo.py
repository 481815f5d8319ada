"""Monte Carlo sweeps: many seeded episodes, crash-safe, resumable, in parallel.

Every run is one episode of one planner with one child seed. Child seeds come
from the root seed by :meth:`numpy.random.SeedSequence.spawn`, so run ``k``
has the same seed for every planner (paired comparisons) and adding runs
never changes the earlier ones.

``DIR/runs.jsonl`` gets one line per finished run, appended and fsynced as it
finishes: a killed sweep loses at most the runs in flight, and running the
same command again resumes it. A damaged line (truncated by a crash, edited
by hand, a value out of its range) is reported with its line number, kept
byte for byte in ``DIR/runs.jsonl.damaged``, and that run is done again; it
is never skipped silently.

``DIR/manifest.json`` says what the sweep is (:func:`sweep_manifest`), and a
resume is checked against it (:func:`check_manifest`):

- must match: the scenario after the overrides (compared field by field, so a
  field added to the schema since, at its default, is the same scenario), the
  duration, the root seed and the set of planners. Each changes what a run
  is; a resume with another value is refused with one line naming the field
  (``--out X holds a sweep with duration_s 1.0, not 3.0; use --force-new to
  start afresh``). ``--force-new`` moves the old sweep to ``DIR/previous-<n>/``.
- may differ: ``runs`` (more runs extend the sweep with the next child seeds;
  fewer summarise the first ones), the workers and the backend (they change
  no result), and the code and dependency versions. A new commit is usually
  not a new result (documentation, refactoring), and refusing would force
  every long sweep to start over; but runs from two versions are then pooled,
  so the resume says so on stderr and the manifest lists every version that
  added runs (``resumed_on``).

A planner given twice is refused: it would run every episode twice.

``DIR/summary.json`` (atomic) aggregates the runs; ``DIR/comparison.md`` and
``DIR/comparison.png`` (atomic, rewritten with it) set the planners side by side.

Backends: ``process`` (a local process pool) and ``ray`` (optional extra,
``pip install jet-mj[ray]``; connects to a running cluster when
``RAY_ADDRESS`` is set, else starts a local one).
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj.atomic_io import write_json_atomic
from jet_mj.experiments.comparison import COMPARISON_MD, COMPARISON_PNG, write_comparison
from jet_mj.metrics import METRICS
from jet_mj.planning.registry import check_planner_spec
from jet_mj.scenario import (
    PLANNERS,
    Scenario,
    ScenarioError,
    dump_scenario,
    load_scenario,
    scenario_difference,
    scenario_from_toml,
)

RUNS_FILE = "runs.jsonl"
DAMAGED_FILE = f"{RUNS_FILE}.damaged"
SUMMARY_FILE = "summary.json"
MANIFEST_FILE = "manifest.json"
MANIFEST_SCHEMA = 1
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
        return {**base, "status": "error", "error": f"{type(exc).__name__}: {exc}"}
    return {**base, "status": "ok", "metrics": result.metrics}


@dataclass(frozen=True, kw_only=True)
class ResumeState:
    """What an existing ``runs.jsonl`` holds.

    Attributes
    ----------
    done : (planner, index) -> the run's line.
    damaged : 1-based numbers of lines that could not be read.
    reasons : line number -> why it is damaged (one line, for the report).
    damaged_bytes : line number -> the damaged line's original bytes (kept in
        ``runs.jsonl.damaged``, newline excluded).
    unterminated : the last line is good but lacks its newline (killed between
        the two); the file is rewritten before anything is appended to it.
    """

    done: dict[tuple[str, int], dict[str, Any]]
    damaged: tuple[int, ...]
    reasons: dict[int, str] = field(default_factory=dict)
    damaged_bytes: dict[int, bytes] = field(default_factory=dict)
    unterminated: bool = False


# What summarise() and the calibration read from an "ok" line's metrics, and the
# JSON types they need (further range checks in _metric_problem).
_NUMBER, _INT, _OPT_NUMBER, _BOOL_LIST = "a number", "an integer", "a number or null", \
    "a list of booleans"
_SUMMARY_FIELDS = {
    "horizon_checks": _INT, "solver_failures": _INT, "solver_solves": _INT,
    "track_losses": _INT, "track_loss_rate_per_min": _NUMBER, "cov_norm_mean_m2": _NUMBER,
    "planner_ms_p50": _NUMBER, "realtime_factor": _NUMBER,
    "horizon_detect_rate": _OPT_NUMBER, "all_discovered_time_s": _OPT_NUMBER,
    "tracked_at_end": _BOOL_LIST, "constraint_slack_min": _OPT_NUMBER,
    "hybrid_fallbacks": _INT,
}
_METRIC_UNITS = {m.name: m.unit for m in METRICS}
# Units of physical quantities that cannot be negative (durations, lengths, rates).
_NON_NEGATIVE_UNITS = frozenset({"s", "m", "ms", "m^2", "1/min"})
#: A run line nested deeper than this is damaged (the metrics are two levels deep).
MAX_LINE_DEPTH = 16
_LINE_KEYS = frozenset({"planner", "index", "seed", "status", "metrics", "error"})


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _depth(obj: Any) -> int:
    """How deeply ``obj`` nests lists and objects (iteratively: no recursion limit)."""
    deepest, stack = 0, [(obj, 1)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, dict | list):
            deepest = max(deepest, level)
            if level <= MAX_LINE_DEPTH:
                stack.extend((v, level + 1) for v in
                             (item.values() if isinstance(item, dict) else item))
    return deepest


def _non_finite_path(obj: Any, where: str) -> str | None:
    """Where a non-finite float hides in a parsed line (``1e999`` parses as inf)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return where
    if isinstance(obj, dict):
        for k, v in obj.items():
            hit = _non_finite_path(v, f"{where}.{k}")
            if hit:
                return hit
    if isinstance(obj, list):
        for k, v in enumerate(obj):
            hit = _non_finite_path(v, f"{where}[{k}]")
            if hit:
                return hit
    return None


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid in a run line")


def _metric_problem(name: str, v: Any) -> str | None:
    """Why metric ``name`` = ``v`` is out of its range, or None.

    Counts are non-negative integers (a ``*_mean`` of counts a non-negative number),
    rates (``*_rate*``, unitless) lie in [0, 1] or are null, durations, lengths and
    timings are non-negative or null, ``constraint_slack_min`` lies in [-1, 1].
    """
    unit = _METRIC_UNITS.get(name)
    if unit is None:
        return f"metrics.{name} is not a metric"
    if name == "schema_version":
        from jet_mj.metrics import SCHEMA_VERSION

        return None if v == SCHEMA_VERSION else f"metrics.schema_version = {v!r}, " \
            f"expected {SCHEMA_VERSION}"
    if name in ("digest", "scenario", "planner"):
        return None if isinstance(v, str) else f"metrics.{name} = {v!r} is not a string"
    if name == "seed" or name.startswith("n_"):
        return None if _is_int(v) and v >= 0 else \
            f"metrics.{name} = {v!r} is not a non-negative integer"
    if name == "tracked_at_end":
        return None if isinstance(v, list) and all(isinstance(b, bool) for b in v) else \
            f"metrics.{name} = {v!r} is not a list of booleans"
    if name == "faults":
        return None if isinstance(v, list) and all(isinstance(f, dict) for f in v) else \
            f"metrics.{name} = {v!r} is not a list of objects"
    items = v if isinstance(v, list) and name == "discovery_time_s" else [v]
    for x in items:
        if x is None and unit != "count":
            continue
        if unit == "count":
            ok = (_is_number(x) and x >= 0) if name.endswith("_mean") else \
                (_is_int(x) and x >= 0)
            kind = "a non-negative number" if name.endswith("_mean") else \
                "a non-negative integer (a count)"
        elif "_rate" in name and unit == "":
            ok, kind = _is_number(x) and 0.0 <= x <= 1.0, "a rate in [0, 1] or null"
        elif name == "constraint_slack_min":
            ok, kind = _is_number(x) and -1.0 <= x <= 1.0, "in [-1, 1] or null"
        elif unit in _NON_NEGATIVE_UNITS or unit == "":
            ok, kind = _is_number(x) and x >= 0, "a non-negative number"
        else:  # pragma: no cover - every unit is handled above
            ok, kind = _is_number(x), "a number"
        if not ok:
            return f"metrics.{name} = {v!r} is not {kind}"
    return None


def _metrics_problem(metrics: dict[str, Any]) -> str | None:
    """Why an ``ok`` line's metrics cannot be used, or None."""
    for name, kind in _SUMMARY_FIELDS.items():
        if name not in metrics:
            return f"metrics.{name} missing"
        v = metrics[name]
        ok = (_is_int(v) if kind is _INT else _is_number(v) if kind is _NUMBER
              else v is None or _is_number(v) if kind is _OPT_NUMBER
              else isinstance(v, list) and all(isinstance(b, bool) for b in v))
        if not ok:
            return f"metrics.{name} = {v!r} is not {kind}"
    for name, v in metrics.items():
        why = _metric_problem(name, v)
        if why:
            return why
    if metrics["solver_failures"] > metrics["solver_solves"]:
        return (f"metrics.solver_failures = {metrics['solver_failures']} exceeds "
                f"metrics.solver_solves = {metrics['solver_solves']}")
    hybrid = metrics.get("horizon_checks_hybrid")
    if _is_int(hybrid) and hybrid > metrics["horizon_checks"]:
        return (f"metrics.horizon_checks_hybrid = {hybrid} exceeds "
                f"metrics.horizon_checks = {metrics['horizon_checks']}")
    if "n_targets" in metrics and len(metrics["tracked_at_end"]) != metrics["n_targets"]:
        return (f"metrics.tracked_at_end has {len(metrics['tracked_at_end'])} entries for "
                f"metrics.n_targets = {metrics['n_targets']}")
    return None


def check_run_line(line: str | bytes) -> tuple[dict[str, Any] | None, str | None]:
    """Parse one ``runs.jsonl`` line: ``(row, None)`` if usable, else ``(None, why)``.

    Every field is range-checked (:func:`_metric_problem`): a line is usable only
    if the summary can take it as it stands.
    """
    if isinstance(line, bytes):
        try:
            line = line.decode("utf-8")
        except UnicodeDecodeError as exc:
            return None, f"not UTF-8 (byte {exc.start + 1})"
    try:
        row = json.loads(line, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        body = line.rstrip()
        if exc.pos >= len(body) or exc.msg.startswith("Unterminated string") or \
                not body.endswith("}"):
            return None, f"truncated JSON ({exc.msg} at column {exc.colno})"
        return None, f"not valid JSON ({exc.msg} at column {exc.colno})"
    except RecursionError:
        return None, "JSON nested too deeply"
    except ValueError as exc:
        return None, str(exc)
    if not isinstance(row, dict):
        return None, f"a JSON {type(row).__name__}, not an object"
    if _depth(row) > MAX_LINE_DEPTH:
        return None, f"JSON nested deeper than {MAX_LINE_DEPTH} levels"
    hit = _non_finite_path(row, "line")
    if hit:
        return None, f"{hit} is not finite"
    extra = sorted(set(row) - _LINE_KEYS)
    if extra:
        return None, f"unknown fields {extra}"
    if not isinstance(row.get("planner"), str) or not row["planner"]:
        return None, "planner missing or not a string"
    if not _is_int(row.get("index")) or row["index"] < 0:
        return None, "index missing or not a non-negative integer"
    if not _is_int(row.get("seed")):
        return None, "seed missing or not an integer"
    if not 0 <= row["seed"] < 2**32:
        return None, f"seed {row['seed']} is not a child seed (0 <= seed < 2^32)"
    status = row.get("status")
    if status == "error":
        if not isinstance(row.get("error"), str):
            return None, "status 'error' without an error message"
        if "metrics" in row:
            return None, "status 'error' with a metrics object"
        return row, None
    if status != "ok":
        return None, f"status {status!r}, expected 'ok' or 'error'"
    metrics = row.get("metrics")
    if not isinstance(metrics, dict):
        return None, "status 'ok' without a metrics object"
    why = _metrics_problem(metrics)
    if why:
        return None, why
    return row, None


def read_runs(path: Path) -> ResumeState:
    """Read ``runs.jsonl``, separating good lines from damaged ones (with the reason).

    The file is read as bytes and split at newlines, so a damaged line is kept
    exactly as it was. A line is damaged when it is not UTF-8 or not JSON
    (truncated by a crash, or garbled), nests deeper than :data:`MAX_LINE_DEPTH`,
    holds NaN or infinity, lacks the run's key (planner, index, seed) or a
    status, or is an ``ok`` line whose metrics lack what the summary reads or
    hold a value out of its range (a negative count, a rate above 1). A second
    line for a run already read is damaged too ("repeats line N"); the first is
    kept.
    """
    done: dict[tuple[str, int], dict[str, Any]] = {}
    first_line: dict[tuple[str, int], int] = {}
    damaged: list[int] = []
    reasons: dict[int, str] = {}
    kept: dict[int, bytes] = {}
    if not path.exists():
        return ResumeState(done={}, damaged=())
    raw = path.read_bytes()
    unterminated = bool(raw) and not raw.endswith(b"\n")
    lines = raw.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        row, why = check_run_line(line)
        if row is not None:
            key = (row["planner"], row["index"])
            if key in done:
                row, why = None, f"repeats run {key} of line {first_line[key]}"
        if row is None:
            damaged.append(number)
            reasons[number] = str(why)
            kept[number] = line
            continue
        done[key] = row
        first_line[key] = number
    if damaged and damaged[-1] == len(lines):
        unterminated = False  # the damaged last line is dropped anyway
    return ResumeState(done=done, damaged=tuple(damaged), reasons=reasons,
                       damaged_bytes=kept, unterminated=unterminated)


def _normalised(base: Scenario) -> Scenario:
    """``base`` without what differs run by run: its seed and planner come from the sweep."""
    import dataclasses

    return dataclasses.replace(base, seed=0,
                               planner=dataclasses.replace(base.planner, name=PLANNERS[0]))


def sweep_manifest(scenario: str, base: Scenario, *, runs: int, planners: Sequence[str],
                   root_seed: int) -> dict[str, Any]:
    """What a sweep is: ``DIR/manifest.json``.

    Parameters
    ----------
    scenario : the bundled name or path given (for people; the comparison uses ``base``).
    base : the scenario with the sweep's overrides applied (seed and planner.name are
        set per run and left out: stored as 0 and ``jet``).

    Returns
    -------
    ``manifest_schema``, ``scenario``, ``scenario_toml`` (the scenario, as
    :func:`~jet_mj.scenario.dump_scenario`), ``scenario_digest`` (the first 16 hex
    digits of its SHA-256), ``duration_s``, ``planners`` (sorted), ``root_seed``,
    ``runs`` (the most asked for so far), ``code``
    (:func:`~jet_mj.experiments.provenance.code_version`) and ``environment``
    (:func:`~jet_mj.environment.numerical_environment`).
    """
    import hashlib

    from jet_mj.environment import numerical_environment
    from jet_mj.experiments.provenance import code_version

    text = dump_scenario(_normalised(base))
    return {"manifest_schema": MANIFEST_SCHEMA, "scenario": scenario, "scenario_toml": text,
            "scenario_digest": hashlib.sha256(text.encode("utf-8")).hexdigest()[:16],
            "duration_s": base.duration_s, "planners": sorted(planners),
            "root_seed": root_seed, "runs": runs, "code": code_version(),
            "environment": numerical_environment()}


def _force_new_hint(out_dir: Path) -> str:
    return f"use --force-new to start afresh (the old sweep moves to {out_dir}/previous-<n>/)"


def read_manifest(out_dir: Path, top: Path | None = None) -> dict[str, Any] | None:
    """The sweep's manifest, or None when the folder holds no sweep.

    Raises :class:`ScenarioError` when ``runs.jsonl`` holds runs but the manifest is
    missing or damaged: runs whose settings are unknown are never reused. ``top`` is
    the folder ``--force-new`` moves aside (default ``out_dir``).
    """
    top = out_dir if top is None else top
    path = out_dir / MANIFEST_FILE
    if not path.exists():
        runs = out_dir / RUNS_FILE
        if runs.exists() and runs.read_bytes().strip():
            raise ScenarioError(f"--out {out_dir} holds {RUNS_FILE} without {MANIFEST_FILE} "
                                f"(runs made with unknown settings); {_force_new_hint(top)}")
        return None
    try:
        manifest = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, RecursionError, ValueError) as exc:
        raise ScenarioError(f"{path}: damaged ({type(exc).__name__}); "
                            f"{_force_new_hint(top)}") from None
    keys = ("manifest_schema", "scenario_toml", "duration_s", "planners", "root_seed", "runs")
    if not isinstance(manifest, dict) or any(k not in manifest for k in keys) or \
            manifest["manifest_schema"] != MANIFEST_SCHEMA:
        raise ScenarioError(f"{path}: not a manifest of schema {MANIFEST_SCHEMA}; "
                            f"{_force_new_hint(top)}")
    return manifest


def check_manifest(out_dir: Path, new: dict[str, Any],
                   top: Path | None = None) -> dict[str, Any] | None:
    """Check that the sweep in ``out_dir`` (if any) is the sweep ``new`` describes.

    Returns the stored manifest (None for a fresh folder). Raises
    :class:`ScenarioError`, one line naming the first field that differs, when the
    duration, the root seed, the planners or the scenario differ (module notes).
    ``top`` is the ``--out`` folder when ``out_dir`` is a part of it (a calibration
    level); the message names both.
    """
    old = read_manifest(out_dir, top)
    if old is None:
        return None
    part = f" ({out_dir.name})" if top is not None and top != out_dir else ""
    top = out_dir if top is None else top
    prefix = f"--out {top} holds a sweep{part} with"
    hint = _force_new_hint(top)
    for key in ("duration_s", "root_seed", "planners"):
        if old[key] != new[key]:
            raise ScenarioError(f"{prefix} {key} {old[key]!r}, not {new[key]!r}; {hint}")
    try:
        stored = scenario_from_toml(str(old["scenario_toml"]), str(out_dir / MANIFEST_FILE))
    except ScenarioError as exc:
        raise ScenarioError(f"{out_dir / MANIFEST_FILE}: its scenario does not load any "
                            f"more ({exc}); {hint}") from None
    current = scenario_from_toml(new["scenario_toml"], "the sweep's scenario")
    diff = scenario_difference(stored, current)
    if diff is not None:
        raise ScenarioError(f"{prefix} {diff}; {hint}")
    return old


def _merged_manifest(old: dict[str, Any] | None, new: dict[str, Any],
                     out_dir: Path) -> dict[str, Any]:
    """The manifest to store: the old one, its ``runs`` raised, any new version noted."""
    if old is None:
        return new
    merged = {**old, "runs": max(int(old["runs"]), new["runs"])}
    seen = [{"code": old.get("code"), "environment": old.get("environment")},
            *old.get("resumed_on", [])]
    now = {"code": new["code"], "environment": new["environment"]}
    if now not in seen:
        made = f"code {old.get('code')}"
        from jet_mj.environment import environment_difference

        env = environment_difference(old.get("environment") or {}, new["environment"])
        what = (f"{made}, resumed on code {new['code']}" if old.get("code") != new["code"]
                else "")
        what = "; ".join(x for x in (what, env) if x)
        print(f"jet-mj: warning: --out {out_dir}: the sweep was started on another version "
              f"({what}); its runs and the new ones are pooled", file=sys.stderr)
        merged["resumed_on"] = [*old.get("resumed_on", []), now]
    return merged


def move_aside(out_dir: Path, names: Iterable[str]) -> Path | None:
    """Move the entries ``names`` of ``out_dir`` (those that exist) to a new
    ``out_dir/previous-<n>/``; returns it, or None when there was nothing to move."""
    present = [out_dir / n for n in names if (out_dir / n).exists()]
    if not present:
        return None
    taken = [int(p.name.split("-", 1)[1]) for p in out_dir.glob("previous-*")
             if p.name.split("-", 1)[1].isdigit()]
    target = out_dir / f"previous-{max(taken, default=0) + 1}"
    target.mkdir()
    for p in present:
        os.replace(p, target / p.name)
    print(f"jet-mj: --force-new: the earlier sweep is in {target}", file=sys.stderr)
    return target


def check_planners(planners: Sequence[str]) -> None:
    """At least one planner, none given twice; raises :class:`ScenarioError`."""
    if not planners:
        raise ScenarioError("--planner: give at least one planner")
    for k, p in enumerate(planners):
        if p in planners[:k]:
            raise ScenarioError(f"--planner {p}: given twice (each planner runs every seed "
                                "once)")


def _append_line(path: Path, row: dict[str, Any]) -> None:
    with path.open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(row, sort_keys=True, allow_nan=False) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _rewrite_without_damage(path: Path, state: ResumeState) -> None:
    """Keep the good lines only (atomically), so the file reads clean afterwards."""
    from jet_mj.atomic_io import write_text_atomic

    lines = [json.dumps(row, sort_keys=True, allow_nan=False) for row in state.done.values()]
    write_text_atomic(path, "".join(line + "\n" for line in lines))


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
    if not ok or any(not _is_int(m.get("horizon_checks_hybrid")) for m in ok):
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


def summarise(rows: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Per planner: pooled rates with Wilson intervals, means with bootstrap intervals."""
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
            "cov_norm_mean_m2": float(np.mean([m["cov_norm_mean_m2"] for m in ok])) if ok
            else None,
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
             address: str | None = None) -> Iterable[dict[str, Any]]:
    """Run the specs as Ray tasks, yielding each line as it finishes.

    Uses a Ray instance already initialised in this process as it is; else
    connects to ``address`` (``auto``, ``host:port``, ``ray://host:port``), or
    ``RAY_ADDRESS``, or starts a local instance with ``workers`` CPUs (shut
    down again at the end). Results are keyed by (planner, index), so their
    order of arrival does not matter.
    """
    try:
        import ray
    except ImportError:
        raise ScenarioError(RAY_MISSING) from None
    started = False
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
        if started:
            ray.shutdown()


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
    write_json_atomic(out_dir / MANIFEST_FILE, _merged_manifest(old_manifest, manifest,
                                                                out_dir))
    if state.damaged:
        for number in state.damaged:
            print(f"jet-mj: {runs_path}:{number}: {state.reasons.get(number, 'damaged')}",
                  file=sys.stderr)
        print(f"jet-mj: {runs_path}: damaged lines {list(state.damaged)} are ignored and "
              f"those runs done again (the lines are kept in {runs_path.name}.damaged)",
              file=sys.stderr)
        with (out_dir / DAMAGED_FILE).open("ab") as fh:
            for number in state.damaged:
                fh.write(state.damaged_bytes.get(number, b"") + b"\n")
            fh.flush()
            os.fsync(fh.fileno())
    if state.damaged or state.unterminated:
        _rewrite_without_damage(runs_path, state)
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
            results: Iterable[dict[str, Any]] = _ray_map(todo, workers, ray_address)
            for row in results:
                _append_line(runs_path, row)
                finished += 1
                if progress is not None:
                    progress(finished, total)
        elif workers == 1:
            for spec in todo:
                _append_line(runs_path, run_one(spec))
                finished += 1
                if progress is not None:
                    progress(finished, total)
        else:
            # spawn: no MuJoCo or GL state is inherited through fork.
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
                futures = [pool.submit(run_one, s) for s in todo]
                for fut in as_completed(futures):
                    _append_line(runs_path, fut.result())
                    finished += 1
                    if progress is not None:
                        progress(finished, total)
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
