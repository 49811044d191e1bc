"""The service end to end against a real uvicorn process: import, run, compare with the core,
export and re-import, the step-by-step path, SSE, previews, crops, revisions."""

from __future__ import annotations

import io
import json
import subprocess

import cv2
import numpy as np
import pytest

from support.service import (PY, ROOT, build_step_by_step, core_result, import_and_run, server_fixture,
                                  simulated, wait_job, zip_folder)

pytestmark = pytest.mark.timeout(300)


server = server_fixture("svc-api")


@pytest.fixture(scope="module")
def scene_a():
    return simulated("A", 1, 0.25, 3, 10)


@pytest.fixture(scope="module")
def imported(client, scene_a):
    """Scene A imported as a bundle zip and computed: (session id, result document)."""
    return import_and_run(client, zip_folder(scene_a))


def test_import_run_matches_core(imported, scene_a, tmp_path):
    sid, result = imported
    out = tmp_path / "result.json"
    cli = subprocess.run([PY, "-m", "chaincal.cli", "run", str(scene_a), "--out", str(out), "--quiet"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert cli.returncode == 0, cli.stderr
    core = json.loads(out.read_text())  # `chaincal run` on the same folder
    assert result["format"] == "chaincal-result/1"
    assert result["H_ccs_rcs"] == core["H_ccs_rcs"]  # identical, not merely close
    # an unedited import runs its own session.json: the whole document is the CLI's
    assert result["inputs"] == core["inputs"]
    assert {k: v for k, v in result.items() if k != "software"} == \
        {k: v for k, v in core.items() if k != "software"}
    assert result["inputs"]["images"] == core["inputs"]["images"]
    assert result["evaluation"]["summary"] == core["evaluation"]["summary"]
    assert result["software"]["name"] == "chaincal"


def test_run_keeps_detections_of_imported_images(client, imported):
    sid, result = imported
    detail = client.get(f"/api/sessions/{sid}").json()
    for link, res in zip(detail["object"]["chain"], result["calibration_object"]["links"]):
        det = link["detection"]
        assert det["found"] == link["plates"] and det["missing"] == []
        for d in det["detections"]:
            if d["plate"] in link["plates"]:
                assert d["n_corners"] == res["corners"][d["plate"]]
                assert d["rms_px"] == pytest.approx(res["rms_px"][d["plate"]], abs=1e-9)
    for cap, res in zip(detail["captures"], result["captures"]):
        d = {x["plate"]: x for x in cap["detection"]["detections"]}[cap["plate"]]
        assert d["corners_px"] == res["detection"]["corners_px"]


def test_result_records_inputs_and_version(client, imported):
    sid, result = imported
    rows = client.get(f"/api/sessions/{sid}/results").json()
    assert len(rows) == 1
    assert rows[0]["software_version"] == result["software"]["version"]
    assert len(rows[0]["session_sha256"]) == 64
    assert rows[0]["H_ccs_rcs"] == result["H_ccs_rcs"]
    assert client.get(f"/api/results/{rows[0]['id']}").json()["H_ccs_rcs"] == result["H_ccs_rcs"]


def test_export_reimports_to_same_result(client, imported):
    sid, result = imported
    r = client.get(f"/api/sessions/{sid}/bundle")
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    sid2, result2 = import_and_run(client, r.content)
    assert sid2 != sid
    assert result2["H_ccs_rcs"] == result["H_ccs_rcs"]
    # identical uploads share one copy: the re-import stored no new image
    with client.stream("GET", f"/api/sessions/{sid2}/bundle") as s:
        assert s.status_code == 200


def test_reimport_deduplicates_images(client, scene_a, imported):
    r = client.post("/api/bundles", files={"file": ("b.zip", zip_folder(scene_a), "application/zip")})
    assert r.status_code == 201
    body = r.json()
    assert body["images"] == 5 and body["new_images"] == 0


def test_step_by_step_gives_same_result(client, scene_a, imported):
    sid_bundle, result = imported
    sid = build_step_by_step(client, scene_a)
    detail = client.get(f"/api/sessions/{sid}").json()
    assert detail["completeness"] == {"complete": True, "missing": []}
    assert detail["state"] == "ready"
    assert all(c["detection"]["found"] == [c["plate"]] for c in detail["captures"])
    assert all(l["detection"] is not None for l in detail["object"]["chain"])
    r = client.post(f"/api/sessions/{sid}/run")
    assert r.status_code == 202
    assert wait_job(client, r.json()["job_id"])["state"] == "succeeded"
    step = client.get(f"/api/sessions/{sid}/result").json()
    assert step["H_ccs_rcs"] == result["H_ccs_rcs"]
    # the step-by-step session exports to the same session.json content as the bundle's
    doc = json.loads((scene_a / "session.json").read_text())
    import zipfile

    exported = zipfile.ZipFile(io.BytesIO(client.get(f"/api/sessions/{sid}/bundle").content))
    got = json.loads(exported.read("session.json"))
    assert got["captures"] == doc["captures"]
    assert got["tracker"] == doc["tracker"]
    assert got["chain"] == doc["chain"]


def test_job_events_stream(client, imported):
    sid, _ = imported
    job = client.post(f"/api/sessions/{sid}/run").json()
    events = []
    with client.stream("GET", f"/api/jobs/{job['job_id']}/events") as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        name = None
        for line in r.iter_lines():
            if line.startswith("event: "):
                name = line[7:]
            elif line.startswith("data: "):
                events.append((name, json.loads(line[6:])))
                if name == "done":
                    break
    assert events[-1] == ("done", {"state": "succeeded", "job_id": job["job_id"]})
    progress = [d["progress"] for n, d in events if n == "progress"]
    assert progress == sorted(progress) and progress[-1] == 1.0
    # a re-run adds a result; the first one stays as it was
    rows = client.get(f"/api/sessions/{sid}/results").json()
    assert len(rows) == 2 and rows[0]["H_ccs_rcs"] == rows[1]["H_ccs_rcs"]
    jobs = client.get("/api/jobs", params={"session_id": sid}).json()
    assert {j["state"] for j in jobs} == {"succeeded"}


def test_preview_and_crop(client, imported):
    sid, _ = imported
    detail = client.get(f"/api/sessions/{sid}").json()
    image_id = detail["captures"][0]["image_id"]
    meta = client.get(f"/api/images/{image_id}").json()
    r = client.get(f"/api/images/{image_id}/preview", params={"max": 400})
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert max(img.shape[:2]) == 400
    assert abs(img.shape[1] / img.shape[0] - meta["width"] / meta["height"]) < 0.01
    r = client.get(f"/api/images/{image_id}/crop", params={"x": 100, "y": 50, "w": 30, "h": 20, "scale": 4})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    crop = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert crop.shape[:2] == (80, 120)
    raw = client.get(f"/api/images/{image_id}/raw").content
    full = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    src = full[50:70, 100:130]
    assert np.array_equal(crop[::4, ::4], src if src.dtype == np.uint8 else (src >> 8).astype(np.uint8))


def test_list_sessions_filters(client, imported):
    sid, _ = imported
    rows = client.get("/api/sessions").json()
    assert sid in [r["id"] for r in rows]
    computed = client.get("/api/sessions", params={"state": "computed"}).json()
    assert sid in [r["id"] for r in computed]
    assert all(r["state"] == "computed" for r in computed)
    robot_id = next(r for r in rows if r["id"] == sid)["robot"]["id"]
    mine = client.get("/api/sessions", params={"robot_id": robot_id}).json()
    assert all(r["robot"]["id"] == robot_id for r in mine) and sid in [r["id"] for r in mine]
    assert client.get("/api/sessions", params={"created_after": "2999-01-01T00:00:00Z"}).json() == []
    assert client.get("/api/sessions", params={"created_before": "2999-01-01T00:00:00Z"}).json()


def test_finalised_session_is_immutable_and_revisable(client, scene_a):
    r = client.post("/api/bundles", files={"file": ("b.zip", zip_folder(scene_a), "application/zip")})
    sid = r.json()["session_id"]
    assert client.post(f"/api/sessions/{sid}/finalise", json={}).status_code == 409  # no result yet
    job = client.post(f"/api/sessions/{sid}/run").json()
    wait_job(client, job["job_id"])
    r = client.post(f"/api/sessions/{sid}/finalise", json={"note": "accepted"})
    assert r.status_code == 200 and r.json()["state"] == "finalised"
    assert r.json()["finalised"]["note"] == "accepted"
    r = client.post(f"/api/sessions/{sid}/tracker/nests",
                    json={"readings": [{"point_name": "r", "value": [0, 0, 0]}]})
    assert r.status_code == 409 and "revision" in r.json()["detail"]["message"]
    r = client.post(f"/api/sessions/{sid}/run")
    assert r.status_code == 409 and r.json()["detail"]["field"] == "session_id"
    r = client.post(f"/api/sessions/{sid}/revisions")
    assert r.status_code == 201
    rev = r.json()
    assert rev["revision"] == 2 and rev["parent_id"] == sid and rev["state"] == "ready"
    assert rev["object_id"] != client.get(f"/api/sessions/{sid}").json()["object_id"]
    r = client.delete(f"/api/sessions/{rev['id']}/captures/2")
    assert r.status_code == 204
    assert client.get(f"/api/sessions/{rev['id']}").json()["n_captures"] == 2
    assert client.get(f"/api/sessions/{sid}").json()["n_captures"] == 3


def test_units_are_converted_explicitly(client, scene_a):
    r = client.post("/api/bundles", files={"file": ("b.zip", zip_folder(scene_a), "application/zip")})
    sid = r.json()["session_id"]
    r = client.post(f"/api/sessions/{sid}/tracker/nests", json={"readings": [
        {"point_name": "extra-m", "value": [1.5, -0.25, 2.0], "units": "m",
         "measured_at": "2024-06-11T10:00:00+02:00"},
        {"point_name": "extra-in", "value": [1, 2, 3], "units": "in"}]})
    assert r.status_code == 201, r.text
    m_, in_ = r.json()
    assert m_["value"] == [1.5, -0.25, 2.0] and m_["units"] == "m"
    assert m_["value_mm"] == [1500.0, -250.0, 2000.0]
    assert m_["measured_at"].startswith("2024-06-11T08:00:00")
    assert in_["value_mm"] == pytest.approx([25.4, 50.8, 76.2])
    r = client.post(f"/api/sessions/{sid}/tracker/nests",
                    json={"readings": [{"point_name": "x", "value": [1, 2, 3], "units": "cm"}]})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "readings", 0, "units"]
    readings = client.get(f"/api/sessions/{sid}/tracker/readings").json()
    assert {"nest", "capture", "shot", "reference_point"} <= {x["role"] for x in readings}


def test_openapi_and_front_page(client):
    spec = client.get("/openapi.json").json()
    for path in ("/api/bundles", "/api/sessions/{session_id}/bundle", "/api/sessions/{session_id}/run",
                 "/api/jobs/{job_id}", "/api/jobs/{job_id}/events", "/api/sessions/{session_id}/result",
                 "/api/images/{image_id}/preview", "/api/images/{image_id}/crop", "/api/sessions",
                 "/api/sessions/{session_id}/chain", "/api/sessions/{session_id}/captures",
                 "/api/sessions/{session_id}/tracker/nests", "/api/sessions/{session_id}/evaluation/shots"):
        assert path in spec["paths"], path
    assert "SessionCreate" in spec["components"]["schemas"]
    r = client.get("/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    from support.service import HEAD

    assert client.get("/api/health").json()["revision"] == HEAD


def test_nest_stereo_heading_alignment_and_shot_images(client):
    """The other bundle variants: nests by stereo, IMU headings with heading alignment, shot images."""
    folder = simulated("A", 2, 0.25, 2, 3, nest_stereo=True, imu=True, shot_images=True)
    core = core_result(folder)
    sid, result = import_and_run(client, zip_folder(folder))
    assert result["H_ccs_rcs"] == core["H_ccs_rcs"]
    assert result["heading_alignment"] == core["heading_alignment"]
    sid2 = build_step_by_step(client, folder)
    detail = client.get(f"/api/sessions/{sid2}").json()
    assert detail["object"]["nest_source"] == "stereo"
    assert len(detail["object"]["nest_stereo"]["images"]) >= 2
    assert len(detail["heading_readings"]) >= 3
    assert all(s["image_id"] for s in detail["evaluation"]["shots"])
    job = client.post(f"/api/sessions/{sid2}/run").json()
    assert wait_job(client, job["job_id"])["state"] == "succeeded"
    assert client.get(f"/api/sessions/{sid2}/result").json()["H_ccs_rcs"] == core["H_ccs_rcs"]


def test_calibration_object_reused_for_another_robot(client, scene_a, imported):
    """A second robot's session on the object that still stands: only its own inputs are entered."""
    sid, result = imported
    first = client.get(f"/api/sessions/{sid}").json()
    doc = json.loads((scene_a / "session.json").read_text())
    r = client.post("/api/sessions", json={"name": "second robot", "object_id": first["object_id"],
                                           "robot": {"name": "AMR-2", "reflector_rcs": doc["robot"]["reflector_rcs"]},
                                           "cameras": {"robot": doc["cameras"]["robot"]}})
    assert r.status_code == 201, r.text
    new = r.json()
    assert new["object"]["id"] == first["object_id"] and sorted(new["object"]["session_ids"])[0] == sid
    assert [m["field"] for m in new["completeness"]["missing"]] == ["captures"]
    robot_images = {c["filename"]: c["image_id"] for c in first["captures"]}
    for cap in doc["captures"]:
        r = client.post(f"/api/sessions/{new['id']}/captures", json={
            "image_id": robot_images[cap["image"]], "camera": "robot", "plate": cap["plate"],
            "robot_pose": cap["robot_pose"], "filename": cap["image"]})
        assert r.status_code == 201, r.text
    job = client.post(f"/api/sessions/{new['id']}/run").json()
    assert wait_job(client, job["job_id"])["state"] == "succeeded"
    assert client.get(f"/api/sessions/{new['id']}/result").json()["H_ccs_rcs"] == result["H_ccs_rcs"]
    objects = client.get("/api/objects").json()
    assert any(o["id"] == first["object_id"] and len(o["session_ids"]) >= 2 for o in objects)


def test_editing_endpoints(client, scene_a, imported):
    """Rename, add a camera, delete and re-add inputs; the session stays consistent."""
    _, result = imported
    sid = client.post("/api/bundles", files={"file": ("b.zip", zip_folder(scene_a), "application/zip")}
                      ).json()["session_id"]
    r = client.patch(f"/api/sessions/{sid}", json={"name": "renamed"})
    assert r.status_code == 200 and r.json()["name"] == "renamed"
    doc = json.loads((scene_a / "session.json").read_text())
    spare = dict(doc["cameras"]["robot"], source="spare camera")
    r = client.put(f"/api/sessions/{sid}/cameras/spare", json=spare)
    assert r.status_code == 200 and r.json()["cameras"]["spare"]["source"] == "spare camera"
    other = dict(doc["cameras"]["aux"], dist=[0, 0, 0, 0, 0])
    r = client.put(f"/api/sessions/{sid}/cameras/aux", json=other)  # the object's chain uses 'aux'
    assert r.status_code == 409 and r.json()["detail"]["field"] == "key"
    detail = client.get(f"/api/sessions/{sid}").json()
    link = detail["object"]["chain"][1]
    assert client.delete(f"/api/sessions/{sid}/chain/1").status_code == 204
    assert client.delete(f"/api/sessions/{sid}/chain/5").status_code == 404
    comp = client.get(f"/api/sessions/{sid}/completeness").json()
    assert [m["field"] for m in comp["missing"]] == ["chain"]
    assert client.post(f"/api/sessions/{sid}/run").status_code == 409
    r = client.post(f"/api/sessions/{sid}/chain", json={"image_id": link["image_id"], "camera": "aux",
                                                        "plates": link["plates"], "filename": link["filename"]})
    assert r.status_code == 201 and r.json()["index"] == 1
    assert client.delete(f"/api/sessions/{sid}/evaluation/shots/0").status_code == 204
    shots = client.get(f"/api/sessions/{sid}").json()["evaluation"]["shots"]
    assert [s["index"] for s in shots] == list(range(9))
    assert shots[0]["point_px"] == doc["evaluation"]["shots"][1]["point_px"]
    job = client.post(f"/api/sessions/{sid}/run").json()
    assert wait_job(client, job["job_id"])["state"] == "succeeded"
    edited = client.get(f"/api/sessions/{sid}/result").json()
    assert edited["H_ccs_rcs"] == result["H_ccs_rcs"]  # same chain, captures and readings
    assert len(edited["evaluation"]["shots"]) == 9
