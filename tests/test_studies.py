"""Studies on simulated Scene A and Scene B groups (the paper's Section 3).

Both groups calibrate one robot: ``simulate_scene(..., robot_seed=...)`` keeps the camera mount and
the reflector lever arm across seeds, so every calibration has the same true ``H_ccs_rcs`` and can
be evaluated against the shots of one evaluation set, as in the paper.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares

from chaincal import simulate
from chaincal.bundle import load_bundle
from chaincal.geometry import inv_H
from chaincal.pipeline import run_pipeline
from chaincal.studies import (StudyGroup, calibration_from_result, compute_study, figure_bytes,
                              plot_accuracy, plot_precision)
from support.studies import N_SHOTS, make_study, simulated_study_inputs


@pytest.fixture(scope="module")
def data():
    make_study()
    return simulated_study_inputs()


# ---------------------------------------------------------------------------------------------
# independent recomputation
# ---------------------------------------------------------------------------------------------
def _rot_angle_deg(R):
    return math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def _independent_precision(Hs):
    t = Hs[:, :3, 3]
    dev = t - t.mean(axis=0)
    M = Hs[:, :3, :3].sum(axis=0)
    U, _, Vt = np.linalg.svd(M)
    R_mean = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    rot = [_rot_angle_deg(R_mean.T @ H[:3, :3]) for H in Hs]
    pair_t = max(np.linalg.norm(a[:3, 3] - b[:3, 3]) for i, a in enumerate(Hs) for b in Hs[i + 1:])
    pair_r = max(_rot_angle_deg(a[:3, :3].T @ b[:3, :3]) for i, a in enumerate(Hs) for b in Hs[i + 1:])
    return {"rms_t": math.sqrt(np.mean(np.sum(dev**2, axis=1))), "rms_r": math.sqrt(np.mean(np.square(rot))),
            "pair_t": pair_t, "pair_r": pair_r, "dev": dev}


def _yaw_pose(reading, reflector_rcs):
    a = math.radians(reading.yaw_deg)
    R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    H = np.eye(4)
    H[:3, :3] = R
    H[:3, 3] = np.asarray(reading.reflector_tcs) - R @ np.asarray(reflector_rcs)
    return H


def _independent_accuracy(Hs, bundle):
    cam = bundle.cameras[bundle.captures[0].camera]
    K, dist = np.array(cam.K), np.array(cam.dist)
    p_tcs = np.array(bundle.evaluation.reference_point_tcs)
    e_perp, e_px = [], []
    for H in Hs:
        for s in bundle.evaluation.shots:
            H_tcs_rcs = _yaw_pose(s.robot_pose, bundle.robot.reflector_rcs)
            H_ccs_tcs = H @ np.linalg.inv(H_tcs_rcs)
            P = H_ccs_tcs[:3, :3] @ p_tcs + H_ccs_tcs[:3, 3]
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-15)
            xy0 = cv2.undistortPoints(np.array([[s.point_px]], float), K, dist, criteria=crit).ravel()
            xy = least_squares(lambda q: cv2.projectPoints(np.array([[q[0], q[1], 1.0]]), np.zeros(3), np.zeros(3),
                                                           K, dist)[0].ravel() - s.point_px,
                               xy0, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
            d = np.array([xy[0], xy[1], 1.0])
            d /= np.linalg.norm(d)
            e_perp.append(np.linalg.norm(P - (d @ P) * d))
            uv, _ = cv2.projectPoints(P.reshape(1, 3), np.zeros(3), np.zeros(3), K, dist)
            e_px.append(np.linalg.norm(uv.ravel() - s.point_px))
    return np.array(e_perp), np.array(e_px)


def test_precision_table_matches_independent_recomputation(data):
    study = data["study"]
    rows = {r["group"]: r for r in study["precision_table"]}
    for g, results in data["results"].items():
        Hs = np.array([r["H_ccs_rcs"] for r in results])
        ref = _independent_precision(Hs)
        row = rows[g]
        assert row["n"] == 4
        assert row["rms_translation_mm"] == pytest.approx(ref["rms_t"], rel=1e-9)
        assert row["rms_rotation_deg"] == pytest.approx(ref["rms_r"], rel=1e-6, abs=1e-9)
        assert row["max_pair_translation_mm"] == pytest.approx(ref["pair_t"], rel=1e-9)
        assert row["max_pair_rotation_deg"] == pytest.approx(ref["pair_r"], rel=1e-6, abs=1e-9)
        grp = next(x for x in study["groups"] if x["name"] == g)
        sc = np.array([[p["x_mm"], p["y_mm"], p["z_mm"]] for p in grp["deviation_scatter"]])
        np.testing.assert_allclose(sc, ref["dev"], atol=1e-9)
        assert [p["calibration"] for p in grp["deviation_scatter"]] == [r["name"] for r in results]


def test_accuracy_table_matches_independent_recomputation(data):
    study = data["study"]
    rows = {r["group"]: r for r in study["accuracy_table"]}
    for g, results in data["results"].items():
        Hs = np.array([r["H_ccs_rcs"] for r in results])
        e_perp, e_px = _independent_accuracy(Hs, data["eval_bundle"])
        row = rows[g]
        assert row["n"] == len(e_perp) == 4 * N_SHOTS
        cm = e_perp / 10.0
        assert row["e_perp_cm"]["mean"] == pytest.approx(cm.mean(), rel=1e-7)
        assert row["e_perp_cm"]["rms"] == pytest.approx(math.sqrt(np.mean(cm**2)), rel=1e-7)
        assert row["e_perp_cm"]["max"] == pytest.approx(cm.max(), rel=1e-7)
        assert row["e_perp_cm"]["median"] == pytest.approx(np.median(cm), rel=1e-7)
        assert row["e_px"]["mean"] == pytest.approx(e_px.mean(), rel=1e-7)
        assert row["e_px"]["rms"] == pytest.approx(math.sqrt(np.mean(e_px**2)), rel=1e-7)
        assert row["e_px"]["max"] == pytest.approx(e_px.max(), rel=1e-7)
        assert row["within_1cm_percent"] == pytest.approx(100.0 * np.mean(e_perp <= 10.0))
        grp = next(x for x in study["groups"] if x["name"] == g)
        assert len(grp["offset_scatter"]) == 4 * N_SHOTS
        off = np.hypot([p["dx_px"] for p in grp["offset_scatter"]], [p["dy_px"] for p in grp["offset_scatter"]])
        np.testing.assert_allclose(np.sort(off), np.sort(e_px), rtol=1e-7)


def test_scene_b_is_worse_than_scene_a(data):
    """The paper's finding as far as the simulation has a cause for it: Scene B (three links over
    1.3 m instead of two over 0.9 m) is less precise in translation. The cause is the longer
    chain, and the delivered sigma of every calibration carries it: B's is larger than A's, seed
    by seed (4.4-5.5 mm against 5.6-7.4 mm with the systematic terms, scale 0.5, one capture).

    The precision over these 4 seeds (RMS to the scene mean, largest pair distance: the paper's
    table) is printed, not asserted: 4 calibrations per scene cannot resolve it. Their RMS scatters
    by about a third, and one seed decides it: Scene B seed 0's single capture is 1.59 mm off
    sequentially and 0.66 mm adjusted, which alone turns B's RMS below A's (A 1.16, B 0.99 mm;
    the floor prior changes neither: the same to 1 um with the floor stated flat or the tilt held).
    ``bench/adjust.py --scale 0.5 --seeds 10 --captures 1 --images-per-link 1`` printed Scene B's
    H_ccs_rcs 1.30 mm and 0.045 deg off truth on average against 0.95 mm and 0.050 deg for A
    (docs/decisions.md, "The renderer integrates the print over each pixel"; docs/benchmarks.md).
    Rotation precision and the evaluation accuracy are printed too: with one robot capture they
    are set by the robot camera's single view of P_n, alike in both scenes."""
    study = data["study"]
    p = {r["group"]: r for r in study["precision_table"]}
    a = {r["group"]: r for r in study["accuracy_table"]}
    print("\nprecision:", {g: (round(r["rms_translation_mm"], 3), round(r["rms_rotation_deg"], 4),
                               round(r["max_pair_translation_mm"], 3)) for g, r in p.items()})
    print("accuracy e_perp cm:", {g: {k: round(v, 3) for k, v in r["e_perp_cm"].items()} for g, r in a.items()})
    sig = {g: [float(np.linalg.norm(r["solution_sigma"]["translation_mm"])) for r in rs]
           for g, rs in data["results"].items()}
    print("delivered sigma_t mm:", {g: [round(v, 2) for v in vs] for g, vs in sig.items()})
    assert all(b > a_ for a_, b in zip(sig["Scene A"], sig["Scene B"]))
    assert min(sig["Scene B"]) > np.mean(sig["Scene A"])


