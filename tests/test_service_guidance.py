"""``GET /api/sessions/{id}/next-best`` and the guidance target against a real uvicorn process:
the answer is the core's on the same result, the target falls back session -> robot -> default,
changes are stored and audited, bad input is refused naming the field."""

from __future__ import annotations

import numpy as np
import pytest
from support.service import import_and_run, server_fixture, simulated, zip_folder

pytestmark = pytest.mark.timeout(400)

server = server_fixture("guidance")


@pytest.fixture(scope="module")
def computed(server):
    folder = simulated("A", 1, scale=0.4, captures=1, shots=0, images_per_link=1)
    with server.client() as c:
        r = c.post("/api/bundles", files={"file": ("bundle.zip", zip_folder(folder), "application/zip")})
        assert r.status_code == 201, r.text
        fresh = r.json()["session_id"]
        sid, res = import_and_run(c, zip_folder(folder))
    return folder, fresh, sid, res


def test_no_result_yet_is_404_naming_the_run(server, computed):
    _, fresh, _, _ = computed
    with server.client() as c:
        r = c.get(f"/api/sessions/{fresh}/next-best")
        assert r.status_code == 404
        assert f"POST /api/sessions/{fresh}/run" in r.json()["detail"]["message"]
        assert c.get("/api/sessions/999999/next-best").status_code == 404


def test_answer_is_the_cores(server, computed):
    from chaincal.bundle import load_bundle
    from chaincal.guidance import next_best

    folder, _, sid, res = computed
    with server.client() as c:
        r = c.get(f"/api/sessions/{sid}/next-best")
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["target"] == {"translation_mm": 1.0, "rotation_deg": 0.05, "source": "default"}
    sg = res["adjusted"]["sigmas"]["H_ccs_rcs"]
    assert out["current"]["translation_mm"] == pytest.approx(float(np.linalg.norm(sg["translation_mm"])), rel=1e-6)
    assert out["pending"] == {"chain_images": 0, "captures": 0}
    core = next_best(load_bundle(folder).bundle, res)
    assert out["n_offered"] == core["n_offered"]
    top, ctop = out["candidates"][0], core["candidates"][0]
    assert (top["kind"], top["instruction"]) == (ctop["kind"], ctop["instruction"])
    assert top["predicted_sigma"]["translation_mm"] == pytest.approx(ctop["predicted_sigma"]["translation_mm"], rel=1e-6)
    assert top["predicted_sigma"]["translation_mm"] < out["current"]["translation_mm"]
    assert {c["kind"] for c in out["candidates"]} == {"chain_image", "capture"}
    for cand in out["candidates"]:
        if cand["kind"] == "chain_image":
            assert len(cand["H_plate_camera"]) == 4 and cand["link"] and cand["plate"]
        else:
            assert len(cand["robot_pose"]["reflector_tcs"]) == 3


def test_target_session_robot_default_stored_and_audited(server, computed):
    _, _, sid, res = computed
    with server.client() as c:
        robot = c.get(f"/api/sessions/{sid}").json()["robot_detail"]["id"]
        # A robot target twice the delivered sigma (which holds the systematic terms) is reached.
        sg = res["adjusted"]["sigmas"]["H_ccs_rcs"]
        loose = {"translation_mm": round(2 * float(np.linalg.norm(sg["translation_mm"])), 1),
                 "rotation_deg": round(2 * float(np.linalg.norm(sg["rotation_deg"])), 2)}
        r = c.put(f"/api/robots/{robot}/target", json=loose)
        assert r.status_code == 200 and r.json()["source"] == "robot"
        out = c.get(f"/api/sessions/{sid}/next-best").json()
        assert out["target"] == {**loose, "source": "robot"}
        assert out["current"]["reached"] is True
        r = c.put(f"/api/sessions/{sid}/target", json={"translation_mm": 0.2, "rotation_deg": 0.01})
        assert r.json() == {"translation_mm": 0.2, "rotation_deg": 0.01, "source": "session"}
        out = c.get(f"/api/sessions/{sid}/next-best").json()
        assert out["target"]["source"] == "session" and out["current"]["reached"] is False
        assert c.delete(f"/api/sessions/{sid}/target").json()["source"] == "robot"
        assert c.delete(f"/api/robots/{robot}/target").json()["source"] == "default"
        assert c.get(f"/api/sessions/{sid}/next-best").json()["target"]["source"] == "default"
        trail = c.get(f"/api/sessions/{sid}/audit").json()
        words = [e["what"] for e in (trail["events"] if isinstance(trail, dict) else trail)]
        assert "guidance target of the session set to 0.2 mm / 0.01°" in words
        assert "guidance target of the session cleared" in words


