"""Off-screen video of an episode (``DIR/video.mp4``, H.264).

Frames are rendered at ``fps`` frames per second of *simulated* time, at the
first control tick at or after each frame time, through MuJoCo's
:class:`mujoco.Renderer` (EGL, OSMesa or GLFW: whatever ``MUJOCO_GL`` chose
before MuJoCo was imported, see :func:`jet_mj.gl_backend.choose_gl_backend`,
called here before MuJoCo is imported).

Each frame is the 3-D scene plus, drawn into it as user geoms, the planned
paths, the NBV goals, the fields of view, the tracks' 3-sigma ellipses, the
robot-to-track assignment and this step's detections; beside it a panel
(composed with numpy, text rasterised by matplotlib's FreeType bindings)
shows the untracked-OI belief heat map and a legend of the robots' roles.
``camera="robotK"`` renders robot K's own camera instead of the overhead
view; ``pip_robot`` adds robot K's camera as a picture-in-picture.

The episode's thread only builds each frame's scene (``mjv_updateScene`` and
the user geoms, a few ms); a render thread rasterises it (``mjr_render``,
``mjr_readPixels``: MuJoCo releases the GIL there), composes the frame and
hands it to the encoder, so rendering overlaps the simulation. Two scene
buffers alternate between the threads, which bounds the lag to two frames.
Everything the render thread draws is copied at the frame's time, so the
frames are the same pixels as with ``VideoParams(render_thread=False)``
(tested). The thread owns its OpenGL context: EGL binds a context to one
thread.

Speed on a CPU-only machine (Mesa llvmpipe): MSAA costs about 2.5x there, so
``multisamples`` defaults to 0. Frames are piped to an ``ffmpeg`` process
(the one bundled with ``imageio-ffmpeg``), which encodes in parallel. The
file is written under a temporary name and renamed by :meth:`VideoRecorder.close`;
:meth:`VideoRecorder.abort` kills the encoder and removes it. ``close`` also
writes ``video.json`` next to the video: the ``GL_RENDERER`` string (so it
is clear whether a GPU or llvmpipe drew the frames), the frame count and the
measured render rate.
"""

from __future__ import annotations

import functools
import json
import math
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from jet_mj.gl_backend import choose_gl_backend

choose_gl_backend()  # a renderer: before MuJoCo is imported (it reads MUJOCO_GL once)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from jet_mj.atomic_io import unique_temp_path, write_json_atomic  # noqa: E402
from jet_mj.record import (  # noqa: E402
    DETECTION_COLOUR,
    HEAT_LUT,
    ROLE_COLOURS,
    TRACK_COLOUR,
    TRUE_OI_COLOUR,
    HeatmapGrid,
    belief_heatmap,
    colourise,
    parse_camera,
    parse_video_size,
    planned_paths,
    role_colour,
    role_kind,
)
from jet_mj.record.overhead_camera import (  # noqa: E402
    OrthoProjection,
    fit_overhead_camera,
)
from jet_mj.record.snapshot import StepSnapshot  # noqa: E402
from jet_mj.scenario import Scenario  # noqa: E402
from jet_mj.sensing.detector import DetectionModel  # noqa: E402


class VideoError(RuntimeError):
    """Rendering or encoding failed (no OpenGL context, ffmpeg died, ...)."""


@dataclass(frozen=True, kw_only=True)
class VideoParams:
    """What the video shows and how it is encoded.

    Attributes
    ----------
    width, height : frame size, pixels (even).
    fps : frames per second of simulated time.
    camera : ``overhead`` (orthographic, top-down) or ``robotK`` (robot K's camera).
    pip_robot : robot whose camera is shown as a picture-in-picture, or None.
    multisamples : MSAA samples of the off-screen buffer (0 is fastest on llvmpipe).
    crf, preset : libx264 quality (lower is better, 0-51) and speed preset.
    heatmap_every : planning steps between belief heat-map refreshes.
    heatmap_cell_m : heat-map cell size, m.
    plan_samples : points per drawn planned path.
    progress : show a tqdm bar of encoded frames on stderr.
    render_thread : rasterise and compose frames in a background thread
        (the module docstring); ``False`` does it in the episode's thread.
    """

    width: int = 1280
    height: int = 720
    fps: int = 30
    camera: str = "overhead"
    pip_robot: int | None = None
    multisamples: int = 0
    crf: int = 23
    preset: str = "veryfast"
    heatmap_every: int = 5
    heatmap_cell_m: float = 0.25
    plan_samples: int = 21
    progress: bool = True
    render_thread: bool = True

    def __post_init__(self) -> None:
        parse_video_size(f"{self.width}x{self.height}")
        if isinstance(self.fps, bool) or not isinstance(self.fps, int) or not 1 <= self.fps <= 120:
            raise ValueError(f"VideoParams.fps = {self.fps!r}: must be an integer in 1..120")
        if not (self.camera == "overhead" or (self.camera.startswith("robot")
                                              and self.camera[5:].isdigit())):
            raise ValueError(f"VideoParams.camera = {self.camera!r}: 'overhead' or 'robotK'")
        if self.multisamples not in (0, 2, 4, 8):
            raise ValueError(f"VideoParams.multisamples = {self.multisamples!r}: 0, 2, 4 or 8")
        if not 0 <= self.crf <= 51:
            raise ValueError(f"VideoParams.crf = {self.crf!r}: must be in 0..51")
        if self.heatmap_every < 1 or self.plan_samples < 2 or not self.heatmap_cell_m > 0:
            raise ValueError("VideoParams: heatmap_every >= 1, plan_samples >= 2 and "
                             "heatmap_cell_m > 0 are required")


