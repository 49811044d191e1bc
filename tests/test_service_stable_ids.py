"""Items addressed by stable ids against a real uvicorn process, on SQLite and PostgreSQL: a
refused chain-image replacement leaves the stored image; an edit or removal of a list that changed
since it was read is answered 409 and touches nothing; concurrent removals of one item remove one
item, answer 204 once, and leave one audit row."""

from __future__ import annotations

import concurrent.futures as cf
import io

import numpy as np
import pytest
from PIL import Image
from support.service import server_fixture, simulated, zip_folder

pytestmark = pytest.mark.timeout(300)

server = server_fixture("svc-ids")


@pytest.fixture(scope="module")
def bundle():
    return zip_folder(simulated("A", 1, 0.25, 3, 2))


def _import(client, bundle) -> int:
    r = client.post("/api/bundles", files={"file": ("b.zip", bundle, "application/zip")})
    assert r.status_code == 201, r.text
    return r.json()["session_id"]


def _png(w: int, h: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.random.default_rng(w).integers(0, 255, (h, w), dtype=np.uint8)).save(buf, "PNG")
    return buf.getvalue()


def test_items_carry_stable_ids(client, bundle):
    d = client.get(f"/api/sessions/{_import(client, bundle)}").json()
    ids = [c["id"] for c in d["captures"]] + [c["id"] for c in d["object"]["chain"]] + \
        [s["id"] for s in d["evaluation"]["shots"]]
    assert len(set(ids[:3])) == 3 and all(isinstance(i, int) for i in ids)


def test_refused_replacement_leaves_the_stored_chain_image(client, bundle):
    sid = _import(client, bundle)
    before = client.get(f"/api/sessions/{sid}").json()["object"]["chain"]
    link = before[0]
    cam = client.get(f"/api/sessions/{sid}").json()["cameras"][link["camera"]]["spec"]
    wrong = client.post("/api/images", files={"file": ("w.png", _png(cam["width"] + 48, cam["height"]), "image/png")})
    assert wrong.status_code == 201, wrong.text
    body = {"image_id": wrong.json()["id"], "camera": link["camera"], "plates": link["plates"],
            "replaces": link["id"]}
    for _ in range(2):  # twice, as an operator would retry
        r = client.post(f"/api/sessions/{sid}/chain", json=body)
        assert r.status_code == 422 and "px but camera" in r.json()["detail"]["message"], r.text
    assert client.get(f"/api/sessions/{sid}").json()["object"]["chain"] == before
    # A replacement of the right size takes the old one's place, in one request.
    same = client.post(f"/api/sessions/{sid}/chain", json={**body, "image_id": before[1]["image_id"],
                                                            "filename": "chain/new.png"})
    assert same.status_code == 201, same.text
    after = client.get(f"/api/sessions/{sid}").json()["object"]["chain"]
    assert len(after) == len(before) and after[0]["id"] == same.json()["id"] != link["id"]
    assert after[0]["filename"] == "chain/new.png" and after[0]["index"] == 0
    assert [a["id"] for a in after[1:]] == [b["id"] for b in before[1:]]
    # Replacing the old one again: it is gone; 409 and nothing changes.
    r = client.post(f"/api/sessions/{sid}/chain", json=body | {"image_id": before[1]["image_id"]})
    assert r.status_code == 409 and r.json()["detail"]["field"] == "replaces", r.text
    assert client.get(f"/api/sessions/{sid}").json()["object"]["chain"] == after


def test_stale_edits_and_removals_are_refused(client, bundle):
    sid = _import(client, bundle)
    d = client.get(f"/api/sessions/{sid}").json()
    caps = d["captures"]
    # Tablet B removes capture 1 (by its id).
    assert client.delete(f"/api/sessions/{sid}/captures/0", params={"expected_id": caps[0]["id"]}).status_code == 204
    # Tablet A, still showing the old list, edits and removes "capture 2" at index 1.
    pose = {"reflector_tcs": [1.0, 2.0, 3.0], "yaw_deg": 4.0}
    r = client.patch(f"/api/sessions/{sid}/captures/1", params={"expected_id": caps[1]["id"]},
                     json={"robot_pose": pose})
    assert r.status_code == 409 and "is now number 1" in r.json()["detail"]["message"], r.text
    r = client.delete(f"/api/sessions/{sid}/captures/1", params={"expected_id": caps[1]["id"]})
    assert r.status_code == 409 and r.json()["detail"]["field"] == "expected_id"
    # Removing the one B removed already: 409, nothing else goes.
    r = client.delete(f"/api/sessions/{sid}/captures/0", params={"expected_id": caps[0]["id"]})
    assert r.status_code == 409 and "no longer stored" in r.json()["detail"]["message"]
    now = client.get(f"/api/sessions/{sid}").json()["captures"]
    assert [c["id"] for c in now] == [caps[1]["id"], caps[2]["id"]]
    assert [c["robot_pose"] for c in now] == [caps[1]["robot_pose"], caps[2]["robot_pose"]]
    # Shots and chain images alike.
    shots = d["evaluation"]["shots"]
    assert client.delete(f"/api/sessions/{sid}/evaluation/shots/0", params={"expected_id": shots[0]["id"]}).status_code == 204
    r = client.patch(f"/api/sessions/{sid}/evaluation/shots/1", params={"expected_id": shots[1]["id"]},
                     json={"point_px": [1.0, 2.0]})
    assert r.status_code == 409
    chain = d["object"]["chain"]
    r = client.delete(f"/api/sessions/{sid}/chain/0", params={"expected_id": chain[-1]["id"] + 10_000})
    assert r.status_code == 409
    assert len(client.get(f"/api/sessions/{sid}").json()["object"]["chain"]) == len(chain)
    # A nest reading entered again since it was read: its removal with the old id is refused.
    nest = d["object"]["tracker_nests"][0]
    again = client.post(f"/api/sessions/{sid}/tracker/nests", json={"readings": [
        {"point_name": nest["point_name"], "value": nest["value"], "units": nest["units"]}]})
    assert again.status_code == 201
    r = client.delete(f"/api/sessions/{sid}/tracker/nests/{nest['point_name']}", params={"expected_id": nest["id"]})
    assert r.status_code == 409 and "entered again" in r.json()["detail"]["message"]
    r = client.delete(f"/api/sessions/{sid}/tracker/nests/{nest['point_name']}",
                      params={"expected_id": again.json()[0]["id"]})
    assert r.status_code == 204


