"""Pipeline jobs: rows in the database, claimed and executed by workers.

Life of a job
-------------
``POST /api/sessions/{id}/run`` snapshots the session (its session.json and the image ids) into
a ``queued`` job row; the request returns at once. A worker (threads started with the server, or
``chaincal worker`` processes, on this host or others sharing a PostgreSQL store) claims the
oldest claimable job with a compare-and-set ``UPDATE ... WHERE id = ? AND state = ? AND attempts
= ?``, so two workers never run the same attempt. On PostgreSQL the candidates are read with
``SELECT ... FOR UPDATE SKIP LOCKED``: workers on several hosts claim different jobs at once
instead of queueing behind one row lock (SQLite's ``BEGIN IMMEDIATE`` serialises claims). While
it runs, a heartbeat renews the job's lease and the pipeline's progress is written to the row
(throttled); ``GET /api/jobs/{id}`` and the SSE stream read it from there.

A job stays claimable while ``running`` if its lease expired (its worker died) or if its worker
lived on this host in a process that no longer exists (detected at start-up, so a server killed
mid-run resumes its job right away). Completion is conditional on still owning the attempt, and
``results.job_id`` is unique: a job yields at most one result, however often it was restarted.
A job that took down its worker ``job_max_attempts`` times fails.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
import traceback
import uuid
from datetime import timedelta

from sqlalchemy import or_, select, update

from ..bundle import ImageSource, parse_session, sha256
from ..errors import ChaincalError
from ..pipeline import DetectionCache, run_pipeline
from . import models as m
from . import schemas as s
from .db import Database
from .detect import image_decoder, store_run_detections, stored_detections
from .errors import Conflict
from .store import add_result, bundle_of, is_finalised, load_session
from .store.staleness import inputs_digest, normalised

log = logging.getLogger("chaincal.jobs")

HOST = socket.gethostname()
PROCESS_TOKEN = uuid.uuid4().hex[:12]


def worker_id(n: int | str) -> str:
    """``host:pid:token:n`` — the token tells this process from a dead one with the same pid."""
    return f"{HOST}:{os.getpid()}:{PROCESS_TOKEN}:{n}"


def _process_dead(wid: str | None) -> bool:
    if not wid:
        return False
    parts = wid.split(":")
    if len(parts) < 3 or parts[0] != HOST:
        return False
    try:
        pid = int(parts[1])
    except ValueError:
        return False
    if pid == os.getpid():
        return parts[2] != PROCESS_TOKEN
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    # pid alive: a zombie or unrelated process reusing the pid is caught by the lease
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] == "Z"
    except OSError:
        return False


# ------------------------------------------------------------------------------------------
# Queue operations
# ------------------------------------------------------------------------------------------
def enqueue_run(dbm: Database, session_id: int) -> tuple[m.Job, bool]:
    """Snapshot a complete session into a queued job (409 listing what is missing otherwise).

    Idempotent while a run is pending: when a job of the session is still queued or running, that
    job is returned (second value False) instead of queuing another one, so a double tap on *Run*
    or a retried request yields one job and one result.
    """
    with dbm.write() as db:
        # the session's row lock serialises concurrent run requests on PostgreSQL (READ
        # COMMITTED would let both see no pending job); SQLite's BEGIN IMMEDIATE already does
        db.execute(select(m.CalibrationSession.id).where(m.CalibrationSession.id == session_id)
                   .with_for_update())
        sess = load_session(db, session_id)
        pending = db.scalar(select(m.Job).where(m.Job.session_id == session_id,
                                                m.Job.state.in_(("queued", "running")))
                            .order_by(m.Job.id.desc()).limit(1))
        if pending is not None:
            return pending, False
        if is_finalised(db, session_id):
            raise Conflict(f"session {session_id} is finalised; its accepted result stays as it is. "
                           f"Create a revision (POST /api/sessions/{session_id}/revisions) to run again",
                           field="session_id")
        bundle, raw, image_map = bundle_of(sess)
        raw = _original_if_unchanged(sess, bundle, raw)
        job = m.Job(session_id=session_id, kind="run", state="queued", progress=0.0, message="queued",
                    session_json=raw.decode(), image_map=image_map, attempts=0)
        db.add(job)
        db.flush()
        return job, True


def _digest(raw: bytes, doc: dict) -> str:
    """The inputs digest of a result: its session as validated and its images' SHA-256."""

    images = (doc.get("inputs") or {}).get("images") or {}
    return inputs_digest(normalised(raw), {k: v for k, v in images.items() if isinstance(v, str)})


def _original_if_unchanged(sess: m.CalibrationSession, bundle, raw: bytes) -> bytes:
    """The imported session.json when the session still says the same (same hashes as the CLI)."""
    original = sess.imported_session_json
    if not original:
        return raw
    try:
        if parse_session(original) == bundle:
            return original.encode("utf-8")
    except ChaincalError:
        pass
    return raw


