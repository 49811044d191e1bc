"""Backups of a busy site finish in bounded time (the copy does not wait for the writers), and a read-only data directory can
still be checked and backed up, with no traceback; against a real ``chaincal serve``."""

from __future__ import annotations

import subprocess
import threading
import time

import pytest

from support.durability import hammer, noise_png, tmpfs
from support.service import Server, backup_rows, cli, sqlite_only, store_count, STORE

pytestmark = pytest.mark.timeout(300)


def _fill(data, n: int, size: int) -> None:
    """``n`` rows of ``size`` random bytes in the images table, so that the store has the size
    of a site's (with their true SHA-256 and size, so the consistency check holds)."""
    import hashlib
    import os

    from chaincal.service import models as m
    from chaincal.service.db import Database, migrate

    from support.service import store_settings

    settings = store_settings(data)
    migrate(settings)
    dbm = Database(settings)
    try:
        for k in range(n):
            blob = os.urandom(size)
            with dbm.write() as db:
                db.add(m.Image(sha256=hashlib.sha256(blob).hexdigest(), format="png", byte_size=size,
                               width=1, height=1, channels=1, bit_depth=8, data=blob))
    finally:
        dbm.dispose()


def test_backup_finishes_while_uploads_go_on(tmp_path):
    """160 MB store, two clients uploading without pause (tens of writes a second): the backup
    completes in bounded time and holds at least what was acknowledged before it started. (A
    step-wise SQLite backup restarts on every write and never finishes here.)"""
    data = tmp_path / "data"
    dest = tmp_path / ("busy.db" if STORE == "sqlite" else "busy.dump")
    # 160 MB on SQLite, where the copy's length is the point; 40 MB on PostgreSQL (pg_dump
    # reads one snapshot whatever the size)
    n_fill = 40 if STORE == "sqlite" else 10
    _fill(data, n_fill, 4 * 1024**2)
    srv = Server(data).start()
    acks: list[tuple[int, str]] = []
    stop = threading.Event()
    threads = []
    try:
        def upload(c, k):
            r = c.post("/api/images", files={"file": (f"{k}.png", noise_png(4 * 10**7 + k, 320, 240))})
            assert r.status_code == 201, r.text
            return r.json()["id"], r.json()["sha256"]

        threads = hammer(srv, 2, upload, acks, stop)
        time.sleep(1.0)
        n_before = len(acks)
        assert n_before >= 2, "the writers are not writing"
        t0 = time.monotonic()
        try:
            out = cli(data, "backup", str(dest), timeout=90)
        except subprocess.TimeoutExpired:
            pytest.fail("the backup did not finish in 90 s while uploads went on")
        took = time.monotonic() - t0
        n_during = len(acks) - n_before
    finally:
        stop.set()
        for t in threads:
            t.join(30)
        srv.stop()
    assert out.returncode == 0 and "integrity ok" in out.stdout, out.stdout + out.stderr
    assert n_during >= 2, f"only {n_during} uploads during the {took:.1f} s backup: the writers stalled"
    assert took < 60, f"backup took {took:.1f} s under writes"
    n_backup = backup_rows(dest, "images")
    assert n_fill + n_before <= n_backup <= store_count(data, "images")
    print(f"backup under writes: {took:.2f} s, {n_during} uploads meanwhile, {n_backup} images in it")


@sqlite_only  # the PostgreSQL store is not in the data directory
def test_check_and_backup_work_on_a_read_only_data_directory(tmp_path):
    with tmpfs(tmp_path / "ro", 64) as data:
        srv = Server(data).start()
        try:
            with srv.client() as c:
                for k in range(3):
                    assert c.post("/api/images", files={"file": (f"{k}.png", noise_png(k))}).status_code == 201
        finally:
            srv.stop()
        subprocess.run(["mount", "-o", "remount,ro", str(data)], check=True)
        try:
            out = cli(data, "check")
            assert out.returncode == 0 and "check ok" in out.stdout and "3 images" in out.stdout, \
                out.stdout + out.stderr
            assert "Traceback" not in out.stderr
            dest = tmp_path / "from-ro.db"
            out = cli(data, "backup", str(dest))
            assert out.returncode == 0 and "integrity ok" in out.stdout, out.stdout + out.stderr
            assert "Traceback" not in out.stderr
            assert backup_rows(dest, "images") == 3
            out = cli(data, "user", "add", "ada", "--role", "admin", "--password-stdin", input="long password 1\n")
            assert out.returncode == 2 and "cannot be written" in out.stderr and "Traceback" not in out.stderr, \
                out.stderr
        finally:
            subprocess.run(["mount", "-o", "remount,rw", str(data)], check=True)


@sqlite_only  # the write-ahead log is SQLite's
def test_check_and_backup_of_a_read_only_copy_read_its_write_ahead_log(tmp_path):
    """A data folder taken off a PC after a crash: the server was killed, so its last
    transactions are still in ``chaincal.db-wal``. check and backup must see them (and never say
    "check ok" of the older store in the main file)."""
    with tmpfs(tmp_path / "ro", 64) as data:
        srv = Server(data).start()
        try:
            with srv.client() as c:
                for k in range(3):
                    assert c.post("/api/images", files={"file": (f"{k}.png", noise_png(10 + k, 800, 600))}).status_code == 201
        finally:
            srv.kill()  # SIGKILL: no checkpoint at shutdown
        wal = data / "chaincal.db-wal"
        assert wal.stat().st_size > 0
        subprocess.run(["mount", "-o", "remount,ro", str(data)], check=True)
        try:
            out = cli(data, "check")
            assert out.returncode == 0 and "check ok" in out.stdout and "3 images" in out.stdout, \
                out.stdout + out.stderr
            dest = tmp_path / "from-ro-wal.db"
            out = cli(data, "backup", str(dest))
            assert out.returncode == 0 and "integrity ok" in out.stdout, out.stdout + out.stderr
            assert backup_rows(dest, "images") == 3
            # no room to copy the database and its WAL: a clear refusal, never a partial "ok"
            small = tmp_path / "small"
            small.mkdir()
            with tmpfs(small, 1) as tiny:
                out = cli(data, "check", env={"TMPDIR": str(tiny)})
            assert out.returncode == 2 and "write-ahead log" in out.stderr and "Traceback" not in out.stderr, \
                out.stdout + out.stderr
            assert "check ok" not in out.stdout
        finally:
            subprocess.run(["mount", "-o", "remount,rw", str(data)], check=True)
        assert not list(data.glob("*.partial"))


@pytest.mark.skipif(STORE != "postgres", reason="PostgreSQL store only")
def test_postgres_backup_without_pg_dump_says_what_to_install(tmp_path):
    data = tmp_path / "data"
    assert cli(data, "migrate").returncode == 0
    out = cli(data, "backup", str(tmp_path), env={"PATH": str(tmp_path / "empty")})
    assert out.returncode == 2, out.stdout + out.stderr
    assert "pg_dump is not installed" in out.stderr and "export-all" in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("*.dump")) and not list(tmp_path.glob(".*.partial"))
