"""A Monte Carlo sweep killed halfway resumes to the summary of an uninterrupted one.

The sweep (paper-multi, JET, 3 s runs, 4 runs, one worker) runs in a child
process; once two runs are on disk it is sent SIGTERM (it ends with exit
143) or SIGKILL, while the third is in flight. Running the same command again
must reuse the finished runs, redo the rest and write a ``summary.json`` equal to the uninterrupted
sweep's, except for its two timing fields
(:data:`jet_mj.experiments.montecarlo.SUMMARY_TIMING_FIELDS`) and the
``resume`` section, which says what was reused. Also: the output files are
written atomically, so a reader never sees half a ``summary.json``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jet_mj.experiments.montecarlo import summary_without_timings
from jet_mj.experiments.run_lines import read_runs

RUNS = 4
ARGS = ["montecarlo", "paper-multi", "--runs", str(RUNS), "--duration", "3", "--workers", "1",
        "--quiet"]


def _sweep(out: Path) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "jet_mj.cli", *ARGS, "--out", str(out)],
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr
    return proc


def _good_lines(path: Path) -> int:
    if not path.exists():
        return 0
    return sum(1 for line in path.read_text().splitlines() if line.strip())


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("uninterrupted")
    _sweep(out)
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_killed_sweep_resumes_to_the_same_summary(sig: signal.Signals, reference: dict,
                                                  tmp_path: Path) -> None:
    out = tmp_path / "mc"
    proc = subprocess.Popen([sys.executable, "-m", "jet_mj.cli", *ARGS, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 1200
        while _good_lines(out / "runs.jsonl") < RUNS // 2:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "the sweep did not get halfway"
            time.sleep(0.05)
        os.kill(proc.pid, sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # SIGTERM is handled (exit 143, jet_mj.interrupts); SIGKILL cannot be.
    assert proc.returncode == (143 if sig == signal.SIGTERM else -sig)  # not finished
    on_disk = read_runs(out / "runs.jsonl")
    assert on_disk.damaged == () and RUNS // 2 <= len(on_disk.done) < RUNS
    assert not (out / "summary.json").exists()  # written only at the end

    resumed = _sweep(out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resume"]["reused_runs"] == len(on_disk.done)
    assert summary_without_timings(summary) == summary_without_timings(reference)
    assert summary["planners"]["jet"]["runs"] == RUNS and summary["planners"]["jet"]["errors"] == 0
    assert not list(out.glob(".*.tmp")), "a temporary file was left behind"
    assert "damaged" not in resumed.stderr


WRITER = """
import json, sys
from jet_mj.atomic_io import write_json_atomic
docs = [{"n": k, "pad": [k] * 200_000} for k in range(2)]
write_json_atomic(sys.argv[1], docs[1])
print("ready", flush=True)
k = 0
while True:
    write_json_atomic(sys.argv[1], docs[k % 2])
    k += 1
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_atomic_json_write_survives_a_kill_at_any_moment(sig: signal.Signals,
                                                         tmp_path: Path) -> None:
    """summary.json and metrics.json are written this way: old or new, never half.

    (A kill between the temporary file's creation and its rename can leave a
    ``.summary.json.*.tmp`` beside it; the target itself is always whole.)
    """
    target = tmp_path / "summary.json"
    for delay in (0.3, 0.55, 0.8):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)],
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(delay)
        proc.send_signal(sig)
        proc.wait(timeout=30)
        doc = json.loads(target.read_text())
        assert doc["n"] in (0, 1) and doc["pad"] == [doc["n"]] * 200_000
