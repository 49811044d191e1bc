"""Guards shared by the serving and the maintenance commands: a writable data directory with
free space, the lock on ``<data>/.running.lock``, and the error they raise.

Imports only the settings, so ``db``, ``backup`` and ``maintenance`` can all use it without a
cycle.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import tempfile
from pathlib import Path

from ..errors import CommandError
from .settings import Settings


class MaintenanceError(CommandError):
    """A serving or maintenance command that cannot proceed (the CLI prints it and exits 2)."""


def ensure_writable(settings: Settings, min_free_bytes: int = 50 * 1024**2) -> Path:
    """Check that the data directory exists (or can be made), can be written and has space.

    Raises
    ------
    MaintenanceError
        With a sentence naming the directory and what to do.
    """
    d = settings.data_dir
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MaintenanceError(f"data directory {d}: cannot be created ({e.strerror}); "
                               "give --data a writable folder") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-probe-", dir=d)
        try:
            os.write(fd, b"x" * 4096)
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as e:
        if e.errno in (errno.ENOSPC, errno.EDQUOT):
            raise MaintenanceError(f"data directory {d.resolve()}: the disk is full; free space "
                                   "or choose another --data folder") from None
        raise MaintenanceError(f"data directory {d.resolve()}: cannot be written ({e.strerror}); "
                               "make it writable or choose another --data folder") from None
    db = d / "chaincal.db"
    if db.exists() and not os.access(db, os.W_OK):
        raise MaintenanceError(f"{db.resolve()}: the database file is read-only; make it writable")
    free = os.statvfs(d).f_bavail * os.statvfs(d).f_frsize
    if free < min_free_bytes:
        raise MaintenanceError(f"data directory {d.resolve()}: only {free // 1024**2} MB free, less than "
                               f"{min_free_bytes // 1024**2} MB; free space or choose another --data folder")
    return d.resolve()


@contextlib.contextmanager
def running_lock(settings: Settings, exclusive: bool = False):
    """A lock on ``<data>/.running.lock``: shared while serving or working, exclusive to restore."""
    path = settings.ensure_data_dir() / ".running.lock"
    fh = open(path, "a+")
    try:
        try:
            fcntl.flock(fh, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
        except BlockingIOError:
            raise MaintenanceError(
                f"a chaincal server or worker is using {settings.data_dir.resolve()}; stop it first"
                if exclusive else f"{settings.data_dir.resolve()} is being restored; try again") from None
        yield
    finally:
        fh.close()
