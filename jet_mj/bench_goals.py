"""The bench's goals (speed and path-solve quality), and how a ``bench.json`` value is looked up.

Shared by :mod:`jet_mj.bench` (which judges them) and :mod:`jet_mj.bench_figure`
(which draws them). Standard library only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

# name -> (description, dotted key, comparison, threshold). The path OCP's speed goals
# compare JET's default solver (real-time iterations) with a converged IPOPT solve of the
# same calls; its quality goals bound what that costs in J_LL (the objective gap,
# positive where the RTI plan is worse). DRAKE's goal is judged where pydrake and SNOPT
# are installed (otherwise its value is null: not measured).
GOALS: dict[str, tuple[str, str, str, float]] = {
    "path_ocp_rti_vs_ipopt": ("path OCP p50 <= 0.25 x IPOPT's on the same problems "
                              "(ratio RTI/IPOPT)", "path_ocp.rti_over_ipopt_median", "<=",
                              0.25),
    "path_ocp_rti_vs_ipopt_stretch": ("path OCP p50 <= 0.1 x IPOPT's (stretch)",
                                      "path_ocp.rti_over_ipopt_median", "<=", 0.1),
    "path_ocp_gap_median": ("path OCP objective gap to IPOPT, median <= 1 %",
                            "path_ocp.objective_gap.median", "<=", 0.01),
    "path_ocp_gap_p95": ("path OCP objective gap to IPOPT, p95 <= 5 %",
                         "path_ocp.objective_gap.p95", "<=", 0.05),
    "path_ocp_vs_drake": ("path OCP median <= DRAKE+SNOPT median (ratio ours/DRAKE)",
                          "path_ocp.ratio_median", "<=", 1.0),
    "path_ocp_p95": ("path OCP p95 <= 10 ms", "path_ocp.p95_ms", "<=", 10.0),
    "cycle_n5_p50": ("planning step n=5 p50 <= 8 ms", "cycle.n5.p50_ms", "<=", 8.0),
    "cycle_n5_p95": ("planning step n=5 p95 <= 30 ms", "cycle.n5.p95_ms", "<=", 30.0),
    "step_n5_p50": ("planning + belief update n=5 p50 <= 25 ms", "step.n5.p50_ms", "<=", 25.0),
    "cycle_n20_scaling": ("planning step p50 n=20 <= 4 x n=5", "cycle.n20_over_n5", "<=",
                          4.0),
    "episode_rtf": ("episode >= 5x real time (no Rerun, no video)",
                    "episode.realtime_factor", ">=", 5.0),
    "episode_rtf_stretch": ("episode >= 8x real time (no Rerun, no video; stretch)",
                            "episode.realtime_factor", ">=", 8.0),
    "episode_rtf_rerun": ("episode >= 4x real time with Rerun",
                          "episode.rerun.realtime_factor", ">=", 4.0),
    "montecarlo_scaling": ("Monte Carlo 2 workers >= 1.8x the throughput of 1",
                           "montecarlo.speedup", ">=", 1.8),
}


def format_value(value: Any) -> str:
    """A goal's measured value: two decimals, three significant digits below 0.1 in
    magnitude (an objective gap of 0.12 % is ``0.0012``), ``"n/a"`` when not measured."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        return f"{value:.3g}" if 0 < abs(value) < 0.1 else f"{value:.2f}"
    return str(value)


def lookup(d: Mapping[str, Any], dotted: str) -> Any:
    """``d["a"]["b"]`` for ``"a.b"``; ``None`` where a part is missing."""
    cur: Any = d
    for part in dotted.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            return None
        cur = cur[part]
    return cur


__all__ = ["GOALS", "format_value", "lookup"]
