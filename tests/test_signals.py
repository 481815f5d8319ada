"""SIGINT and SIGTERM end a run or a sweep with exit 130 / 143; one writer per output folder.

* A signal inside an IPOPT solve lets the solve finish and is raised after it
  (:func:`jet_mj.interrupts.solving`): CasADi never sees it, so it never becomes
  a solver failure that changes the run's results; in an episode, the
  traceback runs through JET's solve.
* ``jet-mj run`` sent SIGINT at seeded random times exits 130 with one line on
  stderr, and the folder keeps the previous run's complete files, byte for
  byte; a run that finished first has the uninterrupted run's digest.
* SIGTERM with the recording on: exit 143, no temporary file, no staging folder.
* Two runs on one folder: one completes (its recording verifies), the other
  exits 2 naming the folder; the folder holds one run's files.
* A parallel sweep sent SIGINT keeps its finished runs and resumes to the
  summary of an uninterrupted sweep, on the process and the Ray backend; a
  calibration sent SIGTERM exits 143 and resumes.
* A study sent SIGINT or SIGTERM (to its process group, workers and all)
  exits 130 or 143 and a bench sent SIGTERM 143, with no ``study.json`` or
  ``bench.json`` and no temporary file.
* The staging folder replaces a whole run, a failed run changes nothing, and
  a killed run's staging folder goes with the next run.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from jet_mj import interrupts
from jet_mj.experiments.montecarlo import read_runs, summary_without_timings
from jet_mj.output_folder import LOCK_NAME, STAGING_PREFIX, locked, staged
from jet_mj.scenario import load_scenario

CLI = [sys.executable, "-m", "jet_mj.cli"]
RUN = [*CLI, "run", "paper-multi", "--quiet"]


def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([*args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 120.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, out, err


def _tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (hidden ones too) -> its SHA-256."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _leftovers(folder: Path) -> list[str]:
    """Temporary files and staging folders anywhere under ``folder``."""
    return [str(p) for p in folder.rglob("*")
            if p.name.endswith(".tmp") or p.name.startswith((STAGING_PREFIX, ".replaced-"))]


def _wait_for(condition, proc: subprocess.Popen, what: str, timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert proc.poll() is None, f"ended before {what}: {proc.communicate()[1]}"
        assert time.monotonic() < deadline, f"no {what} after {timeout} s"
        time.sleep(0.05)


def _nlp(n: int = 3000):
    """An IPOPT problem whose solve takes a good fraction of a second."""
    import casadi as ca

    x = ca.MX.sym("x", n)
    f = ca.sumsqr(x - ca.DM.ones(n)) + ca.sum1(ca.sin(x) ** 4)
    g = ca.vertcat(*[x[i] * x[i + 1] for i in range(n - 1)])
    return ca.nlpsol("slow", "ipopt", {"x": x, "f": f, "g": g},
                     {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                      "ipopt.max_iter": 100000, "ipopt.tol": 1e-30})


def test_a_signal_inside_an_ipopt_solve_is_raised_after_it(capfd: pytest.CaptureFixture
                                                           ) -> None:
    solver = _nlp()
    statuses: list[str] = []
    restore = interrupts.install()
    timer = threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT))
    try:
        timer.start()
        with pytest.raises(interrupts.Interrupted) as caught:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                with interrupts.solving():
                    solver(x0=0.3 + 1e-3 * len(statuses), lbg=0.01, ubg=10)
                    statuses.append(solver.stats()["return_status"])
                    during = interrupts.received()  # it arrived during this solve
    finally:
        timer.cancel()
        restore()
    assert caught.value.exit_code == 130 and caught.value.signal_name == "SIGINT"
    assert during == signal.SIGINT, "the signal arrived between solves; make the NLP larger"
    # The solve the signal arrived in ran to its own end: IPOPT was never told.
    assert "NonIpopt_Exception_Thrown" not in statuses, statuses
    assert "KeyboardInterrupt" not in capfd.readouterr().err


def test_solving_turns_sigint_into_an_interrupt_without_install() -> None:
    """A library caller with Python's default SIGINT handler gets the interrupt too."""
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        pytest.skip("SIGINT has another handler here")
    solver = _nlp(1500)
    timer = threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT))
    statuses: list[str] = []
    try:
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            for k in range(1000):
                with interrupts.solving():
                    solver(x0=0.3 + 1e-3 * k, lbg=0.01, ubg=10)
                    statuses.append(solver.stats()["return_status"])
                    during = interrupts.received()
    finally:
        timer.cancel()
    assert during == signal.SIGINT, "the signal arrived between solves; make the NLP larger"
    assert "NonIpopt_Exception_Thrown" not in statuses
    assert interrupts.received() is None  # nothing left behind for the caller's next call
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.fixture(scope="module")
def previous_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, float]:
    """An uninterrupted 20 s run with its recording: (folder, digest, wall time s)."""
    out = tmp_path_factory.mktemp("previous") / "run"
    tic = time.monotonic()
    code, _, err = _finish(_start(*RUN, "--duration", "20", "--out", str(out)), timeout=900)
    assert code == 0, err
    wall = time.monotonic() - tic
    return out, json.loads((out / "metrics.json").read_text())["digest"], wall


