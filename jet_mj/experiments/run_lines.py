"""The lines of ``runs.jsonl``: one JSON object per finished run, each checked on reading.

A sweep appends one line per finished run and fsyncs it (:func:`append_line`).
On a resume :func:`read_runs` reads the file as bytes and checks every line
(:func:`check_run_line`): a damaged line (truncated by a crash, edited by hand, a
value out of its range) is reported with its line number, kept byte for byte in
``runs.jsonl.damaged``, and that run is done again (:func:`set_damage_aside`); it
is never skipped silently.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jet_mj import interrupts
from jet_mj.metrics import METRICS

RUNS_FILE = "runs.jsonl"
DAMAGED_FILE = f"{RUNS_FILE}.damaged"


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
    "track_losses": _INT, "track_loss_rate_per_min": _NUMBER, "cov_norm_mean_m2": _OPT_NUMBER,
    "planner_ms_p50": _NUMBER, "realtime_factor": _NUMBER,
    "horizon_detect_rate": _OPT_NUMBER, "all_discovered_time_s": _OPT_NUMBER,
    "tracked_at_end": _BOOL_LIST, "constraint_slack_min": _OPT_NUMBER,
    "hybrid_fallbacks": _INT,
}
_METRIC_UNITS = {m.name: m.unit for m in METRICS}
# Units of physical quantities that cannot be negative (durations, lengths, rates).
_NON_NEGATIVE_UNITS = frozenset({"s", "m", "ms", "m^2", "m^p", "1/min"})
# Unitless fractions in [0, 1] besides the rates.
_FRACTIONS = frozenset({"siap_completeness", "siap_spuriousness"})
# The metrics that are one value per true OI.
_PER_OI = frozenset({"discovery_time_s", "id_switches", "fragmentations"})
#: A run line nested deeper than this is damaged (the metrics are two levels deep).
MAX_LINE_DEPTH = 16
_LINE_KEYS = frozenset({"planner", "index", "seed", "status", "metrics", "error"})


def is_int(v: Any) -> bool:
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
    rates (``*_rate*``, unitless) and the SIAP completeness and spuriousness lie in
    [0, 1] or are null, durations, lengths and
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
        return None if is_int(v) and v >= 0 else \
            f"metrics.{name} = {v!r} is not a non-negative integer"
    if name == "tracked_at_end":
        return None if isinstance(v, list) and all(isinstance(b, bool) for b in v) else \
            f"metrics.{name} = {v!r} is not a list of booleans"
    if name == "faults":
        return None if isinstance(v, list) and all(isinstance(f, dict) for f in v) else \
            f"metrics.{name} = {v!r} is not a list of objects"
    items = v if isinstance(v, list) and name in _PER_OI else [v]
    for x in items:
        if x is None and unit != "count":
            continue
        if unit == "count":
            ok = (_is_number(x) and x >= 0) if name.endswith("_mean") else \
                (is_int(x) and x >= 0)
            kind = "a non-negative number" if name.endswith("_mean") else \
                "a non-negative integer (a count)"
        elif ("_rate" in name or name in _FRACTIONS) and unit == "":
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
        ok = (is_int(v) if kind is _INT else _is_number(v) if kind is _NUMBER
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
    if is_int(hybrid) and hybrid > metrics["horizon_checks"]:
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
    if not is_int(row.get("index")) or row["index"] < 0:
        return None, "index missing or not a non-negative integer"
    if not is_int(row.get("seed")):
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


def append_line(path: Path, row: dict[str, Any]) -> None:
    interrupts.pending()  # a run a signal disturbed is not a finished run
    with interrupts.deferred(), path.open("a", encoding="utf-8") as fh:  # a whole line
        fh.write(json.dumps(row, sort_keys=True, allow_nan=False) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _rewrite_without_damage(path: Path, state: ResumeState) -> None:
    """Keep the good lines only (atomically), so the file reads clean afterwards."""
    from jet_mj.atomic_io import write_text_atomic

    lines = [json.dumps(row, sort_keys=True, allow_nan=False) for row in state.done.values()]
    write_text_atomic(path, "".join(line + "\n" for line in lines))


def set_damage_aside(runs_path: Path, state: ResumeState) -> None:
    """Report the damaged lines of ``runs_path`` (each with its reason) on stderr, append
    them byte for byte to ``runs.jsonl.damaged`` beside it, and rewrite ``runs_path``
    with the good lines only (also when its last line lacks its newline)."""
    if state.damaged:
        for number in state.damaged:
            print(f"jet-mj: {runs_path}:{number}: {state.reasons.get(number, 'damaged')}",
                  file=sys.stderr)
        print(f"jet-mj: {runs_path}: damaged lines {list(state.damaged)} are ignored and "
              f"those runs done again (the lines are kept in {runs_path.name}.damaged)",
              file=sys.stderr)
        with (runs_path.parent / DAMAGED_FILE).open("ab") as fh:
            for number in state.damaged:
                fh.write(state.damaged_bytes.get(number, b"") + b"\n")
            fh.flush()
            os.fsync(fh.fileno())
    if state.damaged or state.unterminated:
        _rewrite_without_damage(runs_path, state)
