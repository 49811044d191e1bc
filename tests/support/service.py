"""Shared helpers of the service tests: a real ``uvicorn`` server process, simulated bundles,
and the store the tests run against.

Not a test module itself (it holds no tests); the ``test_service_*`` modules import from it.

The store is SQLite (a file in each data directory) unless ``CHAINCAL_TEST_STORE=postgres``:
then every data directory gets a fresh database of its own on the PostgreSQL server at
``CHAINCAL_TEST_PG_URL`` (default: the test cluster of ``scripts/pg.sh`` in ``build/pg``), passed
to servers, workers and CLI commands as ``CHAINCAL_DATABASE_URL``, and dropped at the end.
"""

from __future__ import annotations

import atexit
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zipfile
from functools import lru_cache
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
_TMP = Path(tempfile.mkdtemp(prefix="chaincal-svc-tests-"))
atexit.register(shutil.rmtree, _TMP, ignore_errors=True)


STORE = os.environ.get("CHAINCAL_TEST_STORE", "sqlite").strip().lower() or "sqlite"
if STORE not in ("sqlite", "postgres"):
    raise RuntimeError(f"CHAINCAL_TEST_STORE={STORE!r}: use sqlite or postgres")
PG_ADMIN_URL = os.environ.get("CHAINCAL_TEST_PG_URL") or \
    f"postgresql+psycopg://postgres@/postgres?host={(ROOT / 'build' / 'pg').resolve() / 'run'}"
_PG_DBS: dict[str, str] = {}
sqlite_only = pytest.mark.skipif(STORE != "sqlite", reason="SQLite store only")