@pytest.mark.slow
def test_sigint_at_random_times_exits_130_and_keeps_the_previous_run(
        previous_run: tuple[Path, str, float], tmp_path: Path) -> None:
    previous, digest, wall = previous_run
    rng = random.Random(27)
    codes = []
    for k in range(4):
        out = tmp_path / f"run{k}"
        shutil.copytree(previous, out)
        before = _tree(out)
        proc = _start(*RUN, "--duration", "20", "--out", str(out))
        time.sleep(rng.uniform(1.5, 0.85 * wall))
        proc.send_signal(signal.SIGINT)
        code, _, err = _finish(proc, timeout=60)
        codes.append(code)
        assert not _leftovers(out), _leftovers(out)
        if code == 0:  # it had finished: then exactly as uninterrupted
            assert json.loads((out / "metrics.json").read_text())["digest"] == digest
            continue
        assert code == 130, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "SIGINT" in lines[0], err
        assert _tree(out) == before, "the interrupted run changed the folder"
    assert codes.count(130) >= 2, codes


@pytest.mark.slow
def test_sigterm_with_recording_exits_143_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _start(*RUN, "--duration", "20", "--out", str(out))

    def recording() -> bool:
        return any(out.glob(f"{STAGING_PREFIX}*/.recording.rrd.*.tmp"))

    _wait_for(recording, proc, "recording")
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    code, _, err = _finish(proc, timeout=60)
    assert code == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "SIGTERM" in lines[0], err
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]


