"""The bench's speed goals, and how a ``bench.json`` value is looked up.

Shared by :mod:`jet_mj.bench` (which judges them) and :mod:`jet_mj.bench_figure`
(which draws them). Standard library only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

# name -> (description, dotted key, comparison, threshold)
GOALS: dict[str, tuple[str, str, str, float]] = {
    "path_ocp_vs_drake": ("path OCP median <= DRAKE+SNOPT median (ratio ours/DRAKE)",
                          "path_ocp.ratio_median", "<=", 1.0),
    "path_ocp_p95": ("path OCP p95 <= 10 ms", "path_ocp.p95_ms", "<=", 10.0),
    "cycle_n5_p50": ("planning step n=5 p50 <= 15 ms", "cycle.n5.p50_ms", "<=", 15.0),
    "cycle_n5_p95": ("planning step n=5 p95 <= 50 ms", "cycle.n5.p95_ms", "<=", 50.0),
    "step_n5_p50": ("planning + belief update n=5 p50 <= 25 ms", "step.n5.p50_ms", "<=", 25.0),
    "cycle_n20_scaling": ("planning step p50 n=20 <= 4.5 x n=5", "cycle.n20_over_n5", "<=",
                          4.5),
    "episode_rtf": ("episode >= 5x real time (no Rerun, no video)",
                    "episode.realtime_factor", ">=", 5.0),
    "episode_rtf_rerun": ("episode >= 3x real time with Rerun",
                          "episode.rerun.realtime_factor", ">=", 3.0),
    "montecarlo_scaling": ("Monte Carlo 2 workers >= 1.8x the throughput of 1",
                           "montecarlo.speedup", ">=", 1.8),
}


def lookup(d: Mapping[str, Any], dotted: str) -> Any:
    """``d["a"]["b"]`` for ``"a.b"``; ``None`` where a part is missing."""
    cur: Any = d
    for part in dotted.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            return None
        cur = cur[part]
    return cur


__all__ = ["GOALS", "lookup"]
