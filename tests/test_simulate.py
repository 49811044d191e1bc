"""Tests of the synthetic bundle generator (the backend/chaincal/simulate package)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from chaincal.geometry import CameraModel, Rz_deg, inv_H, make_H, pose_difference, transform_points
from chaincal.simulate import simulate_scene, tracker_sigma_mm
from chaincal.targets import PlateSpec, detect_plates, estimate_pose

SCALE = 0.5  # small enough to be fast, large enough for the 5x5 markers of P0


def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def _cameras(session: dict) -> dict[str, CameraModel]:
    return {k: CameraModel(_arr(v["K"]), _arr(v["dist"]), v["width"], v["height"])
            for k, v in session["cameras"].items()}


def _plates(session: dict) -> dict[str, PlateSpec]:
    return {k: PlateSpec(**v) for k, v in session["plates"].items()}


def _H_tcs_rcs(pose: dict, reflector_rcs, yaw_offset: float = 0.0) -> np.ndarray:
    yaw = pose["yaw_deg"] if "yaw_deg" in pose else pose["imu_yaw_deg"] + yaw_offset
    R = Rz_deg(yaw)
    return make_H(R, _arr(pose["reflector_tcs"]) - R @ _arr(reflector_rcs))


@pytest.fixture(scope="module")
def bundle_a(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene_a")
    truth = simulate_scene("A", 1, out, scale=SCALE, captures=2, shots=3)
    return out, truth


@pytest.fixture(scope="module")
def bundle_b(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene_b")
    truth = simulate_scene("B", 2, out, scale=SCALE, captures=1, imu=True, shots=2)
    return out, truth


@pytest.fixture(scope="module")
def bundle_exact(tmp_path_factory):
    """Noise-free Scene A at a tiny scale (only the geometry matters here)."""
    out = tmp_path_factory.mktemp("scene_exact")
    truth = simulate_scene("A", 5, out, scale=0.1, captures=3, shots=4, imu=True,
                           nest_stereo=True, noise=False)
    return out, truth


@pytest.mark.parametrize("which", ["bundle_a", "bundle_b"])
def test_files_and_schema(which, request):
    out, truth = request.getfixturevalue(which)
    s = json.loads((out / "session.json").read_text())
    assert s["format"] == "chaincal-bundle/1"
    assert s["units"] == {"length": "mm", "angle": "deg"}
    scene = truth["scene"]
    n_plates = 3 if scene == "A" else 4
    assert list(s["plates"]) == [f"P{k}" for k in range(n_plates)]
    assert s["reference_plate"] == "P0"
    assert len(s["chain"]) == n_plates - 1
    for i, c in enumerate(s["chain"]):
        assert c["camera"] == "aux"
        assert c["plates"] == [f"P{i}", f"P{i + 1}"]
        assert (out / c["image"]).is_file()
    cam = s["cameras"]["robot"]
    assert cam["model"] == "opencv"
    assert (cam["width"], cam["height"]) == (round(5328 * SCALE), round(4608 * SCALE))
    assert math.isclose(cam["K"][0][0], 12 / 0.00274 * SCALE)
    aux = s["cameras"]["aux"]
    assert (aux["width"], aux["height"]) == (round(5136 * SCALE), round(3856 * SCALE))
    assert len(aux["dist"]) == 5 and len(cam["dist"]) == 5
    first_ids = [p["first_marker_id"] for p in s["plates"].values()]
    assert len(set(first_ids)) == n_plates
    assert set(s["nests_in_reference_plate"]) == {"r", "g", "b"}
    assert all(v[2] < 0 for v in s["nests_in_reference_plate"].values())  # in front of the board
    assert set(s["tracker"]["nests"]) == {"r", "g", "b"}
    assert len(s["robot"]["reflector_rcs"]) == 3
    for c in s["captures"]:
        assert c["plate"] == f"P{n_plates - 1}" and c["camera"] == "robot"
        assert (out / c["image"]).is_file()
        img = cv2.imread(str(out / c["image"]), cv2.IMREAD_UNCHANGED)
        assert img.dtype == np.uint8 and img.shape == (cam["height"], cam["width"])
        assert set(c["robot_pose"]) == ({"reflector_tcs", "imu_yaw_deg"} if scene == "B"
                                        else {"reflector_tcs", "yaw_deg"})
    ev = s["evaluation"]
    assert len(ev["reference_point_tcs"]) == 3
    for shot in ev["shots"]:
        u, v = shot["point_px"]
        assert 0 <= u < cam["width"] and 0 <= v < cam["height"]
    if scene == "B":
        assert len(s["heading_alignment"]["readings"]) >= 10
    for key in ("H_ccs_rcs", "H_pn_p0", "H_p0_tcs", "H_tcs_p", "captures", "nests_p0",
                "heading_offset_deg", "reference_point_tcs", "scene", "seed"):
        assert key in truth
    assert json.loads((out / "truth.json").read_text())["H_pn_p0"] == truth["H_pn_p0"]


@pytest.mark.parametrize("which", ["bundle_a", "bundle_b"])
def test_chain_images_detect_and_agree_with_truth(which, request):
    out, truth = request.getfixturevalue(which)
    s = json.loads((out / "session.json").read_text())
    plates, cams = _plates(s), _cameras(s)
    H_tcs_p = {k: _arr(v) for k, v in truth["H_tcs_p"].items()}
    link_est = {}
    for c, tc in zip(s["chain"], truth["chain"]):
        img = cv2.imread(str(out / c["image"]), cv2.IMREAD_GRAYSCALE)
        det = detect_plates(img, plates)
        H_acs_tcs = inv_H(_arr(tc["H_tcs_acs"]))
        poses = {}
        for p in c["plates"]:
            assert p in det, f"{c['image']}: plate {p} not detected"
            spec = plates[p]
            assert all(spec.first_marker_id <= m <= spec.last_marker_id for m in det[p].marker_ids)
            assert det[p].n >= 0.8 * spec.n_corners
            pose = estimate_pose(det[p], cams["aux"], c["image"])
            assert pose.rms_px < 0.5, (c["image"], p, pose.rms_px)
            dt, dr = pose_difference(pose.H_cam_plate, H_acs_tcs @ H_tcs_p[p])
            assert dt < 3.0 and dr < 0.2, (c["image"], p, dt, dr)
            poses[p] = pose.H_cam_plate
        a, b = c["plates"]
        link_est[(a, b)] = inv_H(poses[b]) @ poses[a]  # H_pb_pa
    # composed chain agrees with the truth H_pn_p0
    names = list(plates)
    H = np.eye(4)
    for a, b in zip(names[:-1], names[1:]):
        truth_link = inv_H(H_tcs_p[b]) @ H_tcs_p[a]
        dt, dr = pose_difference(link_est[(a, b)], truth_link)
        assert dt < 3.0 and dr < 0.2
        H = link_est[(a, b)] @ H
    dt, dr = pose_difference(H, _arr(truth["H_pn_p0"]))
    assert dt < 5.0 and dr < 0.3


def test_scene_geometry(bundle_a, bundle_b):
    for out, truth in (bundle_a, bundle_b):
        H_tcs_p = {k: _arr(v) for k, v in truth["H_tcs_p"].items()}
        names = list(H_tcs_p)
        c = {k: transform_points(H, [[*(_arr(truth["plates"][k]["squares"])
                                       * truth["plates"][k]["square_mm"] / 2), 0]])[0]
             for k, H in H_tcs_p.items()}
        d = np.linalg.norm(c[names[0]] - c[names[-1]])
        expect = 900 if truth["scene"] == "A" else 1300
        assert abs(d - expect) < 150, d
        # truth chain composes
        H = inv_H(H_tcs_p[names[-1]]) @ H_tcs_p[names[0]]
        assert np.allclose(H, _arr(truth["H_pn_p0"]), atol=1e-9)
        assert np.allclose(inv_H(H_tcs_p[names[0]]), _arr(truth["H_p0_tcs"]), atol=1e-9)
    # Scene B: reference plate turned by ~180 deg about the vertical compared to the observed one
    _, tb = bundle_b
    n0 = -_arr(tb["H_tcs_p"]["P0"])[:3, 2]
    n3 = -_arr(tb["H_tcs_p"]["P3"])[:3, 2]
    assert n0[:2] @ n3[:2] < -0.5


def test_robot_captures_consistent(bundle_a):
    out, truth = bundle_a
    s = json.loads((out / "session.json").read_text())
    plates, cams = _plates(s), _cameras(s)
    H_ccs_rcs = _arr(truth["H_ccs_rcs"])
    R = H_ccs_rcs[:3, :3]
    # camera looks roughly horizontally forward (CCS z close to RCS x, in the horizontal plane)
    z_rcs = R.T @ [0, 0, 1]
    assert z_rcs[0] > 0.95 and abs(z_rcs[2]) < 0.1
    for c, tc in zip(s["captures"], truth["captures"]):
        H_tcs_rcs = _arr(tc["H_tcs_rcs"])
        # zero roll/pitch; reading consistent with the truth within the noise
        assert np.allclose(H_tcs_rcs[:3, 2], [0, 0, 1], atol=1e-12)
        H_read = _H_tcs_rcs(c["robot_pose"], s["robot"]["reflector_rcs"])
        dt, dr = pose_difference(H_read, H_tcs_rcs)
        assert dt < 1.0 and dr < 0.1
        img = cv2.imread(str(out / c["image"]), cv2.IMREAD_GRAYSCALE)
        det = detect_plates(img, plates)
        pose = estimate_pose(det[c["plate"]], cams["robot"], c["image"])
        assert pose.rms_px < 0.5
        H_true = H_ccs_rcs @ inv_H(H_tcs_rcs) @ _arr(truth["H_tcs_p"][c["plate"]])
        dt, dr = pose_difference(pose.H_cam_plate, H_true)
        assert 1000 < np.linalg.norm(H_true[:3, 3]) < 1600
        assert dt < 3.0 and dr < 0.2


def test_noise_free_readings(bundle_exact):
    out, truth = bundle_exact
    s = json.loads((out / "session.json").read_text())
    H_tcs_p0 = inv_H(_arr(truth["H_p0_tcs"]))
    for k, p in truth["nests_p0"].items():
        assert np.allclose(s["tracker"]["nests"][k], transform_points(H_tcs_p0, p)[0], atol=1e-9)
    off = truth["heading_offset_deg"]
    refl = s["robot"]["reflector_rcs"]
    H_ccs_rcs = _arr(truth["H_ccs_rcs"])
    for c, tc in zip(s["captures"], truth["captures"]):
        assert np.allclose(_H_tcs_rcs(c["robot_pose"], refl, off), _arr(tc["H_tcs_rcs"]), atol=1e-9)
    # heading alignment: turning on the spot about a vertical axis through a fixed point
    hr = s["heading_alignment"]["readings"]
    pts = _arr([r["reflector_tcs"] for r in hr])
    centre = _arr(truth["heading_alignment"]["centre_tcs"])
    for r in hr:
        R = Rz_deg(r["imu_yaw_deg"] + off)
        assert np.allclose(r["reflector_tcs"], centre + R @ _arr(refl), atol=1e-9)
    assert np.ptp(pts[:, 2]) < 1e-9
    # evaluation: point_px is the exact projection through the true calibration
    cam = _cameras(s)["robot"]
    p_ref = _arr(s["evaluation"]["reference_point_tcs"])
    assert np.allclose(p_ref, truth["reference_point_tcs"])
    for shot in s["evaluation"]["shots"]:
        H = H_ccs_rcs @ inv_H(_H_tcs_rcs(shot["robot_pose"], refl, off))
        p_c = transform_points(H, p_ref)[0]
        assert 1500 < p_c[2] < 4500
        assert np.allclose(cam.project(p_c[None])[0], shot["point_px"], atol=1e-6)
    # nest stereo: pixel = projection of the nest surface point (reflector centre + D e_z)
    ns = s["nest_stereo"]
    D = ns["reflector_offset_mm"]
    assert "nests_in_reference_plate" not in s and len(ns["images"]) >= 2
    aux = _cameras(s)["aux"]
    for im, ti in zip(ns["images"], truth["nest_stereo"]):
        assert (out / im["image"]).is_file()
        H_acs_p0 = inv_H(_arr(ti["H_tcs_acs"])) @ H_tcs_p0
        for k, p in truth["nests_p0"].items():
            uv = aux.project_H(H_acs_p0, _arr(p) + [0, 0, D])[0]
            assert np.allclose(uv, im["nests_px"][k], atol=1e-6)
            assert 0 <= uv[0] < aux.width and 0 <= uv[1] < aux.height


def test_noise_levels(bundle_a):
    out, truth = bundle_a
    s = json.loads((out / "session.json").read_text())
    H_tcs_p0 = inv_H(_arr(truth["H_p0_tcs"]))
    for k, p in truth["nests_p0"].items():
        true = transform_points(H_tcs_p0, p)[0]
        err = np.abs(_arr(s["tracker"]["nests"][k]) - true)
        assert np.all(err < 6 * tracker_sigma_mm(np.linalg.norm(true)))
        assert np.any(err > 0)


def test_deterministic_and_images_per_link(tmp_path):
    t1 = simulate_scene("A", 7, tmp_path / "a", scale=0.1, images_per_link=2)
    t2 = simulate_scene("A", 7, tmp_path / "b", scale=0.1, images_per_link=2)
    assert t1["H_ccs_rcs"] == t2["H_ccs_rcs"] and t1["H_tcs_p"] == t2["H_tcs_p"]
    s = json.loads((tmp_path / "a" / "session.json").read_text())
    assert [c["plates"] for c in s["chain"]] == [["P0", "P1"]] * 2 + [["P1", "P2"]] * 2
    assert len({c["image"] for c in s["chain"]}) == 4
    t3 = simulate_scene("A", 8, tmp_path / "c", scale=0.1)
    assert t3["H_ccs_rcs"] != t1["H_ccs_rcs"]


def test_unknown_scene(tmp_path):
    with pytest.raises(ValueError):
        simulate_scene("C", 1, tmp_path)


def test_chain_images_show_both_plates_usably(tmp_path):
    """Every chain image the simulator writes gives a usable pose of both plates of its link
    (Scene A seed 1 at scale 0.25 with 2 images per link first drew a view of link 1 in which P0
    showed 1 corner)."""
    from chaincal.bundle import load_bundle

    simulate_scene("A", 1, tmp_path, scale=0.25, captures=1, images_per_link=2)
    b = load_bundle(tmp_path).bundle
    assert len(b.chain) == 4
    cam = b.cameras["aux"].model_obj()
    for c in b.chain:
        img = cv2.imread(str(tmp_path / c.image), cv2.IMREAD_GRAYSCALE)
        dets = detect_plates(img, {p: b.plates[p] for p in c.plates})
        for p in c.plates:
            assert estimate_pose(dets[p], cam, c.image).n >= 6, (c.image, p)
