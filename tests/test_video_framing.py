"""The overhead video shows the whole arena, and its labels sit on the bodies.

The expected pixels come from the framing the video promises, computed here
and not by the code under test: the walled arena plus a 0.25 m margin fills the
scene's height (or width), centred. MuJoCo renders the walls, robots and OIs;
the test finds them in the rendered frame by colour and compares with where
they must be, to within 2 px (about 0.05 m at 540 px for 12.7 m).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from jet_mj.episode import run_episode, spawn_rngs
from jet_mj.record.video import VideoError, VideoParams, VideoRecorder, probe_gl
from jet_mj.scenario import load_scenario, resolve

TOL_PX = 2.0
H, W = 540, 960  # the scene is the left H x H square; the panel fills the rest


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> dict:
    try:
        probe_gl()
    except VideoError as exc:
        pytest.skip(f"no OpenGL backend for off-screen rendering: {exc}")
    s = load_scenario("paper-multi", ["duration_s=0.1", 'planner.name="placeholder"'])
    s = resolve(s, spawn_rngs(s.seed)["scenario"])
    frames: list[np.ndarray] = []
    poses: list[np.ndarray] = []
    ois: list[np.ndarray] = []

    params = VideoParams(width=W, height=H, camera="overhead", progress=False)

    class Positions:  # the true positions at the tick that draws the first frame
        def on_tick(self, world, t_s: float) -> None:
            if not poses and t_s + 1e-6 >= 1.0 / params.fps:
                poses.append(np.array(world.robot_poses(), dtype=float))
                ois.append(np.array(world.target_positions(), dtype=float).reshape(-1, 2))

        def log_step(self, snapshot) -> None:
            pass

        def close(self) -> None:
            pass

        def abort(self) -> None:
            pass

    video = VideoRecorder(tmp_path_factory.mktemp("framing") / "v.mp4", s, params,
                          on_frame=lambda t, f: frames.append(f.copy()))
    # The positions recorder ticks before the video, so both see the same state.
    run_episode(s, recorders=[Positions(), video])
    video.close()
    xmin, xmax, ymin, ymax = s.arena.bounds
    margin = s.arena.wall_thickness_m + 0.25
    scene_w = video._scene_w
    extent = max(ymax - ymin + 2 * margin, (xmax - xmin + 2 * margin) * H / scene_w)
    ppm = H / extent
    cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)

    def expected_px(xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.column_stack([scene_w / 2 + (xy[:, 0] - cx) * ppm,
                                H / 2 - (xy[:, 1] - cy) * ppm])

    return {"frame": frames[0][:, :scene_w].astype(int), "scenario": s, "video": video,
            "poses": poses[0], "ois": ois[0], "px": expected_px, "ppm": ppm}


def _wall_band(line: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Indices in [lo, hi) of wall pixels (lit from above, the walls render white)."""
    lo, hi = max(lo, 0), min(hi, line.shape[0])
    white = np.all(line[lo:hi] >= 240, axis=-1)
    return lo + np.flatnonzero(white)


def test_the_four_walls_are_where_the_framing_puts_them(rendered: dict) -> None:
    frame, px, s = rendered["frame"], rendered["px"], rendered["scenario"]
    xmin, xmax, ymin, ymax = s.arena.bounds
    cu, cv = px([[0.5 * (xmin + xmax), 0.5 * (ymin + ymax)]])[0]
    row, col = frame[int(round(cv))], frame[:, int(round(cu))]
    window = 10  # px searched on each side of the expected wall
    (u_left, _), (u_right, _) = px([[xmin, 0.0], [xmax, 0.0]])
    (_, v_top), (_, v_bottom) = px([[0.0, ymax], [0.0, ymin]])
    for name, line, inner, side in (("x = xmin", row, u_left, -1), ("x = xmax", row, u_right, 1),
                                    ("y = ymax", col, v_top, -1), ("y = ymin", col, v_bottom, 1)):
        band = _wall_band(line, int(inner) - window, int(inner) + window)
        assert band.size, f"wall {name}: no wall pixels within {window} px of {inner:.1f}"
        # The wall's inner face: the band's edge towards the arena's centre.
        face = band.max() + 1 if side < 0 else band.min()
        assert abs(face - inner) <= TOL_PX, (name, face, inner)


def test_robots_and_ois_are_drawn_at_their_projected_positions(rendered: dict) -> None:
    frame, px = rendered["frame"], rendered["px"]
    # Robot deck (0.15 0.15 0.17) and the OI's red top (cap 1.0 0.35 0.25 inside the body's
    # rim 0.80 0.12 0.08), as the lights render them: red, not white, grey or yellow.
    deck = np.all(np.abs(frame - np.array([0x5d, 0x5d, 0x64])) <= 6, axis=-1)
    r, g, b = frame[..., 0], frame[..., 1], frame[..., 2]
    cap = (r > 200) & (r - b > 60) & (g < 215)
    for kind, mask, xy in (("robot", deck, rendered["poses"][:, :2]),
                           ("OI", cap, rendered["ois"])):
        for k, (u, v) in enumerate(px(xy)):
            r = int(0.3 * rendered["ppm"])  # a box that holds one body, not its neighbour
            u0, v0 = int(round(u)) - r, int(round(v)) - r
            box = mask[max(v0, 0):v0 + 2 * r + 1, max(u0, 0):u0 + 2 * r + 1]
            assert box.sum() >= 4, f"{kind} {k}: nothing drawn near ({u:.1f}, {v:.1f})"
            dv, du = ndimage.center_of_mass(box)
            found = np.array([max(u0, 0) + du, max(v0, 0) + dv])
            assert np.hypot(*(found - (u, v))) <= TOL_PX, (kind, k, found, (u, v))


def test_labels_project_through_the_camera_that_draws_the_bodies(rendered: dict) -> None:
    video, px = rendered["video"], rendered["px"]
    xy = np.array([[-6.0, -6.0], [6.0, 6.0], [0.0, 0.0], [2.5, -4.0]])
    np.testing.assert_allclose(video._to_px(xy), px(xy), atol=0.05)

