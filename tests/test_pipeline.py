"""Pipeline on synthetic geometry: ground truth recovered, metrics against independent computation."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from chaincal.bundle import Bundle
from chaincal.errors import ConsistencyError, GeometryError
from chaincal.geometry import inv_H, make_H, pose_difference, Rz_deg, transform_points
from chaincal.pipeline import (accuracy, align_heading, chain_path, evaluate_shot, precision,
                               robot_pose_from_reflector, run_pipeline, triangulate_rays)
from support.synth import make_synthetic


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4])
def test_noise_free_chain_recovers_truth(n):
    bundle, dets, truth = make_synthetic(n, seed=10 + n)
    r = run_pipeline(bundle, dets.images, detections=dets)
    dt, dr = pose_difference(np.array(r["H_ccs_rcs"]), truth["H_ccs_rcs"])
    assert dt < 1e-6 and dr < 1e-7
    np.testing.assert_allclose(r["calibration_object"]["H_pn_p0"], truth["H_pn_p0"], atol=1e-6)
    np.testing.assert_allclose(r["calibration_object"]["H_p0_tcs"], truth["H_p0_tcs"], atol=1e-6)
    assert r["calibration_object"]["n_links"] == n
    assert len(r["calibration_object"]["links"]) == n
    np.testing.assert_allclose(np.array(r["H_rcs_ccs"]) @ np.array(r["H_ccs_rcs"]), np.eye(4), atol=1e-9)


def test_noisy_chain_is_close_and_several_captures_average():
    errs = []
    for seed in range(3):
        bundle, dets, truth = make_synthetic(2, seed=seed, corner_noise_px=0.2, tracker_noise_mm=0.01, captures=3)
        r = run_pipeline(bundle, dets.images, detections=dets)
        errs.append(pose_difference(np.array(r["H_ccs_rcs"]), truth["H_ccs_rcs"]))
        # the sequential solution is the chordal/arithmetic mean of the per-capture results
        Hs = np.array([c["H_ccs_rcs"] for c in r["captures"]])
        np.testing.assert_allclose(np.array(r["sequential"]["H_ccs_rcs"])[:3, 3], Hs[:, :3, 3].mean(0), atol=1e-9)
        # the top-level one is the adjusted solution
        assert r["solution"] == "adjusted"
        assert r["H_ccs_rcs"] == r["adjusted"]["H_ccs_rcs"]
        assert [c["status"] for c in r["checks"] if c["status"] == "fail"] == []
        assert r["capture_spread"]["n"] == 3
    assert max(e[0] for e in errs) < 5.0 and max(e[1] for e in errs) < 0.3
    assert max(e[0] for e in errs) > 1e-4  # noise does show


def test_link_transform_is_inverse_product_of_plate_poses():
    bundle, dets, truth = make_synthetic(2, seed=5)
    r = run_pipeline(bundle, dets.images, detections=dets)
    for link in r["calibration_object"]["links"]:
        a, b = link["from"], link["to"]
        H_acs_a, H_acs_b = np.array(link[f"H_acs_{a}"]), np.array(link[f"H_acs_{b}"])
        np.testing.assert_allclose(link[f"H_{b}_{a}"], np.linalg.inv(H_acs_b) @ H_acs_a, atol=1e-9)
        H_true = inv_H(truth["H_tcs_p"][b]) @ truth["H_tcs_p"][a]
        np.testing.assert_allclose(link["H_to_from"], H_true, atol=1e-6)


def test_registration_residuals_match_hand_computation():
    bundle, dets, truth = make_synthetic(1, seed=2)
    doc = truth["doc"]
    # shift nest g by 0.3 mm in z of the tracker: the residuals are those of a rigid LSQ fit
    doc["tracker"]["nests"]["g"][2] += 0.3
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    r = run_pipeline(b2, dets.images, detections=dets)
    reg = r["calibration_object"]["registration"]
    H = np.array(r["calibration_object"]["H_p0_tcs"])
    for k in ("r", "g", "b"):
        exp = transform_points(H, doc["tracker"]["nests"][k])[0] - np.array(doc["nests_in_reference_plate"][k])
        np.testing.assert_allclose(reg["residuals_mm"][k], exp, atol=1e-9)
    norms = np.array([reg["residual_norms_mm"][k] for k in ("r", "g", "b")])
    assert reg["rms_mm"] == pytest.approx(np.sqrt(np.mean(norms**2)))
    assert reg["max_mm"] == pytest.approx(norms.max())
    # sum of residual vectors of an unweighted rigid fit is zero (centroids coincide)
    np.testing.assert_allclose(sum(np.array(v) for v in reg["residuals_mm"].values()), 0, atol=1e-9)
    assert 0.05 < reg["max_mm"] < 0.3


def test_chain_not_connected_names_the_plates():
    bundle, dets, truth = make_synthetic(2, seed=3)
    doc = truth["doc"]
    doc["chain"] = doc["chain"][:1]
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    with pytest.raises(ConsistencyError, match="no chain of images connects the reference plate P0 to the captured plate P2"):
        run_pipeline(b2, dets.images, detections=dets)


def test_chain_path_reverse_links():
    class L:
        def __init__(self, a, b):
            self.frm, self.to = a, b
    assert chain_path([L("P1", "P0"), L("P1", "P2")], "P0", "P2") == ["P0", "P1", "P2"]


def test_nest_names_must_match():
    bundle, dets, truth = make_synthetic(1, seed=4)
    doc = truth["doc"]
    doc["tracker"]["nests"]["x"] = doc["tracker"]["nests"].pop("b")
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    with pytest.raises(ConsistencyError, match=r"nest names differ: plate has \['b', 'g', 'r'\], tracker has \['g', 'r', 'x'\]"):
        run_pipeline(b2, dets.images, detections=dets)


def test_collinear_nests_refused():
    bundle, dets, truth = make_synthetic(1, seed=4)
    doc = truth["doc"]
    doc["nests_in_reference_plate"] = {"r": [0, 0, 0], "g": [50, 0, 0], "b": [100, 0, 0]}
    doc["tracker"]["nests"] = {"r": [0, 0, 0], "g": [50, 0, 0], "b": [100, 0, 0]}
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    with pytest.raises(GeometryError, match="collinear") as e:
        run_pipeline(b2, dets.images, detections=dets)
    assert e.value.field == "nests_in_reference_plate"  # the plate side is tested first


def test_nest_distance_mismatch_says_units():
    bundle, dets, truth = make_synthetic(1, seed=4)
    doc = truth["doc"]
    doc["tracker"]["nests"] = {k: (np.array(v) / 1000.0).tolist() for k, v in doc["tracker"]["nests"].items()}
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    with pytest.raises(ConsistencyError, match="units may be wrong"):
        run_pipeline(b2, dets.images, detections=dets)


def test_robot_pose_formula():
    H = robot_pose_from_reflector([1000, 2000, 300], 30.0, [-150, 80, 600])
    R = Rz_deg(30.0)
    np.testing.assert_allclose(transform_points(H, [-150, 80, 600])[0], [1000, 2000, 300], atol=1e-9)
    np.testing.assert_allclose(H[:3, :3], R)


def test_heading_alignment_circle_fit():
    rng = np.random.default_rng(0)
    r_rcs = np.array([-150.0, 80.0, 600.0])
    c = np.array([3000.0, -1200.0])
    offset = 37.2
    readings = []
    for imu in np.linspace(-170, 160, 12):
        yaw = imu + offset
        p = np.r_[c, 0.0] + Rz_deg(yaw) @ r_rcs
        readings.append((p + rng.normal(scale=0.02, size=3), imu + rng.normal(scale=0.005)))
    ha = align_heading(readings, r_rcs)
    assert ha.offset_deg == pytest.approx(offset, abs=0.02)
    np.testing.assert_allclose(ha.centre_tcs, c, atol=0.1)
    assert ha.radius_mm == pytest.approx(np.linalg.norm(r_rcs[:2]), abs=0.1)
    with pytest.raises(GeometryError, match="rotation axis"):
        align_heading(readings, np.array([0.0, 0.0, 600.0]))


def test_imu_heading_in_bundle_gives_same_result_as_yaw():
    bundle, dets, truth = make_synthetic(1, seed=6, shots=4)
    doc = truth["doc"]
    ref = run_pipeline(bundle, dets.images, detections=dets)
    offset = 21.5
    r_rcs = np.array(doc["robot"]["reflector_rcs"])
    c = np.array([2500.0, 1000.0])
    doc["heading_alignment"] = {"readings": [
        {"reflector_tcs": (np.r_[c, 0.0] + Rz_deg(imu + offset) @ r_rcs).tolist(), "imu_yaw_deg": imu}
        for imu in np.linspace(0, 300, 8)]}
    for pose in [c["robot_pose"] for c in doc["captures"]] + [s["robot_pose"] for s in doc["evaluation"]["shots"]]:
        pose["imu_yaw_deg"] = pose.pop("yaw_deg") - offset
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    r = run_pipeline(b2, dets.images, detections=dets)
    dt, dr = pose_difference(np.array(r["H_ccs_rcs"]), np.array(ref["H_ccs_rcs"]))
    assert dt < 1e-6 and dr < 1e-7
    assert r["heading_alignment"]["offset_deg"] == pytest.approx(offset, abs=1e-6)


def test_triangulation_of_rays():
    X = np.array([10.0, 20.0, 30.0])
    origins = np.array([[0, -300, -500.0], [200, 100, -450.0], [-150, 50, -520.0]])
    dirs = (X - origins) / np.linalg.norm(X - origins, axis=1, keepdims=True)
    Y, d = triangulate_rays(origins, dirs)
    np.testing.assert_allclose(Y, X, atol=1e-9)
    assert d.max() < 1e-9
    with pytest.raises(GeometryError, match="parallel"):
        triangulate_rays(origins[:2], np.array([dirs[0], dirs[0]]))


# ---- evaluation metrics, checked by independent computation --------------------------------
def test_evaluate_shot_hand_values():
    from chaincal.geometry import CameraModel
    cam = CameraModel(np.array([[1000.0, 0, 500], [0, 1000, 400], [0, 0, 1]]), [], 1000, 800)
    H_ccs_rcs = np.eye(4)
    H_tcs_rcs = np.eye(4)
    # point 2 m straight ahead, 10 mm to the right of the pixel's ray through the centre
    r = evaluate_shot(H_ccs_rcs, H_tcs_rcs, np.array([10.0, 0.0, 2000.0]), np.array([500.0, 400.0]), cam)
    assert r["e_perp_mm"] == pytest.approx(10.0, abs=1e-9)  # distance from the optical axis
    assert r["delta_px"][0] == pytest.approx(5.0) and r["delta_px"][1] == pytest.approx(0.0, abs=1e-9)
    assert r["e_px"] == pytest.approx(5.0)


def test_precision_against_independent_computation():
    rng = np.random.default_rng(1)
    base = make_H(Rotation.from_euler("xyz", [90, 0, 90], degrees=True).as_matrix(), [100, -50, 300])
    Hs = []
    for _ in range(4):
        d = make_H(Rotation.from_rotvec(rng.normal(scale=0.004, size=3)).as_matrix(), rng.normal(scale=2, size=3))
        Hs.append(base @ d)
    Hs = np.array(Hs)
    p = precision(Hs, ["a", "b", "c", "d"])
    t = Hs[:, :3, 3]
    rms_t = np.sqrt(np.mean(np.sum((t - t.mean(0)) ** 2, axis=1)))
    assert p["rms_translation_mm"] == pytest.approx(rms_t)
    Rm = Rotation.from_matrix(Hs[:, :3, :3]).mean()
    ang = [(Rm.inv() * Rotation.from_matrix(H[:3, :3])).magnitude() for H in Hs]
    assert p["rms_rotation_deg"] == pytest.approx(np.degrees(np.sqrt(np.mean(np.square(ang)))))
    pair = max(np.linalg.norm(t[i] - t[j]) for i in range(4) for j in range(4))
    assert p["max_pair_translation_mm"] == pytest.approx(pair)
    pr = max((Rotation.from_matrix(Hs[i, :3, :3]).inv() * Rotation.from_matrix(Hs[j, :3, :3])).magnitude()
             for i in range(4) for j in range(4))
    assert p["max_pair_rotation_deg"] == pytest.approx(np.degrees(pr))
    np.testing.assert_allclose(p["deviations_mm"]["c"], t[2] - t.mean(0))


def test_accuracy_summary_counts_within_10mm():
    bundle, dets, truth = make_synthetic(1, seed=8, shots=5)
    H = truth["H_ccs_rcs"]
    # perturb the calibration by 6 mm and 15 mm along CCS x: e_perp grows accordingly
    cals = [("good", H), ("6mm", make_H(np.eye(3), [6, 0, 0]) @ H), ("15mm", make_H(np.eye(3), [15, 0, 0]) @ H)]
    acc = accuracy(cals, bundle)
    by = {}
    for p in acc["pairs"]:
        by.setdefault(p["calibration"], []).append(p["e_perp_mm"])
    assert max(by["good"]) < 1e-6
    assert all(4.5 < e < 6.01 for e in by["6mm"])
    assert all(11 < e < 15.01 for e in by["15mm"])
    s = acc["summary"]
    assert s["n"] == 15 and s["n_within_10mm"] == 10
    assert s["percent_within_10mm"] == pytest.approx(100 * 10 / 15)
    allv = np.array([p["e_perp_mm"] for p in acc["pairs"]])
    assert s["e_perp_mm"]["median"] == pytest.approx(np.median(allv))
    assert s["e_perp_mm"]["rms"] == pytest.approx(np.sqrt(np.mean(allv**2)))


def test_nest_stereo_recovers_nests_and_result():
    bundle, dets, truth = make_synthetic(1, seed=9)
    ref = run_pipeline(bundle, dets.images, detections=dets)
    b2, d2, t2 = make_synthetic(1, seed=9, nest_stereo=18.0)
    r = run_pipeline(b2, d2.images, detections=d2)
    for k, v in truth["doc"]["nests_in_reference_plate"].items():
        np.testing.assert_allclose(r["calibration_object"]["nests_p0_mm"][k], v, atol=1e-6)
    dt, dr = pose_difference(np.array(r["H_ccs_rcs"]), np.array(ref["H_ccs_rcs"]))
    assert dt < 1e-6 and dr < 1e-7
    # the wrong sign of the offset moves the nests by 2 D and the registration notices
    doc = t2["doc"]
    doc["nest_stereo"]["reflector_offset_mm"] = -18.0
    b3 = Bundle.model_validate(doc)
    d2.bundle = b3
    r3 = run_pipeline(b3, d2.images, detections=d2)
    z = [r3["calibration_object"]["nests_p0_mm"][k][2] for k in "rgb"]
    np.testing.assert_allclose(z, [-18.0 + 36.0] * 3, atol=1e-6)


def test_robot_pose_given_whole_equals_reflector_and_yaw():
    bundle, dets, truth = make_synthetic(2, seed=12)
    ref = run_pipeline(bundle, dets.images, detections=dets)
    doc = truth["doc"]
    for c, H in zip(doc["captures"], ref["captures"]):
        c["robot_pose"] = {"H_tcs_rcs": H["H_tcs_rcs"]}
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    r = run_pipeline(b2, dets.images, detections=dets)
    np.testing.assert_allclose(r["H_ccs_rcs"], ref["H_ccs_rcs"], atol=1e-9)
    doc["captures"][0]["robot_pose"] = {"H_tcs_rcs": (np.array(ref["captures"][0]["H_tcs_rcs"]) * 1.01).tolist()}
    from chaincal.bundle import parse_session
    from chaincal.errors import BundleError
    with pytest.raises(BundleError, match=r"captures\[0\]\.robot_pose: H_tcs_rcs must be a 4x4 rigid transform"):
        parse_session(doc)


def _with_bad_extra_image(n: int, seed: int, keep_good: bool):
    """A synthetic chain whose link 1 has a second image that shows only P1 (P0 out of view);
    without ``keep_good`` link 1's first image lacks P0 too."""
    from chaincal.bundle import ImageSource

    bundle, dets, truth = make_synthetic(n, seed=seed)
    doc = truth["doc"]
    first = doc["chain"][0]["image"]
    doc["chain"].insert(1, {"image": "chain/extra.png", "camera": "aux", "plates": ["P0", "P1"]})
    dets.cache["chain/extra.png"] = {"P1": dets.cache[first]["P1"]}
    if not keep_good:
        dets.cache[first] = {"P1": dets.cache[first]["P1"]}
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    dets.images = ImageSource.from_dict({k: k.encode() for k in dets.cache})
    return b2, dets, truth


