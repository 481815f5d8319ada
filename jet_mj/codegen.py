"""Compiled CasADi functions: C code generation, a disk cache, and a safe fallback.

The path OCP's functions (``f``, ``g`` and the derivatives ``grad_f``,
``jac_g``, ``hess_lag``) are evaluated by CasADi's virtual machines at every
IPOPT iteration. Generated as C and compiled, the derivatives alone cut a
warm path solve of a recorded n = 5 episode from 4.10 to 3.13 ms (median),
and a 60 s ``paper-multi`` episode runs about 1.1 to 1.2 times faster
(docs/benchmarks.md); ``f`` and ``g`` add about 3 %.

**The results do not change.** The generated code performs the same IEEE
double operations in the same order as the virtual machines: it is built
without ``-ffast-math`` and without ``-march``, so the compiler may neither
reassociate sums nor fuse multiply-adds (the x86-64 baseline has no FMA
instruction). Measured: 849 of 849 replayed warm path solves of an n = 5
episode returned bit-identical solutions, and the default scenarios' metrics
digests repeat with compilation on and off (``tests/test_codegen.py``).

Cache: one shared library per distinct source text, named by the SHA-256
of the source, the flags and the CasADi version, in ``$JET_MJ_CACHE_DIR``
(default ``~/.cache/jet-mj/codegen``). A library is compiled to a temporary
name and renamed into place, so Monte Carlo workers that compile the same
functions at once cannot read a half-written file. ``JET_MJ_CODEGEN=0``
turns compilation off; without a C compiler (``$CC``, else ``cc`` or
``gcc``), or when it fails, the interpreted functions are used and
:func:`compile_functions` says why in its second return value.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

__all__ = ["CFLAGS", "cache_dir", "compile_functions", "enabled", "settings"]

#: Optimisation only: no -ffast-math, no FMA contraction, no -march (module notes).
CFLAGS = ("-O2", "-fPIC", "-shared", "-fno-fast-math", "-ffp-contract=off")


def enabled() -> bool:
    """``False`` when ``JET_MJ_CODEGEN`` is ``0``, ``false``, ``no`` or ``off``."""
    return os.environ.get("JET_MJ_CODEGEN", "1").strip().lower() not in ("0", "false", "no",
                                                                          "off")


def cache_dir() -> Path:
    """Where compiled libraries are kept (``$JET_MJ_CACHE_DIR`` or ``~/.cache/jet-mj/codegen``)."""
    root = os.environ.get("JET_MJ_CACHE_DIR")
    return Path(root) if root else Path.home() / ".cache" / "jet-mj" / "codegen"


def settings() -> tuple[bool, str, str | None, str | None]:
    """Everything in the environment that decides what :func:`compile_functions` returns."""
    return enabled(), str(cache_dir()), os.environ.get("CC"), os.environ.get("PATH")


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def compile_functions(functions: Sequence[ca.Function], tag: str
                      ) -> tuple[dict[str, ca.Function] | None, str]:
    """The ``functions`` compiled into one cached shared library.

    Parameters
    ----------
    functions : CasADi functions with distinct names.
    tag : a readable prefix for the library's file name.

    Returns
    -------
    (compiled, why) : ``compiled`` maps each function's name to its compiled
        counterpart (same inputs and outputs), or is ``None`` when compilation is
        off or failed; ``why`` is ``"compiled"``, ``"cached"`` or the reason.
    """
    if not enabled():
        return None, "JET_MJ_CODEGEN is off"
    cc = _compiler()
    if cc is None:
        return None, "no C compiler (cc, gcc or $CC) on PATH"
    names = [f.name() for f in functions]
    if len(set(names)) != len(names):
        raise ValueError(f"functions: names must be distinct, got {names}")
    gen = ca.CodeGenerator(f"{tag}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    source = gen.dump()
    key = hashlib.sha256("\n".join([source, " ".join(CFLAGS), ca.__version__]).encode())
    folder = cache_dir()
    lib = folder / f"{tag}_{key.hexdigest()[:24]}.so"
    why = "cached"
    if not lib.exists():
        why = "compiled"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src, out = Path(tmp) / f"{tag}.c", Path(tmp) / lib.name
                src.write_text(source)
                run = subprocess.run([cc, *CFLAGS, "-o", str(out), str(src), "-lm"],
                                     capture_output=True, text=True, timeout=600)
                if run.returncode != 0:
                    last = (run.stderr.strip().splitlines() or ["no output"])[-1]
                    return None, f"{Path(cc).name} failed: {last}"
                os.replace(out, lib)  # atomic: a concurrent reader sees all or nothing
        except (OSError, subprocess.SubprocessError) as err:
            return None, f"compilation failed: {err}"
    try:
        return {name: ca.external(name, str(lib)) for name in names}, why
    except RuntimeError as err:  # a corrupt or foreign library: rebuild next time
        lib.unlink(missing_ok=True)
        return None, f"loading {lib.name} failed: {err}"
