"""The documentation says what is true now, names only files that exist, and its
tables are what ``jet-mj report`` prints from the committed result files.

- Narration: the project's prose and code (``README.md``, ``docs/``, ``jet_mj/``,
  ``controllers/``, ``tests/``, ``models/``) do not count development periods
  (the word for one, "the fourteenth ...") or cite commits; history lives in git and
  ``CHANGELOG.md``. Legitimate uses are listed in :data:`ALLOWED`, and the
  provenance lines inside report blocks (which name the commit a result came
  from, by design) are left out.
- Links: every relative Markdown link, and every repository path named in
  backquotes, in ``README.md`` and ``docs/`` resolves to a file or folder.
- Tables: every report block in ``README.md`` and ``docs/`` equals the output of
  ``jet-mj report`` on the files its marker names (``scripts/regen-docs``
  rewrites them).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from jet_mj.report import BLOCK_RE, render, stale_blocks

ROOT = Path(__file__).resolve().parents[1]

TREES = ("README.md", "docs", "jet_mj", "controllers", "tests", "models")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".xml", ".txt", ".cfg", ".ini", ".sh", ".yaml", ".yml"}
"""Prose and code. Data files (``.json``: goldens, result files) record the commit they
were made at as data and are not scanned."""

SESSION_RE = re.compile(r"\bsessions?\b", re.IGNORECASE)
ORDINALS = ("fourth fifth sixth seventh eighth ninth tenth eleventh twelfth thirteenth "
            "fourteenth fifteenth sixteenth seventeenth eighteenth nineteenth twentieth "
            "twenty-first twenty-second twenty-third").split()
# An ordinal that is not a fraction ("a fifth of the checks", "one tenth").
ORDINAL_RE = re.compile(r"(?<!\ba )(?<!\bone )\b(" + "|".join(ORDINALS) + r")\b(?!\s+of\b)",
                        re.IGNORECASE)
GONE_RE = re.compile(r"\b(DESIGN|BENCHMARKS)\.md\b")
"""Files that are not in the repository (``docs/design.md``, ``docs/benchmarks.md``)."""
HEX_RE = re.compile(r"(?<![0-9A-Za-z_])[0-9a-f]{7,40}(?![0-9A-Za-z_])")

ALLOWED: dict[str, tuple[str, ...]] = {
    # This file names the patterns it looks for.
    "tests/test_docs.py": ("*",),
    # pytest's own term: a fixture that lives for the whole test run.
    "tests/conftest.py": ('scope="session"',),
    "jet_mj/planning/path.py": ("fourth time derivative",),
}
"""Per file, substrings of the lines whose matches are legitimate (``*``: the whole file)."""

def _text_files() -> list[Path]:
    files: list[Path] = []
    for tree in TREES:
        p = ROOT / tree
        if p.is_file():
            files.append(p)
        elif p.is_dir():
            files += sorted(f for f in p.rglob("*") if f.is_file() and
                            f.suffix in TEXT_SUFFIXES and "__pycache__" not in f.parts)
    return files


def _without_report_blocks(text: str) -> str:
    """``text`` with report blocks blanked (kept as empty lines, so line numbers hold)."""
    return BLOCK_RE.sub(lambda m: "\n" * m.group(0).count("\n"), text)


def _allowed(rel: str, line: str) -> bool:
    marks = ALLOWED.get(rel, ())
    return "*" in marks or any(m in line for m in marks)


def _commits(candidates: set[str]) -> set[str]:
    """The hex strings among ``candidates`` that name a commit of this repository."""
    if not candidates or shutil.which("git") is None or not (ROOT / ".git").exists():
        return set()
    order = sorted(candidates)
    out = subprocess.run(["git", "cat-file", "--batch-check"], cwd=ROOT, capture_output=True,
                         text=True, input="".join(f"{h}^{{commit}}\n" for h in order),
                         check=False).stdout.splitlines()
    return {h for h, line in zip(order, out, strict=True) if " commit " in line}


def _narration() -> list[str]:
    found: list[str] = []
    hexes: dict[str, list[str]] = {}
    for path in _text_files():
        rel = path.relative_to(ROOT).as_posix()
        text = path.read_text(encoding="utf-8", errors="replace")
        if path.suffix == ".md":
            text = _without_report_blocks(text)
        for number, line in enumerate(text.splitlines(), 1):
            if _allowed(rel, line):
                continue
            for rx, what in ((SESSION_RE, "development period"), (ORDINAL_RE, "ordinal"),
                             (GONE_RE, "a file not in the repository")):
                m = rx.search(line)
                if m:
                    found.append(f"{rel}:{number}: {what} {m.group(0)!r}: {line.strip()}")
            for m in HEX_RE.finditer(line):
                hexes.setdefault(m.group(0), []).append(f"{rel}:{number}: {line.strip()}")
    for h in sorted(_commits(set(hexes))):
        found += [f"{where} (commit {h})" for where in hexes[h]]
    return found


def test_no_narration_of_development_history() -> None:
    found = _narration()
    assert not found, "history belongs in git and CHANGELOG.md:\n" + "\n".join(found)


def test_the_commit_check_sees_commits() -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    head = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], cwd=ROOT,
                          capture_output=True, text=True, check=True).stdout.strip()
    assert _commits({head, "0123abc"}) == {head}


MD_LINK_RE = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
CODE_RE = re.compile(r"`([^`\n]+)`")
TOP_LEVEL = {"jet_mj", "tests", "docs", "scripts", "models", "controllers", ".ci", "examples"}
ROOT_FILES = {"README.md", "LICENSE", "CHANGELOG.md", "pyproject.toml", "requirements.lock"}
PATH_RE = re.compile(r"^[A-Za-z0-9_.][A-Za-z0-9_./-]*$")
ENV_ID_RE = re.compile(r"^[A-Za-z0-9_]+/[A-Za-z0-9_]+-v[0-9]+$")
"""A Gymnasium id (``namespace/Name-vN``), which reads like a path but is not one."""


def _docs() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def _named_paths(path: Path) -> list[tuple[int, str, Path]]:
    """(line, as written, resolved) for every relative link and repository path."""
    out = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        for m in MD_LINK_RE.finditer(line):
            target = (m.group(1) or m.group(2)).split("#", 1)[0]
            if not target or re.match(r"^[a-z][a-z0-9+.-]*:", target):
                continue  # an anchor in the same page, or a URL
            out.append((number, target, (path.parent / target).resolve()))
        for m in CODE_RE.finditer(line):
            word = m.group(1).strip().rstrip(":,")
            word = word.split("::", 1)[0]
            if not PATH_RE.match(word) or ".." in word or ENV_ID_RE.match(word):
                continue
            first = word.split("/", 1)[0]
            if word in ROOT_FILES or (first in TOP_LEVEL and "/" in word):
                out.append((number, word, (ROOT / word).resolve()))
    return out


def test_every_named_file_exists() -> None:
    missing = []
    for doc in _docs():
        for number, written, target in _named_paths(doc):
            if not target.exists():
                missing.append(f"{doc.relative_to(ROOT)}:{number}: {written}")
    assert not missing, "missing files:\n" + "\n".join(missing)


def test_the_path_check_catches_a_missing_file(tmp_path: Path) -> None:
    doc = tmp_path / "x.md"
    doc.write_text("See [a](nowhere.md), `jet_mj/nowhere.py` and `jet_mj/cli.py`.\n")
    named = {w: t.exists() for _, w, t in _named_paths(doc)}
    assert named == {"nowhere.md": False, "jet_mj/nowhere.py": False, "jet_mj/cli.py": True}


def test_report_blocks_match_their_result_files() -> None:
    shown: set[Path] = set()
    for doc in _docs():
        text = doc.read_text(encoding="utf-8")
        for m in BLOCK_RE.finditer(text):
            shown |= {(ROOT / w).resolve() for w in m.group("args").split()
                      if not w.startswith("--")}
        stale = stale_blocks(doc, ROOT)
        assert not stale, (f"{doc.relative_to(ROOT)}: report blocks out of date for "
                           f"{stale}; run scripts/regen-docs")
    committed = {f.resolve() for f in (ROOT / "docs" / "results").rglob("*.json")}
    assert committed <= shown, f"result files no table shows: {sorted(committed - shown)}"


def test_result_files_carry_their_provenance() -> None:
    import json

    for f in sorted((ROOT / "docs" / "results").rglob("*.json")):
        origin = json.loads(f.read_text())["provenance"]
        assert origin["command"].startswith("jet-mj "), f
        assert origin["commit"] and not origin["commit"].endswith("+uncommitted"), f
        assert origin["date"], f
        render([f])  # every committed file renders
