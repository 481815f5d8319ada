"""Determinism across processes and BLAS/OpenMP thread counts.

The same scenario and seed, run by separate ``jet-mj run`` processes, must
give bit-identical metrics (the timing metrics of
:data:`jet_mj.metrics.TIMING_METRICS` excepted), the same digest, the same
resolved scenario and bit-identical trajectories, also with
``OMP_NUM_THREADS`` and ``OPENBLAS_NUM_THREADS`` set to 1 and 2. What this
covers, and what it does not (other MuJoCo or NumPy versions, other CPU
architectures), is in the README's "Determinism" section.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jet_mj.metrics import (
    METRIC_NAMES,
    TIMING_METRICS,
    canonical_json,
    deterministic_part,
    load_metrics,
    metrics_digest,
)

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
CASES = {
    "default-a": {},
    "default-b": {},
    "omp-1": {"OMP_NUM_THREADS": "1"},
    "omp-2": {"OMP_NUM_THREADS": "2"},
    "openblas-1": {"OPENBLAS_NUM_THREADS": "1"},
    "openblas-2": {"OPENBLAS_NUM_THREADS": "2"},
}
# JET (assignment, NBV, path OCP) on the bundled 5-robot scenario, long
# enough for tracks to be confirmed and the NBV to be solved several times.
ARGS = ["run", "paper-multi", "--seed", "3", "--duration", "8", "--no-rerun", "--quiet"]
COMPARED_ARRAYS = ("t_s", "robot_pose_true", "robot_pose_est", "robot_cov", "target_state",
                   "plan_xy", "nbv_goals", "assignment", "track_id", "track_mean", "track_cov",
                   "det_xy")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, str]]:
    """Each case run in its own process: (output folder, stdout)."""
    root = tmp_path_factory.mktemp("determinism")
    out = {}
    for name, extra in CASES.items():
        env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
        env.update(extra)
        folder = root / name
        proc = subprocess.run([sys.executable, "-m", "jet_mj.cli", *ARGS, "--out", str(folder)],
                              env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr
        out[name] = (folder, proc.stdout)
    return out


@pytest.mark.slow
def test_metrics_are_bit_identical_across_processes_and_thread_counts(runs) -> None:
    reference = load_metrics(runs["default-a"][0] / "metrics.json")
    ref_text = canonical_json(deterministic_part(reference))
    for name, (folder, _) in runs.items():
        metrics = load_metrics(folder / "metrics.json")
        # canonical JSON uses the shortest repr of every float: equal text is equal bits
        # (and tells -0.0 from 0.0, which == does not).
        assert canonical_json(deterministic_part(metrics)) == ref_text, name
        assert metrics["digest"] == reference["digest"] == metrics_digest(metrics), name
    # The comparison is not vacuous: the timings, which it leaves out, did differ.
    a = load_metrics(runs["default-a"][0] / "metrics.json")
    b = load_metrics(runs["default-b"][0] / "metrics.json")
    assert any(a[k] != b[k] for k in TIMING_METRICS)
    assert a["tracks_confirmed"] > 0 and a["solver_solves"] > 0


@pytest.mark.slow
def test_digest_line_resolved_scenario_and_trajectories_repeat(runs) -> None:
    ref_folder, ref_stdout = runs["default-a"]
    digest = load_metrics(ref_folder / "metrics.json")["digest"]
    ref_toml = (ref_folder / "scenario.toml").read_text()
    with np.load(ref_folder / "trajectory.npz") as z:
        ref_arrays = {k: z[k] for k in COMPARED_ARRAYS}
    for name, (folder, stdout) in runs.items():
        lines = [x for x in stdout.splitlines() if x.startswith("digest ")]
        assert lines == [f"digest {digest}  (metrics without timings)"], (name, stdout)
        assert re.fullmatch(r"[0-9a-f]{16}", digest)
        assert (folder / "scenario.toml").read_text() == ref_toml, name
        with np.load(folder / "trajectory.npz") as z:
            for key, ref in ref_arrays.items():
                got = z[key]
                assert got.dtype == ref.dtype and got.shape == ref.shape, (name, key)
                assert got.tobytes() == ref.tobytes(), (name, key)


def test_digest_ignores_timings_and_itself_and_sees_everything_else() -> None:
    base = {"schema_version": 1, "seed": 3, "track_losses": 2, "cov_norm_mean_m2": 0.1,
            "discovery_time_s": [1.0, None], "wall_time_s": 12.5, "planner_ms_p95": 40.0}
    d = metrics_digest(base)
    assert re.fullmatch(r"[0-9a-f]{16}", d)
    assert metrics_digest({**base, "wall_time_s": 99.0, "planner_ms_p95": 1.0}) == d
    assert metrics_digest({**base, "digest": "0" * 16}) == d
    assert metrics_digest({**base, "cov_norm_mean_m2": 0.1 + 1e-18}) == d  # the same float
    assert metrics_digest({**base, "cov_norm_mean_m2": np.nextafter(0.1, 1.0)}) != d
    assert metrics_digest({**base, "discovery_time_s": [1.0, 2.0]}) != d
    assert metrics_digest({**base, "track_losses": 3}) != d
    assert metrics_digest(dict(reversed(list(base.items())))) == d  # key order is irrelevant
    assert {"wall_time_s", "realtime_factor", "planner_ms_p50", "planner_ms_p95",
            "planner_ms_max", "belief_update_ms_p50"} <= TIMING_METRICS
    # Any metric named like a timing must be flagged as one, or the digest would vary.
    looks_timed = {k for k in METRIC_NAMES if re.search(r"_ms(_|$)|wall|realtime", k)}
    assert looks_timed <= TIMING_METRICS, looks_timed - TIMING_METRICS
