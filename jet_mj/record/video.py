"""Off-screen video of an episode (``DIR/video.mp4``, H.264).

Frames are rendered at ``fps`` frames per second of *simulated* time, at the
first control tick at or after each frame time, through MuJoCo's
:class:`mujoco.Renderer` (EGL, OSMesa or GLFW: whatever ``MUJOCO_GL`` chose
before MuJoCo was imported, see :func:`jet_mj.gl_backend.choose_gl_backend`,
called here before MuJoCo is imported).

Each frame is the 3-D scene plus, drawn into it as user geoms
(:mod:`jet_mj.record.video_scene`), the planned paths, the NBV goals, the
fields of view, the tracks' 3-sigma ellipses, the robot-to-track assignment
and this step's detections; beside it a panel (:mod:`jet_mj.record.video_panel`,
composed with numpy, text rasterised by :mod:`jet_mj.record.raster`) shows the
untracked-OI belief heat map on a colour scale fixed for the episode
(``VideoParams.heat_scale``) and a legend of every glyph and each robot's role.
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
(the one bundled with ``imageio-ffmpeg``, :mod:`jet_mj.record.video_encoder`),
which encodes in parallel; the OpenGL side is :mod:`jet_mj.record.video_gl`. The
file is written under a temporary name and renamed by :meth:`VideoRecorder.close`;
:meth:`VideoRecorder.abort` kills the encoder and removes it. ``close`` also
writes ``video.json`` next to the video: the ``GL_RENDERER`` string (so it
is clear whether a GPU or llvmpipe drew the frames), the frame count and the
measured render rate.
"""

from __future__ import annotations

