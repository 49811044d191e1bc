"""Site maintenance: consistency check, online backup, restore, export of everything as bundles,
and the checks that a data directory can be written.

=====================  ======================================================================
``chaincal check``      ``PRAGMA integrity_check`` + ``foreign_key_check`` (SQLite) + the app's
                        own checks (:func:`check_store`, both stores); exit 1 listing the
                        problems; only reads (works on a read-only data directory)
``chaincal backup``     SQLite online backup API, or ``pg_dump``, into DEST (a file, or a folder
                        that gets a time-stamped file); works while the server runs; the copy
                        is checked (:mod:`chaincal.service.backup`)
``chaincal restore``    replace the store by a backup (server and workers stopped); the store
                        replaced is kept
``chaincal export-all`` every session as a ``chaincal-bundle/1`` zip plus its results
=====================  ======================================================================
"""

from __future__ import annotations

import functools
import getpass
import hashlib
import json
import os
import re
import sys
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import func, select, text
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import undefer

from . import models as m
from .backup import backup, restore, sqlite_path  # noqa: F401
from .db import Database, backend_name, migrate
from .errors import ServiceError
from .locks import MaintenanceError, ensure_writable, running_lock  # noqa: F401
from .settings import DATA_HELP, Settings, data_dir_source, settings_from_args


# ------------------------------------------------------------------------------------------
# Consistency check
# ------------------------------------------------------------------------------------------
@dataclass
class CheckReport:
    """Outcome of :func:`check_store`: ``problems`` is empty when the store is consistent."""

    integrity: str = ""
    problems: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.integrity == "ok" and not self.problems


IMAGE_REFS = [("chain_links", "image_id"), ("stereo_images", "image_id"), ("captures", "image_id"),
              ("shots", "image_id"), ("detections", "image_id")]


def check_store(dbm: Database, *, hashes: bool = True) -> CheckReport:
    """The database's own and the app's consistency checks.

    * ``PRAGMA integrity_check`` and ``PRAGMA foreign_key_check`` (SQLite);
    * every image referenced by a chain link, stereo image, capture, shot or detection exists;
    * every image's bytes have its SHA-256 and byte size (``hashes``);
    * every result belongs to an existing session and (if any) job, and its document is JSON;
    * every succeeded job has its result, every finalisation a result of its own session.
    """
    rep = CheckReport()
    with dbm.engine.connect() as c:
        if dbm.is_sqlite:
            rows = [r[0] for r in c.execute(text("PRAGMA integrity_check"))]
            rep.integrity = rows[0] if rows == ["ok"] else "; ".join(map(str, rows[:20]))
            for r in c.execute(text("PRAGMA foreign_key_check")):
                rep.problems.append(f"foreign key: {r[0]} row {r[1]} references a missing {r[2]} row")
        else:
            rep.integrity = "ok"
        tables = set(dbm.engine.dialect.get_table_names(c))
        for t in ("images", "calibration_sessions", "jobs", "results", "finalisations"):
            if t in tables:
                rep.counts[t] = int(c.execute(text(f"SELECT COUNT(*) FROM {t}")).scalar())
        for table, col in IMAGE_REFS:
            if table not in tables:
                continue
            for (rid, iid) in c.execute(text(
                    f"SELECT t.id, t.{col} FROM {table} t LEFT JOIN images i ON i.id = t.{col} "
                    f"WHERE t.{col} IS NOT NULL AND i.id IS NULL")):
                rep.problems.append(f"{table} row {rid}: image {iid} does not exist")
        if hashes and "images" in tables:
            ids = [r[0] for r in c.execute(text("SELECT id FROM images ORDER BY id"))]
            for iid in ids:
                sha, size, data = c.execute(text("SELECT sha256, byte_size, data FROM images WHERE id = :i"),
                                            {"i": iid}).one()
                if data is None:
                    rep.problems.append(f"image {iid}: no bytes stored")
                    continue
                if len(data) != size:
                    rep.problems.append(f"image {iid}: {len(data)} bytes stored but byte_size says {size}")
                if hashlib.sha256(data).hexdigest() != sha:
                    rep.problems.append(f"image {iid}: the stored bytes do not have its SHA-256 {sha}")
                del data
        if "results" in tables:
            for (rid, sid) in c.execute(text(
                    "SELECT r.id, r.session_id FROM results r LEFT JOIN calibration_sessions s "
                    "ON s.id = r.session_id WHERE s.id IS NULL")):
                rep.problems.append(f"result {rid}: session {sid} does not exist")
            for (rid, jid) in c.execute(text(
                    "SELECT r.id, r.job_id FROM results r LEFT JOIN jobs j ON j.id = r.job_id "
                    "WHERE r.job_id IS NOT NULL AND j.id IS NULL")):
                rep.problems.append(f"result {rid}: job {jid} does not exist")
            for (rid, doc) in c.execute(text("SELECT id, document FROM results")):
                try:
                    d = json.loads(doc)
                    if not isinstance(d, dict) or "H_ccs_rcs" not in json.dumps(d)[:10**7]:
                        rep.problems.append(f"result {rid}: the document has no H_ccs_rcs")
                except (TypeError, ValueError):
                    rep.problems.append(f"result {rid}: the document is not JSON")
        if "jobs" in tables:
            for (jid, res) in c.execute(text(
                    "SELECT j.id, j.result_id FROM jobs j LEFT JOIN results r ON r.id = j.result_id "
                    "WHERE j.state = 'succeeded' AND (j.result_id IS NULL OR r.id IS NULL "
                    "OR r.job_id != j.id)")):
                rep.problems.append(f"job {jid}: succeeded but its result {res} is missing")
        if "finalisations" in tables:
            for (sid, rid, rsid) in c.execute(text(
                    "SELECT f.session_id, f.result_id, r.session_id FROM finalisations f "
                    "LEFT JOIN results r ON r.id = f.result_id WHERE r.id IS NULL "
                    "OR r.session_id != f.session_id")):
                rep.problems.append(f"finalisation of session {sid}: result {rid} is not one of its results")
    return rep


