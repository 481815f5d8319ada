"""No code replaces a project class's method from outside the class's own module.

Planners, beliefs and recorders are passed to the episode (jet_mj.Episode); nothing
in ``jet_mj/`` or ``tests/`` assigns to a method of a project class elsewhere
(``Cls.method = ...``, ``obj.method = ...``, ``setattr(Cls, "method", ...)``,
``monkeypatch.setattr(Cls, "method", ...)``).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("jet_mj", "controllers")


def _is_attribute(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """A property (an attribute to read, not a method to replace)."""
    names = {d.id if isinstance(d, ast.Name) else getattr(d, "attr", "")
             for d in fn.decorator_list}
    return bool(names & {"property", "cached_property", "setter"})


def _methods() -> dict[str, set[Path]]:
    """Method name -> the modules whose classes define it (properties left out)."""
    out: dict[str, set[Path]] = {}
    for package in PROJECT:
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ClassDef):
                    for item in node.body:
                        if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef) \
                                and not _is_attribute(item):
                            out.setdefault(item.name, set()).add(path)
    return out


def _method_assignments(path: Path, methods: dict[str, set[Path]]) -> list[str]:
    found = []
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        targets: list[ast.expr] = []
        if isinstance(node, ast.Assign):
            targets = [t for target in node.targets for t in (
                target.elts if isinstance(target, ast.Tuple) else [target])]
        elif isinstance(node, ast.AugAssign | ast.AnnAssign):
            targets = [node.target]
        for t in targets:
            # self.x = ... inside a class sets its own attribute, not a patch.
            if isinstance(t, ast.Attribute) and t.attr in methods and not (
                    isinstance(t.value, ast.Name) and t.value.id in ("self", "cls")):
                if path not in methods[t.attr]:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: .{t.attr} =")
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name == "setattr" and len(node.args) >= 2 and isinstance(
                    node.args[1], ast.Constant) and node.args[1].value in methods:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: setattr(.., "
                             f"{node.args[1].value!r})")
    return found


def test_no_project_method_is_replaced_from_outside() -> None:
    methods = _methods()
    found = [hit for package in ("jet_mj", "tests")
             for path in sorted((ROOT / package).rglob("*.py"))
             for hit in _method_assignments(path, methods)]
    assert not found, "\n".join(found)
