"""Studies (revision 0003_studies)."""

from __future__ import annotations

import json

from sqlalchemy import func, select
from sqlalchemy.orm import selectinload

from .. import models as m
from .. import schemas as s
from ..db import Database
from ..errors import Conflict, Invalid, NotFound
from .assemble import bundle_of
from .common import load_session
from .results import latest_result_ids



# ------------------------------------------------------------------------------------------
# Studies (revision 0003_studies)
# ------------------------------------------------------------------------------------------
def _label(sess: m.CalibrationSession | None, session_id: int) -> str:
    return _name(sess.name if sess is not None else None, session_id)


def create_study(dbm: Database, body: s.StudyCreate) -> int:
    """Store a study after checking every referenced session and result (refusals name the field)."""
    names = [g.name for g in body.groups]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise Invalid(f"group names must be unique in a study; {sorted(dup)} used twice", field="groups")
    with dbm.write() as db:
        member_names: set[str] = set()
        refs: set[tuple] = set()
        study = m.Study(name=body.name, description=body.description)
        for gi, g in enumerate(body.groups):
            if g.evaluation_session_id is not None:
                field = f"groups[{gi}].evaluation_session_id"
                ev = db.get(m.CalibrationSession, g.evaluation_session_id)
                if ev is None:
                    raise Invalid(f"no session with id {g.evaluation_session_id}", field=field)
                n_shots = db.scalar(select(func.count()).select_from(m.ShotRow).join(
                    m.EvaluationSet, m.ShotRow.evaluation_id == m.EvaluationSet.id).where(
                    m.EvaluationSet.session_id == g.evaluation_session_id))
                if not n_shots:
                    raise Invalid(f"session {g.evaluation_session_id} has no evaluation shots; an "
                                  "evaluation set needs a reference point and shots", field=field)
            grow = m.StudyGroupRow(position=gi, name=g.name, evaluation_session_id=g.evaluation_session_id)
            for mi, mem in enumerate(g.members):
                field = f"groups[{gi}].members[{mi}]"
                if mem.result_id is not None:
                    r = db.get(m.Result, mem.result_id)
                    if r is None:
                        raise Invalid(f"no result with id {mem.result_id}", field=f"{field}.result_id")
                    key = ("r", mem.result_id)
                else:
                    if db.get(m.CalibrationSession, mem.session_id) is None:
                        raise Invalid(f"no session with id {mem.session_id}", field=f"{field}.session_id")
                    key = ("s", mem.session_id)
                if key in refs:
                    raise Invalid(f"{'result' if key[0] == 'r' else 'session'} {key[1]} is in the study "
                                  "twice", field=field)
                refs.add(key)
                if mem.name is not None:
                    if mem.name in member_names:
                        raise Invalid(f"calibration name {mem.name!r} is used twice", field=f"{field}.name")
                    member_names.add(mem.name)
                grow.members.append(m.StudyMember(position=mi, name=mem.name, session_id=mem.session_id,
                                                  result_id=mem.result_id))
            study.groups.append(grow)
        db.add(study)
        db.flush()
        return study.id


def list_studies(dbm: Database) -> list[s.StudySummary]:
    with dbm.read() as db:
        rows = db.scalars(select(m.Study).options(selectinload(m.Study.groups).selectinload(
            m.StudyGroupRow.members)).order_by(m.Study.id)).all()
        return [s.StudySummary(id=r.id, name=r.name, description=r.description, created_at=r.created_at,
                               groups=[s.StudyGroupSummary(name=g.name, n_members=len(g.members),
                                                           evaluation_session_id=g.evaluation_session_id)
                                       for g in r.groups]) for r in rows]


def delete_study(dbm: Database, study_id: int) -> None:
    with dbm.write() as db:
        row = db.get(m.Study, study_id)
        if row is None:
            raise NotFound(f"no study with id {study_id}", field="study_id")
        db.delete(row)


def study_inputs(dbm: Database, study_id: int) -> dict:
    """Everything :func:`chaincal.studies.compute_study` needs, resolved from the store.

    Returns ``{"id", "name", "description", "groups": [{"name", "evaluation_set", "members":
    [{"name", "session_id", "result_id", "result"}], "pending": [...]}], "evaluation_sets":
    {name: (session_id, Bundle)}, "key": cache key}``; ``result`` holds what the study reads of a
    result (``H_ccs_rcs`` and ``inputs``), read from the result rows without their documents.
    Session members resolve to their newest result; members without a result are listed under
    ``pending``. The members cost four queries whatever their number; each group's evaluation
    session is loaded once.
    """
    with dbm.read() as db:
        st = db.scalar(select(m.Study).where(m.Study.id == study_id).options(
            selectinload(m.Study.groups).selectinload(m.StudyGroupRow.members)))
        if st is None:
            raise NotFound(f"no study with id {study_id}", field="study_id")
        members = [mem for g in st.groups for mem in g.members]
        latest = latest_result_ids(db, {mem.session_id for mem in members if mem.result_id is None})
        rids = {mem.result_id if mem.result_id is not None else latest.get(mem.session_id) for mem in members}
        results = {r.id: r for r in db.execute(select(m.Result.id, m.Result.session_id, m.Result.H_ccs_rcs,
                                                      m.Result.inputs).where(m.Result.id.in_(rids - {None})))}
        sids = {mem.session_id for mem in members} | {r.session_id for r in results.values()}
        names = dict(db.execute(select(m.CalibrationSession.id, m.CalibrationSession.name).where(
            m.CalibrationSession.id.in_(sids - {None}))).all())
        groups, ev_sets, key = [], {}, [study_id, str(st.updated_at)]
        for g in st.groups:
            out, pending = [], []
            for mem in g.members:
                rid = mem.result_id if mem.result_id is not None else latest.get(mem.session_id)
                if rid is None:
                    sid = mem.session_id
                    pending.append({"session_id": sid, "name": mem.name or _name(names.get(sid), sid),
                                    "message": f"session {sid} has no result yet"})
                    continue
                row = results[rid]
                name = mem.name or f"{_name(names.get(row.session_id), row.session_id)} (result {rid})"
                out.append({"name": name, "session_id": row.session_id, "result_id": rid,
                            "result": {"H_ccs_rcs": row.H_ccs_rcs, "inputs": row.inputs}})
                key.append(rid)
            ev_name = None
            if g.evaluation_session_id is not None:
                esess = db.get(m.CalibrationSession, g.evaluation_session_id)
                ev_name = f"session {g.evaluation_session_id}" + (f": {esess.name}" if esess and esess.name else "")
                if ev_name not in ev_sets:
                    bundle, _, _ = bundle_of(load_session(db, g.evaluation_session_id))
                    if bundle.evaluation is None or not bundle.evaluation.shots:
                        raise Conflict(f"session {g.evaluation_session_id} (evaluation set of group "
                                       f"{g.name!r}) has no evaluation shots", field="evaluation_session_id")
                    ev_sets[ev_name] = (g.evaluation_session_id, bundle)
                    key += [g.evaluation_session_id, str(esess.updated_at)]
            groups.append({"name": g.name, "evaluation_set": ev_name,
                           "evaluation_session_id": g.evaluation_session_id, "members": out,
                           "pending": pending})
        return {"id": st.id, "name": st.name, "description": st.description,
                "created_at": st.created_at, "groups": groups, "evaluation_sets": ev_sets,
                "key": tuple(str(k) for k in key)}


def _name(name: str | None, session_id: int) -> str:
    return name or f"session {session_id}"
