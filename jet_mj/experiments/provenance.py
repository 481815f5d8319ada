"""Where a result file came from: the command, the commit and the date.

Every result file that ``jet-mj report`` renders (``summary.json``,
``calibration.json``, ``study.json``, ``bench.json``) carries a
``provenance`` section made here, so a table printed from it can say what
produced it. The section is metadata: no metric depends on it, and
comparisons of summaries leave it out
(:func:`jet_mj.experiments.montecarlo.summary_without_timings`).
"""

from __future__ import annotations

import datetime as _dt
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

PROVENANCE_KEY = "provenance"


def code_version() -> str:
    """The git commit of this checkout, ``+uncommitted`` when tracked files differ.

    Returns
    -------
    The short commit, with ``+uncommitted`` appended for a modified checkout, or
    ``unknown`` outside a git checkout.
    """
    here = Path(__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True, cwd=here).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True,
                               cwd=here).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+uncommitted" if dirty else "")


def command_line(argv: Sequence[str] | None = None, prog: str = "jet-mj") -> str:
    """The command as a person would type it: ``prog`` and the arguments, shell-quoted.

    Parameters
    ----------
    argv : the arguments after the program name (default: ``sys.argv[1:]``).
    prog : the program name to show.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    return shlex.join([prog, *args])


def provenance(command: str | None) -> dict[str, Any]:
    """The ``provenance`` section of a result file.

    Parameters
    ----------
    command : the command that produced the file (``None`` when called as a
        library function rather than from the command line).

    Returns
    -------
    ``{"command": ..., "commit": ..., "date": ...}``, the date in UTC, ISO 8601,
    to the second.
    """
    return {"command": command, "commit": code_version(),
            "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
