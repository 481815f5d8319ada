"""The video: a short clip rendered off-screen, decoded back and checked.

Rendering needs an OpenGL backend. The tests skip, naming the reason, only
when none works at all (EGL, OSMesa); if one works but not the one this
process chose (``MUJOCO_GL``), they fail and say which to set.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from jet_mj.cli import main
from jet_mj.episode import run_episode, spawn_rngs
from jet_mj.gl_backend import choose_gl_backend
from jet_mj.record import parse_camera, parse_video_size
from jet_mj.scenario import Scenario, load_scenario, resolve

_PROBE = "from jet_mj.record.video import probe_gl; print(probe_gl()['gl_renderer'])"


@pytest.fixture(scope="module")
def gl() -> dict[str, str]:
    """The GL strings of this process's backend, or a skip when no backend exists."""
    from jet_mj.record.video import VideoError, probe_gl

    try:
        return probe_gl()
    except VideoError as exc:
        here = os.environ.get("MUJOCO_GL", "")
        for backend in ("egl", "osmesa"):
            if backend == here:
                continue
            proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True,
                                  text=True, timeout=120, env={**os.environ, "MUJOCO_GL": backend})
            if proc.returncode == 0:
                pytest.fail(f"MUJOCO_GL={here!r} cannot render ({exc}) but MUJOCO_GL={backend} "
                            f"can ({proc.stdout.strip()}): set MUJOCO_GL={backend}")
        pytest.skip(f"no OpenGL backend for off-screen rendering (tried {here!r}, egl, "
                    f"osmesa): {exc}")


def short(duration_s: float, planner: str = "placeholder") -> Scenario:
    s = load_scenario("paper-multi", [f"duration_s={duration_s}", f'planner.name="{planner}"'])
    return resolve(s, spawn_rngs(s.seed)["scenario"])


def decode(path: Path) -> tuple[dict, list[np.ndarray]]:
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(b, dtype=np.uint8).reshape(h, w, 3) for b in reader]
    return meta, frames


def test_short_clip_has_duration_x_30_frames_the_size_and_moves(
        tmp_path: Path, gl: dict[str, str]) -> None:
    from jet_mj.record.video import VideoParams, VideoRecorder

    s = short(1.0)
    seen: list[float] = []
    video = VideoRecorder(tmp_path / "video.mp4", s,
                          VideoParams(width=320, height=240, progress=False),
                          on_frame=lambda t, f: seen.append(t))
    try:
        run_episode(s, recorders=[video])
    except BaseException:
        video.abort()
        raise
    video.close()
    meta, frames = decode(tmp_path / "video.mp4")
    assert meta["codec"].startswith("h264")
    assert tuple(meta["size"]) == (320, 240)
    assert len(frames) == 30 == round(s.duration_s * 30)
    np.testing.assert_allclose(seen, np.arange(1, 31) / 30)
    # The robots drive and the clock ticks: frames change over time.
    diffs = [np.abs(frames[k].astype(int) - frames[k - 10].astype(int)).mean()
             for k in (10, 20, 29)]
    assert min(diffs) > 0.05, diffs
    info = json.loads((tmp_path / "video.json").read_text())
    assert info["frames"] == 30 and info["gl_renderer"] == gl["gl_renderer"]
    assert info["gl_renderer"] and info["render_fps"] > 0
    assert info["params"]["heat_scale"] == "episode"
    assert info["heat_scale_top_m-2"] == pytest.approx(video.heat_top_m2) and video.heat_top_m2 > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["video.json", "video.mp4"]


def test_robot_camera_with_picture_in_picture(tmp_path: Path, gl: dict[str, str]) -> None:
    from jet_mj.record.video import VideoParams, VideoRecorder

    s = short(0.2)
    video = VideoRecorder(tmp_path / "v.mp4", s, VideoParams(
        width=320, height=240, camera="robot1", pip_robot=0, progress=False))
    run_episode(s, recorders=[video])
    video.close()
    _, frames = decode(tmp_path / "v.mp4")
    assert len(frames) == 6 and frames[0].shape == (240, 320, 3)


