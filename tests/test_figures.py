"""Figures on synthetic data, the trajectory file's round trip and ``jet-mj plot``."""

from __future__ import annotations

import math
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from controllers import Reference
from jet_mj.belief.track_info import TrackInfo
from jet_mj.bench_figure import plot_bench
from jet_mj.cli import main
from jet_mj.gaussians import GaussianMixture
from jet_mj.record.figures import (
    MetricSummary,
    MultiRobotSnapshot,
    SingleRobotPanel,
    mean_ci95,
    multi_robot_snapshot,
    multi_robot_snapshot_from_step,
    plot_covariance_distribution,
    plot_monte_carlo,
    plot_multi_robot,
    plot_run,
    plot_run_timeseries,
    plot_run_trajectory,
    plot_single_robot,
    save_figure,
    single_robot_panel,
    summarise_runs,
)
from jet_mj.record.snapshot import DetectionRecord, StepSnapshot
from jet_mj.record.trajectory import (
    TRAJECTORY_VERSION,
    TrajectoryError,
    TrajectoryRecorder,
    load_trajectory,
)
from jet_mj.scenario import Scenario, scenario_from_dict

EXTENT = (-6.0, 6.0, -6.0, 6.0)


def scenario() -> Scenario:
    return scenario_from_dict({
        "name": "synthetic", "duration_s": 3.0,
        "robots": {"count": 2, "poses": [[-2.0, -2.0, 0.0], [2.0, -2.0, 1.57]]},
        "targets": {"count": 1, "states": [[0.0, 3.0, 0.3, 0.0]]},
    })


def steps(s: Scenario, n: int = 30) -> list[StepSnapshot]:
    t_ref = np.arange(0.0, 6.0, 0.1)
    poses0 = np.asarray(s.robots.poses, dtype=float)
    refs = tuple(Reference(times_s=t_ref, states=np.column_stack([
        p[0] + np.sin(t_ref), p[1] + 0.5 * t_ref, np.full_like(t_ref, p[2]),
        np.ones_like(t_ref), np.zeros_like(t_ref)])) for p in poses0)
    mix = GaussianMixture([1.0], [[1.0, 0.0]], [np.eye(2)])
    out = []
    for k in range(n):
        t = 0.1 * k
        poses = poses0 + [math.sin(t), 0.5 * t, 0.0]
        oi = np.array([[0.3 * t, 3.0, 0.3, 0.0]])
        tracks = (TrackInfo(id=1, mean=oi[0], cov=0.01 * (1 + k) * np.eye(4)),) if k > 5 else ()
        out.append(StepSnapshot(
            t_s=t, robot_poses_true=poses, robot_poses_est=poses,
            robot_covs=np.tile(1e-3 * np.eye(3), (2, 1, 1)), target_states_true=oi,
            tracks=tracks, untracked=mix, untracked_scale=1.0, expected_untracked=1.0,
            references=refs, roles=("exploring", "tracking 1" if tracks else "exploring"),
            nbv_goals=poses[:, :2] + 1.0, assignment={1: 1} if tracks else {},
            detections=(DetectionRecord(robot=1, xy_m=oi[0, :2], source=0),) if k == 6 else (),
            tracking_error_m=np.full(2, 0.01),
            stats={"nbv_ms": 3.0 + k, "path_ms": 1.0, "solver": "ok", "v": [1.0, 2.0]}))
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("run")
    s = scenario()
    rec = TrajectoryRecorder(d / "trajectory.npz", s, heatmap_every=10)
    for snap in steps(s):
        rec.log_step(snap)
    rec.close()
    return d


def png_size(path: Path) -> tuple[int, int]:
    img = iio.imread(path)
    return img.shape[1], img.shape[0]


