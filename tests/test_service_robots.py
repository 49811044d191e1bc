"""A robot is identified by the name or serial the operator gives: bundles that name no robot are
refused when the caller asks for a name (the wizard does), robot records of one name are one
robot in the session filter and its history, and the history's drift of H_ccs_rcs and sigma are
those of each session's own result. Against a real server on the test store."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support.service import server_fixture, simulated, wait_job, zip_folder

pytestmark = pytest.mark.timeout(600)

server = server_fixture("svc-robots")


def post_bundle(client, folder, **form):
    return client.post("/api/bundles", files={"file": ("bundle.zip", zip_folder(folder), "application/zip")},
                       data={k: str(v).lower() if isinstance(v, bool) else v for k, v in form.items()})


def run(client, sid):
    r = client.post(f"/api/sessions/{sid}/run")
    assert r.status_code == 202, r.text
    assert wait_job(client, r.json()["job_id"])["state"] == "succeeded"
    return client.get(f"/api/sessions/{sid}/result").json()


@pytest.fixture(scope="module")
def bundles():
    """Two set-ups of one robot (robot_seed 7) and one of another robot (robot_seed 8)."""
    return [simulated("A", seed, 0.25, 2, 0, robot_seed=rs) for seed, rs in ((1, 7), (2, 7), (3, 8))]


def test_import_asks_for_a_robot_name_and_merges_by_it(client, bundles):
    assert "name" not in json.loads((bundles[0] / "session.json").read_text())["robot"]
    r = post_bundle(client, bundles[0], require_robot_name=True)
    assert r.status_code == 422
    d = r.json()["detail"]
    assert d["field"] == "robot_name" and "names no robot" in d["message"]
    r = post_bundle(client, bundles[0], robot_name="AMR-7", require_robot_name=True)
    assert r.status_code == 201, r.text
    first = r.json()
    assert first["robot_name"] == "AMR-7"
    r = post_bundle(client, bundles[1], robot_name="AMR-7")
    second = r.json()
    assert second["robot_name"] == "AMR-7"
    ids = {s["id"] for s in client.get(f"/api/sessions?robot_id={first['robot_id']}").json()}
    assert {first["session_id"], second["session_id"]} <= ids, "one robot in the filter, whatever its records"
    # a bundle that names its robot: the given name must agree
    folder = bundles[2]
    doc = json.loads((folder / "session.json").read_text())
    doc["robot"]["name"] = "AMR-8"
    (folder / "session.json").write_text(json.dumps(doc))
    r = post_bundle(client, folder, robot_name="AMR-7")
    assert r.status_code == 422 and r.json()["detail"]["field"] == "robot_name"
    assert "names its robot 'AMR-8'" in r.json()["detail"]["message"]
    # unnamed without asking: imported as before, an unnamed robot of its own
    doc["robot"].pop("name")
    (folder / "session.json").write_text(json.dumps(doc))
    r = post_bundle(client, folder)
    assert r.status_code == 201 and r.json()["robot_name"] is None


def test_robot_history_drift_and_sigma_from_each_result(client, bundles):
    sessions = [s for s in client.get("/api/sessions").json() if s["robot"]["name"] == "AMR-7"]
    assert len(sessions) == 2
    results = {s["id"]: run(client, s["id"]) for s in sorted(sessions, key=lambda s: s["id"])}
    # the other robot, named AMR-7 too: its camera mount differs, as if the camera had moved
    r = post_bundle(client, bundles[2], robot_name="AMR-7")
    moved_sid = r.json()["session_id"]
    results[moved_sid] = run(client, moved_sid)
    robot_id = sessions[0]["robot"]["id"]
    h = client.get(f"/api/robots/{robot_id}/history").json()
    assert h["robot"]["name"] == "AMR-7" and len(h["robot_ids"]) >= 2
    assert [e["session_id"] for e in h["entries"]] == sorted(results)
    ref = np.array(results[h["reference_session_id"]]["H_ccs_rcs"])
    for e in h["entries"]:
        doc = results[e["session_id"]]
        H = np.array(doc["H_ccs_rcs"])
        np.testing.assert_allclose(e["drift_translation_mm"], H[:3, 3] - ref[:3, 3], atol=1e-9)
        rv = Rotation.from_matrix(ref[:3, :3].T @ H[:3, :3]).as_rotvec(degrees=True)
        np.testing.assert_allclose(e["drift_rotation_deg"], rv, atol=1e-9)
        assert e["drift_mm"] == pytest.approx(float(np.linalg.norm(H[:3, 3] - ref[:3, 3])))
        np.testing.assert_allclose(e["sigma_translation_mm"], doc["solution_sigma"]["translation_mm"])
        np.testing.assert_allclose(e["sigma_rotation_deg"], doc["solution_sigma"]["rotation_deg"])
    first, same, other = h["entries"]
    assert first["moved"] is None and first["drift_mm"] == 0.0
    assert same["moved"] is False, same  # the same robot in another set-up: within 3 sigma
    assert other["moved"] is True and other["drift_mm"] > 10, other
    assert client.get("/api/robots/999999/history").status_code == 404


def test_history_of_an_unnamed_robot_is_its_own(client, bundles):
    r = post_bundle(client, bundles[0])
    body = r.json()
    assert body["robot_name"] is None
    h = client.get(f"/api/robots/{body['robot_id']}/history").json()
    assert h["robot_ids"] == [body["robot_id"]] and h["n_sessions"] == 1 and h["entries"] == []


def test_robot_tilt_sigmas_and_imu_readings_reach_the_adjustment(client, bundles, tmp_path):
    """The robot's floor tilt and IMU sigmas [deg] and the poses' IMU roll/pitch: refused naming the
    field when they are no tilt in degrees, kept by POST /api/robots and by a bundle import, and
    used by the adjustment of the session."""
    base = {"name": "AMR-tilt", "reflector_rcs": [10.0, 0.0, 400.0]}
    for key, bad in (("floor_tilt_sigma_deg", 3.0), ("imu_tilt_sigma_deg", -0.1), ("floor_tilt_sigma_deg", "x")):
        r = client.post("/api/robots", json={**base, key: bad})
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["loc"] == ["body", key], r.json()
    assert "degrees between 0 and 2" in client.post("/api/robots", json={**base, "floor_tilt_sigma_deg": 3.0}
                                                    ).json()["detail"][0]["msg"]
    r = client.post("/api/robots", json={**base, "floor_tilt_sigma_deg": 0.1, "imu_tilt_sigma_deg": 0.03})
    assert r.status_code == 201, r.text
    assert (r.json()["floor_tilt_sigma_deg"], r.json()["imu_tilt_sigma_deg"]) == (0.1, 0.03)
    # a pose's IMU roll/pitch: in degrees, and both of them
    pose = {"reflector_tcs": [1000.0, 0.0, 500.0], "yaw_deg": 10.0}
    for extra, loc, words in (({"imu_roll_deg": 30.0, "imu_pitch_deg": 0.0}, ["robot_pose", "imu_roll_deg"], "radians?"),
                              ({"imu_roll_deg": 0.1}, ["robot_pose"], "give both imu_roll_deg and imu_pitch_deg")):
        r = client.post("/api/sessions/1/captures", json={"image_id": 1, "camera": "robot", "plate": "P1",
                                                          "robot_pose": {**pose, **extra}})
        assert r.status_code == 422, r.text
        err = r.json()["detail"][0]
        assert err["loc"] == ["body", *loc] and words in err["msg"], err
    # a bundle that states them: the import keeps them and the run uses them
    folder = tmp_path / "tilt"
    shutil.copytree(bundles[0], folder)
    doc = json.loads((folder / "session.json").read_text())
    doc["robot"].update(name="AMR-imu", floor_tilt_sigma_deg=0.08, imu_tilt_sigma_deg=0.03)
    for c in doc["captures"]:
        c["robot_pose"].update(imu_roll_deg=0.01, imu_pitch_deg=-0.02)
    (folder / "session.json").write_text(json.dumps(doc))
    r = post_bundle(client, folder)
    assert r.status_code == 201, r.text
    robot = client.get(f"/api/robots/{r.json()['robot_id']}").json()
    assert (robot["floor_tilt_sigma_deg"], robot["imu_tilt_sigma_deg"]) == (0.08, 0.03)
    res = run(client, r.json()["session_id"])
    inputs = res["adjusted"]["uncertainty_inputs"]
    assert inputs["floor_tilt_sigma_deg"] == {"value": 0.08, "source": "bundle"}
    assert inputs["imu_tilt_sigma_deg"] == {"value": 0.03, "source": "bundle", "used": True}
