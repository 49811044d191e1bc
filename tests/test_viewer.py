"""The 3D view through the service: the session's viser page and websocket, proxied
on the service's own origin. A real server process; clients connect as a browser would."""

from __future__ import annotations

import asyncio
import time

import httpx
import numpy as np
import pytest

viser = pytest.importorskip("viser")
websockets = pytest.importorskip("websockets")

from chaincal.scene3d import MM  # noqa: E402

import msgspec  # noqa: E402
import zstandard  # noqa: E402
from support.service import Server, import_and_run, server_fixture, simulated, wait_job, zip_folder  # noqa: E402

pytestmark = pytest.mark.timeout(180)
PROTOCOL = f"viser-v{viser.__version__}"


def _decode(frame: bytes) -> list[dict]:
    """viser's wire format (as in test_scene3d), binary placeholders resolved to numpy arrays:
    [u64 msgpack size][u64 compressed size][zstd msgpack][8-byte aligned binary buffers]."""
    n_inner = int.from_bytes(frame[:8], "little")
    n_comp = int.from_bytes(frame[8:16], "little")
    inner = msgspec.msgpack.decode(zstandard.ZstdDecompressor().decompress(
        frame[16:16 + n_comp], max_output_size=n_inner))
    bufs, off = [], 16 + n_comp
    for n in inner.get("binaryBufferLengths", ()):
        off += (8 - off % 8) % 8
        bufs.append(frame[off:off + n])
        off += n

    def resolve(v):
        if isinstance(v, dict):
            if "__binary_index" in v and "dtype" in v:
                return np.frombuffer(bufs[v["__binary_index"]], dtype=np.dtype(v["dtype"]))
            return {k: resolve(x) for k, x in v.items()}
        if isinstance(v, list):
            return [resolve(x) for x in v]
        return v

    return [resolve(m) for m in inner["messages"]]


server = server_fixture("viewer", env={"CHAINCAL_VIEWER_POLL_SECONDS": "0.3", "CHAINCAL_VIEWER_IDLE_SECONDS": "2"})


@pytest.fixture(scope="module")
def computed(server):
    with server.client() as c:
        sid_a, res_a = import_and_run(c, zip_folder(simulated("A", 1)))
        sid_b, res_b = import_and_run(c, zip_folder(simulated("B", 2)))
    return {"A": (sid_a, res_a), "B": (sid_b, res_b)}


def ws_url(server: Server, sid: int, suffix: str = "") -> str:
    return server.url.replace("http://", "ws://") + f"/api/sessions/{sid}/viewer{suffix}"


class SceneClient:
    """A websocket client of the proxied viewer that collects decoded viser messages."""

    def __init__(self, url: str):
        self.url = url
        self.msgs: list[dict] = []
        self.ws = None

    async def __aenter__(self):
        self.ws = await websockets.connect(self.url, subprotocols=[PROTOCOL], max_size=None)
        return self

    async def __aexit__(self, *exc):
        await self.ws.close()

    def names(self, since: int = 0) -> set[str]:
        return {m.get("name") for m in self.msgs[since:] if m.get("name")}

    async def until(self, cond, timeout: float = 30.0) -> None:
        t0 = time.monotonic()
        while not cond():
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"timed out; received {sorted(self.names())[:40]}")
            try:
                frame = await asyncio.wait_for(self.ws.recv(), timeout=1.0)
            except asyncio.TimeoutError:
                continue
            self.msgs += _decode(frame)


WANT = {"/tcs", "/captures/0/rcs", "/captures/0/ccs", "/captures/0/frustum", "/captures/0/reflector",
        "/plates/P0/frame", "/plates/P1/frame", "/plates/P2/frame", "/chain/0/acs", "/chain/1/acs",
        "/chain/0/frustum", "/chain/1/frustum", "/nests/residuals", "/evaluation/reference",
        "/evaluation/rays"}


