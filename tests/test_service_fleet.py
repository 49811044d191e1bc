"""Workers elsewhere: three ``chaincal worker`` processes share one queue of 30 jobs and run each
exactly once; a SIGKILLed worker's job is taken over by another when its lease runs out. Runs on
the store under test (SQLite, or PostgreSQL with ``CHAINCAL_TEST_STORE=postgres``, where claims
use ``SELECT ... FOR UPDATE SKIP LOCKED``)."""

from __future__ import annotations

import collections
import re
import signal
import subprocess
import time

import pytest
from sqlalchemy import text

from support.service import (PY, ROOT, Server, simulated, store_check, store_engine, wait_job,
                                  zip_folder)

pytestmark = pytest.mark.timeout(900)
N_JOBS = 30
N_WORKERS = 3


def _jobs_table(data) -> dict[int, tuple[str, str | None, int]]:
    """id -> (state, worker_id, attempts), read straight from the store."""
    engine = store_engine(data)
    try:
        with engine.connect() as c:
            return {r[0]: (r[1], r[2], r[3]) for r in c.execute(
                text("SELECT id, state, worker_id, attempts FROM jobs ORDER BY id"))}
    finally:
        engine.dispose()


def _pid(worker_id: str | None) -> int | None:
    return int(worker_id.split(":")[1]) if worker_id else None


def test_three_workers_run_thirty_jobs_once_and_take_over_a_killed_workers_job(tmp_path):
    folder = simulated("A", 1, 0.25, 3, 10)
    srv = Server(tmp_path / "data", args=["--workers", "0"]).start()
    workers: list[subprocess.Popen] = []
    logs = [tmp_path / f"worker-{k}.log" for k in range(N_WORKERS)]
    try:
        with srv.client() as c:
            zipped = zip_folder(folder)
            sids = []
            for _ in range(N_JOBS):  # one session per job (a pending run of a session is reused)
                r = c.post("/api/bundles", files={"file": ("b.zip", zipped, "application/zip")})
                assert r.status_code == 201, r.text
                sids.append(r.json()["session_id"])
            jobs = [c.post(f"/api/sessions/{sid}/run").json()["job_id"] for sid in sids]
            assert len(set(jobs)) == N_JOBS
            assert {s for s, _, _ in _jobs_table(srv.data).values()} == {"queued"}
            for log in logs:
                with open(log, "wb") as fh:
                    workers.append(subprocess.Popen(
                        [PY, "-m", "chaincal.service", "worker", "--data", str(srv.data)], cwd=ROOT,
                        env=srv.env, stdout=fh, stderr=subprocess.STDOUT))
            victim = workers[0]
            t0 = time.monotonic()
            victim_job = None
            while victim_job is None:  # SIGKILL the first worker while it runs a job
                assert time.monotonic() - t0 < 120, "worker 0 never claimed a job"
                running = [jid for jid, (state, wid, _) in _jobs_table(srv.data).items()
                           if state == "running" and _pid(wid) == victim.pid]
                if running:
                    victim.send_signal(signal.SIGSTOP)  # frozen: it cannot finish the job meanwhile
                    state, wid, _ = _jobs_table(srv.data)[running[0]]
                    if state == "running" and _pid(wid) == victim.pid:
                        victim_job = running[0]
                        victim.send_signal(signal.SIGKILL)
                        victim.wait(10)
                    else:  # it finished just before: let it go on to its next job
                        victim.send_signal(signal.SIGCONT)
                time.sleep(0.02)
            assert _jobs_table(srv.data)[victim_job][0] == "running"  # killed mid-run

            done = {j: wait_job(c, j, timeout=600) for j in jobs}
            assert {d["state"] for d in done.values()} == {"succeeded"}, \
                [d for d in done.values() if d["state"] != "succeeded"]
            results = [res for sid in sids for res in c.get(f"/api/sessions/{sid}/results").json()]
            result_docs = {str(res["H_ccs_rcs"]) for res in results}
    finally:
        for w in workers[1:]:
            w.send_signal(signal.SIGTERM)
        codes = [w.wait(30) for w in workers[1:]]
        srv.stop()
    assert codes == [0] * (N_WORKERS - 1)

    # exactly one claim per job, two for the job whose worker was killed
    table = _jobs_table(srv.data)
    attempts = {j: table[j][2] for j in jobs}
    assert attempts == {j: 2 if j == victim_job else 1 for j in jobs}
    assert {d["attempts"] for j, d in done.items() if j != victim_job} == {1}
    # one result per job, all the same calibration
    assert sorted(res["job_id"] for res in results) == sorted(jobs)
    assert len(result_docs) == 1
    # the workers' own logs: every job completed once, by a live worker; the work was shared
    completed = collections.Counter()
    by_worker = collections.Counter()
    for k, log in enumerate(logs):
        for jid in re.findall(r"chaincal\.jobs: job (\d+) succeeded", log.read_text()):
            completed[int(jid)] += 1
            by_worker[k] += 1
    assert completed == collections.Counter({j: 1 for j in jobs}), completed
    assert _pid(table[victim_job][1]) in {w.pid for w in workers[1:]}
    assert by_worker[1] >= 1 and by_worker[2] >= 1, by_worker
    rep = store_check(srv.data)
    assert rep.ok, (rep.integrity, rep.problems)
