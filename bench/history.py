"""Benchmark of a fleet's history (not a test): the sessions list, a deep page, a study and a
robot's history with N sessions stored, on SQLite and PostgreSQL.

Run: ``.venv/bin/python bench/history.py`` (N = 100, 1000, 5000 on both stores; a quarter of an
hour or more at 5000 on this machine) or ``--n 100 1000 --store sqlite``. PostgreSQL is the test
cluster of ``scripts/pg.sh`` (``bash scripts/pg.sh start``) or ``CHAINCAL_TEST_PG_URL``.

The store is filled through the store's own functions, not HTTP imports: 20 robots each get a
session imported from one simulated bundle (run once by the pipeline), then revisions of those
sessions make up N; four in ten are given a copy of the computed result (``store.add_result``)
and one in ten of all is finalised. A ``chaincal serve`` process (no workers) answers, and for
each N the benchmark prints the median of 5 requests (after one warm-up) of

* ``GET /api/sessions?limit=50`` (the list's first page) and ``?limit=50&offset=N-50`` (the
  deepest page; for N = 1000 the issue's offset 950), the same page by ``before_id``, and a page
  of ``state=computed``;
* the first ``GET /api/studies/{id}`` of a new study of 200 computed sessions (two groups);
* a robot's sessions, ``GET /api/sessions?robot_id=R&limit=500``, and its history (drift of
  H_ccs_rcs), ``GET /api/robots/{R}/history``;
* the wizard's first page in Chromium at 1024x768: from the tap on *Calibrations* (on the
  studies page) until 50 rows are drawn (``bench/history_wizard.mjs``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
ROBOTS = 20


def fill(dbm, bases: list[int], doc: dict, sha: str, start: int, stop: int) -> None:
    """Sessions number ``start`` .. ``stop - 1``: revisions of the robots' sessions, 40 % computed,
    10 % finalised."""
    from chaincal.service import schemas as s
    from chaincal.service import store

    for k in range(start, stop):
        sid = store.revise_session(dbm, bases[k % len(bases)])
        u = (k * 7) % 10
        if u < 4:
            with dbm.write() as db:
                store.add_result(db, sid, doc, session_sha256=sha)
            if u == 0:
                store.finalise_session(dbm, sid, s.FinaliseIn(note="benchmark"))


def median_time(client, path: str, repeat: int = 5) -> tuple[float, int]:
    """Median wall time [s] of ``GET path`` (after one warm-up) and the number of rows answered."""
    r = client.get(path)
    assert r.status_code == 200, (path, r.status_code, r.text[:300])
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = client.get(path)
        times.append(time.perf_counter() - t0)
        assert r.status_code == 200, r.text[:300]
    body = r.json()
    return statistics.median(times), len(body) if isinstance(body, list) else 1


def study_time(client, n_members: int = 200) -> tuple[float, int]:
    """Time of the first GET of a new study of ``n_members`` computed sessions in two groups."""
    ids = [r["id"] for r in client.get("/api/sessions", params={"state": "computed",
                                                                  "limit": n_members}).json()]
    half = len(ids) // 2
    body = {"name": f"bench {time.time()}", "groups": [
        {"name": "first", "members": [{"session_id": i} for i in ids[:half]]},
        {"name": "second", "members": [{"session_id": i} for i in ids[half:]]}]}
    r = client.post("/api/studies", json=body)
    assert r.status_code == 201, r.text[:300]
    t0 = time.perf_counter()
    r = client.get(f"/api/studies/{r.json()['id']}")
    dt = time.perf_counter() - t0
    assert r.status_code == 200, r.text[:300]
    return dt, len(ids)


def wizard_time(base: str) -> float | None:
    """Seconds from the tap on Calibrations to 50 rows drawn (Chromium), None without a browser."""
    out = subprocess.run(["node", str(ROOT / "bench" / "history_wizard.mjs"), base], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        print("  wizard: " + (out.stderr.strip().splitlines() or ["failed"])[-1])
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])["median_s"]


def run_store(ns: list[int]) -> None:
    """Fill one store (``CHAINCAL_TEST_STORE`` says which) up to each N and time it."""
    from support.service import STORE, Server, simulated, store_settings, zip_folder

    from chaincal.service import jobs, store
    from chaincal.service.db import Database, migrate
    from chaincal.service import models as m

    tmp = Path(tempfile.mkdtemp(prefix="chaincal-bench-history-"))
    data = tmp / "data"
    settings = store_settings(data, sqlite_synchronous="OFF")
    migrate(settings)
    if STORE == "postgres":  # the fill need not survive a power cut (as SQLite's synchronous=OFF above)
        from sqlalchemy import create_engine, text
        from sqlalchemy.pool import NullPool

        engine = create_engine(settings.url, poolclass=NullPool, isolation_level="AUTOCOMMIT")
        with engine.connect() as c:
            c.execute(text("DO $$ BEGIN EXECUTE format('ALTER DATABASE %I SET synchronous_commit = off', "
                           "current_database()); END $$"))
        engine.dispose()
    dbm = Database(settings)
    zipped = zip_folder(simulated("A", 1, 0.25, 3, 4))
    t0 = time.perf_counter()
    bases = [store.import_bundle(dbm, store.read_bundle_zip(zipped, settings)).session_id for _ in range(ROBOTS)]
    jobs.enqueue_run(dbm, bases[0])
    jobs.WorkerPool(dbm, 0, name="bench").run_until_idle()
    with dbm.read() as db:
        row = db.get(m.Result, store.latest_result_id(db, bases[0]))
        doc, sha = json.loads(row.document), row.session_sha256
        robot = db.get(m.CalibrationSession, bases[0]).robot_id
    print(f"[{STORE}] {ROBOTS} imported sessions and one run: {time.perf_counter() - t0:.1f} s", flush=True)
    server = Server(data, env={"CHAINCAL_WORKERS": "0"}).start(timeout=300)  # a loaded machine starts slowly
    n_have = ROBOTS
    try:
        with server.client() as c:
            for n in ns:
                t0 = time.perf_counter()
                fill(dbm, bases, doc, sha, n_have, n)
                n_have = max(n_have, n)
                fill_s = time.perf_counter() - t0
                first, rows = median_time(c, "/api/sessions?limit=50")
                deep, deep_rows = median_time(c, f"/api/sessions?limit=50&offset={n - 50}")
                before = c.get("/api/sessions", params={"limit": 1, "offset": n - 51}).json()[0]["id"]
                keyset = median_time(c, f"/api/sessions?limit=50&before_id={before}")[0]
                computed, _ = median_time(c, "/api/sessions?limit=50&state=computed")
                study, members = study_time(c)
                history, h_rows = median_time(c, f"/api/sessions?robot_id={robot}&limit=500")
                drift = median_time(c, f"/api/robots/{robot}/history")[0]
                wiz = wizard_time(server.url)
                print(f"[{STORE}] N={n:5d} (filled in {fill_s:6.1f} s): list limit=50 {first * 1e3:7.1f} ms "
                      f"({rows} rows); offset {n - 50} {deep * 1e3:7.1f} ms ({deep_rows} rows, "
                      f"{deep / first:.2f}x first); before_id page {keyset * 1e3:7.1f} ms; "
                      f"state=computed {computed * 1e3:7.1f} ms; study of {members} {study * 1e3:7.1f} ms; "
                      f"robot's sessions {h_rows} rows {history * 1e3:7.1f} ms; robot history {drift * 1e3:7.1f} ms; "
                      f"wizard first page "
                      + (f"{wiz * 1e3:.0f} ms" if wiz is not None else "n/a"), flush=True)
    finally:
        server.stop()
        dbm.dispose()
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[100, 1000, 5000], help="session counts (ascending)")
    ap.add_argument("--store", nargs="+", choices=["sqlite", "postgres"], default=["sqlite", "postgres"])
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    ns = sorted(set(args.n))
    if min(ns) < 50 + ROBOTS:
        ap.error(f"--n: at least {50 + ROBOTS} sessions (a deep page of 50 after the {ROBOTS} robots' own)")
    if args.child:
        run_store(ns)
        return 0
    rc = 0
    for st in args.store:  # one process per store: the test support reads CHAINCAL_TEST_STORE on import
        env = {**os.environ, "CHAINCAL_TEST_STORE": st}
        rc |= subprocess.run([sys.executable, __file__, "--child", "--n", *map(str, ns)], env=env).returncode
    return rc


if __name__ == "__main__":
    sys.exit(main())
