"""Jobs: a server killed (SIGKILL) mid-run resumes the job on restart and it completes once;
separate ``chaincal worker`` processes share the queue; lease and ownership rules."""

from __future__ import annotations

import signal
import subprocess
import time
from datetime import timedelta

import pytest

from support.service import (PY, ROOT, Server, simulated, store_check, store_count, store_scalar,
                                  store_settings, wait_job, zip_folder)

pytestmark = pytest.mark.timeout(300)


def _integrity(data) -> str:
    rep = store_check(data)
    return rep.integrity if rep.ok else f"{rep.integrity}: {rep.problems}"


def test_sigkill_during_job_then_restart_completes_once(tmp_path):
    folder = simulated("A", 2, 1.0, 2, 0)  # full resolution: the run takes a second or more
    srv = Server(tmp_path / "data").start()
    try:
        with srv.client() as c:
            r = c.post("/api/bundles", files={"file": ("b.zip", zip_folder(folder), "application/zip")})
            assert r.status_code == 201, r.text
            sid = r.json()["session_id"]
            job_id = c.post(f"/api/sessions/{sid}/run").json()["job_id"]
            t0 = time.monotonic()
            while True:
                j = c.get(f"/api/jobs/{job_id}").json()
                if j["state"] == "running":
                    break
                assert j["state"] == "queued" and time.monotonic() - t0 < 30, j
                time.sleep(0.01)
        srv.kill()
        state = store_scalar(srv.data, "SELECT state FROM jobs WHERE id = :j", j=job_id)
        attempts = store_scalar(srv.data, "SELECT attempts FROM jobs WHERE id = :j", j=job_id)
        assert (state, attempts) == ("running", 1)  # killed mid-run
        assert store_count(srv.data, "results") == 0
        assert _integrity(srv.data) == "ok"

        srv.start()
        with srv.client() as c:
            j = wait_job(c, job_id)
            assert j["state"] == "succeeded", j
            assert j["attempts"] == 2
            results = c.get(f"/api/sessions/{sid}/results").json()
            assert len(results) == 1 and results[0]["job_id"] == job_id
            doc = c.get(f"/api/sessions/{sid}/result").json()
        from support.service import core_result

        assert doc["H_ccs_rcs"] == core_result(folder)["H_ccs_rcs"]
    finally:
        srv.stop()
    assert _integrity(srv.data) == "ok"
    assert store_count(srv.data, "results") == 1