# ---------------------------------------------------------------------------
# Text, rasterised once per string with matplotlib's FreeType bindings
# ---------------------------------------------------------------------------


class _Text:
    """Anti-aliased text stamped into RGB frames; one cached bitmap per (string, size)."""

    def __init__(self) -> None:
        from matplotlib import font_manager, ft2font

        self._font = ft2font.FT2Font(font_manager.findfont("DejaVu Sans"))

    @functools.lru_cache(maxsize=512)  # noqa: B019 - one renderer per recorder, strings repeat
    def bitmap(self, text: str, px: int) -> tuple[np.ndarray, int]:
        """(alpha (h, w) float32 in 0..1, pixels from the bitmap's top to the baseline)."""
        f = self._font
        f.set_size(px * 0.75, 96)  # points at 96 dpi -> px pixels per em
        f.set_text(text, 0.0)
        f.draw_glyphs_to_bitmap(antialiased=True)
        img = np.asarray(f.get_image(), dtype=np.float32) / 255.0
        descent = int(round(f.get_descent() / 64.0))
        return img, img.shape[0] - descent

    def draw(self, frame: np.ndarray, text: str, x: int, baseline: int, px: int,
             colour: tuple[int, int, int] = (230, 230, 230)) -> int:
        """Draw ``text`` with its baseline at row ``baseline``; returns its width in pixels."""
        if not text:
            return 0
        alpha, ascent = self.bitmap(text, px)
        y0 = baseline - ascent
        h, w = alpha.shape
        fh, fw = frame.shape[:2]
        xa, ya, xb, yb = max(x, 0), max(y0, 0), min(x + w, fw), min(y0 + h, fh)
        if xa >= xb or ya >= yb:
            return w
        a = alpha[ya - y0:yb - y0, xa - x:xb - x, None]
        region = frame[ya:yb, xa:xb].astype(np.float32)
        region += a * (np.asarray(colour, dtype=np.float32) - region)
        frame[ya:yb, xa:xb] = region.astype(np.uint8)
        return w


