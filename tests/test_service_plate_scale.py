"""Print scales through the service: an imported bundle's measured ``plate_scale`` and
``settings.plate_scale`` reach the run; the result carries ``adjusted.plate_scale`` and the
``plates.print_scale`` check. Against a real uvicorn server and SQLite file."""

from __future__ import annotations

import json
import shutil

import pytest
from support.service import (
    import_and_run,
    server_fixture,
    simulated,
    wait_job,
    zip_folder,
)

pytestmark = pytest.mark.timeout(300)


server = server_fixture("svc-scale")


def test_measured_scale_and_setting_reach_the_run(client, tmp_path):
    out = tmp_path / "b"
    shutil.copytree(simulated("A", 1, 0.25, 3, 10), out)
    doc = json.loads((out / "session.json").read_text())
    doc["plate_scale"] = {"P1": {"factor": 1.0021, "sigma": 0.0002}}
    doc["settings"] = {"plate_scale": "estimate"}
    (out / "session.json").write_text(json.dumps(doc))
    sid, result = import_and_run(client, zip_folder(out))
    ps = result["adjusted"]["plate_scale"]
    assert set(ps) == {"P0", "P1", "P2"}
    assert ps["P1"]["source"] == "measured" and ps["P1"]["prior"] == 1.0021 and ps["P1"]["prior_sigma"] == 0.0002
    assert result["adjusted"]["settings"]["plate_scale"] == "estimate"
    assert [c["id"] for c in result["checks"]].count("plates.print_scale") >= 1
    # a revision keeps both blocks
    rev = client.post(f"/api/sessions/{sid}/revisions").json()["id"]
    job = client.post(f"/api/sessions/{rev}/run").json()["job_id"]
    assert wait_job(client, job)["state"] == "succeeded"
    r2 = client.get(f"/api/sessions/{rev}/result").json()
    assert r2["adjusted"]["plate_scale"]["P1"]["source"] == "measured"


def test_bad_measured_scale_is_refused_with_its_field(client, tmp_path):
    out = tmp_path / "b"
    shutil.copytree(simulated("A", 1, 0.25, 3, 10), out)
    doc = json.loads((out / "session.json").read_text())
    doc["plate_scale"] = {"P1": {"factor": 100.21, "sigma": 0.0002}}  # a percentage
    (out / "session.json").write_text(json.dumps(doc))
    r = client.post("/api/bundles", files={"file": ("bundle.zip", zip_folder(out, only_bundle=False), "application/zip")})
    assert r.status_code == 422, r.text
    assert "plate_scale.P1.factor" in r.text and "0.9963" in r.text
