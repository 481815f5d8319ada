"""The images under ``docs/images/``, from a short episode.

``python -m jet_mj.docs_images [--out DIR] [--duration S]`` runs one and writes
``video_frame.png``, ``run_trajectory.png``, ``run_timeseries.png`` and
``multi_robot.png`` (:func:`make_docs_images`), then a longer one for
``rerun_view.png``, the headless Rerun viewer's screenshot of its recording
(:func:`make_rerun_view_image`; ``--only rerun_view`` writes that one alone).
Needs an OpenGL backend for the video frame (this module chooses one before
MuJoCo is imported) and a Vulkan driver for the viewer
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


def make_docs_images(out_dir: str | os.PathLike[str] = "docs/images", *,
                     scenario: str = "paper-multi", seed: int = 0, duration_s: float = 8.0,
                     still_at_s: float = 8.0,
                     log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)
                     ) -> list[Path]:
    """Run a short episode and write ``video_frame.png``, ``run_trajectory.png``,
    ``run_timeseries.png`` and ``multi_robot.png`` into ``out_dir``.

    Needs an OpenGL backend for the video frame (this module chooses one,
    :func:`jet_mj.gl_backend.choose_gl_backend`, before MuJoCo loads).
    """
    out = Path(out_dir)
    sc = load_scenario(scenario, [f"seed={seed}", f"duration_s={duration_s}"])
    sc = resolve(sc, spawn_rngs(sc.seed)["scenario"])
    still: dict[str, np.ndarray] = {}

    def grab(t: float, frame: np.ndarray) -> None:
        if t <= still_at_s + 1e-9:
            still["frame"] = frame.copy()

    with tempfile.TemporaryDirectory() as tmp:
        traj_rec = TrajectoryRecorder(Path(tmp) / "trajectory.npz", sc)
        video = VideoRecorder(Path(tmp) / "video.mp4", sc, VideoParams(progress=False),
                              on_frame=grab)
        log(f"docs-images: running {scenario} seed {seed} for {duration_s} s ...")
        try:
            run_episode(sc, recorders=[traj_rec, video])
        except BaseException:
            video.abort()
            raise
        video.close()
        traj_rec.close()
        traj = load_trajectory(tmp)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    iio.imwrite(buf, still["frame"], extension=".png")
    paths = [write_bytes_atomic(out / "video_frame.png", buf.getvalue())]
    paths += save_figure(plot_run_trajectory(traj), out / "run_trajectory", ("png",))
    paths += save_figure(plot_run_timeseries(traj), out / "run_timeseries", ("png",))
    snaps = [multi_robot_snapshot(traj, t) for t in (0.0, 2.0, min(8.0, duration_s))]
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
    """``python -m jet_mj.docs_images [--out DIR] [--duration S] [--only NAME]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m jet_mj.docs_images")
    parser.add_argument("--out", default="docs/images")
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--rerun-duration", type=float, default=25.0,
                        help="simulated seconds of the episode behind rerun_view.png")
    parser.add_argument("--only", choices=("rerun_view",),
                        help="write only this image")
    args = parser.parse_args(argv)
    if args.only is None:
        make_docs_images(args.out, duration_s=args.duration, still_at_s=args.duration)
    make_rerun_view_image(args.out, duration_s=args.rerun_duration)
    return 0


__all__ = ["make_docs_images", "make_rerun_view_image"]

if __name__ == "__main__":
    sys.exit(main())
