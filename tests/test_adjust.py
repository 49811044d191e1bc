"""Joint adjustment: rendered scenes (vs the sequential pipeline), Monte Carlo, corrupted inputs."""
from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor

import cv2
import numpy as np
import pytest

from chaincal.adjust import AXES, AdjustSettings, adjust_result
from chaincal.bundle import Bundle, load_bundle
from chaincal.geometry import pose_difference
from chaincal.pipeline import PipelineSettings, run_pipeline
from chaincal.planner import evaluate_design, monte_carlo_runs, synthesize
from support.synth import make_synthetic

SEEDS = range(10)


def _render_and_adjust(args):
    scene, seed, root = args
    from chaincal.simulate import simulate_scene
    out = os.path.join(root, f"{scene}{seed}")
    truth = simulate_scene(scene, seed, out, scale=0.5, captures=3, images_per_link=2)
    _state_flat_floor(out)
    lb = load_bundle(out)
    res = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes, settings=PipelineSettings(adjust=False))
    adj = adjust_result(lb.bundle, res)
    T = np.array(truth["H_ccs_rcs"])
    return {"scene": scene, "seed": seed, "seq": pose_difference(np.array(res["H_ccs_rcs"]), T),
            "adj": pose_difference(np.array(adj["H_ccs_rcs"]), T), "outliers": adj["outliers"],
            "sigmas": adj["sigmas"]["H_ccs_rcs"], "dir": out}


def _state_flat_floor(folder) -> None:
    """The renderer's floor is flat: the bundle says so (``robot.floor_tilt_sigma_deg`` 0), so these
    scenes measure the adjustment in a perfect cell. (Silent about its floor, a bundle gets the
    default 0.05 deg prior; each pose's roll/pitch is then estimated, and on this flat floor the
    adjusted error is about the sequential one: Scene A 0.92 against 0.94 mm.)"""
    sj = os.path.join(folder, "session.json")
    with open(sj) as fh:
        doc = json.load(fh)
    doc["robot"]["floor_tilt_sigma_deg"] = 0.0
    with open(sj, "w") as fh:
        json.dump(doc, fh)


@pytest.fixture(scope="session")
def rendered(tmp_path_factory):
    """Scene A and B, 10 seeds each, 3 captures, 2 images per link, scale 0.5 (rendered once)."""
    root = str(tmp_path_factory.mktemp("adjust_scenes"))
    jobs = [(sc, s, root) for sc in "AB" for s in SEEDS]
    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as ex:
        return list(ex.map(_render_and_adjust, jobs))


@pytest.mark.parametrize("scene", ["A", "B"])
def test_adjusted_beats_sequential_on_rendered_scenes(rendered, scene):
    rows = [r for r in rendered if r["scene"] == scene]
    assert len(rows) == 10
    print(f"\nScene {scene} (scale 0.5, 3 captures, 2 images/link): error of H_ccs_rcs vs truth")
    print(f"{'seed':>4} {'seq mm':>8} {'adj mm':>8} {'seq deg':>8} {'adj deg':>8}")
    for r in rows:
        print(f"{r['seed']:>4} {r['seq'][0]:8.3f} {r['adj'][0]:8.3f} {r['seq'][1]:8.4f} {r['adj'][1]:8.4f}")
    seq = np.array([r["seq"] for r in rows]).mean(0)
    adj = np.array([r["adj"] for r in rows]).mean(0)
    print(f"mean {seq[0]:8.3f} {adj[0]:8.3f} {seq[1]:8.4f} {adj[1]:8.4f}  ratio {adj[0] / seq[0]:.2f} {adj[1] / seq[1]:.2f}")
    assert adj[0] <= 0.8 * seq[0]
    assert adj[1] <= 0.8 * seq[1]


