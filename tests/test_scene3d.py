"""The viser 3D scene of a computed session: a websocket client receives frames, frustums and rays;
the HTML export contains them."""

from __future__ import annotations

import asyncio
import base64
import re
import socket
import time

import msgspec
import numpy as np
import pytest
import zstandard

viser = pytest.importorskip("viser")

from chaincal.scene3d import MM, build_scene, scene_html, session_frames  # noqa: E402

from support.studies import simulated_study_inputs  # noqa: E402


@pytest.fixture(scope="module")
def session():
    d = simulated_study_inputs()
    return d["eval_bundle"], d["results"]["Scene A"][0], d["eval_images"], d["truth"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _decode(frame: bytes) -> list[dict]:
    """viser's wire format: [u64 msgpack size][u64 compressed size][zstd msgpack][binary buffers]."""
    n_inner = int.from_bytes(frame[:8], "little")
    n_comp = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + n_comp], max_output_size=n_inner)
    return list(msgspec.msgpack.decode(inner)["messages"])


async def _receive_scene(port: int, want: set[str], timeout: float = 20.0) -> list[dict]:
    import websockets

    msgs: list[dict] = []
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                                  max_size=None) as ws:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=2.0)
            except asyncio.TimeoutError:
                if want <= {m.get("name") for m in msgs}:
                    break
                continue
            msgs += _decode(frame)
            if want <= {m.get("name") for m in msgs}:
                break
    return msgs


def test_session_frames_match_truth(session):
    bundle, result, _, truth = session
    fr = session_frames(bundle, result)
    # plate poses in TCS against the simulation's truth (chain + registration accuracy, mm)
    for p, H in fr["plates"].items():
        assert np.linalg.norm(H[:3, 3] - np.asarray(truth["H_tcs_p"][p])[:3, 3]) < 5.0
    for a, t in zip(fr["acs"], truth["chain"]):
        assert np.linalg.norm(a[:3, 3] - np.asarray(t["H_tcs_acs"])[:3, 3]) < 10.0
    assert len(fr["shots"]) == 30


def test_websocket_client_receives_scene(session):
    bundle, result, images, _ = session
    port = _free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        info = build_scene(server, bundle, result, images, magnify=100.0)
        assert info["frustums"] == 3 and info["plates"] == 3 and info["rays"] == 30 and info["nests"] == 3
        want = {"/tcs", "/captures/0/rcs", "/captures/0/ccs", "/plates/P0/frame", "/plates/P2/frame",
                "/chain/0/acs", "/chain/1/acs", "/chain/0/frustum", "/captures/0/frustum", "/evaluation/rays",
                "/nests/plate/r", "/nests/tracker/r", "/captures/0/reflector", "/evaluation/reference",
                "/labels/plates/P0/frame", "/labels/evaluation/reference"}  # labels are laid out last
        msgs = asyncio.run(_receive_scene(server.get_port(), want))
    finally:
        server.stop()
    by_name = {}
    for m in msgs:
        if m.get("name"):
            by_name.setdefault(m["name"], []).append(m)
    missing = want - set(by_name)
    assert not missing, f"not received: {sorted(missing)}"
    labels = {m["props"]["text"] for m in msgs if m.get("type") == "LabelMessage"}
    assert {"TCS", "RCS", "CCS", "PCS P0", "PCS P1", "PCS P2", "ACS_1", "ACS_2", "reference point"} <= labels
    # Labels do not print over each other in the initial view: their boxes (px) are disjoint (the
    # nodes of the skipped ones are still drawn), and only the placed ones were sent.
    boxes = list(info["label_boxes_px"].values())
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1], (a, b)
    assert labels == set(info["labels"]) and set(info["label_boxes_px"]) <= labels, (labels ^ set(info["labels"]))
    assert "/nests/plate/r" in by_name  # a nest whose label was left out is still drawn
    fr = next(m for m in by_name["/captures/0/frustum"] if m.get("type") == "CameraFrustumMessage")
    assert fr["props"].get("_image_data") is not None  # the thumbnail travels with the frustum
    rays = next(m for m in by_name["/evaluation/rays"] if m.get("type") == "LineSegmentsMessage")
    assert rays["props"]["points"] is not None
    # the CCS frame sits where the result says (metres); node poses travel as update messages
    H = np.asarray(result["captures"][0]["H_tcs_rcs"]) @ np.asarray(result["H_rcs_ccs"])
    pos = [m for m in msgs if m.get("name") == "/captures/0/ccs" and m.get("type") == "SetPositionMessage"]
    assert pos, "no position update for /captures/0/ccs"
    np.testing.assert_allclose(pos[-1]["position"], H[:3, 3] * MM, atol=1e-6)


