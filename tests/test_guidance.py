"""Next-best-view guidance on rendered sessions: the predicted sigma after adding a candidate
against the sigma of the re-run adjustment once the simulator has rendered it into the bundle.

Scenes A and B start from 1 image per link and 1 capture (scale 0.4) with 2 evaluation shots;
"A-stereo" is Scene A with its nests from stereo images (``chaincal simulate --nest-stereo``).
For every kind of candidate offered (chain image, capture, nest stereo image, evaluation shot)
its best one and the lowest-ranked one are rendered (``add_view``, what ``chaincal simulate
--into --add`` does) and the bundle is computed again; the plates (and nests, and reference
point) of every rendered candidate must be detected.
"""
import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from chaincal.adjust import AdjustSettings
from chaincal.bundle import load_bundle
from chaincal.guidance import DEFAULT_TARGET, Session, next_best
from chaincal.pipeline import run_pipeline
from chaincal.simulate import simulate_scene
from chaincal.adjust.observations import stereo_sigma
from chaincal.simulate.addview import add_view
from chaincal.targets import detect_plates

SCALE = 0.4
SEEDS = {"A": 1, "B": 2}


def _run(folder):
    lb = load_bundle(folder)
    return lb.bundle, run_pipeline(lb.bundle, lb.images)


def _sigma(res):
    sg = res["adjusted"]["sigmas"]["H_ccs_rcs"]
    return float(np.linalg.norm(sg["translation_mm"])), float(np.linalg.norm(sg["rotation_deg"]))


