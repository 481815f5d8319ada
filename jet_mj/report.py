"""``jet-mj report``: Markdown tables from result files, and the documents that hold them.

:func:`render` turns the result files of ``jet-mj montecarlo`` (``summary.json``),
``jet-mj calibrate`` (``calibration.json``), ``jet-mj study`` (``study.json``) and
``jet-mj bench`` (``bench.json``) into Markdown tables, each followed by the
command, commit and date that produced it (the file's ``provenance`` section,
:mod:`jet_mj.experiments.provenance`). Nothing is recomputed: the numbers are
the file's, formatted.

A document holds report output between marker comments::

    <!-- jet-mj report docs/results/compare/summary.json -->
    ...the output of `jet-mj report docs/results/compare/summary.json`...
    <!-- end jet-mj report -->

The opening marker carries the command's arguments (paths relative to the
repository root). :func:`regenerate` rewrites every such block from its files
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

from jet_mj.experiments.comparison import COLUMNS, comparison_rows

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
    """Which command wrote ``doc``: ``montecarlo``, ``calibrate``, ``study`` or ``bench``.

    Raises
    ------
    ReportError
        When the document matches none of them.
    """
    if "planners" in doc and "runs_per_planner" in doc:
        return "montecarlo"
    if "levels" in doc and "runs_per_level" in doc:
        return "calibrate"
    if "study" in doc:
        return "study"
    if "goals" in doc and "path_ocp" in doc:
        return "bench"
    raise ReportError("not a summary.json, calibration.json, study.json or bench.json")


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
    head: Sequence[str] = COLUMNS
    if headline:
        head = [COLUMNS[i] for i in HEADLINE_COLUMNS]
        rows = [[r[i] for i in HEADLINE_COLUMNS] for r in rows]
    title = (f"`{doc['scenario']}`, root seed {doc['root_seed']}, "
             f"{doc['runs_per_planner']} runs per planner. Intervals are 95 % (Wilson for "
             "proportions, bootstrap for the mean loss rate and the median).")
    return "\n".join([title, "", *_table(head, rows), "", provenance_line(doc)]) + "\n"


def render_calibration(doc: Mapping[str, Any]) -> str:
    """The calibration table of a ``calibration.json`` (nominal against empirical level)."""
    from jet_mj.experiments.calibration import format_table

    overrides = " ".join(f"`--set {o}`" for o in doc.get("overrides", []))
    title = (f"`{doc['scenario']}`, planner `{doc['planner']}`, {doc['runs_per_level']} runs "
             f"per level, root seed {doc['root_seed']}"
             + (f", {overrides}" if overrides else "") + ".")
    return "\n".join([title, "", format_table(dict(doc)), "", provenance_line(doc)]) + "\n"


def _verdicts(name: str, checks: Mapping[str, Any]) -> list[str]:
    rows = [[f"`{k}`", "holds" if v else "fails"] for k, v in checks.items()
            if isinstance(v, bool)]
    return _table([name, "verdict"], rows) if rows else []


def render_study(doc: Mapping[str, Any]) -> str:
    """The verdicts of a ``study.json`` (and the covariance study's figures)."""
    lines = [f"Study `{doc['study']}`" + (" (quick)" if doc.get("quick") else "") + ".", ""]
    results = doc.get("results")
    if doc["study"] == "covariance" and isinstance(results, Mapping):
        rows = []
        for p, r in results.items():
            rows.append([p] + [_fmt(r.get(k)) for k in
                               ("fraction_below_0.1", "fraction_below_0.27", "mean_m2")])
        lines += _table(["p", "fraction < 0.1 m^2", "fraction < 0.27 m^2", "mean (m^2)"],
                        rows) + [""]
    for key in ("claims", "checks"):
        if isinstance(doc.get(key), Mapping) and doc[key]:
            lines += _verdicts(key[:-1], doc[key]) + [""]
    if "passed" in doc:
        lines += [f"All {'hold' if doc['passed'] else 'do not hold'}.", ""]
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
    """The speed goals of a ``bench.json``, then every figure as ``jet-mj bench`` prints it.

    Returns
    -------
    Markdown: a title line, the goals table (each measured value against its
    goal), the plain-text table of :func:`jet_mj.bench.format_table` in a code
    block, and the provenance line.
    """
    from jet_mj.bench import format_table

    rows = []
    for g in doc["goals"].values():
        passed = g.get("pass")
        rows.append([g["description"], _fmt(g.get("value"), 2), f"{g['op']} {g['threshold']:g}",
                     "n/a" if passed is None else ("met" if passed else "not met")])
    met = sum(1 for g in doc["goals"].values() if g.get("pass"))
    env = f"{doc.get('cpu', 'unknown CPU')}, {doc.get('cpu_count', '?')} cores"
    title = (f"Speed goals, {env}" + (" (quick)" if doc.get("quick") else "")
             + f": {met} of {len(rows)} met.")
    return "\n".join([title, "", *_table(["goal", "measured", "goal value", "verdict"], rows),
                      "", "```", format_table(dict(doc)).rstrip("\n"), "```", "",
                      provenance_line(doc)]) + "\n"


def render(paths: Sequence[str | Path], *, headline: bool = False) -> str:
    """The Markdown that ``jet-mj report PATH ...`` prints.

    Parameters
    ----------
    paths : result files, each a ``summary.json``, ``calibration.json``,
        ``study.json`` or ``bench.json`` (recognised by their contents).
    headline : for a ``summary.json``, the short headline table.

    Returns
    -------
    One section per file, separated by a blank line.

    Raises
    ------
    ReportError
        For a file that is missing, not JSON, or none of the four kinds.
    """
    parts = []
    for path in paths:
        doc = _load(Path(path))
        try:
            kind = kind_of(doc)
        except ReportError as exc:
            raise ReportError(f"{path}: {exc}") from None
        if kind == "montecarlo":
            parts.append(render_montecarlo(doc, headline=headline))
        elif kind == "calibrate":
            parts.append(render_calibration(doc))
        elif kind == "study":
            parts.append(render_study(doc))
        else:
            parts.append(render_bench(doc))
    return "\n".join(parts)


def _block_output(args: str, root: Path) -> str:
    words = shlex.split(args)
    headline = "--headline" in words
    files = [root / w for w in words if w != "--headline"]
    return render(files, headline=headline)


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
