"""One test per security rule of the service (docs/security.md), against real ``uvicorn`` servers.

A server with accounts (admin, operator, reviewer) and tokens, and a server in open single-user
mode (no accounts, loopback): roles, revoked tokens, CSRF, cross-site requests, sign-off
immutability, zip-slip and zip bombs, a 20 000 x 20 000 PNG refused before decoding, content type
by decoding, no request path into the file system, security headers, and ``serve`` refusing a
non-loopback address without an admin account.
"""

from __future__ import annotations

import contextlib
import struct
import subprocess
import time
import zlib

import httpx
import psutil
import pytest

from support.service import (PY, ROOT, Server, free_port, simulated, store_env, store_settings,
                                  wait_job, zip_folder, zip_members)
from support.accounts import PASSWORDS, bearer, browser_login, make_accounts

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    data = tmp_path_factory.mktemp("svc-security") / "data"
    tokens = make_accounts(data)
    srv = Server(data).start()
    srv.tokens = tokens
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def computed_session(secured):
    """A computed session (imported and run by the operator's token)."""
    with bearer(secured, "operator") as c:
        r = c.post("/api/bundles", files={"file": ("b.zip", zip_folder(simulated()), "application/zip")})
        assert r.status_code == 201, r.text
        sid = r.json()["session_id"]
        r = c.post(f"/api/sessions/{sid}/run")
        assert r.status_code == 202, r.text
        assert wait_job(c, r.json()["job_id"])["state"] == "succeeded"
    return sid


# ------------------------------------------------------------------------------------------
# Accounts, roles, tokens, CSRF
# ------------------------------------------------------------------------------------------
def test_no_credentials_are_refused_when_accounts_exist(secured):
    r = httpx.get(secured.url + "/api/sessions")
    assert r.status_code == 401 and "log in" in r.json()["detail"]["message"]
    assert httpx.get(secured.url + "/api/health").status_code == 200
    me = httpx.get(secured.url + "/api/auth/me").json()
    assert me["authenticated"] is False and me["open_mode"] is False


def test_wrong_password_is_refused(secured):
    r = httpx.post(secured.url + "/api/auth/login", json={"name": "olga", "password": "nope nope"})
    assert r.status_code == 401 and "cookie" not in r.headers.get("set-cookie", "")


def test_operator_cannot_delete_a_user(secured):
    with bearer(secured, "admin") as admin:
        users = {u["name"]: u["id"] for u in admin.get("/api/users").json()}
    with bearer(secured, "operator") as c:
        r = c.delete(f"/api/users/{users['rita']}")
        assert r.status_code == 403 and "needs admin" in r.json()["detail"]["message"]
        assert c.get("/api/users").status_code == 403
        assert c.post("/api/tokens", json={"name": "x"}).status_code == 403
    with browser_login(secured, "olga") as (c, csrf):
        assert c.delete(f"/api/users/{users['rita']}", headers={"X-CSRF-Token": csrf}).status_code == 403
    with bearer(secured, "admin") as admin:
        assert "rita" in {u["name"] for u in admin.get("/api/users").json()}


def test_admin_manages_users_but_keeps_the_last_admin(secured):
    with bearer(secured, "admin") as c:
        r = c.post("/api/users", json={"name": "tmp", "role": "operator", "password": "tmp password"})
        assert r.status_code == 201, r.text
        uid = r.json()["id"]
        assert "tmp password" not in r.text and "argon2" not in r.text
        assert c.post("/api/users", json={"name": "tmp", "role": "operator",
                                          "password": "tmp password"}).status_code == 409
        assert c.patch(f"/api/users/{uid}", json={"role": "reviewer"}).json()["role"] == "reviewer"
        assert c.delete(f"/api/users/{uid}").status_code == 204
        ada = next(u for u in c.get("/api/users").json() if u["name"] == "ada")
        r = c.delete(f"/api/users/{ada['id']}")
        assert r.status_code == 409 and "last admin" in r.json()["detail"]["message"]


def test_reviewer_reads_but_cannot_run_or_edit(secured, computed_session):
    sid = computed_session
    with bearer(secured, "reviewer") as c:
        assert c.get(f"/api/sessions/{sid}").status_code == 200
        assert c.get(f"/api/sessions/{sid}/result").status_code == 200
        r = c.post(f"/api/sessions/{sid}/run")
        assert r.status_code == 403 and "operator or admin" in r.json()["detail"]["message"]
        assert c.patch(f"/api/sessions/{sid}", json={"name": "x"}).status_code == 403


