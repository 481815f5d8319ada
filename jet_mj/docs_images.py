"""The images under ``docs/images/`` of one episode, with its video.

``python -m jet_mj.docs_images [--out DIR] [--duration S] [--still-at S]`` runs
paper-multi (its default planner, JET; seed 0; 60 s) with the trajectory
recorder and the video, and writes (:func:`make_docs_images`):

* ``video_start.png``, ``video_middle.png``, ``video_end.png``: the video's
  first frame, the frame at half the duration and the last frame;
* ``video_frame.png``: the frame at ``--still-at`` (8 s);
* ``run_trajectory.png``, ``run_timeseries.png``: what ``jet-mj plot`` draws
  from the run's ``trajectory.npz``;
* ``multi_robot.png``: Fig. MultiRob's snapshots at t = 0, 2 and 8 s.

A second, 25 s run gives ``rerun_view.png``, the headless Rerun viewer's
screenshot of its recording (:func:`make_rerun_view_image`; ``--only
rerun_view`` writes that one alone).

Needs an OpenGL backend for the video (this module chooses one before MuJoCo
is imported) and a Vulkan driver for the viewer
(:mod:`jet_mj.record.rerun_screenshot`).
"""

from __future__ import annotations

import io
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from jet_mj.gl_backend import choose_gl_backend

choose_gl_backend()  # renders: before MuJoCo is imported (it reads MUJOCO_GL once)

import imageio.v3 as iio  # noqa: E402
import numpy as np  # noqa: E402

from jet_mj.atomic_io import write_bytes_atomic  # noqa: E402
from jet_mj.episode import run_episode, spawn_rngs  # noqa: E402
from jet_mj.record.figures import (  # noqa: E402
    multi_robot_snapshot,
    plot_multi_robot,
    plot_run_timeseries,
    plot_run_trajectory,
    save_figure,
)
from jet_mj.record.rerun_log import RerunRecorder  # noqa: E402
from jet_mj.record.rerun_screenshot import screenshot  # noqa: E402
from jet_mj.record.trajectory import TrajectoryRecorder, load_trajectory  # noqa: E402
from jet_mj.record.video import VideoParams, VideoRecorder  # noqa: E402
from jet_mj.scenario import dump_scenario, load_scenario, resolve  # noqa: E402


def still_times(duration_s: float, fps: int, still_at_s: float) -> dict[str, float]:
    """Image name -> the time of the video frame it shows, s.

    The start is the first frame (at ``1 / fps``), the middle the last frame
    at or before half the duration, the end the last frame.
    """
    n = int(np.floor(duration_s * fps + 1e-6))
    return {"video_start": 1.0 / fps, "video_middle": np.floor(n / 2) / fps,
            "video_end": n / fps, "video_frame": min(still_at_s, n / fps)}


def make_docs_images(out_dir: str | os.PathLike[str] = "docs/images", *,
                     scenario: str = "paper-multi", seed: int = 0, duration_s: float = 60.0,
                     still_at_s: float = 8.0,
                     log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)
                     ) -> list[Path]:
    """Run one episode and write the documentation's images into ``out_dir``.

    Parameters
    ----------
    out_dir : where the PNGs go (created if needed).
    scenario, seed : the episode (its scenario's planner).
    duration_s : simulated time, s.
    still_at_s : time of ``video_frame.png``, s.

    Returns
    -------
    The paths written: the four video frames of :func:`still_times`,
    ``run_trajectory.png``, ``run_timeseries.png`` and ``multi_robot.png``.
    """
    out = Path(out_dir)
    sc = load_scenario(scenario, [f"seed={seed}", f"duration_s={duration_s}"])
    sc = resolve(sc, spawn_rngs(sc.seed)["scenario"])
    params = VideoParams(progress=False)
    wanted = still_times(sc.duration_s, params.fps, still_at_s)
    stills: dict[str, np.ndarray] = {}

    def grab(t: float, frame: np.ndarray) -> None:
        for name, t_want in wanted.items():
            if abs(t - t_want) < 0.5 / params.fps:
                stills[name] = frame.copy()

    with tempfile.TemporaryDirectory() as tmp:
        traj_rec = TrajectoryRecorder(Path(tmp) / "trajectory.npz", sc)
        video = VideoRecorder(Path(tmp) / "video.mp4", sc, params, on_frame=grab)
        log(f"docs-images: running {scenario} seed {seed} ({sc.planner.name}) for "
            f"{sc.duration_s:g} s ...")
        try:
            run_episode(sc, recorders=[traj_rec, video])
        except BaseException:
            video.abort()
            raise
        video.close()
        traj_rec.close()
        traj = load_trajectory(tmp)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in wanted:
        buf = io.BytesIO()
        iio.imwrite(buf, stills[name], extension=".png")
        paths.append(write_bytes_atomic(out / f"{name}.png", buf.getvalue()))
    paths += save_figure(plot_run_trajectory(traj), out / "run_trajectory", ("png",))
    paths += save_figure(plot_run_timeseries(traj), out / "run_timeseries", ("png",))
    snaps = [multi_robot_snapshot(traj, t) for t in (0.0, 2.0, min(8.0, sc.duration_s))]
    paths += save_figure(plot_multi_robot(snaps, obstacles=traj.obstacles),
                         out / "multi_robot", ("png",))
    for p in paths:
        log(f"docs-images: wrote {p}")
    return paths


def make_rerun_view_image(out_dir: str | os.PathLike[str] = "docs/images", *,
                          scenario: str = "paper-multi", seed: int = 0,
                          duration_s: float = 25.0, at_s: float | None = None,
                          log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)
                          ) -> Path:
    """Run an episode with the Rerun recorder and write the viewer's ``rerun_view.png``.

    Parameters
    ----------
    out_dir : where ``rerun_view.png`` goes.
    scenario, seed, duration_s : the episode (JET on paper-multi, seed 0, 25 s).
    at_s : the time the viewer shows, s (default: the last planning step).
    """
    sc = load_scenario(scenario, [f"seed={seed}", f"duration_s={duration_s}"])
    sc = resolve(sc, spawn_rngs(sc.seed)["scenario"])
    with tempfile.TemporaryDirectory() as tmp:
        rec = RerunRecorder(Path(tmp) / "recording.rrd", sc, scenario_toml=dump_scenario(sc))
        log(f"docs-images: running {scenario} seed {seed} for {duration_s} s (Rerun) ...")
        try:
            run_episode(sc, recorders=[rec])
        except BaseException:
            rec.abort()
            raise
        path = screenshot(rec.close(), Path(out_dir) / "rerun_view.png", time_s=at_s).path
    log(f"docs-images: wrote {path}")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m jet_mj.docs_images [--out DIR] [--duration S] [--still-at S] [--only NAME]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m jet_mj.docs_images")
    parser.add_argument("--out", default="docs/images")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated s (60)")
    parser.add_argument("--still-at", type=float, default=8.0,
                        help="time of video_frame.png, s (8)")
    parser.add_argument("--rerun-duration", type=float, default=25.0,
                        help="simulated seconds of the episode behind rerun_view.png (25)")
    parser.add_argument("--only", choices=("rerun_view",),
                        help="write only this image")
    args = parser.parse_args(argv)
    if args.only is None:
        make_docs_images(args.out, duration_s=args.duration, still_at_s=args.still_at)
    make_rerun_view_image(args.out, duration_s=args.rerun_duration)
    return 0


__all__ = ["make_docs_images", "make_rerun_view_image", "still_times"]

if __name__ == "__main__":
    sys.exit(main())
