"""The robots' path solves spread over worker processes, with the plans unchanged.

A planning step solves one path OCP per robot (:class:`PathOptimizer`), and the
solves are independent. Threads cannot run them side by side: CasADi's IPOPT
and MUMPS serialise (docs/benchmarks.md, "Threads").
Processes can. :class:`PathSolverPool` keeps robot ``i``'s optimiser in
process ``i % workers`` for the whole episode (process 0 is the planner's
own), so each optimiser sees the same calls in the same order as in a serial
run, and its warm starts and fallbacks evolve the same way: the plans and the
metrics are the same bit for bit (``tests/test_path_pool.py``). This speeds
up one episode on a machine with idle cores; a Monte Carlo sweep already
keeps the cores busy with whole episodes, so it runs its episodes serially.

What crosses a process boundary per step: each remote robot's solve arguments
(the untracked mixture is the bulk, some tens of kB) and its
:class:`~jet_mj.planning.path.PathSolution` back. A worker is a fresh
interpreter (``python -m jet_mj.planning.path_pool FD``) talking over a
socket pair: unlike ``multiprocessing``'s ``spawn`` it does not re-import the
caller's main script (which would need an ``if __name__ == "__main__"``
guard), and unlike ``fork`` it inherits no thread of the caller (Rerun's,
the video's). Each worker builds its own NLP (about 0.4 s; the compiled
derivative functions come from the on-disk cache).
"""

from __future__ import annotations

import socket
import subprocess
import sys
import traceback
import weakref
from collections.abc import Mapping
from multiprocessing.connection import Connection
from typing import Any

from controllers import DiffDriveLimits
from jet_mj import interrupts
from jet_mj.planning.path import PathOptimizer, PathParams, PathSolution, PathStats
from jet_mj.sensing.detector import DetectionModel


class PathWorkerError(RuntimeError):
    """A path worker raised (its traceback is in the message) or died."""


def _serve(conn: Connection) -> None:
    """A worker: one optimiser per robot it owns; solve what each message asks.

    A worker runs in a process group of its own and ignores SIGINT and SIGTERM: the
    planner's process decides (:mod:`jet_mj.interrupts`), and a worker ends
    when told to or when its socket closes (the planner ended or died).
    """
    interrupts.ignore()
    try:
        params, limits, detector, robots = conn.recv()
        optimisers = {i: PathOptimizer(params, limits, detector) for i in robots}
    except BaseException:
        _send(conn, ("error", traceback.format_exc()))
        return
    if not _send(conn, ("ready", None)):
        return
    while (requests := _next(conn)) is not None:
        try:
            out = {i: (optimisers[i].solve(**kwargs), optimisers[i].stats)
                   for i, kwargs in requests.items()}
        except BaseException:  # sent back, raised in the planner's process
            if not _send(conn, ("error", traceback.format_exc())):
                break
            continue
        if not _send(conn, ("ok", out)):
            break  # the planner stopped listening (it was interrupted or ended)
    conn.close()


def _send(conn: Connection, message: Any) -> bool:
    """Send ``message``; False when the planner's end is closed."""
    try:
        conn.send(message)
    except (OSError, ValueError):
        return False
    return True


def _next(conn: Connection) -> Any:
    try:
        return conn.recv()
    except (EOFError, OSError):
        return None


def _shutdown(conns: list[Connection], procs: list[subprocess.Popen]) -> None:
    for conn in conns:
        try:
            conn.send(None)
        except (OSError, ValueError):
            pass
        conn.close()  # a worker still solving sees the closed socket when it answers
    for proc in procs:
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class PathSolverPool:
    """Per-robot :class:`PathOptimizer` instances spread over ``workers`` processes.

    Parameters
    ----------
    params, limits, detector : as for :class:`PathOptimizer`.
    n_robots : team size.
    workers : processes in all, this one included (>= 2; at most ``n_robots`` are used).

    Notes
    -----
    :meth:`close` stops the workers; it also runs when the pool is garbage
    collected or the interpreter exits, and a worker whose socket closes exits.
    """

    def __init__(self, params: PathParams, limits: DiffDriveLimits, detector: DetectionModel,
                 *, n_robots: int, workers: int) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 2:
            raise ValueError(f"path_workers = {workers!r}: a pool needs at least 2")
        self.workers = min(workers, n_robots)
        self._owner = tuple(i % self.workers for i in range(n_robots))
        self.local = {i: PathOptimizer(params, limits, detector)
                      for i in range(n_robots) if self._owner[i] == 0}
        self._stats = {i: PathStats() for i in range(n_robots) if self._owner[i] != 0}
        self._conns: list[Connection] = []
        procs: list[subprocess.Popen] = []
        self.processes = procs  # the workers, for whoever wants to watch them
        self._close = weakref.finalize(self, _shutdown, self._conns, procs)
        for w in range(1, self.workers):
            ours, theirs = socket.socketpair()
            fd = theirs.fileno()
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "jet_mj.planning.path_pool", str(fd)],
                pass_fds=(fd,), stdin=subprocess.DEVNULL, start_new_session=True))
            theirs.close()
            self._conns.append(Connection(ours.detach()))
            robots = tuple(i for i in range(n_robots) if self._owner[i] == w)
            self._conns[-1].send((params, limits, detector, robots))
        for conn in self._conns:
            self._receive(conn)  # "ready": a worker that cannot build fails here

    def _receive(self, conn: Connection) -> Any:
        try:
            kind, payload = conn.recv()
        except (EOFError, OSError) as exc:
            self.close()
            interrupts.check()  # a worker killed by the same signal is that signal
            raise PathWorkerError(f"a path worker died ({type(exc).__name__})") from None
        if kind == "error":
            self.close()  # the other workers' answers to this step are not collected
            interrupts.check()
            raise PathWorkerError(f"a path worker raised:\n{payload}")
        return payload

    def solve(self, requests: Mapping[int, dict[str, Any]]) -> dict[int, PathSolution]:
        """Solve ``{robot: PathOptimizer.solve keyword arguments}``; returns the solutions.

        The workers' robots are sent first, then this process solves its own
        while they run, then their answers are collected.
        """
        batches: list[dict[int, dict[str, Any]]] = [{} for _ in range(self.workers)]
        for i, kwargs in requests.items():
            batches[self._owner[i]][i] = kwargs
        for conn, batch in zip(self._conns, batches[1:], strict=True):
            if batch:
                conn.send(batch)
        out = {i: self.local[i].solve(**kwargs) for i, kwargs in batches[0].items()}
        for conn, batch in zip(self._conns, batches[1:], strict=True):
            if batch:
                for i, (solution, stats) in self._receive(conn).items():
                    out[i] = solution
                    self._stats[i] = stats
        return out

    def stats(self, robot: int) -> PathStats:
        """Robot ``robot``'s counters (a worker's as of its last answer)."""
        return self.local[robot].stats if robot in self.local else self._stats[robot]

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        self._close()


if __name__ == "__main__":  # a worker, started by PathSolverPool with its socket's descriptor
    _serve(Connection(int(sys.argv[1])))
