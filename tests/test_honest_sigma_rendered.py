"""The delivered sigma on a rendered real cell (small scale; bench/honest_sigma.py prints the
figures over Scenes A and B, 1 and 3 captures): Scene A, 3 captures, 2 images per link, 10
evaluation shots, every plate printed 0.4 % large, a floor tilt of 0.05 deg and intrinsics off by
their stated standard deviations.

- With what a real cell knows (the bundle states std_deviations and floor_tilt_sigma_deg, default
  settings), the delivered H_ccs_rcs lies within its covariance (squared Mahalanobis distance
  below 30) and the evaluation consistency check is quiet.

The same bundle claiming its plates measured exactly (factor 1, sigma 1e-5) has a squared
Mahalanobis distance of several hundred, and the evaluation consistency check fires on it: the
shots' own floor tilt at 2-4 m dominates their e_perp (all offsets: chi2 37.1 for 20 dof, below
the limit), but along the directions an error of the calibration moves them the disagreement
stands out (docs/adjustment.md, evaluation consistency check).
"""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from chaincal.bundle import load_bundle
from chaincal.pipeline import run_pipeline
from chaincal.simulate import simulate_scene

pytestmark = pytest.mark.timeout(900)
PRINTS = {"P0": 1.004, "P1": 1.004, "P2": 1.004}


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    out = tmp_path_factory.mktemp("cell") / "A1"
    truth = simulate_scene("A", 1, out, scale=0.3, captures=3, images_per_link=2, shots=10,
                           print_scale=PRINTS, floor_tilt_deg=0.05, intrinsics_error=True)
    return out, truth


def _run(folder):
    lb = load_bundle(folder)
    return run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes)


def _d2(res, truth) -> float:
    H, T = np.array(res["H_ccs_rcs"]), np.array(truth["H_ccs_rcs"])
    e = np.r_[Rotation.from_matrix(T[:3, :3] @ H[:3, :3].T).as_rotvec(degrees=True), T[:3, 3] - H[:3, 3]]
    C = np.array(res["adjusted"]["covariance"]["H_ccs_rcs"]["matrix"])
    return float(e @ np.linalg.solve(C, e))


def _check(res, cid):
    return next(c for c in res["checks"] if c["id"] == cid)


def test_bundle_states_what_a_real_cell_knows(cell):
    out, truth = cell
    doc = json.loads((out / "session.json").read_text())
    assert doc["robot"]["floor_tilt_sigma_deg"] == 0.05
    for name, cam in doc["cameras"].items():
        assert len(cam["std_deviations"]) == 4 + len(cam["dist"])
        assert cam["K"] != truth["cameras_true"][name]["K"]  # a calibration's estimate, not the truth
    tilts = np.array([c["tilt_deg"] for c in truth["captures"]])
    assert np.all(np.abs(tilts) > 0) and np.all(np.abs(tilts) < 0.3)


def test_honest_cell_sigma_holds_and_check_is_quiet(cell):
    out, truth = cell
    res = _run(out)
    d2 = _d2(res, truth)
    cons = _check(res, "evaluation.consistency")
    print(f"\nhonest cell: d2 {d2:.2f}; {cons['message']}")
    assert res["solution_sigma"]["includes_systematic"]
    assert d2 < 30
    assert cons["status"] == "pass", cons["message"]


def test_plates_claimed_exact_but_printed_off_fire_the_check(cell, tmp_path):
    out, truth = cell
    dst = tmp_path / "claimed"
    shutil.copytree(out, dst)
    doc = json.loads((dst / "session.json").read_text())
    doc["plate_scale"] = {p: {"factor": 1.0, "sigma": 1e-5} for p in PRINTS}
    (dst / "session.json").write_text(json.dumps(doc))
    res = _run(dst)
    d2 = _d2(res, truth)
    cons = _check(res, "evaluation.consistency")
    print(f"\nplates claimed exact: d2 {d2:.1f}; {cons['message']}")
    assert d2 > 100  # the sigma is wrong ...
    assert cons["status"] == "warn", cons["message"]  # ... and the check says so
    assert "calibration's directions" in cons["message"] and "plate_scale" in cons["message"]