def test_revoked_token_is_refused(secured):
    with bearer(secured, "admin") as admin:
        r = admin.post("/api/tokens", json={"name": "robot AMR-7", "role": "operator"})
        assert r.status_code == 201, r.text
        tok, tid = r.json()["token"], r.json()["id"]
        robot = httpx.Client(base_url=secured.url, headers={"Authorization": f"Bearer {tok}"})
        assert robot.get("/api/sessions").status_code == 200
        assert robot.post("/api/robots", json={"name": "AMR-7", "reflector_rcs": [1, 2, 3]}).status_code == 201
        listed = {t["id"]: t for t in admin.get("/api/tokens").json()}
        assert listed[tid]["revoked_at"] is None and tok not in str(listed)
        assert admin.delete(f"/api/tokens/{tid}").status_code == 204
        r = robot.get("/api/sessions")
        assert r.status_code == 401 and "revoked" in r.json()["detail"]["message"]
        robot.close()
    r = httpx.get(secured.url + "/api/sessions", headers={"Authorization": "Bearer cct_made-up"})
    assert r.status_code == 401


def test_csrf_token_missing_is_refused(secured):
    with browser_login(secured, "olga") as (c, csrf):
        cookies = c.cookies
        assert cookies.get("chaincal_session") and cookies.get("chaincal_csrf") == csrf
        body = {"name": "csrf-robot", "reflector_rcs": [1, 2, 3]}
        r = c.post("/api/robots", json=body)
        assert r.status_code == 403 and "X-CSRF-Token" in r.json()["detail"]["message"]
        assert c.post("/api/robots", json=body, headers={"X-CSRF-Token": "wrong"}).status_code == 403
        assert c.post("/api/robots", json=body, headers={"X-CSRF-Token": csrf}).status_code == 201
        assert c.get("/api/auth/me").json()["csrf_token"] == csrf  # reads need no header
        assert c.post("/api/auth/logout").status_code == 204
        c.cookies.clear()
        assert c.get("/api/sessions").status_code == 401


def test_login_cookie_flags(secured):
    r = httpx.post(secured.url + "/api/auth/login", json={"name": "rita", "password": PASSWORDS["rita"]})
    cookies = {h.split("=", 1)[0]: h.lower() for h in r.headers.get_list("set-cookie")}
    assert "httponly" in cookies["chaincal_session"] and "samesite=strict" in cookies["chaincal_session"]
    assert "httponly" not in cookies["chaincal_csrf"]
    assert "secure" not in cookies["chaincal_session"]  # plain http on loopback; Secure over https


def test_cross_site_browser_request_is_refused(secured):
    with bearer(secured, "operator") as c:
        r = c.post("/api/robots", json={"name": "x", "reflector_rcs": [1, 2, 3]},
                   headers={"Origin": "http://evil.example"})
        assert r.status_code == 403 and r.json()["detail"]["field"] == "origin"
        r = c.post("/api/robots", json={"name": "x", "reflector_rcs": [1, 2, 3]},
                   headers={"Origin": secured.url})
        assert r.status_code == 201


# ------------------------------------------------------------------------------------------
# Sign-off, audit trail
# ------------------------------------------------------------------------------------------
def test_signed_off_calibration_refuses_edits_by_anyone(secured, computed_session):
    with bearer(secured, "operator") as op:
        r = op.post(f"/api/sessions/{computed_session}/revisions")
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        r = op.post(f"/api/sessions/{sid}/run")
        assert wait_job(op, r.json()["job_id"])["state"] == "succeeded"
        assert op.post(f"/api/sessions/{sid}/finalise", json={}).status_code == 403  # operator: no sign-off
    with browser_login(secured, "rita") as (c, csrf):
        r = c.post(f"/api/sessions/{sid}/finalise", json={"note": "accepted"}, headers={"X-CSRF-Token": csrf})
        assert r.status_code == 200 and r.json()["state"] == "finalised", r.text
    edits = [("PATCH", f"/api/sessions/{sid}", {"name": "changed"}),
             ("DELETE", f"/api/sessions/{sid}/chain/0", None),
             ("DELETE", f"/api/sessions/{sid}/captures/0", None),
             ("DELETE", f"/api/sessions/{sid}/evaluation/shots/0", None),
             ("PUT", f"/api/sessions/{sid}/nests", {"nests": {"r": [0, 0, 0]}, "units": "mm"}),
             ("POST", f"/api/sessions/{sid}/tracker/nests",
              {"readings": [{"point_name": "r", "value": [1, 2, 3], "units": "mm"}]}),
             ("PUT", f"/api/sessions/{sid}/evaluation", {"value": [1, 2, 3]}),
             ("POST", f"/api/sessions/{sid}/run", None),
             ("POST", f"/api/sessions/{sid}/finalise", {})]
    for role in ("operator", "admin"):
        with bearer(secured, role) as cl:
            before = cl.get(f"/api/sessions/{sid}").json()
            for method, path, body in edits:
                r = cl.request(method, path, json=body)
                if role == "operator" and path.endswith("/finalise"):
                    assert r.status_code == 403  # not even asked: sign-off is the reviewer's
                    continue
                assert r.status_code == 409, (role, method, path, r.status_code, r.text)
                assert "finalised" in r.json()["detail"]["message"]
            after = cl.get(f"/api/sessions/{sid}").json()
            assert after["name"] == before["name"] and after["state"] == "finalised"
    with bearer(secured, "reviewer") as c:
        trail = c.get(f"/api/sessions/{sid}/audit").json()
    actions = [(e["actor"], e["action"]) for e in trail]
    assert ("token:operator script", "POST /api/sessions/{session_id}/run") in actions
    assert ("rita", "POST /api/sessions/{session_id}/finalise") in actions
    assert any(e["source"] == "result" for e in trail) and any(e["source"] == "finalisation" for e in trail)
    assert [e["at"] for e in trail] == sorted(e["at"] for e in trail)
    refused = [e for e in trail if e["status"] and e["status"] >= 400]
    assert not refused  # only accepted changes are changes


