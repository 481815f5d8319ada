"""The numerical environment a result depends on, and how two of them differ.

A metrics digest repeats bit for bit only on the same numerical environment:
the same MuJoCo (its physics), NumPy and SciPy (their algorithms and the
OpenBLAS they bundle), CasADi (IPOPT and MUMPS), and the same OpenBLAS kernel,
which OpenBLAS picks by CPU at run time (``Haswell`` on an AVX2 machine,
``SkylakeX`` on an AVX-512 one). A reference digest is stored with the
environment it was made on, so a different environment is reported as such
("made on mujoco 4.0.1, running mujoco 4.2.0"), never as a changed result.
"""

from __future__ import annotations

import importlib.metadata
import platform
from collections.abc import Mapping

# The packages whose releases move floating-point results (requirements.lock pins them).
NUMERICAL_PACKAGES: tuple[str, ...] = ("mujoco", "numpy", "scipy", "casadi")


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def blas_core() -> str:
    """The OpenBLAS kernel NumPy's BLAS runs (threadpoolctl's ``architecture``)."""
    import numpy  # noqa: F401  (loads the BLAS that threadpoolctl inspects)
    from threadpoolctl import threadpool_info

    cores = sorted({str(info.get("architecture") or "unknown") for info in threadpool_info()
                    if info.get("user_api") == "blas"})
    return "+".join(cores) if cores else "unknown"


def numerical_environment() -> dict[str, str]:
    """The versions and the BLAS kernel that a digest depends on, as strings."""
    env = {name: _version(name) for name in NUMERICAL_PACKAGES}
    env["blas_core"] = blas_core()
    env["machine"] = platform.machine()
    return env


def environment_difference(made_on: Mapping[str, str],
                           running: Mapping[str, str]) -> str | None:
    """One line naming what differs between two environments, or None when they match.

    Examples
    --------
    >>> environment_difference({"mujoco": "4.0.1"}, {"mujoco": "4.2.0"})
    'made on mujoco 4.0.1, running mujoco 4.2.0'
    """
    keys = [k for k in made_on if made_on[k] != running.get(k, "unknown")]
    keys += [k for k in running if k not in made_on]
    if not keys:
        return None
    made = ", ".join(f"{k} {made_on.get(k, 'unknown')}" for k in keys)
    now = ", ".join(f"{k} {running.get(k, 'unknown')}" for k in keys)
    return f"made on {made}, running {now}"