def test_coarse_floor_grid_renders_the_same_pixels(gl: dict[str, str]) -> None:
    """The floor's render grid (``FLOOR_GRID_SPACING_M``) is a speed setting only.

    Under the arena's directional light and headlight a 1 m grid gives the
    pixels of a 0.05 m one (the MJCF default, 80,000 quads on the arena floor,
    about half of a frame's time on llvmpipe). A point or spot light would
    make the grid show; this test is what would say so.
    """
    import mujoco

    from jet_mj.world import FLOOR_GRID_SPACING_M, World

    s = short(0.2)
    n, m = s.robots.count, s.targets.count
    poses = np.column_stack([np.linspace(-4, 4, n), np.linspace(-3, 3, n), np.linspace(0, 3, n)])
    oi = np.column_stack([np.linspace(-3, 3, m), np.full(m, 2.0), np.zeros((m, 2))])
    world = World.from_scenario(s, poses, oi)
    model = world.model
    floor = next(i for i in range(model.ngeom) if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE)
    assert model.geom_size[floor, 2] == FLOOR_GRID_SPACING_M == 1.0
    renderer = mujoco.Renderer(model, 240, 320)
    try:
        images = {}
        for spacing in (0.05, FLOOR_GRID_SPACING_M):
            model.geom_size[floor, 2] = spacing
            for camera in ("overhead", "robot0/camera"):
                renderer.update_scene(world.data, camera=camera)
                images[spacing, camera] = renderer.render().copy()
    finally:
        renderer.close()
    for camera in ("overhead", "robot0/camera"):
        assert images[0.05, camera].std() > 1.0  # a real image, not a blank buffer
        np.testing.assert_array_equal(images[0.05, camera], images[FLOOR_GRID_SPACING_M, camera])


@pytest.mark.parametrize("camera", ["overhead", "robot1"])
def test_render_thread_draws_the_same_frames_as_the_episode_thread(
        tmp_path: Path, gl: dict[str, str], camera: str) -> None:
    """The render thread only moves the rasterising; the pixels stay the same.

    Everything a frame shows is copied at its time, so a frame drawn two frames
    later in another thread is the frame drawn at once. Compared on the composed
    frames (before encoding), with a picture-in-picture, so both views run.
    """
    from jet_mj.record.video import VideoParams, VideoRecorder

    s = short(0.5)
    frames: dict[bool, list[np.ndarray]] = {}
    for threaded in (True, False):
        seen: list[np.ndarray] = []
        video = VideoRecorder(tmp_path / f"v{threaded}.mp4", s, VideoParams(
            width=320, height=240, camera=camera, pip_robot=0, progress=False,
            render_thread=threaded), on_frame=lambda t, f, seen=seen: seen.append(f.copy()))
        run_episode(s, recorders=[video])
        video.close()
        assert video.info["render_thread"] is threaded
        frames[threaded] = seen
    assert len(frames[True]) == len(frames[False]) == 15
    assert np.abs(frames[True][-1].astype(int) - frames[True][0].astype(int)).mean() > 0.05
    for k, (a, b) in enumerate(zip(frames[True], frames[False], strict=True)):
        np.testing.assert_array_equal(a, b, err_msg=f"frame {k}")


