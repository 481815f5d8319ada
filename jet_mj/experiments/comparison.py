"""The planner comparison of a Monte Carlo sweep: ``DIR/comparison.md`` and ``DIR/comparison.png``.

Both are drawn from the sweep's ``summary.json`` (see
:func:`jet_mj.experiments.montecarlo.summarise`) and nothing else: no number is
recomputed, only formatted. :func:`jet_mj.experiments.montecarlo.run_montecarlo`
rewrites them (atomically) every time it writes ``summary.json``, resumes included.

The table formats numbers as ``jet-mj report`` does (:mod:`jet_mj.report`): rates
with 3 decimals (the loss rate and GOSPA with 2), fractions as percentages, intervals
95 % (Wilson for proportions, bootstrap for the mean loss rate and the mean GOSPA).
The GOSPA column (the mean over the runs of each run's ``gospa_mean_m``, m) is left out
for a summary that has no GOSPA (written before the tracking metrics).
:func:`tracking_rows` gives the tracking table (``jet-mj report --table tracking``): the
means of each planner's ``tracking`` block.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jet_mj.atomic_io import write_text_atomic

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.figure import Figure

COMPARISON_MD = "comparison.md"
COMPARISON_PNG = "comparison.png"
NOT_REACHED = "not reached"
GOSPA_COLUMN = "mean GOSPA (m)"
COLUMNS = ("planner", "runs (ok / errors)", "horizon detect rate", "all OIs tracked at end",
           "median time to find all (share that found all)",
           "track losses per tracked-OI minute", GOSPA_COLUMN, "solver failures")


def _num(v: Any) -> float | None:
    """``v`` as a finite float, else None (summary.json stores inf and NaN as null)."""
    if v is None or isinstance(v, bool):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _interval(ci: Sequence[Any] | None) -> tuple[float, float] | None:
    if not ci or len(ci) != 2:
        return None
    lo, hi = _num(ci[0]), _num(ci[1])
    return None if lo is None or hi is None else (lo, hi)


def format_percent(fraction: float) -> str:
    """``0.95`` -> ``95``, ``0.625`` -> ``62.5`` (one decimal at most, no ``.0``)."""
    text = f"{100 * fraction:.1f}"
    return text[:-2] if text.endswith(".0") else text


def format_seconds(t: float) -> str:
    """``20.75`` -> ``20.75 s``, ``18.7`` -> ``18.7 s`` (two decimals at most)."""
    text = f"{t:.2f}".rstrip("0").rstrip(".")
    return f"{text} s"


def _rate_cell(row: Mapping[str, Any]) -> str:
    checks = int(row.get("horizon_checks") or 0)
    rate = _num(row.get("horizon_detect_rate"))
    if rate is None:
        return f"n/a ({checks} checks)"
    ci = _interval(row.get("horizon_detect_rate_ci95"))
    bounds = f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else ""
    return f"{rate:.3f}{bounds} ({checks} checks)"


def _fraction_cell(value: Any, ci95: Sequence[Any] | None) -> str:
    frac = _num(value)
    if frac is None:
        return "n/a"
    ci = _interval(ci95)
    bounds = f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci else ""
    return f"{format_percent(frac)} %{bounds}"


def _discovery_cell(row: Mapping[str, Any]) -> str:
    share = _num(row.get("all_discovered_fraction"))
    if share is None:
        return "n/a"
    median = _num(row.get("all_discovered_time_s_median"))
    when = NOT_REACHED if median is None else format_seconds(median)
    return f"{when} ({format_percent(share)} %)"


def _mean_cell(row: Mapping[str, Any], name: str) -> str:
    """``name``'s mean over runs with its 95 % interval, two decimals."""
    mean = _num(row.get(f"{name}_mean"))
    if mean is None:
        return "n/a"
    ci = _interval(row.get(f"{name}_ci95"))
    bounds = f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else ""
    return f"{mean:.2f}{bounds}"


def _loss_cell(row: Mapping[str, Any]) -> str:
    return _mean_cell(row, "track_loss_rate_per_min")


def _gospa_cell(row: Mapping[str, Any]) -> str:
    return _mean_cell(row, "gospa_mean_m")


def has_gospa(summary: Mapping[str, Any]) -> bool:
    """Whether the summary's planners carry GOSPA (a summary of the tracking metrics)."""
    return any("gospa_mean_m_mean" in row for row in summary["planners"].values())


def comparison_columns(summary: Mapping[str, Any]) -> tuple[str, ...]:
    """The table's columns for ``summary``: :data:`COLUMNS`, GOSPA's only if it has GOSPA."""
    return COLUMNS if has_gospa(summary) else tuple(c for c in COLUMNS if c != GOSPA_COLUMN)


