"""Summary columns kept by every write transaction, so lists need no session loaded.

``calibration_sessions.inputs_complete`` says whether a session's inputs are complete (what
``assemble_bundle`` finds missing: nothing). A session without finalisation, job or result is
then listed ``ready``, else ``draft``. Whatever write path adds, changes or removes an input of a
session (its cameras, captures, evaluation, readings) or of its calibration object (plates,
cameras, chain, nests, stereo images, nest readings), an ORM flush notes the session or object,
and the transaction's commit recomputes the flag of each session concerned before it commits.
On PostgreSQL the rows of the sessions' calibration objects are locked first (in id order, as
``load_session_for_write`` locks them before an edit, so no two writers dead-lock), so two
transactions editing one session's or one object's inputs at once recompute it one after the
other (READ COMMITTED then sees the first's rows).

``results.figures`` is written with the result (:func:`chaincal.service.store.results.add_result`).

:func:`fill_summaries` fills what is unknown (stores upgraded to revision 0007, rows written by
an older version); :func:`chaincal.service.db.migrate` runs it after reaching head.
"""

from __future__ import annotations

import json
import logging
from itertools import chain

from sqlalchemy import event, select, update
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session
from sqlalchemy.orm.attributes import set_committed_value

from .. import models as m
from ..db import Database, after_migrate
from ..figures import FIGURES_VERSION, stored_figures
from .assemble import assemble_bundle
from .common import load_sessions

log = logging.getLogger("chaincal.store")

_KEY = "chaincal.summaries"
_SESSION_ROWS = (m.SessionCamera, m.CaptureRow, m.EvaluationSet)
_OBJECT_ROWS = (m.ObjectPlate, m.ObjectCamera, m.ChainLink, m.Nest, m.StereoImage)
S = m.CalibrationSession


def inputs_complete(sess: m.CalibrationSession) -> bool:
    """Whether nothing is missing from a loaded session's inputs (``assemble_bundle``)."""
    return not assemble_bundle(sess)[2]


def _noted(db: Session) -> dict[str, set[int]]:
    return db.info.setdefault(_KEY, {"sessions": set(), "objects": set(), "evaluations": set()})


@event.listens_for(Session, "after_flush")
def _note_changes(db: Session, _context) -> None:
    noted = None
    for row in chain(db.new, db.dirty, db.deleted):
        kind, key = _input_of(row)
        if kind is not None and key is not None:
            noted = noted or _noted(db)
            noted[kind].add(key)


def _input_of(row) -> tuple[str | None, int | None]:
    if isinstance(row, S):
        return "sessions", row.id
    if isinstance(row, _SESSION_ROWS):
        return "sessions", row.session_id
    if isinstance(row, m.ShotRow):
        return "evaluations", row.evaluation_id
    if isinstance(row, m.TrackerReading):
        return ("sessions", row.session_id) if row.session_id is not None else ("objects", row.object_id)
    if isinstance(row, m.CalibrationObject):
        return "objects", row.id
    if isinstance(row, _OBJECT_ROWS):
        return "objects", row.object_id
    return None, None


@event.listens_for(Session, "before_commit")
def _refresh_on_commit(db: Session) -> None:
    if db.in_nested_transaction():
        return
    db.flush()  # the commit's own flush comes after this hook
    noted = db.info.pop(_KEY, None)
    if not noted:
        return
    ids = set(noted["sessions"])
    if noted["evaluations"]:
        ids |= set(db.scalars(select(m.EvaluationSet.session_id).where(
            m.EvaluationSet.id.in_(noted["evaluations"]))))
    if noted["objects"]:
        ids |= set(db.scalars(select(S.id).where(S.object_id.in_(noted["objects"]))))
    if ids:
        refresh_sessions(db, ids)


@event.listens_for(Session, "after_rollback")
def _forget(db: Session) -> None:
    db.info.pop(_KEY, None)


def refresh_sessions(db: Session, session_ids) -> None:
    """Recompute ``inputs_complete`` of sessions in this transaction (their calibration objects'
    rows locked on PostgreSQL); ``updated_at`` stays as it is."""
    ids = sorted(set(session_ids))
    for k in range(0, len(ids), 100):
        part = ids[k:k + 100]
        db.execute(select(m.CalibrationObject.id).where(m.CalibrationObject.id.in_(
            select(S.object_id).where(S.id.in_(part)))).order_by(m.CalibrationObject.id).with_for_update())
        for sess in load_sessions(db, part, fresh=True):
            try:
                value = inputs_complete(sess)
            except SQLAlchemyError:
                raise
            except Exception:  # noqa: BLE001 - never refuse a write for its summary; list computes it
                log.exception("session %s: completeness not computed", sess.id)
                value = None
            if value != sess.inputs_complete or value is None:
                db.execute(update(S).where(S.id == sess.id).values(inputs_complete=value,
                                                                   updated_at=S.updated_at))
                set_committed_value(sess, "inputs_complete", value)


def fill_summaries(dbm: Database) -> tuple[int, int]:
    """Compute what is unknown: ``inputs_complete`` of sessions and figures of results of
    another version. Returns (sessions, results) filled."""
    n_sess = n_res = 0
    while True:
        with dbm.write() as db:
            ids = list(db.scalars(select(S.id).where(S.inputs_complete.is_(None)).order_by(S.id).limit(100)))
            if not ids:
                break
            for sess in load_sessions(db, ids):
                try:
                    value = inputs_complete(sess)
                except Exception:  # noqa: BLE001 - listed as a draft rather than stop the upgrade
                    log.exception("session %s: completeness not computed", sess.id)
                    value = False
                db.execute(update(S).where(S.id == sess.id).values(inputs_complete=value,
                                                                   updated_at=S.updated_at))
            n_sess += len(ids)
    last = 0
    while True:
        with dbm.write() as db:
            rows = db.execute(select(m.Result.id, m.Result.figures).where(m.Result.id > last)
                              .order_by(m.Result.id).limit(500)).all()
            if not rows:
                break
            last = rows[-1][0]
            stale = [rid for rid, fig in rows if not (isinstance(fig, dict) and fig.get("version") == FIGURES_VERSION)]
            for rid, document in db.execute(select(m.Result.id, m.Result.document).where(m.Result.id.in_(stale))):
                db.execute(update(m.Result).where(m.Result.id == rid).values(figures=stored_figures(_json(document))))
            n_res += len(stale)
    return n_sess, n_res


def _json(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return None


after_migrate(fill_summaries)