def test_redundant_bad_chain_image_is_left_out_with_a_warning():
    b2, dets, truth = _with_bad_extra_image(2, 21, keep_good=True)
    r = run_pipeline(b2, dets.images, detections=dets)
    dt, dr = pose_difference(np.array(r["H_ccs_rcs"]), truth["H_ccs_rcs"])
    assert dt < 1e-6 and dr < 1e-7
    co = r["calibration_object"]
    assert [l["image"] for l in co["links"]] == ["chain/01.png", "chain/02.png"]
    assert [l["index"] for l in co["links"]] == [0, 2]  # positions in the bundle's chain
    assert [x["image"] for x in co["left_out"]] == ["chain/extra.png"]
    warn = [c for c in r["checks"] if c["id"] == "chain.images"]
    assert len(warn) == 1 and warn[0]["status"] == "warn" and warn[0]["field"] == "chain[1]"
    assert "chain image chain/extra.png (P0 -> P1) was left out: plate P0 not found" in warn[0]["message"]


def test_chain_images_check_passes_on_clean_data():
    bundle, dets, truth = make_synthetic(2, seed=22)
    r = run_pipeline(bundle, dets.images, detections=dets)
    c = [c for c in r["checks"] if c["id"] == "chain.images"]
    assert [(x["status"], x["message"]) for x in c] == [("pass", "every chain image (2) links its two plates")]
    assert r["calibration_object"]["left_out"] == []


def test_a_link_without_a_usable_image_stops_the_run():
    from chaincal.errors import DetectionError

    b2, dets, truth = _with_bad_extra_image(2, 23, keep_good=False)
    with pytest.raises(DetectionError, match="plate P0 not found") as e:
        run_pipeline(b2, dets.images, detections=dets)
    assert e.value.file == "chain/01.png"