def recover_jobs(dbm: Database) -> int:
    """Re-queue running jobs whose worker process on this host is gone; returns how many."""
    n = 0
    with dbm.write() as db:
        for job in db.scalars(select(m.Job).where(m.Job.state == "running")):
            if _process_dead(job.worker_id):
                log.warning("job %s: worker %s is gone; re-queued", job.id, job.worker_id)
                job.state = "queued"
                job.message = f"re-queued: worker {job.worker_id} stopped during attempt {job.attempts}"
                job.worker_id = None
                job.lease_expires_at = None
                n += 1
    return n


def claim(dbm: Database, wid: str) -> tuple[int, int] | None:
    """Claim the oldest claimable job for worker ``wid``: ``(job id, attempt)`` or None."""
    settings = dbm.settings
    now = m.utcnow()
    with dbm.write() as db:
        candidates = db.execute(
            select(m.Job.id, m.Job.state, m.Job.attempts, m.Job.worker_id)
            .where(or_(m.Job.state == "queued",
                       (m.Job.state == "running") & (m.Job.lease_expires_at < now)))
            .order_by(m.Job.created_at, m.Job.id).limit(5)
            .with_for_update(skip_locked=True)).all()  # no-op on SQLite (BEGIN IMMEDIATE)
        for job_id, state, attempts, old in candidates:
            if attempts >= settings.job_max_attempts:
                db.execute(update(m.Job).where(m.Job.id == job_id, m.Job.state == state,
                                               m.Job.attempts == attempts).values(
                    state="failed", finished_at=now, worker_id=None,
                    message=f"failed: gave up after {attempts} attempts",
                    error={"message": f"the job stopped its worker {attempts} times (last: {old}); "
                                      "it is not retried", "field": None, "kind": "WorkerLost"}))
                continue
            res = db.execute(
                update(m.Job).where(m.Job.id == job_id, m.Job.state == state, m.Job.attempts == attempts)
                .values(state="running", worker_id=wid, attempts=attempts + 1, started_at=now,
                        heartbeat_at=now,
                        lease_expires_at=now + timedelta(seconds=settings.job_lease_seconds),
                        message=f"running (attempt {attempts + 1})"))
            if res.rowcount == 1:
                return job_id, attempts + 1
    return None


def _owned(job_id: int, wid: str, attempt: int):
    return (m.Job.id == job_id, m.Job.state == "running", m.Job.worker_id == wid,
            m.Job.attempts == attempt)


class _Heartbeat(threading.Thread):
    """Renews a job's lease until stopped; notes when the job was taken away."""

    def __init__(self, dbm: Database, job_id: int, wid: str, attempt: int):
        super().__init__(daemon=True, name=f"heartbeat-{job_id}")
        self.dbm, self.job_id, self.wid, self.attempt = dbm, job_id, wid, attempt
        self.stop = threading.Event()
        self.lost = False

    def run(self) -> None:
        period = max(0.2, self.dbm.settings.job_lease_seconds / 3)
        while not self.stop.wait(period):
            try:
                now = m.utcnow()
                with self.dbm.write() as db:
                    r = db.execute(update(m.Job).where(*_owned(self.job_id, self.wid, self.attempt)).values(
                        heartbeat_at=now,
                        lease_expires_at=now + timedelta(seconds=self.dbm.settings.job_lease_seconds)))
                    if r.rowcount == 0:
                        self.lost = True
                        return
            except Exception:  # pragma: no cover - database briefly unavailable
                log.exception("heartbeat of job %s failed", self.job_id)


