"""SIGINT and SIGTERM as one exception, :class:`Interrupted`, that no solver swallows.

:func:`install` (the command line calls it) puts a handler on both signals.
The handler records the signal and raises :class:`Interrupted`, a
:class:`KeyboardInterrupt`, so no ``except Exception`` stops it. It raises
once: a second signal while the first one's clean-up runs is only recorded,
so the clean-up (removing temporary files) finishes.

Two kinds of block hold the exception back:

* :func:`solving` wraps a solver call. CasADi's IPOPT interface polls for
  signals between iterations and, when the poll raises, stops the solve and
  returns a failure status (``NonIpopt_Exception_Thrown``) after printing a
  warning: the interrupt would become a solver failure and the run would go
  on with other results. Inside :func:`solving` the handler only records the
  signal, the solve runs to its end (tens of milliseconds in JET) and
  :class:`Interrupted` is raised when the block ends, before anyone sees
  the solution. Where :func:`install` was not called (a library caller with
  Python's default SIGINT handler), :func:`solving` records SIGINT for the
  block all the same and raises it at the block's end.
* :func:`deferred` wraps the few steps that must not stop half way, such as
  moving a finished run's files into place; :class:`Interrupted` is raised at
  its end.

Exit codes: :attr:`Interrupted.exit_code` is 128 + the signal number (130
for SIGINT, 143 for SIGTERM), what a shell reports for a death by that signal.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

#: The signals that end a run.
SIGNALS = (signal.SIGINT, signal.SIGTERM)

_received: int | None = None  # the first signal since install()
_raised = False  # Interrupted was raised for it
_defer_depth = 0


class Interrupted(KeyboardInterrupt):
    """The process received SIGINT or SIGTERM.

    Parameters
    ----------
    signum : the signal number.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(int(signum))
        self.signum = int(signum)

    @property
    def signal_name(self) -> str:
        """``"SIGINT"`` or ``"SIGTERM"``."""
        try:
            return signal.Signals(self.signum).name
        except ValueError:
            return f"signal {self.signum}"

    @property
    def exit_code(self) -> int:
        """The shell's code for a death by this signal: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum

    def __str__(self) -> str:
        return f"interrupted by {self.signal_name}"


def _raise() -> None:
    global _raised
    _raised = True
    raise Interrupted(_received if _received is not None else signal.SIGINT)


def _handler(signum: int, _frame: FrameType | None) -> None:
    global _received
    if _received is None:
        _received = signum
    if _defer_depth == 0 and not _raised:
        _raise()


def _reset() -> None:
    global _received, _raised, _defer_depth
    _received, _raised, _defer_depth = None, False, 0


def install() -> Callable[[], None]:
    """Handle SIGINT and SIGTERM in this process; returns a function that restores the
    previous handlers (and forgets the signal received).

    Clears any signal recorded earlier. Outside the main thread (where Python
    cannot set handlers) nothing is installed and the returned function does nothing.
    """
    _reset()
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous: dict[int, Any] = {s: signal.signal(s, _handler) for s in SIGNALS}

    def restore() -> None:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _reset()

    return restore


def ignore() -> None:
    """Ignore SIGINT and SIGTERM in this process: a worker whose parent decides when it
    ends (Ctrl-C reaches the whole process group)."""
    for s in SIGNALS:
        signal.signal(s, signal.SIG_IGN)


def received() -> int | None:
    """The first signal received since :func:`install`, or ``None``."""
    return _received


def check() -> None:
    """Raise :class:`Interrupted` if a signal arrived and was not raised yet.

    Raises
    ------
    Interrupted
        When SIGINT or SIGTERM was received since :func:`install`.
    """
    if _received is not None and not _raised:
        _raise()


def pending() -> None:
    """Raise :class:`Interrupted` if a signal arrived, even one already raised that a
    library caught and turned into its own error or a fallback.

    For the points where work would go on or become an output: the next episode
    step, a run line appended, a run's files moved into place, a result file
    written. Inside a :func:`deferred` block it does nothing (the block raises at
    its end).

    Raises
    ------
    Interrupted
        When SIGINT or SIGTERM was received since :func:`install`.
    """
    global _raised
    if _received is not None and _defer_depth == 0:
        _raised = True
        raise Interrupted(_received)


def as_interrupt(exc: BaseException) -> Interrupted | None:
    """``exc`` as the :class:`Interrupted` it stands for, or ``None``.

    An :class:`Interrupted` is itself; any other exception raised after a
    signal arrived (a library that turned the interrupt into its own error, a
    worker pool broken by the same Ctrl-C) stands for that signal; a plain
    :class:`KeyboardInterrupt` stands for SIGINT.
    """
    if isinstance(exc, Interrupted):
        return exc
    if _received is not None:
        return Interrupted(_received)
    if isinstance(exc, KeyboardInterrupt):
        return Interrupted(signal.SIGINT)
    return None


def reraise(exc: BaseException) -> None:
    """Raise the :class:`Interrupted` that ``exc`` stands for when a signal arrived
    since :func:`install`; otherwise return. For an ``except Exception`` that records a
    failure as a value: a library's error made of the signal is the signal.

    Raises
    ------
    Interrupted
        When SIGINT or SIGTERM was received since :func:`install`.
    """
    if _received is not None:
        stop = as_interrupt(exc)
        if stop is exc:
            raise stop
        raise stop from None


def stop_pool(pool: Any) -> None:
    """End a :class:`concurrent.futures.ProcessPoolExecutor` now: cancel what has not
    started and kill the workers (whose work is lost; what they finished is the
    caller's). The workers should run :func:`ignore` as their initializer, so a
    Ctrl-C reaching the whole process group leaves them to this."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.kill()
    pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def deferred() -> Iterator[None]:
    """Run the block to its end even if a signal arrives; raise :class:`Interrupted` after.

    Raises
    ------
    Interrupted
        At the end of the outermost such block, when a signal arrived before or during it.
    """
    global _defer_depth
    _defer_depth += 1
    try:
        yield
    finally:
        _defer_depth -= 1
    if _defer_depth == 0:
        check()


def _own_sigint() -> Callable[[], None] | None:
    """Put the recording handler on SIGINT for a block when Python's default one is there
    (no :func:`install`); returns the restorer, or ``None`` when nothing changed."""
    if threading.current_thread() is not threading.main_thread():
        return None
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return None
    signal.signal(signal.SIGINT, _handler)
    return lambda: signal.signal(signal.SIGINT, signal.default_int_handler)


@contextmanager
def solving() -> Iterator[None]:
    """Wrap a solver call: a signal during it ends the solve normally and raises
    :class:`Interrupted` at the end of the block, never a solver failure.

    Raises
    ------
    Interrupted
        At the end of the block, when a signal arrived before or during it.
    """
    global _received, _raised, _defer_depth
    restore = _own_sigint()
    if restore is None:  # install() was called (or SIGINT is not Python's default)
        with deferred():
            yield
        return
    # A library caller: record SIGINT for this block only, and leave no state behind.
    saved = (_received, _raised, _defer_depth)
    _received, _raised, _defer_depth = None, False, 1
    try:
        yield
    finally:
        restore()
        got = _received
        _received, _raised, _defer_depth = saved
    if got is not None:
        raise Interrupted(got)


__all__ = ["SIGNALS", "Interrupted", "as_interrupt", "check", "deferred", "ignore",
           "install", "pending", "received", "reraise", "solving", "stop_pool"]