def test_noise_free_synthetic_recovers_truth():
    bundle, dets, truth = make_synthetic(2, seed=3, captures=3)
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    adj = adjust_result(bundle, res, AdjustSettings(corner_sigma=0.1))
    dt, dr = pose_difference(np.array(adj["H_ccs_rcs"]), truth["H_ccs_rcs"])
    assert dt < 1e-5 and dr < 1e-6
    np.testing.assert_allclose(np.array(adj["H_rcs_ccs"]) @ np.array(adj["H_ccs_rcs"]), np.eye(4), atol=1e-9)
    assert adj["outliers"] == []
    C = np.array(adj["covariance"]["H_ccs_rcs"]["matrix"])
    assert C.shape == (6, 6) and np.all(np.linalg.eigvalsh(C) > 0)
    assert adj["covariance"]["H_ccs_rcs"]["order"] == AXES
    # the random budget adds up to the covariance diagonal
    tot = sum(np.array(g["H_ccs_rcs"]["sigma"]) ** 2 for g in adj["budget"]["groups"])
    np.testing.assert_allclose(tot, np.diag(C), rtol=1e-6)
    names = {g["group"] for g in adj["budget"]["groups"]}
    assert {"chain link P0-P1", "chain link P1-P2", "robot captures", "tracker registration",
            "robot pose readings"} <= names


def test_systematic_terms_add_to_the_budget():
    bundle, dets, truth = synthesize({"scene": "A", "scale": 0.5}, noise=False)
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    base = adjust_result(bundle, res, AdjustSettings.random_only(corner_sigma=0.1, lsq_max_nfev=0))
    s = AdjustSettings.random_only(corner_sigma=0.1, lsq_max_nfev=0, robot_tilt_systematic_deg=0.02,
                                   plate_scale_ppm=100.0, tracker_levelling_deg=0.005)
    sysd = adjust_result(bundle, res, s)
    kinds = {g["group"]: g["kind"] for g in sysd["budget"]["groups"]}
    for g in ("systematic: floor tilt (common to the poses)", "systematic: plate print scale",
              "systematic: tracker levelling"):
        assert kinds[g] == "systematic"
    C0 = np.array(base["covariance"]["H_ccs_rcs"]["matrix"])
    C1 = np.array(sysd["covariance"]["H_ccs_rcs"]["matrix"])
    assert np.all(np.diag(C1) >= np.diag(C0) - 1e-15) and np.trace(C1) > 1.05 * np.trace(C0)
    np.testing.assert_allclose(sysd["covariance"]["random"]["H_ccs_rcs"], C0, rtol=1e-6, atol=1e-12)


def test_predicted_sigma_matches_monte_carlo():
    """200 Monte Carlo runs (perturbed exact observations): sigma within 20 %, 95 % coverage."""
    design = {"scene": "A", "scale": 0.5, "images_per_link": 2, "captures": 3, "corner_sigma_px": 0.1}
    pred = evaluate_design(design)["predicted"]["sigmas"]
    sig = np.r_[pred["rotation_deg"], pred["translation_mm"]]
    mc = monte_carlo_runs(design, 200, rng_seed=7)
    std = np.array(mc["adjusted"]["std"])
    print("\naxis   predicted   MC std   ratio")
    for a, p, m in zip(AXES, sig, std):
        print(f"{a:>4} {p:11.5f} {m:9.5f} {m / p:7.3f}")
    print(f"coverage of the 95 % region: {mc['coverage_95']:.3f}")
    assert np.all(np.abs(std / sig - 1) <= 0.2)
    assert 0.90 <= mc["coverage_95"] <= 0.99


def _noisy_design(seed=4):
    design = {"scene": "A", "scale": 0.5, "seed": seed, "corner_sigma_px": 0.1}
    bundle, dets, truth = synthesize(design, noise=True)
    return design, bundle, dets, truth


