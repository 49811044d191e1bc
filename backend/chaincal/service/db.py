"""Database engine, transactions and migrations.

SQLite (the default) is opened in WAL mode with foreign keys on and a busy timeout. Write
transactions start with ``BEGIN IMMEDIATE`` so two writers never dead-lock on a lock upgrade;
read transactions use a plain deferred ``BEGIN``. A ``postgresql+psycopg://`` URL (the
``chaincal[postgres]`` extra) gets a pool with pre-ping, so a server and workers on several hosts
survive a database restart; transactions are PostgreSQL's default READ COMMITTED, and job claims
lock their rows (``FOR UPDATE SKIP LOCKED``, see :mod:`chaincal.service.jobs`).

Migrations live in the top-level ``migrations/`` folder (Alembic) and are found relative to
this package; :func:`migrate` upgrades to head under a lock (a file lock in the data directory on
SQLite, a PostgreSQL advisory lock otherwise, which also serialises hosts), so the server and
separate workers can start together.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import sqlite3
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool

from .locks import MaintenanceError
from .settings import Settings

MIGRATIONS_DIR = Path(__file__).resolve().parents[3] / "migrations"
#: key of the PostgreSQL advisory lock held while migrating ("chaincal" in ASCII, as an int64)
MIGRATION_LOCK_KEY = int.from_bytes(b"chaincal", "big") & 0x7FFF_FFFF_FFFF_FFFF


def display_url(url: str) -> str:
    """A database URL fit for messages and logs (the password hidden)."""
    return make_url(url).render_as_string(hide_password=True)


def backend_name(url: str) -> str:
    """``"sqlite"``, ``"postgresql"``, ... : the dialect of a SQLAlchemy URL."""
    return make_url(url).get_backend_name()


def _sqlite_events(engine: Engine, synchronous: str = "FULL", read_only: bool = False) -> None:
    synchronous = synchronous.upper() if synchronous.upper() in ("OFF", "NORMAL", "FULL", "EXTRA") else "FULL"

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn, _record):  # pragma: no cover - exercised via every connection
        dbapi_conn.isolation_level = None  # SQLAlchemy emits BEGIN itself (below)
        cur = dbapi_conn.cursor()
        if not read_only:
            cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA busy_timeout=30000")
        cur.execute(f"PRAGMA synchronous={synchronous}")  # FULL: a commit survives power loss
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn):
        if conn.get_execution_options().get("sqlite_immediate"):
            conn.exec_driver_sql("BEGIN IMMEDIATE")
        else:
            conn.exec_driver_sql("BEGIN")


class Database:
    """Engine plus read and write session factories for one database URL.

    Parameters
    ----------
    settings : service settings; the URL comes from :attr:`Settings.url`.
    read_only : SQLite only: open the file read-only (``chaincal check`` on a read-only data
        directory); writing then fails.
    """

    def __init__(self, settings: Settings, read_only: bool = False):
        self.settings = settings
        url = settings.url
        self.backend = backend_name(url)
        self.is_sqlite = self.backend == "sqlite"
        if self.is_sqlite and read_only:

            self._read_view = SqliteReadView(Path(make_url(url).database))  # sees the WAL too
            uri = self._read_view.uri
            self.engine = create_engine("sqlite://", creator=lambda: sqlite3.connect(
                uri, uri=True, check_same_thread=False, timeout=30), poolclass=NullPool)
            _sqlite_events(self.engine, read_only=True)
            self.write_engine = self.engine
        elif self.is_sqlite:
            settings.ensure_data_dir()
            self.engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30},
                                        pool_size=20, max_overflow=20)
            _sqlite_events(self.engine, settings.sqlite_synchronous)
            self.write_engine = self.engine.execution_options(sqlite_immediate=True)
        else:
            self.engine = create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20)
            self.write_engine = self.engine
        self._read = sessionmaker(self.engine, expire_on_commit=False)
        self._write = sessionmaker(self.write_engine, expire_on_commit=False)

    @contextlib.contextmanager
    def read(self) -> Iterator[Session]:
        """A session for reading; closed (its transaction ended) at the end.

        Rows stay usable afterwards with what they had loaded (closing does not expire them).
        """
        with self._read() as s:
            yield s

    @contextlib.contextmanager
    def write(self) -> Iterator[Session]:
        """One write transaction: committed on success, rolled back on any exception."""
        with self._write() as s:
            with s.begin():
                yield s

    def dispose(self) -> None:
        self.engine.dispose()
        view = getattr(self, "_read_view", None)
        if view is not None:
            view.close()

    def integrity_check(self) -> str:
        """``PRAGMA integrity_check`` of a SQLite store (``"ok"`` when sound)."""
        with self.engine.connect() as c:
            return str(c.execute(text("PRAGMA integrity_check")).scalar())


def alembic_config(url: str):
    """Alembic configuration for ``url`` with the project's ``migrations/`` folder."""
    from alembic.config import Config  # deferred: alembic (~0.3 s) loads only to migrate or read the revision

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    cfg.attributes["configure_logger"] = False
    return cfg


