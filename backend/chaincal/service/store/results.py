"""Results with their inputs (downloads, reports, 3D view, studies)."""

from __future__ import annotations

import json

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from ...bundle import Bundle, ImageSource, parse_session
from ...errors import ChaincalError
from .. import models as m
from ..db import Database
from ..errors import Conflict, NotFound
from ..figures import stored_figures
from .assemble import bundle_of
from .common import load_session



# ------------------------------------------------------------------------------------------
# Results with their inputs (downloads, reports, 3D view, studies)
# ------------------------------------------------------------------------------------------
class ResultContext:
    """A stored result with the session snapshot it was computed from.

    Attributes
    ----------
    result_id, session_id : ids.
    document : the ``chaincal-result/1`` dict.
    bundle : the validated :class:`~chaincal.bundle.Bundle` of the job's snapshot (the current
        session's bundle when the job row is gone), or None when neither can be had.
    images : an :class:`~chaincal.bundle.ImageSource` reading the snapshot's blobs from the store.
    job_id : the job that computed the result (None for results stored without one).
    """

    def __init__(self, result_id: int, session_id: int, document: dict, bundle: Bundle | None,
                 images, job_id: int | None = None):
        self.result_id = result_id
        self.session_id = session_id
        self.document = document
        self.bundle = bundle
        self.images = images
        self.job_id = job_id


def image_source(dbm: Database, image_map: dict[str, int]):
    """An :class:`~chaincal.bundle.ImageSource` over image blobs of the store (bundle path -> id)."""

    def fetch(name: str) -> bytes:
        if name not in image_map:
            raise KeyError(name)
        with dbm.read() as db:
            data = db.scalar(select(m.Image.data).where(m.Image.id == image_map[name]))
        if data is None:
            raise KeyError(name)
        return data

    return ImageSource(fetch)


def add_result(db: Session, session_id: int, doc: dict, *, job_id: int | None = None,
               session_sha256: str, text: str | None = None, inputs_digest: str | None = None) -> m.Result:
    """Insert a computed ``chaincal-result/1`` document of a session with its list figures.

    Parameters
    ----------
    doc : the result document; ``text`` its JSON (``json.dumps(doc)`` when not given).
    job_id : the job it came from (unique: a job yields one result).
    session_sha256 : SHA-256 of the session.json it was computed from.
    inputs_digest : digest of the inputs it was computed from (:func:`.staleness.inputs_digest`).
    """
    text = json.dumps(doc, allow_nan=False) if text is None else text
    sw = doc.get("software") or {}
    row = m.Result(session_id=session_id, job_id=job_id, session_sha256=session_sha256,
                   inputs=doc.get("inputs") or {}, inputs_digest=inputs_digest, software_name=sw.get("name", "chaincal"),
                   software_version=str(sw.get("version", "")), H_ccs_rcs=doc["H_ccs_rcs"],
                   document=text, figures=stored_figures(doc))
    db.add(row)
    db.flush()
    return row


def latest_result_id(db: Session, session_id: int) -> int | None:
    """Id of the newest result of a session (None without results)."""
    return db.scalar(select(m.Result.id).where(m.Result.session_id == session_id)
                     .order_by(m.Result.id.desc()).limit(1))


def latest_result_ids(db: Session, session_ids) -> dict[int, int]:
    """Id of the newest result of each of several sessions (one query; sessions without a
    result are left out)."""
    ids = set(session_ids) - {None}
    if not ids:
        return {}
    return dict(db.execute(select(m.Result.session_id, func.max(m.Result.id))
                           .where(m.Result.session_id.in_(ids)).group_by(m.Result.session_id)).all())


def result_context(dbm: Database, *, result_id: int | None = None,
                   session_id: int | None = None) -> ResultContext:
    """A result (by id, or the newest of a session) with its bundle and images.

    Raises
    ------
    NotFound
        Unknown session or result, a session without results, or a result of another session.
    """
    with dbm.read() as db:
        if session_id is not None:
            load_session(db, session_id)
            if result_id is None:
                result_id = latest_result_id(db, session_id)
                if result_id is None:
                    raise NotFound(f"session {session_id} has no result yet; run it with "
                                   f"POST /api/sessions/{session_id}/run", field="session_id")
        row = db.get(m.Result, result_id)
        if row is None or (session_id is not None and row.session_id != session_id):
            raise NotFound(f"no result with id {result_id}"
                           + (f" in session {session_id}" if session_id is not None else ""),
                           field="result_id")
        doc = json.loads(row.document)
        sid = row.session_id
        fin = db.get(m.Finalisation, sid)
        if fin is not None and fin.result_id == row.id:
            # the sign-off travels with the downloads (result JSON, report)
            doc["finalisation"] = {"finalised_at": fin.finalised_at.isoformat() + "Z", "note": fin.note,
                                   "override_reason": fin.override_reason}
        raw, image_map = None, None
        if row.job_id is not None:
            job = db.get(m.Job, row.job_id)
            if job is not None:
                raw, image_map = job.session_json.encode(), dict(job.image_map)
        bundle = None
        if raw is not None:
            try:
                bundle = parse_session(raw)
            except ChaincalError:
                bundle = None
        if bundle is None:
            try:
                bundle, _, image_map = bundle_of(load_session(db, sid))
            except (Conflict, ChaincalError):
                bundle, image_map = None, {}
        job_id = row.job_id
    return ResultContext(result_id, sid, doc, bundle, image_source(dbm, image_map or {}), job_id)