# ------------------------------------------------------------------------------------------
# Export of everything
# ------------------------------------------------------------------------------------------
def export_all(dbm: Database, dest: Path, chunk: int = 50) -> list[Path]:
    """Every session as ``session-<id>.zip`` (a ``chaincal-bundle/1`` zip), its result documents
    as ``session-<id>.results.json`` and an ``index.json``; each file is written atomically.

    Sessions are read ``chunk`` at a time: their rows and result documents in a dozen queries per
    chunk (not per session); each image is then read from the store as its zip is written."""

    from . import store  # deferred: the maintenance commands' --help loads no FastAPI (store, auth, audit)

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with dbm.read() as db:
        ids = list(db.scalars(select(m.CalibrationSession.id).order_by(m.CalibrationSession.id)))
        fin = {f.session_id: (f.result_id, f.note, f.finalised_at, f.override_reason)
               for f in db.scalars(select(m.Finalisation))}
    written: list[Path] = []
    index = []

    def atomic(path: Path, writer) -> None:
        tmp = path.with_name(f".{path.name}.partial")
        with open(tmp, "wb") as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        written.append(path)

    for k in range(0, len(ids), chunk):
        with dbm.read() as db:
            sessions = [(sess.id, sess.name, sess.revision, sess.parent_id, sess.created_at,
                         store.assemble_bundle(sess)[:2]) for sess in store.load_sessions(db, ids[k:k + chunk])]
            results: dict[int, list] = {}
            for r in db.scalars(select(m.Result).where(m.Result.session_id.in_(ids[k:k + chunk]))
                                .options(undefer(m.Result.document)).order_by(m.Result.id)):
                results.setdefault(r.session_id, []).append(
                    {"id": r.id, "job_id": r.job_id, "created_at": r.created_at.isoformat(),
                     "document": json.loads(r.document)})
        for sid, name, revision, parent, created, (bundle_doc, image_map) in sessions:
            zpath = dest / f"session-{sid}.zip"
            atomic(zpath, lambda fh, d=bundle_doc, im=image_map: store.write_bundle_zip(dbm, d, im, fh))
            f = fin.get(sid)
            doc = {"session_id": sid, "name": name, "results": results.get(sid, []),
                   "finalised": None if f is None else {"result_id": f[0], "note": f[1],
                                                        "override_reason": f[3],
                                                        "finalised_at": f[2].isoformat()}}
            atomic(dest / f"session-{sid}.results.json",
                   lambda fh, doc=doc: fh.write((json.dumps(doc, indent=1) + "\n").encode()))
            index.append({"session_id": sid, "name": name, "revision": revision, "parent_id": parent,
                          "created_at": created.isoformat(), "bundle": zpath.name,
                          "results": len(doc["results"]), "finalised_result_id": f[0] if f else None})
    atomic(dest / "index.json", lambda fh: fh.write((json.dumps(
        {"format": "chaincal-export-all/1", "exported_at": datetime.now(UTC).isoformat(),
         "sessions": index}, indent=1) + "\n").encode()))
    return written