@functools.lru_cache(maxsize=64)
def _disc_offsets(r10: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel offsets (dy, dx) of a disc of radius ``r10 / 10`` pixels."""
    r = r10 / 10.0
    k = int(math.ceil(r))
    dy, dx = np.mgrid[-k:k + 1, -k:k + 1]
    keep = np.hypot(dx, dy) <= r
    return dy[keep], dx[keep]


def _disc(frame: np.ndarray, cx: float, cy: float, r: float, colour: tuple[int, int, int],
          ring: tuple[int, int, int] | None = None) -> None:
    """A filled disc (with an optional 1-px outline) centred on pixel (cx, cy)."""
    h, w = frame.shape[:2]
    for radius, c in (((r + 1.0, ring), (r, colour)) if ring is not None else ((r, colour),)):
        dy, dx = _disc_offsets(int(round(10 * radius)))
        y, x = dy + int(round(cy)), dx + int(round(cx))
        ok = (y >= 0) & (y < h) & (x >= 0) & (x < w)
        frame[y[ok], x[ok]] = c


# ---------------------------------------------------------------------------
# The encoder: an ffmpeg process fed raw RGB frames on stdin
# ---------------------------------------------------------------------------


class _Encoder:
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


# ---------------------------------------------------------------------------
# The recorder
# ---------------------------------------------------------------------------


def _gl_strings() -> dict[str, str]:
    """GL_RENDERER, GL_VENDOR and GL_VERSION of the current context (PyOpenGL)."""
    try:
        from OpenGL import GL

        def get(name: int) -> str:
            value = GL.glGetString(name)
            return value.decode(errors="replace") if value else "unknown"

        return {"gl_renderer": get(GL.GL_RENDERER), "gl_vendor": get(GL.GL_VENDOR),
                "gl_version": get(GL.GL_VERSION)}
    except Exception as exc:  # PyOpenGL missing or no context: say so, don't fail
        return {"gl_renderer": f"unknown ({type(exc).__name__})", "gl_vendor": "unknown",
                "gl_version": "unknown"}


def probe_gl() -> dict[str, str]:
    """Create and close a tiny off-screen renderer; returns its GL strings.

    Raises
    ------
    VideoError
        If no OpenGL context can be made with the current ``MUJOCO_GL``.
    """
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    try:
        renderer = mujoco.Renderer(model, 32, 32)
    except Exception as exc:
        raise VideoError(f"no off-screen OpenGL context (MUJOCO_GL="
                         f"{os.environ.get('MUJOCO_GL', '')!r}): "
                         f"{str(exc).strip().splitlines()[0] if str(exc) else type(exc).__name__}"
                         ) from None
    try:
        return {"mujoco_gl": os.environ.get("MUJOCO_GL", ""), **_gl_strings()}
    finally:
        renderer.close()


def describe_gl(info: dict[str, str]) -> str:
    """One line: the GL renderer, whether it is a CPU rasteriser, and MUJOCO_GL."""
    renderer = info.get("gl_renderer", "unknown")
    kind = "software (CPU)" if is_software_renderer(renderer) else "hardware"
    return (f"OpenGL renderer {renderer!r}, {kind}, "
            f"MUJOCO_GL={info.get('mujoco_gl') or '(default)'}")


def is_software_renderer(gl_renderer: str) -> bool:
    """True for Mesa's CPU rasterisers (llvmpipe, softpipe) and SwiftShader."""
    name = gl_renderer.lower()
    return any(k in name for k in ("llvmpipe", "softpipe", "swiftshader", "swrast"))


class _OffscreenView:
    """An off-screen OpenGL context and framebuffer that rasterises given scenes.

    The scenes are filled elsewhere (``mjv_updateScene`` needs no context), so
    one view can draw scenes built by another thread. Create, use and close it
    in one thread. The pixels are those of :class:`mujoco.Renderer`: the same
    calls, the same vertical flip.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int) -> None:
        self._context = mujoco.GLContext(width, height)
        self._context.make_current()
        self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self.buffer = np.zeros((height, width, 3), dtype=np.uint8)

    def render(self, scene: mujoco.MjvScene) -> np.ndarray:
        """Rasterise ``scene``; returns :attr:`buffer` (H, W, 3) uint8, top row first."""
        self._context.make_current()
        mujoco.mjr_render(self._rect, scene, self._mjr)
        mujoco.mjr_readPixels(self.buffer, None, self._rect, self._mjr)
        self.buffer[:] = np.flipud(self.buffer)
        return self.buffer

    def close(self) -> None:
        self._context.make_current()
        self._mjr.free()
        self._context.free()


@dataclass(frozen=True)
class _FrameJob:
    """What one frame shows, copied at its time in the episode's thread."""

    t_frame: float
    t_s: float
    scenes: tuple[mujoco.MjvScene, mujoco.MjvScene | None]  # main view, picture-in-picture
    poses: np.ndarray
    targets_xy: np.ndarray
    track_means: np.ndarray  # (k, 2)
    roles: tuple[str, ...]
    heat: tuple[np.ndarray | None, float, int]  # image, scale maximum, version


def _rot2(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0])


