"""Camera calibration and printable boards through the service, against real ``uvicorn`` servers:
the four tutorial photographs uploaded (open mode, an operator's token, a browser login with CSRF,
a reviewer refused), the camera stored in the catalogue, board PNG (size, pHYs) and PDF (page size,
caption)."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from support.accounts import bearer, browser_login, make_accounts
from support.service import Server, server_fixture

pytestmark = pytest.mark.timeout(180)

DATA = Path(__file__).parent / "data" / "opencv-charuco-tutorial"
PLATE = {"squares": [5, 7], "square_mm": 40, "marker_mm": 20, "dictionary": "DICT_6X6_250"}
QUERY = {"squares_x": 5, "squares_y": 7, "square_mm": 40, "marker_mm": 20, "dictionary": "DICT_6X6_250"}
NAMES = [f"img_0{i}.jpg" for i in range(4)]


def _files(names=NAMES):
    return [("files", (n, (DATA / n).read_bytes(), "image/jpeg")) for n in names]


server = server_fixture("svc-calib")


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    data = tmp_path_factory.mktemp("svc-calib-secured") / "data"
    tokens = make_accounts(data)
    srv = Server(data).start()
    srv.tokens = tokens
    yield srv
    srv.stop()


# ------------------------------------------------------------------------------------------
# calibration
# ------------------------------------------------------------------------------------------
def test_calibrate_the_four_tutorial_photographs(client):
    r = client.post("/api/cameras/calibrate", files=_files(),
                    data={"plate": json.dumps(PLATE), "name": "tutorial webcam"})
    assert r.status_code == 200, r.text
    d = r.json()
    assert 0.15 <= d["rms_px"] <= 0.25
    assert d["n_images"] == d["n_used"] == 4 and d["n_corners"] == 96
    assert [im["image"] for im in d["images"]] == NAMES
    assert all(im["n_corners"] == 24 and 0.05 < im["rms_px"] < 0.4 and len(im["corners_px"]) == 24
               for im in d["images"])
    assert any("10 or more are recommended" in w for w in d["warnings"])
    cam = d["camera"]
    assert (cam["width"], cam["height"]) == (640, 480) and len(cam["dist"]) == 5
    assert cam["source"].startswith("tutorial webcam: calibrated by chaincal from 4 images")
    assert d["stored"] is None
    assert 440 < cam["K"][0][0] < 480
    # the spec is accepted as it stands wherever a camera spec is (catalogue, sessions)
    s = client.post("/api/cameras", json={"name": "typed back", "spec": cam})
    assert s.status_code == 201, s.text


def test_calibrated_camera_is_stored_in_the_catalogue(client):
    r = client.post("/api/cameras/calibrate", files=_files(),
                    data={"plate": json.dumps(PLATE), "name": "webcam-store", "store": "true"})
    assert r.status_code == 200, r.text
    stored = r.json()["stored"]
    assert stored["name"] == "webcam-store" and stored["spec"] == r.json()["camera"]
    listed = {c["id"]: c for c in client.get("/api/cameras").json()}
    assert listed[stored["id"]]["spec"]["K"] == r.json()["camera"]["K"]


def test_calibration_refusals_name_the_problem(client):
    r = client.post("/api/cameras/calibrate", files=_files(NAMES[:3]), data={"plate": json.dumps(PLATE)})
    assert r.status_code == 422 and "at least 4" in r.json()["detail"]["message"]
    blank = cv2.imencode(".png", np.full((480, 640), 128, np.uint8))[1].tobytes()
    files = _files(NAMES[:3]) + [("files", ("wall.png", blank, "image/png"))]
    r = client.post("/api/cameras/calibrate", files=files, data={"plate": json.dumps(PLATE)})
    assert r.status_code == 422 and "wall.png" in json.dumps(r.json())
    r = client.post("/api/cameras/calibrate", files=files,
                    data={"plate": json.dumps(PLATE), "skip_unusable": "false"})
    assert r.status_code == 422 and r.json()["detail"]["file"] == "wall.png"
    files = _files() + [("files", ("notes.txt", b"not an image", "image/png"))]
    r = client.post("/api/cameras/calibrate", files=files, data={"plate": json.dumps(PLATE)})
    assert r.status_code == 415 and r.json()["detail"]["file"] == "notes.txt"
    r = client.post("/api/cameras/calibrate", files=_files(), data={"plate": '{"squares": [5, 7]}'})
    assert r.status_code == 422 and r.json()["detail"]["field"].startswith("plate")


def test_calibrate_as_operator_token_and_browser_login_but_not_reviewer(secured):
    with bearer(secured, "operator") as c:
        r = c.post("/api/cameras/calibrate", files=_files(), data={"plate": json.dumps(PLATE)})
        assert r.status_code == 200 and 0.15 <= r.json()["rms_px"] <= 0.25
        assert c.get("/api/boards.png", params=QUERY).status_code == 200
    with browser_login(secured, "olga") as (c, csrf):
        r = c.post("/api/cameras/calibrate", files=_files(), data={"plate": json.dumps(PLATE)})
        assert r.status_code == 403  # no CSRF header
        r = c.post("/api/cameras/calibrate", files=_files(), data={"plate": json.dumps(PLATE)},
                   headers={"X-CSRF-Token": csrf})
        assert r.status_code == 200
    with bearer(secured, "reviewer") as c:
        r = c.post("/api/cameras/calibrate", files=_files(), data={"plate": json.dumps(PLATE)})
        assert r.status_code == 403
        assert c.get("/api/boards.pdf", params=QUERY).status_code == 200  # reading a board is fine
    with secured.client() as c:
        assert c.get("/api/boards.png", params=QUERY).status_code == 401


# ------------------------------------------------------------------------------------------
# boards
# ------------------------------------------------------------------------------------------
def _chunks(data: bytes) -> dict[bytes, bytes]:
    pos, out = 8, {}
    while pos < len(data):
        n, = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        assert zlib.crc32(kind + body) == struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])[0]
        out.setdefault(kind, body)
        pos += 12 + n
    return out


@pytest.mark.parametrize("dpi", [150, 300])
def test_board_png_size_and_dpi(client, dpi):
    r = client.get("/api/boards.png", params={**QUERY, "dpi": dpi, "margin_mm": 10, "name": "P0"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert "attachment" in r.headers["content-disposition"] and "P0-charuco-5x7" in r.headers["content-disposition"]
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.shape == (round(300 * dpi / 25.4), round(220 * dpi / 25.4))
    x, y, unit = struct.unpack(">IIB", _chunks(r.content)[b"pHYs"])
    assert unit == 1 and x == y == round(dpi / 0.0254)
    from chaincal.targets import PlateSpec, detect_plates

    det = detect_plates(img, {"P0": PlateSpec.model_validate(PLATE)})["P0"]
    ppm = dpi / 25.4
    assert det.n == 24 and np.abs(det.corners_px - ((det.object_mm[:, :2] + 10) * ppm - 0.5)).max() < 0.55
    assert r.headers["x-marker-ids"] == "0-16"


def test_board_post_body_gives_the_same_png(client):
    a = client.get("/api/boards.png", params={**QUERY, "first_marker_id": 17, "dpi": 100})
    b = client.post("/api/boards/png", params={"dpi": 100}, json={**PLATE, "first_marker_id": 17})
    assert a.status_code == b.status_code == 200 and a.content == b.content
    assert a.headers["x-marker-ids"] == "17-33"


def test_board_pdf_page_size_and_caption(client, tmp_path):
    if shutil.which("pdfinfo") is None or shutil.which("pdftotext") is None:
        pytest.skip("poppler-utils not installed")
    r = client.post("/api/boards/pdf", params={"margin_mm": 15, "name": "P1"},
                    json={**PLATE, "first_marker_id": 17})
    assert r.status_code == 200 and r.headers["content-type"] == "application/pdf"
    f = tmp_path / "board.pdf"
    f.write_bytes(r.content)
    info = subprocess.run(["pdfinfo", str(f)], capture_output=True, text=True, check=True).stdout
    size = next(line for line in info.splitlines() if line.startswith("Page size")).split()
    # board 200 x 280 mm + 15 mm margins, + the 32 mm caption band below
    assert float(size[2]) == pytest.approx((200 + 30) / 25.4 * 72, abs=0.01)
    assert float(size[4]) == pytest.approx((280 + 30 + 32) / 25.4 * 72, abs=0.01)
    assert r.headers["x-page-size-mm"] == "230x342"
    text = " ".join(subprocess.run(["pdftotext", str(f), "-"], capture_output=True, text=True,
                                   check=True).stdout.split())
    for s in ("P1: ChArUco 5 x 7 squares", "square 40 mm", "marker 20 mm", "DICT_6X6_250",
              "marker ids 17-33", "100 mm", "Print at 100 %"):
        assert s in text, (s, text)


def test_board_refusals(client):
    r = client.get("/api/boards.png", params={**QUERY, "marker_mm": 45})
    assert r.status_code == 422 and "marker_mm" in r.json()["detail"]["message"]
    r = client.get("/api/boards.png", params={**QUERY, "dictionary": "DICT_4X4_50", "first_marker_id": 40})
    assert r.status_code == 422 and "exceed" in r.json()["detail"]["message"]
    r = client.get("/api/boards.png", params={**QUERY, "square_mm": 2000, "marker_mm": 1000, "dpi": 1200})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "dpi"
    assert client.post("/api/boards/svg", json=PLATE).status_code == 422