# ------------------------------------------------------------------------------------------
# Command line: user, token, backup, restore, check, export-all
# ------------------------------------------------------------------------------------------
def _settings(args) -> Settings:
    return settings_from_args(args)


def require_store(settings: Settings, data: str | None = None, *, hint: str = "") -> None:
    """Refuse (one line, exit 2) when the SQLite store the command expects does not exist.

    A maintenance command run in the wrong place would otherwise create a new, empty store
    and act on it (a token issued, a backup restored where no server reads them). PostgreSQL
    stores are named by their URL and are not checked here.
    """
    if backend_name(settings.url) != "sqlite":
        return
    db = sqlite_path(settings)
    if db.is_file():
        return
    here = Path("data") / "chaincal.db"
    if here.is_file() and here.resolve() != db.resolve():
        hint = f"; there is one in ./data (the former default): add --data ./data{hint}"
    raise MaintenanceError(
        f"no chaincal store at {db} ({data_dir_source(data)}); give the "
        f"store's folder with --data DIR or CHAINCAL_DATA_DIR{hint}")


def _open(args, write: bool = True, *, create: bool = False) -> Database:
    """The store of ``args`` (migrated); it must exist unless ``create``."""

    settings = _settings(args)
    if not create:
        require_store(settings, getattr(args, "data", None))
    if write:
        ensure_writable(settings, min_free_bytes=1024**2)
    migrate(settings)
    return Database(settings)


def _read_password(args) -> str:
    if getattr(args, "password_stdin", False):
        pw = sys.stdin.readline().rstrip("\r\n")
    else:
        if not sys.stdin.isatty():
            raise MaintenanceError("no terminal to ask for the password; pipe it with --password-stdin")
        pw = getpass.getpass("password: ")
        if getpass.getpass("again: ") != pw:
            raise MaintenanceError("the two passwords differ")
    return pw


def _service_errors(fn):
    """Run a command, turning service refusals into one-line CLI errors (exit 2)."""

    @functools.wraps(fn)
    def wrapper(args):
        try:
            return fn(args)
        except ServiceError as e:
            raise MaintenanceError(e.message, field=e.field) from None
    return wrapper


@_service_errors
def cmd_user(args) -> int:
    from . import auth, audit  # deferred: the maintenance commands' --help loads no FastAPI (store, auth, audit)

    settings = _settings(args)
    new_store = (args.action == "add" and backend_name(settings.url) == "sqlite"
                 and not sqlite_path(settings).is_file())
    if args.action != "add":
        require_store(settings, args.data)
    password = _read_password(args) if args.action in ("add", "passwd") else None
    if password is not None:
        auth.check_password(password)  # refused before a store is created for it
        if args.action == "add":
            auth.check_name(args.name)
    dbm = _open(args, write=args.action != "list", create=True)
    try:
        actor = audit.cli_actor()
        if new_store:
            print(f"chaincal: new store created at {sqlite_path(settings)}")
        if args.action == "add":
            u = auth.create_user(dbm, args.name, args.role, password)
            audit.record(dbm, actor=actor, via="cli", action=f"user add {u.name} ({u.role})")
            print(f"chaincal: user {u.name} ({u.role}) added")
        elif args.action == "passwd":
            auth.update_user(dbm, name=args.name, password=password)
            audit.record(dbm, actor=actor, via="cli", action=f"user passwd {args.name}")
            print(f"chaincal: password of {args.name} changed (their browser logins ended)")
        elif args.action == "role":
            auth.update_user(dbm, name=args.name, role=args.role)
            audit.record(dbm, actor=actor, via="cli", action=f"user role {args.name} {args.role}")
            print(f"chaincal: {args.name} is now {args.role}")
        elif args.action in ("disable", "enable"):
            auth.update_user(dbm, name=args.name, disabled=args.action == "disable")
            audit.record(dbm, actor=actor, via="cli", action=f"user {args.action} {args.name}")
            print(f"chaincal: {args.name} {args.action}d")
        elif args.action == "remove":
            auth.delete_user(dbm, name=args.name)
            audit.record(dbm, actor=actor, via="cli", action=f"user remove {args.name}")
            print(f"chaincal: user {args.name} removed")
        else:
            with dbm.read() as db:
                for u in db.scalars(select(m.User).order_by(m.User.id)):
                    print(f"{u.id}\t{u.name}\t{u.role}\t{'disabled' if u.disabled else 'active'}")
    finally:
        dbm.dispose()
    return 0


