"""PDF reports render (pdftoppm) and contain their tables (pdftotext).

The calibration report gives on page 1 the solution, its sigma per axis and the checks with
their status; lengths in mm throughout; per-image pages with detected corners and residuals
(recomputed here from the images and compared with the pipeline's RMS); the registration per
nest; e_perp against distance.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from chaincal.report import calibration_report, study_report
from chaincal.report_figures import PLATE_COLOURS, image_residuals, plate_colour

from support.studies import make_study, simulated_study_inputs

OUT = Path("test-output/report")
pytestmark = pytest.mark.skipif(shutil.which("pdftoppm") is None or shutil.which("pdftotext") is None,
                                reason="poppler-utils (pdftoppm, pdftotext) not installed")
CHECKS = [{"id": "registration.max", "status": "pass", "message": "nest residuals within the tolerance",
           "field": "registration.max_mm", "value": 0.0132, "limit": 0.5, "unit": "mm"},
          {"id": "capture.rms", "status": "warn", "message": "capture RMS above 0.1 px",
           "field": "captures[0].rms_px", "value": 0.145, "limit": 0.1, "unit": "px"},
          {"id": "chain.length", "status": "fail", "message": "chain longer than planned",
           "field": "calibration_object.n_links", "value": 2, "limit": 1, "unit": ""},
          {"id": "plate.corners", "status": "pass", "message": "few corners", "field": None, "value": 6.0,
           "limit": 6, "unit": "corners"},
          {"id": "tracker.range", "status": "pass", "message": "far", "field": "tracker.range_mm",
           "value": 160000.0, "limit": 160000.0, "unit": "mm"}]


def _render(pdf: bytes, stem: str, dpi: int = 60) -> tuple[str, list[Path], str]:
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.glob(f"{stem}*"):
        old.unlink()
    path = OUT / f"{stem}.pdf"
    path.write_bytes(pdf)
    subprocess.run(["pdftoppm", "-png", "-r", str(dpi), str(path), str(OUT / stem)], check=True, timeout=120)
    pages = sorted(OUT.glob(f"{stem}-*.png"))

    def text(*a):
        return subprocess.run(["pdftotext", "-layout", *a, str(path), "-"], check=True, capture_output=True,
                              text=True, timeout=60).stdout

    print(f"\nreport pages: {OUT.resolve()} ({len(pages)} pages of {stem})")
    return text(), pages, text("-f", "1", "-l", "1")


@pytest.fixture(scope="module")
def inputs():
    return simulated_study_inputs()


def test_calibration_report(inputs):
    d = inputs
    result = dict(d["results"]["Scene A"][0], checks=CHECKS)  # the evaluation bundle's own calibration
    pdf = calibration_report(result, d["eval_bundle"], extra={"session": "test"}, images=d["eval_images"])
    assert pdf[:5] == b"%PDF-"
    text, pages, page1 = _render(pdf, "calibration")
    assert len(pages) >= 6 and all(p.stat().st_size > 1000 for p in pages)
    for needle in ("Calibration report", "Inputs (SHA-256)", result["inputs"]["session_json_sha256"],
                   "chain/01.png", "Chain links", "Tracker registration", "res x", "pass",
                   "quaternion xyzw", "HALCON type 0", "euler zyx", "e_perp (mm)", "Robot captures",
                   "DICT_5X5_1000", "Warnings", "chaincal 0.1.0", "distance mm", "within 10 mm"):
        assert needle in text, needle
    assert "(cm)" not in text and " cm" not in text.replace("1 cm / 4 cm", "")  # mm throughout
    # page 1: solution, sigma per axis, every check with its status
    solution = result.get("solution") or "sequential"
    assert re.search(rf"solution\s+{solution} \(", page1), page1[:1500]
    sg = result.get("solution_sigma") or result["adjusted"]["sigmas"]["H_ccs_rcs"]
    for v in sg["translation_mm"]:
        assert f"{v:.3f}" in page1
    for v in sg["rotation_deg"]:
        assert f"{v:.4f}" in page1
    for c in CHECKS:
        assert re.search(rf"{c['status'].upper()}\s+{re.escape(c['id'])}: {re.escape(c['message'])} \(", page1), c["id"]
    assert "(captures[0].rms_px = 0.1450 px, limit 0.1000 px)" in page1
    # counts without decimals, a check without a field without "- ="
    assert "(calibration_object.n_links = 2, limit 1)" in page1
    assert "plate.corners: few corners (6 corners, limit 6 corners)" in page1 and "- =" not in page1
    assert "(tracker.range_mm = 160000 mm" in page1 and "160000.0000" not in page1
    # numbers of the tables: registration RMS, e_perp mean in mm
    reg = result["calibration_object"]["registration"]
    assert f"{reg['rms_mm']:.4f}" in text
    assert f"{result['evaluation']['summary']['e_perp_mm']['mean']:.3f}" in text
    for img, sha in result["inputs"]["images"].items():
        assert sha in text
    adj = result["adjusted"]
    assert "Joint adjustment and uncertainty" in text and "Error budget" in text
    assert "tracker registration" in text and "chain link P0-P1" in text
    assert f"{adj['sigmas']['H_ccs_rcs']['translation_mm'][2]:.3f}" in text
    assert "Plate print scale (printed / nominal size)" in text
    assert "With 3 nests the residuals lie in the plane of the nests" in text
    assert "Correlation matrix of the camera pose on the robot (RCS axes)" in text
    assert re.search(r"in sigma(\s+-?[0-9.]+){6}", text) and "6-D distance with the correlations" in text
    for p, b in adj["plate_scale"].items():  # held (not observable or not significant) with its prior sigma
        assert not b["observable"] and b["sigma"] == pytest.approx(0.003)
        assert re.search(rf"{p}\s+\+0\.000\s+0\.300\s+held \(nominal\)\s+{100 * b['sigma_if_estimated']:.3f}", text), p
    # page 1 says what the sigma covers, with U (k = 2) and the dominant term
    assert "U (k=2)" in page1 and re.search(r"the\s+systematic\s+terms", page1)
    assert re.search(r"What\s+cuts\s+it:\s+the\s+largest\s+term\s+is", page1)
    # the per-image pages make the report longer than without images
    _, pages_no_img, _ = _render(calibration_report(result, d["eval_bundle"]), "calibration-no-images")
    assert len(pages) > len(pages_no_img)


def test_report_states_adjusted_solution(inputs):
    d = inputs
    base = d["results"]["Scene A"][0]
    sigma = {"translation_mm": [0.321, 0.654, 1.987], "rotation_deg": [0.0123, 0.0456, 0.0789]}
    result = dict(base, solution="adjusted", solution_reason="the adjustment passed its checks",
                  solution_sigma=sigma, sequential={"H_ccs_rcs": base["H_ccs_rcs"], "H_rcs_ccs": base["H_rcs_ccs"],
                                                    "conventions": base["conventions"]})
    _, _, page1 = _render(calibration_report(result), "calibration-adjusted")
    assert "adjusted (joint adjustment)" in page1 and "the adjustment passed its checks" in page1
    assert "0.321" in page1 and "1.987" in page1 and "0.0789" in page1
    assert "adjustment covariance" in page1


def test_image_residuals_match_the_pipeline(inputs):
    """The corners and residuals drawn per image, recomputed from the images, give the pipeline's RMS."""
    d = inputs
    result, bundle = d["results"]["Scene A"][0], d["eval_bundle"]
    irs = image_residuals(result, bundle, d["eval_images"])
    links = result["calibration_object"]["links"]
    assert [i.kind for i in irs] == ["chain"] * len(links) + ["capture"] * len(result["captures"])
    for ir, l in zip(irs, links):
        assert ir.notes == [] and set(ir.corners) == set(l["plates"])
        for p in l["plates"]:
            assert len(ir.corners[p]) == l["corners"][p]
            r = ir.residuals[p]
            assert np.sqrt(np.mean(np.sum(r**2, axis=1))) == pytest.approx(l["rms_px"][p], rel=1e-6, abs=1e-9)
    cap = irs[len(links)]
    c = result["captures"][0]
    assert len(cap.corners[c["plate"]]) == c["corners"] and cap.rms[c["plate"]] == pytest.approx(c["rms_px"], rel=1e-6)
    assert max(cap.gray.shape) <= 900  # drawn downscaled
    # the paper's colours: P0 green, P1 red, P2 blue
    assert [plate_colour(["P0", "P1", "P2"], p) for p in ("P0", "P1", "P2")] == PLATE_COLOURS[:3]
    assert PLATE_COLOURS[:3] == ["#1f9d3a", "#d62828", "#1f5fd6"]