def run_job(dbm: Database, job_id: int, wid: str, attempt: int) -> None:
    """Execute one claimed job: decode each image once, run the pipeline, store the result."""

    with dbm.read() as db:
        job = db.get(m.Job, job_id)
        raw = job.session_json.encode()
        image_map = dict(job.image_map)
        session_id = job.session_id
    hb = _Heartbeat(dbm, job_id, wid, attempt)
    hb.start()
    last = [0.0, ""]

    def progress(frac: float, msg: str) -> None:
        t = time.monotonic()
        if msg == last[1] and t - last[0] < 0.25 and frac < 1.0:
            return
        if t - last[0] < 0.1 and frac < 1.0:
            return
        last[0], last[1] = t, msg
        try:
            with dbm.write() as db:
                db.execute(update(m.Job).where(*_owned(job_id, wid, attempt)).values(
                    progress=min(max(float(frac), 0.0), 0.99), message=msg[:500]))
        except Exception:  # pragma: no cover - progress is best effort, the run goes on
            log.exception("job %s: progress not recorded", job_id)

    def fetch(name: str) -> bytes:
        if name not in image_map:
            raise KeyError(name)
        with dbm.read() as db:
            return db.scalar(select(m.Image.data).where(m.Image.id == image_map[name]))

    error = None
    doc = None
    try:
        bundle = parse_session(raw)
        # reuse what the uploads did: stored detections, pixels decoded at upload
        images = ImageSource(fetch, decoder=image_decoder(dbm, image_map))
        dets = DetectionCache(bundle, images)
        try:
            dets.cache.update(stored_detections(dbm, session_id, bundle, image_map))
        except Exception:  # pragma: no cover - reuse is an optimisation; detect again instead
            log.exception("job %s: stored detections not reused", job_id)
        doc = run_pipeline(bundle, images, progress=progress, session_bytes=raw, detections=dets)
        text = json.dumps(doc, allow_nan=False)
        try:  # keep the corners for the wizard; never fails the job
            store_run_detections(dbm, session_id, bundle, dets.cache, image_map)
        except Exception:  # pragma: no cover
            log.exception("job %s: storing detections failed", job_id)
    except ChaincalError as e:
        error = {**e.to_dict(), "kind": type(e).__name__}
    except Exception as e:  # a bug: keep the traceback for the log, a message for the user
        log.exception("job %s failed", job_id)
        error = {"message": f"internal error: {type(e).__name__}: {e}", "field": None, "file": None,
                 "kind": "InternalError", "traceback": traceback.format_exc()[-4000:]}
    finally:
        hb.stop.set()
        hb.join(timeout=5)
    now = m.utcnow()
    with dbm.write() as db:
        if error is None:
            res = add_result(db, session_id, doc, job_id=job_id, session_sha256=sha256(raw), text=text,
                             inputs_digest=_digest(raw, doc))
            values = dict(state="succeeded", progress=1.0, message="succeeded", result_id=res.id,
                          finished_at=now, lease_expires_at=None)
        else:
            res = None
            values = dict(state="failed", message=f"failed: {error['message']}"[:500], error=error,
                          finished_at=now, lease_expires_at=None)
        r = db.execute(update(m.Job).where(*_owned(job_id, wid, attempt)).values(**values))
        if r.rowcount != 1:
            log.warning("job %s attempt %s: lost the job before completing; result discarded",
                        job_id, attempt)
            db.rollback()
            return
    log.info("job %s %s", job_id, values["state"])


class WorkerPool:
    """Worker threads that claim and run jobs until stopped.

    Parameters
    ----------
    dbm : the database.
    n : number of threads.
    name : prefix of the worker ids.
    """

    def __init__(self, dbm: Database, n: int, name: str = "w"):
        self.dbm = dbm
        self.n = n
        self.name = name
        self.stop = threading.Event()
        self.wake = threading.Event()
        self.threads: list[threading.Thread] = []
        self.busy: dict[str, tuple[int, int]] = {}

    def start(self) -> None:
        recover_jobs(self.dbm)
        for k in range(self.n):
            t = threading.Thread(target=self._loop, args=(worker_id(f"{self.name}{k}"),),
                                 daemon=True, name=f"chaincal-worker-{k}")
            t.start()
            self.threads.append(t)

    def notify(self) -> None:
        """Wake idle workers (a job was queued in this process)."""
        self.wake.set()

    def _loop(self, wid: str) -> None:
        poll = self.dbm.settings.poll_seconds
        last_recovery = time.monotonic()
        while not self.stop.is_set():
            try:
                if wid.endswith(":" + f"{self.name}0") and time.monotonic() - last_recovery > 10:
                    last_recovery = time.monotonic()
                    recover_jobs(self.dbm)  # a local worker process died while we run
                got = claim(self.dbm, wid)
            except Exception:  # pragma: no cover - database briefly unavailable
                log.exception("claiming a job failed")
                got = None
            if got is None:
                self.wake.wait(poll)
                self.wake.clear()
                continue
            job_id, attempt = got
            self.busy[wid] = got
            try:
                run_job(self.dbm, job_id, wid, attempt)
            except Exception:  # pragma: no cover
                log.exception("job %s crashed its worker", job_id)
            finally:
                self.busy.pop(wid, None)

    def run_until_idle(self, timeout: float = 600.0) -> None:
        """Run queued jobs in the calling thread until none is left (used by ``--demo``)."""
        wid = worker_id(f"{self.name}-inline")
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            got = claim(self.dbm, wid)
            if got is None:
                return
            run_job(self.dbm, got[0], wid, got[1])

    def shutdown(self, timeout: float = 5.0) -> None:
        """Stop claiming; hand back jobs still running so another worker can take them."""
        self.stop.set()
        self.wake.set()
        for t in self.threads:
            t.join(timeout=timeout)
        for wid, (job_id, attempt) in list(self.busy.items()):
            with self.dbm.write() as db:
                db.execute(update(m.Job).where(*_owned(job_id, wid, attempt)).values(
                    state="queued", worker_id=None, lease_expires_at=None, attempts=attempt - 1,
                    message="re-queued: the worker was shut down"))


def job_out(job: m.Job) -> s.JobOut:
    return s.JobOut(id=job.id, job_id=job.id, session_id=job.session_id, kind=job.kind, state=job.state,
                    progress=job.progress, message=job.message, error=job.error, attempts=job.attempts,
                    result_id=job.result_id, created_at=job.created_at, started_at=job.started_at,
                    finished_at=job.finished_at)