@_service_errors
def cmd_token(args) -> int:
    from . import auth, audit  # deferred: the maintenance commands' --help loads no FastAPI (store, auth, audit)

    dbm = _open(args, write=args.action != "list")
    try:
        actor = audit.cli_actor()
        if args.action == "issue":
            t, secret = auth.issue_token(dbm, args.name, args.role, actor)
            audit.record(dbm, actor=actor, via="cli", action=f"token issue {t.id} {t.name} ({t.role})")
            print(secret)

            print(f"chaincal: token {t.id} {t.name!r} ({t.role}); send it as "
                  "'Authorization: Bearer <token>'; it is shown only now", file=sys.stderr)
        elif args.action == "revoke":
            ref = args.name
            rows = auth.revoke_token(dbm, token_id=int(ref)) if ref.isdigit() else auth.revoke_token(dbm, name=ref)
            for t in rows:
                audit.record(dbm, actor=actor, via="cli", action=f"token revoke {t.id} {t.name}")
                print(f"chaincal: token {t.id} {t.name!r} revoked")
        else:
            with dbm.read() as db:
                for t in db.scalars(select(m.ApiToken).order_by(m.ApiToken.id)):
                    state = f"revoked {t.revoked_at:%Y-%m-%d %H:%M}" if t.revoked_at else "live"
                    print(f"{t.id}\t{t.name}\t{t.role}\t{t.prefix}...\t{state}")
    finally:
        dbm.dispose()
    return 0


#: the name of a time-stamped backup in a folder (``chaincal-20261221-023000Z.db``)
BACKUP_NAME = re.compile(r"^chaincal-\d{8}-\d{6}Z\.(db|dump)$")


def backup_destination(dest: str) -> Path:
    """The path :func:`backup` writes to for the command-line argument ``dest``.

    A folder when ``dest`` is an existing folder, ends in ``/`` or has no ``.db``/``.dump``
    suffix (created if missing; the backup is ``chaincal-<UTC>.db`` in it); otherwise a file
    (its folder is created if missing).
    """
    path = Path(dest)
    folder = path.is_dir() or dest.endswith(("/", os.sep)) or path.suffix not in (".db", ".dump")
    target = path if folder else path.parent
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MaintenanceError(f"{target}: cannot create the backup folder ({e.strerror})") from None
    return path


def prune_backups(folder: Path, keep: int, suffix: str) -> list[Path]:
    """Delete all but the ``keep`` newest time-stamped backups (``chaincal-<UTC><suffix>``)
    in ``folder``; other files are left alone. Returns the files deleted."""
    stamped = sorted(p for p in folder.iterdir()
                     if p.is_file() and BACKUP_NAME.match(p.name) and p.suffix == suffix)
    doomed = stamped[:-keep] if keep > 0 else []
    for p in doomed:
        p.unlink()
    return doomed


def cmd_backup(args) -> int:
    settings = _settings(args)
    require_store(settings, args.data)
    if args.keep is not None and args.keep < 1:
        raise MaintenanceError("must be 1 or more (the number of backups kept in the folder)",
                               field="--keep")
    dest = backup_destination(args.dest)
    if args.keep is not None and not dest.is_dir():
        raise MaintenanceError(f"needs a folder as DEST (got the file {args.dest}); "
                               "end it with / or drop the .db suffix", field="--keep")
    out = backup(settings, dest)
    what = sqlite_path(settings) if settings.url.startswith("sqlite") else "the PostgreSQL database"
    print(f"chaincal: backup of {what} written to {out} ({out.stat().st_size} bytes, integrity ok)")
    if args.keep is not None:
        gone = prune_backups(out.parent, args.keep, out.suffix)
        print(f"chaincal: kept the {args.keep} newest backup(s) in {out.parent}"
              + (f"; deleted {len(gone)} older: {', '.join(p.name for p in gone)}" if gone else ""))
    return 0


def cmd_restore(args) -> int:
    settings = _settings(args)
    if not args.new:
        require_store(settings, args.data,
                      hint="; to restore into a new store there, add --new")
    live, old = restore(settings, Path(args.src))

    migrate(settings)
    print(f"chaincal: {live} restored from {args.src}" + (f"; the replaced store is kept as {old}" if old else ""))
    return 0