def test_magnified_residuals(session):
    bundle, result, _, _ = session

    class Recorder:  # minimal scene API: records the positions of what is added
        def __init__(self):
            self.pos = {}

        def __getattr__(self, name):
            def add(node=None, *a, **kw):
                if node is not None:
                    self.pos[node] = kw.get("position")
            return add

    r1, r100 = Recorder(), Recorder()
    build_scene(r1, bundle, result, None, magnify=1.0)
    build_scene(r100, bundle, result, None, magnify=100.0)
    reg = result["calibration_object"]["registration"]
    for n in reg["nests"]:
        plate = np.asarray(r1.pos[f"/nests/plate/{n}"])
        d1 = np.linalg.norm(np.asarray(r1.pos[f"/nests/tracker/{n}"]) - plate) / MM
        d100 = np.linalg.norm(np.asarray(r100.pos[f"/nests/tracker/{n}"]) - plate) / MM
        assert d1 == pytest.approx(reg["residual_norms_mm"][n], rel=1e-6, abs=1e-9)
        assert d100 == pytest.approx(100 * reg["residual_norms_mm"][n], rel=1e-6, abs=1e-7)
        # magnify 1 puts the tracker nest at its reading
        np.testing.assert_allclose(np.asarray(r1.pos[f"/nests/tracker/{n}"]) / MM, bundle.tracker.nests[n], atol=1e-6)


def test_scene_html_export(session):
    bundle, result, images, _ = session
    html = scene_html(bundle, result, images)
    assert html.lstrip().lower().startswith("<!doctype html") and "</html>" in html[-200:].lower()
    m = re.search(r'window.__VISER_EMBED_DATA__="([^"]+)"', html)
    assert m, "no embedded scene"
    raw = base64.b64decode(m.group(1))
    # .viser payload: [u64 size] + zstd stream of [u64 msgpack len][msgpack][buffers]
    data = zstandard.ZstdDecompressor().decompressobj().decompress(raw[8:])
    n = int.from_bytes(data[:8], "little")
    payload = msgspec.msgpack.decode(data[8:8 + n])
    text = repr(payload)
    for name in ("/tcs", "/captures/0/ccs", "/captures/0/frustum", "/chain/0/frustum", "/evaluation/rays",
                 "/plates/P0/board", "/nests/tracker/r"):
        assert name in text, name
    from pathlib import Path

    out = Path("test-output/scene3d")
    out.mkdir(parents=True, exist_ok=True)
    (out / "scene.html").write_text(html)
    print(f"\nscene HTML: {(out / 'scene.html').resolve()} ({len(html) / 1e6:.1f} MB)")


def _embedded_messages(html: str) -> list[dict]:
    m = re.search(r'window.__VISER_EMBED_DATA__="([^"]+)"', html)
    raw = base64.b64decode(m.group(1))
    data = zstandard.ZstdDecompressor().decompressobj().decompress(raw[8:])
    n = int.from_bytes(data[:8], "little")
    return [msg for _, msg in msgspec.msgpack.decode(data[8:8 + n])["messages"]]


def test_scene_html_framed_on_the_plates_and_cameras(session):
    """The page's initial camera looks at the centre of the plates and cameras, which all project
    inside a 16:10 and a 5:4 window and span most of it; the far-away TCS origin is not
    framed: an arrow points to it."""
    bundle, result, images, _ = session
    msgs = _embedded_messages(scene_html(bundle, result, None))
    last = {}
    for m in msgs:
        last[m.get("type")] = m
    pos = np.asarray(last["SetCameraPositionMessage"]["position"], float)
    look = np.asarray(last["SetCameraLookAtMessage"]["look_at"], float)
    fov = float(last["SetCameraFovMessage"]["fov"])
    assert last["SetCameraUpDirectionMessage"]["position"] == [0.0, 0.0, 1.0]  # z up (TCS is levelled)
    assert all(last[k]["initial"] for k in ("SetCameraPositionMessage", "SetCameraLookAtMessage"))
    # plate corners, chain cameras, robot cameras, computed here (m)
    fr = session_frames(bundle, result)
    pts = []
    for p, H in fr["plates"].items():
        w, h = bundle.plates[p].size_mm
        for c in ([0, 0, 0], [w, 0, 0], [0, h, 0], [w, h, 0]):
            pts.append(H[:3, :3] @ c + H[:3, 3])
    pts += [a[:3, 3] for a in fr["acs"]] + [c["H_tcs_ccs"][:3, 3] for c in fr["captures"]]
    pts = np.array(pts) * MM
    centre = (pts.min(0) + pts.max(0)) / 2
    np.testing.assert_allclose(look, centre, atol=1e-9)
    f = (look - pos) / np.linalg.norm(look - pos)
    r = np.cross(f, [0, 0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    for W, Hh in ((1280, 800), (1000, 800)):
        fpx = Hh / 2 / np.tan(fov / 2)
        xy = []
        for p in pts:
            q = p - pos
            z = q @ f
            x, y = W / 2 + fpx * (q @ r) / z, Hh / 2 - fpx * (q @ u) / z
            assert z > 0 and 0 <= x <= W and 0 <= y <= Hh, (W, Hh, p, x, y)
            xy.append((x, y))
        xy = np.array(xy)
        # framed on them: they span most of the window's width or height
        assert max(np.ptp(xy[:, 0]) / W, np.ptp(xy[:, 1]) / Hh) > 0.6, (W, np.ptp(xy, axis=0))
    # the TCS origin is metres away: not framed, but pointed at
    assert np.linalg.norm(centre) > np.ptp(pts, axis=0).max()
    names = {m.get("name") for m in msgs}
    assert "/tcs_direction" in names
    texts = [m["props"]["text"] for m in msgs if m.get("type") == "LabelMessage"]
    assert f"TCS origin {np.linalg.norm(centre):.1f} m" in texts