def test_study_report():
    study = make_study()
    text, pages, _ = _render(study_report(study), "study")
    assert len(pages) >= 2
    for needle in ("Study report", "Precision", "Accuracy", "Scene A", "Scene B", "max pair mm", "within 10 mm",
                   "e_px (px)", "e_perp (mm)", "A1", "B4"):
        assert needle in text, needle
    for r in study["precision_table"]:
        assert f"{r['rms_translation_mm']:.3f}" in text
    for r in study["accuracy_table"]:
        assert f"{r['e_perp_cm']['rms'] * 10:.3f}" in text


def test_report_without_bundle(inputs):
    old = {k: v for k, v in inputs["results"]["Scene B"][0].items() if k not in ("checks", "solution", "solution_reason", "solution_sigma")}
    text, _, page1 = _render(calibration_report(old), "calibration-no-bundle")
    assert "bundle was not attached" in text and "Tracker registration" in text
    assert re.search(r"solution\s+sequential \(sequential chain, as in the paper\)", page1)
    assert "Why: result written before the solution was chosen" in page1
    assert "no checks recorded (result written before checks existed)" in page1


def _rpy_deg(R):
    return np.degrees(Rotation.from_matrix(R).as_euler("xyz"))  # extrinsic x, y, z: R = Rz Ry Rx