def test_nest_off_by_2mm_is_flagged_and_harmless():
    design, bundle, dets, truth = _noisy_design()
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    good = adjust_result(bundle, res)
    doc = bundle.model_dump(mode="json", exclude_none=True)
    p = {k: np.array(v) for k, v in doc["tracker"]["nests"].items()}
    d = p["g"] - 0.5 * (p["r"] + p["b"])  # in the nest plane, away from the others
    doc["tracker"]["nests"]["g"] = (p["g"] + 2.0 * d / np.linalg.norm(d)).tolist()
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    # the sequential pipeline refuses nest distances off by > 1 mm by default; loosen it
    res2 = run_pipeline(b2, dets.images, detections=dets,
                        settings=PipelineSettings(nest_distance_tolerance_mm=5.0, adjust=False))
    adj = adjust_result(b2, res2)
    flagged = [o for o in adj["outliers"] if o["kind"] == "nest"]
    assert [o["nest"] for o in flagged] == ["g"]
    T = truth["H_ccs_rcs"]
    e_seq = pose_difference(np.array(res2["H_ccs_rcs"]), T)
    e_adj = pose_difference(np.array(adj["H_ccs_rcs"]), T)
    e_good = pose_difference(np.array(good["H_ccs_rcs"]), T)
    print(f"\nnest g + 2 mm: sequential {e_seq}, adjusted {e_adj}, adjusted without corruption {e_good}")
    assert e_adj[0] < e_good[0] + 0.3 and e_adj[1] < e_good[1] + 0.01
    assert e_seq[0] > e_adj[0]


def _flip(H, obj, px, cam):
    n, rv, tv, _ = cv2.solvePnPGeneric(obj.reshape(-1, 1, 3), px.reshape(-1, 1, 2), cam.K, cam.dist,
                                       flags=cv2.SOLVEPNP_IPPE)
    cands = [np.vstack([np.hstack([cv2.Rodrigues(rv[k])[0], tv[k].reshape(3, 1)]), [0, 0, 0, 1]]) for k in range(n)]
    return max(cands, key=lambda C: pose_difference(C, H)[1])


def test_flipped_start_pose_and_bad_corners_are_flagged(rendered):
    r = next(x for x in rendered if x["scene"] == "A" and x["seed"] == 1)
    lb = load_bundle(r["dir"])
    truth = json.loads(open(os.path.join(r["dir"], "truth.json")).read())
    res = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes, settings=PipelineSettings(adjust=False))
    link = res["calibration_object"]["links"][1]
    plate = link["to"]
    cam = lb.bundle.cameras[link["camera"]].model_obj()
    det = link["detections"][plate]
    ids = np.array(det["ids"])
    obj = lb.bundle.plates[plate].corners_mm()[ids]
    px = np.array(det["corners_px"])
    H = np.array(link[f"H_acs_{plate}"])
    Hf = _flip(H, obj, px, cam)
    assert pose_difference(Hf, H)[1] > 1.0
    link[f"H_acs_{plate}"] = Hf.tolist()
    # and three corners of another chain image 4 px off
    l3 = res["calibration_object"]["links"][2]
    p3 = l3["from"]
    bad_ids = l3["detections"][p3]["ids"][5:8]
    for k in range(5, 8):
        l3["detections"][p3]["corners_px"][k][0] += 4.0
    adj = adjust_result(lb.bundle, res)
    starts = [o for o in adj["outliers"] if o["kind"] == "start_pose"]
    assert [(o["image"], o["plate"]) for o in starts] == [(link["image"], plate)]
    corners = {(o["image"], o["plate"], o["corner_id"]) for o in adj["outliers"] if o["kind"] == "corner"}
    assert {(l3["image"], p3, i) for i in bad_ids} <= corners
    e = pose_difference(np.array(adj["H_ccs_rcs"]), np.array(truth["H_ccs_rcs"]))
    assert e[0] < r["adj"][0] + 0.3 and e[1] < r["adj"][1] + 0.01


def test_result_block_fields(rendered):
    r = next(x for x in rendered if x["scene"] == "B" and x["seed"] == 0)
    lb = load_bundle(r["dir"])
    res = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes, settings=PipelineSettings(adjust=False))
    adj = adjust_result(lb.bundle, res)
    json.dumps(adj, allow_nan=False)
    for k in ("H_ccs_rcs", "H_rcs_ccs", "covariance", "sigmas", "budget", "outliers", "residuals", "settings",
              "sequential", "variance_factor"):
        assert k in adj
    assert len(adj["sigmas"]["translation_mm"]) == 3 and len(adj["sigmas"]["rotation_deg"]) == 3
    assert 0.7 < adj["variance_factor"] < 1.3
    groups = [g["group"] for g in adj["budget"]["groups"]]
    assert {"chain link P0-P1", "chain link P1-P2", "chain link P2-P3"} <= set(groups)
    assert len(adj["residuals"]["corners"]) == 2 * 6 + 3
