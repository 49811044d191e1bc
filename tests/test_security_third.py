"""Hardening, third pass: each hole of the adversarial probe replayed against a real
``chaincal serve`` with accounts (SQLite, and PostgreSQL with ``CHAINCAL_TEST_STORE=postgres``),
and the refusal asserted.

Token chains revoked with their account; the login and password-change throttle counting before
the verification; the audit body whatever the spelling of the content type; nesting bounded
before parsing (bundles, camera imports, JSON bodies, ``chaincal run``); NUL in a query; the
echo of validation errors bounded; half-sent requests cut off; printable boards with names HTTP
headers cannot carry; one length limit on both stores; 400 answers as the documented object;
PNG channels counted as OpenCV decodes them, progressive JPEGs by their coefficient buffers, and
the decode budget. The memory figure under eight hostile uploads at once is printed by
``bench/memory.py`` (a benchmark, not a test).
"""

from __future__ import annotations

import io
import json
import socket
import struct
import subprocess
import sys
import threading
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from support.bombs import png_chunk, zero_png
from support.accounts import make_accounts
from support.service import ROOT, Server, simulated, store_scalar, zip_members

pytestmark = pytest.mark.timeout(240)
TIMEOUT_S = 2  # CHAINCAL_REQUEST_TIMEOUT_SECONDS of the test server


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    data = tmp_path_factory.mktemp("svc-third") / "data"
    tokens = make_accounts(data)
    s = Server(data, env={"CHAINCAL_TRUSTED_PROXIES": "127.0.0.1",
                          "CHAINCAL_REQUEST_TIMEOUT_SECONDS": str(TIMEOUT_S)}).start()
    s.tokens = tokens
    yield s
    s.stop()


def bearer(srv, role: str = "operator", token: str | None = None) -> httpx.Client:
    return httpx.Client(base_url=srv.url, timeout=120,
                        headers={"Authorization": f"Bearer {token or srv.tokens[role]}"})


def count(srv, table: str) -> int:
    return int(store_scalar(srv.data, f"SELECT COUNT(*) FROM {table}"))


# ------------------------------------------------------------------------------------------
# Token chains end with the account that issued them
# ------------------------------------------------------------------------------------------
def _issue(srv, via: httpx.Client, name: str, headers: dict | None = None) -> dict:
    r = via.post("/api/tokens", json={"name": name, "role": "admin"}, headers=headers or {})
    assert r.status_code == 201, r.text
    return r.json()


@pytest.mark.parametrize("action", ["delete", "demote", "disable"])
def test_token_chains_end_with_the_account(srv, action):
    with bearer(srv, "admin") as site:
        r = site.post("/api/users", json={"name": "eve", "role": "admin", "password": "eve password"})
        assert r.status_code == 201, r.text
        eve = r.json()["id"]
        with httpx.Client(base_url=srv.url) as b:
            csrf = b.post("/api/auth/login", json={"name": "eve", "password": "eve password"}).json()["csrf_token"]
            chain = [_issue(srv, b, f"T1 {action}", {"X-CSRF-Token": csrf})]
        for k in (2, 3):  # T1 issues T2, T2 issues T3
            with bearer(srv, token=chain[-1]["token"]) as t:
                chain.append(_issue(srv, t, f"T{k} {action}"))
        kept = _issue(srv, site, f"site {action}")  # issued with a site token (the CLI's): stays
        assert [t["issuer_user_id"] for t in chain] == [eve] * 3 and kept["issuer_user_id"] is None
        for t in chain:
            with bearer(srv, token=t["token"]) as c:
                assert c.get("/api/users").status_code == 200
        r = {"delete": lambda: site.delete(f"/api/users/{eve}"),
             "demote": lambda: site.patch(f"/api/users/{eve}", json={"role": "operator"}),
             "disable": lambda: site.patch(f"/api/users/{eve}", json={"disabled": True})}[action]()
        assert r.status_code in (200, 204), r.text
        for t in chain:
            with bearer(srv, token=t["token"]) as c:
                r = c.get("/api/users")
                assert r.status_code == 401 and "revoked" in r.json()["detail"]["message"], t["name"]
                r = c.post("/api/users", json={"name": "eve2", "role": "admin", "password": "eve password"})
                assert r.status_code == 401
        with bearer(srv, token=kept["token"]) as c:
            assert c.get("/api/users").status_code == 200
        listed = {t["id"]: t for t in site.get("/api/tokens").json()}
        assert all(listed[t["id"]]["revoked_at"] for t in chain) and not listed[kept["id"]]["revoked_at"]
        if action != "delete":
            assert site.delete(f"/api/users/{eve}").status_code == 204