@pytest.mark.parametrize("body, field", [({"translation_mm": -1, "rotation_deg": 0.05}, "translation_mm"),
                                         ({"translation_mm": 1.0}, "rotation_deg"),
                                         ({"translation_mm": 1.0, "rotation_deg": 0.05, "x": 1}, "x")])
def test_bad_target_is_422_naming_the_field(server, computed, body, field):
    _, _, sid, _ = computed
    with server.client() as c:
        r = c.put(f"/api/sessions/{sid}/target", json=body)
        assert r.status_code == 422
        assert field in r.text
        assert c.get(f"/api/sessions/{sid}/next-best").json()["target"]["source"] == "default"
        assert c.put("/api/robots/999999/target", json={"translation_mm": 1, "rotation_deg": 0.1}).status_code == 404


@pytest.mark.skipif(__import__("shutil").which("pdftotext") is None, reason="poppler-utils not installed")
def test_report_has_the_sigma_after_each_result(server, computed, tmp_path):
    import subprocess

    from chaincal.report_guidance import sigma_history

    _, _, sid, res = computed
    with server.client() as c:
        ids = [r["id"] for r in c.get(f"/api/sessions/{sid}/results").json()]
        r = c.get(f"/api/sessions/{sid}/downloads/report")
    assert r.status_code == 200, r.text
    (tmp_path / "r.pdf").write_bytes(r.content)
    text = subprocess.run(["pdftotext", "-layout", str(tmp_path / "r.pdf"), "-"], capture_output=True,
                          text=True, check=True).stdout
    assert "Precision target: the sigma after each added observation" in text
    row = sigma_history([(ids[-1], res)])[0]
    assert f"{row['translation_mm']:.3f}" in text and f"{row['rotation_deg']:.4f}" in text
    assert row["chain_images"] == 2 and row["captures"] == 1
    assert ("target was first met" in text) == (row["translation_mm"] <= 1.0 and row["rotation_deg"] <= 0.05)


def test_sigma_history_rows_say_what_was_added():
    from chaincal.report_guidance import guidance_section, sigma_history

    def doc(n_chain, n_cap, t, r):
        return {"calibration_object": {"links": [{}] * n_chain}, "captures": [{}] * n_cap,
                "adjusted": {"sigmas": {"H_ccs_rcs": {"translation_mm": [t, 0, 0], "rotation_deg": [r, 0, 0]}}}}

    h = sigma_history([(1, doc(2, 1, 1.9, 0.07)), (2, doc(2, 2, 0.7, 0.03)), (3, {"captures": []})])
    assert [x["translation_mm"] for x in h] == [1.9, 0.7, None]

    class W:
        def __init__(self):
            self.out = []

        def heading(self, s, level=1):
            self.out.append(s)

        def para(self, s, **k):
            self.out.append(s)

        def table(self, header, rows, align=None):
            self.out.extend(" | ".join(r) for r in rows)

    w = W()
    guidance_section(w, h[:2], {"translation_mm": 1.0, "rotation_deg": 0.05, "source": "default"})
    assert "1 | start | 2 / 1 | 1.900 | 0.0700 | no" in w.out
    assert "2 | +1 capture(s) | 2 / 2 | 0.700 | 0.0300 | yes" in w.out
    assert w.out[-1] == "The target was first met by result 2 with 2 chain image(s) and 2 capture(s)."