def test_frames_do_not_depend_on_what_the_scene_buffers_held(
        tmp_path: Path, gl: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> None:
    """The overlays drawn into a scene do not depend on what its buffer held.

    ``mjv_initGeom`` keeps a geom slot's ``objtype``, ``objid``, ``category``
    and ``segid`` from before (uninitialised memory in a new scene). Where
    ``objtype`` happens to read ``mjOBJ_GEOM``, ``mjr_render`` takes the geom's
    bounding radius as 0 when it orders the see-through geoms, and the
    overlapping fields of view blend in another order. Scene buffers whose
    every slot says ``mjOBJ_GEOM`` must give the frames of fresh ones.
    """
    import mujoco

    from jet_mj.record.video import VideoParams, VideoRecorder

    def frames() -> list[np.ndarray]:
        seen: list[np.ndarray] = []
        video = VideoRecorder(tmp_path / f"v{len(list(tmp_path.iterdir()))}.mp4", s,
                              VideoParams(width=320, height=240, progress=False,
                                          render_thread=False),
                              on_frame=lambda t, f: seen.append(f.copy()))
        run_episode(s, recorders=[video])
        video.close()
        return seen

    s = short(0.2)
    fresh = frames()
    make_scene = mujoco.MjvScene

    def held_scene(model: mujoco.MjModel, maxgeom: int) -> mujoco.MjvScene:
        scene = make_scene(model, maxgeom=maxgeom)
        for k in range(maxgeom):
            scene.geoms[k].objtype = mujoco.mjtObj.mjOBJ_GEOM.value
            scene.geoms[k].category = mujoco.mjtCatBit.mjCAT_STATIC.value
        return scene

    monkeypatch.setattr(mujoco, "MjvScene", held_scene)
    held = frames()
    assert len(fresh) == len(held) == 6
    for k, (a, b) in enumerate(zip(fresh, held, strict=True)):
        np.testing.assert_array_equal(a, b, err_msg=f"frame {k}")


def test_a_failure_in_the_render_thread_stops_the_episode(
        tmp_path: Path, gl: dict[str, str]) -> None:
    from jet_mj.record.video import VideoError, VideoParams, VideoRecorder

    s = short(1.0)
    drawn: list[float] = []

    def fail_at_the_fifth(t: float, frame: np.ndarray) -> None:
        drawn.append(t)
        if len(drawn) == 5:
            raise RuntimeError("disk full")

    video = VideoRecorder(tmp_path / "video.mp4", s, VideoParams(
        width=320, height=240, progress=False), on_frame=fail_at_the_fifth)
    with pytest.raises(VideoError, match="rendering failed: RuntimeError: disk full"):
        try:
            run_episode(s, recorders=[video])
        except BaseException:
            video.abort()
            raise
    assert len(drawn) == 5  # nothing is drawn after the failure
    assert list(tmp_path.iterdir()) == []


def test_abort_removes_the_partial_video(tmp_path: Path, gl: dict[str, str]) -> None:
    from jet_mj.record.video import VideoParams, VideoRecorder

    s = short(0.2)

    class Boom(Exception):
        pass

    class Fail:
        def log_step(self, snap: object) -> None:
            if snap.t_s > 0.05:
                raise Boom

        def on_tick(self, world: object, t_s: float) -> None:
            pass

    video = VideoRecorder(tmp_path / "video.mp4", s, VideoParams(width=320, height=240,
                                                                 progress=False))
    with pytest.raises(Boom):
        try:
            run_episode(s, recorders=[video, Fail()])
        except BaseException:
            video.abort()
            raise
    assert list(tmp_path.iterdir()) == []


def test_cli_video_writes_mp4_and_json(tmp_path: Path, gl: dict[str, str],
                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["run", "paper-multi", "--planner", "placeholder", "--duration", "0.4",
                 "--out", str(out), "--quiet", "--no-rerun", "--video",
                 "--video-size", "320x240"]) == 0
    err = capsys.readouterr().err
    assert "OpenGL renderer" in err and gl["gl_renderer"] in err
    _, frames = decode(out / "video.mp4")
    assert len(frames) == 12
    assert json.loads((out / "video.json").read_text())["gl_renderer"] == gl["gl_renderer"]


@pytest.mark.parametrize(("args", "needle"), [
    (["--video-size", "641x480"], "--video-size"),
    (["--video-size", "big"], "--video-size"),
    (["--video-camera", "robot9"], "--video-camera"),
    (["--video-camera", "sideways"], "--video-camera"),
    (["--video-pip", "7"], "--video-pip"),
    (["--video-heat-scale", "-1"], "--video-heat-scale"),
    (["--video-heat-scale", "peak"], "--video-heat-scale"),
])
def test_bad_video_options_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                  args: list[str], needle: str) -> None:
    code = main(["run", "paper-multi", "--duration", "0.1", "--out", str(tmp_path / "o"),
                 "--quiet", "--video", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0]


def test_parsers() -> None:
    assert parse_video_size("1280x720") == (1280, 720)
    assert parse_video_size("640X480") == (640, 480)
    for bad in ("1280", "0x0", "1281x720", "99999x720", "axb"):
        with pytest.raises(ValueError):
            parse_video_size(bad)
    assert parse_camera("overhead", 2) == "overhead"
    assert parse_camera("Robot1", 2) == "robot1"
    with pytest.raises(ValueError, match="robotK"):
        parse_camera("robot2", 2)


def test_gl_backend_choice_respects_the_user_and_displays() -> None:
    assert choose_gl_backend({"MUJOCO_GL": "osmesa"}) == "osmesa"
    if sys.platform.startswith("linux"):
        env: dict[str, str] = {"DISPLAY": ":0"}
        assert choose_gl_backend(env) == "" and "MUJOCO_GL" not in env
        env = {}
        chosen = choose_gl_backend(env)
        assert chosen in ("egl", "osmesa") and env["MUJOCO_GL"] == chosen


def test_gl_backend_not_strict_leaves_mujoco_gl_unset_without_a_backend() -> None:
    probes = dict(platform="linux", egl_has_device=lambda: False,
                  osmesa_available=lambda: False)
    env: dict[str, str] = {}
    assert choose_gl_backend(env, strict=False, **probes) == "" and "MUJOCO_GL" not in env
    assert choose_gl_backend(env, **probes) == "egl" and env["MUJOCO_GL"] == "egl"


# ---------------------------------------------------------------------------
# The side panel and its legend (numpy only: no OpenGL needed)
# ---------------------------------------------------------------------------


def test_panel_legend_shows_each_role_kind_and_every_glyph() -> None:
    from jet_mj.record import ROLE_COLOURS, ROLE_DESCRIPTIONS
    from jet_mj.record.raster import TextRenderer
    from jet_mj.record.video_panel import SidePanel, panel_legend

    roles = ("exploring", "tracking 3", "pursuit 4", "failed", "placeholder")
    legend = panel_legend(roles)
    assert legend.role_kinds == ("exploring", "tracking", "pursuit", "failed", "other")
    labels = legend.labels()
    assert [f"r{i}" for i in range(5)] == [name for name, _, _ in legend.robots]
    for shown in ("r1  tracking track 3", "r2  pursuit track 4", "r3  failed",
                  "r4  placeholder"):
        assert shown in labels, shown
    assert not any("OI k" in lab for lab in labels)  # the real roles, not a placeholder
    for mark in ("true OI", "track: mean, 3σ ellipse", "detection (this step)",
                 "assignment robot → track", "planned path (rest of horizon)", "field of view",
                 "NBV goal"):
        assert mark in labels, mark
    # JET's three kinds are always in the key; planners without NBV goals draw none.
    plain = panel_legend(("exploring",) * 3, has_nbv=False)
    assert plain.role_kinds == ("exploring", "tracking", "pursuit")
    assert "NBV goal" not in plain.labels()
    # Drawn: every role kind of the key and each robot's role colour appear in the panel.
    panel = SidePanel(560, 720, 17, "paper-multi  seed 0", (-6.0, 6.0, -6.0, 6.0), TextRenderer())
    img = panel.static(roles, np.zeros((48, 48, 3), dtype=np.uint8), 0.04, False, "scale", 1,
                       True)
    assert panel.legend == legend and panel.map_box is not None
    for kind in legend.role_kinds:
        assert np.all(img == ROLE_COLOURS[kind], axis=-1).sum() > 20, kind
    assert ROLE_DESCRIPTIONS["pursuit"] == "pursuit (hybrid)"


def test_heat_scale_is_fixed_per_episode_by_default_and_follows_the_option() -> None:
    from jet_mj.record import parse_heat_scale
    from jet_mj.record.video_panel import EPISODE_HEADROOM, HeatScale

    peaks = [0.0, 0.01, 0.05, 0.02, 0.2]
    episode = HeatScale()
    assert [episode.top(p) for p in peaks] == [0.0] + [EPISODE_HEADROOM * 0.01] * 4
    assert episode.fixed_top == EPISODE_HEADROOM * 0.01
    assert [HeatScale("frame").top(p) for p in peaks] == peaks
    assert HeatScale("frame").fixed_top is None
    assert [HeatScale(0.03).top(p) for p in peaks] == [0.03] * 5
    assert parse_heat_scale(" Frame ") == "frame" and parse_heat_scale("0.5") == 0.5
    for bad in ("peak", "-1", "0", "inf", "nan", True):
        with pytest.raises(ValueError):
            parse_heat_scale(bad)


@pytest.mark.parametrize(("heat_scale", "expect"), [
    ("episode", "fixed"), ("frame", "peaks"), (0.05, "number")])
def test_recorder_heat_scale_over_an_episode(tmp_path: Path, heat_scale: str | float,
                                             expect: str) -> None:
    """The recorder's colour-scale top, refreshed at every step, as the belief sharpens.

    Only :meth:`VideoRecorder.log_step` runs (it makes the heat maps), so no
    OpenGL context is needed.
    """
    from jet_mj.gaussians import GaussianMixture
    from jet_mj.record import HeatmapGrid, belief_heatmap
    from jet_mj.record.snapshot import StepSnapshot
    from jet_mj.record.video import VideoParams, VideoRecorder
    from jet_mj.record.video_panel import EPISODE_HEADROOM

    s = short(1.0)
    video = VideoRecorder(tmp_path / "video.mp4", s,
                          VideoParams(heatmap_every=1, heat_scale=heat_scale, progress=False),
                          announce=False)
    n = s.robots.count
    tops, peaks = [], []
    grid = HeatmapGrid.over(s.arena.bounds, 0.25)
    for k, sd in enumerate((2.0, 1.0, 0.5, 0.25)):  # the belief concentrates
        mix = GaussianMixture([1.0], [[1.0, 1.0]], [sd ** 2 * np.eye(2)])
        snap = StepSnapshot(
            t_s=0.1 * k, robot_poses_true=np.zeros((n, 3)), robot_poses_est=np.zeros((n, 3)),
            robot_covs=np.tile(np.eye(3), (n, 1, 1)), target_states_true=np.zeros((0, 4)),
            tracks=(), untracked=mix, untracked_scale=3.0, expected_untracked=3.0,
            references=(), roles=("exploring",) * n, nbv_goals=None, assignment={},
            detections=(), tracking_error_m=np.zeros(n))
        video.log_step(snap)
        tops.append(video.heat_top_m2)
        peaks.append(float(belief_heatmap(mix, 3.0, grid).max()))
    video.abort()
    assert list(tmp_path.iterdir()) == []
    assert peaks[-1] > 10 * peaks[0]
    if expect == "fixed":
        assert tops == [pytest.approx(EPISODE_HEADROOM * peaks[0])] * 4
    elif expect == "peaks":
        assert tops == pytest.approx(peaks)
    else:
        assert tops == [0.05] * 4
    with pytest.raises(ValueError, match="VideoParams.heat_scale"):
        VideoParams(heat_scale="auto")
