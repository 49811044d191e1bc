"""Backup and restore of the store, SQLite or PostgreSQL.

==============  =============================================================================
store           backup                                  restore
==============  =============================================================================
SQLite          SQLite's online backup API, all pages   the backup copied over the live file
                in one step (one read transaction: it   (server and workers stopped; the old
                finishes in bounded time however busy   store is kept beside it)
                the site is); works from a read-only
                data directory
PostgreSQL      ``pg_dump --format=custom`` (one        ``pg_restore`` into the emptied
                snapshot; the server keeps serving)     database (no other connection may be
                                                        open; the old database is dumped first
                                                        and kept in the data directory)
==============  =============================================================================

Each backup is written beside its final name, checked (``PRAGMA integrity_check``, or
``pg_restore --list`` naming the chaincal tables), flushed and renamed into place, so ``dest`` is
never a partial file.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import subprocess
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.pool import NullPool

from .db import SqliteReadView, backend_name, display_url
from .locks import MaintenanceError, ensure_writable, running_lock
from .settings import Settings

#: tables whose presence makes a database (or dump) a chaincal store
CHAINCAL_TABLES = {"alembic_version", "images", "calibration_sessions"}


def _stamp() -> str:
    return datetime.now(UTC).strftime("%Y%m%d-%H%M%SZ")


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _fsync_file(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


def sqlite_path(settings: Settings) -> Path:
    """The SQLite file of the store (MaintenanceError for another database)."""
    url = make_url(settings.url)
    if url.get_backend_name() != "sqlite" or not url.database:
        raise MaintenanceError(f"this command works on the SQLite store only (database URL "
                               f"{display_url(settings.url)})")
    return Path(url.database)


def _describe(settings: Settings) -> str:
    if backend_name(settings.url) == "sqlite":
        return str(sqlite_path(settings))
    return display_url(settings.url)


def backup(settings: Settings, dest: Path) -> Path:
    """Back the live store up into ``dest`` (a file, or a folder for a time-stamped file).

    The server may keep running and writing. Returns the path written.
    """
    kind = backend_name(settings.url)
    if kind == "sqlite":
        return _sqlite_backup(settings, Path(dest))
    if kind == "postgresql":
        return _pg_backup(settings, Path(dest))
    raise MaintenanceError(f"backup supports SQLite and PostgreSQL stores, not {kind}; "
                           "use chaincal export-all")


def restore(settings: Settings, src: Path) -> tuple[str, Path | None]:
    """Replace the store by the backup ``src`` (no server or worker may be running).

    Returns (what was restored: the SQLite file or the database URL without password, where the
    replaced store was kept or None).
    """
    kind = backend_name(settings.url)
    if kind == "sqlite":
        live, old = _sqlite_restore(settings, Path(src))
        return str(live), old
    if kind == "postgresql":
        return _pg_restore(settings, Path(src))
    raise MaintenanceError(f"restore supports SQLite and PostgreSQL stores, not {kind}")


def _target(dest: Path, suffix: str) -> tuple[Path, Path]:
    if dest.is_dir():
        dest = dest / f"chaincal-{_stamp()}{suffix}"
    if not dest.parent.is_dir():
        raise MaintenanceError(f"{dest.parent}: no such folder for the backup")
    tmp = dest.with_name(f".{dest.name}.partial")
    tmp.unlink(missing_ok=True)
    return dest, tmp


# ------------------------------------------------------------------------------------------
# SQLite
# ------------------------------------------------------------------------------------------
def _sqlite_backup(settings: Settings, dest: Path) -> Path:
    src_path = sqlite_path(settings)
    if not src_path.is_file():
        raise MaintenanceError(f"no database at {src_path}; nothing to back up")
    dest, tmp = _target(dest, ".db")
    view = SqliteReadView(src_path)
    try:
        src = sqlite3.connect(view.uri, uri=True, timeout=30)
    except sqlite3.Error as e:
        view.close()
        raise MaintenanceError(f"{src_path}: cannot be opened for reading ({e})") from None
    try:
        dst = sqlite3.connect(tmp)
        try:
            # pages=-1: every page in one step, under one read transaction. A stepwise copy
            # restarts whenever another connection writes, and never ends on a busy site.
            src.backup(dst, pages=-1)
            dst.execute("PRAGMA journal_mode=DELETE")
            ok = dst.execute("PRAGMA integrity_check").fetchone()[0]
        finally:
            dst.close()
    except sqlite3.Error as e:
        tmp.unlink(missing_ok=True)
        raise MaintenanceError(f"backup to {dest} failed: {e}") from None
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise MaintenanceError(f"backup to {dest} failed: {e.strerror}") from None
    finally:
        src.close()
        view.close()
    if ok != "ok":
        tmp.unlink(missing_ok=True)
        raise MaintenanceError(f"the backup copy failed its integrity check: {ok}")
    _fsync_file(tmp)
    os.replace(tmp, dest)
    _fsync_dir(dest.parent)
    return dest


def _sqlite_restore(settings: Settings, src: Path) -> tuple[Path, Path | None]:
    if not src.is_file():
        raise MaintenanceError(f"{src}: no such backup file")
    try:
        con = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
        try:
            ok = con.execute("PRAGMA integrity_check").fetchone()[0]
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        finally:
            con.close()
    except sqlite3.Error as e:
        raise MaintenanceError(f"{src}: not a SQLite database ({e})") from None
    if ok != "ok":
        raise MaintenanceError(f"{src}: the backup fails its integrity check ({ok}); choose another")
    if not CHAINCAL_TABLES <= tables:
        raise MaintenanceError(f"{src}: not a chaincal store (tables missing)")
    live = sqlite_path(settings)
    ensure_writable(settings, min_free_bytes=src.stat().st_size + 10 * 1024**2)
    with running_lock(settings, exclusive=True):
        tmp = live.with_name(f".{live.name}.restoring")
        tmp.unlink(missing_ok=True)
        s = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
        d = sqlite3.connect(tmp)
        try:
            s.backup(d)
        finally:
            d.close()
            s.close()
        _fsync_file(tmp)
        old = None
        if live.exists():
            old = live.with_name(f"{live.name}.before-restore-{_stamp()}")
            # checkpoint the old store's WAL into it, so the kept copy is one file
            with contextlib.suppress(sqlite3.Error):
                c = sqlite3.connect(live)
                c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
                c.close()
            os.replace(live, old)
            for suffix in ("-wal", "-shm"):
                side = live.with_name(live.name + suffix)
                if side.exists():
                    os.replace(side, old.with_name(old.name + suffix))
        os.replace(tmp, live)
        _fsync_dir(live.parent)
    return live, old


# ------------------------------------------------------------------------------------------
# PostgreSQL: pg_dump / pg_restore
# ------------------------------------------------------------------------------------------
def _pg_tool(name: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        raise MaintenanceError(f"{name} is not installed; install the PostgreSQL client tools "
                               "(Debian: apt-get install postgresql-client) or use chaincal export-all")
    return exe


def libpq_target(url: str) -> tuple[str, dict[str, str]]:
    """The libpq connection URI of a SQLAlchemy URL (without password) and the environment
    carrying the password (``PGPASSWORD``), so it never shows in a process list."""
    u = make_url(url)
    env = {**os.environ}
    if u.password:
        env["PGPASSWORD"] = str(u.password)
    u = u.set(drivername="postgresql", password=None)
    return u.render_as_string(hide_password=False), env


def _run(cmd: list[str], env: dict[str, str], what: str, timeout: float = 3600) -> str:
    try:
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise MaintenanceError(f"{what}: {Path(cmd[0]).name} did not finish in {timeout:.0f} s") from None
    if out.returncode != 0:
        msg = " ".join((out.stderr or out.stdout).strip().splitlines()[-3:])
        raise MaintenanceError(f"{what}: {Path(cmd[0]).name} failed: {msg}")
    return out.stdout


def _pg_dump_tables(path: Path) -> set[str]:
    """Names of the tables whose data a custom-format dump holds (``pg_restore --list``)."""
    env = {**os.environ}
    listing = _run([_pg_tool("pg_restore"), "--list", str(path)], env, f"{path}: not a pg_dump archive")
    tables = set()
    for line in listing.splitlines():
        parts = line.split()
        # "215; 0 16390 TABLE DATA public images postgres"
        if "TABLE" in parts and "DATA" in parts:
            i = parts.index("DATA")
            if i + 2 < len(parts):
                tables.add(parts[i + 2])
    return tables


def _pg_dump(url: str, dest: Path) -> Path:
    target, env = libpq_target(url)
    dest, tmp = _target(dest, ".dump")
    try:
        _run([_pg_tool("pg_dump"), "--format=custom", "--no-owner", "--no-privileges",
              f"--file={tmp}", f"--dbname={target}"], env, f"backup to {dest}")
        tables = _pg_dump_tables(tmp)
        if not CHAINCAL_TABLES <= tables:
            raise MaintenanceError(f"the backup {dest} lacks the chaincal tables "
                                   f"{sorted(CHAINCAL_TABLES - tables)}; is this the chaincal database?")
        _fsync_file(tmp)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, dest)
    _fsync_dir(dest.parent)
    return dest


def _pg_backup(settings: Settings, dest: Path) -> Path:
    return _pg_dump(settings.url, dest)


def _pg_other_connections(url: str) -> int:
    engine = create_engine(url, poolclass=NullPool)
    try:
        with engine.connect() as c:
            return int(c.execute(text(
                "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() "
                "AND pid <> pg_backend_pid() AND backend_type = 'client backend'")).scalar())
    finally:
        engine.dispose()


def _pg_restore(settings: Settings, src: Path) -> tuple[str, Path | None]:
    if not src.is_file():
        raise MaintenanceError(f"{src}: no such backup file")
    tables = _pg_dump_tables(src)
    if not CHAINCAL_TABLES <= tables:
        raise MaintenanceError(f"{src}: not a chaincal store (tables missing: "
                               f"{', '.join(sorted(CHAINCAL_TABLES - tables))})")
    n = _pg_other_connections(settings.url)
    if n:
        raise MaintenanceError(f"{n} other connection(s) to {_describe(settings)}: a chaincal server "
                               "or worker is using the database; stop it first")
    kept = settings.ensure_data_dir() / f"chaincal-before-restore-{_stamp()}.dump"
    _pg_dump(settings.url, kept)
    _pg_reset_schema(settings.url)
    target, env = libpq_target(settings.url)
    cmd = [_pg_tool("pg_restore"), "--no-owner", "--no-privileges", "--single-transaction",
           "--exit-on-error", f"--dbname={target}"]
    try:
        _run(cmd + [str(src)], env, f"restore from {src}")
    except MaintenanceError:
        _pg_reset_schema(settings.url)  # put the database back as it was
        _run(cmd + [str(kept)], env, f"putting back {kept} after a failed restore")
        raise
    return _describe(settings), kept


def _pg_reset_schema(url: str) -> None:
    engine = create_engine(url, poolclass=NullPool)
    try:
        with engine.begin() as c:
            c.execute(text("DROP SCHEMA public CASCADE"))
            c.execute(text("CREATE SCHEMA public"))
    finally:
        engine.dispose()
