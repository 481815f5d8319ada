"""A screenshot of a recording in the Rerun viewer, headless.

:func:`screenshot` starts ``rerun --headless`` on a free local port, opens the
file through the viewer's control API (``rerun.experimental.ViewerClient``),
waits until it has loaded, moves the time cursor to the time asked for
(paused) and saves the whole viewer as a PNG. The viewer renders with wgpu,
which needs a Vulkan driver: on a machine without a GPU that is Mesa's
``lavapipe`` (Debian: ``mesa-vulkan-drivers``, which ``scripts/bootstrap``
installs). :func:`vulkan_available` says whether a driver is installed.

``python -m jet_mj.record.rerun_screenshot FILE.rrd OUT.png [--time S]``
does the same from the shell.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from jet_mj.atomic_io import write_bytes_atomic

#: The viewer's window, logical points (the PNG has this many pixels).
WINDOW_SIZE = (1600, 1000)
# Where the Vulkan loader looks for installable client drivers (ICDs).
_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")


class ScreenshotError(RuntimeError):
    """The viewer did not start, load the recording or save the screenshot."""


@dataclass(frozen=True)
class ViewerShot:
    """What :func:`screenshot` wrote and what the viewer showed.

    Attributes
    ----------
    path : the PNG of the whole viewer.
    views : the names of the views of the blueprint the viewer showed.
    view_paths : view name -> the PNG of that view alone.
    """

    path: Path
    views: tuple[str, ...]
    view_paths: Mapping[str, Path] = field(default_factory=dict)


def rerun_executable() -> str | None:
    """The ``rerun`` CLI beside this Python (the rerun-sdk wheel's), else on ``PATH``."""
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else shutil.which("rerun")


def vulkan_available() -> bool:
    """True if a Vulkan driver is installed (an ICD manifest, or ``VK_ICD_FILENAMES``)."""
    if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES"):
        return True
    return any(glob.glob(os.path.join(d, "*.json")) for d in _ICD_DIRS)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def screenshot(recording: str | os.PathLike[str], out: str | os.PathLike[str], *,
               time_s: float | None = None,
               views: Mapping[str, str | os.PathLike[str]] | None = None,
               window: tuple[int, int] = WINDOW_SIZE, settle_s: float = 8.0,
               timeout_s: float = 60.0) -> ViewerShot:
    """Save a PNG of the Rerun viewer showing ``recording`` at simulated time ``time_s``.

    Parameters
    ----------
    recording : an ``.rrd`` file.
    out : the PNG of the whole viewer to write (atomically).
    time_s : the time cursor on ``sim_time``, s (default: the last time).
    views : view name -> a PNG of that view alone, also written.
    window : the viewer's size, logical points.
    settle_s : how long to let the viewer draw before the screenshot, s: the
        views fill in and the viewer's start-up notices fade.
    timeout_s : the most to wait for the viewer to start and load the file, s.

    Raises
    ------
    ScreenshotError
        No ``rerun`` executable, or the viewer failed (its log is in the message).
    """
    from rerun.experimental import ViewerClient  # the viewer's control API

    exe = rerun_executable()
    if exe is None:
        raise ScreenshotError("no `rerun` executable (part of rerun-sdk)")
    wanted = {name: Path(path) for name, path in (views or {}).items()}
    shots: dict[str, bytes] = {}
    port = _free_port()
    env = {**os.environ, "CI": "1"}  # Rerun's analytics are off on CI
    with tempfile.TemporaryDirectory(prefix="jet-mj-rerun-") as tmp:
        log_path = Path(tmp) / "viewer.log"
        png = Path(tmp) / "shot.png"
        with open(log_path, "wb") as log:
            viewer = subprocess.Popen(
                [exe, "--headless", "--window-size", f"{window[0]}x{window[1]}",
                 "--port", str(port), "--bind", "127.0.0.1", "--hide-welcome-screen"],
                stdout=log, stderr=subprocess.STDOUT, env={**env, "XDG_RUNTIME_DIR": tmp})
        try:
            client = _connect(ViewerClient, f"rerun+http://127.0.0.1:{port}/proxy", viewer,
                              timeout_s)
            client.open(str(Path(recording).resolve()))
            deadline = time.monotonic() + timeout_s
            state = client.get_state()
            while state.loading or not state.recordings or not state.recordings[0].timelines:
                if time.monotonic() > deadline:
                    raise ScreenshotError(f"the viewer did not load {recording} in "
                                          f"{timeout_s:g} s")
                time.sleep(0.2)
                state = client.get_state()
            if time_s is None:
                ends = [tl.end for tl in state.recordings[0].timelines
                        if tl.name == "sim_time" and tl.end is not None]
                time_s = ends[0] / 1e9 if ends else 0.0
            client.set_time("sim_time", duration=float(time_s), play_state="paused")
            time.sleep(settle_s)
            client.save_screenshot(str(png))
            data = png.read_bytes()
            shown = client.get_state().views
            ids = {v.name: v.view_id for v in shown}
            for name in wanted:
                if name not in ids:
                    raise ScreenshotError(f"no view named {name!r}; the views are "
                                          f"{sorted(ids)}")
                shots[name] = client.take_screenshot(ids[name])
        except ScreenshotError:
            raise
        except Exception as exc:  # the viewer's failures come as several exception types
            tail = log_path.read_text(errors="replace")[-2000:]
            raise ScreenshotError(f"rerun viewer: {exc}\n{tail}") from exc
        finally:
            viewer.terminate()
            try:
                viewer.wait(timeout=10)
            except subprocess.TimeoutExpired:
                viewer.kill()
                viewer.wait()
    for name, path in wanted.items():
        write_bytes_atomic(path, shots[name])
    return ViewerShot(path=write_bytes_atomic(Path(out), data),
                      views=tuple(v.name for v in shown), view_paths=wanted)


def _connect(client_type: type, url: str, viewer: subprocess.Popen, timeout_s: float):
    """A client of the viewer at ``url``, once it answers."""
    deadline = time.monotonic() + timeout_s
    while True:
        if viewer.poll() is not None:
            raise ScreenshotError(f"the rerun viewer exited with {viewer.returncode}")
        try:
            client = client_type.connect(url)
            client.get_state()
            return client
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m jet_mj.record.rerun_screenshot FILE.rrd OUT.png [--time S]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m jet_mj.record.rerun_screenshot")
    parser.add_argument("recording")
    parser.add_argument("out")
    parser.add_argument("--time", type=float, default=None, help="sim_time, s (default: end)")
    args = parser.parse_args(argv)
    try:
        path = screenshot(args.recording, args.out, time_s=args.time).path
    except ScreenshotError as exc:
        print(f"rerun_screenshot: {exc}", file=sys.stderr)
        return 1
    print(path)
    return 0


__all__ = ["WINDOW_SIZE", "ScreenshotError", "ViewerShot", "rerun_executable", "screenshot",
           "vulkan_available"]

if __name__ == "__main__":
    sys.exit(main())