def _solver_cell(row: Mapping[str, Any]) -> str:
    frac = _num(row.get("solver_failure_fraction"))
    solves = int(row.get("solver_solves") or 0)
    if frac is None:
        return f"n/a ({solves} solves)"
    return f"{100 * frac:.2f} % ({solves} solves)"


def comparison_rows(summary: Mapping[str, Any]) -> list[list[str]]:
    """One list of formatted cells per planner (:func:`comparison_columns`), in the
    summary's order."""
    gospa = has_gospa(summary)
    rows = []
    for planner, row in summary["planners"].items():
        runs, errors = int(row["runs"]), int(row["errors"])
        rows.append([f"`{planner}`", f"{runs - errors} / {errors}", _rate_cell(row),
                     _fraction_cell(row.get("all_tracked_at_end_fraction"),
                                    row.get("all_tracked_at_end_ci95")),
                     _discovery_cell(row), _loss_cell(row),
                     *([_gospa_cell(row)] if gospa else []), _solver_cell(row)])
    return rows


TRACKING_COLUMNS = ("planner", "runs with tracking metrics", "mean GOSPA (m)",
                    "localisation (m^p)", "missed OIs (m^p)", "false tracks (m^p)",
                    "mean OSPA (m)", "SIAP completeness", "SIAP ambiguity",
                    "SIAP spuriousness", "SIAP positional accuracy (m)",
                    "identity switches per run", "fragmentations per run")
"""The columns of :func:`tracking_rows`: the means of ``summary.json``'s ``tracking``."""


def _plain(v: Any, digits: int) -> str:
    num = _num(v)
    return "n/a" if num is None else f"{num:.{digits}f}"


def tracking_rows(summary: Mapping[str, Any]) -> list[list[str]]:
    """Per planner, the means over runs of the tracking metrics (:data:`TRACKING_COLUMNS`).

    From each planner's ``tracking`` (:func:`jet_mj.experiments.montecarlo.tracking_means`);
    ``n/a`` where the summary has none (a sweep run before the tracking metrics).
    """
    rows = []
    for planner, row in summary["planners"].items():
        tr = row.get("tracking") or {}
        rows.append([f"`{planner}`", str(int(tr.get("runs", 0))), _gospa_cell(row),
                     *(_plain(tr.get(k), 3) for k in ("gospa_localisation_mean",
                                                      "gospa_missed_mean", "gospa_false_mean",
                                                      "ospa_mean_m", "siap_completeness",
                                                      "siap_ambiguity", "siap_spuriousness",
                                                      "siap_positional_accuracy_m")),
                     _plain(tr.get("id_switches_per_run"), 2),
                     _plain(tr.get("fragmentations_per_run"), 2)])
    return rows


def intervals_note(summary: Mapping[str, Any], *, median: bool = False,
                   gospa: bool = True) -> str:
    """What the intervals of the table are (``median``: the median's too; ``gospa``:
    GOSPA's, if the summary has it)."""
    gospa = gospa and has_gospa(summary)
    means = ["the mean loss rate", *(["the mean GOSPA"] if gospa else []),
             *(["the median"] if median else [])]
    said = means[0] if len(means) == 1 else ", ".join(means[:-1]) + " and " + means[-1]
    return f"Intervals are 95 % (Wilson for proportions, bootstrap for {said})"


