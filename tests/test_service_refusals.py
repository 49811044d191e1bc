"""Every refusal of the service: status, the field it names, what it says, and that nothing stays
half-written in the store (a real uvicorn process with small limits)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from support.service import server_fixture, simulated, sqlite_count, zip_members

pytestmark = pytest.mark.timeout(300)
UPLOAD_LIMIT = 6_000_000
INFLATE_LIMIT = 12_000_000


server = server_fixture("svc-refusals", env={"CHAINCAL_MAX_UPLOAD_BYTES": str(UPLOAD_LIMIT),
                      "CHAINCAL_MAX_INFLATED_BYTES": str(INFLATE_LIMIT)})


@pytest.fixture(scope="module")
def scene():
    return simulated("A", 1, 0.25, 3, 10)


@pytest.fixture(scope="module")
def bundle_members(scene):
    """The bundle as {name: bytes} (to corrupt one member at a time)."""
    doc = json.loads((scene / "session.json").read_text())
    from chaincal.bundle import parse_session

    names = parse_session(doc).image_names()
    return {"session.json": (scene / "session.json").read_bytes(),
            **{n: (scene / n).read_bytes() for n in names}}


@pytest.fixture(scope="module")
def draft(client, scene):
    """A session created step by step with plates and cameras only."""
    doc = json.loads((scene / "session.json").read_text())
    r = client.post("/api/sessions", json={"robot": {"reflector_rcs": [0, 0, 500]}, "cameras": doc["cameras"],
                                           "plates": doc["plates"], "reference_plate": "P0"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _post_zip(client, data: bytes):
    return client.post("/api/bundles", files={"file": ("bundle.zip", data, "application/zip")})


def _counts(server):
    return {t: sqlite_count(server.data, t) for t in
            ("calibration_sessions", "calibration_objects", "images", "tracker_readings", "captures",
             "robots", "cameras", "plates", "chain_links")}


def _png(shape=(40, 60)) -> bytes:
    return cv2.imencode(".png", np.full(shape, 128, np.uint8))[1].tobytes()


# --- body validation (422 with the field path) ---------------------------------------------
def test_body_validation_names_field_path(client):
    r = client.post("/api/sessions", json={"robot": {"reflector_rcs": [1, 2]}, "plates": {},
                                           "reference_plate": "P0"})
    assert r.status_code == 422
    locs = [e["loc"] for e in r.json()["detail"]]
    assert any(loc[:3] == ["body", "robot", "reflector_rcs"] for loc in locs), locs


def test_nan_is_refused(client, draft):
    r = client.post(f"/api/sessions/{draft}/tracker/nests",
                    content='{"readings": [{"point_name": "r", "value": [NaN, 0, 0]}]}',
                    headers={"content-type": "application/json"})
    assert r.status_code == 422
    err = r.json()["detail"][0]
    assert err["loc"] == ["body", "readings", 0, "value", 0]
    assert "finite" in err["msg"]


def test_model_rule_is_explained(client):
    r = client.post("/api/sessions", json={"robot_id": 1, "robot": {"reflector_rcs": [0, 0, 0]},
                                           "object_id": 1})
    assert r.status_code == 422
    assert "exactly one of robot_id or robot" in r.json()["detail"][0]["msg"]


def test_unknown_field_is_refused(client, draft):
    r = client.put(f"/api/sessions/{draft}/nests", json={"nests": {"r": [0, 0, 0]}, "unit": "mm"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "unit"]


# --- images -----------------------------------------------------------------------------------
def test_not_an_image_is_415(client, server):
    before = _counts(server)
    r = client.post("/api/images", files={"file": ("notes.png", b"these are not pixels" * 10)})
    assert r.status_code == 415
    d = r.json()["detail"]
    assert d["field"] == "file" and "PNG, JPEG, TIFF or BMP" in d["message"]
    assert _counts(server) == before


def test_truncated_image_is_422(client, server, scene):
    data = (scene / "robot/01.png").read_bytes()
    before = _counts(server)
    r = client.post("/api/images", files={"file": ("cut.png", data[: len(data) // 2])})
    assert r.status_code == 422
    assert r.json()["detail"]["field"] == "file" and "truncated" in r.json()["detail"]["message"]
    jpg = cv2.imencode(".jpg", np.full((64, 64), 90, np.uint8))[1].tobytes()
    r = client.post("/api/images", files={"file": ("cut.jpg", jpg[:-40])})
    assert r.status_code == 422 and "truncated" in r.json()["detail"]["message"]
    assert _counts(server) == before


def test_empty_upload_is_422(client):
    r = client.post("/api/images", files={"file": ("empty.png", b"")})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "file"


def test_upload_over_limit_is_413(client, server):
    before = _counts(server)
    r = client.post("/api/images", files={"file": ("big.png", b"\x89PNG\r\n\x1a\n" + b"0" * UPLOAD_LIMIT)})
    assert r.status_code == 413
    d = r.json()["detail"]
    assert d["field"] == "file" and str(UPLOAD_LIMIT) in d["message"] and d["limit"] == UPLOAD_LIMIT
    assert _counts(server) == before
    assert client.get("/api/health").status_code == 200


def test_streamed_upload_over_limit_is_413(client):
    def chunks():  # no Content-Length: the body is counted as it arrives
        yield (b'--zzz\r\nContent-Disposition: form-data; name="file"; filename="a.png"\r\n'
               b"Content-Type: image/png\r\n\r\n")
        for _ in range(UPLOAD_LIMIT // 1_000_000 + 2):
            yield b"x" * 1_000_000

    r = client.post("/api/images", content=chunks(),
                    headers={"content-type": "multipart/form-data; boundary=zzz"})
    assert r.status_code == 413
    assert "limit" in r.json()["detail"]["message"]


# --- bundle zips --------------------------------------------------------------------------------
def test_not_a_zip_is_415(client):
    r = _post_zip(client, b"PK but not really a zip")
    assert r.status_code == 415
    assert r.json()["detail"]["field"] == "file" and "zip" in r.json()["detail"]["message"]


def test_zip_slip_is_refused(client, server, bundle_members):
    before = _counts(server)
    r = _post_zip(client, zip_members({**bundle_members, "../../evil.png": _png()}))
    assert r.status_code == 422
    d = r.json()["detail"]
    assert d["file"] == "../../evil.png" and "escapes" in d["message"]
    r = _post_zip(client, zip_members({**bundle_members, "/etc/evil.png": _png()}))
    assert r.status_code == 422 and "escapes" in r.json()["detail"]["message"]
    assert _counts(server) == before


def test_zip_bomb_is_413(client, server, bundle_members):
    before = _counts(server)
    data = zip_members({**bundle_members, "padding.bin": b"\0" * (INFLATE_LIMIT + 1)}, compress=True)
    assert len(data) < UPLOAD_LIMIT
    r = _post_zip(client, data)
    assert r.status_code == 413
    assert "inflates" in r.json()["detail"]["message"]
    assert _counts(server) == before


def test_bundle_field_error_names_field(client, server, bundle_members):
    doc = json.loads(bundle_members["session.json"])
    doc["units"]["length"] = "cm"
    r = _post_zip(client, zip_members({**bundle_members, "session.json": json.dumps(doc).encode()}))
    assert r.status_code == 422
    d = r.json()["detail"]
    assert d["field"] == "units.length" and "'mm'" in d["message"] and d["file"] == "session.json"
    doc = json.loads(bundle_members["session.json"])
    doc["captures"][1]["robot_pose"]["yaw_deg"] = "north"
    r = _post_zip(client, zip_members({**bundle_members, "session.json": json.dumps(doc).encode()}))
    assert r.status_code == 422 and r.json()["detail"]["field"] == "captures[1].robot_pose.yaw_deg"


def test_bundle_missing_image(client, server, bundle_members):
    before = _counts(server)
    members = dict(bundle_members)
    del members["robot/02.png"]
    r = _post_zip(client, zip_members(members))
    assert r.status_code == 422
    d = r.json()["detail"]
    assert d["file"] == "robot/02.png" and d["field"] == "captures[1].image" and "missing" in d["message"]
    assert _counts(server) == before


def test_bundle_with_truncated_image_leaves_nothing(client, server, bundle_members):
    before = _counts(server)
    members = dict(bundle_members)
    members["robot/03.png"] = members["robot/03.png"][:5000]
    r = _post_zip(client, zip_members(members))
    assert r.status_code == 422
    d = r.json()["detail"]
    assert d["file"] == "robot/03.png" and d["field"] == "captures[2].image" and "truncated" in d["message"]
    assert _counts(server) == before  # the four good images were not stored either


def test_bundle_with_non_image_is_415(client, server, bundle_members):
    before = _counts(server)
    r = _post_zip(client, zip_members({**bundle_members, "chain/01.png": b"%PDF-1.4 not an image"}))
    assert r.status_code == 415
    assert r.json()["detail"]["file"] == "chain/01.png"
    assert _counts(server) == before


def test_bundle_image_size_must_match_camera(client, server, bundle_members):
    r = _post_zip(client, zip_members({**bundle_members, "chain/02.png": _png()}))
    assert r.status_code == 422
    d = r.json()["detail"]
    assert d["field"] == "chain[1].image" and "60x40" in d["message"] and "aux" in d["message"]


# --- unknown ids ----------------------------------------------------------------------------------
@pytest.mark.parametrize("method,path,field", [
    ("GET", "/api/sessions/987654", "session_id"),
    ("GET", "/api/sessions/987654/bundle", "session_id"),
    ("GET", "/api/sessions/987654/result", "session_id"),
    ("POST", "/api/sessions/987654/run", "session_id"),
    ("GET", "/api/jobs/987654", "job_id"),
    ("GET", "/api/jobs/987654/events", "job_id"),
    ("GET", "/api/images/987654/preview", "image_id"),
    ("GET", "/api/images/987654/crop?x=0&y=0&w=1&h=1", "image_id"),
    ("GET", "/api/results/987654", "result_id"),
    ("GET", "/api/objects/987654", "object_id"),
])
def test_unknown_id_is_404(client, method, path, field):
    r = client.request(method, path)
    assert r.status_code == 404
    d = r.json()["detail"]
    assert d["field"] == field and "987654" in d["message"]


@pytest.mark.parametrize("method,path,field", [
    ("GET", "/api/sessions/99999999999999999999", "session_id"),
    ("GET", "/api/jobs/99999999999999999999", "job_id"),
])
def test_id_beyond_64_bits_is_404_not_500(client, method, path, field):
    r = client.request(method, path)
    assert r.status_code == 404, r.text
    d = r.json()["detail"]
    assert d["field"] == field and "out of range" in d["message"]


def test_id_beyond_64_bits_in_a_step_is_404(client, draft):
    r = client.post("/api/sessions/99999999999999999999/chain", json={"image_id": 1, "camera": "aux",
                                                                    "plates": ["P0", "P1"]})
    assert r.status_code in (404, 422), r.text
    assert r.status_code != 500


def test_unknown_image_in_step_is_404(client, draft):
    r = client.post(f"/api/sessions/{draft}/chain", json={"image_id": 987654, "camera": "aux",
                                                          "plates": ["P0", "P1"]})
    assert r.status_code == 404 and r.json()["detail"]["field"] == "image_id"


def test_no_result_yet_is_404(client, draft):
    r = client.get(f"/api/sessions/{draft}/result")
    assert r.status_code == 404 and "run" in r.json()["detail"]["message"]


# --- state conflicts --------------------------------------------------------------------------------
def test_run_of_incomplete_session_is_409(client, server, draft):
    jobs = sqlite_count(server.data, "jobs")
    r = client.post(f"/api/sessions/{draft}/run")
    assert r.status_code == 409
    d = r.json()["detail"]
    fields = {m["field"] for m in d["missing"]}
    assert {"nests_in_reference_plate", "captures"} <= fields, d
    assert d["field"] == "session_id" and "not complete" in d["message"]
    assert sqlite_count(server.data, "jobs") == jobs
    c = client.get(f"/api/sessions/{draft}/completeness").json()
    assert c["complete"] is False and {m["field"] for m in c["missing"]} == fields


def test_step_refusals_name_field_and_write_nothing(client, server, draft, scene):
    img = client.post("/api/images", files={"file": ("c.png", (scene / "chain/01.png").read_bytes())}).json()
    before = _counts(server)
    r = client.post(f"/api/sessions/{draft}/chain", json={"image_id": img["id"], "camera": "nope",
                                                          "plates": ["P0", "P1"]})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "camera"
    assert "aux" in r.json()["detail"]["message"]
    r = client.post(f"/api/sessions/{draft}/chain", json={"image_id": img["id"], "camera": "aux",
                                                          "plates": ["P0", "P9"]})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "plates"
    r = client.post(f"/api/sessions/{draft}/chain", json={"image_id": img["id"], "camera": "robot",
                                                          "plates": ["P0", "P1"]})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "image_id"  # size of another camera
    r = client.post(f"/api/sessions/{draft}/chain", json={"image_id": img["id"], "camera": "aux",
                                                          "plates": ["P0", "P1"], "filename": "../x.png"})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "filename"
    robot_img = client.post("/api/images", files={"file": ("r.png", (scene / "robot/01.png").read_bytes())}).json()
    before = _counts(server)
    r = client.post(f"/api/sessions/{draft}/captures", json={
        "image_id": robot_img["id"], "camera": "robot", "plate": "P2",
        "robot_pose": {"reflector_tcs": [1, 2, 3], "yaw_deg": 10, "H_tcs_rcs": np.eye(4).tolist()}})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "robot_pose"
    assert "not both" in r.json()["detail"]["message"]
    assert _counts(server) == before


def test_crop_outside_image_is_422(client, scene):
    img = client.post("/api/images", files={"file": ("c.png", (scene / "chain/01.png").read_bytes())}).json()
    r = client.get(f"/api/images/{img['id']}/crop", params={"x": 10, "y": 10, "w": 99999, "h": 5})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "w"
    r = client.get(f"/api/images/{img['id']}/crop", params={"x": -1, "y": 10, "w": 5, "h": 5})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "x"
    r = client.get(f"/api/images/{img['id']}/crop", params={"x": 0, "y": 0, "w": 1000, "h": 900, "scale": 32})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "scale"
    r = client.get(f"/api/images/{img['id']}/preview", params={"max": 2})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "max"]
