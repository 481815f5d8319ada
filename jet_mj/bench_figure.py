"""The bench's figure: a ``bench.json`` at a glance (``bench.png`` / ``bench.svg``).

:func:`plot_bench` draws every speed goal against its threshold, the planning
step against the team size, the path OCP against DRAKE + SNOPT, and the
episode's real-time factors. ``python -m jet_mj.bench_figure BENCH_JSON``
redraws it from a file (e.g. for ``docs/images``).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jet_mj.bench_goals import GOALS, lookup
from jet_mj.record.figures import new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

BENCH_FIGURE = "bench"  # -> bench.png and bench.svg, beside bench.json
_MARGIN_MIN = 1e-3  # the smallest goal margin drawn (log axis)


def plot_bench(bench: Mapping[str, Any]) -> Figure:
    """A ``bench.json`` (:func:`jet_mj.bench.run_bench`) at a glance, four panels.

    - *Goals*: each goal's margin, ``value / threshold`` for an upper bound and
      ``threshold / value`` for a lower bound, so that 1 is the threshold and
      anything left of it passes (log scale, margins below 1e-3 drawn at 1e-3,
      so an objective gap at or below zero shows as met; green pass, red fail,
      grey not measured), labelled with the value and the threshold.
    - *Planning step against the team size*: p50 and p95 of the planning step
      (assignment + NBV + every path) and of the step with the belief update,
      for each ``n``, with the n = 5 goals and the n = 20 scaling bound
      (:data:`~jet_mj.bench_goals.GOALS` times the n = 5 p50) as markers.
    - *Path OCP*: median and p95 per solve: ours (JET's default solver, RTI),
      its IPOPT twin on the same calls (warm) and DRAKE + SNOPT, warm and cold
      (bars missing where a side did not run), with the ratio ours / IPOPT and
      the objective gap under the panel.
    - *Episode*: real-time factors of the episode without recorders, with the
      path functions interpreted, with two path workers, with Rerun and with
      video, and the goals without recorders and with Rerun.

    Missing figures (``None``) are left out, never drawn as zero.
    """
    def get(dotted: str) -> float | None:
        v = lookup(bench, dotted)
        return v if isinstance(v, int | float) and math.isfinite(v) else None

    fig = new_figure(11.0, 7.5)
    (ax_goal, ax_n), (ax_ocp, ax_ep) = fig.subplots(2, 2)

    # Goals.
    goals = bench.get("goals") or {}
    for row, (name, (_desc, key, op, thr)) in enumerate(GOALS.items()):
        value = get(key)
        if value is None or (value <= 0 and op == ">="):
            ax_goal.text(1.0, row, "  not measured", va="center", fontsize=7, color="0.4")
            continue
        # An upper bound met at or below zero (an objective gap) is drawn at the axis' end.
        margin = max(value / thr, _MARGIN_MIN) if op == "<=" else thr / value
        passed = (goals.get(name) or {}).get("pass")
        passed = margin <= 1.0 if passed is None else passed
        ax_goal.barh(row, margin, color="#2ca02c" if passed else "#d62728", height=0.6)
        ax_goal.text(margin, row, f"  {value:.3g} vs {thr:g}", va="center", fontsize=7)
    ax_goal.set_yticks(range(len(GOALS)), [g[0] for g in GOALS.values()], fontsize=7)
    ax_goal.invert_yaxis()
    ax_goal.set_xscale("log")
    ax_goal.axvline(1.0, color="0.2", lw=1)
    lo, hi = ax_goal.get_xlim()
    ax_goal.set_xlim(max(min(lo, 0.05), 0.5 * _MARGIN_MIN), max(hi, 10.0))
    ax_goal.set_xlabel("measured / goal (left of 1 passes)")
    ax_goal.set_title("goals", fontsize=10)

    # Planning step against n.
    ns = sorted(int(k[1:]) for k in (bench.get("cycle") or {}) if k[1:].isdigit())
    for section, colour, what in (("cycle", "C0", "planning step"),
                                  ("step", "C1", "step with belief update")):
        for stat, style in (("p50_ms", "o-"), ("p95_ms", "s--")):
            pts = [(n, get(f"{section}.n{n}.{stat}")) for n in ns]
            pts = [(n, v) for n, v in pts if v is not None]
            if pts:
                ax_n.plot(*zip(*pts, strict=True), style, color=colour, ms=4,
                          label=f"{what} {stat[:3]}")
    for key, mark, text in (("cycle_n5_p50", "v", "goal p50"), ("cycle_n5_p95", "^", "goal p95"),
                            ("step_n5_p50", "D", "goal p50 with belief")):
        ax_n.plot([5], [GOALS[key][3]], mark, color="k", mfc="none", ms=7, label=text)
    p5 = get("cycle.n5.p50_ms")
    if p5 is not None and 20 in ns:
        ax_n.plot([20], [GOALS["cycle_n20_scaling"][3] * p5], "x", color="k", ms=7,
                  label=f"n = 20 bound ({GOALS['cycle_n20_scaling'][3]:g} x n = 5 p50)")
    ax_n.set_xscale("log")
    ax_n.set_yscale("log")
    if ns:
        ax_n.set_xticks(ns, [str(n) for n in ns])
    ax_n.set_xlabel("robots n (m = min(3, n) tracked OIs)")
    ax_n.set_ylabel("ms")
    ax_n.legend(fontsize=6, loc="upper left")
    ax_n.grid(alpha=0.3, which="both")
    ax_n.set_title("planning step against the team size", fontsize=10)

    # Path OCP.
    # A bench.json that names no solver holds IPOPT solves.
    solver = str(lookup(bench, "path_ocp.problem.solver") or "ipopt").upper()
    sides = ((f"ours ({solver})", "C0", {"warm": "path_ocp.warm.ours",
                                         "cold": "path_ocp.cold.ours"}),
             ("IPOPT twin", "C2", {"warm": "path_ocp.ipopt.ipopt"}),
             ("DRAKE + SNOPT", "C3", {"warm": "path_ocp.warm.drake",
                                      "cold": "path_ocp.cold.drake"}))
    groups = ("warm", "cold")
    width = 0.27
    for g, group in enumerate(groups):
        for s, (label, colour, keys) in enumerate(sides):
            key = keys.get(group)
            med = get(f"{key}_median_ms") if key else None
            if med is None:
                continue
            p95 = get(f"{key}_p95_ms")
            x = g + (s - 1) * width
            ax_ocp.bar(x, med, width=width * 0.9, color=colour, label=label if g == 0 else None)
            if p95 is not None:
                ax_ocp.plot([x], [p95], "_", color="k", ms=12, mew=1.5,
                            label="p95" if g == 0 and s == 0 else None)
            ax_ocp.text(x, med, f"{med:.3g}", ha="center", va="bottom", fontsize=7)
    ax_ocp.axhline(GOALS["path_ocp_p95"][3], color="0.3", ls=":", lw=1,
                   label="p95 goal (warm)")
    ratio = get("path_ocp.rti_over_ipopt_median")
    gap_med, gap_p95 = get("path_ocp.objective_gap.median"), get("path_ocp.objective_gap.p95")
    notes = []
    if ratio is not None:
        notes.append(f"ours / IPOPT p50 {ratio:.3g} (goal <= "
                     f"{GOALS['path_ocp_rti_vs_ipopt'][3]:g})")
    if gap_med is not None and gap_p95 is not None:
        notes.append(f"objective gap median {100 * gap_med:.2g} %, p95 {100 * gap_p95:.2g} %")
    if notes:
        ax_ocp.set_xlabel("; ".join(notes), fontsize=7)
    ax_ocp.set_xticks(range(len(groups)), [f"{g} solves" for g in groups])
    ax_ocp.set_yscale("log")
    lo, hi = ax_ocp.get_ylim()  # the goal line is not part of autoscaling; room for the legend
    ax_ocp.set_ylim(min(lo, 0.5 * GOALS["path_ocp_p95"][3]), hi * 4.0)
    ax_ocp.set_ylabel("ms per solve (median bar)")
    ax_ocp.legend(fontsize=7, loc="upper right")
    ax_ocp.set_title("path OCP, the same problems", fontsize=10)

    # Episode.
    bars = [("no recorders", "episode.realtime_factor"),
            ("paths interpreted", "episode.interpreted.realtime_factor"),
            ("path workers", "episode.path_workers.realtime_factor"),
            ("Rerun", "episode.rerun.realtime_factor"),
            ("video", "episode.video.realtime_factor")]
    for i, (_, key) in enumerate(bars):
        v = get(key)
        if v is not None:
            ax_ep.bar(i, v, color="0.55", width=0.6)  # neutral: the goal lines judge
            ax_ep.text(i, v, f"{v:.2f}x", ha="center", va="bottom", fontsize=7)
    ax_ep.axhline(GOALS["episode_rtf"][3], color="0.3", ls="--", lw=1, label="goal, no recorders")
    ax_ep.axhline(GOALS["episode_rtf_rerun"][3], color="0.3", ls=":", lw=1,
                  label="goal with Rerun")
    ax_ep.axhline(1.0, color="0.6", lw=0.8)
    ax_ep.set_xticks(range(len(bars)), [b[0] for b in bars], fontsize=7, rotation=12)
    ax_ep.set_ylabel("simulated s per wall s")
    ax_ep.legend(fontsize=7)
    sim = get("episode.sim_s")
    ax_ep.set_title(f"episode real-time factor ({sim:g} s paper-multi)" if sim else
                    "episode real-time factor", fontsize=10)

    when = " ".join(str(bench[k]) for k in ("date", "cpu") if bench.get(k))
    quick = " (quick run: not a benchmark)" if bench.get("quick") else ""
    fig.suptitle(f"jet-mj bench {when}{quick}".strip(), fontsize=11)
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m jet_mj.bench_figure BENCH_JSON [--out STEM]``: redraw a bench's figure."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m jet_mj.bench_figure")
    parser.add_argument("bench_json")
    parser.add_argument("--out", default=None, help="file stem (default: beside the JSON)")
    args = parser.parse_args(argv)
    src = Path(args.bench_json)
    stem = args.out if args.out is not None else src.with_name(BENCH_FIGURE)
    for p in save_figure(plot_bench(json.loads(src.read_text())), stem):
        print(p)
    return 0


__all__ = ["BENCH_FIGURE", "plot_bench"]

if __name__ == "__main__":
    sys.exit(main())
