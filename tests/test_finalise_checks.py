"""Finalising needs the checks: a result with failing checks is finalised only with an
``override_reason``, which the sign-off record, the audit trail, the result download and the
report carry. Against a real uvicorn server and SQLite file."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess

import pytest
from support.service import import_and_run, server_fixture, simulated, zip_folder

pytestmark = pytest.mark.timeout(300)


server = server_fixture("svc-final")


@pytest.fixture(scope="module")
def clean_folder():
    return simulated("A", 1, 0.25, 3, 10)  # the bundle of test_service_api (rendered once per run)


@pytest.fixture(scope="module")
def metres_folder(clean_folder, tmp_path_factory):
    """The clean bundle with the robot reflector reading typed in metres (the issue's first slip)."""
    out = tmp_path_factory.mktemp("metres") / "bundle"
    shutil.copytree(clean_folder, out)
    doc = json.loads((out / "session.json").read_text())
    rp = doc["captures"][0]["robot_pose"]
    rp["reflector_tcs"] = [v / 1000 for v in rp["reflector_tcs"]]
    (out / "session.json").write_text(json.dumps(doc))
    return out


def _page1(client, sid) -> str:
    pdf = client.get(f"/api/sessions/{sid}/downloads/report", timeout=600)  # the report detects every image
    assert pdf.status_code == 200, pdf.text
    out = subprocess.run(["pdftotext", "-layout", "-f", "1", "-l", "1", "-", "-"], input=pdf.content,
                         capture_output=True, check=True).stdout.decode()
    return " ".join(out.split())


def test_clean_result_finalises_without_reason(client, clean_folder):
    sid, result = import_and_run(client, zip_folder(clean_folder))
    assert result["solution"] == "adjusted" and result["sequential"]["H_ccs_rcs"]
    assert result["checks"] and not [c for c in result["checks"] if c["status"] == "fail"]
    rid = result_id(client, sid)
    # page 1 of a report printed before the sign-off: the ids, the hash of the document, not finalised
    doc = client.get(f"/api/results/{rid}/downloads/result").json()
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    sha = hashlib.sha256(text.encode()).hexdigest()
    page = _page1(client, sid)
    assert f"session id {sid} result id {rid} result document sha256 {sha}" in page, page[:800]
    assert "finalisation NOT FINALISED" in page and "reviewer" not in page
    assert "operator (ran the calibration) local user (no accounts set up)" in page
    r = client.post(f"/api/sessions/{sid}/finalise", json={})
    assert r.status_code == 200, r.text
    fin = r.json()["finalised"]
    assert fin["override_reason"] is None
    # ... and after it: when, who ran it, who signed it, no override; the same document hash
    page = _page1(client, sid)
    assert f"result document sha256 {sha}" in page and "NOT FINALISED" not in page
    assert re.search(r"finalisation FINALISED at " + re.escape(fin["finalised_at"][:19]), page), page[:900]
    assert "reviewer (signed off) local user (no accounts set up)" in page
    assert "override reason none (no failing check overridden)" in page


def test_failing_checks_need_an_override_reason(client, metres_folder):
    sid, result = import_and_run(client, zip_folder(metres_folder))
    bad = [c for c in result["checks"] if c["status"] == "fail"]
    lever = [c for c in bad if c["id"] == "robot.lever_arm"]
    assert lever and lever[0]["field"] == "captures[0].robot_pose.reflector_tcs"
    assert "metres" in lever[0]["message"] and lever[0]["value"] > lever[0]["limit"] == 2500

    for body in ({}, {"override_reason": "   "}, {"note": "looks fine"}, {"override_reason": " \u200b "},
                 {"override_reason": "\u2060\ufeff\u00a0\t\u200d"}):  # invisible characters only
        r = client.post(f"/api/sessions/{sid}/finalise", json=body)
        assert r.status_code == 409, r.text
        d = r.json()["detail"]
        assert d["field"] == "override_reason" and d["result_id"] == result_id(client, sid)
        assert {c["id"] for c in d["checks"]} == {c["id"] for c in bad}
        assert "robot.lever_arm" in d["message"] and "override_reason" in d["message"]
    assert client.get(f"/api/sessions/{sid}").json()["state"] != "finalised"  # nothing stored

    reason = "reflector reading re-checked by hand: the tracker log shows metres, result used for a dry run"
    r = client.post(f"/api/sessions/{sid}/finalise", json={"override_reason": reason, "note": "dry run"})
    assert r.status_code == 200, r.text
    fin = r.json()["finalised"]
    assert fin["override_reason"] == reason and fin["note"] == "dry run"
    assert r.json()["state"] == "finalised"

    trail = client.get(f"/api/sessions/{sid}/audit").json()
    sign = [e for e in trail if e["source"] == "finalisation"]
    assert len(sign) == 1 and sign[0]["detail"]["override_reason"] == reason and reason in sign[0]["action"]

    doc = client.get(f"/api/sessions/{sid}/downloads/result").json()
    assert doc["finalisation"]["override_reason"] == reason
    pdf = client.get(f"/api/sessions/{sid}/downloads/report")
    assert pdf.status_code == 200
    text = subprocess.run(["pdftotext", "-layout", "-", "-"], input=pdf.content, capture_output=True).stdout.decode()
    assert "overridden" in text and "tracker log shows metres" in " ".join(text.split())
    assert "robot.lever_arm" in text


def result_id(client, sid) -> int:
    return client.get(f"/api/sessions/{sid}").json()["latest_result_id"]


def test_older_results_default(client, clean_folder):
    """A stored document of before the contract reads as sequential, no checks, no sigma."""
    from chaincal.exports import solution_info

    old = {"format": "chaincal-result/1", "H_ccs_rcs": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}
    info = solution_info(old)
    assert info["solution"] == "sequential" and info["solution_sigma"] is None
    from chaincal.service.schemas import ResultDocument

    d = ResultDocument.model_validate({**old, "H_rcs_ccs": old["H_ccs_rcs"]}).model_dump()
    assert d["solution"] == "sequential" and d["checks"] == [] and d["solution_sigma"] is None


def test_bundle_settings_reach_the_service_run(client, clean_folder, tmp_path):
    """An imported bundle's settings block (solution, robot size) is used by the service's runs."""
    out = tmp_path / "b"
    shutil.copytree(clean_folder, out)
    doc = json.loads((out / "session.json").read_text())
    doc["settings"] = {"solution": "sequential", "robot_size_mm": 300}
    (out / "session.json").write_text(json.dumps(doc))
    sid, result = import_and_run(client, zip_folder(out))
    assert result["solution"] == "sequential" and "settings.solution" in result["solution_reason"]
    lever = [c for c in result["checks"] if c["id"] == "robot.lever_arm"]
    assert lever and all(c["limit"] == 300 for c in lever)
    assert all(c["status"] == "fail" for c in lever)  # the camera is ~600 mm from the reflector
    # a revision keeps the settings
    rev = client.post(f"/api/sessions/{sid}/revisions").json()["id"]
    job = client.post(f"/api/sessions/{rev}/run").json()["job_id"]
    from support.service import wait_job

    assert wait_job(client, job)["state"] == "succeeded"
    assert client.get(f"/api/sessions/{rev}/result").json()["solution"] == "sequential"
