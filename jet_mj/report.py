"""``jet-mj report``: Markdown tables from result files, and the documents that hold them.

:func:`render` turns the result files of ``jet-mj montecarlo`` (``summary.json``),
``jet-mj calibrate`` (``calibration.json``), ``jet-mj compare-solvers``
(``solvers.json``), ``jet-mj study`` (``study.json``) and ``jet-mj bench``
(``bench.json``) into Markdown tables, each followed by the
command, commit and date that produced it (the file's ``provenance`` section,
:mod:`jet_mj.experiments.provenance`). Nothing is recomputed: the numbers are
the file's, formatted.

A document holds report output between marker comments::

    <!-- jet-mj report docs/results/compare/summary.json -->
    ...the output of `jet-mj report docs/results/compare/summary.json`...
    <!-- end jet-mj report -->

The opening marker carries the command's arguments (paths relative to the
repository root; options as ``--headline`` or ``--table=NAME``, one word each).
:func:`regenerate` rewrites every such block from its files
(``scripts/regen-docs``), and :func:`stale_blocks` lists the blocks that differ
from what the files give (``tests/test_docs.py``), so a table cannot drift from
its data.
"""

from __future__ import annotations

import json
import re
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from jet_mj.experiments.comparison import (
    COLUMNS,
    TRACKING_COLUMNS,
    comparison_columns,
    comparison_rows,
    intervals_note,
    tracking_rows,
)

BLOCK_RE = re.compile(r"(<!-- jet-mj report (?P<args>[^>]*?) -->\n)(?P<body>.*?)"
                      r"(<!-- end jet-mj report -->)", re.DOTALL)
"""A report block in a Markdown document: opening marker, body, closing marker."""

HEADLINE_COLUMNS = (0, 2, 3, 4, 5)
"""The columns of :data:`jet_mj.experiments.comparison.COLUMNS` in the headline table."""


class ReportError(ValueError):
    """A file ``jet-mj report`` cannot render (the message names it and says why)."""


