"""Durability: SIGKILL of the server during uploads, imports and jobs (in a loop) loses nothing
that was acknowledged and leaves the store consistent; online backup while serving, restore,
export of everything; a full disk and a read-only data directory give clear errors."""

from __future__ import annotations

import contextlib
import hashlib
import json
import random
import subprocess
import threading
import time
import zipfile
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

from support.service import (PY, ROOT, STORE, Server, backup_rows, cli, free_port, simulated,
                                  sqlite_only, store_check, store_engine, store_settings, wait_job,
                                  zip_folder)
from support.durability import hammer, noise_png, tmpfs

pytestmark = pytest.mark.timeout(300)
ITERATIONS = 3


def check(data: Path):
    """PRAGMA integrity_check (SQLite) and the app's own consistency check of a data directory."""
    rep = store_check(data)
    assert rep.ok, (rep.integrity, rep.problems)
    return rep


def kill_after(srv: Server, threads, stop: threading.Event, seconds: float) -> None:
    time.sleep(seconds)
    srv.kill()
    stop.set()
    for t in threads:
        t.join(30)


def test_sigkill_during_uploads_imports_and_jobs_loses_nothing_acknowledged(tmp_path):
    """In a loop: a job running, two clients uploading and one importing; SIGKILL at a random
    moment; restart; every acknowledged upload, import and job is there, whole, and the store
    passes PRAGMA integrity_check and the app's consistency check."""
    data = tmp_path / "data"
    zipped = zip_folder(simulated())
    n_links = len(json.loads((simulated() / "session.json").read_text())["chain"])
    seed0 = random.randrange(10**6)
    rng = random.Random(seed0)
    uploads: list[tuple[int, str]] = []
    imports: list[int] = []
    jobs: list[int] = []

    def upload(c, k):
        png = noise_png(seed0 * 1000 + k)
        r = c.post("/api/images", files={"file": (f"{k}.png", png)})
        assert r.status_code == 201, r.text
        assert r.json()["sha256"] == hashlib.sha256(png).hexdigest()
        return r.json()["id"], r.json()["sha256"]

    def imp(c, k):
        r = c.post("/api/bundles", files={"file": ("b.zip", zipped, "application/zip")})
        assert r.status_code == 201, r.text
        return r.json()["session_id"]

    srv = Server(data)
    for it in range(ITERATIONS):
        srv.start()
        with srv.client() as c:
            if not imports:
                imports.append(imp(c, 0))
            r = c.post(f"/api/sessions/{imports[-1]}/run")
            assert r.status_code == 202, r.text
            jobs.append(r.json()["job_id"])
        stop = threading.Event()
        n_up = len(uploads)
        threads = hammer(srv, 2, upload, uploads, stop) + hammer(srv, 1, imp, imports, stop)
        kill_after(srv, threads, stop, rng.uniform(1.0, 2.5))
        assert len(uploads) > n_up, f"iteration {it}: no upload was acknowledged before the kill"
        srv.start()
        with srv.client() as c:
            for iid, sha in uploads:
                r = c.get(f"/api/images/{iid}")
                assert r.status_code == 200 and r.json()["sha256"] == sha, (iid, r.text)
            iid, sha = uploads[-1]
            assert hashlib.sha256(c.get(f"/api/images/{iid}/raw").content).hexdigest() == sha
            ids = {s["id"] for s in c.get("/api/sessions", params={"limit": 1000}).json()}
            assert set(imports) <= ids
            assert len(ids) <= len(imports) + 1 + it  # at most one import in flight per kill committed unanswered
            for sid in ids:  # all or nothing: every stored import is complete
                d = c.get(f"/api/sessions/{sid}").json()
                assert d["completeness"]["complete"], d["completeness"]
                assert len(d["object"]["chain"]) == n_links
            for job_id in jobs:  # killed mid-run: resumed, finished once
                assert wait_job(c, job_id, timeout=150)["state"] == "succeeded"
            results = c.get("/api/results", params={"limit": 1000}).json()
            assert sorted(r["job_id"] for r in results if r["job_id"] in jobs) == sorted(jobs)
        srv.kill()  # the check below also runs on a store left by SIGKILL
        check(data)
        print(f"iteration {it}: {len(uploads)} uploads, {len(imports)} imports, {len(jobs)} jobs acknowledged")


