"""jet-mj: run, sweep and report the MuJoCo testbed for Joint Exploration and Tracking.

Exit codes: 0 done, 2 bad input (one line on stderr naming the field or
path; also an output folder another jet-mj process is writing into), 1 an
internal error, 130 / 143 interrupted by SIGINT / SIGTERM (run, montecarlo,
calibrate, compare-solvers, study, bench; one line on stderr).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(Exception):
    """Bad command-line input; the message is one line naming the argument."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise BadInput(f"{self.prog}: {message}")


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must be >= 0")
    return value


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _level(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"{value} must lie in the open interval (0, 1)")
    return value


def _video_size(text: str) -> tuple[int, int]:
    from jet_mj.record import parse_video_size  # numpy only: MuJoCo is not loaded yet

    try:
        return parse_video_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _heat_scale(text: str) -> str | float:
    from jet_mj.record import parse_heat_scale  # numpy only: MuJoCo is not loaded yet

    try:
        return parse_heat_scale(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{value} must be a positive finite number")
    return value


def _version() -> str:
    """The installed distribution's version (``importlib.metadata``)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jet-mj")
    except PackageNotFoundError:  # run from a source tree that is not installed
        from jet_mj import __version__

        return f"{__version__} (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jet-mj", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--version", action="version", version=f"jet-mj {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("scenarios", help="list the bundled scenarios")

    run = sub.add_parser("run", help="run one episode")
    run.add_argument("scenario", help="a bundled scenario name or a TOML file")
    run.add_argument("--seed", type=_non_negative_int, help="root seed (default: the file's)")
    run.add_argument("--duration", type=_positive_float, help="simulated seconds")
    run.add_argument("--planner", metavar="SPEC",
                     help="planner: a bundled name, package.module:ClassName or an entry "
                          "point of jet_mj.planners (default: the file's)")
    run.add_argument("--out", help="output folder (default: out/<scenario>-seed<N>)")
    run.add_argument("--video", action="store_true", help="also render DIR/video.mp4")
    run.add_argument("--video-size", type=_video_size, default=(1280, 720), metavar="WxH",
                     help="video frame size (default 1280x720)")
    run.add_argument("--video-camera", default="overhead", metavar="overhead|robotK",
                     help="video view: the top-down arena or robot K's camera")
    run.add_argument("--video-pip", type=_non_negative_int, metavar="K",
                     help="add robot K's camera as a picture-in-picture")
    run.add_argument("--video-heat-scale", type=_heat_scale, default="episode",
                     metavar="episode|frame|D",
                     help="top of the video's heat-map colour scale: fixed for the episode "
                          "(default, 4x the peak at t = 0), each map's own peak, or a "
                          "density D in m^-2")
    run.add_argument("--no-rerun", action="store_true", help="do not write recording.rrd")
    run.add_argument("--rerun-spawn", action="store_true",
                     help="also stream to a spawned Rerun viewer (when a display is available)")
    run.add_argument("--heatmap-every", type=_positive_int, default=5, metavar="N",
                     help="belief heat map every N planning steps in the recording, the video "
                          "and trajectory.npz (default 5)")
    run.add_argument("--belief-components", type=_non_negative_int, default=16, metavar="N",
                     help="the most belief components the recording draws, the heaviest "
                          "inside the arena (default 16; 0: none)")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a scenario field, e.g. planner.alpha=0.25")
    run.add_argument("--path-workers", type=_positive_int, default=1, metavar="N",
                     help="processes for JET's per-robot path solves (default 1); "
                          "faster on idle cores, the same results")
    run.add_argument("--quiet", action="store_true", help="no progress bar")

    mc = sub.add_parser("montecarlo", help="many seeded runs -> DIR/runs.jsonl, summary.json")
    mc.add_argument("scenario", help="a bundled scenario name or a TOML file")
    mc.add_argument("--runs", type=_non_negative_int, required=True, help="runs per planner")
    mc.add_argument("--planner", dest="planners", action="append", metavar="SPEC",
                    help="planner spec, as for run (repeat for several; default: the "
                         "scenario's)")
    mc.add_argument("--workers", type=_non_negative_int, default=1, help="parallel episodes")
    mc.add_argument("--backend", default="process", choices=("process", "ray"))
    mc.add_argument("--ray-address", metavar="ADDR",
                    help="Ray cluster for --backend ray: auto or host:port (default: "
                         "RAY_ADDRESS, else a local instance with --workers CPUs)")
    mc.add_argument("--seed", type=_non_negative_int, default=0, help="root seed of the sweep")
    mc.add_argument("--duration", type=_positive_float, help="simulated seconds per run")
    mc.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="override a scenario field in every run")
    mc.add_argument("--out", required=True, help="output folder (resumed if it holds runs "
                    "of the same sweep: DIR/manifest.json)")
    mc.add_argument("--force-new", action="store_true",
                    help="move a sweep already in --out to DIR/previous-<n>/ and start afresh")
    mc.add_argument("--quiet", action="store_true", help="no progress bar")

    cal = sub.add_parser("calibrate", help="nominal 1 - alpha against the empirical horizon "
                         "detection rate -> DIR/calibration.json, calibration.png")
    cal.add_argument("scenario", help="a bundled scenario name or a TOML file")
    cal.add_argument("--levels", type=_level, nargs="+", default=[0.5, 0.65, 0.8, 0.9],
                     metavar="L", help="nominal 1 - alpha values in (0, 1) (default 0.5 0.65 "
                                       "0.8 0.9); each runs with planner.alpha = 1 - L")
    cal.add_argument("--runs", type=_positive_int, required=True, help="runs per level")
    cal.add_argument("--planner", metavar="SPEC",
                     help="planner spec, as for run (default: the scenario's)")
    cal.add_argument("--workers", type=_positive_int, default=1, help="parallel episodes")
    cal.add_argument("--backend", default="process", choices=("process", "ray"))
    cal.add_argument("--ray-address", metavar="ADDR", help="Ray cluster (see montecarlo)")
    cal.add_argument("--seed", type=_non_negative_int, default=0, help="root seed")
    cal.add_argument("--duration", type=_positive_float, help="simulated seconds per run")
    cal.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a scenario field in every run")
    cal.add_argument("--out", required=True, help="output folder (resumed if it holds runs "
                     "of the same calibration)")
    cal.add_argument("--force-new", action="store_true",
                     help="move a calibration already in --out to DIR/previous-<n>/ and start "
                          "afresh")
    cal.add_argument("--quiet", action="store_true", help="no progress bar")

    cmp = sub.add_parser("compare-solvers", help="the path-solver gate: paired sweeps of "
                         "planner.path_solver rti and ipopt -> DIR/solvers.json, solvers.png")
    cmp.add_argument("scenario", help="a bundled scenario name or a TOML file")
    cmp.add_argument("--runs", type=_non_negative_int, required=True,
                     help="runs per sweep (per solver and root seed)")
    cmp.add_argument("--seed", dest="seeds", type=_non_negative_int, action="append",
                     metavar="S", help="root seed of a pair of sweeps (repeat for several; "
                                       "default 0 and 1)")
    cmp.add_argument("--duration", type=_positive_float, help="simulated seconds per run")
    cmp.add_argument("--workers", type=_non_negative_int, default=1, help="parallel episodes")
    cmp.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a scenario field in every run")
    cmp.add_argument("--out", required=True, help="output folder (DIR/<solver>-seed<S>/ are "
                     "sweeps, resumed as montecarlo resumes)")
    cmp.add_argument("--quiet", action="store_true", help="no progress bar")

    study = sub.add_parser("study", help="one of the paper's studies -> DIR/study.json + figures")
    study.add_argument("name", choices=("control-authority", "multi", "covariance"))
    study.add_argument("--out", required=True, help="output folder")
    study.add_argument("--quick", action="store_true", help="a short version (smoke test)")
    study.add_argument("--quiet", action="store_true", help="no progress bar")

    bench = sub.add_parser("bench", help="speed benchmarks -> DIR/bench.json, bench.png, a table")
    bench.add_argument("--out", required=True, help="output folder")
    bench.add_argument("--quick", action="store_true", help="few repetitions (smoke test)")
    bench.add_argument("--quiet", action="store_true", help="no progress lines")

    val = sub.add_parser("validate-physics", help="physics-fidelity checks -> DIR/physics.json")
    val.add_argument("--out", required=True, help="output folder")

    rep = sub.add_parser("report", help="Markdown tables from summary.json, calibration.json, "
                         "solvers.json, study.json or bench.json files")
    rep.add_argument("files", nargs="+", metavar="FILE", help="result files (any of the five)")
    rep.add_argument("--headline", action="store_true",
                     help="for a summary.json: the short headline table")
    rep.add_argument("--table", metavar="NAME",
                     help="for a summary.json: tracking (GOSPA, OSPA, SIAP, identity "
                          "switches per planner); for a solvers.json: solvers (the paired "
                          "comparison and the gate); for a study.json: only this table "
                          "(covariance: paper, bounds, calibration; control-authority: "
                          "seeds, steps, seed-0, riding; multi: summary)")

    plot = sub.add_parser("plot", help="redraw a run's figures from DIR/trajectory.npz")
    plot.add_argument("dir", help="a `jet-mj run` output folder")
    plot.add_argument("--out", help="figure folder (default: DIR/figures)")
    return parser


def _writable_out(out: str) -> Path:
    from jet_mj.atomic_io import check_writable_dir

    if not out.strip():
        raise BadInput(f"--out {out!r}: empty; give a folder")
    try:
        return check_writable_dir(out)
    except OSError as exc:
        raise BadInput(f"--out {out!r}: not writable ({exc.strerror or exc})") from None


def _slug(name: str) -> str:
    """``name`` made safe as one folder name: the scenario's ``name`` is free text
    (``../x`` or ``a/b`` must not place the default output outside ``out/``)."""
    import re

    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "scenario"
    return slug[:80]


def _cmd_scenarios(_: argparse.Namespace) -> int:
    from jet_mj.scenario import bundled_scenarios, load_scenario

    for name in bundled_scenarios():
        s = load_scenario(name)
        print(f"{name:16s} {s.description}")
    return EXIT_OK


def _cmd_run(args: argparse.Namespace) -> int:
    from jet_mj.scenario import load_scenario

    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.duration is not None:
        overrides.append(f"duration_s={args.duration}")
    if args.planner is not None:
        overrides.append(f'planner.name="{args.planner}"')
    scenario = load_scenario(args.scenario, overrides)
    camera = None
    if args.video:
        from jet_mj.gl_backend import choose_gl_backend
        from jet_mj.record import parse_camera

        try:
            camera = parse_camera(args.video_camera, scenario.robots.count)
        except ValueError as exc:
            raise BadInput(f"--video-camera: {exc}") from None
        if args.video_pip is not None and args.video_pip >= scenario.robots.count:
            raise BadInput(f"--video-pip: {args.video_pip} is not a robot (0.."
                           f"{scenario.robots.count - 1})")
        # Before anything imports MuJoCo: it reads MUJOCO_GL once, at import.
        choose_gl_backend()
    from jet_mj.planning.registry import check_planner_spec

    check_planner_spec(scenario.planner.name)  # a bad spec is exit 2 before any work
    out = _writable_out(args.out if args.out is not None else os.path.join(
        "out", f"{_slug(scenario.name)}-seed{scenario.seed}"))
    from jet_mj.output_folder import locked, staged

    # One writer per folder; the run writes into a staging folder whose files
    # replace the previous run's only once all of them are complete.
    with locked(out), staged(out) as stage:
        result, video = _run_into(args, scenario, camera, stage)
    _report_run(out, result, video)
    return EXIT_OK


def _run_into(args: argparse.Namespace, scenario: Any, camera: Any, out: Path
              ) -> tuple[Any, Any]:
    """Run the episode with its recorders writing into ``out``; returns (result, video)."""
    from jet_mj.atomic_io import write_json_atomic, write_text_atomic
    from jet_mj.episode import run_episode, spawn_rngs
    from jet_mj.record.trajectory import TrajectoryRecorder
    from jet_mj.scenario import dump_scenario, resolve

    # Resolve once here so the recorders see the same poses as the episode
    # (resolving a resolved scenario draws nothing).
    scenario = resolve(scenario, spawn_rngs(scenario.seed)["scenario"])
    recorders: list = [TrajectoryRecorder(out / "trajectory.npz", scenario,
                                          heatmap_every=args.heatmap_every)]
    video = None
    if args.video:
        from jet_mj.record.video import (
            VideoError,
            VideoParams,
            VideoRecorder,
            describe_gl,
            probe_gl,
        )

        try:
            print(f"jet-mj: video: {describe_gl(probe_gl())}", file=sys.stderr)
        except VideoError as exc:
            raise BadInput(f"--video: {exc}") from None
        video = VideoRecorder(out / "video.mp4", scenario, VideoParams(
            width=args.video_size[0], height=args.video_size[1], camera=camera,
            pip_robot=args.video_pip, heatmap_every=args.heatmap_every,
            heat_scale=args.video_heat_scale, progress=not args.quiet),
            info_path=out / "video.json", announce=False)
        recorders.append(video)
    if not args.no_rerun:
        from jet_mj.record.rerun_log import RerunParams, RerunRecorder, viewer_available

        if args.rerun_spawn and not viewer_available():
            print("jet-mj: --rerun-spawn: no display or `rerun` viewer here; writing the "
                  "recording only", file=sys.stderr)
        recorders.append(RerunRecorder(
            out / "recording.rrd", scenario,
            RerunParams(heatmap_every=args.heatmap_every, spawn=args.rerun_spawn,
                        belief_components_shown=args.belief_components),
            scenario_toml=dump_scenario(scenario)))

    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=round(scenario.duration_s, 3), unit="sim s", desc=scenario.name,
                   file=sys.stderr, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s "
                   "[{elapsed}<{remaining}]")

    def progress(t_s: float) -> None:
        if bar is not None:
            bar.update(min(t_s, bar.total) - bar.n)

    try:
        result = run_episode(scenario, progress=progress, recorders=recorders,
                             path_workers=args.path_workers)
        if bar is not None:
            bar.close()
            bar = None
        for k, rec in enumerate(recorders):
            try:
                rec.close()
            except BaseException:
                for rest in recorders[k + 1:]:
                    rest.abort()
                raise
    except BaseException:
        for rec in recorders:
            rec.abort()
        raise
    finally:
        if bar is not None:
            bar.close()
    write_text_atomic(out / "scenario.toml", dump_scenario(result.scenario))
    write_json_atomic(out / "metrics.json", result.metrics)
    return result, video


def _report_run(out: Path, result: Any, video: Any) -> None:
    """The lines a finished run prints."""
    from jet_mj.metrics import wall_breakdown

    m = result.metrics
    print(f"{out}/metrics.json: {m['duration_s']:.1f} sim s in {m['wall_time_s']:.1f} s "
          f"({m['realtime_factor']:.1f}x real time), controller RMSE "
          f"{m['controller_rmse_m']:.3f} m")
    print(f"digest {m['digest']}  (metrics without timings)")
    print(f"wall time: {wall_breakdown(m)}")
    if video is not None:
        info = video.info
        print(f"{out}/video.mp4: {info['frames']} frames {info['width']}x{info['height']} at "
              f"{info['fps']} fps, rendered at {info['render_fps']} frames/s by "
              f"{info['gl_renderer']!r}")


def _cmd_plot(args: argparse.Namespace) -> int:
    from jet_mj.record.figures import save_run_figures
    from jet_mj.record.trajectory import TrajectoryError, load_trajectory

    try:  # the run first: a failing plot creates nothing
        traj = load_trajectory(args.dir)
    except TrajectoryError as exc:
        raise BadInput(f"plot: {exc}") from None
    out = _writable_out(args.out) if args.out is not None else Path(args.dir) / "figures"
    paths = save_run_figures(traj, out)
    for p in paths:
        print(p)
    return EXIT_OK


class _RunBar:
    """A runs progress bar that appears on the first ``update`` (once the input is checked,
    so bad input prints only its error line); nothing with ``quiet``."""

    def __init__(self, desc: str, quiet: bool, unit: str = "run") -> None:
        self.desc, self.quiet, self.unit, self.bar = desc, quiet, unit, None

    def update(self, done: int, total: int) -> None:
        if self.quiet:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(unit=self.unit, desc=self.desc, file=sys.stderr, total=total)
        self.bar.total = total
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _cmd_montecarlo(args: argparse.Namespace) -> int:
    from jet_mj.experiments.montecarlo import run_montecarlo
    from jet_mj.scenario import load_scenario

    overrides = list(args.overrides)
    if args.duration is not None:
        overrides.append(f"duration_s={args.duration}")
    planners = args.planners or [load_scenario(args.scenario, overrides).planner.name]
    out = _writable_out(args.out)
    bar = _RunBar("montecarlo", args.quiet)
    from jet_mj.output_folder import locked

    with locked(out):  # one sweep per folder at a time
        try:
            summary = run_montecarlo(args.scenario, runs=args.runs, planners=planners, out_dir=out,
                                     root_seed=args.seed, workers=args.workers,
                                     backend=args.backend, ray_address=args.ray_address,
                                     overrides=overrides, progress=bar.update,
                                     command=getattr(args, "command_line", None),
                                     force_new=args.force_new)
        finally:
            bar.close()
    for planner, row in summary["planners"].items():
        rate = row["horizon_detect_rate"]
        print(f"{planner:20s} runs {row['runs']:4d}  horizon detect "
              f"{'n/a' if rate is None else f'{rate:.3f}'}  all tracked at end "
              f"{row['all_tracked_at_end_fraction']}  errors {row['errors']}")
    print(f"{out}/summary.json")
    return EXIT_OK


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from jet_mj.experiments.calibration import format_table, run_calibration

    overrides = list(args.overrides)
    if args.duration is not None:
        overrides.append(f"duration_s={args.duration}")
    out = _writable_out(args.out)
    bar = _RunBar("calibrate", args.quiet)
    from jet_mj.output_folder import locked

    with locked(out):  # one calibration per folder at a time
        try:
            report = run_calibration(args.scenario, levels=args.levels, runs=args.runs,
                                     out_dir=out, root_seed=args.seed, workers=args.workers,
                                     backend=args.backend, ray_address=args.ray_address,
                                     planner=args.planner, overrides=overrides,
                                     progress=bar.update,
                                     command=getattr(args, "command_line", None),
                                     force_new=args.force_new)
        finally:
            bar.close()
    print(format_table(report))
    print(f"{out}/calibration.json")
    print(f"{out}/calibration.png")
    return EXIT_OK


def _cmd_compare_solvers(args: argparse.Namespace) -> int:
    from jet_mj.experiments.solvers import (
        DEFAULT_SEEDS,
        SOLVERS_FILE,
        SOLVERS_PNG,
        run_compare_solvers,
    )
    from jet_mj.report import gate_lines

    overrides = list(args.overrides)
    if args.duration is not None:
        overrides.append(f"duration_s={args.duration}")
    out = _writable_out(args.out)
    bar = _RunBar("compare-solvers", args.quiet)
    from jet_mj.output_folder import locked

    with locked(out):  # one comparison per folder at a time
        try:
            doc = run_compare_solvers(args.scenario, runs=args.runs, out_dir=out,
                                      seeds=args.seeds or list(DEFAULT_SEEDS),
                                      workers=args.workers, overrides=overrides,
                                      progress=bar.update,
                                      command=getattr(args, "command_line", None))
        finally:
            bar.close()
    print("\n".join(gate_lines(doc)))
    print(f"{out}/{SOLVERS_FILE}")
    print(f"{out}/{SOLVERS_PNG}")
    return EXIT_OK


def _cmd_study(args: argparse.Namespace) -> int:
    out = _writable_out(args.out)
    from jet_mj.experiments.studies import run_study

    # Units are episodes, or batches of the covariance study's Monte Carlo runs.
    bar = _RunBar(f"study {args.name}", args.quiet, unit="job")
    try:
        run_study(args.name, out, quick=args.quick, progress=bar.update,
                  command=getattr(args, "command_line", None))
    finally:
        bar.close()
    print(f"{out}/study.json")
    return EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    out = _writable_out(args.out)
    from jet_mj.bench import format_table, run_bench

    tic = time.perf_counter()

    def say(msg: str) -> None:  # the bench's parts take minutes each: say which is running
        if not args.quiet:
            m, sec = divmod(int(time.perf_counter() - tic), 60)
            print(f"jet-mj bench [{m:02d}:{sec:02d}] {msg}", file=sys.stderr, flush=True)

    print(format_table(run_bench(out, quick=args.quick, progress=say,
                                 command=getattr(args, "command_line", None))))
    print(f"{out}/bench.json")
    print(f"{out}/bench.png")
    return EXIT_OK


def _cmd_report(args: argparse.Namespace) -> int:
    from jet_mj.report import ReportError, render

    try:
        text = render(args.files, headline=args.headline, table=args.table)
    except ReportError as exc:
        raise BadInput(str(exc)) from None
    sys.stdout.write(text)
    return EXIT_OK


def _cmd_validate_physics(args: argparse.Namespace) -> int:
    out = _writable_out(args.out)
    from jet_mj.atomic_io import write_json_atomic
    from jet_mj.physics_validation import validate_physics

    report = validate_physics()
    write_json_atomic(out / "physics.json", report)
    print(f"{out}/physics.json: {'all checks pass' if report['all_pass'] else 'CHECKS FAIL'}")
    return EXIT_OK if report["all_pass"] else EXIT_INTERNAL


COMMANDS = {"scenarios": _cmd_scenarios, "run": _cmd_run, "montecarlo": _cmd_montecarlo,
            "calibrate": _cmd_calibrate, "compare-solvers": _cmd_compare_solvers,
            "study": _cmd_study, "bench": _cmd_bench, "report": _cmd_report,
            "validate-physics": _cmd_validate_physics, "plot": _cmd_plot}


#: The commands that end on SIGINT and SIGTERM with exit 130 and 143
#: (:mod:`jet_mj.interrupts`); the others keep Python's default handling.
INTERRUPTIBLE = ("run", "montecarlo", "calibrate", "compare-solvers", "study", "bench")


def _interrupted(exc: BaseException) -> int:
    from jet_mj import interrupts

    stop = interrupts.as_interrupt(exc) or interrupts.Interrupted(2)
    print(f"jet-mj: interrupted by {stop.signal_name}; finished work is kept, nothing "
          f"half-written", file=sys.stderr)
    return stop.exit_code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``jet-mj`` console script; returns the exit code."""
    from jet_mj import interrupts
    from jet_mj.output_folder import FolderLocked
    from jet_mj.scenario import ScenarioError

    restore = None
    try:
        args = build_parser().parse_args(argv)
        if args.command in INTERRUPTIBLE:
            restore = interrupts.install()
        from jet_mj.experiments.provenance import command_line

        args.command_line = command_line(argv)
        code = COMMANDS[args.command](args)
        if interrupts.received() is not None:
            # A library caught the interrupt and the command went on: its results
            # are not the uninterrupted ones, so it does not end as done.
            return _interrupted(interrupts.Interrupted(interrupts.received()))
        return code
    except (BadInput, ScenarioError, FolderLocked) as exc:
        if interrupts.received() is not None:
            return _interrupted(exc)
        print(f"jet-mj: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    except Exception as exc:  # an internal error: say so, keep the trace for a bug report
        if interrupts.received() is not None:  # a library's error made of the signal
            return _interrupted(exc)
        print(f"jet-mj: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        if os.environ.get("JET_MJ_TRACEBACK"):
            traceback.print_exc()
        else:
            print("jet-mj: set JET_MJ_TRACEBACK=1 to see the traceback", file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if restore is not None:
            restore()


if __name__ == "__main__":
    sys.exit(main())