def test_page1_is_a_signable_summary(inputs):
    """Page 1: the verdict, the ids and the document hash, the sign-off (or "not finalised"), the
    camera pose on the robot with its sigma in base_link axes: x y z from H_rcs_ccs, roll pitch yaw
    from scipy's extrinsic xyz angles, the angle sigmas against a Monte Carlo of the covariance."""
    base = inputs["results"]["Scene A"][0]
    result = dict(base, checks=CHECKS)
    sign = {"session_id": 17, "result_id": 42, "operator": "ana", "reviewer": "ben"}
    text_doc = json.dumps({k: v for k, v in result.items() if k != "finalisation"}, sort_keys=True,
                          separators=(",", ":"), ensure_ascii=False)
    sha = hashlib.sha256(text_doc.encode()).hexdigest()
    _, _, page1 = _render(calibration_report(result, sign_off=sign), "calibration-page1")
    flat = " ".join(page1.split())
    assert "FAILED CHECKS: 1 of 5 checks fail, 1 warn (chain.length)" in flat
    assert f"session id 17 result id 42 result document sha256 {sha}" in flat
    assert "finalisation NOT FINALISED" in flat and "operator (ran the calibration) ana" in flat
    assert "reviewer" not in flat  # nobody signed yet
    H = np.asarray(result["H_rcs_ccs"], float)
    C = np.asarray(result["adjusted"]["covariance"]["H_rcs_ccs"]["matrix"], float)
    s = np.sqrt(np.diag(C))
    for a, v, sg in zip("xyz", H[:3, 3], s[3:]):
        assert re.search(rf"{a} \(mm\)\s+{v:.3f}\s+{sg:.3f}\s+along base_link {a}", page1), a
    rng = np.random.default_rng(3)
    d = rng.multivariate_normal(np.zeros(6), C, 20000)
    mc = np.array([_rpy_deg(Rotation.from_rotvec(np.radians(x[:3])).as_matrix() @ H[:3, :3]) for x in d])
    mc = (mc - _rpy_deg(H[:3, :3]) + 180) % 360 - 180
    for name, ax, v, sg in zip(("roll", "pitch", "yaw"), "xyz", _rpy_deg(H[:3, :3]), mc.std(axis=0)):
        m = re.search(rf"{name} \(deg\)\s+(-?[0-9.]+)\s+([0-9.]+)\s+about base_link {ax}", page1)
        assert m and float(m.group(1)) == pytest.approx(v, abs=1e-4), name
        assert float(m.group(2)) == pytest.approx(sg, rel=0.03), name
    assert "R = Rz(yaw) Ry(pitch) Rx(roll) (ROS / URDF rpy)" in flat and "in base_link (RCS) axes" in flat
    # the matrices are not on page 1 any more, and their mm have 3 decimals like the sigma
    assert "H_ccs_rcs = [" not in page1

    fin = {"finalised_at": "2026-05-04T10:11:12Z", "note": "bench A", "override_reason": "chain planned longer"}
    _, _, page1 = _render(calibration_report(dict(result, finalisation=fin), sign_off=sign), "calibration-signed")
    flat = " ".join(page1.split())
    assert f"result document sha256 {sha}" in flat  # the sign-off does not change the document's hash
    assert "finalisation FINALISED at 2026-05-04T10:11:12Z" in flat
    assert "reviewer (signed off) ben" in flat and "override reason chain planned longer" in flat
    assert "note bench A" in flat and "NOT FINALISED" not in flat


def test_page1_verdicts():
    from chaincal.report_summary import verdict

    ok = {"id": "a", "status": "pass"}
    assert verdict([ok, ok]) == ("pass", "PASS: all 2 checks pass")
    assert verdict([ok, {"id": "w", "status": "warn"}])[0] == "warn"
    assert verdict([])[0] == "none"


def test_a_long_name_is_shortened_in_the_page_header(inputs):
    from chaincal.report_writer import A4, MARGIN, header_title, text_width_pt

    name = "AMR-7 weekly calibration on the north cell, second shift " * 4  # 228 characters
    res = {**inputs["results"]["Scene B"][0], "name": name}
    _, _, page1 = _render(calibration_report(res), "calibration-long-name")
    header = next(line for line in page1.splitlines() if line.strip())
    assert header.rstrip().endswith("page 1") and "…" in header, header
    assert re.search(r"…\s{2,}page 1$", header.rstrip()), header  # a gap before the page number
    room = (A4[0] - 2 * MARGIN) * 72.0
    short = header_title(f"chaincal calibration report - {name}", "page 12")
    assert short.endswith("…") and text_width_pt(short) + text_width_pt("page 12") + 12.0 <= room
    assert len(short) > 60  # shortened to the room, not to a stub
    assert header_title("chaincal calibration report - AMR-7", "page 1") == "chaincal calibration report - AMR-7"