def test_separate_worker_processes(tmp_path):
    folder = simulated("A", 1, 0.25, 3, 10)
    srv = Server(tmp_path / "data", args=["--workers", "0"]).start()
    workers = []
    try:
        with srv.client() as c:
            zipped = zip_folder(folder)
            sids = [c.post("/api/bundles", files={"file": ("b.zip", zipped, "application/zip")}).json()["session_id"]
                    for _ in range(4)]
            jobs = [c.post(f"/api/sessions/{sid}/run").json()["job_id"] for sid in sids]
            # A second run request while the session's job is queued answers with that job.
            again = c.post(f"/api/sessions/{sids[0]}/run")
            assert again.status_code == 202 and again.json() == {"job_id": jobs[0], "state": "queued", "created": False}
            assert len(c.get("/api/jobs", params={"session_id": sids[0]}).json()) == 1
            time.sleep(0.5)
            assert {c.get(f"/api/jobs/{j}").json()["state"] for j in jobs} == {"queued"}
            for _ in range(2):
                workers.append(subprocess.Popen(
                    [PY, "-m", "chaincal.service", "worker", "--data", str(srv.data)], cwd=ROOT, env=srv.env,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            done = [wait_job(c, j) for j in jobs]
            assert {d["state"] for d in done} == {"succeeded"}
            assert all(d["attempts"] == 1 for d in done)
            results = [r for sid in sids for r in c.get(f"/api/sessions/{sid}/results").json()]
            assert sorted(r["job_id"] for r in results) == sorted(jobs)
            assert len({str(r["H_ccs_rcs"]) for r in results}) == 1
            # Once the job has finished, a new request queues a new run.
            r = c.post(f"/api/sessions/{sids[0]}/run").json()
            assert r["created"] is True and r["job_id"] not in jobs
    finally:
        for w in workers:
            w.send_signal(signal.SIGTERM)
        codes = [w.wait(20) for w in workers]
        srv.stop()
    assert codes == [0, 0]
    assert _integrity(srv.data) == "ok"


def test_worker_once_runs_queue_and_exits(tmp_path):
    folder = simulated("A", 1, 0.25, 3, 10)
    srv = Server(tmp_path / "data", args=["--workers", "0"]).start()
    try:
        with srv.client() as c:
            sid = c.post("/api/bundles", files={"file": ("b.zip", zip_folder(folder), "application/zip")}
                         ).json()["session_id"]
            job_id = c.post(f"/api/sessions/{sid}/run").json()["job_id"]
            out = subprocess.run([PY, "-m", "chaincal.service", "worker", "--once", "--data", str(srv.data)],
                                 cwd=ROOT, env=srv.env, capture_output=True, text=True, timeout=120)
            assert out.returncode == 0, out.stderr
            assert c.get(f"/api/jobs/{job_id}").json()["state"] == "succeeded"
    finally:
        srv.stop()


# --- queue rules, in process -----------------------------------------------------------------------
@pytest.fixture
def dbm(tmp_path):
    from chaincal.service.db import Database, migrate

    settings = store_settings(tmp_path / "q", job_lease_seconds=2, job_max_attempts=2)
    migrate(settings)
    d = Database(settings)
    yield d
    d.dispose()


def _session_with_job(dbm, **job):
    from chaincal.service import models as m

    with dbm.write() as db:
        robot = m.Robot(name="r", reflector_rcs=[0, 0, 0])
        obj = m.CalibrationObject(reference_plate="P0")
        db.add_all([robot, obj])
        db.flush()
        sess = m.CalibrationSession(robot_id=robot.id, object_id=obj.id)
        db.add(sess)
        db.flush()
        row = m.Job(session_id=sess.id, session_json="{}", image_map={}, **job)
        db.add(row)
        db.flush()
        return row.id


def test_claim_is_exclusive(dbm):
    from chaincal.service.jobs import claim

    job_id = _session_with_job(dbm)
    assert claim(dbm, "a") == (job_id, 1)
    assert claim(dbm, "b") is None  # running with a live lease


def test_expired_lease_is_taken_over_and_old_owner_cannot_finish(dbm):
    from chaincal.service import models as m
    from chaincal.service.jobs import _owned, claim

    past = m.utcnow() - timedelta(seconds=10)
    job_id = _session_with_job(dbm, state="running", worker_id="otherhost:1:x:0", attempts=1,
                               lease_expires_at=past)
    assert claim(dbm, "b") == (job_id, 2)
    with dbm.write() as db:  # the first owner comes back: its completion matches no row
        from sqlalchemy import update

        r = db.execute(update(m.Job).where(*_owned(job_id, "otherhost:1:x:0", 1)).values(state="succeeded"))
        assert r.rowcount == 0


def test_job_that_keeps_killing_workers_fails(dbm):
    from chaincal.service import models as m
    from chaincal.service.jobs import claim

    past = m.utcnow() - timedelta(seconds=10)
    job_id = _session_with_job(dbm, state="running", worker_id="otherhost:1:x:0", attempts=2,
                               lease_expires_at=past)
    assert claim(dbm, "b") is None
    with dbm.read() as db:
        job = db.get(m.Job, job_id)
        assert job.state == "failed" and "2 attempts" in job.message
        assert job.error["kind"] == "WorkerLost"


def test_dead_local_worker_is_requeued_at_start(dbm):
    from chaincal.service import models as m
    from chaincal.service.jobs import HOST, recover_jobs

    p = subprocess.Popen([PY, "-c", "pass"])
    p.wait()
    job_id = _session_with_job(dbm, state="running", worker_id=f"{HOST}:{p.pid}:deadbeef:0", attempts=1,
                               lease_expires_at=m.utcnow() + timedelta(seconds=600))
    assert recover_jobs(dbm) == 1
    with dbm.read() as db:
        assert db.get(m.Job, job_id).state == "queued"
