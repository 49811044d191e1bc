"""Results: the latest chaincal-result/1 document of a session and every earlier one."""

from __future__ import annotations

import json

from fastapi import APIRouter, Query
from sqlalchemy import select

from .. import models as m
from .. import schemas as s
from ..errors import NotFound
from ..store import load_session
from ..presenters import result_summary
from .deps import DbDep

router = APIRouter(tags=["results"])
ERR = {404: {"model": s.ErrorBody}}


def _document(row: m.Result) -> s.ResultDocument:
    return s.ResultDocument.model_validate(json.loads(row.document))


@router.get("/sessions/{session_id}/result", response_model=s.ResultDocument, responses=ERR,
            summary="The latest chaincal-result/1 document of the session")
def latest_result(session_id: int, dbm: DbDep) -> s.ResultDocument:
    with dbm.read() as db:
        load_session(db, session_id)
        row = db.scalar(select(m.Result).where(m.Result.session_id == session_id)
                        .order_by(m.Result.id.desc()).limit(1))
        if row is None:
            raise NotFound(f"session {session_id} has no result yet; run it with "
                           f"POST /api/sessions/{session_id}/run", field="session_id")
        return _document(row)


@router.get("/sessions/{session_id}/results", response_model=list[s.ResultSummary], responses=ERR,
            summary="Every result of the session, oldest first (results are never overwritten)")
def session_results(session_id: int, dbm: DbDep) -> list[s.ResultSummary]:
    with dbm.read() as db:
        load_session(db, session_id)
        fin = set(db.scalars(select(m.Finalisation.result_id)))
        return [result_summary(r, fin) for r in db.scalars(
            select(m.Result).where(m.Result.session_id == session_id).order_by(m.Result.id))]


@router.get("/results", response_model=list[s.ResultSummary], summary="List results, newest first")
def list_results(dbm: DbDep, session_id: int | None = Query(None), robot_id: int | None = Query(None),
                 finalised: bool | None = Query(None), limit: int = Query(200, ge=1, le=1000)) -> list[s.ResultSummary]:
    with dbm.read() as db:
        fin = set(db.scalars(select(m.Finalisation.result_id)))
        q = select(m.Result).order_by(m.Result.id.desc())
        if session_id is not None:
            q = q.where(m.Result.session_id == session_id)
        if robot_id is not None:
            q = q.join(m.CalibrationSession, m.CalibrationSession.id == m.Result.session_id).where(
                m.CalibrationSession.robot_id == robot_id)
        if finalised is not None:
            q = q.where(m.Result.id.in_(fin) if finalised else m.Result.id.not_in(fin))
        return [result_summary(r, fin) for r in db.scalars(q.limit(limit))]


@router.get("/results/{result_id}", response_model=s.ResultDocument, responses=ERR,
            summary="One chaincal-result/1 document")
def get_result(result_id: int, dbm: DbDep) -> s.ResultDocument:
    with dbm.read() as db:
        row = db.get(m.Result, result_id)
        if row is None:
            raise NotFound(f"no result with id {result_id}", field="result_id")
        return _document(row)
