"""Deleting sessions and unused images to reclaim space (``chaincal delete-session``,
``chaincal prune-images``; docs/service.md, "Reclaiming space").

What may be deleted:

* a session that is **not finalised**, has no revision made from it, is in no study and has no
  run queued or running — with its captures, evaluation, readings, jobs and results, and the
  images only it used. Its calibration object (chain images, nests) is kept: other sessions may
  reuse it.
* an image that nothing refers to — no chain link, nest-stereo image, capture or shot, and no
  job's image snapshot (a result is reproduced from its job's snapshot, so an image replaced
  after a run stays while that result exists) — and older than a grace period (an upload the
  wizard has not attached yet is not lost).

A finalised session is the signed-off record and is never deleted. Every deletion writes an
audit row (``audit_events``, ``via = cli``) with what was deleted and the reason given; those
rows stay when the session is gone.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import timedelta

from sqlalchemy import delete, func, select, text

from . import models as m
from .models import utcnow
from .audit import record
from .db import Database
from .errors import Conflict, NotFound


class _RollBack(Exception):
    """Raised inside a write transaction to undo it (a dry run)."""


@dataclass
class Deleted:
    """What a deletion removed: ``sessions`` (ids), ``results``, ``images`` and their bytes."""

    sessions: list[int] = field(default_factory=list)
    results: int = 0
    images: int = 0
    image_bytes: int = 0


def _referenced_images(db) -> set[int]:
    """Ids of the images some row or some job's snapshot refers to."""
    ids: set[int] = set()
    for col in (m.ChainLink.image_id, m.StereoImage.image_id, m.CaptureRow.image_id, m.ShotRow.image_id):
        ids.update(i for i in db.scalars(select(col).where(col.is_not(None))))
    for image_map in db.scalars(select(m.Job.image_map)):
        doc = json.loads(image_map) if isinstance(image_map, str) else (image_map or {})
        ids.update(int(v) for v in doc.values())
    return ids


def _blockers(db, sess: m.CalibrationSession) -> list[str]:
    """Why session ``sess`` may not be deleted (empty when it may), each with the fix."""
    sid, out = sess.id, []
    fin = db.get(m.Finalisation, sid)
    if fin is not None:
        out.append(f"it is finalised (signed off {fin.finalised_at:%Y-%m-%d %H:%M} UTC): a finalised "
                   "calibration is the record and is never deleted")
    revs = list(db.scalars(select(m.CalibrationSession.id).where(m.CalibrationSession.parent_id == sid)))
    if revs:
        out.append(f"session(s) {', '.join(map(str, revs))} are revisions of it: delete those first")
    results = select(m.Result.id).where(m.Result.session_id == sid)
    studies = db.execute(
        select(m.Study.id, m.Study.name).join(m.StudyGroupRow).outerjoin(m.StudyMember)
        .where((m.StudyMember.session_id == sid) | m.StudyMember.result_id.in_(results)
               | (m.StudyGroupRow.evaluation_session_id == sid)).distinct()).all()
    for st_id, name in studies:
        out.append(f"it is in study {st_id} ({name!r}): remove it from the study first")
    active = list(db.scalars(select(m.Job.id).where(m.Job.session_id == sid,
                                                    m.Job.state.in_(("queued", "running")))))
    if active:
        out.append(f"a run of it is queued or running (job {', '.join(map(str, active))}): wait until it ends")
    return out


def _delete_images(db, ids: set[int], out: Deleted) -> None:
    if not ids:
        return
    rows = db.execute(select(m.Image.id, m.Image.byte_size).where(m.Image.id.in_(ids))).all()
    out.images += len(rows)
    out.image_bytes += sum(int(b) for _, b in rows)
    db.execute(delete(m.Detection).where(m.Detection.image_id.in_(ids)))
    db.execute(delete(m.Image).where(m.Image.id.in_(ids)))