def test_circles_are_1cm_and_4cm_perpendicular_offsets(data):
    study = data["study"]
    grp = study["groups"][0]
    assert len(grp["circles"]) == N_SHOTS
    bundle = data["eval_bundle"]
    cam = bundle.cameras["robot"].model_obj()
    H = np.mean([r["H_ccs_rcs"] for r in data["results"]["Scene A"]], axis=0)
    for c in grp["circles"][:3]:
        s = bundle.evaluation.shots[c["shot"]]
        H_tcs_rcs = _yaw_pose(s.robot_pose, bundle.robot.reflector_rcs)
        P = (H @ inv_H(H_tcs_rcs) @ np.r_[bundle.evaluation.reference_point_tcs, 1.0])[:3]
        for r, scale in (("10", 10.0), ("40", 40.0)):
            off = np.asarray(c["offsets_px"][r])
            # image radius ~ f * r / depth (pinhole approximation, small distortion)
            rad = np.linalg.norm(off, axis=1)
            assert np.median(rad) == pytest.approx(cam.K[0, 0] * scale / P[2], rel=0.05)
        # back-projecting an offset point gives a ray 10 mm from the reference point
        pt = cam.project(P.reshape(1, 3))[0] + np.asarray(c["offsets_px"]["10"][5])
        d = cam.line_of_sight(pt.reshape(1, 2))[0]
        assert np.linalg.norm(P - (d @ P) * d) == pytest.approx(10.0, rel=0.02)


def test_plots_render(data, tmp_path):
    study = data["study"]
    png = figure_bytes(plot_precision(study), "png")
    svg = figure_bytes(plot_accuracy(study), "svg")
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert b"<svg" in svg[:500]
    out = Path("test-output/studies")
    out.mkdir(parents=True, exist_ok=True)
    (out / "precision.png").write_bytes(png)
    (out / "accuracy.png").write_bytes(figure_bytes(plot_accuracy(study), "png"))
    print(f"\nstudy plots: {out.resolve()}")