def cmd_check(args) -> int:
    settings = _settings(args)
    sqlite = settings.url.startswith("sqlite")
    require_store(settings, args.data)
    dbm = Database(settings, read_only=True)  # check only reads: works on a read-only data dir
    try:
        rep = check_store(dbm, hashes=not args.quick)
    except SQLAlchemyError as e:
        raise MaintenanceError(f"the store cannot be read: {str(e.orig if hasattr(e, 'orig') else e)}"
                               .splitlines()[0]) from None
    finally:
        dbm.dispose()
    counts = ", ".join(f"{v} {k}" for k, v in rep.counts.items())
    label = "integrity_check" if sqlite else "PostgreSQL"
    if rep.ok:
        print(f"chaincal: check ok ({label} ok; {counts})" if sqlite else
              f"chaincal: check ok (PostgreSQL: constraints enforced by the server; {counts})")
        return 0
    print(f"chaincal: check FAILED: {label} {rep.integrity}; {len(rep.problems)} problem(s)")
    for p in rep.problems[:200]:
        print(f"  {p}")
    return 1


def cmd_jobs(args) -> int:
    """The newest jobs with their state, and why each failed one failed (read-only)."""

    settings = _settings(args)
    require_store(settings, args.data)
    dbm = Database(settings, read_only=True)
    try:
        with dbm.read() as db:
            q = select(m.Job).order_by(m.Job.id.desc()).limit(args.limit)
            if args.failed:
                q = q.where(m.Job.state == "failed")
            rows = list(db.scalars(q))
    finally:
        dbm.dispose()
    for j in rows:
        err = j.error or {}
        why = "; ".join(str(x) for x in (err.get("field"), err.get("message")) if x) or j.message
        print(f"{j.id}\tsession {j.session_id}\t{j.state}\t{j.created_at:%Y-%m-%d %H:%M}\t{why}")
    if not rows:
        print("chaincal: no " + ("failed " if args.failed else "") + "jobs")
    return 0


def cmd_export_all(args) -> int:
    settings = _settings(args)
    require_store(settings, args.data)
    dbm = Database(settings, read_only=True)
    try:
        files = export_all(dbm, Path(args.dest))
    finally:
        dbm.dispose()
    n = sum(1 for f in files if f.suffix == ".zip")
    print(f"chaincal: {n} session bundle(s) and their results written to {args.dest} (index.json)")
    return 0


def _mb(n: int) -> str:
    return f"{n / 1024**2:.1f} MB"


def _deletion(args, delete, describe) -> int:
    """Run ``delete(dbm, actor, dry_run)`` on the store of ``args``, print ``describe(out, verb)``,
    then compact the store when something was deleted (unless ``--no-vacuum`` or ``--dry-run``)."""
    from .audit import cli_actor  # deferred: the maintenance commands' --help loads no FastAPI (store, auth, audit)
    from .deletion import vacuum  # deferred: as above (deletion records to the audit)

    dbm = _open(args)
    try:
        out = delete(dbm, cli_actor(), args.dry_run)
        print("chaincal: " + describe(out, "would delete" if args.dry_run else "deleted"))
        if (out.sessions or out.images) and not args.dry_run and not args.no_vacuum:
            print(f"chaincal: {vacuum(dbm)}")
    finally:
        dbm.dispose()
    return 0


@_service_errors
def cmd_delete_session(args) -> int:
    from .deletion import delete_sessions  # deferred: the maintenance commands' --help loads no FastAPI

    return _deletion(
        args, lambda dbm, actor, dry: delete_sessions(dbm, args.session_ids, reason=args.reason or "",
                                                      actor=actor, dry_run=dry),
        lambda out, verb: (f"{verb} session(s) {', '.join(map(str, out.sessions))} with {out.results} "
                           f"result(s) and {out.images} image(s) only they used ({_mb(out.image_bytes)})"))


@_service_errors
def cmd_prune_images(args) -> int:
    from .deletion import prune_images  # deferred: the maintenance commands' --help loads no FastAPI

    return _deletion(
        args, lambda dbm, actor, dry: prune_images(dbm, older_than_hours=args.older_than, actor=actor,
                                                   dry_run=dry),
        lambda out, verb: (f"{verb} {out.images} image(s) that nothing refers to, stored more than "
                           f"{args.older_than:g} h ago ({_mb(out.image_bytes)})"))


