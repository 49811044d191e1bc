"""Session summaries from the database in one query per page (the sessions list, a robot's
history, studies' pickers).

One ``SELECT`` gives each session with its robot, finalisation, latest job and latest result
(correlated ``max(id)`` subqueries on indexed columns), the counts of chain links, captures and
shots, the stored figures of the latest result (``results.figures``) and the state, a ``CASE``
over those in the order :func:`chaincal.service.presenters.session_summary` decides it. Filters
(robot, state, creation time) and paging (``before_id`` keyset and ``offset``) are SQL clauses,
so a deep page costs what the first one does on SQLite and PostgreSQL alike.

Rows whose summaries are not known yet (figures of an older version, a session whose
completeness was never computed) are completed from the documents or sessions on that page
only, one query for all of them.
"""

from __future__ import annotations

import json

from sqlalchemy import Select, case, func, or_, select
from sqlalchemy.orm import Session, aliased

from . import models as m
from . import schemas as s
from .figures import current, listed, stored_figures
from .store import inputs_complete, load_sessions

S = m.CalibrationSession


def _latest(model):
    return select(func.max(model.id)).where(model.session_id == S.id).correlate(S).scalar_subquery()


def _count(model, *where):
    return select(func.count()).select_from(model).where(*where).correlate(S).scalar_subquery()


def summary_select() -> tuple[Select, object]:
    """The summary ``SELECT`` of every session, newest first, and its state expression."""
    job = aliased(m.Job, name="latest_job")
    res = aliased(m.Result, name="latest_result")
    state = case((m.Finalisation.session_id.is_not(None), "finalised"),
                 (job.state.in_(("queued", "running")), job.state),
                 (job.state == "failed", "failed"),
                 (res.id.is_not(None), "computed"),
                 (S.inputs_complete.is_(True), "ready"), else_="draft")
    n_shots = (select(func.count()).select_from(m.ShotRow)
               .join(m.EvaluationSet, m.ShotRow.evaluation_id == m.EvaluationSet.id)
               .where(m.EvaluationSet.session_id == S.id).correlate(S).scalar_subquery())
    q = (select(S.id, S.name, S.robot_id, m.Robot.name.label("robot_name"), S.object_id, S.revision,
                S.parent_id, S.created_at, S.updated_at, S.inputs_complete, state.label("state"),
                job.id.label("job_id"), job.state.label("job_state"), res.id.label("result_id"),
                res.figures.label("figures"),
                _count(m.ChainLink, m.ChainLink.object_id == S.object_id).label("n_chain"),
                _count(m.CaptureRow, m.CaptureRow.session_id == S.id).label("n_captures"),
                n_shots.label("n_shots"))
         .join(m.Robot, m.Robot.id == S.robot_id)
         .outerjoin(m.Finalisation, m.Finalisation.session_id == S.id)
         .outerjoin(job, job.id == _latest(m.Job))
         .outerjoin(res, res.id == _latest(m.Result))
         .order_by(S.id.desc()))
    return q, state


def filtered(q: Select, state_expr, *, robot_id: int | None = None, robot: str | None = None,
             state: str | None = None, created_after=None, created_before=None,
             before_id: int | None = None) -> Select:
    """``q`` with the list's filters as SQL clauses (times naive UTC)."""
    if robot_id is not None:  # the robot with every row of its name (a robot is known by its name)
        r1, r2 = aliased(m.Robot), aliased(m.Robot)  # not correlated with the list's own robot join
        named = select(r1.name).where(r1.id == robot_id).scalar_subquery()
        q = q.where(or_(S.robot_id == robot_id, S.robot_id.in_(select(r2.id).where(r2.name == named))))
    if robot:
        q = q.where(m.Robot.name.contains(robot, autoescape=True))  # % and _ literal
    if created_after is not None:
        q = q.where(S.created_at >= created_after)
    if created_before is not None:
        q = q.where(S.created_at <= created_before)
    if before_id is not None:
        q = q.where(S.id < before_id)
    if state is not None:
        q = q.where(state_expr == state)
    return q


def session_summaries(db: Session, *, limit: int = 200, offset: int = 0, **filters) -> list[s.SessionSummary]:
    """Session summaries newest first; ``filters`` as :func:`filtered` takes them."""
    q, state = summary_select()
    rows = db.execute(filtered(q, state, **filters).limit(limit).offset(offset)).all()
    return summaries_of(db, rows)


def summaries_of(db: Session, rows) -> list[s.SessionSummary]:
    """:class:`SessionSummary` models of rows of :func:`summary_select`."""
    stale = [r.result_id for r in rows if r.result_id is not None and not current(r.figures)]
    figures = {r.result_id: r.figures for r in rows if r.result_id is not None and current(r.figures)}
    if stale:
        for rid, document in db.execute(select(m.Result.id, m.Result.document).where(m.Result.id.in_(stale))):
            figures[rid] = stored_figures(_json(document))
    unknown = [r.id for r in rows if r.state == "draft" and r.inputs_complete is None]
    ready = {sess.id for sess in load_sessions(db, unknown) if inputs_complete(sess)} if unknown else set()
    out = []
    for r in rows:
        fig = listed(figures[r.result_id]) if r.result_id is not None else None
        out.append(s.SessionSummary(
            id=r.id, name=r.name, robot=s.RobotRef(id=r.robot_id, name=r.robot_name), object_id=r.object_id,
            revision=r.revision, parent_id=r.parent_id, state="ready" if r.id in ready else r.state,
            n_chain=r.n_chain, n_captures=r.n_captures, n_shots=r.n_shots, latest_result_id=r.result_id,
            latest_job=s.JobCreated(job_id=r.job_id, state=r.job_state) if r.job_id is not None else None,
            figures=s.ResultFigures(result_id=r.result_id, **fig) if fig is not None else None,
            created_at=r.created_at, updated_at=r.updated_at))
    return out


def _json(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return None