def delete_sessions(dbm: Database, session_ids: list[int], *, reason: str, actor: str,
                    dry_run: bool = False) -> Deleted:
    """Delete sessions (all or none) with the images only they used.

    Raises
    ------
    NotFound : an id names no session. Conflict : a session may not be deleted (the message says
    why for each one, and the fix).
    """
    if not reason.strip():
        raise Conflict("give the reason for the deletion with --reason TEXT (it goes into the audit trail)",
                       field="--reason")
    out = Deleted()
    try:
        details = _delete_sessions(dbm, session_ids, out, dry_run)
    except _RollBack:
        return out
    for d in details:
        record(dbm, actor=actor, via="cli", action="delete-session", session_id=d["session_id"],
               detail={**d, "reason": reason, "images_deleted": out.images, "image_bytes": out.image_bytes})
    return out


def _delete_sessions(dbm: Database, session_ids: list[int], out: Deleted, dry_run: bool) -> list[dict]:
    with dbm.write() as db:
        problems, rows = [], []
        for sid in dict.fromkeys(session_ids):
            sess = db.get(m.CalibrationSession, sid)
            if sess is None:
                raise NotFound(f"session {sid} does not exist; `chaincal export-all` or the wizard's "
                               "Calibrations list shows the ids", field="session_id")
            problems += [f"session {sid}: {why}" for why in _blockers(db, sess)]
            rows.append(sess)
        if problems:
            raise Conflict("nothing deleted: " + "; ".join(problems), field="session_id")
        before = _referenced_images(db)
        details = []
        for sess in rows:
            n_res = db.scalar(select(func.count()).select_from(m.Result).where(m.Result.session_id == sess.id))
            out.results += int(n_res or 0)
            out.sessions.append(sess.id)
            details.append({"session_id": sess.id, "name": sess.name, "robot": sess.robot.name,
                            "revision": sess.revision, "results": int(n_res or 0)})
            db.execute(delete(m.Result).where(m.Result.session_id == sess.id))
            db.execute(delete(m.Job).where(m.Job.session_id == sess.id))
            db.delete(sess)
        db.flush()
        _delete_images(db, before - _referenced_images(db), out)
        if dry_run:
            raise _RollBack
    return details


def prune_images(dbm: Database, *, older_than_hours: float, actor: str, dry_run: bool = False) -> Deleted:
    """Delete the images nothing refers to that were stored more than ``older_than_hours`` ago."""
    if older_than_hours < 0:
        raise Conflict(f"--older-than {older_than_hours:g}: give hours >= 0 (default 24)", field="--older-than")
    out = Deleted()
    cut = utcnow() - timedelta(hours=older_than_hours)
    try:
        with dbm.write() as db:
            used = _referenced_images(db)
            old = set(db.scalars(select(m.Image.id).where(m.Image.created_at < cut)))
            _delete_images(db, old - used, out)
            if dry_run:
                raise _RollBack
    except _RollBack:
        return out
    if out.images:
        record(dbm, actor=actor, via="cli", action="prune-images",
               detail={"images_deleted": out.images, "image_bytes": out.image_bytes,
                       "older_than_hours": older_than_hours})
    return out


def vacuum(dbm: Database) -> str:
    """Give the freed pages back to the file system; says what was done (one line)."""
    engine = dbm.engine
    name = engine.dialect.name
    if name == "sqlite":  # outside any transaction: the driver's own connection in autocommit
        raw = engine.raw_connection()
        try:
            conn = raw.driver_connection
            level, conn.isolation_level = conn.isolation_level, None
            try:
                conn.execute("VACUUM")
            finally:
                conn.isolation_level = level
        finally:
            raw.close()
    else:
        with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
            c.execute(text("VACUUM"))
    return "SQLite VACUUM: the file shrank by the freed pages" if name == "sqlite" else \
        "PostgreSQL VACUUM: the space is reusable by the store (VACUUM FULL returns it to the disk)"


__all__ = ["Deleted", "delete_sessions", "prune_images", "vacuum"]
