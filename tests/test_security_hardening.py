"""Hardening (second pass, docs/security.md): each attack of the adversarial probe replayed against a real
``chaincal serve`` (accounts on, loopback), and the refusal asserted; for the decompression and
zip bombs also the server's peak memory (VmHWM from /proc) — under 1 GB. Forwarded
headers believed only from ``CHAINCAL_TRUSTED_PROXIES``.

Item 1 (injection into exports) is tested in tests/test_exports.py; item 5 and the read-only
data directory of item 8 in tests/test_durability.py.
"""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import time

import httpx
import pytest

from support.bombs import big_jpeg, repeated_member_zip, zero_png
from support.accounts import PASSWORDS, make_accounts
from support.service import PY, ROOT, Server, simulated, sqlite_count, zip_folder, zip_members

pytestmark = pytest.mark.timeout(180)
GB = 1024**3


def peak_rss(srv) -> int:
    """The server process's peak resident memory so far (VmHWM) [bytes]."""
    for line in open(f"/proc/{srv.proc.pid}/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmHWM in /proc")


def start(tmp_path_factory, name: str, env: dict | None = None) -> Server:
    data = tmp_path_factory.mktemp(name) / "data"
    tokens = make_accounts(data)
    srv = Server(data, env=env).start()
    srv.tokens = tokens
    return srv


def bearer(srv, role: str = "operator") -> httpx.Client:
    return httpx.Client(base_url=srv.url, timeout=120, headers={"Authorization": f"Bearer {srv.tokens[role]}"})


def login(srv, name: str, headers: dict | None = None) -> httpx.Response:
    return httpx.post(srv.url + "/api/auth/login", json={"name": name, "password": PASSWORDS[name]},
                      headers=headers or {})


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    srv = start(tmp_path_factory, "svc-harden")
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def imported(secured):
    """A session imported from a simulated bundle (not run), its robot named ``AMR-7 north``."""
    import io
    import zipfile

    src = zipfile.ZipFile(io.BytesIO(zip_folder(simulated())))
    members = {n: src.read(n) for n in src.namelist()}
    doc = json.loads(members["session.json"])
    doc["robot"]["name"] = "AMR-7 north"
    members["session.json"] = json.dumps(doc).encode()
    with bearer(secured) as c:
        r = c.post("/api/bundles", files={"file": ("b.zip", zip_members(members), "application/zip")})
        assert r.status_code == 201, r.text
        return r.json()


# ------------------------------------------------------------------------------------------
# 13.2 pixel limit bypassed by a broken header; decoded bytes
# ------------------------------------------------------------------------------------------
def test_image_bombs_with_a_broken_or_deep_header_are_refused(tmp_path_factory):
    srv = start(tmp_path_factory, "svc-image-bombs")
    try:
        jpeg = big_jpeg(20000, 20000)  # one junk byte after APP0: libjpeg decodes 400 MP anyway
        rgba16 = zero_png(10000, 10000, depth=16, colour=6)  # 100 MP: within the pixel limit
        assert len(jpeg) < 2000 and len(rgba16) < 2_000_000
        with bearer(srv) as c:
            r = c.post("/api/images", files={"file": ("bomb.jpg", jpeg, "image/jpeg")})
            assert r.status_code == 413, r.text
            d = r.json()["detail"]
            assert "20000x20000" in d["message"] and "CHAINCAL_MAX_IMAGE_PIXELS" in d["message"]
            r = c.post("/api/images", files={"file": ("deep.png", rgba16, "image/png")})
            assert r.status_code == 413, r.text
            d = r.json()["detail"]
            assert d["decoded_bytes"] == 10000 * 10000 * 4 * 2 and "CHAINCAL_MAX_IMAGE_BYTES" in d["message"]
            # a header the parser cannot read is refused, not handed to the decoder
            no_frame = jpeg.replace(b"\xff\xc0", b"\xff\xe5", 1)
            r = c.post("/api/images", files={"file": ("odd.jpg", no_frame, "image/jpeg")})
            assert r.status_code == 422 and "header cannot be read" in r.json()["detail"]["message"]
            # the same files inside a bundle
            for name, data in (("chain/01.jpg", jpeg), ("chain/01.png", rgba16)):
                doc = json.loads((simulated() / "session.json").read_text())
                doc["chain"][0]["image"] = name
                r = c.post("/api/bundles", files={"file": ("b.zip", zip_members(
                    {"session.json": json.dumps(doc).encode(), name: data}))})
                assert r.status_code == 413, r.text
            # clean data: a small 16-bit RGBA PNG and a JPEG with the same stray byte are accepted
            r = c.post("/api/images", files={"file": ("ok.png", zero_png(300, 200, depth=16, colour=6))})
            assert r.status_code == 201, r.text
            assert (r.json()["width"], r.json()["height"], r.json()["bit_depth"]) == (300, 200, 16)
            r = c.post("/api/images", files={"file": ("ok.jpg", big_jpeg(64, 48))})
            assert r.status_code == 201 and (r.json()["width"], r.json()["height"]) == (64, 48), r.text
        assert peak_rss(srv) < 1 * GB
        assert sqlite_count(srv.data, "images") == 2
    finally:
        srv.stop()