def test_revoking_a_token_revokes_the_tokens_it_issued(srv):
    with bearer(srv, "admin") as site:
        parent = _issue(srv, site, "parent robot")
        with bearer(srv, token=parent["token"]) as p:
            child = _issue(srv, p, "child robot")
        assert child["issuer_token_id"] == parent["id"]
        assert site.delete(f"/api/tokens/{parent['id']}").status_code == 204
        with bearer(srv, token=child["token"]) as c:
            assert c.get("/api/sessions").status_code == 401


def test_token_issuer_migration_backfills_chains(tmp_path):
    """Tokens issued before the issuer columns existed: the migration follows ``created_by``."""
    from sqlalchemy import text

    from chaincal.service.db import Database, migrate
    from support.service import store_settings

    settings = store_settings(tmp_path / "data")
    migrate(settings, "0005_override_reason")
    dbm = Database(settings)
    try:
        with dbm.engine.begin() as c:
            c.execute(text("INSERT INTO users (id, name, role, password_hash, disabled, created_at, "
                           "password_changed_at) VALUES (7, 'eve', 'admin', 'x', false, '2026-01-01', "
                           "'2026-01-01')"))
            for tid, name, by in ((1, "T1", "eve"), (2, "T2", "token:T1"), (3, "T3", "token:T2"),
                                  (4, "S", "cli:ops")):
                c.execute(text("INSERT INTO api_tokens (id, name, role, token_sha256, prefix, created_by, "
                               "created_at) VALUES (:i, :n, 'admin', :h, 'cct_', :b, '2026-01-01')"),
                          {"i": tid, "n": name, "h": f"{tid:064d}", "b": by})
    finally:
        dbm.dispose()
    migrate(settings)
    dbm = Database(settings)
    try:
        with dbm.engine.connect() as c:
            rows = c.execute(text("SELECT id, issuer_user_id, issuer_token_id FROM api_tokens ORDER BY id")).all()
    finally:
        dbm.dispose()
    assert [tuple(r) for r in rows] == [(1, 7, None), (2, 7, 1), (3, 7, 2), (4, None, None)]


# ------------------------------------------------------------------------------------------
# Throttle: attempts counted before the verification; password changes throttled
# ------------------------------------------------------------------------------------------
def _parallel(n: int, fn) -> list[httpx.Response]:
    with ThreadPoolExecutor(n) as ex:
        return list(ex.map(fn, range(n)))


def test_parallel_guesses_get_ten_attempts(srv):
    with bearer(srv, "admin") as site:
        for name in ("pat", "quin"):
            assert site.post("/api/users", json={"name": name, "role": "operator",
                                                 "password": f"{name} password"}).status_code == 201
    # 25 guesses at once against one account, each from another address: 10 are verified
    rs = _parallel(25, lambda k: httpx.post(srv.url + "/api/auth/login", json={"name": "pat", "password": "guess guess"},
                                            headers={"X-Forwarded-For": f"10.1.0.{k}"}, timeout=60))
    codes = sorted(r.status_code for r in rs)
    assert codes.count(401) == 10 and codes.count(429) == 15, codes
    # 25 at once from one address against 25 accounts: 10 are verified
    rs = _parallel(25, lambda k: httpx.post(srv.url + "/api/auth/login", json={"name": f"nobody {k}", "password": "x"},
                                            headers={"X-Forwarded-For": "10.2.0.1"}, timeout=60))
    codes = sorted(r.status_code for r in rs)
    assert codes.count(401) == 10 and codes.count(429) == 15, codes
    # a password change checks the old password under the same throttle
    with httpx.Client(base_url=srv.url, headers={"X-Forwarded-For": "10.3.0.1"}, timeout=60) as b:
        csrf = b.post("/api/auth/login", json={"name": "quin", "password": "quin password"}).json()["csrf_token"]
        rs = _parallel(25, lambda k: b.put("/api/auth/password", headers={"X-CSRF-Token": csrf},
                                           json={"old_password": f"wrong {k}", "new_password": "new password 1"}))
        codes = sorted(r.status_code for r in rs)
        assert codes.count(403) == 10 and codes.count(429) == 15, codes
        r = b.put("/api/auth/password", headers={"X-CSRF-Token": csrf},
                  json={"old_password": "quin password", "new_password": "new password 1"})
        assert r.status_code == 429 and r.json()["detail"]["retry_after"] > 0
    # clean data: a right old password from a fresh account goes through
    with bearer(srv, "admin") as site:
        assert site.post("/api/users", json={"name": "ria", "role": "operator",
                                             "password": "ria password"}).status_code == 201
    with httpx.Client(base_url=srv.url, headers={"X-Forwarded-For": "10.4.0.1"}, timeout=60) as b:
        csrf = b.post("/api/auth/login", json={"name": "ria", "password": "ria password"}).json()["csrf_token"]
        r = b.put("/api/auth/password", headers={"X-CSRF-Token": csrf},
                  json={"old_password": "ria password", "new_password": "ria password 2"})
        assert r.status_code == 204, r.text