@pytest.fixture(scope="module", params=["A", "B", "A-stereo"])
def session(request, tmp_path_factory):
    scene = request.param
    out = tmp_path_factory.mktemp(f"guide_{scene}")
    if scene == "A-stereo":  # through the command line, as an operator would simulate it
        p = subprocess.run([sys.executable, "-m", "chaincal.cli", "simulate", "--scene", "A", "--seed", "1",
                            "--out", str(out), "--scale", str(SCALE), "--captures", "1", "--shots", "0",
                            "--nest-stereo"], capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
    else:
        simulate_scene(scene, SEEDS[scene], out, scale=SCALE, captures=1, images_per_link=1, shots=2)
    bundle, res = _run(out)
    return scene, out, bundle, res, next_best(bundle, res, limit=1000)  # every candidate, ranked


def _kinds(scene):
    return {"chain_image", "capture"} | ({"nest_stereo"} if scene == "A-stereo" else {"shot"})


def test_current_sigma_is_the_adjustments(session):
    _, _, bundle, res, nb = session
    t, r = _sigma(res)
    assert nb["current"]["translation_mm"] == pytest.approx(t, rel=1e-6)
    assert nb["current"]["rotation_deg"] == pytest.approx(r, rel=1e-6)
    assert nb["target"] == DEFAULT_TARGET
    assert nb["current"]["reached"] == (t <= 1.0 and r <= 0.05)


def test_consider_terms_flow_into_the_prediction(session):
    """With systematic terms the prediction without additions is the adjustment's total sigma
    (random + consider part), larger than the random one."""
    _, _, bundle, res, _ = session
    from chaincal.adjust import adjust_result
    s = AdjustSettings(robot_tilt_systematic_deg=0.05, tracker_levelling_deg=0.01)
    adj = adjust_result(bundle, res, s)
    pred = Session(bundle, res, s).predict()
    assert pred.translation_mm == pytest.approx(adj["sigmas"]["H_ccs_rcs"]["translation_mm"], rel=1e-6)
    assert pred.rotation_deg == pytest.approx(adj["sigmas"]["H_ccs_rcs"]["rotation_deg"], rel=1e-6)
    rand = np.sqrt(np.diag(adj["covariance"]["random"]["H_ccs_rcs"]))
    assert np.linalg.norm(pred.translation_mm) > np.linalg.norm(rand[3:])


def test_candidates_are_ranked_and_say_where(session):
    scene, _, _, _, nb = session
    cands = nb["candidates"]
    kinds = {c["kind"] for c in cands}
    assert kinds == _kinds(scene)
    scores = [c["score"] for c in cands if c["rank"] <= 10]
    assert scores == sorted(scores)
    for c in cands:
        assert c["instruction"].endswith(".")
        if c["kind"] in ("chain_image", "nest_stereo"):
            H = np.array(c["H_plate_camera"])
            assert H.shape == (4, 4) and np.allclose(H[:3, :3] @ H[:3, :3].T, np.eye(3), atol=1e-9)
            assert c["camera"] == "aux"
        if c["kind"] == "chain_image":
            assert c["plate"] in c["link"]
        elif c["kind"] == "nest_stereo":
            assert c["plate"] == "P0" and set(c["nest_sigma_mm"]) == {"r", "g", "b"}
            for v in c["nest_sigma_mm"].values():  # one more ray never worsens the stereo sigma
                assert 0 < v["stereo_predicted_mm"] <= v["stereo_now_mm"] + 1e-12
        else:
            assert len(c["robot_pose"]["reflector_tcs"]) == 3
    assert nb["lowest"]["rank"] == nb["n_offered"]


def test_nest_stereo_only_with_stereo_nests(session):
    """Certificate nests are given points: no stereo image can improve them, none is offered."""
    scene, _, bundle, _, nb = session
    offered = [c for c in nb["candidates"] if c["kind"] == "nest_stereo"]
    assert bool(offered) == (bundle.nest_stereo is not None) == (scene == "A-stereo")


def test_shots_buy_the_evaluation_not_the_sigma(session):
    """Evaluation shots do not enter the adjustment: their predicted sigma is the current one,
    they say what they buy (the evaluation at a range not yet covered) and rank below every
    candidate that gains."""
    scene, _, bundle, res, nb = session
    shots = [c for c in nb["candidates"] if c["kind"] == "shot"]
    if scene == "A-stereo":
        assert not shots and bundle.evaluation is None
        return
    assert shots
    covered = [s["depth_mm"] for s in res["evaluation"]["shots"]]
    worst_gaining = max(c["rank"] for c in nb["candidates"] if c["gain"] > 0)
    for c in shots:
        assert c["predicted_sigma"]["translation_mm"] == nb["current"]["translation_mm"]
        assert c["predicted_sigma"]["rotation_deg"] == nb["current"]["rotation_deg"] and c["gain"] == 0.0
        ev = c["evaluation"]
        assert min(abs(ev["range_mm"] - d) for d in covered) >= 300.0
        assert ev["ranges_covered_mm"] == pytest.approx(sorted(covered))
        assert "does not enter the adjustment" in c["buys"] and f"{ev['range_mm'] / 1000:.1f} m" in c["buys"]
        assert ev["predicted_e_perp_mm"] > 0
    assert min(c["rank"] for c in shots) > worst_gaining


def test_prediction_matches_the_rerun(session, tmp_path):
    scene, out, _, res, nb = session
    picks = {}
    for c in nb["candidates"]:
        picks.setdefault(c["kind"], c)
    picks["lowest"] = nb["lowest"]
    actual = {}
    for name, c in picks.items():
        dst = tmp_path / name
        shutil.copytree(out, dst)
        entry = add_view(dst, c, seed=7)
        _, res2 = _run(dst)
        # the simulator detects what the guidance offered: every plate of the new image, whole
        if c["kind"] == "nest_stereo":
            img = cv2.imread(str(dst / entry["image"]), cv2.IMREAD_GRAYSCALE)
            plates = load_bundle(dst).bundle.plates
            det = detect_plates(img, {"P0": plates["P0"]})
            assert len(det["P0"].ids) >= 0.9 * len(plates["P0"].corners_mm()), (scene, name)
            stereo = res2["calibration_object"]["nest_stereo"]
            assert all(len(v["rays"]) == len(res["calibration_object"]["nest_stereo"][n]["rays"]) + 1
                       for n, v in stereo.items())
            for n, v in c["nest_sigma_mm"].items():
                after = stereo_sigma(res2["calibration_object"], n)
                print(f"\nnest {n}: stereo sigma now {v['stereo_now_mm']:.4f} mm, predicted {v['stereo_predicted_mm']:.4f}, "
                      f"after the re-run {after:.4f}")
        elif c["kind"] == "shot":
            shot = res2["evaluation"]["shots"][-1]
            assert len(res2["evaluation"]["shots"]) == len(res["evaluation"]["shots"]) + 1
            assert shot["depth_mm"] == pytest.approx(c["evaluation"]["range_mm"], rel=0.1)
            assert shot["e_perp_mm"] < 3 * c["evaluation"]["predicted_e_perp_mm"], (shot, c["evaluation"])
        elif c["kind"] == "chain_image":
            link = next(l for l in res2["calibration_object"]["links"] if l["image"] == entry["image"])
            for p in c["plates"]:
                n = len(link["detections"][p]["ids"])
                assert n >= 0.9 * len(load_bundle(dst).bundle.plates[p].corners_mm()), (scene, name, p, n)
        else:
            cap = next(k for k in res2["captures"] if k["image"] == entry["image"])
            assert len(cap["detection"]["ids"]) >= 0.9 * len(load_bundle(dst).bundle.plates[c["plate"]].corners_mm())
        t, r = _sigma(res2)
        p = c["predicted_sigma"]
        print(f"\nScene {scene} {name} (rank {c['rank']}/{nb['n_offered']}): predicted {p['translation_mm']:.3f} mm "
              f"{p['rotation_deg']:.4f} deg, after the re-run {t:.3f} mm {r:.4f} deg "
              f"(now {nb['current']['translation_mm']:.3f} mm {nb['current']['rotation_deg']:.4f} deg)")
        assert abs(t / p["translation_mm"] - 1) <= 0.25, (scene, name, t, p)
        assert abs(r / p["rotation_deg"] - 1) <= 0.25, (scene, name, r, p)
        actual[name] = (t / DEFAULT_TARGET["translation_mm"]) ** 2 + (r / DEFAULT_TARGET["rotation_deg"]) ** 2
    top = nb["candidates"][0]["kind"]
    assert actual[top] < actual["lowest"]


def _sim(*args):
    p = subprocess.run([sys.executable, "-m", "chaincal.cli", "simulate", *map(str, args)],
                       capture_output=True, text=True, timeout=300)
    return p.returncode, p.stdout, p.stderr


def test_simulate_cli_renders_a_nest_stereo_image(session, tmp_path):
    scene, out, _, _, nb = session
    if scene != "A-stereo":
        pytest.skip("the nest stereo bundle")
    dst = tmp_path / "b"
    shutil.copytree(out, dst)
    view = next(c for c in nb["candidates"] if c["kind"] == "nest_stereo")
    (tmp_path / "view.json").write_text(json.dumps(view))
    n0 = len(json.loads((dst / "session.json").read_text())["nest_stereo"]["images"])
    rc, so, se = _sim("--into", dst, "--add", tmp_path / "view.json")
    assert rc == 0, se
    images = json.loads((dst / "session.json").read_text())["nest_stereo"]["images"]
    assert len(images) == n0 + 1 and set(images[-1]["nests_px"]) == {"r", "g", "b"}
    assert (dst / images[-1]["image"]).is_file()
    shot = {"kind": "shot", "robot_pose": {"reflector_tcs": [0, 0, 0], "yaw_deg": 0}}
    (tmp_path / "shot.json").write_text(json.dumps(shot))
    rc, so, se = _sim("--into", dst, "--add", tmp_path / "shot.json")
    assert rc == 2 and "no evaluation" in se and "Traceback" not in se, se


def test_simulate_cli_renders_a_suggestion_into_the_bundle(session, tmp_path):
    scene, out, _, _, nb = session
    if scene != "A":
        pytest.skip("one scene is enough for the command line")
    dst = tmp_path / "b"
    shutil.copytree(out, dst)
    sim = _sim

    chain = next(c for c in nb["candidates"] if c["kind"] == "chain_image")
    (tmp_path / "view.json").write_text(json.dumps(chain))
    n0 = len(json.loads((dst / "session.json").read_text())["chain"])
    rc, so, se = sim("--into", dst, "--add", tmp_path / "view.json")
    assert rc == 0, se
    doc = json.loads((dst / "session.json").read_text())
    assert len(doc["chain"]) == n0 + 1 and doc["chain"][-1]["plates"] == chain["plates"]
    assert (dst / doc["chain"][-1]["image"]).is_file()
    (tmp_path / "answer.json").write_text(json.dumps(nb))  # a whole answer: its top candidate
    rc, so, se = sim("--into", dst, "--add", tmp_path / "answer.json")
    assert rc == 0, se
    assert len(json.loads((dst / "session.json").read_text())["captures"]) == 2
    bad = {**chain, "H_plate_camera": np.eye(4).tolist()}
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    (tmp_path / "stereo.json").write_text(json.dumps({**chain, "kind": "nest_stereo", "plate": "P0"}))
    for args, text in [(("--into", dst, "--add", tmp_path / "bad.json"), "would not be seen"),
                       (("--into", dst, "--add", tmp_path / "none.json"), "--add"),
                       (("--into", dst), "--add"),
                       (("--into", dst, "--add", tmp_path / "stereo.json"), "do not come from stereo images"),
                       (("--into", tmp_path, "--add", tmp_path / "view.json"), "--into")]:
        rc, so, se = sim(*args)
        assert rc == 2 and text in se and "Traceback" not in se, (args, se)
