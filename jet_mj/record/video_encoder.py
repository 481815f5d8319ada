"""The video's encoder: an ffmpeg (libx264) process fed raw RGB frames on stdin.

The ``ffmpeg`` is the one bundled with ``imageio-ffmpeg``. Also the video's
error type, :class:`VideoError`.
"""

from __future__ import annotations

import queue
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np


class VideoError(RuntimeError):
    """Rendering or encoding failed (no OpenGL context, ffmpeg died, ...)."""


class Encoder:
    """An ffmpeg (libx264) process fed from a small queue by a writer thread.

    The thread overlaps the pipe writes (ffmpeg encodes in its own process)
    with the rendering of the next frame; the bounded queue applies back-pressure.
    """

    def __init__(self, path: Path, width: int, height: int, fps: int, crf: int,
                 preset: str) -> None:
        import imageio_ffmpeg

        self._log = tempfile.TemporaryFile()
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
               "-r", str(fps), "-i", "-", "-an", "-c:v", "libx264", "-preset", preset,
               "-crf", str(crf), "-pix_fmt", "yuv420p", "-movflags", "+faststart",
               "-f", "mp4", str(path)]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                      stderr=self._log)
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=4)
        self._failure: BaseException | None = None
        self._thread = threading.Thread(target=self._pump, name="jet-mj-video-writer",
                                        daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                self._proc.stdin.write(item)
            except (BrokenPipeError, OSError) as exc:
                self._failure = exc
                return

    def _error(self) -> str:
        """The last line ffmpeg wrote on stderr."""
        self._log.seek(0)
        lines = self._log.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else ""

    def _check(self) -> None:
        if self._failure is not None:
            self._proc.wait()
            raise VideoError(f"ffmpeg stopped: {self._error() or self._failure}")

    def write(self, frame: np.ndarray) -> None:
        """Queue a copy of ``frame`` (H, W, 3) uint8."""
        data = frame.tobytes()
        while True:
            self._check()
            try:
                self._queue.put(data, timeout=0.5)
                return
            except queue.Full:
                continue

    def finish(self) -> None:
        """Send the last frames, close the pipe and wait for ffmpeg."""
        self.write_end()
        self._thread.join()
        self._check()
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        if self._proc.wait() != 0:
            raise VideoError(f"ffmpeg exited with {self._proc.returncode}: {self._error()}")
        self._log.close()

    def write_end(self) -> None:
        while self._thread.is_alive():
            try:
                self._queue.put(None, timeout=0.5)
                return
            except queue.Full:
                continue

    def kill(self) -> None:
        """Stop ffmpeg now (the output is dropped)."""
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()
        while True:  # unblock the writer thread, which then sees the broken pipe or None
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        self._queue.put(None)
        self._thread.join(timeout=5.0)
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        self._log.close()


__all__ = ["Encoder", "VideoError"]