def test_trajectory_round_trip(run_dir: Path) -> None:
    traj = load_trajectory(run_dir)
    assert traj.n_steps == 30 and traj.n_robots == 2 and traj.n_targets == 1
    assert traj.plan_xy.shape == (30, 2, 21, 2)
    assert traj.heat.shape[0] == 3 and tuple(traj.heat_extent) == EXTENT
    assert traj.roles[10, 1] == "tracking 1" and traj.assignment[10, 1] == 1
    assert traj.assignment[0, 1] == -1
    assert list(traj.track_step) == list(range(6, 30)) and set(traj.track_id) == {1}
    assert list(traj.det_step) == [6]
    assert list(traj.stats_keys) == ["nbv_ms", "path_ms", "v[0]", "v[1]"]
    # The tracking series, scored by the recorder (no episode scored these steps): the
    # track sits on the OI from step 6 on.
    assert traj.gospa_m.shape == (30,) and traj.oi_present.all()
    np.testing.assert_allclose(traj.gospa_m[:6], math.sqrt(2.0))  # one OI missed
    assert np.all(traj.gospa_m[6:] == 0.0) and list(traj.oi_track[:, 0]) == [-1] * 6 + [1] * 24
    assert list(traj.track_oi) == [0] * 24
    np.testing.assert_allclose(traj.stats[:, 0], 3.0 + np.arange(30))
    # The density integrates to one over the arena (one Gaussian well inside it).
    cell = (EXTENT[1] - EXTENT[0]) / traj.heat.shape[2]
    assert abs(traj.heat[0].sum() * cell * cell - 1.0) < 0.02


def test_plot_run_writes_png_and_svg(run_dir: Path, tmp_path: Path) -> None:
    paths = plot_run(run_dir, tmp_path / "fig")
    names = sorted(p.name for p in paths)
    assert names == ["timeseries.png", "timeseries.svg", "trajectory.png", "trajectory.svg"]
    assert all(p.stat().st_size > 1000 for p in paths)
    assert png_size(tmp_path / "fig" / "trajectory.png")[0] > 500
    assert not list((tmp_path / "fig").glob(".*.tmp"))