def _load(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ReportError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise ReportError(f"{path}: not JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(doc, dict):
        raise ReportError(f"{path}: not a JSON object")
    return doc


def kind_of(doc: Mapping[str, Any]) -> str:
    """Which command wrote ``doc``: ``montecarlo``, ``calibrate``, ``compare-solvers``,
    ``study`` or ``bench``.

    Raises
    ------
    ReportError
        When the document matches none of them.
    """
    if "planners" in doc and "runs_per_planner" in doc:
        return "montecarlo"
    if "levels" in doc and "runs_per_level" in doc:
        return "calibrate"
    if doc.get("comparison") == "solvers" and "paired" in doc and "gate" in doc:
        return "compare-solvers"
    if "study" in doc:
        return "study"
    if "goals" in doc and "path_ocp" in doc:
        return "bench"
    raise ReportError("not a summary.json, calibration.json, solvers.json, study.json or "
                      "bench.json")


def provenance_line(doc: Mapping[str, Any]) -> str:
    """One sentence naming the command, commit and date that produced ``doc``."""
    origin = doc.get("provenance")
    if not isinstance(origin, Mapping):
        return "Command, commit and date not recorded in the file."
    command = origin.get("command")
    said = f"`{command}`" if command else "a library call"
    return f"Produced by {said} at commit `{origin.get('commit')}` on {origin.get('date')}."


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def render_montecarlo(doc: Mapping[str, Any], *, headline: bool = False) -> str:
    """The planner comparison of a ``summary.json``.

    Parameters
    ----------
    doc : the ``summary.json`` contents.
    headline : the short table (detection, tracked at end, discovery, losses).

    Returns
    -------
    Markdown: a title line, the table and the provenance line.
    """
    rows = comparison_rows(doc)
    head: Sequence[str] = comparison_columns(doc)
    if headline:
        head = [COLUMNS[i] for i in HEADLINE_COLUMNS]
        rows = [[r[i] for i in HEADLINE_COLUMNS] for r in rows]
    title = (f"`{doc['scenario']}`, root seed {doc['root_seed']}, "
             f"{doc['runs_per_planner']} runs per planner. "
             f"{intervals_note(doc, median=True, gospa=not headline)}.")
    return "\n".join([title, "", *_table(head, rows), "", provenance_line(doc)]) + "\n"


def render_tracking(doc: Mapping[str, Any]) -> str:
    """The tracking metrics of a ``summary.json`` per planner (``--table tracking``).

    Means over the runs of GOSPA and its parts, OSPA, SIAP, identity switches and
    fragmentations (:func:`jet_mj.experiments.comparison.tracking_rows`).
    """
    title = (f"`{doc['scenario']}`, root seed {doc['root_seed']}, "
             f"{doc['runs_per_planner']} runs per planner: the means over the runs of "
             f"each run's tracking metrics (docs/metrics.md); the mean GOSPA with its "
             f"95 % bootstrap interval, its parts in m^p (p = `metrics.gospa_p`).")
    return "\n".join([title, "", *_table(TRACKING_COLUMNS, tracking_rows(doc)), "",
                      provenance_line(doc)]) + "\n"


def render_calibration(doc: Mapping[str, Any]) -> str:
    """The calibration table of a ``calibration.json`` (nominal against empirical level)."""
    from jet_mj.experiments.calibration import format_table

    overrides = " ".join(f"`--set {o}`" for o in doc.get("overrides", []))
    title = (f"`{doc['scenario']}`, planner `{doc['planner']}`, {doc['runs_per_level']} runs "
             f"per level, root seed {doc['root_seed']}"
             + (f", {overrides}" if overrides else "") + ".")
    return "\n".join([title, "", format_table(dict(doc)), "", provenance_line(doc)]) + "\n"


def _signed(v: Any, digits: int = 3, scale: float = 1.0) -> str:
    return "n/a" if v is None else f"{scale * v:+.{digits}f}"


def _ci(ci: Sequence[Any] | None, digits: int = 3, scale: float = 1.0) -> str:
    if not ci or ci[0] is None or ci[1] is None:
        return "[n/a]"
    return f"[{scale * ci[0]:+.{digits}f}, {scale * ci[1]:+.{digits}f}]"


def _verdict(holds: Any) -> str:
    return "n/a" if holds is None else ("holds" if holds else "fails")


def _gate_numbers(name: str, c: Mapping[str, Any], names: Sequence[str]) -> str:
    """The numbers a gate criterion of a ``solvers.json`` was decided on, as text."""
    new, ref = names
    if name == "all_tracked_at_end":
        return (f"{new} {c[f'{new}_runs']} of {c['pairs']} runs, {ref} {c[f'{ref}_runs']} "
                f"of {c['pairs']}")
    if name == "solver_failure_share":
        share = "n/a" if c["share"] is None else f"{100 * c['share']:.3f} %"
        return f"{share} ({c['solver_failures']} of {c['solver_solves']} solves)"
    digits = 1 if name == "all_discovered_time_s_median" else 3
    return (f"{_signed(c['difference'], digits)} {_ci(c['ci95'], digits)} "
            f"({c['pairs']} pairs)")


def _criteria(doc: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    """The gate criteria of a ``solvers.json``, in the order of
    :data:`jet_mj.experiments.solvers.GATE_CRITERIA` (the file's keys are sorted)."""
    from jet_mj.experiments.solvers import GATE_CRITERIA

    crit = doc["gate"]["criteria"]
    order = [k for k in GATE_CRITERIA if k in crit] + [k for k in crit if k not in GATE_CRITERIA]
    return [(k, crit[k]) for k in order]


def gate_lines(doc: Mapping[str, Any]) -> list[str]:
    """The gate of a ``solvers.json`` as plain lines: one per criterion, then the outcome."""
    names = doc["values"]
    lines = [f"{_verdict(c['holds']):5s}  {name}: {_gate_numbers(name, c, names)}"
             for name, c in _criteria(doc)]
    return [*lines, "gate: " + ("passes" if doc["gate"]["passed"] else "does not pass")]


def render_solvers(doc: Mapping[str, Any]) -> str:
    """The paired comparison and the gate of a ``solvers.json`` (``--table solvers``).

    Parameters
    ----------
    doc : the ``solvers.json`` contents (:mod:`jet_mj.experiments.solvers`).

    Returns
    -------
    Markdown: a title line, the comparison table (each side, the paired difference
    and its 95 % interval, how it is computed), the gate table, the outcome and the
    provenance line.
    """
    new, ref = doc["values"]
    paired, solvers = doc["paired"], doc["solvers"]
    h, t = paired["horizon_detect_rate"], paired["all_tracked_at_end"]
    loss, med = paired["track_loss_rate_per_min"], paired["all_discovered_time_s_median"]
    fail, fb = paired["solver_failure_share"], paired.get("path_rti_fallback_share")

    def side(name: str, key: str, digits: int) -> str:
        return _fmt(solvers.get(name, {}).get(key), digits)

    def median_cell(name: str) -> str:
        m = med.get(f"{name}_median_s")
        if m is None:
            return "n/a"
        bound = " (censored: a lower bound)" if med.get(f"{name}_median_censored") else ""
        return f"{m:.1f} s{bound}, {med[f'{name}_censored_runs']} runs censored"

    def share_cell(block: Mapping[str, Any], name: str, count: str, denominator: str) -> str:
        b = block[name]
        share = "n/a" if b["share"] is None else f"{100 * b['share']:.3f} %"
        return f"{share} ({b[count]} of {b[denominator]})"

    rows = [
        ["horizon detect rate", side(new, "horizon_detect_rate", 3),
         side(ref, "horizon_detect_rate", 3), _signed(h["mean"]), _ci(h["ci95"]),
         f"mean of per-run paired differences, t ({h['pairs']} pairs with checks)"],
        ["runs with every OI tracked at end", f"{t[f'{new}_runs']} of {t['pairs']}",
         f"{t[f'{ref}_runs']} of {t['pairs']}", _signed(t["mean"]), _ci(t["ci95"]),
         "mean of paired 0/1 differences, t"],
        ["track losses per tracked-OI minute", side(new, "track_loss_rate_per_min_mean", 3),
         side(ref, "track_loss_rate_per_min_mean", 3), _signed(loss["mean"]),
         _ci(loss["ci95"]), "mean of per-run paired differences, t"],
        ["median time to find all OIs", median_cell(new), median_cell(ref),
         _signed(med["difference"], 1), _ci(med["ci95"], 1),
         "difference of medians, paired bootstrap; never found: censored at the duration"],
        ["solver failures / solves", share_cell(fail, new, "solver_failures", "solver_solves"),
         share_cell(fail, ref, "solver_failures", "solver_solves"),
         _signed(fail["difference"], 3, 100.0) + " pp", _ci(fail["ci95"], 3, 100.0),
         "pooled shares, Newcombe"],
    ]
    if fb is None:
        rows.append(["path RTI fallbacks / path solves", "n/a", "n/a", "n/a", "[n/a]",
                     "the runs have no path_rti_fallbacks"])
    else:
        d = fb["denominator"]
        rows.append([f"path RTI fallbacks / {d}",
                     share_cell(fb, new, "path_rti_fallbacks", d),
                     share_cell(fb, ref, "path_rti_fallbacks", d),
                     _signed(fb["difference"], 3, 100.0) + " pp", _ci(fb["ci95"], 3, 100.0),
                     "pooled shares, Newcombe"])
    errors = {name: solvers.get(name, {}).get("errors", 0) for name in (new, ref)}
    seeds = ", ".join(str(s) for s in doc["root_seeds"])
    title = (f"`{doc['scenario']}`, `{doc['key']}` {new} against {ref}, "
             f"{doc['runs_per_sweep']} runs per sweep, root seeds {seeds}: "
             f"{paired['pairs']} pairs (errors: {new} {errors[new]}, {ref} {errors[ref]}). "
             f"Differences are {new} - {ref}, intervals 95 %; the pooled horizon rate and "
             f"the mean loss rate of each side are over its ok runs, the other columns over "
             f"the pairs.")
    gate = [[c["criterion"], _gate_numbers(name, c, (new, ref)), _verdict(c["holds"])]
            for name, c in _criteria(doc)]
    outcome = "The gate passes." if doc["gate"]["passed"] else "The gate does not pass."
    return "\n".join([title, "",
                      *_table(["quantity", new, ref, f"{new} - {ref}", "95 % interval",
                               "how"], rows), "",
                      *_table(["criterion", "numbers", "verdict"], gate), "", outcome, "",
                      provenance_line(doc)]) + "\n"


def _verdicts(name: str, checks: Mapping[str, Any]) -> list[str]:
    rows = [[f"`{k}`", "holds" if v else "fails"] for k, v in checks.items()
            if isinstance(v, bool)]
    return _table([name, "verdict"], rows) if rows else []


def _pm(mean: float, se: float | None, digits: int) -> str:
    """``mean ± se`` (the mean alone when there is no standard error)."""
    return f"{mean:.{digits}f}" + ("" if se is None else f" ± {se:.{digits}f}")


Tables = dict[str, list[str]]
"""A study's tables by name: each a title line, a blank line and the table's lines."""


def _study_covariance_tables(doc: Mapping[str, Any]) -> Tables:
    """Study 3's tables: ``paper`` (results against the paper), ``bounds`` and ``calibration``.

    Parameters
    ----------
    doc : the ``study.json`` of ``jet-mj study covariance``.

    Returns
    -------
    The tables by name; ``calibration`` only when the file holds the noise search
    (a full run).
    """
    params, tol, results = doc["params"], doc["tolerances"], doc["results"]
    paper_rows, bound_rows = [], []
    for p, r in results.items():
        for key, ref in r.get("paper", {}).items():
            value, se, diff = r[key], r[f"{key}_se"], r["minus_paper"][key]
            if key == "mean_m2":
                cells = ["mean", f"{value:.4f} m^2", f"{se:.4f}", f"{ref:.3f} m^2",
                         f"{100 * diff / ref:+.1f} %"]
            else:
                cells = [f"fraction < {key.removeprefix('fraction_below_')} m^2",
                         f"{100 * value:.2f} %", f"{100 * se:.2f} pp", f"{100 * ref:.1f} %",
                         f"{100 * diff:+.2f} pp"]
            paper_rows.append([p, *cells, _fmt(r["pass"][key])])
        b = r["bounds_m2"]
        gap = b["upper_final_minus_mean_in_se"]
        inside = (f"{_fmt(b['mc_mean_within_final_bounds'])} ({abs(gap):.1f} SE "
                  f"{'below' if gap >= 0 else 'above'} the upper)")
        bound_rows.append([p, f"{b['sinopoli_lower_limit']:.4f}",
                           _pm(r["mean_m2"], r["mean_m2_se"], 4),
                           f"{b['sinopoli_upper_limit']:.4f}",
                           f"{b['sinopoli_prior_lower_limit_S']:.3f}, "
                           f"{b['sinopoli_prior_upper_limit_V']:.3f}", inside])
    tables = {
        "paper": [
            f"Seed {params['seed']}, {params['runs']:,} runs per `p`. Pass: a fraction within "
            f"{100 * tol['fraction_abs']:g} pp of the paper's, a mean within "
            f"{100 * tol['mean_rel']:g} %.", "",
            *_table(["`1 - alpha`", "statistic", "this study", "MC std. error", "paper",
                     "difference", "pass"], paper_rows)],
        "bounds": [
            f"Norms of the bounds' position blocks, m^2; the MC mean with one standard error; "
            f"inside: between the finite-horizon bounds at `k = {params['horizons']}`.", "",
            *_table(["`p`", "lower `(1-p) S`", "MC mean", "upper `h(V)`",
                     "Sinopoli's `S`, `V` (prediction)", "MC mean inside?"], bound_rows)],
    }
    search = doc.get("calibration", {}).get("search")
    if search:
        g, best, ref = search["grid"], search["grid_best"], search["refined"]
        used = doc["calibration"]
        tables["calibration"] = [
            f"Grid of {len(g['q_m2_s3'])} x {len(g['meas_std_m'])} points with {g['runs']:,} "
            f"runs each, Nelder-Mead from the best with {g['refine_runs']:,} runs, seed "
            f"{g['seed']}; the study runs with the last row.", "",
            *_table(["", "q (m^2/s^3)", "sigma (m)", "loss"], [
                ["best grid point", f"{best['q_m2_s3']:.4f}", f"{best['meas_std_m']:.3f}",
                 f"{best['loss']:.2f}"],
                ["refined", f"{ref['q_m2_s3']:.6f}", f"{ref['meas_std_m']:.4f}",
                 f"{ref['loss']:.2f}"],
                ["used by the study", f"**{used['accel_noise_q_m2_s3']:g}**",
                 f"**{used['meas_std_m']:g}**", ""]])]
    return tables


AUTHORITY_STEP_LABELS = {"mean_distance_to_oi_path_m": "distance to OI path (m)",
                         "prior_mass_swept": "prior mass swept"}
"""Row labels of the growth test table, by ``study.json`` key."""


def _authority_seed_rows(run: Mapping[str, Any], params: Mapping[str, Any]
                         ) -> list[tuple[str, str]]:
    """(label, cell) for one run of the control-authority study's first seed."""
    m = run["episode_metrics"]
    first = run["first_contact_s"]
    return [
        ("robot top speed (m/s)", f"{run['robot_max_speed_m_s']:.3f}"),
        ("mean distance to OI path (m)", f"{run['mean_distance_to_oi_path_m']:.3f}"),
        ("mean same-time distance to OI (m)", f"{run['mean_distance_to_oi_m']:.3f}"),
        ("prior mass swept", f"{run['prior_mass_swept']:.3f}"),
        (f"prior mass within {params['swept_radius_m']:g} m of the path",
         f"{run['prior_mass_within_radius']:.3f}"),
        ("peak's mass swept", f"{run['peak_mass_swept']:.2f}"),
        ("closest approach to the peak (m)",
         f"{run['min_distance_to_peak_m']:.2f} at {run['min_distance_to_peak_at_s']:.1f} s"),
        (f"crossings of the OI's path ({run['horizons']:.0f} horizons)",
         str(run["oi_path_crossings"])),
        ("planned-realised gap (m)", f"{run['planned_realised_gap_m']:.3f}"),
        (f"same, plans every {params['plan_every_s']:g} s (m)",
         f"{run['planned_realised_gap_every_plan_period_m']:.3f}"),
        ("reference gap (controller, m)", f"{run['reference_gap_m']:.3f}"),
        ("mean planned path length (m)", f"{run['planned_path_length_mean_m']:.2f}"),
        ("realised top speed (m/s)", f"{run['realised_speed_max_m_s']:.2f}"),
        ("OI's deviation from its ideal path (max, m)",
         f"{run['oi_path_deviation_from_ideal_max_m']:.2f}"),
        ("first robot-OI overlap (s); time overlapping",
         ("never" if first is None else f"{first:.1f}")
         + f"; {100 * run['share_of_time_in_contact']:.0f} %"),
        ("steps in hybrid pursuit", f"{100 * run['share_of_steps_pursuit']:.0f} %"),
        ("horizon detection rate; track losses",
         f"{_fmt(m['horizon_detect_rate'], 2)}; {m['track_losses']}"),
    ]


def _study_control_authority_tables(doc: Mapping[str, Any]) -> Tables:
    """Study 1's tables: ``seeds`` (per authority over the seeds), ``steps`` (the growth
    test), ``seed-0`` (the first seed's runs, the figure's) and ``riding`` (against pure
    tracking).

    Parameters
    ----------
    doc : the ``study.json`` of ``jet-mj study control-authority``.
    """
    params, levels = doc["params"], sorted(doc["by_authority"], key=float)
    seeds = doc["seeds"]
    head = ["excess authority (m/s)", *levels]
    by = [doc["by_authority"][a] for a in levels]
    per_seed = [
        ["mean distance to OI path (m)", *(_pm(e["mean_distance_to_oi_path_m"]["mean"],
                                               e["mean_distance_to_oi_path_m"]["standard_error"],
                                               3) for e in by)],
        ["prior mass swept", *(_pm(e["prior_mass_swept"]["mean"],
                                   e["prior_mass_swept"]["standard_error"], 3) for e in by)],
        ["closest approach to the peak (m)", *(_pm(e["min_distance_to_peak_m"]["mean"],
                                                   e["min_distance_to_peak_m"]["standard_error"],
                                                   2) for e in by)],
        [f"runs that visit the peak (<= {params['peak_visit_radius_m']:g} m)",
         *(f"{round(e['visits_peak_share'] * e['runs'])} of {e['runs']}" for e in by)],
    ]
    step_rows, t_crit = [], None
    for key, steps in doc["authority_steps"].items():
        for st in steps:
            t_crit = st["t_critical_95"]
            step_rows.append([AUTHORITY_STEP_LABELS.get(key, f"`{key}`"),
                              f"{st['from_m_s']:g} -> {st['to_m_s']:g}",
                              f"{st['mean_difference']:.3f}", _fmt(st["standard_error"]),
                              "n/a" if st["t"] is None else f"{st['t']:.3g}",
                              f"{st['seeds_up']} of {len(seeds)}", _fmt(st["grows"])])
    crit = "" if t_crit is None else f" (critical {t_crit:.2f})"
    runs = {f"{r['excess_authority_m_s']:g}": r for r in doc["runs"]}
    cols = [_authority_seed_rows(runs[f"{float(a):g}"], params) for a in levels]
    seed_rows = [[label, *(c[i][1] for c in cols)] for i, (label, _) in enumerate(cols[0])]
    riding = doc["riding_reference"]
    beyond = [doc["beyond_riding"][a] for a in levels]

    def vs(key: str, digits: int, closer: bool) -> list[str]:
        cells = []
        for e in beyond:
            x = e[key]
            rise = (f"{x['advantage_mean']:.{digits}f}" if closer
                    else f"{x['advantage_mean']:+.{digits}f}")
            se = "" if x["standard_error"] is None else f" ± {x['standard_error']:.{digits}f}"
            cells.append(f"{x['robot_mean']:.{digits}f} ({rise}{se}"
                         + (" closer" if closer else "")
                         + f", {x['seeds_better']} of {len(seeds)} seeds)")
        return cells

    riding_rows = [
        ["prior mass swept", *vs("prior_mass_swept", 3, False),
         f"{riding['prior_mass_swept']:.3f}"],
        ["peak's mass swept", *vs("peak_mass_swept", 3, False),
         f"{riding['peak_mass_swept']:.3f}"],
        ["closest approach to the peak (m)", *vs("min_distance_to_peak_m", 2, True),
         f"{riding['min_distance_to_peak_m']:.2f}"],
        ["beats riding on all three", *(_fmt(all(x["beats_riding"] for x in e.values()))
                                         for e in beyond), ""],
    ]
    span = f"seeds {seeds[0]} to {seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"
    return {
        "seeds": [f"Over {span}, {doc['duration_s']:g} s per run (mean ± one standard "
                  "error):", "", *_table(head, per_seed)],
        "steps": [f"Each step up, paired over {span} (one-sided t-test at 5 %):", "",
                  *_table(["quantity", "step (m/s)", "mean rise", "standard error",
                           f"t{crit}", "seeds up", "grows"], step_rows)],
        "seed-0": [f"Seed {seeds[0]} (the figure):", "",
                   *_table(head, seed_rows)],
        "riding": [f"The robot (mean over {span}; its advantage over riding, ± one standard "
                   "error, and the seeds on which it is better) against a sensor riding on "
                   "the OI; beats: one-sided t-tests at 5 % over the seeds.", "",
                   *_table([*head, "riding on the OI"], riding_rows)],
    }


def _study_multi_tables(doc: Mapping[str, Any]) -> Tables:
    """Study 2's table: ``summary`` (discovery, role switches, tracks, separation).

    Parameters
    ----------
    doc : the ``study.json`` of ``jet-mj study multi``.
    """
    sep, m = doc["separation"], doc["episode_metrics"]
    found = " / ".join("never" if t is None else f"{t:.1f}" for t in doc["discovery_time_s"])
    ois = " / ".join(str(j) for j in range(len(doc["discovery_time_s"])))
    n = len(sep["violations"])
    held = ("no violation" if sep["held"] else
            f"{n} violation{'' if n == 1 else 's'} below {sep['separation_m']:g} m")
    smallest = "n/a" if sep["min_separation_m"] is None else f"{sep['min_separation_m']:.3f} m"
    rows = [
        [f"discovery times, OIs {ois} (s)", found],
        ["role switches", str(doc["n_role_switches"])],
        [f"tracks confirmed for {doc['n_targets']} OIs; losses",
         f"{m['tracks_confirmed']}; {m['track_losses']}"],
        ["NBV solves; with >= 2 exploring robots",
         f"{sep['nbv_solves']}; {sep['solves_with_two_or_more_exploring']}"],
        ["smallest exploring-goal separation", f"{smallest}, {held}"],
        ["horizon detection rate",
         f"{_fmt(m['horizon_detect_rate'], 2)} ({m['horizon_checks']} checks)"],
    ]
    seed = f"seed {doc['seed']}, " if "seed" in doc else ""
    return {"summary": [f"`{doc['params']['scenario']}`, {doc['n_robots']} robots:", "",
                        *_table(["", f"{seed}{doc['duration_s']:g} s"], rows)]}


STUDY_TABLES = {"covariance": _study_covariance_tables,
                "control-authority": _study_control_authority_tables,
                "multi": _study_multi_tables}
"""Per study name, the function that gives its tables by name."""


def render_study(doc: Mapping[str, Any], *, table: str | None = None) -> str:
    """The tables and verdicts of a ``study.json``.

    Parameters
    ----------
    doc : the ``study.json`` contents.
    table : one of the study's tables by name (see :data:`STUDY_TABLES`); ``None``
        gives all of them, then the verdicts.

    Returns
    -------
    Markdown ending with the provenance line.

    Raises
    ------
    ReportError
        When ``table`` is not one of the study's tables.
    """
    maker = STUDY_TABLES.get(doc["study"])
    tables = maker(doc) if maker is not None else {}
    if table is not None:
        if table not in tables:
            raise ReportError(f"study {doc['study']}: no table {table!r} (has: "
                              f"{', '.join(tables) or 'none'})")
        return "\n".join([*tables[table], "", provenance_line(doc)]) + "\n"
    lines = [f"Study `{doc['study']}`" + (" (quick)" if doc.get("quick") else "") + ".", ""]
    for body in tables.values():
        lines += [*body, ""]
    for key in ("claims", "checks"):
        if isinstance(doc.get(key), Mapping) and doc[key]:
            lines += _verdicts(key[:-1], doc[key]) + [""]
    if "passed" in doc:
        lines += ["All hold." if doc["passed"] else "Not all hold.", ""]
    return "\n".join([*lines, provenance_line(doc)]) + "\n"


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return f"{v:.{digits}f}"
    return str(v)


def render_bench(doc: Mapping[str, Any]) -> str:
    """The goals of a ``bench.json``, then every figure as ``jet-mj bench`` prints it.

    Returns
    -------
    Markdown: a title line, the goals table (each measured value against its
    goal), the plain-text table of :func:`jet_mj.bench.format_table` in a code
    block, and the provenance line.
    """
    from jet_mj.bench import format_table
    from jet_mj.bench_goals import format_value

    rows = []
    for g in doc["goals"].values():
        passed = g.get("pass")
        rows.append([g["description"], format_value(g.get("value")),
                     f"{g['op']} {g['threshold']:g}",
                     "n/a" if passed is None else ("met" if passed else "not met")])
    met = sum(1 for g in doc["goals"].values() if g.get("pass"))
    env = f"{doc.get('cpu', 'unknown CPU')}, {doc.get('cpu_count', '?')} cores"
    title = (f"Goals, {env}" + (" (quick)" if doc.get("quick") else "")
             + f": {met} of {len(rows)} met.")
    return "\n".join([title, "", *_table(["goal", "measured", "goal value", "verdict"], rows),
                      "", "```", format_table(dict(doc)).rstrip("\n"), "```", "",
                      provenance_line(doc)]) + "\n"


def render(paths: Sequence[str | Path], *, headline: bool = False,
           table: str | None = None) -> str:
    """The Markdown that ``jet-mj report PATH ...`` prints.

    Parameters
    ----------
    paths : result files, each a ``summary.json``, ``calibration.json``,
        ``solvers.json``, ``study.json`` or ``bench.json`` (recognised by their contents).
    headline : for a ``summary.json``, the short headline table.
    table : for a ``study.json``, one of its tables by name (``--table NAME``;
        :func:`render_study`); for a ``summary.json``, ``tracking``
        (:func:`render_tracking`); for a ``solvers.json``, ``solvers``
        (:func:`render_solvers`, also its table without ``--table``).

    Returns
    -------
    One section per file, separated by a blank line.

    Raises
    ------
    ReportError
        For a file that is missing, not JSON, or none of the five kinds, and for
        ``table`` with a file that is not a ``study.json``, a ``summary.json`` or a
        ``solvers.json``, or has no such table.
    """
    parts = []
    for path in paths:
        doc = _load(Path(path))
        try:
            kind = kind_of(doc)
        except ReportError as exc:
            raise ReportError(f"{path}: {exc}") from None
        if table is not None and kind not in ("study", "montecarlo", "compare-solvers"):
            raise ReportError(f"{path}: --table applies to a study.json, a summary.json or "
                              f"a solvers.json only")
        if kind == "compare-solvers" and table not in (None, "solvers"):
            raise ReportError(f"{path}: solvers.json has no table {table!r} (has: solvers)")
        if kind == "montecarlo" and table not in (None, "tracking"):
            raise ReportError(f"{path}: summary.json has no table {table!r} (has: tracking)")
        if kind == "montecarlo" and table == "tracking":
            parts.append(render_tracking(doc))
        elif kind == "montecarlo":
            parts.append(render_montecarlo(doc, headline=headline))
        elif kind == "calibrate":
            parts.append(render_calibration(doc))
        elif kind == "compare-solvers":
            parts.append(render_solvers(doc))
        elif kind == "study":
            try:
                parts.append(render_study(doc, table=table))
            except ReportError as exc:
                raise ReportError(f"{path}: {exc}") from None
        else:
            parts.append(render_bench(doc))
    return "\n".join(parts)


def _block_output(args: str, root: Path) -> str:
    words = shlex.split(args)
    headline = "--headline" in words
    tables = [w.removeprefix("--table=") for w in words if w.startswith("--table=")]
    files = [root / w for w in words if not w.startswith("--")]
    return render(files, headline=headline, table=tables[-1] if tables else None)


def regenerate_text(text: str, root: Path) -> str:
    """``text`` with every report block's body replaced by its files' report.

    Parameters
    ----------
    text : a Markdown document.
    root : the folder the markers' paths are relative to (the repository root).
    """
    def repl(m: re.Match[str]) -> str:
        return m.group(1) + _block_output(m.group("args"), root) + m.group(4)

    return BLOCK_RE.sub(repl, text)


def stale_blocks(path: Path, root: Path) -> list[str]:
    """The opening arguments of the blocks in ``path`` that differ from their report."""
    text = Path(path).read_text(encoding="utf-8")
    return [m.group("args") for m in BLOCK_RE.finditer(text)
            if m.group("body") != _block_output(m.group("args"), root)]


def regenerate(path: Path, root: Path) -> bool:
    """Rewrite the report blocks of the document ``path``; True if it changed."""
    from jet_mj.atomic_io import write_text_atomic

    old = Path(path).read_text(encoding="utf-8")
    new = regenerate_text(old, root)
    if new != old:
        write_text_atomic(Path(path), new)
    return new != old


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m jet_mj.report regen DOC.md ...``: rewrite the documents' report blocks."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m jet_mj.report",
                                 description="Rewrite the report blocks of Markdown documents.")
    ap.add_argument("command", choices=["regen"])
    ap.add_argument("docs", nargs="+", help="Markdown documents")
    ap.add_argument("--root", default=".", help="the folder the markers' paths are relative to")
    args = ap.parse_args(argv)
    for doc in args.docs:
        changed = regenerate(Path(doc), Path(args.root))
        print(f"{doc}: {'regenerated' if changed else 'unchanged'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
