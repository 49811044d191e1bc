"""Corrections and lists in words against a real uvicorn process: a stored capture's pose edited,
a capture removed (the run uses the remaining ones), a shot's pixel typed, the sessions list
with the result's figures, the audit trail in words."""

from __future__ import annotations

import json

import numpy as np
import pytest
from chaincal.service import audit_words
from scipy.spatial.transform import Rotation
from support.service import (
    import_and_run,
    server_fixture,
    simulated,
    wait_job,
    zip_folder,
)

pytestmark = pytest.mark.timeout(300)


server = server_fixture("svc-corr")


@pytest.fixture(scope="module")
def scene():
    return simulated("A", 1, 0.25, 3, 4)


@pytest.fixture(scope="module")
def imported(client, scene):
    return import_and_run(client, zip_folder(scene))


def test_sessions_list_shows_result_figures(client, imported):
    sid, result = imported
    row = next(r for r in client.get("/api/sessions").json() if r["id"] == sid)
    f = row["figures"]
    H = np.asarray(result["H_ccs_rcs"])
    assert f["result_id"] == row["latest_result_id"]
    assert np.allclose(f["translation_mm"], H[:3, 3], atol=1e-9)
    angle = np.degrees(np.linalg.norm(Rotation.from_matrix(H[:3, :3]).as_rotvec()))
    assert f["rotation_angle_deg"] == pytest.approx(angle, abs=1e-9)
    shots = result["evaluation"]["shots"]
    assert f["e_perp_mean_mm"] == pytest.approx(np.mean([s["e_perp_mm"] for s in shots]), rel=1e-9)
    fails = [c for c in result.get("checks") or [] if c["status"] == "fail"]
    assert f["n_checks_failed"] == len(fails)
    assert f["solution"] == result.get("solution", "sequential")


def test_edit_capture_pose_remove_capture_and_type_shot_pixel(client, scene):
    doc = json.loads((scene / "session.json").read_text())
    sid = client.post("/api/bundles", files={"file": ("b.zip", zip_folder(scene), "application/zip")}
                      ).json()["session_id"]
    before = client.get(f"/api/sessions/{sid}").json()
    assert len(before["captures"]) == 3
    p = doc["captures"][1]["robot_pose"]
    # Correct capture 2's pose: the reflector typed in metres this time (converted to mm).
    new = {"reflector_tcs": [v / 1000 for v in p["reflector_tcs"]], "units": "m", "yaw_deg": p["yaw_deg"] + 1.0}
    r = client.patch(f"/api/sessions/{sid}/captures/1", json={"robot_pose": new})
    assert r.status_code == 200, r.text
    got = r.json()["robot_pose"]
    assert np.allclose(got["reflector_tcs"], p["reflector_tcs"], atol=1e-9)
    assert got["yaw_deg"] == pytest.approx(p["yaw_deg"] + 1.0)
    # Refusals name the field and leave the capture as it was.
    r = client.patch(f"/api/sessions/{sid}/captures/7", json={"robot_pose": new})
    assert r.status_code == 404 and "no capture with index 7; there are 3" in r.json()["detail"]["message"]
    r = client.patch(f"/api/sessions/{sid}/captures/1", json={"robot_pose": {"units": "mm"}})
    assert r.status_code == 422 and "robot_pose" in r.text
    assert client.get(f"/api/sessions/{sid}").json()["captures"][1]["robot_pose"] == got
    # Type the pixel of shot 1.
    r = client.patch(f"/api/sessions/{sid}/evaluation/shots/0", json={"point_px": [101.25, 202.5]})
    assert r.status_code == 200 and r.json()["point_px"] == [101.25, 202.5]
    # Remove capture 3: the run uses the remaining two.
    assert client.delete(f"/api/sessions/{sid}/captures/2").status_code == 204
    job = client.post(f"/api/sessions/{sid}/run").json()
    assert wait_job(client, job["job_id"])["state"] == "succeeded"
    res = client.get(f"/api/sessions/{sid}/result").json()
    assert len(res["captures"]) == 2
    assert res["evaluation"]["shots"][0]["point_px"] == [101.25, 202.5]

    trail = client.get(f"/api/sessions/{sid}/audit").json()
    what = [e["what"] for e in trail]
    assert "robot pose of capture 2 changed" in what
    assert "evaluation shot 1 changed" in what
    assert "capture 3 removed" in what
    assert f"run requested (job {job['job_id']})" in what
    done = next(e for e in trail if e["source"] == "job")
    rid = client.get(f"/api/sessions/{sid}").json()["latest_result_id"]
    assert done["what"] == f"job {job['job_id']} succeeded: result {rid}"
    assert done["who"] == "chaincal worker"
    assert {e["who"] for e in trail if e["source"] == "request"} == {"local user (no accounts set up)"}
    assert not any("{session_id}" in w or w.startswith(("POST ", "PATCH ", "DELETE ")) for w in what), what


def test_failed_job_in_words():
    row = {"source": "job", "action": "job 5 failed", "actor": "vm:5593:ab12:0",
           "detail": {"job_id": 5, "error": {"message": "P0 not found in chain image 1", "field": "chain[0]"}}}
    assert audit_words.what(row) == "job 5 failed: P0 not found in chain image 1"
    assert audit_words.who(row) == "chaincal worker"
    assert audit_words.who({"source": "request", "actor": "token:line 3 tablet", "via": "token"}) == \
        "token “line 3 tablet”"
    assert audit_words.who({"source": "request", "actor": "ana", "via": "session"}) == "ana"


def test_remove_and_replace_a_nest_reading(client, scene):
    doc = json.loads((scene / "session.json").read_text())
    sid = client.post("/api/bundles", files={"file": ("b.zip", zip_folder(scene), "application/zip")}
                      ).json()["session_id"]
    assert client.delete(f"/api/sessions/{sid}/tracker/nests/g").status_code == 204
    d = client.get(f"/api/sessions/{sid}").json()
    assert sorted(r["point_name"] for r in d["object"]["tracker_nests"]) == ["b", "r"]
    assert not d["completeness"]["complete"]
    assert any(m["field"] == "tracker.nests.g" for m in d["completeness"]["missing"])
    r = client.delete(f"/api/sessions/{sid}/tracker/nests/g")
    assert r.status_code == 404 and "no tracker reading of nest 'g'; the object has readings of ['b', 'r']" in r.text
    # Replace: the reading again, in metres; the session is complete again and runs.
    g = [v / 1000 for v in doc["tracker"]["nests"]["g"]]
    r = client.post(f"/api/sessions/{sid}/tracker/nests", json={"readings": [{"point_name": "g", "value": g, "units": "m"}]})
    assert r.status_code == 201, r.text
    d = client.get(f"/api/sessions/{sid}").json()
    assert d["completeness"]["complete"]
    got = next(x for x in d["object"]["tracker_nests"] if x["point_name"] == "g")["value_mm"]
    assert np.allclose(got, doc["tracker"]["nests"]["g"], atol=1e-9)
    what = [e["what"] for e in client.get(f"/api/sessions/{sid}/audit").json()]
    assert "tracker reading of nest g removed" in what and "tracker readings of nest g stored (m)" in what