import json
import math
import os
import queue
import sys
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
    HeatmapGrid,
    belief_heatmap,
    colourise,
    parse_camera,
    parse_heat_scale,
    parse_video_size,
)
from jet_mj.record.overhead_camera import (  # noqa: E402
    OrthoProjection,
    fit_overhead_camera,
)
from jet_mj.record.raster import TextRenderer, darken  # noqa: E402
from jet_mj.record.snapshot import StepSnapshot  # noqa: E402
from jet_mj.record.video_encoder import Encoder, VideoError  # noqa: E402
from jet_mj.record.video_gl import (  # noqa: E402
    OffscreenView,
    describe_gl,
    fixed_camera,
    gl_strings,
    is_software_renderer,
    probe_gl,
)
from jet_mj.record.video_panel import (  # noqa: E402
    EPISODE_HEADROOM,
    HeatScale,
    PanelMarks,
    SidePanel,
)
from jet_mj.record.video_scene import SceneOverlays  # noqa: E402
from jet_mj.scenario import Scenario  # noqa: E402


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
    heat_scale : top of the heat map's colour scale: ``"episode"`` (the
        default) fixes it once, at the first heat map, to
        :data:`~jet_mj.record.video_panel.EPISODE_HEADROOM` times that map's
        peak (the prior's, at t = 0); ``"frame"`` takes each map's own peak
        (the colours then show relative density only); a number fixes it at
        that density, m^-2. Denser cells show at the top colour and the
        colour bar's label reads ``≥``.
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
    heat_scale: str | float = "episode"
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
        try:
            scale = parse_heat_scale(self.heat_scale)
        except ValueError as exc:
            raise ValueError(f"VideoParams.heat_scale = {exc}") from None
        object.__setattr__(self, "heat_scale", scale)  # normalised ("Episode" -> "episode")
        if self.heatmap_every < 1 or self.plan_samples < 2 or not self.heatmap_cell_m > 0:
            raise ValueError("VideoParams: heatmap_every >= 1, plan_samples >= 2 and "
                             "heatmap_cell_m > 0 are required")


@dataclass(frozen=True)
class _FrameJob:
    """What one frame shows, copied at its time in the episode's thread."""

    t_frame: float
    t_s: float
    scenes: tuple[mujoco.MjvScene, mujoco.MjvScene | None]  # main view, picture-in-picture
    poses: np.ndarray
    targets_xy: np.ndarray
    track_means: np.ndarray  # (k, 2)
    track_covs: np.ndarray  # (k, 2, 2)
    roles: tuple[str, ...]
    heat: tuple[np.ndarray | None, float, bool, int]  # image, scale top, saturated, version
    has_nbv: bool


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
        self._overlays = SceneOverlays(scenario, p.height, p.plan_samples)

        # Layout: the scene on the left, the panel on the right.
        w, h = p.width, p.height
        self._panel_w = w - h if w - h >= 0.2 * w else int(round(0.3 * w)) // 2 * 2
        self._scene_w = w - self._panel_w
        self._px = max(9, int(round(h / 42)))  # body text size, pixels
        self._frame = np.zeros((h, w, 3), dtype=np.uint8)
        self._text = TextRenderer()
        self._panel = SidePanel(self._panel_w, h, self._px,
                                f"{scenario.name}  seed {scenario.seed}", self._bounds,
                                self._text)
        self._heat_scale = HeatScale(p.heat_scale)

        self._model: mujoco.MjModel | None = None
        self._option = mujoco.MjvOption()
        self._view: OffscreenView | None = None  # owned by the thread that renders
        self._pip: OffscreenView | None = None
        self._encoder: Encoder | None = None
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
        self._heat_top = 0.0  # m^-2, the colour scale's top
        self._heat_saturated = False  # some cell is denser than the top
        self._heat_version = 0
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
            self._camera = fixed_camera(int(world.camera_ids[int(p.camera[5:])]))
        if p.pip_robot is not None:
            self._pip_camera = fixed_camera(int(world.camera_ids[p.pip_robot]))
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
        self._encoder = Encoder(self._tmp, p.width, p.height, p.fps, p.crf, p.preset)
        if p.progress:
            from tqdm import tqdm

            self._bar = tqdm(total=self.n_frames_expected, unit="frame", desc="video",
                             file=sys.stderr, position=1, leave=False, mininterval=0.5)

    def _open_gl(self, model: mujoco.MjModel) -> None:
        """Create the off-screen views in the calling thread (which then renders)."""
        p = self.params
        try:
            self._view = OffscreenView(model, p.height, self._scene_w)
            self.info = {"mujoco_gl": os.environ.get("MUJOCO_GL", ""), **gl_strings()}
            if p.pip_robot is not None:
                self._pip = OffscreenView(model, p.height // 3 // 2 * 2,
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
            peak = float(dens.max())
            self._heat_top = self._heat_scale.top(peak)
            self._heat_saturated = peak > self._heat_top * (1 + 1e-6)
            self._heat_img = colourise(dens[::-1], self._heat_top)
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
        self._overlays.add(scene, self._snap, poses, world.time_s)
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
            track_covs=np.array([np.asarray(tr.cov, dtype=float)[:2, :2] for tr in tracks],
                                dtype=float).reshape(-1, 2, 2),
            roles=tuple(snap.roles) if snap is not None else ("",) * self._n,
            heat=(self._heat_img, self._heat_top, self._heat_saturated, self._heat_version),
            has_nbv=snap is not None and snap.nbv_goals is not None)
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
    def heat_top_m2(self) -> float:
        """Top of the heat map's colour scale at the last refresh, m^-2 (0 before one)."""
        return self._heat_top

    @property
    def render_s(self) -> float:
        """Time spent building, rendering and composing frames (both threads), s."""
        return self._prepare_s + self._compose_s

    # -- the scene --------------------------------------------------------

    def _draw_pip(self, img: np.ndarray, frame: np.ndarray) -> None:
        h, w = img.shape[:2]
        y0, x0 = self.params.height - h - 8, self._scene_w - w - 8
        frame[y0 - 2:y0 + h + 2, x0 - 2:x0 + w + 2] = 230
        frame[y0:y0 + h, x0:x0 + w] = img
        self._text.draw(frame, f"robot{self.params.pip_robot} camera", x0 + 4,
                        y0 + self._px + 2, self._px)

    def _overlay_scene(self, frame: np.ndarray, poses: np.ndarray, t_s: float) -> None:
        """Stamp the clock and, overhead, each robot's label ``rK`` beside it."""
        px, text = self._px, self._text
        label = f"t = {t_s:5.1f} s"
        size = int(1.2 * px)
        w_lab = text.width(label, size)
        top = 8 if self.params.camera == "overhead" else 16 + px
        clock = (6, top, 14 + w_lab, top + int(1.6 * size))
        if self.params.camera == "overhead":
            off = 0.3 * self._px_per_m
            for i, (u, v) in enumerate(self._to_px(poses[:, :2])):
                name = f"r{i}"
                w = text.width(name, px)
                x, base = int(u + off), int(v - off)  # up and right of the robot
                if x + w > self._scene_w - 2:
                    x = int(u - off) - w
                if base - px < 2 or (x < clock[2] and base - px < clock[3]):
                    base = int(v + off) + px  # below it: off the top or under the clock
                text.draw(frame, name, x, base, px, (255, 255, 255))
        else:
            text.draw(frame, f"{self.params.camera} camera", 10, 10 + px, px)
        darken(frame, *clock)  # what is behind the clock
        text.draw(frame, label, 10, top + int(1.2 * size), size)

    # -- the panel --------------------------------------------------------

    def _draw_panel(self, frame: np.ndarray, job: _FrameJob) -> None:
        """Copy the panel's static part, then mark the robots, tracks and OIs on its heat map."""
        img, top, saturated, version = job.heat
        panel = frame[:, self._scene_w:]
        panel[:] = self._panel.static(job.roles, img, top, saturated, self._heat_scale.caption(),
                                      version, job.has_nbv)
        self._panel.draw_marks(panel, PanelMarks(
            poses=job.poses, roles=job.roles, targets_xy=job.targets_xy,
            track_means=job.track_means, track_covs=job.track_covs))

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
            "heat_scale_top_m-2": self._heat_scale.fixed_top,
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


def read_video_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``video.json`` written beside a video."""
    return json.loads(Path(path).read_text())


__all__ = ["EPISODE_HEADROOM", "HeatScale", "VideoError", "VideoParams", "VideoRecorder",
           "describe_gl", "is_software_renderer", "parse_camera", "parse_heat_scale",
           "parse_video_size", "probe_gl", "read_video_info"]
