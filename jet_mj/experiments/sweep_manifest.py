"""The sweep manifest, ``DIR/manifest.json``: what a sweep is, and the check of a resume.

:func:`sweep_manifest` builds it, :func:`read_manifest` reads it, and a resume is
checked against it (:func:`check_manifest`):

- must match: the scenario after the overrides (compared field by field, so a
  field added to the schema since, at its default, is the same scenario), the
  duration, the root seed and the set of planners. Each changes what a run
  is; a resume with another value is refused with one line naming the field
  (``--out X holds a sweep with duration_s 1.0, not 3.0; use --force-new to
  start afresh``). ``--force-new`` moves the old sweep to ``DIR/previous-<n>/``
  (:func:`move_aside`).
- may differ: ``runs`` (more runs extend the sweep with the next child seeds;
  fewer summarise the first ones), the workers and the backend (they change
  no result), and the code and dependency versions. A new commit is usually
  not a new result (documentation, refactoring), and refusing would force
  every long sweep to start over; but runs from two versions are then pooled,
  so the resume says so on stderr and the manifest lists every version that
  added runs (``resumed_on``, :func:`merged_manifest`).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from jet_mj.experiments.run_lines import RUNS_FILE
from jet_mj.scenario import (
    PLANNERS,
    Scenario,
    ScenarioError,
    dump_scenario,
    scenario_difference,
    scenario_from_toml,
)

MANIFEST_FILE = "manifest.json"
MANIFEST_SCHEMA = 1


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


def merged_manifest(old: dict[str, Any] | None, new: dict[str, Any],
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
