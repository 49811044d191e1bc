"""Next-best-view guidance of a session: its precision target and the ranked suggestions.

The target (``translation_mm``, ``rotation_deg``: root sums of squares of the per-axis sigmas of
H_ccs_rcs) is the session's when set, else its robot's, else
:data:`chaincal.guidance.DEFAULT_TARGET` (1.0 mm / 0.05 deg). The suggestions come from the
session's newest result (:func:`chaincal.guidance.next_best` on its bundle snapshot); answers are
kept per (result, target) so that a wizard polling after each upload does not recompute them.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict

from sqlalchemy import select

from .. import guidance as core
from ..report_guidance import sigma_history
from . import models as m
from .db import Database
from .errors import Conflict
from .store.common import ensure_editable, get_or_404, load_session
from .store.results import latest_result_id, result_context

_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 32
_LOCK = threading.Lock()


def _target_of(rows) -> dict:
    """The first of ``(source, row)`` whose row has a target, as ``{translation_mm, rotation_deg,
    source}``; else the default."""
    for source, row in rows:
        if row is not None and row.target_translation_mm is not None and row.target_rotation_deg is not None:
            return {"translation_mm": row.target_translation_mm, "rotation_deg": row.target_rotation_deg,
                    "source": source}
    return {**core.DEFAULT_TARGET, "source": "default"}


def effective_target(sess: m.CalibrationSession) -> dict:
    """``{translation_mm, rotation_deg, source}``: the session's, the robot's or the default."""
    return _target_of((("session", sess), ("robot", sess.robot)))


def _set(row, target: dict | None) -> None:
    row.target_translation_mm = None if target is None else float(target["translation_mm"])
    row.target_rotation_deg = None if target is None else float(target["rotation_deg"])


def set_session_target(dbm: Database, session_id: int, target: dict | None) -> dict:
    """Store (or with None clear) the session's target; answers the effective target."""
    with dbm.write() as db:
        sess = load_session(db, session_id)
        ensure_editable(db, sess)
        _set(sess, target)
        db.flush()
        return effective_target(sess)


def set_robot_target(dbm: Database, robot_id: int, target: dict | None) -> dict:
    """Store (or with None clear) the robot's target; answers it (or the default)."""
    with dbm.write() as db:
        robot = get_or_404(db, m.Robot, robot_id, "robot_id", "robot")
        _set(robot, target)
        db.flush()
        return _target_of((("robot", robot),))


def _pending(sess: m.CalibrationSession, bundle) -> dict:
    """Chain images and captures stored since the result's snapshot (not in its adjustment)."""
    chain = len(sess.object.chain) - (len(bundle.chain) if bundle is not None else 0)
    caps = len(sess.captures) - (len(bundle.captures) if bundle is not None else 0)
    return {"chain_images": max(chain, 0), "captures": max(caps, 0)}


def next_best(dbm: Database, session_id: int, limit: int = 10) -> dict:
    """The guidance answer of a session (see :func:`chaincal.guidance.next_best`) with
    ``session_id``, ``result_id``, the effective ``target`` (with its ``source``) and
    ``pending`` (observations stored since that result: run again to include them).

    Raises
    ------
    NotFound : unknown session or no result yet. Conflict : the result has no joint adjustment.
    """
    with dbm.read() as db:
        sess = load_session(db, session_id)
        target = effective_target(sess)
        rid = latest_result_id(db, session_id)
    ctx = result_context(dbm, session_id=session_id, result_id=rid)
    adj = ctx.document.get("adjusted") or {}
    if ctx.bundle is None or "sigmas" not in adj:
        why = adj.get("error") or "the result has no joint adjustment"
        raise Conflict(f"result {ctx.result_id} of session {session_id} cannot be guided ({why}); "
                       f"run the session again with POST /api/sessions/{session_id}/run", field="session_id")
    key = (ctx.result_id, target["translation_mm"], target["rotation_deg"], limit)
    with _LOCK:
        hit = _CACHE.get(key)
    if hit is None:
        t = {"translation_mm": target["translation_mm"], "rotation_deg": target["rotation_deg"]}
        hit = core.next_best(ctx.bundle, ctx.document, t, limit=limit)
        with _LOCK:
            _CACHE[key] = hit
            while len(_CACHE) > _CACHE_SIZE:
                _CACHE.popitem(last=False)
    with dbm.read() as db:
        pending = _pending(load_session(db, session_id), ctx.bundle)
    return {**hit, "session_id": session_id, "result_id": ctx.result_id, "target": target,
            "pending": pending}


def report_guidance(dbm: Database, session_id: int, up_to_result: int) -> dict:
    """``{"history", "target"}`` for the calibration report: the sigma of every result of the
    session up to ``up_to_result`` (oldest first) and the session's effective target."""

    with dbm.read() as db:
        sess = load_session(db, session_id)
        target = effective_target(sess)
        rows = db.execute(select(m.Result.id, m.Result.document).where(m.Result.session_id == session_id,
                                                                       m.Result.id <= up_to_result)
                          .order_by(m.Result.id)).all()
        docs = [(rid, json.loads(doc)) for rid, doc in rows]
    return {"history": sigma_history(docs), "target": target}
