"""One writer per output folder, and a run folder that always holds exactly one run's files.

:func:`locked` takes an exclusive ``fcntl.flock`` lock on ``DIR/.jet-mj.lock``
for as long as a command writes into ``DIR``; a second process that asks for
the same folder gets :class:`FolderLocked` at once (the command line makes it
exit 2). The lock belongs to the open file, so it ends with the process, even
a killed one; the empty lock file stays in the folder.

:func:`staged` gives a run a fresh staging folder, ``DIR/.staging-<pid>-<random>/``,
to write into. When the run is complete, the previous run's files (``owned``)
leave ``DIR`` and the new ones move in, one ``rename`` each, with signals
deferred (:func:`jet_mj.interrupts.deferred`). When the run fails or is
interrupted, the staging folder is deleted and ``DIR`` keeps the previous
run's files untouched. Staging folders of a process that was killed are
deleted by the next :func:`staged` on the folder (it holds the lock, so no
live process owns them).
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from jet_mj import interrupts

#: The lock file every command that writes into a folder holds.
LOCK_NAME = ".jet-mj.lock"

#: Prefixes of the staging folder and of the folder the old files pass through.
STAGING_PREFIX, OLD_PREFIX = ".staging-", ".replaced-"

#: The files and folders of a ``jet-mj run`` output folder (``figures`` is what
#: ``jet-mj plot`` draws from the run's ``trajectory.npz``).
RUN_OUTPUTS = ("metrics.json", "scenario.toml", "trajectory.npz", "recording.rrd",
               "video.mp4", "video.json", "figures")


class FolderLocked(Exception):
    """Another process writes into the folder; the message is one line naming it."""


@contextmanager
def locked(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold the exclusive lock on ``folder`` (created if needed) for the block.

    Parameters
    ----------
    folder : the output folder.

    Yields
    ------
    The folder, as a :class:`~pathlib.Path`.

    Raises
    ------
    FolderLocked
        When another process holds the lock.
    OSError
        When the lock file cannot be created.
    """
    path = Path(folder)
    path.mkdir(parents=True, exist_ok=True)
    fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise FolderLocked(f"{path}: another jet-mj process is writing into this "
                               f"folder; wait for it to end or use another --out") from None
        yield path
    finally:
        os.close(fd)  # releases the lock


def _remove_stale(folder: Path) -> None:
    """Delete staging leftovers of killed processes (call with the lock held)."""
    for entry in folder.iterdir():
        if entry.name.startswith((STAGING_PREFIX, OLD_PREFIX)) and entry.is_dir() \
                and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)


def _replace(folder: Path, staging: Path, owned: Sequence[str]) -> None:
    """Move ``owned`` out of ``folder`` and everything in ``staging`` into it."""
    old = Path(tempfile.mkdtemp(prefix=f"{OLD_PREFIX}{os.getpid()}-", dir=folder))
    try:
        for name in owned:
            src = folder / name
            if src.exists() or src.is_symlink():
                os.rename(src, old / name)
        for entry in sorted(staging.iterdir()):
            os.rename(entry, folder / entry.name)
    finally:
        shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged(folder: str | os.PathLike[str], owned: Sequence[str] = RUN_OUTPUTS
           ) -> Iterator[Path]:
    """A fresh staging folder for the block; its files replace ``folder``'s at the end.

    Parameters
    ----------
    folder : the output folder (it exists; hold :func:`locked` on it).
    owned : names in ``folder`` that belong to a run: all of them leave ``folder``
        when the new files move in, whether or not the new run writes them.

    Yields
    ------
    The staging folder (empty).

    Notes
    -----
    An exception (or an interrupt) in the block deletes the staging folder and
    leaves ``folder`` as it was. Only a SIGKILL during the final renames (well
    under a millisecond) can leave a mix.
    """
    target = Path(folder)
    _remove_stale(target)
    staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-", dir=target))
    try:
        yield staging
        interrupts.pending()  # never put a run in place that a signal disturbed
        with interrupts.deferred():
            _replace(target, staging, owned)
    finally:
        with interrupts.deferred():
            shutil.rmtree(staging, ignore_errors=True)


__all__ = ["LOCK_NAME", "OLD_PREFIX", "RUN_OUTPUTS", "STAGING_PREFIX", "FolderLocked",
           "locked", "staged"]
