"""The command line on real rendered bundles: results, and one test per kind of bad input."""
import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from chaincal.geometry import pose_difference


def chaincal(*args, cwd=None):
    p = subprocess.run([sys.executable, "-m", "chaincal.cli", *map(str, args)], capture_output=True,
                       text=True, cwd=cwd, timeout=300)
    return p.returncode, p.stdout, p.stderr


def edit_session(folder: Path, fn):
    sj = folder / "session.json"
    doc = json.loads(sj.read_text())
    fn(doc)
    sj.write_text(json.dumps(doc))


def assert_bad(folder, pattern, tmp_path):
    rc, out, err = chaincal("run", folder, "--out", tmp_path / "r.json", "--quiet")
    assert rc == 2, (out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert pattern in lines[0], lines[0]
    assert not (tmp_path / "r.json").exists()
    return lines[0]


def test_run_writes_result_close_to_truth(bundle_copy, tmp_path):
    rc, out, err = chaincal("run", bundle_copy, "--out", tmp_path / "r.json")
    assert rc == 0, err
    r = json.loads((tmp_path / "r.json").read_text())
    truth = json.loads((bundle_copy / "truth.json").read_text())
    dt, dr = pose_difference(np.array(r["H_ccs_rcs"]), np.array(truth["H_ccs_rcs"]))
    assert dt < 10 and dr < 0.3  # half-resolution images
    assert r["format"] == "chaincal-result/1"
    assert set(r["inputs"]["images"]) == {c["image"] for c in json.loads((bundle_copy / "session.json").read_text())["chain"]} | {"robot/01.png"}
    import hashlib
    assert r["inputs"]["session_json_sha256"] == hashlib.sha256((bundle_copy / "session.json").read_bytes()).hexdigest()
    assert r["software"]["name"] == "chaincal"
    assert len(r["evaluation"]["shots"]) == 5


def test_precision_and_evaluate_commands(bundle_copy, tmp_path):
    rc, _, err = chaincal("run", bundle_copy, "--out", tmp_path / "a.json", "--quiet")
    assert rc == 0, err
    a = json.loads((tmp_path / "a.json").read_text())
    b = dict(a)
    H = np.array(a["H_ccs_rcs"])
    H[:3, 3] += [3.0, 0.0, 4.0]  # second calibration 5 mm away
    b["H_ccs_rcs"] = H.tolist()
    (tmp_path / "b.json").write_text(json.dumps(b))
    rc, out, err = chaincal("precision", tmp_path / "a.json", tmp_path / "b.json", "--out", tmp_path / "p.json")
    assert rc == 0, err
    p = json.loads((tmp_path / "p.json").read_text())
    assert p["n"] == 2
    assert p["max_pair_translation_mm"] == pytest.approx(5.0, abs=1e-6)
    assert p["rms_translation_mm"] == pytest.approx(2.5, abs=1e-6)
    assert p["rms_rotation_deg"] == pytest.approx(0.0, abs=1e-6)
    assert "2.500" in out
    rc, out, err = chaincal("evaluate", "--shots", bundle_copy, tmp_path / "a.json", tmp_path / "b.json",
                            "--out", tmp_path / "e.json")
    assert rc == 0, err
    e = json.loads((tmp_path / "e.json").read_text())
    assert len(e["pairs"]) == 10
    assert {k for k in e["pairs"][0]} >= {"calibration", "shot", "e_perp_mm", "e_px", "delta_px"}
    s = e["summary"]
    allv = [p["e_perp_mm"] for p in e["pairs"]]
    assert s["e_perp_mm"]["max"] == pytest.approx(max(allv))
    assert s["n"] == 10 and s["n_within_10mm"] == sum(v <= 10 for v in allv)
    # the result's own evaluation equals the first calibration's pairs
    np.testing.assert_allclose([p["e_perp_mm"] for p in e["pairs"][:5]],
                               [s_["e_perp_mm"] for s_ in a["evaluation"]["shots"]], atol=1e-9)


def test_missing_image(bundle_copy, tmp_path):
    (bundle_copy / "chain" / "01.png").unlink()
    assert_bad(bundle_copy, "chain/01.png: image is missing from the bundle", tmp_path)


def test_unreadable_image(bundle_copy, tmp_path):
    data = (bundle_copy / "robot" / "01.png").read_bytes()
    (bundle_copy / "robot" / "01.png").write_bytes(data[:200])
    assert_bad(bundle_copy, "robot/01.png: not a readable PNG", tmp_path)


def test_plate_not_found(bundle_copy, tmp_path):
    doc = json.loads((bundle_copy / "session.json").read_text())
    img = cv2.imread(str(bundle_copy / "chain" / "01.png"), cv2.IMREAD_GRAYSCALE)
    from chaincal.targets import PlateSpec, detect_plates
    specs = {k: PlateSpec(**v) for k, v in doc["plates"].items()}
    det = detect_plates(img, specs)["P1"]
    x0, y0 = det.corners_px.min(0).astype(int)
    x1, y1 = det.corners_px.max(0).astype(int)
    img[max(y0 - 80, 0):y1 + 80, max(x0 - 80, 0):x1 + 80] = 128  # cover plate P1
    cv2.imwrite(str(bundle_copy / "chain" / "01.png"), img)
    line = assert_bad(bundle_copy, "chain/01.png: plate P1 not found (seen: P0", tmp_path)
    assert "make sure both plates of the link are in view" in line


def test_too_few_corners(bundle_copy, tmp_path):
    from chaincal.targets import PlateSpec, detect_plates
    doc = json.loads((bundle_copy / "session.json").read_text())
    img = cv2.imread(str(bundle_copy / "robot" / "01.png"), cv2.IMREAD_GRAYSCALE)
    det = detect_plates(img, {"P2": PlateSpec(**doc["plates"]["P2"])})["P2"]
    # keep only a window around the first two corners: one square's worth of markers survives
    pts = det.corners_px[:2]
    x0, y0 = pts.min(0) - 40
    x1, y1 = pts.max(0) + 40
    out = np.full_like(img, 200)
    ys, xs = slice(max(int(y0), 0), int(y1)), slice(max(int(x0), 0), int(x1))
    out[ys, xs] = img[ys, xs]
    cv2.imwrite(str(bundle_copy / "robot" / "01.png"), out)
    assert_bad(bundle_copy, "image robot/01.png, plate P2: only", tmp_path)


def test_chain_not_connected(bundle_copy, tmp_path):
    edit_session(bundle_copy, lambda d: d.update(chain=d["chain"][:1]))
    assert_bad(bundle_copy, "chain: no chain of images connects the reference plate P0 to the captured plate P2", tmp_path)


def test_nest_names_differ(bundle_copy, tmp_path):
    def f(doc):
        doc["tracker"]["nests"]["blue"] = doc["tracker"]["nests"].pop("b")
    edit_session(bundle_copy, f)
    assert_bad(bundle_copy, "tracker.nests: nest names differ", tmp_path)


def test_collinear_nests(bundle_copy, tmp_path):
    def f(doc):
        doc["nests_in_reference_plate"] = {"r": [0, 0, -10], "g": [60, 0, -10], "b": [120, 0, -10]}
        doc["tracker"]["nests"] = {"r": [1000, 0, 0], "g": [1060, 0, 0], "b": [1120, 0, 0]}
    edit_session(bundle_copy, f)
    assert_bad(bundle_copy, "collinear", tmp_path)


def test_nest_distances_disagree_units(bundle_copy, tmp_path):
    def f(doc):
        doc["tracker"]["nests"] = {k: [c / 1000 for c in v] for k, v in doc["tracker"]["nests"].items()}
    edit_session(bundle_copy, f)
    line = assert_bad(bundle_copy, "the units may be wrong", tmp_path)
    assert "tracker.nests." in line


def test_nan_refused(bundle_copy, tmp_path):
    def f(doc):
        doc["captures"][0]["robot_pose"]["yaw_deg"] = math.nan
    edit_session(bundle_copy, f)
    assert_bad(bundle_copy, "captures[0].robot_pose.yaw_deg: must be a finite number", tmp_path)


def test_infinity_refused(bundle_copy, tmp_path):
    def f(doc):
        doc["tracker"]["nests"]["r"][1] = math.inf
    edit_session(bundle_copy, f)
    assert_bad(bundle_copy, "tracker.nests.r[1]: must be a finite number", tmp_path)


def test_unknown_units(bundle_copy, tmp_path):
    edit_session(bundle_copy, lambda d: d.update(units={"length": "m", "angle": "deg"}))
    assert_bad(bundle_copy, "units.length: unknown unit 'm'", tmp_path)


def test_unknown_field_and_missing_field(bundle_copy, tmp_path):
    edit_session(bundle_copy, lambda d: d["robot"].update(lever="x"))
    line = assert_bad(bundle_copy, "robot.lever: unknown field", tmp_path)
    assert "see docs/formats.md" in line  # the document that exists
    assert (Path(__file__).resolve().parents[1] / "docs" / "formats.md").is_file()
    edit_session(bundle_copy, lambda d: (d["robot"].pop("lever"), d["robot"].pop("reflector_rcs")))
    assert_bad(bundle_copy, "robot.reflector_rcs: required field is missing", tmp_path)


def test_missing_bundle_folder(tmp_path):
    rc, out, err = chaincal("run", tmp_path / "nope", "--quiet")
    assert rc == 2 and "no such bundle folder or zip" in err and "Traceback" not in err


def test_zipped_bundle_gives_same_result(bundle_copy, tmp_path):
    import shutil
    z = shutil.make_archive(str(tmp_path / "b"), "zip", bundle_copy)
    assert chaincal("run", bundle_copy, "--out", tmp_path / "d.json", "--quiet")[0] == 0
    assert chaincal("run", z, "--out", tmp_path / "z.json", "--quiet")[0] == 0
    d = json.loads((tmp_path / "d.json").read_text())
    zr = json.loads((tmp_path / "z.json").read_text())
    assert d["H_ccs_rcs"] == zr["H_ccs_rcs"]


def test_simulate_bad_scene(tmp_path):
    rc, _, err = chaincal("simulate", "--scene", "C", "--out", tmp_path / "x")
    assert rc == 2 and "--scene: unknown scene 'C'; use A or B" in err


def test_export_and_report_commands(bundle_copy, tmp_path):
    assert chaincal("run", bundle_copy, "--out", tmp_path / "r.json", "--quiet")[0] == 0
    rc, out, err = chaincal("export", tmp_path / "r.json", "--bundle", bundle_copy, "--out", tmp_path / "x")
    assert rc == 0, err
    files = {Path(l).name for l in out.split()}
    assert any(f.endswith("_transforms.yml") for f in files) and "robot_camera_info.yaml" in files
    scene = [f for f in files if f.endswith("_scene.html")]  # the 3D scene page, as the service's download
    assert len(scene) == 1 and "window.__VISER_EMBED_DATA__" in (tmp_path / "x" / scene[0]).read_text()
    yml = next((tmp_path / "x").glob("*_transforms.yml"))
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    r = json.loads((tmp_path / "r.json").read_text())
    np.testing.assert_allclose(fs.getNode("H_ccs_rcs").mat(), r["H_ccs_rcs"], atol=1e-9)
    # without --bundle: the camera files are left out, and a note says so
    rc, out, err = chaincal("export", tmp_path / "r.json", "--out", tmp_path / "nobundle")
    assert rc == 0, err
    assert not any("camera_info" in l or "_opencv.yml" in l for l in out.split())
    assert "chaincal: note: no camera intrinsics files" in err and "--bundle DIR" in err
    rc, out, err = chaincal("report", tmp_path / "r.json", "--bundle", bundle_copy, "--out", tmp_path / "r.pdf")
    assert rc == 0, err
    assert (tmp_path / "r.pdf").read_bytes()[:5] == b"%PDF-"
    rc, _, err = chaincal("report", tmp_path / "missing.json", "--out", tmp_path / "m.pdf")
    assert rc == 2 and "no such result file" in err


def test_simulate_shot_images(tmp_path):
    """`chaincal simulate --shot-images` writes one image per shot with the dark mark at its pixel."""
    out = tmp_path / "b"
    rc, _, err = chaincal("simulate", "--scene", "A", "--seed", "4", "--scale", "0.2", "--shots", "2",
                          "--shot-images", "--out", out)
    assert rc == 0, err
    session = json.loads((out / "session.json").read_text())
    truth = json.loads((out / "truth.json").read_text())
    shots = session["evaluation"]["shots"]
    assert [s["image"] for s in shots] == ["eval/01.png", "eval/02.png"]
    for s, t in zip(shots, truth["evaluation"]["shots"]):
        img = cv2.imread(str(out / s["image"]), cv2.IMREAD_GRAYSCALE)
        u, v = t["point_px"]
        h, w = img.shape
        assert (w, h) == (session["cameras"]["robot"]["width"], session["cameras"]["robot"]["height"])
        # The mark is the darkest spot of the image, at the true pixel of the reference point.
        blur = cv2.GaussianBlur(img.astype(np.float32), (5, 5), 0)
        _, _, (x, y), _ = cv2.minMaxLoc(blur)
        assert math.hypot(x - u, y - v) < 3.0, ((x, y), (u, v))
    rc, _, err = chaincal("simulate", "--scene", "A", "--shot-images", "--out", tmp_path / "c")
    assert rc == 2 and "--shot-images" in err and "--shots N" in err and len(err.strip().splitlines()) == 1