def test_proxied_websocket_receives_the_computed_session(server, computed):
    sid, result = computed["A"]

    async def go():
        async with SceneClient(ws_url(server, sid)) as sc:
            assert sc.ws.subprotocol == PROTOCOL
            await sc.until(lambda: WANT <= sc.names())
            await sc.until(lambda: any(m.get("name") == "/captures/2/ccs" and m.get("type") == "SetPositionMessage"
                                       for m in sc.msgs))
            return sc.msgs

    msgs = asyncio.run(go())
    # viser's control panel starts minimised (it would cover a third of the embedded view).
    collapsed = [m["collapsed"] for m in msgs if m.get("type") == "GuiSetPanelCollapsedMessage"]
    assert collapsed and collapsed[-1] is True, collapsed
    labels = {m["props"]["text"] for m in msgs if m.get("type") == "LabelMessage"}
    assert {"TCS", "RCS", "CCS", "PCS P0", "PCS P1", "PCS P2", "ACS_1", "ACS_2", "reference point"} <= labels
    frustums = [m for m in msgs if m.get("type") == "CameraFrustumMessage"]
    assert {m["name"] for m in frustums} >= {"/chain/0/frustum", "/chain/1/frustum", "/captures/0/frustum",
                                             "/captures/1/frustum", "/captures/2/frustum"}
    assert all(m["props"].get("_image_data") is not None for m in frustums)  # thumbnails travel along
    rays = next(m for m in msgs if m.get("name") == "/evaluation/rays" and m.get("type") == "LineSegmentsMessage")
    pts = np.asarray(rays["props"]["points"], float).reshape(-1, 2, 3)
    assert len(pts) == len(result["evaluation"]["shots"]) == 10
    # every line of sight passes the reference point within a few cm (its e_perp)
    p_ref = np.asarray(result["evaluation"]["reference_point_tcs"], float) * MM
    d = pts[:, 1] - pts[:, 0]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    v = p_ref - pts[:, 0]
    dist = np.linalg.norm(v - (v * d).sum(1, keepdims=True) * d, axis=1)
    assert dist.max() < 0.05, dist
    for k, cap in enumerate(result["captures"]):  # each CCS where the result puts it (metres)
        H = np.asarray(cap["H_tcs_rcs"]) @ np.asarray(result["H_rcs_ccs"])
        pos = [m for m in msgs if m.get("name") == f"/captures/{k}/ccs" and m.get("type") == "SetPositionMessage"]
        np.testing.assert_allclose(pos[-1]["position"], H[:3, 3] * MM, atol=1e-6)


def test_proxied_page_loads(server, computed):
    sid, _ = computed["A"]
    with server.client() as c:
        r = c.get(f"/api/sessions/{sid}/viewer/")
        assert r.status_code == 200, r.text[:300]
        assert r.headers["content-type"].startswith("text/html")
        assert "<title>Viser</title>" in r.text and '<div id="root">' in r.text
        r = c.get(f"/api/sessions/{sid}/viewer", follow_redirects=False)
        assert r.status_code == 307 and r.headers["location"] == "viewer/"
        r = c.get(f"/api/sessions/{sid}/viewer/no-such-file.js")
        assert r.status_code == 404 and r.json()["detail"]["field"] == "path"
        r = c.get("/api/sessions/9999/viewer/")
        assert r.status_code == 404 and r.json()["detail"]["field"] == "session_id"
    with pytest.raises(websockets.exceptions.InvalidStatus):
        asyncio.run(SceneClient(ws_url(server, 9999)).__aenter__())


def test_two_sessions_at_once_and_update_after_a_job(server, computed):
    """Two tablets on two sessions; a new run of one session redraws its view for the connected client."""
    (sid_a, _), (sid_b, _) = computed["A"], computed["B"]

    async def go():
        async with SceneClient(ws_url(server, sid_a)) as a, SceneClient(ws_url(server, sid_b, "/")) as b:
            await asyncio.gather(a.until(lambda: WANT <= a.names()),
                                 b.until(lambda: (WANT | {"/plates/P3/frame", "/chain/2/acs"}) <= b.names()))
            assert "/plates/P3/frame" not in a.names()  # Scene A has three plates, B four
            async with httpx.AsyncClient(base_url=server.url, timeout=60) as c:
                st = {v["session_id"]: v for v in (await c.get("/api/viewers")).json()}
                assert st[sid_a]["connections"] >= 1 and st[sid_b]["connections"] >= 1
                assert st[sid_a]["port"] != st[sid_b]["port"]
                old = st[sid_a]["result_id"]
                n = len(a.msgs)
                r = await c.post(f"/api/sessions/{sid_a}/run")
                assert r.status_code == 202, r.text
                job = await asyncio.to_thread(wait_job, httpx.Client(base_url=server.url), r.json()["job_id"])
                assert job["state"] == "succeeded"
                await a.until(lambda: WANT <= a.names(since=n), timeout=30)
                assert any(m.get("type") == "RemoveSceneNodeMessage" for m in a.msgs[n:]), \
                    sorted({m.get("type") for m in a.msgs[n:]})
                for _ in range(50):  # the entry records the result once the scene is complete
                    st = {v["session_id"]: v for v in (await c.get("/api/viewers")).json()}
                    if st[sid_a]["result_id"] == job["result_id"]:
                        break
                    await asyncio.sleep(0.1)
                assert st[sid_a]["result_id"] == job["result_id"] != old

    asyncio.run(go())
    # nobody looks any more: both servers close after the idle timeout (2 s here)
    with server.client() as c:
        t0 = time.monotonic()
        while c.get("/api/viewers").json() and time.monotonic() - t0 < 15:
            time.sleep(0.3)
        assert c.get("/api/viewers").json() == []