def _rerun_verify(path: Path) -> None:
    exe = shutil.which("rerun", path=f"{Path(sys.executable).parent}{os.pathsep}"
                                       f"{os.environ.get('PATH', '')}")
    if exe is None:
        return
    proc = subprocess.run([exe, "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.slow
def test_two_runs_on_one_folder_one_completes_the_other_exits_2(tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = _start(*RUN, "--duration", "3", "--seed", "1", "--out", str(out))
    _wait_for(lambda: any(out.glob(f"{STAGING_PREFIX}*")), first, "staging folder")
    second = _start(*RUN, "--duration", "3", "--seed", "2", "--out", str(out))
    code2, _, err2 = _finish(second)
    code1, _, err1 = _finish(first, timeout=600)
    assert code1 == 0, err1
    assert code2 == 2, err2
    lines = err2.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0], err2
    names = {p.name for p in out.iterdir()}
    assert names == {LOCK_NAME, "metrics.json", "scenario.toml", "trajectory.npz",
                     "recording.rrd"}, names
    metrics = json.loads((out / "metrics.json").read_text())
    assert load_scenario(str(out / "scenario.toml")).seed == 1 == metrics["seed"]
    _rerun_verify(out / "recording.rrd")

    # The next run replaces the whole set: no recording.rrd of the run before.
    code, _, err = _finish(_start(*RUN, "--duration", "1", "--seed", "3", "--no-rerun",
                                  "--out", str(out)), timeout=600)
    assert code == 0, err
    assert {p.name for p in out.iterdir()} == {LOCK_NAME, "metrics.json", "scenario.toml",
                                               "trajectory.npz"}
    assert load_scenario(str(out / "scenario.toml")).seed == 3


@pytest.mark.parametrize("command", [
    ["run", "paper-multi", "--duration", "1"],
    ["montecarlo", "paper-multi", "--runs", "1", "--duration", "1"],
    ["calibrate", "paper-multi", "--runs", "1", "--levels", "0.5", "--duration", "1"],
], ids=["run", "montecarlo", "calibrate"])
def test_a_locked_folder_is_exit_2_naming_it(command: list[str], tmp_path: Path) -> None:
    out = tmp_path / "out"
    with locked(out):
        proc = subprocess.run([*CLI, *command, "--quiet", "--out", str(out)],
                              capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0] and "another jet-mj" in lines[0]
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]


SWEEP = [*CLI, "montecarlo", "paper-multi", "--runs", "3", "--duration", "2", "--quiet"]


@pytest.mark.slow
def test_sigint_to_a_parallel_sweep_keeps_its_runs_and_resumes(tmp_path: Path) -> None:
    reference = tmp_path / "reference"
    code, _, err = _finish(_start(*SWEEP, "--workers", "1", "--out", str(reference)),
                           timeout=900)
    assert code == 0, err
    expected = json.loads((reference / "summary.json").read_text())

    out = tmp_path / "sweep"
    proc = _start(*SWEEP, "--workers", "2", "--out", str(out))
    runs = out / "runs.jsonl"
    _wait_for(lambda: runs.exists() and runs.read_text().count("\n") >= 1, proc, "a run")
    proc.send_signal(signal.SIGINT)
    code, _, err = _finish(proc, timeout=60)
    assert code == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "SIGINT" in lines[0], err
    on_disk = read_runs(runs)
    assert on_disk.damaged == () and not on_disk.unterminated and 1 <= len(on_disk.done) < 3
    assert not (out / "summary.json").exists() and not _leftovers(out)

    code, _, err = _finish(_start(*SWEEP, "--workers", "2", "--out", str(out)), timeout=900)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resume"]["reused_runs"] == len(on_disk.done)
    assert summary_without_timings(summary) == summary_without_timings(expected)
    assert not _leftovers(out)


def _one_jet_mj_line(err: str, name: str) -> None:
    """stderr holds no traceback and one line of jet-mj's, the last, naming the signal
    (Ray announces the local instance it starts on a line of its own)."""
    assert "Traceback" not in err, err
    ours = [line for line in err.strip().splitlines() if line.startswith("jet-mj")]
    assert len(ours) == 1 and name in ours[0] and err.strip().endswith(ours[0]), err


@pytest.mark.slow
def test_sigint_to_a_ray_sweep_keeps_its_runs_and_resumes(tmp_path: Path) -> None:
    """As the process pool above, on the Ray backend: Ctrl-C (to the whole process
    group, Ray's processes too) cancels the tasks and shuts the local Ray down."""
    if not os.environ.get("CI"):  # scripts/bootstrap installs the extra in CI
        pytest.importorskip("ray", reason="the ray extra is not installed")
    reference = tmp_path / "reference"
    code, _, err = _finish(_start(*SWEEP, "--workers", "1", "--out", str(reference)),
                           timeout=900)
    assert code == 0, err
    expected = json.loads((reference / "summary.json").read_text())

    out = tmp_path / "sweep"
    ray_sweep = [*SWEEP, "--backend", "ray", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(ray_sweep, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    runs = out / "runs.jsonl"
    _wait_for(lambda: runs.exists() and runs.read_text().count("\n") >= 1, proc, "a run")
    os.killpg(proc.pid, signal.SIGINT)
    code, _, err = _finish(proc, timeout=120)
    assert code == 130, err
    _one_jet_mj_line(err, "SIGINT")
    on_disk = read_runs(runs)
    assert on_disk.damaged == () and not on_disk.unterminated and 1 <= len(on_disk.done) < 3
    assert not (out / "summary.json").exists() and not _leftovers(out)

    code, _, err = _finish(_start(*ray_sweep), timeout=900)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resume"]["reused_runs"] == len(on_disk.done)
    assert summary_without_timings(summary) == summary_without_timings(expected)
    assert not _leftovers(out)


def _write_run(folder: Path, tag: str, names: tuple[str, ...]) -> None:
    for name in names:
        (folder / name).write_text(tag)


def test_staging_replaces_the_whole_previous_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with locked(out), staged(out) as stage:
        _write_run(stage, "old", ("metrics.json", "recording.rrd", "trajectory.npz"))
    (out / "notes.txt").write_text("mine")  # not a run's file: it stays
    with locked(out), staged(out) as stage:
        _write_run(stage, "new", ("metrics.json", "trajectory.npz"))
    assert {p.name: p.read_text() for p in out.iterdir() if p.name != LOCK_NAME} == {
        "metrics.json": "new", "trajectory.npz": "new", "notes.txt": "mine"}


def test_a_failed_run_leaves_the_previous_files_and_no_staging(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with locked(out), staged(out) as stage:
        _write_run(stage, "old", ("metrics.json", "recording.rrd"))
    before = _tree(out)
    with pytest.raises(RuntimeError), locked(out), staged(out) as stage:
        _write_run(stage, "new", ("metrics.json",))
        raise RuntimeError("the run failed")
    assert _tree(out) == before and not _leftovers(out)


def test_a_killed_run_s_staging_folder_goes_with_the_next_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    stale = out / f"{STAGING_PREFIX}999999-x"  # what a SIGKILLed run leaves
    stale.mkdir(parents=True)
    (stale / "metrics.json").write_text("half")
    with locked(out), staged(out) as stage:
        _write_run(stage, "new", ("metrics.json",))
    assert not _leftovers(out) and (out / "metrics.json").read_text() == "new"


def test_the_lock_is_per_folder_and_ends_with_the_holder(tmp_path: Path) -> None:
    with locked(tmp_path / "a"):
        with locked(tmp_path / "b"):
            pass
        holder = subprocess.run([sys.executable, "-c", (
            "import sys; from jet_mj.output_folder import locked, FolderLocked\n"
            "try:\n    locked(sys.argv[1]).__enter__()\nexcept FolderLocked as e:\n"
            "    print(e); sys.exit(2)\n"), str(tmp_path / "a")],
            capture_output=True, text=True, timeout=60)
        assert holder.returncode == 2 and str(tmp_path / "a") in holder.stdout
    with locked(tmp_path / "a"):  # free again
        pass


@pytest.mark.slow
def test_sigterm_to_a_calibration_exits_143_and_it_resumes(tmp_path: Path) -> None:
    out = tmp_path / "cal"
    args = [*CLI, "calibrate", "paper-multi", "--levels", "0.5", "0.8", "--runs", "2",
            "--duration", "2", "--quiet", "--out", str(out)]
    proc = _start(*args)
    _wait_for(lambda: any(p.stat().st_size for p in out.glob("level-*/runs.jsonl")), proc,
              "a run")
    proc.send_signal(signal.SIGTERM)
    code, _, err = _finish(proc, timeout=60)
    assert code == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "SIGTERM" in lines[0], err
    assert not _leftovers(out) and not (out / "calibration.json").exists()
    code, _, err = _finish(_start(*args), timeout=900)
    assert code == 0, err
    report = json.loads((out / "calibration.json").read_text())
    assert report and not _leftovers(out)


def _interrupt_after_start(args: list[str], out: Path, signum: int, delay_s: float,
                           tmp: Path, *, group: bool = False) -> tuple[int, str]:
    """Start ``args`` (temporary files under ``tmp``), wait until it has made ``out`` (its
    handlers are installed by then), send ``signum`` ``delay_s`` later, to its whole
    process group with ``group`` (as a terminal's Ctrl-C); (exit code, stderr)."""
    tmp.mkdir()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(tmp)}, start_new_session=group)
    _wait_for(out.exists, proc, str(out))
    time.sleep(delay_s)
    assert proc.poll() is None, f"ended before the signal: {proc.communicate()[1]}"
    if group:
        os.killpg(proc.pid, signum)
    else:
        proc.send_signal(signum)
    code, _, err = _finish(proc, timeout=60)
    return code, err


@pytest.mark.parametrize(("study", "signum"), [("covariance", signal.SIGINT),
                                               ("control-authority", signal.SIGTERM)])
def test_a_signal_to_a_study_exits_130_or_143_and_writes_nothing(study: str, signum: int,
                                                                 tmp_path: Path) -> None:
    """The signal reaches the study's whole process group, as a terminal's Ctrl-C or a
    process manager's SIGTERM does: control-authority runs its episodes in a process
    pool, whose workers leave it to the study. One line, nothing written."""
    out = tmp_path / "study"
    args = [*CLI, "study", study, "--quiet", "--out", str(out)]
    if study == "control-authority":
        args.append("--quick")
    # Both take many seconds: 3 s in, they are computing (control-authority's workers
    # have started).
    code, err = _interrupt_after_start(args, out, signum, 3.0, tmp_path / "tmp", group=True)
    name = signal.Signals(signum).name
    assert code == 128 + signum, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and name in lines[0], err
    assert not (out / "study.json").exists() and not _leftovers(out)
    assert not list(out.iterdir()) and not list((tmp_path / "tmp").iterdir())


def test_sigterm_to_a_bench_exits_143_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    code, err = _interrupt_after_start([*CLI, "bench", "--quick", "--quiet", "--out",
                                        str(out)], out, signal.SIGTERM, 2.0, tmp_path / "tmp")
    assert code == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "SIGTERM" in lines[0], err
    assert not (out / "bench.json").exists() and not _leftovers(out)
    # The bench's own temporary folders (episodes, recordings, sweeps) are gone too.
    assert not list(out.iterdir()) and not list((tmp_path / "tmp").iterdir())


@pytest.mark.slow
def test_an_interrupt_in_a_planner_solve_is_raised_where_the_solve_returns() -> None:
    """In process, so the traceback shows where: JET's NBV or path solve, not a failure."""
    import traceback

    from jet_mj.episode import run_episode

    scenario = load_scenario("paper-multi", ["duration_s=20"])
    rng = random.Random(5)
    places = []
    for _ in range(6):
        restore = interrupts.install()
        timer = threading.Timer(rng.uniform(1.0, 4.0), os.kill, (os.getpid(), signal.SIGINT))
        try:
            timer.start()
            with pytest.raises(interrupts.Interrupted) as caught:
                run_episode(scenario)
        finally:
            timer.cancel()
            restore()
        frames = [(Path(f.filename).name, f.name) for f in
                  traceback.extract_tb(caught.value.__traceback__)]
        places.append(frames)
        if ("interrupts.py", "solving") in frames:
            solver = [name for name, _ in frames if name in ("nbv.py", "path.py")]
            assert solver, frames  # raised by the block around a planner's solve
            break
    else:
        pytest.fail(f"no interrupt landed in a solve: {[p[-2:] for p in places]}")


def test_a_signal_a_library_swallowed_still_ends_the_work(tmp_path: Path) -> None:
    """A library that catches the interrupt (as CasADi does inside its calls) does not
    make it vanish: the next episode step, run line or staged run raises it again."""
    restore = interrupts.install()
    try:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.5)  # the handler raises here
        except KeyboardInterrupt:
            pass  # what a library's catch-all does
        assert interrupts.received() == signal.SIGTERM
        with pytest.raises(interrupts.Interrupted) as caught:
            interrupts.pending()
        assert caught.value.exit_code == 143
        out = tmp_path / "run"
        out.mkdir()
        with pytest.raises(interrupts.Interrupted), staged(out) as stage:
            (stage / "metrics.json").write_text("{}")
        assert not (out / "metrics.json").exists()
    finally:
        restore()
    interrupts.pending()  # nothing received after restore: no error