def add_commands(subparsers) -> None:
    """Register ``user``, ``token``, ``backup``, ``restore``, ``check``, ``export-all``."""
    data_help = DATA_HELP

    p = subparsers.add_parser("user", help="accounts: add, list, passwd, role, disable, enable, remove")
    p.add_argument("action", choices=["add", "list", "passwd", "role", "disable", "enable", "remove"])
    p.add_argument("name", nargs="?")
    p.add_argument("--role", choices=["operator", "reviewer", "admin"], default=None)
    p.add_argument("--password-stdin", action="store_true", help="read the password from one line of stdin")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=_needs_name(cmd_user, role_for=("add", "role")))

    p = subparsers.add_parser("token", help="API tokens for robots and scripts: issue, revoke, list")
    p.add_argument("action", choices=["issue", "revoke", "list"])
    p.add_argument("name", nargs="?", help="what uses the token (issue); id or name (revoke)")
    p.add_argument("--role", choices=["operator", "reviewer", "admin"], default="operator")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=_needs_name(cmd_token))

    p = subparsers.add_parser("backup", help="online backup of the store (works while serving)")
    p.add_argument("dest", help="a folder (created if missing; DEST ending in / or without a .db "
                   "suffix) for chaincal-<UTC>.db (.dump on PostgreSQL), or a .db/.dump file")
    p.add_argument("--keep", type=int, metavar="N",
                   help="then delete all but the N newest chaincal-<UTC> backups in the folder")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=cmd_backup)

    p = subparsers.add_parser("restore", help="replace the store by a backup (server stopped)")
    p.add_argument("src", help="a file written by chaincal backup")
    p.add_argument("--new", action="store_true",
                   help="restore into a data directory that holds no store yet (a new machine)")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=cmd_restore)

    p = subparsers.add_parser("check", help="integrity and consistency check of the store (exit 1 on problems)")
    p.add_argument("--quick", action="store_true", help="skip re-hashing every image")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=cmd_check)

    p = subparsers.add_parser("jobs", help="the newest pipeline jobs, and why failed ones failed")
    p.add_argument("--failed", action="store_true", help="only the failed jobs")
    p.add_argument("--limit", type=int, default=20, help="how many jobs, newest first")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=cmd_jobs)

    p = subparsers.add_parser("delete-session",
                              help="delete sessions that are not finalised, with the images only they used")
    p.add_argument("session_ids", nargs="+", type=int, metavar="SESSION_ID")
    p.add_argument("--reason", required=True, help="why (kept in the audit trail)")
    p.add_argument("--dry-run", action="store_true", help="say what would be deleted; delete nothing")
    p.add_argument("--no-vacuum", action="store_true", help="do not compact the store afterwards")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=cmd_delete_session)

    p = subparsers.add_parser("prune-images", help="delete images that nothing refers to (replaced or never used)")
    p.add_argument("--older-than", type=float, default=24.0, metavar="HOURS",
                   help="only images stored more than HOURS ago (default 24: uploads not yet attached stay)")
    p.add_argument("--dry-run", action="store_true", help="say what would be deleted; delete nothing")
    p.add_argument("--no-vacuum", action="store_true", help="do not compact the store afterwards")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=cmd_prune_images)

    p = subparsers.add_parser("export-all", help="every session as a bundle zip with its results")
    p.add_argument("dest", help="output folder")
    p.add_argument("--data", metavar="DIR", help=data_help)
    p.set_defaults(func=cmd_export_all)


def _needs_name(fn, role_for: tuple[str, ...] = ()):
    def wrapper(args):
        if args.action != "list" and not args.name:
            raise MaintenanceError(f"{args.action} needs a NAME")
        if args.action in role_for and args.role is None:
            raise MaintenanceError(f"user {args.action} needs --role operator|reviewer|admin")
        return fn(args)
    return wrapper


def refuse_open_network(settings: Settings, host: str) -> None:
    """``chaincal serve`` on a non-loopback address needs an active admin account (exit 2)."""

    from .auth import is_loopback_host  # deferred: the maintenance commands' --help loads no FastAPI (store, auth, audit)

    if is_loopback_host(host) and host not in ("testclient", "testserver"):
        return
    dbm = Database(settings)
    try:
        with dbm.read() as db:
            admins = db.scalar(select(func.count()).select_from(m.User).where(
                m.User.role == "admin", m.User.disabled.is_(False)))
    finally:
        dbm.dispose()
    if not admins:
        raise MaintenanceError(
            f"refusing to listen on {host}: no admin account exists, so anyone on the network could "
            f"use the service; create one with 'chaincal user add NAME --role admin --data "
            f"{settings.data_dir}' and start again (on 127.0.0.1 it runs without login for one user)")
