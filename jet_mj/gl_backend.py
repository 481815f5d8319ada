"""The off-screen OpenGL backend for MuJoCo, chosen before MuJoCo is first imported.

MuJoCo and dm_control read ``MUJOCO_GL`` once, at import; :mod:`jet_mj.world`
and :mod:`jet_mj.record.video` call :func:`choose_gl_backend` before they
import them. Standard library only.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from collections.abc import Callable


def _egl_has_device() -> bool:
    """True if libEGL loads and lists at least one device (what MuJoCo's EGL backend needs)."""
    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        lib = ctypes.CDLL(name)
    except OSError:
        return False
    get = lib.eglGetProcAddress
    get.restype = ctypes.c_void_p
    get.argtypes = [ctypes.c_char_p]
    addr = get(b"eglQueryDevicesEXT")
    if not addr:
        return False
    query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.c_void_p,
                             ctypes.POINTER(ctypes.c_int))(addr)
    count = ctypes.c_int(0)
    return bool(query(0, None, ctypes.byref(count))) and count.value > 0


def _osmesa_available() -> bool:
    name = ctypes.util.find_library("OSMesa")
    if name is None:
        return False
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def choose_gl_backend(environ: dict[str, str] | None = None, *, strict: bool = True,
                      platform: str | None = None,
                      egl_has_device: Callable[[], bool] = _egl_has_device,
                      osmesa_available: Callable[[], bool] = _osmesa_available) -> str:
    """Pick MuJoCo's OpenGL backend for off-screen rendering and set ``MUJOCO_GL``.

    Call it before anything imports ``mujoco`` or ``dm_control`` (they read
    ``MUJOCO_GL`` once, at import). The rules:

    1. ``MUJOCO_GL`` already set: kept as it is (the user's choice);
    2. not Linux, or a display (``DISPLAY``/``WAYLAND_DISPLAY``): left unset,
       MuJoCo's default (GLFW, CGL, WGL) works there;
    3. otherwise ``egl`` if libEGL lists a device (a GPU, or Mesa's llvmpipe),
       else ``osmesa`` if libOSMesa loads, else ``egl`` anyway (the renderer
       then fails with MuJoCo's own message).

    Parameters
    ----------
    environ : the environment to read and update (default ``os.environ``).
    strict : when neither EGL nor OSMesa is available, set ``egl`` anyway (the
        renderer then fails with MuJoCo's own message); ``False`` leaves
        ``MUJOCO_GL`` unset instead, for callers that do not render.
    platform : the platform to decide for (default ``sys.platform``).
    egl_has_device, osmesa_available : the probes of rule 3 (default: load the
        libraries and ask).

    Returns
    -------
    The backend in effect: ``egl``, ``osmesa``, ``glfw``... or ``""`` for MuJoCo's default.
    """
    env = os.environ if environ is None else environ
    if env.get("MUJOCO_GL"):
        return env["MUJOCO_GL"]
    platform = sys.platform if platform is None else platform
    if not platform.startswith("linux") or env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"):
        return ""
    backend = "egl" if egl_has_device() else ("osmesa" if osmesa_available() else "")
    if not backend and not strict:
        return ""
    backend = backend or "egl"
    env["MUJOCO_GL"] = backend
    return backend


__all__ = ["choose_gl_backend"]