def _pg_admin(sql: str) -> None:
    from sqlalchemy import create_engine, text
    from sqlalchemy.pool import NullPool

    engine = create_engine(PG_ADMIN_URL, poolclass=NullPool, isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as c:
            c.execute(text(sql))
    finally:
        engine.dispose()


def _drop_pg_databases() -> None:
    for name in list(_PG_DBS.values()):
        try:
            _pg_admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        except Exception:  # noqa: BLE001 - the server may be gone already
            pass


atexit.register(_drop_pg_databases)


def store_url(data: Path) -> str | None:
    """The database URL for data directory ``data``: None (its SQLite file) or a PostgreSQL
    database created for it on first use."""
    if STORE != "postgres":
        return None
    from sqlalchemy.engine import make_url

    key = str(Path(data).resolve())
    if key not in _PG_DBS:
        name = f"t_{os.getpid()}_{len(_PG_DBS)}_{abs(hash(key)) % 10**8}"
        _pg_admin(f'CREATE DATABASE "{name}"')
        _PG_DBS[key] = name
    return make_url(PG_ADMIN_URL).set(database=_PG_DBS[key]).render_as_string(hide_password=False)


def store_env(data: Path, env: dict | None = None) -> dict:
    """The environment of a server, worker or CLI process on data directory ``data``."""
    out = {**os.environ, **(env or {})}
    out.pop("CHAINCAL_DATA_DIR", None)
    url = store_url(data)
    if url:
        out["CHAINCAL_DATABASE_URL"] = url
    else:
        out.pop("CHAINCAL_DATABASE_URL", None)
    return out


def store_settings(data: Path, **kw):
    """:class:`Settings` of data directory ``data`` on the store under test."""
    from chaincal.service.settings import Settings

    return Settings(data_dir=Path(data), database_url=store_url(data), **kw)


def store_engine(data: Path):
    """A SQLAlchemy engine on the store of ``data`` (dispose it after use)."""
    from sqlalchemy import create_engine
    from sqlalchemy.pool import NullPool

    return create_engine(store_settings(data).url, poolclass=NullPool)


def store_scalar(data: Path, sql: str, **params):
    """One value read from the store of ``data``."""
    from sqlalchemy import text

    engine = store_engine(data)
    try:
        with engine.connect() as c:
            return c.execute(text(sql), params).scalar()
    finally:
        engine.dispose()


def cli(data: Path, *args: str, timeout: float = 120, env: dict | None = None,
        **kw) -> subprocess.CompletedProcess:
    """``python -m chaincal.service ARGS --data DATA`` on the store of ``data``."""
    return subprocess.run([PY, "-m", "chaincal.service", *args, "--data", str(data)], cwd=ROOT,
                          env=store_env(data, env), capture_output=True, text=True, timeout=timeout,
                          **kw)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``python -m chaincal.service serve`` on a free loopback port with its own data directory.

    Parameters
    ----------
    data : data directory.
    env : extra environment (``CHAINCAL_*`` settings).
    args : extra command-line arguments of ``serve``.
    """

    def __init__(self, data: Path, env: dict | None = None, args: list[str] | None = None):
        self.data = Path(data)
        self.env = store_env(self.data, {"CHAINCAL_JOB_LEASE_SECONDS": "3", "CHAINCAL_POLL_SECONDS": "0.1",
                                         **(env or {})})
        self.args = args or []
        self.proc: subprocess.Popen | None = None
        self.port = 0
        self.log = self.data.parent / f"{self.data.name}-server.log"

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 60) -> "Server":
        self.port = free_port()
        self.data.mkdir(parents=True, exist_ok=True)
        logf = open(self.log, "ab")
        self.proc = subprocess.Popen(
            [PY, "-m", "chaincal.service", "serve", "--host", "127.0.0.1", "--port", str(self.port),
             "--data", str(self.data), "--log-level", "warning", *self.args],
            env=self.env, cwd=ROOT, stdout=logf, stderr=subprocess.STDOUT)
        logf.close()
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.log.read_text()[-3000:]}")
            try:
                if httpx.get(self.url + "/api/health", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError("server did not come up:\n" + self.log.read_text()[-3000:])

    def client(self, timeout: float = 120) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=timeout)

    def kill(self) -> None:
        """SIGKILL: no shutdown handlers run."""
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.kill()


@lru_cache(maxsize=None)
def simulated(scene: str = "A", seed: int = 1, scale: float = 0.25, captures: int = 3,
              shots: int = 10, **options) -> Path:
    """A simulated bundle folder (made once per test run); ``options`` go to ``simulate_scene``."""
    from chaincal.simulate import simulate_scene

    tag = "-".join(f"{k}{v}" for k, v in sorted(options.items()))
    out = _TMP / f"sim-{scene}-{seed}-{scale}-{captures}-{shots}-{tag}"
    if not (out / "session.json").is_file():
        simulate_scene(scene, seed, out, scale=scale, captures=captures, shots=shots, **options)
    return out


def zip_folder(folder: Path, only_bundle: bool = True) -> bytes:
    """Zip a bundle folder (session.json and the images it names)."""
    buf = io.BytesIO()
    doc = json.loads((folder / "session.json").read_text())
    names = {"session.json"}
    if only_bundle:
        from chaincal.bundle import parse_session

        names |= set(parse_session(doc).image_names())
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for p in sorted(folder.rglob("*")):
            rel = p.relative_to(folder).as_posix()
            if p.is_file() and (not only_bundle or rel in names):
                zf.write(p, rel)
    return buf.getvalue()


def zip_members(members: dict[str, bytes], compress: bool = False) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as zf:
        for k, v in members.items():
            zf.writestr(k, v)
    return buf.getvalue()


def core_result(folder: Path) -> dict:
    """``chaincal run`` on a bundle folder, in this process."""
    from chaincal.bundle import load_bundle
    from chaincal.pipeline import run_pipeline

    lb = load_bundle(folder)
    return run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes)


def wait_job(c: httpx.Client, job_id: int, timeout: float = 120) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        j = c.get(f"/api/jobs/{job_id}").json()
        if j["state"] in ("succeeded", "failed"):
            return j
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not finish: {j}")


def import_and_run(c: httpx.Client, zipped: bytes) -> tuple[int, dict]:
    r = c.post("/api/bundles", files={"file": ("bundle.zip", zipped, "application/zip")})
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    r = c.post(f"/api/sessions/{sid}/run")
    assert r.status_code == 202, r.text
    job = wait_job(c, r.json()["job_id"])
    assert job["state"] == "succeeded", job
    return sid, c.get(f"/api/sessions/{sid}/result").json()


def build_step_by_step(c: httpx.Client, folder: Path) -> int:
    """Build the session of a bundle folder through the fine-grained API calls only."""
    doc = json.loads((folder / "session.json").read_text())
    image_ids: dict[str, int] = {}

    def upload(name: str) -> int:
        if name not in image_ids:
            r = c.post("/api/images", files={"file": (Path(name).name, (folder / name).read_bytes())})
            assert r.status_code == 201, r.text
            image_ids[name] = r.json()["id"]
        return image_ids[name]

    body = {"name": doc.get("name"), "robot": {"name": doc["robot"].get("name"),
                                               "reflector_rcs": doc["robot"]["reflector_rcs"]},
            "cameras": doc["cameras"], "plates": doc["plates"], "reference_plate": doc["reference_plate"]}
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["state"] == "draft"
    for link in doc["chain"]:
        r = c.post(f"/api/sessions/{sid}/chain", json={"image_id": upload(link["image"]),
                                                       "camera": link["camera"], "plates": link["plates"],
                                                       "filename": link["image"]})
        assert r.status_code == 201, r.text
        det = r.json()["detection"]
        assert det["found"] == link["plates"], det
        for d in det["detections"]:
            assert d["n_corners"] == len(d["corners_px"]) > 0
    if "nests_in_reference_plate" in doc:
        r = c.put(f"/api/sessions/{sid}/nests", json={"nests": doc["nests_in_reference_plate"], "units": "mm"})
        assert r.status_code == 200, r.text
    else:
        st = doc["nest_stereo"]
        r = c.put(f"/api/sessions/{sid}/nest-stereo", json={"camera": st["camera"],
                                                             "reflector_offset_mm": st["reflector_offset_mm"]})
        assert r.status_code == 200, r.text
        for im in st["images"]:
            r = c.post(f"/api/sessions/{sid}/nest-stereo/images",
                       json={"image_id": upload(im["image"]), "nests_px": im["nests_px"],
                             "filename": im["image"]})
            assert r.status_code == 201, r.text
    r = c.post(f"/api/sessions/{sid}/tracker/nests", json={"readings": [
        {"point_name": k, "value": v, "units": "mm"} for k, v in doc["tracker"]["nests"].items()]})
    assert r.status_code == 201, r.text
    for h in (doc.get("heading_alignment") or {}).get("readings", []):
        r = c.post(f"/api/sessions/{sid}/heading-readings", json={"reflector_tcs": h["reflector_tcs"],
                                                                  "imu_yaw_deg": h["imu_yaw_deg"]})
        assert r.status_code == 201, r.text
    for cap in doc["captures"]:
        r = c.post(f"/api/sessions/{sid}/captures", json={
            "image_id": upload(cap["image"]), "camera": cap["camera"], "plate": cap["plate"],
            "robot_pose": cap["robot_pose"], "filename": cap["image"]})
        assert r.status_code == 201, r.text
        assert r.json()["detection"]["found"] == [cap["plate"]]
    ev = doc.get("evaluation")
    if ev:
        r = c.put(f"/api/sessions/{sid}/evaluation", json={"value": ev["reference_point_tcs"]})
        assert r.status_code == 200, r.text
        for sh in ev["shots"]:
            body = {"point_px": sh["point_px"], "robot_pose": sh["robot_pose"]}
            if sh.get("image"):
                body.update(image_id=upload(sh["image"]), filename=sh["image"])
            if sh.get("camera"):
                body["camera"] = sh["camera"]
            r = c.post(f"/api/sessions/{sid}/evaluation/shots", json=body)
            assert r.status_code == 201, r.text
    return sid


def sqlite_count(data: Path, table: str) -> int:
    """Rows of ``table`` in the store of ``data`` (SQLite or PostgreSQL, read-only)."""
    return int(store_scalar(data, f"SELECT COUNT(*) FROM {table}"))


store_count = sqlite_count


def store_check(data: Path):
    """``PRAGMA integrity_check`` (SQLite) and the app's own consistency check of the store of
    ``data``; returns the report (``rep.ok``, ``rep.integrity``, ``rep.problems``)."""
    from chaincal.service.db import Database
    from chaincal.service.maintenance import check_store

    dbm = Database(store_settings(data))
    try:
        return check_store(dbm)
    finally:
        dbm.dispose()


def backup_rows(path: Path, table: str) -> int:
    """Rows of ``table`` in a backup file, read by the store's own tools (sqlite3, pg_restore)."""
    if STORE == "sqlite":
        import sqlite3

        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
            return con.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]
        finally:
            con.close()
    out = subprocess.run(["pg_restore", "--data-only", f"--table={table}", "--file=-", str(path)],
                         capture_output=True, text=True, timeout=120, check=True)
    lines = out.stdout.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(f"COPY public.{table} "))
    return lines.index("\\.", start) - start - 1


def server_fixture(label: str, env: dict | None = None):
    """A module-scoped pytest fixture ``server``: one real :class:`Server` per test module.

    Use as ``server = server_fixture("svc-api")`` at module level; ``env`` adds settings.
    """
    @pytest.fixture(scope="module")
    def server(tmp_path_factory):
        srv = Server(tmp_path_factory.mktemp(label) / "data", env=env).start()
        yield srv
        srv.stop()
    return server


def _head() -> str:
    from alembic.config import Config
    from alembic.script import ScriptDirectory

    from chaincal.service.db import MIGRATIONS_DIR

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    return ScriptDirectory.from_config(cfg).get_current_head()


HEAD = _head()