def test_backup_while_serving_restore_and_export_all(tmp_path):
    data = tmp_path / "data"
    b1 = tmp_path / ("b1.db" if STORE == "sqlite" else "b1.dump")
    srv = Server(data).start()
    acks: list[tuple[int, str]] = []
    try:
        with srv.client() as c:
            sid = c.post("/api/bundles", files={"file": ("b.zip", zip_folder(simulated()))}).json()["session_id"]
        stop = threading.Event()

        def upload(c, k):
            png = noise_png(10**7 + k)
            r = c.post("/api/images", files={"file": (f"{k}.png", png)})
            assert r.status_code == 201
            return r.json()["id"], r.json()["sha256"]

        threads = hammer(srv, 2, upload, acks, stop)
        time.sleep(0.5)
        n_before = len(acks)
        out = cli(data, "backup", str(b1))
        stop.set()
        for t in threads:
            t.join(30)
        assert out.returncode == 0 and "integrity ok" in out.stdout, out.stderr
        n_backup = backup_rows(b1, "images")
        assert n_backup >= n_before
        out = cli(data, "restore", str(b1), timeout=60)
        assert out.returncode == 2 and "stop it first" in out.stderr, out.stderr
        out = cli(data, "export-all", str(tmp_path / "all"))
        assert out.returncode == 0, out.stderr
        index = json.loads((tmp_path / "all" / "index.json").read_text())
        assert [s["session_id"] for s in index["sessions"]] == [sid]
        with zipfile.ZipFile(tmp_path / "all" / f"session-{sid}.zip") as zf:
            assert "session.json" in zf.namelist()
        with srv.client() as c:  # an exported bundle imports again
            r = c.post("/api/bundles", files={"file": ("b.zip", (tmp_path / "all" / f"session-{sid}.zip").read_bytes())})
            assert r.status_code == 201, r.text
    finally:
        srv.stop()
    out = cli(data, "restore", str(b1), timeout=60)
    assert out.returncode == 0 and "kept as" in out.stdout, out.stderr
    out = cli(data, "check")
    assert out.returncode == 0 and "check ok" in out.stdout, out.stdout + out.stderr
    srv.start()
    try:
        with srv.client() as c:
            assert len(c.get("/api/sessions").json()) == 1  # the second import came after the backup
            for iid, sha in acks[:n_before]:
                assert c.get(f"/api/images/{iid}").json()["sha256"] == sha
    finally:
        srv.stop()


def test_check_finds_a_corrupted_image(tmp_path):
    from chaincal.service import store
    from chaincal.service.db import Database, migrate
    from chaincal.service.maintenance import check_store

    settings = store_settings(tmp_path / "data")
    migrate(settings)
    dbm = Database(settings)
    try:
        iid = store.upload_image(dbm, noise_png(5)).id
        assert check_store(dbm).ok
    finally:
        dbm.dispose()
    from sqlalchemy import text

    engine = store_engine(settings.data_dir)
    with engine.begin() as con:  # the bytes change behind the app's back
        con.execute(text("UPDATE images SET data = :d WHERE id = :i"), {"d": noise_png(6), "i": iid})
    engine.dispose()
    out = cli(settings.data_dir, "check", timeout=60)
    assert out.returncode == 1 and f"image {iid}" in out.stdout and "SHA-256" in out.stdout


@sqlite_only  # on PostgreSQL the store is not in the data directory
def test_full_disk_and_read_only_data_directory_give_clear_errors(tmp_path):
    with tmpfs(tmp_path / "small", 64) as data:
        srv = Server(data).start()
        try:
            ok = []
            with srv.client() as c:
                for k in range(40):
                    png = noise_png(2 * 10**7 + k, 2000, 2000)
                    r = c.post("/api/images", files={"file": (f"{k}.png", png)})
                    if r.status_code == 503:
                        break
                    assert r.status_code == 201, r.text
                    ok.append((r.json()["id"], r.json()["sha256"]))
                assert r.status_code == 503, "the disk never filled"
                assert "disk" in r.json()["detail"]["message"] and "full" in r.json()["detail"]["message"]
                assert c.get("/api/health").status_code == 200  # still serving
                for iid, sha in ok:
                    assert c.get(f"/api/images/{iid}").json()["sha256"] == sha
                assert c.get("/api/sessions").status_code == 200  # reading still works
        finally:
            srv.stop()
        check(data)
        out = subprocess.run([PY, "-m", "chaincal.service", "serve", "--port", str(free_port()), "--data", str(data)],
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and "disk is full" in out.stderr, out.stderr[-2000:]
        subprocess.run(["mount", "-o", "remount,ro", str(data)], check=True)
        out = subprocess.run([PY, "-m", "chaincal.service", "serve", "--port", str(free_port()), "--data", str(data)],
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and "cannot be written" in out.stderr, out.stderr[-2000:]
        assert "Traceback" not in out.stderr
        subprocess.run(["mount", "-o", "remount,rw", str(data)], check=True)
        check(data)