@contextlib.contextmanager
def _migration_lock(settings: Settings) -> Iterator[None]:
    if backend_name(settings.url) == "postgresql":
        # an advisory lock of the database server: holds across hosts (workers elsewhere)
        engine = create_engine(settings.url, poolclass=NullPool)
        try:
            with engine.connect() as c:
                c.execute(text("SELECT pg_advisory_lock(:k)"), {"k": MIGRATION_LOCK_KEY})
                c.commit()
                try:
                    yield
                finally:
                    c.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": MIGRATION_LOCK_KEY})
                    c.commit()
        finally:
            engine.dispose()
        return
    lock_path = settings.ensure_data_dir() / ".migrate.lock"
    with open(lock_path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


#: functions ``f(Database)`` run by :func:`migrate` after upgrading to head (the store registers
#: the filling of its summary columns, which needs the models of the running version)
_AFTER_MIGRATE: list[Callable[["Database"], object]] = []


def after_migrate(fn: Callable[["Database"], object]) -> None:
    """Run ``fn(Database)`` after each upgrade to head (under the migration lock)."""
    if fn not in _AFTER_MIGRATE:
        _AFTER_MIGRATE.append(fn)


def migrate(settings: Settings, revision: str = "head") -> None:
    """Upgrade the database to ``revision`` (default: head), then, at head, fill what the
    registered :func:`after_migrate` functions fill."""
    from alembic import command  # deferred: alembic (~0.3 s) loads only to migrate or read the revision

    with _migration_lock(settings):
        command.upgrade(alembic_config(settings.url), revision)
        if revision == "head" and _AFTER_MIGRATE:
            dbm = Database(settings)
            try:
                for fn in _AFTER_MIGRATE:
                    fn(dbm)
            finally:
                dbm.dispose()


def downgrade(settings: Settings, revision: str) -> None:
    """Downgrade the database to ``revision`` (e.g. ``"-1"``)."""
    from alembic import command  # deferred: alembic (~0.3 s) loads only to migrate or read the revision

    with _migration_lock(settings):
        command.downgrade(alembic_config(settings.url), revision)


def current_revision(settings: Settings) -> str | None:
    """The revision the database is at (None when empty)."""
    from alembic.runtime.migration import MigrationContext  # deferred: alembic (~0.3 s) loads only to migrate or read the revision

    url = make_url(settings.url)
    if url.get_backend_name() == "sqlite" and url.database and not Path(url.database).exists():
        return None
    engine = create_engine(url, poolclass=NullPool)
    try:
        with engine.connect() as c:
            return MigrationContext.configure(c).get_current_revision()
    finally:
        engine.dispose()


class SqliteReadView:
    """A read-only way into a SQLite store that sees every committed transaction, also those
    still in its write-ahead log (``-wal``).

    * The folder can be written: the file itself, ``mode=ro`` (a WAL reader needs the ``-shm``
      file, and the server may be writing meanwhile).
    * The folder is read-only and there is no WAL (or an empty one): the file, ``immutable=1``
      (nobody can be writing it, and a WAL database cannot be opened otherwise).
    * The folder is read-only and the WAL holds transactions (a copy taken off a PC after a
      crash, before SQLite checkpointed): ``immutable=1`` would ignore the WAL and show an older
      or empty store, so the database and its WAL are copied into a temporary folder and read
      there. When they cannot be copied, :class:`MaintenanceError` says so: a partial store is
      never read as if it were whole.

    Call :meth:`close` when done (removes the copy).
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self._tmp: Path | None = None
        wal = self.path.with_name(self.path.name + "-wal")
        if os.access(self.path.parent, os.W_OK):
            self.uri = f"file:{self.path}?mode=ro"
        elif not (wal.is_file() and wal.stat().st_size > 0):
            self.uri = f"file:{self.path}?immutable=1"
        else:
            self.uri = self._copy_with_wal(wal)

    def _copy_with_wal(self, wal: Path) -> str:
        need = self.path.stat().st_size + wal.stat().st_size
        tmp = Path(tempfile.mkdtemp(prefix="chaincal-read-"))
        try:
            if shutil.disk_usage(tmp).free < need + 2**20:
                raise OSError(28, "not enough free space")
            shutil.copyfile(self.path, tmp / self.path.name)
            shutil.copyfile(wal, tmp / wal.name)
        except OSError as e:
            shutil.rmtree(tmp, ignore_errors=True)
            raise MaintenanceError(
                f"{self.path} is in a read-only folder and its write-ahead log {wal.name} holds "
                f"transactions not yet in the database file; they cannot be read in place, and "
                f"copying both ({need} bytes) to {tmp.parent} failed ({e.strerror or e}); copy the "
                "data folder to a writable place (or set TMPDIR to a roomy folder) and run the "
                "command there") from None
        self._tmp = tmp
        return f"file:{tmp / self.path.name}?mode=ro"

    def close(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None


def unreachable_message(settings: Settings, err: Exception) -> str:
    """One line for a database that cannot be reached or opened (``OperationalError``): the
    URL without its password, the driver's first line, and what to check."""
    orig = getattr(err, "orig", None) or err
    first = next((ln.strip() for ln in str(orig).splitlines() if ln.strip()), type(orig).__name__)
    where = ("is the PostgreSQL server running and reachable, and are the name, user and "
             "password in CHAINCAL_DATABASE_URL right?" if backend_name(settings.url) != "sqlite"
             else "can the data directory be read and written?")
    return f"cannot open the database {display_url(settings.url)}: {first}; {where}"