def test_audit_records_imports_with_their_session(secured, computed_session):
    with bearer(secured, "admin") as c:
        trail = c.get(f"/api/sessions/{computed_session}/audit").json()
        assert trail[0]["action"] == "POST /api/bundles" and trail[0]["actor"] == "token:operator script"
        site = c.get("/api/audit", params={"limit": 500}).json()
        assert any(e["action"] == "login" and e["actor"] == "olga" for e in site)
        assert any(e["action"] == "login refused" for e in site)
        assert all("password" not in str(e["detail"]) or "***" in str(e["detail"]) for e in site)


# ------------------------------------------------------------------------------------------
# Uploads
# ------------------------------------------------------------------------------------------
def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def bomb_png(w: int, h: int) -> bytes:
    """A valid grey PNG of w x h zero pixels, compressed to a few hundred KB (never an array)."""
    co = zlib.compressobj(9)
    rows = (b"\x00" * (w + 1)) * 100
    idat = b"".join(co.compress(rows) for _ in range(h // 100)) + co.flush()
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
            + _chunk(b"IDAT", idat) + _chunk(b"IEND", b""))


def _server_rss(srv) -> int:
    return psutil.Process(srv.proc.pid).memory_info().rss


def test_decompression_bomb_png_is_refused_before_decoding(secured):
    data = bomb_png(20000, 20000)
    assert len(data) < 2_000_000
    with bearer(secured, "operator") as c:
        rss0 = _server_rss(secured)
        t0 = time.monotonic()
        r = c.post("/api/images", files={"file": ("bomb.png", data, "image/png")})
        took = time.monotonic() - t0
        assert r.status_code == 413, r.text
        d = r.json()["detail"]
        assert d["limit"] == 100_000_000 and "CHAINCAL_MAX_IMAGE_PIXELS" in d["message"] and "20000x20000" in d["message"]
        assert took < 5 and _server_rss(secured) - rss0 < 150 * 1024**2  # 400 MP were never decoded
        # the same inside a bundle zip
        r = c.post("/api/bundles", files={"file": ("b.zip", zip_members({"session.json": b"{}", "chain/01.png": data}))})
        assert r.status_code in (413, 422), r.text


def test_zip_with_dotdot_is_refused(secured):
    with bearer(secured, "operator") as c:
        for name in ("../evil.png", "chain/../../evil.png", "/etc/evil.png", "C:/evil.png"):
            r = c.post("/api/bundles", files={"file": ("b.zip", zip_members({"session.json": b"{}", name: b"x"}))})
            assert r.status_code == 422 and "escapes" in r.json()["detail"]["message"], (name, r.text)


def test_zip_bomb_is_refused(tmp_path):
    srv = Server(tmp_path / "data", env={"CHAINCAL_MAX_INFLATED_BYTES": str(50 * 1024**2)}).start()
    try:
        bomb = zip_members({"session.json": b"{}", "big.png": b"\x00" * (60 * 1024**2)}, compress=True)
        assert len(bomb) < 1024**2
        with srv.client() as c:
            r = c.post("/api/bundles", files={"file": ("bomb.zip", bomb)})
            assert r.status_code == 413 and "CHAINCAL_MAX_INFLATED_BYTES" in r.json()["detail"]["message"]
            r = c.post("/api/images", files={"file": ("x.png", b"\x89PNG" + b"\x00" * (2 * 1024**2))})
            assert r.status_code in (415, 422)
    finally:
        srv.stop()


def test_content_type_is_checked_by_decoding_never_the_name(secured):
    import cv2
    import numpy as np

    png = cv2.imencode(".png", np.full((40, 60), 128, np.uint8))[1].tobytes()
    with bearer(secured, "operator") as c:
        r = c.post("/api/images", files={"file": ("notes.txt", png, "text/plain")})
        assert r.status_code == 201 and r.json()["format"] == "png" and r.json()["width"] == 60
        r = c.post("/api/images", files={"file": ("photo.png", b"<html>not an image</html>", "image/png")})
        assert r.status_code == 415
        r = c.post("/api/images", files={"file": ("photo.png", png[:-40], "image/png")})
        assert r.status_code == 422


def test_no_request_path_reaches_the_file_system(secured):
    for path in ("/../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/assets/..%2f..%2f..%2fetc%2fpasswd",
                 "/..%5c..%5cetc%5cpasswd", "/api/images/..%2f..%2fetc%2fpasswd/raw"):
        r = httpx.get(secured.url + path)
        assert "root:" not in r.text, path


# ------------------------------------------------------------------------------------------
# Headers
# ------------------------------------------------------------------------------------------
def test_security_headers_on_every_response(secured):
    for path, status in (("/", 200), ("/api/health", 200), ("/api/sessions", 401), ("/api/nope", 401),
                         ("/sessions/3/chain", 200)):
        r = httpx.get(secured.url + path)
        assert r.status_code == status, path
        h = r.headers
        assert h["x-content-type-options"] == "nosniff"
        assert h["x-frame-options"] == "SAMEORIGIN"
        assert h["referrer-policy"] == "same-origin"
        csp = h["content-security-policy"]
        assert "frame-ancestors 'self'" in csp and "object-src 'none'" in csp
        assert "script-src 'self';" in csp and "unsafe-eval" not in csp
    r = httpx.post(secured.url + "/api/robots", json={})  # a refusal carries them too
    assert r.status_code == 401 and r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["cache-control"] == "no-store"
    r = httpx.get(secured.url + "/api/sessions/1/viewer/", headers={"Authorization": f"Bearer {secured.tokens['reviewer']}"})
    assert "'wasm-unsafe-eval'" in r.headers["content-security-policy"]
    r = httpx.get(secured.url + "/docs")
    assert "cdn.jsdelivr.net" in r.headers["content-security-policy"]


# ------------------------------------------------------------------------------------------
# Open single-user mode and the network
# ------------------------------------------------------------------------------------------
def test_open_mode_on_loopback_only(tmp_path):
    srv = Server(tmp_path / "data").start()
    try:
        with srv.client() as c:
            me = c.get("/api/auth/me").json()
            assert me["open_mode"] and me["role"] == "admin" and me["name"] == "local"
            assert c.post("/api/robots", json={"name": "r", "reflector_rcs": [1, 2, 3]}).status_code == 201
            # DNS rebinding (another host name) and requests relayed by a proxy get no free pass
            assert c.get("/api/sessions", headers={"Host": "evil.example"}).status_code == 401
            assert c.get("/api/sessions", headers={"X-Forwarded-For": "10.0.0.9"}).status_code == 401
            trail = c.get("/api/audit").json()
            assert trail[0]["actor"] == "local" and trail[0]["via"] == "local"
        make_accounts(srv.data)  # the first account ends open mode (within a second)
        time.sleep(1.2)
        with srv.client() as c:
            assert c.get("/api/sessions").status_code == 401
    finally:
        srv.stop()


def test_serve_on_network_address_needs_an_admin(tmp_path):
    data = tmp_path / "data"
    port = free_port()
    cmd = [PY, "-m", "chaincal.service", "serve", "--host", "0.0.0.0", "--port", str(port), "--data", str(data)]
    env = store_env(data)
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "refusing to listen on 0.0.0.0" in out.stderr and "chaincal user add" in out.stderr
    out = subprocess.run([PY, "-m", "chaincal.service", "user", "add", "ada", "--role", "operator",
                          "--password-stdin", "--data", str(data)], cwd=ROOT, env=env, input="operator pw 1\n",
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2  # an operator is not an admin
    out = subprocess.run([PY, "-m", "chaincal.service", "user", "add", "root", "--role", "admin",
                          "--password-stdin", "--data", str(data)], cwd=ROOT, env=env, input="short\n",
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "at least 8" in out.stderr
    out = subprocess.run([PY, "-m", "chaincal.service", "user", "add", "root", "--role", "admin",
                          "--password-stdin", "--data", str(data)], cwd=ROOT, env=env, input="admin pw 12\n",
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            try:
                r = httpx.get(f"http://127.0.0.1:{port}/api/sessions", timeout=1)
                break
            except httpx.HTTPError:
                time.sleep(0.2)
        assert r.status_code == 401  # served, but not open
    finally:
        proc.terminate()
        proc.wait(15)