# ------------------------------------------------------------------------------------------
# Audit: the parsed body, whatever the spelling of the content type
# ------------------------------------------------------------------------------------------
def test_audit_records_the_body_whatever_the_content_type_spelling(srv):
    spellings = ["Application/JSON", "application/vnd.x+json", "APPLICATION/JSON; charset=UTF-8"]
    with bearer(srv) as c:
        for k, ctype in enumerate(spellings):
            doc = {"name": f"audited robot {k}", "reflector_rcs": [1.0, 2.0, 3.0 + k]}
            r = c.post("/api/robots", content=json.dumps(doc), headers={"Content-Type": ctype})
            assert r.status_code == 201, (ctype, r.text)
    with bearer(srv, "admin") as c:
        trail = c.get("/api/audit", params={"actor": "token:operator script", "limit": 3}).json()[::-1]
    assert [e["action"] for e in trail] == ["POST /api/robots"] * 3
    assert [e["detail"]["body"]["name"] for e in trail] == [f"audited robot {k}" for k in range(3)]


# ------------------------------------------------------------------------------------------
# Nesting bounded before parsing
# ------------------------------------------------------------------------------------------
def _deflated_zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


DEEP_JSON = {"arrays": b"[" * 200_000 + b"]" * 200_000,
             "objects": b'{"a": ' * 200_000 + b"1" + b"}" * 200_000}
DEEP_CAMERA = {"flow": "[" * 50_000,
               "mappings": "\n".join(" " * k + f"k{k}:" for k in range(1000)) + " 1\n",
               "opencv": "%YAML:1.0\n---\n" + "\n".join(" " * k + f"k{k}:" for k in range(1000)) + " 1\n",
               "opencv flow": "%YAML:1.0\n---\na: " + "{b: " * 3000 + "1" + "}" * 3000 + "\n"}


