"""Running sessions and following jobs (polling or server-sent events)."""

from __future__ import annotations

import asyncio
import json

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from sqlalchemy import select

from .. import models as m
from .. import schemas as s
from ..db import Database
from ..errors import NotFound
from ..jobs import enqueue_run, job_out
from .deps import DbDep, notify_workers

router = APIRouter(tags=["jobs"])
ERR = {404: {"model": s.ErrorBody}, 409: {"model": s.ErrorBody}}


@router.post("/sessions/{session_id}/run", status_code=202, response_model=s.JobCreated, responses=ERR,
             summary="Queue a pipeline run of the session (409 listing what is missing); while a run "
                     "of the session is queued or running, answers with that job (created: false)")
def run_session(session_id: int, request: Request, dbm: DbDep) -> s.JobCreated:
    job, created = enqueue_run(dbm, session_id)
    if created:
        notify_workers(request)
    return s.JobCreated(job_id=job.id, state=job.state, created=created)


@router.get("/jobs", response_model=list[s.JobOut], summary="List jobs, newest first")
def list_jobs(dbm: DbDep, state: s.JobState | None = Query(None), session_id: int | None = Query(None),
              limit: int = Query(100, ge=1, le=1000)) -> list[s.JobOut]:
    with dbm.read() as db:
        q = select(m.Job).order_by(m.Job.id.desc()).limit(limit)
        if state:
            q = q.where(m.Job.state == state)
        if session_id is not None:
            q = q.where(m.Job.session_id == session_id)
        return [job_out(j) for j in db.scalars(q)]


def _get_job(dbm: Database, job_id: int) -> s.JobOut:
    with dbm.read() as db:
        job = db.get(m.Job, job_id)
        if job is None:
            raise NotFound(f"no job with id {job_id}", field="job_id")
        return job_out(job)


@router.get("/jobs/{job_id}", response_model=s.JobOut, responses=ERR,
            summary="State (queued, running, succeeded, failed), progress 0..1, message, error")
def get_job(job_id: int, dbm: DbDep) -> s.JobOut:
    return _get_job(dbm, job_id)


@router.get("/jobs/{job_id}/events", response_class=StreamingResponse, responses={
    200: {"content": {"text/event-stream": {}},
          "description": "`event: progress` with the job as JSON whenever it changes; a final "
                         "`event: done` when it succeeded or failed"}, **ERR},
            summary="Progress of a job as server-sent events")
async def job_events(dbm: DbDep, job_id: int, request: Request, interval: float = Query(0.25, ge=0.05, le=5)):
    first = await run_in_threadpool(_get_job, dbm, job_id)  # 404 before the stream starts

    async def stream():
        last = None
        job = first
        idle = 0.0
        yield "retry: 1000\n\n"
        while True:
            data = job.model_dump_json()
            if data != last:
                last = data
                idle = 0.0
                yield f"id: {job.id}-{job.attempts}-{job.progress:.4f}\nevent: progress\ndata: {data}\n\n"
            if job.state in ("succeeded", "failed"):
                yield f"event: done\ndata: {json.dumps({'state': job.state, 'job_id': job.id})}\n\n"
                return
            if await request.is_disconnected():
                return
            await asyncio.sleep(interval)
            idle += interval
            if idle >= 15:
                idle = 0.0
                yield ": keep-alive\n\n"
            job = await run_in_threadpool(_get_job, dbm, job_id)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