def test_cli_plot_redraws_and_rejects_bad_dirs(run_dir: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(run_dir)]) == 0
    assert (run_dir / "figures" / "trajectory.svg").exists()
    capsys.readouterr()
    for bad in (tmp_path / "missing", tmp_path / "corrupt"):
        if bad.name == "corrupt":
            bad.mkdir()
            (bad / "trajectory.npz").write_bytes(b"PK\x03\x04 truncated")
        assert main(["plot", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(bad) in err[0], err
        # A failing plot creates nothing, not even the --out folder.
        fig = tmp_path / f"fig-{bad.name}" / "nested"
        assert main(["plot", str(bad), "--out", str(fig)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(bad) in err[0], err
        assert not fig.parent.exists()
    assert not (tmp_path / "missing").exists()
    assert sorted(p.name for p in (tmp_path / "corrupt").iterdir()) == ["trajectory.npz"]
    # A good run into an --out that cannot be a folder: one line, nothing drawn.
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert main(["plot", str(run_dir), "--out", str(blocker)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0], err
    assert blocker.read_text() == "x"


def test_load_trajectory_checks_version_and_fields(run_dir: Path, tmp_path: Path) -> None:
    with np.load(run_dir / "trajectory.npz") as z:
        data = {k: z[k] for k in z.files}
    np.savez(tmp_path / "old.npz", **{**data, "version": np.array(TRAJECTORY_VERSION + 1)})
    with pytest.raises(TrajectoryError, match="version"):
        load_trajectory(tmp_path / "old.npz")
    np.savez(tmp_path / "part.npz", **{k: v for k, v in data.items() if k != "robot_cov"})
    with pytest.raises(TrajectoryError, match="robot_cov"):
        load_trajectory(tmp_path / "part.npz")
    # A file written before the tracking series loads, without them.
    from jet_mj.record.trajectory import _ADDED_LATER

    np.savez(tmp_path / "before.npz", **{k: v for k, v in data.items()
                                         if k not in _ADDED_LATER})
    before = load_trajectory(tmp_path / "before.npz")
    assert before.gospa_m is None and before.oi_track is None and before.n_steps == 30
    np.savez(tmp_path / "half.npz", **{k: v for k, v in data.items() if k != "oi_track"})
    with pytest.raises(TrajectoryError, match="oi_track"):
        load_trajectory(tmp_path / "half.npz")
    (tmp_path / "text.npz").write_text("not an archive")
    with pytest.raises(TrajectoryError, match="not an .npz"):
        load_trajectory(tmp_path / "text.npz")


def test_single_robot_figure(run_dir: Path, tmp_path: Path) -> None:
    traj = load_trajectory(run_dir)
    xx, yy = np.meshgrid(np.linspace(-6, 6, 40), np.linspace(-6, 6, 40))
    prior = np.exp(-((xx - 3) ** 2 + (yy + 3) ** 2) / 2) + 0.05
    panels = [single_robot_panel(traj, "Excess authority: 0.3 m/s", robot=1)] + [
        SingleRobotPanel(title=f"Excess authority: {a} m/s", prior=prior, extent=EXTENT,
                         robot_xy=np.column_stack([np.linspace(-4, 4, 50), np.sin(np.arange(50))]),
                         oi_xy=np.column_stack([np.linspace(-4, 4, 50), np.zeros(50)]),
                         planned=[np.column_stack([np.linspace(0, 2, 10), np.ones(10)])])
        for a in (0.8, 2.3)]
    fig = plot_single_robot(panels)
    assert len(fig.axes) == 3
    (png,) = save_figure(fig, tmp_path / "single", ("png",))
    assert png_size(png)[0] > 3 * 300


def test_multi_robot_figure_from_trajectory_and_steps(run_dir: Path, tmp_path: Path) -> None:
    traj = load_trajectory(run_dir)
    snaps: list[MultiRobotSnapshot] = [multi_robot_snapshot(traj, t) for t in (0.0, 2.0)]
    s = scenario()
    live = multi_robot_snapshot_from_step(steps(s)[-1], s, cell_m=0.5)
    assert live.oi_predicted.shape == (1, 2)
    # Predicted at t + T: the track's mean moved by T times its velocity.
    np.testing.assert_allclose(live.oi_predicted[0, 0], 0.3 * 2.9 + 2.0 * 0.3)
    assert snaps[1].nbv_pose is not None and snaps[1].nbv_pose.shape == (2, 3)
    fig = plot_multi_robot([*snaps, live])
    paths = save_figure(fig, tmp_path / "multi")
    assert len(fig.axes) == 3 and all(p.exists() for p in paths)


def test_covariance_distribution_figure(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    norms = {"1 - alpha = 0.65": rng.exponential(0.26, 2000),
             "1 - alpha = 0.75": rng.exponential(0.15, 2000)}
    fig = plot_covariance_distribution(norms, bins=30)
    assert len(fig.axes) == 2
    save_figure(fig, tmp_path / "sigma", ("svg",))
    with pytest.raises(ValueError, match="finite"):
        plot_covariance_distribution({"bad": [np.nan]})


def test_mean_ci95_and_monte_carlo_figure(tmp_path: Path) -> None:
    s = mean_ci95([1.0, 2.0, 3.0, None, float("nan")])
    assert s.n == 3 and s.mean == 2.0
    assert s.high - s.mean == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)
    assert mean_ci95([]).n == 0 and math.isnan(mean_ci95([]).mean)
    rng = np.random.default_rng(3)
    runs = {p: [{"all_discovered_time_s": rng.normal(20 + 5 * i, 3),
                 "track_losses": int(rng.integers(0, 3)), "controller_rmse_m": 0.05,
                 "discovery_missing": None}
                for _ in range(12)] for i, p in enumerate(("jet", "greedy-nbv", "lawnmower"))}
    summary = summarise_runs(runs, ["all_discovered_time_s", "track_losses",
                                    "controller_rmse_m", "discovery_missing"])
    assert isinstance(summary["jet"]["track_losses"], MetricSummary)
    summary["jet"]["controller_rmse_m"] = (0.05, 0.04, 0.06)  # plain tuples work too
    fig = plot_monte_carlo(summary, units={"all_discovered_time_s": "s"})
    (png,) = save_figure(fig, tmp_path / "mc", ("png",))
    assert png.exists()


def test_bench_figure_shows_each_goal_against_its_threshold(tmp_path: Path) -> None:
    from jet_mj.bench import GOALS

    bench = {"date": "2026-12-14T00:00:00+00:00", "quick": False,
             "path_ocp": {"ratio_median": 0.1, "p95_ms": 8.0, "rti_over_ipopt_median": 0.2,
                          "objective_gap": {"median": -1e-5, "p95": 0.01},
                          "problem": {"solver": "rti"},
                          "warm": {"ours_median_ms": 4.6, "ours_p95_ms": 8.0,
                                   "drake_median_ms": None, "drake_p95_ms": None},
                          "ipopt": {"ipopt_median_ms": 23.0, "ipopt_p95_ms": 40.0},
                          "cold": {"ours_median_ms": 8.6, "ours_p95_ms": 11.8}},
             "cycle": {"n1": {"p50_ms": 4.0, "p95_ms": 15.0}, "n5": {"p50_ms": 30.0,
                                                                   "p95_ms": 90.0},
                       "n20_over_n5": 3.0},
             "step": {"n5": {"p50_ms": 34.0}},
             "episode": {"realtime_factor": 2.5, "sim_s": 60.0,
                         "rerun": {"realtime_factor": 2.4}},
             "montecarlo": {"speedup": None},
             "goals": {}}
    fig = plot_bench(bench)
    ax_goal, ax_n, ax_ocp, ax_ep = fig.axes
    assert [t.get_text() for t in ax_goal.get_yticklabels()] == [g[0] for g in GOALS.values()]
    # One bar per measured goal (Monte Carlo was not), at value / threshold for an upper
    # bound and threshold / value for a lower one; red where it fails.
    widths = {round(b.get_y() + b.get_height() / 2): (b.get_width(), b.get_facecolor())
              for b in ax_goal.patches}
    rows = {name: k for k, name in enumerate(GOALS)}
    assert rows["montecarlo_scaling"] not in widths and len(widths) == len(GOALS) - 1
    assert widths[rows["cycle_n5_p50"]][0] == pytest.approx(30.0 / GOALS["cycle_n5_p50"][3])
    assert widths[rows["path_ocp_rti_vs_ipopt"]][0] == pytest.approx(0.2 / 0.25)
    assert widths[rows["path_ocp_gap_p95"]][0] == pytest.approx(0.01 / 0.05)
    # A gap below zero (RTI better than IPOPT) meets its bound: drawn at the axis' end.
    assert widths[rows["path_ocp_gap_median"]][0] == pytest.approx(1e-3)
    assert widths[rows["episode_rtf"]][0] == pytest.approx(5.0 / 2.5)
    assert widths[rows["path_ocp_vs_drake"]][0] == pytest.approx(0.1)
    green, red = widths[rows["path_ocp_vs_drake"]][1], widths[rows["cycle_n5_p50"]][1]
    assert green[1] > green[0] and red[0] > red[1]
    # Without DRAKE: ours warm and cold, and the IPOPT twin (warm only); the episode
    # panel draws the two measured factors.
    assert len(ax_ocp.patches) == 3
    assert sorted(round(b.get_height(), 2) for b in ax_ep.patches) == [2.4, 2.5]
    (png,) = save_figure(fig, tmp_path / "bench", ("png",))
    assert png.read_bytes().startswith(b"\x89PNG")


def _drawn(ax) -> list:
    """The artists a figure draws in ``ax`` (its lines, collections, patches, images)."""
    return [a for a in (*ax.lines, *ax.collections, *ax.patches, *ax.images) if a.get_visible()]


def test_trajectory_legend_names_every_glyph_and_sits_outside_the_data(run_dir: Path) -> None:
    """Every artist's gid is a legend label (or the walls, or the colour bar's image),
    every label names something drawn, and the legend does not overlap the axes."""
    from jet_mj.record.figures import END_LABEL, PAPER_RED, PAPER_YELLOW, START_LABEL

    fig = plot_run_trajectory(load_trajectory(run_dir))
    ax = fig.axes[0]
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert len(labels) == len(set(labels))
    gids = {a.get_gid() for a in _drawn(ax)}
    assert None not in gids
    assert gids - set(labels) <= {"_arena", "_heatmap"}, gids - set(labels)
    assert set(labels) <= gids, set(labels) - gids
    # The synthetic run has them all: start and end markers, planned paths, NBV goals,
    # true OIs, tracks and a detection, and one entry per robot.
    for needed in ("robot 0", "robot 1", START_LABEL, END_LABEL, "true OI paths",
                   "confirmed tracks' means", "detections"):
        assert needed in labels, needed
    assert any(lab.startswith("planned paths") for lab in labels)
    assert any(lab.startswith("NBV goals") for lab in labels)
    assert "_heatmap" in gids and fig.axes[1].get_ylabel().endswith("(m$^{-2}$)")
    fig.canvas.draw()
    box, data = legend.get_window_extent(), ax.get_window_extent()
    assert box.y1 <= data.y0 or box.x0 >= data.x1, (box, data)
    # Robots have distinct colours, none the OIs' red or the tracks' yellow; each robot's
    # planned paths are drawn in its own colour (dashed), not in another robot's.
    colours = {}
    for line in ax.lines:
        if line.get_gid().startswith("robot "):
            colours[line.get_gid()] = line.get_color()
    assert len(set(colours.values())) == len(colours) == 2
    assert not {PAPER_RED, PAPER_YELLOW} & set(colours.values())
    plans = [ln for ln in ax.lines if ln.get_gid().startswith("planned paths")]
    assert {p.get_color() for p in plans} == set(colours.values())
    assert all(p.get_linestyle() == "--" for p in plans)


def test_timeseries_panels_are_named_with_their_units(run_dir: Path) -> None:
    fig = plot_run_timeseries(load_trajectory(run_dir))
    panels = [ax for ax in fig.axes if ax.get_title(loc="left")]
    assert len(panels) == len(fig.axes) >= 7
    ylabels = [ax.get_ylabel() for ax in panels]
    assert "reference error (m)" in ylabels
    assert not any("tracking err" in y for y in ylabels)
    titles = [ax.get_title(loc="left") for ax in panels]
    assert any(t.startswith("Controller") and "reference" in t for t in titles)
    roles = panels[titles.index("Roles (the planner's label per robot)")]
    role_labels = [t.get_text() for t in roles.get_legend().get_texts()]
    assert role_labels == ["exploring", "tracking (chance-constrained)"]
    # The tracking scores: GOSPA and OSPA in m, GOSPA's parts stacked in m^p and
    # summing to GOSPA^p (p = 2 by default) at every step.
    traj = load_trajectory(run_dir)
    scores = next(ax for ax, t in zip(panels, titles, strict=True)
                  if t.startswith("Tracking: GOSPA and OSPA"))
    assert scores.get_ylabel() == "distance (m)"
    assert [t.get_text() for t in scores.get_legend().get_texts()] == ["GOSPA", "OSPA"]
    parts = next(ax for ax, t in zip(panels, titles, strict=True)
                 if t.startswith("Tracking: GOSPA^p in its parts"))
    top = parts.collections[-1].get_paths()[0].vertices[:, 1].max()
    assert top == pytest.approx(float(np.max(traj.gospa_m ** 2)), rel=1e-9)
    # One unit per panel: the planner's ms timings apart from the rest.
    timing = panels[titles.index("Planner: computation time")]
    assert timing.get_ylabel() == "time (ms)"
    assert [t.get_text() for t in timing.get_legend().get_texts()] == ["nbv_ms", "path_ms"]
    fig.canvas.draw()
    for ax in panels:
        if ax.get_legend() is not None:  # right of the panel, outside its data
            assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1 - 1
