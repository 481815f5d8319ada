"""The Rerun recording, read back with Rerun's own tooling (SDK reader and ``rerun rrd``).

Synthetic snapshots cover every entity (tracks, assignment, detections, NBV
goals, planner stats) without physics; one short CLI run checks the wiring.
The ``rerun`` CLI runs with ``CI=1``: Rerun's analytics are off on CI
(``re_analytics`` checks ``CI``; there is no ``RERUN_ANALYTICS`` variable),
and setting it only for the subprocess keeps Hypothesis' profile unchanged.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from controllers import Reference
from jet_mj.cli import main
from jet_mj.gaussians import GaussianMixture
from jet_mj.planning.base import TrackInfo
from jet_mj.record import ellipse_polylines
from jet_mj.record.rerun_log import RerunParams, RerunRecorder, step_entity_paths
from jet_mj.record.rerun_view import (
    LabelStyle,
    clip_polylines,
    place_labels,
    planner_unit,
    top_components,
)
from jet_mj.record.snapshot import DetectionRecord, StepSnapshot
from jet_mj.scenario import Scenario, scenario_from_dict

N_ROBOTS, N_STEPS = 3, 12


def small_scenario() -> Scenario:
    return scenario_from_dict({
        "name": "tiny", "duration_s": 1.2, "arena": {"size_m": [8.0, 6.0]},
        "obstacles": [{"center_m": [2.0, 1.0], "half_size_m": [0.4, 0.3]}],
        "robots": {"count": N_ROBOTS,
                   "poses": [[-2.0, -1.0, 0.0], [0.0, -1.0, 0.5], [-2.0, 1.5, -1.0]]},
        "targets": {"count": 2, "states": [[1.0, -2.0, 0.2, 0.0], [-1.0, 2.0, 0.0, -0.2]]},
        "planner": {"horizon_s": 0.5},
    })


def snapshots(s: Scenario, n_steps: int = N_STEPS) -> list[StepSnapshot]:
    """Steps with every kind of content: tracks from step 3, detections, stats."""
    rng = np.random.default_rng(1)
    poses0 = np.asarray(s.robots.poses, dtype=float)
    t_ref = np.arange(0.0, 5.0, 0.1)
    refs = tuple(Reference(times_s=t_ref, states=np.column_stack([
        p[0] + 0.3 * t_ref, p[1] + 0.1 * t_ref, np.full_like(t_ref, p[2]),
        np.full_like(t_ref, 0.3), np.zeros_like(t_ref)])) for p in poses0)
    mixture = GaussianMixture([0.6, 0.4], [[1.0, 1.0], [-2.0, -1.5]],
                              [np.diag([1.0, 0.5]), np.diag([0.4, 0.8])])
    out = []
    for k in range(n_steps):
        t = 0.1 * k
        poses = poses0 + [0.3 * t, 0.1 * t, 0.0]
        targets = np.array(s.targets.states, dtype=float) + t * np.array(
            [[0.2, 0.0, 0.0, 0.0], [0.0, -0.2, 0.0, 0.0]])
        tracks = (TrackInfo(id=7, mean=targets[0] + 0.05, cov=0.04 * np.eye(4)),) if k >= 3 else ()
        dets = (DetectionRecord(robot=1, xy_m=targets[0, :2] + 0.02, source=0),) if k % 2 else ()
        stats = {"nbv_ms": 12.5 + k, "path_ms": [1.0, 2.0, 3.0], "solver_failures": k // 4,
                 "solver_status": "Solve_Succeeded" if k < 6 else "Infeasible",
                 "stage": {"assign_ms": 0.5}}
        out.append(StepSnapshot(
            t_s=t, robot_poses_true=poses, robot_poses_est=poses + rng.normal(0, 0.01, poses.shape),
            robot_covs=np.tile(np.diag([1e-3, 2e-3, 1e-4]), (N_ROBOTS, 1, 1)),
            target_states_true=targets, tracks=tracks, untracked=mixture, untracked_scale=1.1,
            expected_untracked=2.0 - 0.5 * bool(tracks), references=refs,
            roles=("exploring", "tracking 7" if tracks else "exploring", "fallback"),
            nbv_goals=poses0[:, :2] + (1.0 if k >= 3 else 0.5), assignment={1: 7} if tracks else {},
            detections=dets, tracking_error_m=np.full(N_ROBOTS, 0.02), stats=stats))
    return out


def write_recording(path: Path, params: RerunParams | None = None) -> Path:
    s = small_scenario()
    rec = RerunRecorder(path, s, params or RerunParams(heatmap_every=5, flush_every=5),
                        scenario_toml="name = 'tiny'\n")
    for snap in snapshots(s):
        rec.log_step(snap)
    return rec.close()


def rerun_cli() -> list[str]:
    exe = Path(sys.executable).with_name("rerun")
    found = str(exe) if exe.exists() else shutil.which("rerun")
    assert found, "the `rerun` CLI (part of rerun-sdk) is not installed"
    return [found]


def run_rerun(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "CI": "1"}  # Rerun's analytics are off on CI
    return subprocess.run([*rerun_cli(), *args], capture_output=True, text=True, env=env,
                          timeout=120)


def chunks(path: Path) -> list:
    return list(rr.chunk.RrdReader(path).stream())


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_recording(tmp_path_factory.mktemp("rrd") / "recording.rrd")


def test_rrd_verify_accepts_the_recording(recording: Path) -> None:
    proc = run_rerun("rrd", "verify", str(recording))
    assert proc.returncode == 0, proc.stderr
    assert not list(recording.parent.glob(".*.tmp"))


def test_expected_entity_paths_exist(recording: Path) -> None:
    temporal = {c.entity_path for c in chunks(recording) if not c.is_static}
    static = {c.entity_path for c in chunks(recording) if c.is_static}
    expected = {"/" + p for p in step_entity_paths()} | {
        "/world/robots/nbv", "/world/belief/heatmap", "/world/belief/components",
        "/plots/localization/cov_norm_m2", "/plots/tracks/cov_norm_m2/track7",
        "/plots/controller/tracking_error_m", "/plots/detection/count",
        "/plots/detection/assigned_seen", "/plots/detection/predicted_at_horizon",
        "/plots/detection/realised_at_horizon", "/plots/belief/components",
        "/plots/belief/components_total", "/plots/belief/expected_untracked",
        "/plots/planner/ms/nbv_ms", "/plots/planner/ms/path_ms",
        "/plots/planner/count/solver_failures", "/plots/planner/ms/stage/assign_ms",
        "/log/planner", "/world/labels", "/legend"}
    assert expected <= temporal, sorted(expected - temporal)
    assert {"/world", "/world/arena", "/world/obstacles", "/meta/scenario"} <= static
    # The arena is static only: logged once, never on the timeline.
    assert "/world/arena" not in temporal


def test_one_pose_row_per_robot_per_step(recording: Path) -> None:
    rows, instances = Counter(), Counter()
    for c in chunks(recording):
        if c.is_static or c.entity_path not in ("/world/robots/estimated", "/world/robots/true"):
            continue
        batch = c.to_record_batch()
        rows[c.entity_path] += batch.num_rows
        lengths = batch.column("Points2D:positions").value_lengths().to_pylist()
        assert set(lengths) == {N_ROBOTS}
        instances[c.entity_path] += sum(lengths)
        times = batch.column("sim_time").cast("int64").to_numpy()
        assert np.all(np.diff(times) > 0)
    for path in ("/world/robots/estimated", "/world/robots/true"):
        assert rows[path] == N_STEPS
        assert instances[path] == N_STEPS * N_ROBOTS


def test_heatmap_is_registered_to_the_arena(recording: Path) -> None:
    transform = image_format = None
    n_images = 0
    for c in chunks(recording):
        if c.entity_path != "/world/belief/heatmap":
            continue
        batch = c.to_record_batch()
        if c.is_static:
            transform = (np.array(batch.column("Transform3D:translation")[0].values.to_pylist()),
                         np.array(batch.column("Transform3D:mat3x3")[0].values.to_pylist()))
        else:
            n_images += batch.num_rows
            image_format = batch.column("Image:format")[0].values[0].as_py()
    assert n_images == math.ceil(N_STEPS / 5)
    assert transform is not None and image_format is not None
    (translation,), (mat,) = transform[0], transform[1]
    m = np.asarray(mat, dtype=float).reshape(3, 3, order="F")  # Rerun stores column-major
    corners = [translation[:2] + m[:2, :2] @ np.array([u, v])
               for u in (0, image_format["width"]) for v in (0, image_format["height"])]
    corners = np.array(corners)
    xmin, xmax, ymin, ymax = small_scenario().arena.bounds
    np.testing.assert_allclose([corners[:, 0].min(), corners[:, 0].max(),
                                corners[:, 1].min(), corners[:, 1].max()],
                               [xmin, xmax, ymin, ymax], atol=1e-6)


def test_horizon_detection_predicted_and_realised(recording: Path) -> None:
    # The NBV goals change at step 3 (t = 0.3 s, track 7 assigned to robot 1), so one
    # horizon ends at 0.3 + T = 0.8 s; robot 1 sees nothing at that (even) step.
    values = {}
    for c in chunks(recording):
        if c.entity_path.startswith("/plots/detection/") and "horizon" in c.entity_path:
            batch = c.to_record_batch()
            t = batch.column("sim_time").cast("int64").to_numpy() / 1e9
            v = [x.as_py() for x in batch.column("Scalars:scalars")]
            values[c.entity_path.rsplit("/", 1)[1]] = (t.tolist(), v)
    (t_pred, (p_pred,)), (t_real, (p_real,)) = (values["predicted_at_horizon"],
                                                values["realised_at_horizon"])
    assert t_pred == t_real == pytest.approx([0.8])
    assert 0.0 < p_pred[0] <= 1.0 and p_real == [0.0]


def test_text_stats_are_logged_when_they_change(recording: Path) -> None:
    n_rows = sum(c.num_rows for c in chunks(recording)
                 if c.entity_path == "/log/planner" and not c.is_static)
    assert n_rows == 2  # "Solve_Succeeded" at step 0, "Infeasible" at step 6


def test_rrd_print_lists_the_entities_and_a_blueprint_ships(recording: Path) -> None:
    proc = run_rerun("rrd", "print", str(recording))
    assert proc.returncode == 0, proc.stderr
    for path in ("/world/robots/estimated", "/world/belief/heatmap", "/plots/planner/ms/nbv_ms"):
        assert path in proc.stdout
    assert rr.chunk.RrdReader(recording).blueprints(), "no default blueprint in the file"


def test_abort_leaves_nothing(tmp_path: Path) -> None:
    s = small_scenario()
    rec = RerunRecorder(tmp_path / "recording.rrd", s)
    rec.log_step(snapshots(s, 1)[0])
    rec.abort()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad", [{"heatmap_every": 0}, {"flush_every": 0},
                                 {"plan_samples": 1}, {"heatmap_cell_m": -1.0},
                                 {"belief_components_shown": -1},
                                 {"belief_components_shown": 2.5}])
def test_params_are_validated(bad: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        RerunParams(**bad)


def test_cli_writes_the_recording_by_default_and_spawn_degrades(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "run"
    assert main(["run", "paper-multi", "--planner", "placeholder", "--duration", "0.5",
                 "--out", str(out), "--quiet", "--rerun-spawn"]) == 0
    err = capsys.readouterr().err
    if sys.platform.startswith("linux"):
        assert "--rerun-spawn" in err
    assert (out / "recording.rrd").stat().st_size > 0
    assert (out / "trajectory.npz").stat().st_size > 0
    rows = sum(c.num_rows for c in chunks(out / "recording.rrd")
               if c.entity_path == "/world/robots/true" and not c.is_static)
    assert rows == 5  # 0.5 s at dt = 0.1 s


def _strips(recording: Path, path: str) -> list[list[np.ndarray]]:
    """Each temporal row of a LineStrips2D entity: its strips, (q, 2) arrays."""
    rows = []
    for c in chunks(recording):
        if c.entity_path != path or c.is_static:
            continue
        for row in c.to_record_batch().column("LineStrips2D:strips").to_pylist():
            rows.append([np.array(strip, dtype=float).reshape(-1, 2) for strip in row or []])
    return rows


def test_belief_components_are_the_heaviest_and_stay_inside_the_walls(tmp_path: Path) -> None:
    xmin, xmax, ymin, ymax = small_scenario().arena.bounds
    one = write_recording(tmp_path / "one.rrd",
                          RerunParams(heatmap_every=5, flush_every=5, belief_components_shown=1))
    for row in _strips(one, "/world/belief/components"):
        pts = np.vstack(row)
        assert pts[:, 0].min() >= xmin - 1e-9 and pts[:, 0].max() <= xmax + 1e-9
        assert pts[:, 1].min() >= ymin - 1e-9 and pts[:, 1].max() <= ymax + 1e-9
        # Only the 0.6 component at (1, 1) (its 2-sigma ellipse lies inside the arena).
        assert len(row) == 1 and np.allclose(pts[:-1].mean(axis=0), [1.0, 1.0], atol=1e-6)
    # Both components (the default shows up to 16): the second one's 2-sigma ellipse
    # crosses the wall y = ymin and is cut there.
    rows = _strips(write_recording(tmp_path / "all.rrd"), "/world/belief/components")
    assert rows and all(len(row) == 2 for row in rows)
    for row in rows:
        pts = np.vstack(row)
        assert pts[:, 1].min() == pytest.approx(ymin) and pts[:, 1].max() <= ymax
        assert xmin <= pts[:, 0].min() and pts[:, 0].max() <= xmax
    none = write_recording(tmp_path / "none.rrd",
                           RerunParams(heatmap_every=5, flush_every=5, belief_components_shown=0))
    assert all(row == [] for row in _strips(none, "/world/belief/components"))


def test_top_components_keep_the_heaviest_first() -> None:
    w = np.array([0.1, 0.5, 0.2, 0.5])
    mu, cov = np.arange(8.0).reshape(4, 2), np.tile(np.eye(2), (4, 1, 1))
    kept_w, kept_mu, _ = top_components(w, mu, cov, 3)
    assert kept_w.tolist() == [0.5, 0.5, 0.2]
    assert kept_mu[:, 0].tolist() == [2.0, 6.0, 4.0]  # ties: the lower index first
    assert len(top_components(w, mu, cov, 0)[0]) == 0


def test_clip_polylines_cuts_an_ellipse_at_the_walls() -> None:
    bounds = (-1.0, 1.0, -1.0, 1.0)
    inside = ellipse_polylines(np.zeros((1, 2)), np.eye(2)[None] * 0.01, 2.0)
    pieces, owner = clip_polylines(inside, bounds)
    assert len(pieces) == 1 and owner.tolist() == [0]
    np.testing.assert_allclose(pieces[0], inside[0], atol=1e-12)
    # A circle of radius 1 about (1, 0): the part left of x = 1, one piece (joined across
    # the polyline's start, which lies outside on the right), ending on the wall.
    circle = ellipse_polylines(np.array([[1.0, 0.0]]), np.eye(2)[None], 1.0, n_points=65)
    pieces, owner = clip_polylines(circle, bounds)
    assert len(pieces) == 1
    piece = pieces[0]
    assert piece[:, 0].max() <= 1.0 + 1e-12 and piece[:, 1].min() >= -1.0 - 1e-12
    np.testing.assert_allclose([piece[0, 0], piece[-1, 0]], [1.0, 1.0])
    # A circle outside the rectangle leaves nothing.
    far = ellipse_polylines(np.array([[5.0, 5.0]]), np.eye(2)[None], 1.0)
    assert clip_polylines(far, bounds)[0] == []
    # Starting inside and crossing a wall twice: one piece, the start and end joined.
    right = ellipse_polylines(np.array([[0.5, 0.0]]), np.eye(2)[None] * 0.36, 1.0, n_points=65)
    right = np.roll(right[:, :-1], 32, axis=1)  # start at the leftmost point, inside
    right = np.concatenate([right, right[:, :1]], axis=1)
    pieces, _ = clip_polylines(right, bounds)
    assert len(pieces) == 1 and pieces[0][:, 0].max() <= 1.0 + 1e-12


def _boxes(xy: np.ndarray, texts: list[str], style: LabelStyle) -> np.ndarray:
    m = 1.0 / style.px_per_m
    centre = xy - (0.0, style.drop_px * m)
    half_w = np.array([0.5 * (style.char_px * len(t) + style.pad_px) * m for t in texts])
    half_h = 0.5 * style.height_px * m
    return np.column_stack([centre[:, 0] - half_w, centre[:, 0] + half_w,
                            centre[:, 1] - half_h, centre[:, 1] + half_h])


def test_labels_do_not_overlap() -> None:
    style = LabelStyle(px_per_m=55.0)
    # Five robots in a row (as paper-multi starts), an OI under a track, a crowd.
    robots = np.column_stack([np.linspace(-1.6, 1.6, 5), np.zeros(5)])
    ois = np.array([[3.0, 3.0], [3.05, 3.0], [-3.0, 2.0]])
    tracks = np.array([[3.0, 3.02], [-2.98, 2.0]])
    anchors = np.vstack([robots, ois, tracks])
    texts = [f"r{i}" for i in range(5)] + ["OI0", "OI1", "OI2", "T0", "T1"]
    kinds = ["robot"] * 5 + ["oi"] * 3 + ["track"] * 2
    radii = np.array([0.2] * 5 + [0.15] * 3 + [0.08] * 2)
    xy = place_labels(anchors, radii, texts, kinds, style, (-6.6, 6.6, -6.6, 6.6))
    assert np.array_equal(xy, place_labels(anchors, radii, texts, kinds, style,
                                           (-6.6, 6.6, -6.6, 6.6)))  # deterministic
    boxes = _boxes(xy, texts, style)
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            a, b = boxes[i], boxes[j]
            overlap = min(a[1], b[1]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[2], b[2])
            assert not overlap, (texts[i], texts[j])
        # Beside its own marker: not on it, and not far from it.
        a, (x, y), r = boxes[i], anchors[i], radii[i]
        on = a[0] < x + r and a[1] > x - r and a[2] < y + r and a[3] > y - r
        assert not on, texts[i]
        assert np.hypot(*(0.5 * (a[[0, 2]] + a[[1, 3]]) - anchors[i])) < 1.5


@pytest.mark.parametrize(("key", "unit"), [
    ("nbv_ms", "ms"), ("stage/assign_ms", "ms"), ("time_left_s", "s"), ("path_failures", "count"),
    ("solver_failures", "count"), ("constraint_slack_min", "1"), ("sweeping", "1"),
    ("area_m2", "m2"), ("reach_m", "m")])
def test_planner_stats_are_filed_by_unit(key: str, unit: str) -> None:
    assert planner_unit(key) == unit
