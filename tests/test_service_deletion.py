"""``chaincal delete-session`` and ``chaincal prune-images`` on a real store beside a real server:
what may be deleted is deleted with the images only it used, a finalised session or one in a
study is refused naming why, nothing is deleted when one id is refused, a result stays
reproducible from its job's image snapshot, and each deletion leaves an audit row."""

from __future__ import annotations

import json

import pytest
from support.service import (cli, import_and_run, server_fixture, simulated, store_scalar, wait_job,
                                  zip_folder)

pytestmark = pytest.mark.timeout(600)

server = server_fixture("deletion")


def _count(data, table: str) -> int:
    return int(store_scalar(data, f"SELECT count(*) FROM {table}"))


def _images_of(c, sid: int) -> set[int]:
    """Ids of the images a session's captures and shots show (independent of the store code)."""
    d = c.get(f"/api/sessions/{sid}").json()
    return {cap["image_id"] for cap in d["captures"]}


@pytest.fixture(scope="module")
def sessions(server):
    a = zip_folder(simulated("A", 1, scale=0.25, captures=2, shots=0))
    b = zip_folder(simulated("A", 2, scale=0.25, captures=2, shots=0))
    with server.client() as c:
        final, _ = import_and_run(c, a)
        assert c.post(f"/api/sessions/{final}/finalise", json={"note": "accepted"}).status_code == 200
        ran, _ = import_and_run(c, b)          # computed, not finalised
        draft = c.post("/api/bundles", files={"file": ("b.zip", b, "application/zip")}).json()["session_id"]
    return final, ran, draft


def test_a_finalised_session_is_refused_and_nothing_is_deleted(server, sessions):
    final, ran, _ = sessions
    n = _count(server.data, "calibration_sessions")
    r = cli(server.data, "delete-session", str(ran), str(final), "--reason", "cleanup")
    assert r.returncode == 2, r.stdout + r.stderr
    assert f"session {final}: it is finalised" in r.stderr and "never deleted" in r.stderr
    assert "Traceback" not in r.stderr
    assert _count(server.data, "calibration_sessions") == n
    with server.client() as c:
        assert c.get(f"/api/sessions/{ran}").status_code == 200


def test_unknown_id_and_missing_reason_are_refused_by_name(server, sessions):
    _, ran, _ = sessions
    r = cli(server.data, "delete-session", str(ran), "987654", "--reason", "x")
    assert r.returncode == 2 and "session 987654 does not exist" in r.stderr
    r = cli(server.data, "delete-session", str(ran))
    assert r.returncode == 2 and "--reason" in r.stderr
    r = cli(server.data, "delete-session", str(ran), "--reason", "  ")
    assert r.returncode == 2 and "give the reason" in r.stderr


def test_a_session_in_a_study_is_refused(server, sessions):
    _, ran, _ = sessions
    with server.client() as c:
        r = c.post("/api/studies", json={"name": "keep me", "groups": [{"name": "g", "members": [{"session_id": ran}]}]})
        assert r.status_code == 201, r.text
        study = r.json()["id"]
        out = cli(server.data, "delete-session", str(ran), "--reason", "x")
        assert out.returncode == 2 and f"it is in study {study} ('keep me')" in out.stderr
        assert c.delete(f"/api/studies/{study}").status_code == 204


def test_dry_run_deletes_nothing_and_a_draft_goes_with_its_own_images(server, sessions):
    final, ran, draft = sessions
    with server.client() as c:
        kept_images = _images_of(c, final)
        ran_images = _images_of(c, ran)
        assert ran_images == _images_of(c, draft)  # the same bundle: shared images, stored once
    before = _count(server.data, "images")
    r = cli(server.data, "delete-session", str(draft), "--reason", "duplicate import", "--dry-run")
    assert r.returncode == 0 and "would delete session(s)" in r.stdout, r.stdout + r.stderr
    assert _count(server.data, "images") == before
    r = cli(server.data, "delete-session", str(draft), "--reason", "duplicate import")
    assert r.returncode == 0, r.stderr
    # its capture images are still those of the computed session: none deleted
    assert "and 0 image(s)" in r.stdout and _count(server.data, "images") == before
    with server.client() as c:
        assert c.get(f"/api/sessions/{draft}").status_code == 404
    # the computed session goes with its results and the capture images no other session shows
    n_results = int(store_scalar(server.data, "SELECT count(*) FROM results WHERE session_id = :s", s=ran))
    assert n_results >= 1
    r = cli(server.data, "delete-session", str(ran), "--reason", "trial on the wrong object")
    assert r.returncode == 0, r.stderr
    only_ran = ran_images - kept_images
    assert f"with {n_results} result(s) and {len(only_ran)} image(s)" in r.stdout
    assert _count(server.data, "images") == before - len(only_ran)
    assert int(store_scalar(server.data, "SELECT count(*) FROM results WHERE session_id = :s", s=ran)) == 0
    with server.client() as c:
        for i in only_ran:
            assert c.get(f"/api/images/{i}").status_code == 404
        for i in kept_images:
            assert c.get(f"/api/images/{i}").status_code == 200
        assert c.get(f"/api/sessions/{final}/downloads/transforms-opencv").status_code == 200
        assert c.get(f"/api/sessions/{final}/bundle").status_code == 200  # every image it shows is there
    rows = [json.loads(d) if isinstance(d, str) else d for d in [store_scalar(
        server.data, "SELECT detail FROM audit_events WHERE action = 'delete-session' AND session_id = :s", s=ran)]]
    assert rows[0]["reason"] == "trial on the wrong object" and rows[0]["results"] == n_results
    assert cli(server.data, "check").returncode == 0


def test_prune_keeps_fresh_uploads_and_images_a_result_was_computed_from(server, sessions):
    import cv2
    import numpy as np

    final, _, _ = sessions
    png = cv2.imencode(".png", np.full((40, 60), 7, np.uint8))[1].tobytes()
    with server.client() as c:
        loose = c.post("/api/images", files={"file": ("loose.png", png, "image/png")}).json()["id"]
        # a computed session whose capture is removed after its run: the image stays with the result
        folder = simulated("B", 3, scale=0.25, captures=2, shots=0)
        sid, _ = import_and_run(c, zip_folder(folder))
        cap = c.get(f"/api/sessions/{sid}").json()["captures"][1]
        r = c.delete(f"/api/sessions/{sid}/captures/1?expected_id={cap['id']}")
        assert r.status_code == 204, r.text
    r = cli(server.data, "prune-images")
    assert r.returncode == 0 and "deleted 0 image(s)" in r.stdout, r.stdout + r.stderr
    r = cli(server.data, "prune-images", "--older-than", "0", "--dry-run")
    assert r.returncode == 0 and "would delete 1 image(s)" in r.stdout, r.stdout
    r = cli(server.data, "prune-images", "--older-than", "0")
    assert r.returncode == 0 and "deleted 1 image(s)" in r.stdout, r.stdout
    with server.client() as c:
        assert c.get(f"/api/images/{loose}").status_code == 404
        assert c.get(f"/api/images/{cap['image_id']}").status_code == 200
        res = c.get(f"/api/sessions/{sid}/results").json()[0]["id"]
        job = c.post(f"/api/sessions/{sid}/run").json()
        wait_job(c, job["job_id"])
        assert c.get(f"/api/results/{res}").status_code == 200
    r = cli(server.data, "prune-images", "--older-than", "-1")
    assert r.returncode == 2 and "--older-than -1: give hours >= 0" in r.stderr
    assert cli(server.data, "check").returncode == 0