def test_concurrent_removals_of_one_item(server, client, bundle):
    sid = _import(client, bundle)
    cap = client.get(f"/api/sessions/{sid}").json()["captures"][0]

    def delete(_):
        with server.client() as c:
            return c.delete(f"/api/sessions/{sid}/captures/0", params={"expected_id": cap["id"]}).status_code

    with cf.ThreadPoolExecutor(4) as pool:
        codes = sorted(pool.map(delete, range(4)))
    assert codes == [204, 409, 409, 409]
    assert len(client.get(f"/api/sessions/{sid}").json()["captures"]) == 2
    trail = client.get(f"/api/sessions/{sid}/audit").json()
    removals = [e for e in trail if e.get("method") == "DELETE" and "/captures/" in (e.get("path") or "")]
    assert len(removals) == 1, removals


def test_concurrent_positional_removals_are_the_same_on_both_stores(server, client, bundle):
    """Without an expected id each request removes the item at its index: three requests remove
    three captures, with three audit rows, on SQLite and on PostgreSQL alike."""
    sid = _import(client, bundle)

    def delete(_):
        with server.client() as c:
            return c.delete(f"/api/sessions/{sid}/captures/0").status_code

    with cf.ThreadPoolExecutor(3) as pool:
        codes = sorted(pool.map(delete, range(3)))
    assert codes == [204, 204, 204]
    assert client.get(f"/api/sessions/{sid}").json()["captures"] == []
    trail = client.get(f"/api/sessions/{sid}/audit").json()
    assert len([e for e in trail if e.get("method") == "DELETE"]) == 3


def test_finalising_a_result_of_other_inputs_is_refused(client, bundle):
    """Compute, then correct a capture's yaw and remove a capture: the session says what changed
    since the run, finalising answers 409 naming it and stores nothing; after a new run it is
    accepted. A fresh result (no edit since) has no changes and finalises."""
    from support.service import wait_job

    sid = _import(client, bundle)
    assert wait_job(client, client.post(f"/api/sessions/{sid}/run").json()["job_id"])["state"] == "succeeded"
    d = client.get(f"/api/sessions/{sid}").json()
    assert d["stale_inputs"] == []
    cap = d["captures"][1]
    pose = dict(cap["robot_pose"])
    pose["yaw_deg"] += 2.0
    pose = {k: v for k, v in pose.items() if v is not None}
    assert client.patch(f"/api/sessions/{sid}/captures/1", params={"expected_id": cap["id"]},
                        json={"robot_pose": pose}).status_code == 200
    assert client.delete(f"/api/sessions/{sid}/captures/2").status_code == 204
    stale = client.get(f"/api/sessions/{sid}").json()["stale_inputs"]
    assert stale[0] == "captures: 3 then, 2 now" and any("captures 2 (" in c and "robot_pose" in c for c in stale), stale
    r = client.post(f"/api/sessions/{sid}/finalise", json={"note": "ok"})
    assert r.status_code == 409, r.text
    det = r.json()["detail"]
    assert det["field"] == "result_id" and det["changes"] == stale
    assert "was computed from other inputs" in det["message"] and "captures: 3 then, 2 now" in det["message"]
    assert client.get(f"/api/sessions/{sid}").json()["finalised"] is None
    assert wait_job(client, client.post(f"/api/sessions/{sid}/run").json()["job_id"])["state"] == "succeeded"
    assert client.get(f"/api/sessions/{sid}").json()["stale_inputs"] == []
    r = client.post(f"/api/sessions/{sid}/finalise", json={"note": "ok", "override_reason": "test data"})
    assert r.status_code == 200, r.text


def test_reusing_an_object_with_the_same_camera_from_another_source_runs(client, bundle):
    """A new calibration reusing an object, with cameras of the same model, size, K and
    distortion but another ``source``, is complete (only what matters is compared); a camera of
    other intrinsics under the object's camera name is still named."""
    d = client.get(f"/api/sessions/{_import(client, bundle)}").json()
    cams = {k: {**c["spec"], "source": "typed again on the tablet"} for k, c in d["cameras"].items()}
    body = {"name": "reuse", "robot": {"reflector_rcs": d["robot_detail"]["reflector_rcs"]},
            "object_id": d["object_id"], "cameras": cams}
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    missing = [m["field"] for m in r.json()["completeness"]["missing"]]
    assert not [f for f in missing if f.startswith("cameras.")], missing
    other = {**cams["aux"], "K": [[cams["aux"]["K"][0][0] + 5, 0, cams["aux"]["K"][0][2]],
                                  cams["aux"]["K"][1], cams["aux"]["K"][2]]}
    r = client.post("/api/sessions", json={**body, "cameras": {**cams, "aux": other}})
    assert r.status_code == 201
    missing = [m for m in r.json()["completeness"]["missing"] if m["field"] == "cameras.aux"]
    assert missing and "rename one of them" in missing[0]["message"]
