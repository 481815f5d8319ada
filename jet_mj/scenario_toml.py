"""The text rules of scenario TOML: how deeply tables may nest, and how values are written.

A scenario table or ``--set`` value nesting deeper than :data:`MAX_NESTING` is
refused (:func:`check_nesting`; the depth is measured iteratively, so any depth is
safe to measure). :func:`toml_value` writes a value as TOML, and
:func:`toml_string` escapes quote, backslash and every control character, so that
any text loads back as it was; :func:`table_lines` writes a dataclass's plain
fields as ``name = value`` lines.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from jet_mj.scenario_limits import ScenarioError

#: A scenario table or ``--set`` value nesting deeper than this is refused (the
#: schema's deepest field, ``prior.components[k].cov_m2[i][j]``, is 5 levels down).
MAX_NESTING = 16


def nesting_depth(obj: Any) -> int:
    """How deeply ``obj`` nests tables and arrays (iterative: any depth is safe)."""
    deepest, stack = 0, [(obj, 1)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, Mapping | list | tuple):
            deepest = max(deepest, level)
            if level <= MAX_NESTING:
                stack.extend((v, level + 1) for v in
                             (item.values() if isinstance(item, Mapping) else item))
    return deepest


def check_nesting(where: str, obj: Any) -> None:
    """Raise :class:`ScenarioError` naming ``where`` when ``obj`` nests too deeply."""
    if nesting_depth(obj) > MAX_NESTING:
        raise ScenarioError(f"{where}: tables and arrays nested deeper than {MAX_NESTING} "
                            "levels")


# TOML basic strings: the short escapes, and \uXXXX for every other control character.
_TOML_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n",
                 "\f": "\\f", "\r": "\\r"}


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quote, backslash and every control character
    (U+0000 to U+001F, U+007F) escaped, so that any text loads back as it was."""
    out = []
    for c in text:
        if c in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[c])
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04X}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def toml_value(value: Any) -> str:
    """``value`` (a bool, int, float, string or list of them) as a TOML value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest round-trip representation
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def table_lines(obj: Any) -> list[str]:
    """``name = value`` lines for the fields of dataclass ``obj`` that are not tables."""
    lines = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) or (
                isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0])):
            continue
        lines.append(f"{f.name} = {toml_value(value)}")
    return lines