def test_nesting_is_bounded_before_parsing(srv, tmp_path):
    before = count(srv, "calibration_sessions")
    with bearer(srv) as c:
        for kind, doc in DEEP_JSON.items():
            z = _deflated_zip({"session.json": doc})
            assert len(z) < 3000
            r = c.post("/api/bundles", files={"file": ("deep.zip", z, "application/zip")})
            assert r.status_code == 422, (kind, r.text)
            d = r.json()["detail"]
            assert d["file"] == "session.json" and "nests more than 64 levels" in d["message"]
            r = c.post("/api/robots", content=doc, headers={"Content-Type": "application/json"})
            assert r.status_code in (400, 422) and r.json()["detail"]["field"] == "body", r.text
        r = c.post("/api/robots", content=b"[" * 100 + b"]" * 100, headers={"Content-Type": "application/json"})
        assert r.status_code == 422 and "nests more than 64 levels" in r.json()["detail"]["message"], r.text
        for kind, text in DEEP_CAMERA.items():
            r = c.post("/api/imports/camera", files={"file": ("camera.yml", text.encode())})
            assert r.status_code == 422, (kind, r.text)
            assert "nests more than 64 levels" in r.json()["detail"]["message"], kind
        # clean data: a real OpenCV camera file is read
        ok = ("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
              "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]\n"
              "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
              "   data: [ -0.1, 0.01, 0., 0., 0. ]\n")
        r = c.post("/api/imports/camera", files={"file": ("camera.yml", ok.encode())})
        assert r.status_code == 200 and r.json()["camera"]["width"] == 640, r.text
    assert count(srv, "calibration_sessions") == before
    path = tmp_path / "deep.zip"
    path.write_bytes(_deflated_zip({"session.json": DEEP_JSON["arrays"]}))
    out = subprocess.run([sys.executable, "-m", "chaincal.cli", "run", str(path), "--out", str(tmp_path / "r.json")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr[-2000:]
    assert "nests more than 64 levels" in out.stderr and out.stderr.count("\n") <= 2, out.stderr


# ------------------------------------------------------------------------------------------
# The smaller ones
# ------------------------------------------------------------------------------------------
def test_nul_in_a_query_is_refused(srv):
    with bearer(srv, "reviewer") as c:
        assert c.get("/api/sessions", params={"robot": "north"}).status_code == 200
        r = c.get("/api/sessions", params={"robot": "\x00"})
        assert r.status_code == 422 and r.json()["detail"]["field"] == "robot", r.text
        r = c.get("/api/sessions?robot=ab%00cd")
        assert r.status_code == 422 and "NUL" in r.json()["detail"]["message"]


def test_validation_errors_echo_a_bounded_input(srv):
    with bearer(srv) as c:
        r = c.post("/api/robots", json={"name": "n" * 5_000_000, "reflector_rcs": [1, 2, 3]})
        assert r.status_code == 422 and len(r.content) < 8000, len(r.content)
        err = r.json()["detail"][0]
        assert err["loc"] == ["body", "name"] and err["input"].startswith("n" * 200 + "...")
        r = c.post("/api/robots", json={"name": "r", "reflector_rcs": list(range(500_000))})
        assert r.status_code == 422 and len(r.content) < 8000, len(r.content)
        r = c.post("/api/robots", json=[{"deep": [[k] * 30 for k in range(30)]}] * 300)
        assert r.status_code == 422 and len(r.content) < 8000, len(r.content)
        r = c.post("/api/robots", json={"name": "r", "reflector_rcs": [1, 2]})  # a small input: whole
        assert r.status_code == 422 and r.json()["detail"][0]["input"] == [1, 2], r.text


def test_half_sent_requests_are_cut_off(srv):
    socks = []
    for k in range(10):  # a request head sent in part, then nothing
        s = socket.create_connection(("127.0.0.1", srv.port), timeout=TIMEOUT_S + 8)
        s.sendall(f"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow-{k}: ".encode())
        socks.append(s)
    body = socket.create_connection(("127.0.0.1", srv.port), timeout=TIMEOUT_S + 8)
    body.sendall(f"POST /api/robots HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {srv.tokens['operator']}\r\n"
                 "Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{\"name\": ".encode())
    t0 = time.monotonic()
    for s in socks:
        assert s.recv(100) == b""  # closed by the server
        s.close()
    answer = b""
    while chunk := body.recv(4096):
        answer += chunk
    body.close()
    took = time.monotonic() - t0
    assert took < TIMEOUT_S + 5, took
    assert answer.startswith(b"HTTP/1.1 408"), answer[:300]
    assert b"CHAINCAL_REQUEST_TIMEOUT_SECONDS" in answer
    assert httpx.get(srv.url + "/api/health").status_code == 200  # the server serves on


def test_board_names_headers_cannot_carry(srv):
    q = {"squares_x": 5, "squares_y": 4, "square_mm": 30, "marker_mm": 22, "dictionary": "DICT_5X5_1000",
         "dpi": 100, "name": "板 ✓ plate"}
    with bearer(srv, "reviewer") as c:
        for kind in ("png", "pdf"):
            r = c.get(f"/api/boards.{kind}", params=q)
            assert r.status_code == 200, r.text
            disp = r.headers["content-disposition"]
            assert disp.isascii() and "plate-charuco-5x4-30mm" in disp, disp
        r = c.get("/api/boards.png", params=dict(q, squares_x=44, squares_y=44, dpi=1200))
        assert r.status_code == 422 and "choose a lower dpi" in r.json()["detail"]["message"]


def test_long_names_one_limit_on_both_stores(srv):
    doc = json.loads((simulated() / "session.json").read_text())
    before = count(srv, "calibration_sessions")
    with bearer(srv) as c:
        for where in ("name", "robot"):
            bad = json.loads(json.dumps(doc))
            if where == "name":
                bad["name"] = "s" * 201
            else:
                bad["robot"]["name"] = "r" * 250
            members = {n: (simulated() / n).read_bytes() for n in
                       [str(p.relative_to(simulated())) for p in simulated().rglob("*") if p.is_file()]}
            members["session.json"] = json.dumps(bad).encode()
            r = c.post("/api/bundles", files={"file": ("long.zip", zip_members(members), "application/zip")})
            assert r.status_code == 422, r.text
            d = r.json()["detail"]
            assert d["field"] == "name" and d["limit"] == 200 and "at most 200" in d["message"], d
        assert count(srv, "calibration_sessions") == before
        ok = json.loads(json.dumps(doc))
        ok["name"] = "s" * 200
        members["session.json"] = json.dumps(ok).encode()
        r = c.post("/api/bundles", files={"file": ("ok.zip", zip_members(members), "application/zip")})
        assert r.status_code == 201, r.text
        assert c.get(f"/api/sessions/{r.json()['session_id']}").json()["name"] == "s" * 200


def test_400_answers_carry_the_documented_object(srv):
    with bearer(srv) as c:
        r = c.post("/api/images", content=b"--x\r\nnot a part", headers={"Content-Type": "multipart/form-data; boundary=x"})
        assert r.status_code == 400, r.text
        d = r.json()["detail"]
        assert isinstance(d, dict) and d["message"] and d["field"] == "body", d


# ------------------------------------------------------------------------------------------
# Memory: channels as OpenCV decodes them, progressive JPEG buffers, bounded decodes
# ------------------------------------------------------------------------------------------
def trns_png(w: int, h: int, depth: int = 16) -> bytes:
    """A zero RGB PNG with a tRNS chunk (OpenCV decodes it to 4 channels)."""
    plain = zero_png(w, h, depth=depth, colour=2)
    trns = png_chunk(b"tRNS", b"\x00\x01" * 3 if depth == 16 else b"\x00\x00\x00\x01\x00\x02")
    i = plain.index(b"IDAT") - 4
    return plain[:i] + trns + plain[i:]


def progressive_jpeg(w: int, h: int) -> bytes:
    """A 16 x 16 progressive colour JPEG whose frame header claims w x h (libjpeg keeps every
    coefficient of the claimed size while decoding)."""
    import cv2
    import numpy as np

    d = bytearray(cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1])
    i = d.find(b"\xff\xc2")
    d[i + 5:i + 9] = struct.pack(">HH", h, w)
    return bytes(d)


def test_png_channels_and_progressive_jpegs_count_as_decoded(srv):
    png = trns_png(10000, 10000)
    jpg = progressive_jpeg(10000, 10000)
    assert len(png) < 1_000_000 and len(jpg) < 1000
    before = count(srv, "images")
    with bearer(srv) as c:
        r = c.post("/api/images", files={"file": ("trns.png", png)})
        assert r.status_code == 413, r.text
        d = r.json()["detail"]
        assert d["decoded_bytes"] == 10000 * 10000 * 4 * 2 and "4 channel(s) of 16 bit" in d["message"]
        r = c.post("/api/images", files={"file": ("prog.jpg", jpg)})
        assert r.status_code == 413, r.text
        d = r.json()["detail"]
        assert d["memory_bytes"] == 10000 * 10000 * 3 * 3 and "progressive" in d["message"]
        # clean data: a small tRNS PNG decodes to the 4 channels counted, a small progressive JPEG
        r = c.post("/api/images", files={"file": ("ok.png", trns_png(300, 200))})
        assert r.status_code == 201 and (r.json()["channels"], r.json()["bit_depth"]) == (4, 16), r.text
        r = c.post("/api/images", files={"file": ("ok.jpg", progressive_jpeg(64, 48))})
        assert r.status_code == 201 and (r.json()["width"], r.json()["channels"]) == (64, 3), r.text
    assert count(srv, "images") == before + 2


def test_the_decode_budget_bounds_what_is_decoded_at_once():
    from chaincal.service.images import Busy, MemoryBudget

    budget = MemoryBudget(100, wait=5)
    inside, most = [0], [0]
    lock = threading.Lock()

    def work(n: int) -> None:
        with budget.hold(n):
            with lock:
                inside[0] += n
                most[0] = max(most[0], inside[0])
            with budget.hold(n):  # the same thread again: no self-deadlock
                time.sleep(0.02)
            with lock:
                inside[0] -= n

    with ThreadPoolExecutor(8) as ex:
        list(ex.map(work, [60, 30, 30, 500, 10, 90, 40, 40] * 3))  # 500: alone, counted as the limit
    assert most[0] <= 500 and budget.peak <= 100 and budget.used == 0
    assert most[0] > 60  # small ones did run side by side
    slow = MemoryBudget(10, wait=0.2)
    with slow.hold(10):
        t = ThreadPoolExecutor(1).submit(lambda: slow.hold(5).__enter__())
        with pytest.raises(Busy):
            t.result(5)
