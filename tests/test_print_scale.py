"""Plates printed at the wrong scale: the simulator renders them, the bundle keeps the nominal size."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from chaincal.geometry import CameraModel, inv_H, transform_points
from chaincal.simulate import print_scales, simulate_scene
from chaincal.targets import PlateSpec, detect_plates

SCALE = 0.4
FACTORS = {"P0": 0.9963, "P2": 1.004}


def _cam(d: dict) -> CameraModel:
    return CameraModel(np.asarray(d["K"], float), np.asarray(d["dist"], float), d["width"], d["height"])


@pytest.fixture(scope="module")
def scaled_a(tmp_path_factory):
    out = tmp_path_factory.mktemp("print_scale_a")
    truth = simulate_scene("A", 3, out, scale=SCALE, captures=1, print_scale=FACTORS, noise=False)
    return out, truth


def test_bundle_states_nominal_sizes_truth_the_printed(scaled_a):
    out, truth = scaled_a
    session = json.loads((out / "session.json").read_text())
    assert truth["plate_scale"] == {"P0": 0.9963, "P1": 1.0, "P2": 1.004}
    for name, f in truth["plate_scale"].items():
        nominal, printed = session["plates"][name], truth["plates"][name]
        assert nominal == truth["plates_nominal"][name]
        assert printed["square_mm"] == pytest.approx(nominal["square_mm"] * f, rel=1e-12)
        assert printed["marker_mm"] == pytest.approx(nominal["marker_mm"] * f, rel=1e-12)
        assert printed["squares"] == nominal["squares"]


def _residuals(img, spec_nominal: PlateSpec, spec_printed: PlateSpec, cam, H_cam_p, name):
    det = detect_plates(img, {name: spec_nominal})[name]
    assert det.n >= 20
    out = {}
    for key, spec in (("nominal", spec_nominal), ("printed", spec_printed)):
        obj = spec.corners_mm()[det.ids]
        uv = cam.project(transform_points(H_cam_p, obj))
        out[key] = float(np.sqrt(np.mean(np.sum((uv - det.corners_px) ** 2, axis=1))))
    return out


def test_rendered_corners_match_the_printed_board(scaled_a):
    """Detected corners lie where the scaled board projects, not where the nominal one does."""
    out, truth = scaled_a
    session = json.loads((out / "session.json").read_text())
    cams = {k: _cam(v) for k, v in session["cameras"].items()}
    H_tcs_p = {k: np.array(v) for k, v in truth["H_tcs_p"].items()}
    nominal = {k: PlateSpec(**v) for k, v in session["plates"].items()}
    printed = {k: PlateSpec(**v) for k, v in truth["plates"].items()}
    seen = {}
    # robot capture of P2 (printed 0.4 % large)
    cap, tc = session["captures"][0], truth["captures"][0]
    H_ccs_p2 = np.array(truth["H_ccs_rcs"]) @ inv_H(np.array(tc["H_tcs_rcs"])) @ H_tcs_p["P2"]
    img = cv2.imread(str(out / cap["image"]), cv2.IMREAD_GRAYSCALE)
    seen["capture P2"] = _residuals(img, nominal["P2"], printed["P2"], cams["robot"], H_ccs_p2, "P2")
    # chain image of P0 (0.37 % small) and P1 (exact)
    ch = truth["chain"][0]
    img = cv2.imread(str(out / ch["image"]), cv2.IMREAD_GRAYSCALE)
    H_acs_tcs = inv_H(np.array(ch["H_tcs_acs"]))
    for p in ("P0", "P1"):
        seen[f"chain {p}"] = _residuals(img, nominal[p], printed[p], cams["aux"], H_acs_tcs @ H_tcs_p[p], p)
    print("\nRMS of detected corners against the projected board [px]:", seen)
    for key in ("capture P2", "chain P0"):
        assert seen[key]["printed"] < 0.25, key
        assert seen[key]["nominal"] > 3 * seen[key]["printed"], key
    assert seen["chain P1"]["printed"] == seen["chain P1"]["nominal"] < 0.25


def test_random_spread_is_reproducible_and_bounded():
    a = print_scales("B", 7, spread=0.003)
    assert a == print_scales("B", 7, spread=0.003)
    assert list(a) == ["P0", "P1", "P2", "P3"]
    assert all(abs(f - 1) <= 0.003 for f in a.values()) and len(set(a.values())) == 4
    assert print_scales("B", 8, spread=0.003) != a
    b = print_scales("B", 7, {"P1": 1.001}, spread=0.003)
    assert b["P1"] == 1.001 and {k: v for k, v in b.items() if k != "P1"} == {k: v for k, v in a.items() if k != "P1"}
    assert set(print_scales("A", 7).values()) == {1.0}


def test_without_print_error_the_scene_is_unchanged(tmp_path):
    """print_scale 1 (the default) renders byte-identical images: no stream moved. The second
    scene is rendered in the same process after the first: no texture of the first is reused."""
    t1 = simulate_scene("A", 4, tmp_path / "a", scale=0.1, captures=1)
    t2 = simulate_scene("A", 4, tmp_path / "b", scale=0.1, captures=1, print_scale={"P1": 1.0})
    for rel in ("chain/01.png", "chain/02.png", "robot/01.png", "session.json"):
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    assert t1["H_ccs_rcs"] == t2["H_ccs_rcs"] and t1["plates"] == t1["plates_nominal"]


@pytest.mark.parametrize("args, field, words", [
    (["--print-scale", "P7=1.001"], "--print-scale", "has plates P0, P1, P2"),
    (["--print-scale", "P0=1.2"], "--print-scale", "within 1 +- 0.05"),
    (["--print-scale", "P0:0.99"], "--print-scale", "PLATE=FACTOR"),
    (["--print-scale", "P0=nan"], "--print-scale", "within 1 +- 0.05"),
    (["--print-scale-spread", "0.5"], "--print-scale-spread", "between 0 and 0.05"),
])
def test_cli_refuses_bad_print_scales(tmp_path, args, field, words):
    p = subprocess.run([sys.executable, "-m", "chaincal.cli", "simulate", "--scene", "A", "--scale", "0.1",
                        "--out", str(tmp_path / "x"), *args], capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and words in lines[0], p.stderr
    assert not (tmp_path / "x" / "session.json").exists()


def test_cli_writes_the_factors(tmp_path):
    p = subprocess.run([sys.executable, "-m", "chaincal.cli", "simulate", "--scene", "B", "--seed", "2",
                        "--scale", "0.1", "--out", str(tmp_path / "b"), "--print-scale", "P3=1.002",
                        "--print-scale-spread", "0.003"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    truth = json.loads((tmp_path / "b" / "truth.json").read_text())
    assert truth["plate_scale"] == {**print_scales("B", 2, spread=0.003), "P3": 1.002}