def comparison_markdown(summary: Mapping[str, Any], *, duration_s: float | None = None,
                        nominal_detect_rate: float | None = None) -> str:
    """The comparison table of a sweep, as markdown.

    Parameters
    ----------
    summary : the sweep's ``summary.json`` contents.
    duration_s : episode length, s (None: not known, said so in the header).
    nominal_detect_rate : the scenario's ``1 - alpha``, quoted in the header when known.

    Returns
    -------
    A header line, a note on the intervals, then one table row per planner.
    """
    duration = "duration not recorded" if duration_s is None else f"{duration_s:g} s each"
    header = (f"`{summary['scenario']}`, root seed {summary['root_seed']}, "
              f"{summary['runs_per_planner']} runs per planner ({duration}).")
    note = (f"{intervals_note(summary)}; "
            "\"not reached\": the median run did not find every OI.")
    if nominal_detect_rate is not None:
        note += f" The scenario's 1 - alpha is {nominal_detect_rate:g}."
    columns = comparison_columns(summary)
    lines = [header, "", note, "", "| " + " | ".join(columns) + " |",
             "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cells) + " |" for cells in comparison_rows(summary)]
    return "\n".join(lines) + "\n"


def _point(ax: Any, x: int, value: float | None, ci: tuple[float, float] | None,
           colour: str, scale: float = 1.0) -> None:
    """One planner's point with its interval, or ``n/a`` where the summary has none."""
    if value is None:
        ax.annotate("n/a", (x, 0.5), xycoords=("data", "axes fraction"), ha="center",
                    va="center", fontsize=8, color="0.4")
        return
    v = value * scale
    yerr = None
    if ci is not None:  # clip: a Wilson bound can sit a rounding error past the estimate
        yerr = [[max(0.0, v - ci[0] * scale)], [max(0.0, ci[1] * scale - v)]]
    ax.errorbar([x], [v], yerr=yerr, fmt="o", color=colour, capsize=4, lw=1.5)


def plot_comparison(summary: Mapping[str, Any], *,
                    nominal_detect_rate: float | None = None) -> Figure:
    """Three or four panels, one point per planner with its 95 % interval.

    Parameters
    ----------
    summary : the sweep's ``summary.json`` contents.
    nominal_detect_rate : the scenario's ``1 - alpha``, drawn dashed on the
        detection panel when given.

    Returns
    -------
    The figure: horizon detection rate (Wilson), share of runs with every OI
    tracked at the end (Wilson), mean track-loss rate (bootstrap), and the mean
    GOSPA (bootstrap) when the summary has it.
    """
    from jet_mj.record.figures import new_figure

    planners = list(summary["planners"])
    rows = list(summary["planners"].values())
    panels = 4 if has_gospa(summary) else 3
    fig = new_figure(panels * max(2.6, 1.0 + 0.55 * len(planners)), 2.8)
    axes = fig.subplots(1, panels)
    x = list(range(len(planners)))
    for i, row in enumerate(rows):
        colour = f"C{i}"
        _point(axes[0], i, _num(row.get("horizon_detect_rate")),
               _interval(row.get("horizon_detect_rate_ci95")), colour)
        _point(axes[1], i, _num(row.get("all_tracked_at_end_fraction")),
               _interval(row.get("all_tracked_at_end_ci95")), colour, scale=100.0)
        _point(axes[2], i, _num(row.get("track_loss_rate_per_min_mean")),
               _interval(row.get("track_loss_rate_per_min_ci95")), colour)
        if panels == 4:
            _point(axes[3], i, _num(row.get("gospa_mean_m_mean")),
                   _interval(row.get("gospa_mean_m_ci95")), colour)
    if nominal_detect_rate is not None:
        axes[0].axhline(nominal_detect_rate, ls="--", color="0.3", lw=1,
                        label=f"1 - alpha = {nominal_detect_rate:g}")
        axes[0].legend(fontsize=7, loc="lower right")
    axes[0].set_ylim(0.0, 1.0)
    axes[0].set_ylabel("horizon detect rate (fraction of checks)")
    axes[0].set_title("detected at t0 + T", fontsize=9)
    axes[1].set_ylim(0.0, 100.0)
    axes[1].set_ylabel("runs with all OIs tracked at end (%)")
    axes[1].set_title("all tracked at end", fontsize=9)
    axes[2].set_ylim(bottom=0.0)
    axes[2].set_ylabel("track losses per tracked-OI minute (1/min)")
    axes[2].set_title("track-loss rate (mean)", fontsize=9)
    if panels == 4:
        axes[3].set_ylim(bottom=0.0)
        axes[3].set_ylabel("GOSPA, mean over the steps of a run (m)")
        axes[3].set_title("GOSPA (mean over runs)", fontsize=9)
    for ax in axes:
        ax.set_xlim(-0.6, len(planners) - 0.4)
        ax.set_xticks(x, planners, rotation=20, ha="right", fontsize=8)
        ax.set_xlabel("planner")
        ax.yaxis.label.set_fontsize(8)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{summary['scenario']}: {summary['runs_per_planner']} runs per planner, "
                 "95 % intervals", fontsize=10)
    return fig


def write_comparison(summary: Mapping[str, Any], out_dir: Path, *,
                     duration_s: float | None = None,
                     nominal_detect_rate: float | None = None) -> list[Path]:
    """Write ``out_dir/comparison.md`` and ``out_dir/comparison.png`` atomically.

    Parameters
    ----------
    summary : the sweep's ``summary.json`` contents.
    out_dir : the sweep's folder.
    duration_s : episode length, s, for the header.
    nominal_detect_rate : the scenario's ``1 - alpha`` (header, dashed line).

    Returns
    -------
    The two paths, markdown first.
    """
    from jet_mj.record.figures import save_figure

    out_dir = Path(out_dir)
    md = write_text_atomic(out_dir / COMPARISON_MD,
                           comparison_markdown(summary, duration_s=duration_s,
                                               nominal_detect_rate=nominal_detect_rate))
    fig = plot_comparison(summary, nominal_detect_rate=nominal_detect_rate)
    (png,) = save_figure(fig, out_dir / Path(COMPARISON_PNG).stem, formats=("png",))
    return [md, png]