class VideoRecorder:
    """Renders an episode to ``video.mp4`` (see the module docstring).

    Parameters
    ----------
    path : final location of the video (``.mp4``); ``video.json`` goes beside it.
    scenario : the resolved scenario (arena, sensor, duration).
    params : size, camera, encoding.
    on_frame : called with (time s, frame (H, W, 3) uint8) after each frame is
        composed (e.g. to save a still), in the render thread unless
        ``params.render_thread`` is False; the array is reused, copy it to keep it.
    info_path : where to write the JSON summary (default ``path`` with ``.json``).
    announce : print the GL renderer on stderr when the renderer opens.
    """

    def __init__(self, path: str | os.PathLike[str], scenario: Scenario,
                 params: VideoParams | None = None, *,
                 on_frame: Callable[[float, np.ndarray], None] | None = None,
                 info_path: str | os.PathLike[str] | None = None,
                 announce: bool = True) -> None:
        self.params = p = params or VideoParams()
        self._path = Path(path)
        self._tmp = unique_temp_path(self._path)  # never another process's
        self._info_path = Path(info_path) if info_path else self._path.with_suffix(".json")
        self._scenario = scenario
        self._on_frame = on_frame
        self._announce = announce
        self._n = scenario.robots.count
        if p.camera != "overhead" and int(p.camera[5:]) >= self._n:
            raise ValueError(f"VideoParams.camera = {p.camera!r}: only {self._n} robots")
        if p.pip_robot is not None and not 0 <= p.pip_robot < self._n:
            raise ValueError(f"VideoParams.pip_robot = {p.pip_robot!r}: only {self._n} robots")
        self.n_frames_expected = int(math.floor(scenario.duration_s * p.fps + 1e-6))
        self._bounds = scenario.arena.bounds
        self._obstacles = tuple((*ob.center_m, *ob.half_size_m) for ob in scenario.obstacles)
        self._grid = HeatmapGrid.over(self._bounds, p.heatmap_cell_m)
        self._detector = DetectionModel.from_config(scenario.sensor)
        phi = np.linspace(0.0, 2 * math.pi, 25)
        self._ring = np.column_stack([np.cos(phi), np.sin(phi)])  # FOV rim, unit radius

        # Layout: the scene on the left, the panel on the right.
        w, h = p.width, p.height
        self._panel_w = w - h if w - h >= 0.2 * w else int(round(0.3 * w)) // 2 * 2
        self._scene_w = w - self._panel_w
        self._px = max(9, int(round(h / 42)))  # body text size, pixels
        self._frame = np.zeros((h, w, 3), dtype=np.uint8)
        self._text = _Text()

        self._model: mujoco.MjModel | None = None
        self._option = mujoco.MjvOption()
        self._view: _OffscreenView | None = None  # owned by the thread that renders
        self._pip: _OffscreenView | None = None
        self._encoder: _Encoder | None = None
        self._bar: Any = None
        self._camera: mujoco.MjvCamera | None = None
        self._projection: OrthoProjection | None = None  # the overhead camera's
        self._pip_camera: mujoco.MjvCamera | None = None
        # Scene buffers alternate between the episode's thread (filling) and the render
        # thread (drawing); the render thread gets jobs, None ends it.
        self._free_scenes: queue.Queue[tuple[mujoco.MjvScene, mujoco.MjvScene | None]] = \
            queue.Queue()
        self._jobs: queue.Queue[_FrameJob | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None  # raised by the render thread
        self._snap: StepSnapshot | None = None
        self._step = 0
        self._heat_img: np.ndarray | None = None
        self._heat_max = 0.0
        self._heat_version = 0
        self._panel_key: tuple | None = None
        self._panel_cache: np.ndarray | None = None
        self._map_box: tuple[int, int, int] | None = None  # (x, y, side) of the panel's map
        self._scheduled = 0  # frames handed to the renderer
        self.frames = 0  # frames composed and sent to the encoder
        self._prepare_s = 0.0
        self._compose_s = 0.0
        self.info: dict[str, Any] = {}

    # -- set-up -----------------------------------------------------------

    def _open(self, world: Any, *, encode: bool = True) -> None:
        p = self.params
        model = world.model
        # Visual-only settings of the shared model (no effect on the physics):
        # the off-screen buffer must hold the scene, and MSAA is slow on llvmpipe.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self._scene_w)
        model.vis.global_.offheight = max(model.vis.global_.offheight, p.height)
        model.vis.quality.offsamples = p.multisamples
        self._model = model
        if p.camera == "overhead":
            self._camera = self._overhead_camera(model)
        else:
            self._camera = _fixed_camera(int(world.camera_ids[int(p.camera[5:])]))
        if p.pip_robot is not None:
            self._pip_camera = _fixed_camera(int(world.camera_ids[p.pip_robot]))
        for _ in range(2):
            pip_scene = None if p.pip_robot is None else mujoco.MjvScene(model, maxgeom=10000)
            self._free_scenes.put((mujoco.MjvScene(model, maxgeom=10000), pip_scene))
        if p.render_thread:
            ready = threading.Event()
            self._thread = threading.Thread(target=self._render_loop, args=(model, ready),
                                            name="jet-mj-video-render", daemon=True)
            self._thread.start()
            ready.wait()
            if self._failure is not None:
                self._thread.join()
                self._thread = None
                raise self._failure
        else:
            self._open_gl(model)
        if self._announce:
            print(f"video: {describe_gl(self.info)}", file=sys.stderr)
        if not encode:  # frames on demand (render_frame), no file
            return
        self._encoder = _Encoder(self._tmp, p.width, p.height, p.fps, p.crf, p.preset)
        if p.progress:
            from tqdm import tqdm

            self._bar = tqdm(total=self.n_frames_expected, unit="frame", desc="video",
                             file=sys.stderr, position=1, leave=False, mininterval=0.5)

    def _open_gl(self, model: mujoco.MjModel) -> None:
        """Create the off-screen views in the calling thread (which then renders)."""
        p = self.params
        try:
            self._view = _OffscreenView(model, p.height, self._scene_w)
            self.info = {"mujoco_gl": os.environ.get("MUJOCO_GL", ""), **_gl_strings()}
            if p.pip_robot is not None:
                self._pip = _OffscreenView(model, p.height // 3 // 2 * 2,
                                           self._scene_w // 3 // 2 * 2)
        except Exception as exc:
            self._close_gl()
            raise VideoError(f"cannot create an off-screen OpenGL context "
                             f"(MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {exc}") from exc

    def _close_gl(self) -> None:
        for view in (self._view, self._pip):
            if view is not None:
                view.close()
        self._view = self._pip = None

    def _render_loop(self, model: mujoco.MjModel, ready: threading.Event) -> None:
        """The render thread: open GL, compose every job until None, close GL."""
        try:
            self._open_gl(model)
        except BaseException as exc:
            self._failure = exc
            ready.set()
            return
        ready.set()
        try:
            while (job := self._jobs.get()) is not None:
                try:
                    if self._failure is None:
                        self._compose(job)
                except BaseException as exc:
                    self._failure = exc  # the episode's thread raises it at its next frame
                finally:
                    self._free_scenes.put(job.scenes)
        finally:
            self._close_gl()

    def _raise_failure(self) -> None:
        exc = self._failure
        if exc is None:
            return
        if isinstance(exc, VideoError):
            raise exc
        raise VideoError(f"rendering failed: {type(exc).__name__}: {exc}") from exc

    def _overhead_camera(self, model: mujoco.MjModel) -> mujoco.MjvCamera:
        """A top-down orthographic free camera that fits the walled arena."""
        margin = self._scenario.arena.wall_thickness_m + 0.25
        cam, self._projection = fit_overhead_camera(model, self._bounds, margin,
                                                    self._scene_w, self.params.height)
        self._px_per_m = self._projection.px_per_m
        return cam

    def _to_px(self, xy: np.ndarray) -> np.ndarray:
        """World (x, y) on the floor -> scene pixel (u, v) for the overhead camera."""
        return self._projection.to_px(xy)

    # -- recorder protocol ------------------------------------------------

    def log_step(self, snapshot: StepSnapshot) -> None:
        """Keep the step's plan and beliefs for the frames until the next step."""
        self._snap = snapshot
        if self._step % self.params.heatmap_every == 0:
            dens = belief_heatmap(snapshot.untracked, snapshot.untracked_scale, self._grid,
                                  self._obstacles)
            self._heat_max = float(dens.max())
            self._heat_img = colourise(dens[::-1], self._heat_max)
            self._heat_version += 1
        self._step += 1

    def on_tick(self, world: Any, t_s: float) -> None:
        """Render every frame whose time has come (at most one per tick at 30 fps)."""
        if self._model is None:
            self._open(world)
        self._raise_failure()
        while (self._scheduled < self.n_frames_expected
               and t_s + 1e-6 >= (self._scheduled + 1) / self.params.fps):
            self._schedule_frame(world, (self._scheduled + 1) / self.params.fps)

    def _take_scenes(self) -> tuple[mujoco.MjvScene, mujoco.MjvScene | None]:
        while True:  # back-pressure: wait for the render thread to free a buffer
            self._raise_failure()
            try:
                return self._free_scenes.get(timeout=0.5)
            except queue.Empty:
                continue

    def _schedule_frame(self, world: Any, t_frame: float) -> None:
        """Build the frame's scene and copy what it shows, then render it (or queue it)."""
        scenes = self._take_scenes()
        t0 = time.perf_counter()
        scene, pip_scene = scenes
        mujoco.mjv_updateScene(self._model, world.data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, scene)
        if self.params.camera == "overhead":  # the floor hides the sky: skip its pass
            scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        poses = np.array(world.robot_poses(), dtype=float)
        self._add_user_geoms(scene, poses, world.time_s)
        if pip_scene is not None:
            mujoco.mjv_updateScene(self._model, world.data, self._option, None,
                                   self._pip_camera, mujoco.mjtCatBit.mjCAT_ALL.value, pip_scene)
        snap = self._snap
        tracks = () if snap is None else snap.tracks
        job = _FrameJob(
            t_frame=t_frame, t_s=float(world.time_s), scenes=scenes, poses=poses,
            targets_xy=np.array(world.target_positions(), dtype=float).reshape(-1, 2),
            track_means=np.array([np.asarray(tr.mean, dtype=float)[:2] for tr in tracks],
                                 dtype=float).reshape(-1, 2),
            roles=tuple(snap.roles) if snap is not None else ("",) * self._n,
            heat=(self._heat_img, self._heat_max, self._heat_version))
        self._prepare_s += time.perf_counter() - t0
        self._scheduled += 1
        if self._thread is not None:
            self._jobs.put(job)
        else:
            try:
                self._compose(job)
            finally:
                self._free_scenes.put(scenes)

    def _compose(self, job: _FrameJob) -> None:
        """Rasterise the job's scenes, draw the overlays and the panel, encode the frame."""
        t0 = time.perf_counter()
        frame = self._frame
        frame[:, :self._scene_w] = self._view.render(job.scenes[0])
        if self._pip is not None:
            self._draw_pip(self._pip.render(job.scenes[1]), frame)
        self._overlay_scene(frame, job.poses, job.t_s)
        self._draw_panel(frame, job)
        self._compose_s += time.perf_counter() - t0
        if self._on_frame is not None:
            self._on_frame(job.t_frame, frame)
        if self._encoder is not None:
            self._encoder.write(frame)
        self.frames += 1
        if self._bar is not None:
            self._bar.update(1)

    def render_frame(self, world: Any) -> np.ndarray:
        """The frame of ``world`` as it is now, without encoding it.

        For on-demand frames (the ``rgb_array`` render mode of :mod:`jet_mj.envs`):
        the recorder must have ``params.render_thread = False`` and must not be
        given ``on_tick`` calls (it writes no video); :meth:`log_step` still
        supplies the plans and the belief drawn. :meth:`abort` releases it.

        Returns
        -------
        (height, width, 3) uint8, a new array.
        """
        if self.params.render_thread:
            raise VideoError("render_frame needs VideoParams(render_thread=False)")
        if self._encoder is not None:
            raise VideoError("render_frame: this recorder is writing a video")
        if self._model is None:
            self._open(world, encode=False)
        self._schedule_frame(world, float(world.time_s))
        return self._frame.copy()

    @property
    def render_s(self) -> float:
        """Time spent building, rendering and composing frames (both threads), s."""
        return self._prepare_s + self._compose_s

    # -- the scene --------------------------------------------------------

    def _add_user_geoms(self, scene: mujoco.MjvScene, poses: np.ndarray, t_s: float) -> None:
        s = self._snap
        if s is None:
            return
        p = self.params
        eye = np.eye(3).ravel()
        zero = np.zeros(3)
        line_px = max(1.5, p.height / 360)

        def geom() -> Any:
            if scene.ngeom >= scene.maxgeom:
                return None
            g = scene.geoms[scene.ngeom]
            scene.ngeom += 1
            # mjv_initGeom leaves these as the buffer held them (uninitialised memory
            # at first); an objtype of mjOBJ_GEOM would change how mjr_render orders
            # the see-through geoms (by camera distance less the bounding radius).
            g.category = mujoco.mjtCatBit.mjCAT_DECOR.value
            g.objtype = mujoco.mjtObj.mjOBJ_UNKNOWN.value
            g.objid = g.segid = -1
            return g

        def line(a: np.ndarray, b: np.ndarray, rgba: np.ndarray, width: float = line_px) -> None:
            g = geom()
            if g is not None:
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, zero, zero, eye, rgba)
                mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)

        def solid(kind: int, size: Any, pos: Any, mat: np.ndarray, rgba: np.ndarray) -> None:
            g = geom()
            if g is not None:
                mujoco.mjv_initGeom(g, kind, np.asarray(size, float), np.asarray(pos, float),
                                    mat, rgba)

        colours = [np.array([*role_colour(r, i), 255], dtype=np.float32) / 255
                   for i, r in enumerate(s.roles)]
        det = self._detector
        rng = det.range_m if math.isfinite(det.range_m) else 2.0
        z = 0.004
        # Fields of view, from the live (true) poses: the camera sees from there.
        for i, pose in enumerate(poses):
            rgba = colours[i].copy()
            if det.fov_rad >= 2 * math.pi - 1e-9:
                rgba[3] = 0.10
                solid(mujoco.mjtGeom.mjGEOM_CYLINDER, (rng, 0.001, 0.0), (*pose[:2], z), eye,
                      rgba)
                rim = colours[i].copy()
                rim[3] = 0.6
                pts = np.column_stack([pose[0] + rng * self._ring[:, 0],
                                       pose[1] + rng * self._ring[:, 1],
                                       np.full(len(self._ring), z)])
                for a, b in zip(pts[:-1], pts[1:], strict=True):
                    line(a, b, rim)
            else:
                rgba[3] = 0.8
                phi = pose[2] + np.linspace(-det.fov_rad / 2, det.fov_rad / 2, 13)
                pts = np.column_stack([pose[0] + rng * np.cos(phi), pose[1] + rng * np.sin(phi),
                                       np.full(13, z)])
                origin = np.array([pose[0], pose[1], z])
                line(origin, pts[0], rgba)
                line(origin, pts[-1], rgba)
                for a, b in zip(pts[:-1], pts[1:], strict=True):
                    line(a, b, rgba)
        # Planned paths from now to t + T.
        paths = planned_paths(s.references, t_s, self._scenario.planner.horizon_s,
                              p.plan_samples)
        for i, path in enumerate(paths):
            pts = np.column_stack([path, np.full(len(path), 2 * z)])
            for a, b in zip(pts[:-1], pts[1:], strict=True):
                line(a, b, colours[i], 1.5 * line_px)
        # NBV goals: flat diamonds.
        if s.nbv_goals is not None:
            for i, goal in enumerate(np.asarray(s.nbv_goals, dtype=float).reshape(-1, 2)):
                solid(mujoco.mjtGeom.mjGEOM_BOX, (0.12, 0.12, 0.01), (*goal, 0.01),
                      _rot2(math.pi / 4), colours[min(i, len(colours) - 1)])
        # Tracks: 3-sigma ellipses (flat ellipsoids), their means, the assignment.
        yellow = np.array([*TRACK_COLOUR, 255], dtype=np.float32) / 255
        ell = yellow.copy()
        ell[3] = 0.35
        means = {}
        for tr in s.tracks:
            cov = np.asarray(tr.cov)[:2, :2]
            lam, vec = np.linalg.eigh(cov)
            half = 3.0 * np.sqrt(np.maximum(lam, 1e-8))
            ang = math.atan2(vec[1, 1], vec[0, 1])
            mean = np.asarray(tr.mean)[:2]
            means[tr.id] = mean
            solid(mujoco.mjtGeom.mjGEOM_ELLIPSOID, (half[1], half[0], 0.005), (*mean, 0.006),
                  _rot2(ang), ell)
            solid(mujoco.mjtGeom.mjGEOM_SPHERE, (0.05, 0.05, 0.05), (*mean, 0.05), eye, yellow)
        white = np.array([1.0, 1.0, 1.0, 0.7], dtype=np.float32)
        for r_i, tid in s.assignment.items():
            if tid in means and r_i < len(poses):
                line(np.array([*poses[r_i, :2], 0.05]), np.array([*means[tid], 0.05]), white)
        det_rgba = np.array([*DETECTION_COLOUR, 255], dtype=np.float32) / 255
        for d in s.detections:
            solid(mujoco.mjtGeom.mjGEOM_SPHERE, (0.06, 0.06, 0.06), (*d.xy_m, 0.06), eye,
                  det_rgba)

    def _draw_pip(self, img: np.ndarray, frame: np.ndarray) -> None:
        h, w = img.shape[:2]
        y0, x0 = self.params.height - h - 8, self._scene_w - w - 8
        frame[y0 - 2:y0 + h + 2, x0 - 2:x0 + w + 2] = 230
        frame[y0:y0 + h, x0:x0 + w] = img
        self._text.draw(frame, f"robot{self.params.pip_robot} camera", x0 + 4,
                        y0 + self._px + 2, self._px)

    def _overlay_scene(self, frame: np.ndarray, poses: np.ndarray, t_s: float) -> None:
        px, text = self._px, self._text
        if self.params.camera == "overhead":
            for i, uv in enumerate(self._to_px(poses[:, :2])):
                text.draw(frame, f"r{i}", int(uv[0] + 0.3 * self._px_per_m),
                          int(uv[1] - 0.3 * self._px_per_m), px, (255, 255, 255))
        else:
            text.draw(frame, f"{self.params.camera} camera", 10, 10 + px, px)
        label = f"t = {t_s:5.1f} s"
        size = int(1.2 * px)
        w_lab = text.bitmap(label, size)[0].shape[1]
        top = 8 if self.params.camera == "overhead" else 16 + px
        box = frame[top:top + int(1.6 * size), 6:14 + w_lab]
        box //= 3  # darken what is behind the label
        text.draw(frame, label, 10, top + int(1.2 * size), size)

    # -- the panel --------------------------------------------------------

    def _draw_panel(self, frame: np.ndarray, job: _FrameJob) -> None:
        """Copy the cached panel, then mark the robots, tracks and OIs on its heat map."""
        roles, poses = job.roles, job.poses
        key = (roles, job.heat[2])
        if self._panel_key != key:
            self._panel_cache = self._build_panel(roles, job.heat[0], job.heat[1])
            self._panel_key = key
        panel = frame[:, self._scene_w:]
        panel[:] = self._panel_cache
        if self._map_box is None:
            return
        x_map, y_map, side = self._map_box
        xmin, xmax, ymin, ymax = self._bounds

        def map_px(xy: np.ndarray) -> np.ndarray:
            xy = np.asarray(xy, dtype=float).reshape(-1, 2)
            return np.column_stack([x_map + (xy[:, 0] - xmin) / (xmax - xmin) * side,
                                    y_map + (ymax - xy[:, 1]) / (ymax - ymin) * side])

        dot = max(2.0, side / 90)
        for u, v in map_px(job.track_means):
            _disc(panel, u, v, dot, TRACK_COLOUR)
        for u, v in map_px(job.targets_xy):
            _disc(panel, u, v, 0.8 * dot, TRUE_OI_COLOUR)
        for i, (u, v) in enumerate(map_px(poses[:, :2])):
            _disc(panel, u, v, 1.3 * dot, role_colour(roles[i] if i < len(roles) else "", i),
                  ring=(255, 255, 255))

    def _build_panel(self, roles: tuple[str, ...], heat_img: np.ndarray | None,
                     heat_max: float) -> np.ndarray:
        """The panel without the moving markers: title, heat map, colour bar, legend."""
        pw, h, px = self._panel_w, self.params.height, self._px
        panel = np.empty((h, pw, 3), dtype=np.uint8)
        panel[:] = (26, 26, 30)
        pad = max(6, pw // 24)
        text = self._text
        y = pad + int(1.2 * px)
        s = self._scenario
        text.draw(panel, f"{s.name}  seed {s.seed}", pad, y, int(1.1 * px))
        y += int(0.6 * px)
        # Heat map with the robots (role colour), the tracks (yellow) and the true OIs (red),
        # as large as the legend below leaves room for.
        row = int(1.35 * px)
        legend_h = (5 + len(roles)) * row + int(0.5 * px)
        side = min(pw - 2 * pad, h - y - int(3.8 * px) - legend_h - pad)
        if heat_img is not None and side > 16:
            ny, nx = heat_img.shape[:2]
            rows = np.minimum((np.arange(side) * ny) // side, ny - 1)
            cols = np.minimum((np.arange(side) * nx) // side, nx - 1)
            top = y + int(0.9 * px)
            text.draw(panel, "untracked-OI belief", pad, top - int(0.3 * px), px)
            y_map = top
            panel[y_map:y_map + side, pad:pad + side] = heat_img[rows][:, cols]
            self._map_box = (pad, y_map, side)
            y = y_map + side + int(0.4 * px)
            # Colour bar with its scale.
            bar = HEAT_LUT[np.linspace(0, 255, side).astype(int)]
            panel[y:y + max(4, px // 2), pad:pad + side] = bar[None]
            y += max(4, px // 2) + int(1.1 * px)
            text.draw(panel, "0", pad, y, int(0.85 * px))
            label = f"{heat_max:.3g} m^-2"
            w_lab = text.bitmap(label, int(0.85 * px))[0].shape[1]
            text.draw(panel, label, pad + side - w_lab, y, int(0.85 * px))
            y += int(0.6 * px)
        # Legend: role colours, then each robot's role.
        y += int(1.3 * px)
        text.draw(panel, "roles", pad, y, px)
        for kind in ("exploring", "tracking", "fallback"):
            y += row
            _disc(panel, pad + px // 2, y - px // 3, px / 2.6, ROLE_COLOURS[kind])
            label = "tracking OI k" if kind == "tracking" else kind
            text.draw(panel, label, pad + int(1.3 * px), y, px)
        if any(roles):
            y += int(0.5 * px)
            for i, role in enumerate(roles):
                if y + row > h - pad:
                    break
                y += row
                colour = role_colour(role, i)
                _disc(panel, pad + px // 2, y - px // 3, px / 2.6, colour)
                shown = role if role_kind(role) != "other" else f"{role} (other)"
                text.draw(panel, f"r{i}: {shown}", pad + int(1.3 * px), y, px)
        return panel

    # -- finishing --------------------------------------------------------

    def _stop_thread(self) -> None:
        """Let the render thread finish its queued frames and close its GL context."""
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join()
            self._thread = None

    def _release(self) -> None:
        self._stop_thread()
        self._close_gl()
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def close(self) -> Path:
        """Finish encoding, close the renderer, move the video into place, write the JSON."""
        try:
            if self._encoder is None:
                raise VideoError("no frame was rendered (the episode never ticked)")
            self._stop_thread()
            self._raise_failure()
            self._encoder.finish()
        finally:
            self._release()
        os.replace(self._tmp, self._path)
        self.info.update({
            "video": self._path.name, "frames": self.frames,
            "fps": self.params.fps, "width": self.params.width, "height": self.params.height,
            "camera": self.params.camera, "duration_s": self.frames / self.params.fps,
            "render_s": round(self.render_s, 4),
            "render_thread": self.params.render_thread,
            "render_fps": round(self.frames / self.render_s, 2) if self.render_s > 0 else None,
            "software_rendering": is_software_renderer(self.info.get("gl_renderer", "")),
            "params": asdict(self.params),
        })
        write_json_atomic(self._info_path, self.info)
        return self._path

    def abort(self) -> None:
        """Stop the encoder, close the renderer and remove the partial video."""
        try:
            if self._failure is None:
                self._failure = VideoError("aborted")  # the render thread skips what is queued
            if self._encoder is not None:
                self._encoder.kill()
        finally:
            self._release()
            self._tmp.unlink(missing_ok=True)


def _fixed_camera(camera_id: int) -> mujoco.MjvCamera:
    """The model's camera ``camera_id``, as :meth:`mujoco.Renderer.update_scene` makes it."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = camera_id
    return cam


def read_video_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``video.json`` written beside a video."""
    return json.loads(Path(path).read_text())


__all__ = ["VideoError", "VideoParams", "VideoRecorder", "is_software_renderer",
           "describe_gl", "parse_camera", "parse_video_size", "probe_gl",
           "read_video_info"]