def test_opencv_bound_is_set_before_any_module_imports_cv2():
    """The backstop: whichever chaincal module imports cv2 first (the planner did, under serve),
    OpenCV refuses to decode past CHAINCAL_MAX_IMAGE_PIXELS."""
    code = ("import sys; sys.path.insert(0, 'tests'); import chaincal.planner, cv2, numpy as np; "
            "from support.bombs import big_jpeg\n"
            "try:\n    cv2.imdecode(np.frombuffer(big_jpeg(20000, 20000), np.uint8), cv2.IMREAD_UNCHANGED)\n"
            "except cv2.error as e:\n    print('refused', 'CV_IO_MAX_IMAGE_PIXELS' in str(e))\n")
    out = subprocess.run([PY, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60,
                         env={"PATH": "/usr/bin:/bin", "CHAINCAL_MAX_IMAGE_PIXELS": "1000000"})
    assert out.stdout.strip() == "refused True", out.stdout + out.stderr


# ------------------------------------------------------------------------------------------
# 13.3 zip amplification, lying member sizes
# ------------------------------------------------------------------------------------------
def test_zip_amplification_and_lying_sizes_are_refused(secured):
    before = sqlite_count(secured.data, "calibration_sessions")
    spaces = repeated_member_zip({"session.json": (b" " * (8 << 20), 113)})  # 948 MB of spaces
    assert len(spaces) < 2_000_000
    doc = (simulated() / "session.json").read_bytes()
    lying = repeated_member_zip({"session.json": (doc, 1, 100)})  # declares 100 bytes
    with bearer(secured) as c:
        t0 = time.monotonic()
        r = c.post("/api/bundles", files={"file": ("amp.zip", spaces)})
        assert r.status_code == 413, r.text
        d = r.json()["detail"]
        assert "CHAINCAL_MAX_SESSION_JSON_BYTES" in d["message"] and d["limit"] == 20 * 1000**2
        assert time.monotonic() - t0 < 10
        r = c.post("/api/bundles", files={"file": ("lie.zip", lying)})
        assert r.status_code == 422, r.text
        assert "corrupt" in r.json()["detail"]["message"] and r.json()["detail"]["file"] == "session.json"
        # an image member over the one-file upload limit
        big = repeated_member_zip({"session.json": doc, "chain/01.png": (b"\x00" * (8 << 20), 30)})
        r = c.post("/api/bundles", files={"file": ("big.zip", big)})
        assert r.status_code == 413 and "CHAINCAL_MAX_UPLOAD_BYTES" in r.json()["detail"]["message"]
    assert peak_rss(secured) < 1 * GB
    assert sqlite_count(secured.data, "calibration_sessions") == before


# ------------------------------------------------------------------------------------------
# 13.4 login throttle; spoofed X-Forwarded-For (and 16.5: forwarded headers from proxies only)
# ------------------------------------------------------------------------------------------
def test_login_throttle_per_account_and_client_not_reset_or_spoofed(tmp_path_factory):
    srv = start(tmp_path_factory, "svc-throttle")
    try:
        codes = []
        for _round in range(8):  # the probe: 9 wrong guesses for ada, 1 good login of olga, again
            for _ in range(9):
                codes.append(httpx.post(srv.url + "/api/auth/login",
                                        json={"name": "ada", "password": "guess guess"}).status_code)
            codes.append(login(srv, "olga").status_code)
        first = codes.index(429)  # 10 wrong guesses, then locked out and never guessing again
        assert codes[:first].count(401) == 10 and 401 not in codes[first:], codes
        for k in range(5):  # rotating X-Forwarded-For does not make a new client
            r = httpx.post(srv.url + "/api/auth/login", json={"name": "ada", "password": "guess guess"},
                           headers={"X-Forwarded-For": f"10.9.{k}.1"})
            assert r.status_code == 429 and r.json()["detail"]["retry_after"] > 0
        with bearer(srv, "admin") as c:
            refused = [e for e in c.get("/api/audit", params={"limit": 500}).json()
                       if e["action"] == "login refused"]
        assert refused and {e["detail"]["client"] for e in refused} == {"127.0.0.1"}
    finally:
        srv.stop()


def test_forwarded_headers_only_from_trusted_proxies(secured, tmp_path_factory):
    https = {"X-Forwarded-Proto": "https", "X-Forwarded-For": "203.0.113.7"}
    r = login(secured, "rita", headers=https)  # default: no proxy is trusted
    assert r.status_code == 200
    assert "secure" not in r.headers["set-cookie"].lower()
    assert "strict-transport-security" not in r.headers
    srv = start(tmp_path_factory, "svc-proxy", env={"CHAINCAL_TRUSTED_PROXIES": "127.0.0.1"})
    try:
        r = login(srv, "rita", headers=https)  # as relayed by a TLS proxy on this host
        assert r.status_code == 200
        cookies = r.headers.get_list("set-cookie")
        assert len(cookies) == 2 and all("secure" in c.lower() for c in cookies), cookies
        assert r.headers["strict-transport-security"].startswith("max-age=")
        r = httpx.post(srv.url + "/api/auth/login", json={"name": "rita", "password": "wrong one"},
                       headers=https)
        assert r.status_code == 401
        with bearer(srv, "admin") as c:
            refused = [e for e in c.get("/api/audit").json() if e["action"] == "login refused"]
        assert refused[0]["detail"]["client"] == "203.0.113.7"
        r = login(srv, "rita")  # directly over http: no Secure flag
        assert all("secure" not in c.lower() for c in r.headers.get_list("set-cookie"))
    finally:
        srv.stop()
    out = subprocess.run([PY, "-m", "chaincal.service", "serve", "--data", str(srv.data)], cwd=ROOT,
                         capture_output=True, text=True, timeout=60,
                         env={"PATH": "/usr/bin:/bin", "CHAINCAL_TRUSTED_PROXIES": "proxy.local"})
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "CHAINCAL_TRUSTED_PROXIES" in out.stderr and "'proxy.local' is not an IP" in out.stderr


# ------------------------------------------------------------------------------------------
# 13.6 audit misattribution
# ------------------------------------------------------------------------------------------
def test_refused_login_with_another_users_cookie_is_the_attempts(secured):
    with httpx.Client(base_url=secured.url) as olga:
        assert olga.post("/api/auth/login", json={"name": "olga", "password": PASSWORDS["olga"]}).status_code == 200
        r = olga.post("/api/auth/login", json={"name": "ada", "password": "not adas password"})
        assert r.status_code == 401
        r = olga.post("/api/auth/login", json={"name": "rita", "password": PASSWORDS["rita"]})
        assert r.status_code == 200
    with bearer(secured, "admin") as c:
        trail = c.get("/api/audit", params={"limit": 3}).json()  # newest first
    assert [(e["actor"], e["action"], e["status"]) for e in trail] == [
        ("rita", "login", 200), ("ada", "login refused", 401), ("olga", "login", 200)]


# ------------------------------------------------------------------------------------------
# 13.7 500s that must be 4xx, as JSON with the security headers
# ------------------------------------------------------------------------------------------
def _json_refusal(r: httpx.Response, status: int, field: str | None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/json"
    assert r.headers["x-content-type-options"] == "nosniff" and "frame-ancestors" in r.headers["content-security-policy"]
    d = r.json()["detail"]
    assert d["field"] == field, d
    return d


def test_malformed_requests_get_4xx_json_with_headers(secured, imported):
    with httpx.Client(base_url=secured.url) as c:
        assert c.post("/api/auth/login", json={"name": "olga", "password": PASSWORDS["olga"]}).status_code == 200
        r = c.post("/api/robots", json={"name": "r1", "reflector_rcs": [1, 2, 3]},
                   headers={"X-CSRF-Token": "t\u00e9st\u00ff".encode("latin-1")})
        _json_refusal(r, 403, "X-CSRF-Token")
    with bearer(secured) as c:
        r = c.post("/api/robots", content=b'{"name": "\\ud800", "reflector_rcs": [1, 2, 3]}',
                   headers={"Content-Type": "application/json"})
        assert "surrogate" in _json_refusal(r, 422, "name")["message"]
        doc = json.loads((simulated() / "session.json").read_text())
        doc["robot"]["name"] = "AMR \ud800"
        raw = json.dumps(doc).encode()  # ensure_ascii: "\ud800" as an escape
        r = c.post("/api/bundles", files={"file": ("b.zip", zip_members({"session.json": raw}))})
        assert "surrogate" in _json_refusal(r, 422, "robot.name")["message"]
        r = c.post("/api/robots", json={"name": "r2", "reflector_rcs": [1e308, 0, 0], "units": "in"})
        assert "check the value and its units" in _json_refusal(r, 422, "reflector_rcs")["message"]
        r = c.get(f"/api/sessions/{imported['session_id']}/viewer/index.html%00.png")
        _json_refusal(r, 404, "path")
        assert c.post("/api/robots", json={"name": "r3", "reflector_rcs": [1e3, 0, 0], "units": "in"}).json()[
            "reflector_rcs"] == [25400.0, 0.0, 0.0]  # clean data still converts


# ------------------------------------------------------------------------------------------
# 13.8 the smaller ones
# ------------------------------------------------------------------------------------------
def _announce_upload(srv, extra_header: str = "") -> tuple[str, float]:
    """Announce a 190 MB upload, send 1 KB of it, and read the answer: (answer, seconds)."""
    head = (f"POST /api/images HTTP/1.1\r\nHost: 127.0.0.1:{srv.port}\r\n{extra_header}"
            "Content-Type: multipart/form-data; boundary=x\r\nContent-Length: 190000000\r\n\r\n").encode()
    with socket.create_connection(("127.0.0.1", srv.port), timeout=10) as s:
        s.sendall(head + b"--x\r\n" + b"\x00" * 1024)
        t0 = time.monotonic()
        answer = b""
        while b"}}" not in answer and (chunk := s.recv(4096)):  # headers, then the JSON body
            answer += chunk
        return answer.decode("latin-1"), time.monotonic() - t0


def test_unauthenticated_upload_is_refused_before_its_body_is_read(secured):
    """190 MB announced, 1 KB sent: the 401 comes at once (the server does not wait for the body);
    so does the 403 of a role that may not upload."""
    answer, took = _announce_upload(secured)
    assert answer.startswith("HTTP/1.1 401") and took < 5, answer[:200]
    assert "log in first" in answer and "x-content-type-options: nosniff" in answer.lower()
    answer, took = _announce_upload(secured, f"Authorization: Bearer {secured.tokens['reviewer']}\r\n")
    assert answer.startswith("HTTP/1.1 403") and took < 5, answer[:200]
    assert "has role reviewer" in answer


def test_an_internal_error_is_json_with_the_security_headers():
    """A bug (an exception no handler knows) still answers JSON with every security header."""
    from chaincal.service.security import SecurityMiddleware

    async def broken(scope, receive, send):
        raise RuntimeError("a bug")

    sent: list[dict] = []

    async def send(msg):
        sent.append(msg)

    async def receive():
        return {"type": "http.request", "body": b""}

    scope = {"type": "http", "method": "GET", "path": "/api/sessions", "headers": [], "scheme": "http"}
    asyncio.run(SecurityMiddleware(broken)(scope, receive, send))
    headers = dict(sent[0]["headers"])
    assert sent[0]["status"] == 500 and headers[b"content-type"] == b"application/json"
    assert headers[b"x-content-type-options"] == b"nosniff" and b"frame-ancestors" in headers[b"content-security-policy"]
    assert "internal error" in json.loads(sent[1]["body"])["detail"]["message"]


def test_viser_servers_refuse_everyone_but_the_service(secured, imported):
    import viser
    import websockets

    sid = imported["session_id"]
    with bearer(secured, "reviewer") as c:
        assert c.get(f"/api/sessions/{sid}/viewer/").status_code == 200  # through the service
        port = next(v["port"] for v in c.get("/api/viewers").json() if v["session_id"] == sid)
    r = httpx.get(f"http://127.0.0.1:{port}/")  # the viser server itself, directly
    assert r.status_code == 403 and "through the chaincal service" in r.text

    async def direct():
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"]):
            pass

    with pytest.raises(websockets.exceptions.InvalidStatus) as e:
        asyncio.run(direct())
    assert e.value.response.status_code == 403

    async def relayed():
        async with websockets.connect(secured.url.replace("http", "ws") + f"/api/sessions/{sid}/viewer",
                                      subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                                      additional_headers={"Authorization": f"Bearer {secured.tokens['reviewer']}"}) as ws:
            return await asyncio.wait_for(ws.recv(), 30)

    assert len(asyncio.run(relayed())) > 16  # the scene arrives through the service


def test_an_admins_tokens_end_with_the_admins_account(secured):
    with bearer(secured, "admin") as site:
        r = site.post("/api/users", json={"name": "temp admin", "role": "admin", "password": "temp admin pw"})
        assert r.status_code == 201, r.text
        uid = r.json()["id"]
        kept = site.post("/api/tokens", json={"name": "site robot", "role": "operator"}).json()["token"]
        with httpx.Client(base_url=secured.url) as b:
            r = b.post("/api/auth/login", json={"name": "temp admin", "password": "temp admin pw"})
            csrf = r.json()["csrf_token"]
            theirs = [b.post("/api/tokens", json={"name": f"robot {k}", "role": "admin"},
                             headers={"X-CSRF-Token": csrf}).json()["token"] for k in range(2)]
        assert httpx.get(secured.url + "/api/users", headers={"Authorization": f"Bearer {theirs[0]}"}).status_code == 200
        assert site.patch(f"/api/users/{uid}", json={"disabled": True}).status_code == 200
        for t in theirs:
            r = httpx.get(secured.url + "/api/users", headers={"Authorization": f"Bearer {t}"})
            assert r.status_code == 401 and "revoked" in r.json()["detail"]["message"]
        assert httpx.get(secured.url + "/api/sessions", headers={"Authorization": f"Bearer {kept}"}).status_code == 200
        # demoted: the same
        assert site.patch(f"/api/users/{uid}", json={"disabled": False}).status_code == 200
        with httpx.Client(base_url=secured.url) as b:
            csrf = b.post("/api/auth/login", json={"name": "temp admin", "password": "temp admin pw"}).json()["csrf_token"]
            t = b.post("/api/tokens", json={"name": "robot 3", "role": "operator"},
                       headers={"X-CSRF-Token": csrf}).json()["token"]
        assert site.patch(f"/api/users/{uid}", json={"role": "operator"}).status_code == 200
        assert httpx.get(secured.url + "/api/sessions", headers={"Authorization": f"Bearer {t}"}).status_code == 401
        assert site.delete(f"/api/users/{uid}").status_code in (200, 204)


def test_robot_filter_is_literal_and_raw_images_are_private(secured, imported):
    with bearer(secured, "reviewer") as c:
        robot = c.get(f"/api/sessions/{imported['session_id']}").json()["robot"]["name"]
        assert robot and "%" not in robot and "_" not in robot
        ids = lambda q: {x["id"] for x in c.get("/api/sessions", params={"robot": q}).json()}  # noqa: E731
        assert imported["session_id"] in ids(robot[1:-1])  # a part of the name matches
        assert ids("%") == set() and ids("_") == set()
        image_id = c.get(f"/api/sessions/{imported['session_id']}").json()["object"]["chain"][0]["image_id"]
        r = c.get(f"/api/images/{image_id}/raw")
        assert r.status_code == 200 and r.headers["cache-control"].startswith("private")
        assert "private" in c.get(f"/api/images/{image_id}/preview").headers["cache-control"]


# ------------------------------------------------------------------------------------------
# 16.5 the nginx configuration of docs/deployment.md, run by nginx itself
# ------------------------------------------------------------------------------------------
NGINX = "/usr/sbin/nginx"


def documented_nginx_conf(tmp, server_port: int, http_port: int, https_port: int) -> str:
    """The ``nginx`` block of docs/deployment.md with this test's ports and certificate, inside a
    minimal nginx.conf that keeps every file in ``tmp``."""
    import re

    doc = (ROOT / "docs" / "deployment.md").read_text()
    site = re.search(r"```nginx\n(.*?)```", doc, re.S).group(1)
    for old, new in (("listen 80;", f"listen 127.0.0.1:{http_port};"),
                     ("listen 443 ssl;", f"listen 127.0.0.1:{https_port} ssl;"),
                     ("/etc/ssl/certs/chaincal.plant.example.pem", str(tmp / "cert.pem")),
                     ("/etc/ssl/private/chaincal.plant.example.key", str(tmp / "key.pem")),
                     ("http://127.0.0.1:8000", f"http://127.0.0.1:{server_port}")):
        assert old in site, old
        site = site.replace(old, new)
    temps = "\n".join(f"{k}_temp_path {tmp / k};" for k in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi"))
    return (f"daemon off;\nmaster_process off;\npid {tmp / 'nginx.pid'};\nerror_log {tmp / 'error.log'};\n"
            f"events {{}}\nhttp {{\naccess_log {tmp / 'access.log'};\n{temps}\n{site}\n}}\n")


@pytest.mark.skipif(not __import__("os").path.exists(NGINX), reason="nginx is not installed (scripts/install.sh)")
def test_behind_nginx_with_the_documented_config(tmp_path_factory, tmp_path):
    import ssl

    import viser
    import websockets

    from support.service import free_port

    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj",
                    "/CN=chaincal.plant.example", "-keyout", str(tmp_path / "key.pem"), "-out",
                    str(tmp_path / "cert.pem")], check=True, capture_output=True, timeout=60)
    srv = start(tmp_path_factory, "svc-nginx", env={"CHAINCAL_TRUSTED_PROXIES": "127.0.0.1"})
    http_port, https_port = free_port(), free_port()
    conf = tmp_path / "nginx.conf"
    conf.write_text(documented_nginx_conf(tmp_path, srv.port, http_port, https_port))
    check = subprocess.run([NGINX, "-t", "-c", str(conf), "-p", str(tmp_path), "-e", str(tmp_path / "error.log")],
                           capture_output=True, text=True, timeout=30)
    assert check.returncode == 0, check.stderr
    proxy = subprocess.Popen([NGINX, "-c", str(conf), "-p", str(tmp_path), "-e", str(tmp_path / "error.log")])
    try:
        base = f"https://127.0.0.1:{https_port}"
        # a client on another loopback address than the proxy's, so the two can be told apart
        client = httpx.Client(base_url=base, verify=False, timeout=60,
                              transport=httpx.HTTPTransport(verify=False, local_address="127.0.0.2"))
        for _ in range(100):
            try:
                client.get("/api/health")
                break
            except httpx.HTTPError:
                time.sleep(0.1)
        r = httpx.get(f"http://127.0.0.1:{http_port}/api/health", headers={"Host": "chaincal.plant.example"})
        assert r.status_code == 301 and r.headers["location"].startswith("https://chaincal.plant.example/")
        r = client.post("/api/auth/login", json={"name": "rita", "password": PASSWORDS["rita"]})
        assert r.status_code == 200, r.text
        assert all("secure" in c.lower() for c in r.headers.get_list("set-cookie"))
        assert r.headers["strict-transport-security"].startswith("max-age=")
        r = client.post("/api/auth/login", json={"name": "rita", "password": "not ritas"},
                        headers={"X-Forwarded-For": "6.6.6.6"})  # nginx replaces what a client sends
        assert r.status_code == 401
        with bearer(srv, "admin") as c:
            refused = [e for e in c.get("/api/audit").json() if e["action"] == "login refused"]
        assert refused[0]["detail"]["client"] == "127.0.0.2"
        with bearer(srv) as c:  # the 3D view's websocket passes the proxy
            r = c.post("/api/bundles", files={"file": ("b.zip", zip_folder(simulated()), "application/zip")})
            sid = r.json()["session_id"]
        tls = ssl.create_default_context()
        tls.check_hostname, tls.verify_mode = False, ssl.CERT_NONE

        async def view():
            async with websockets.connect(f"wss://127.0.0.1:{https_port}/api/sessions/{sid}/viewer", ssl=tls,
                                          subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                                          additional_headers={"Authorization": f"Bearer {srv.tokens['reviewer']}"}) as ws:
                return await asyncio.wait_for(ws.recv(), 30)

        assert len(asyncio.run(view())) > 16
        client.close()
    finally:
        proxy.terminate()
        proxy.wait(10)
        srv.stop()
