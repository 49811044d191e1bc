"""The delivered sigma holds in a real cell: the systematic inputs (camera std_deviations, floor
tilt, IMU roll/pitch, print-scale prior), their validation, and a Monte Carlo of the estimator
with the consider terms drawn too (docs/adjustment.md, "Systematic errors in the delivered
sigma")."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from chaincal.adjust import AdjustSettings, adjust_result
from chaincal.adjust.observations import observations
from chaincal.adjust.report import report
from chaincal.adjust.settings import default_std_deviations
from chaincal.adjust.solve import adjust_rounds, solve
from chaincal.adjust.systematic import uncertainty_inputs
from chaincal.bundle import parse_session
from chaincal.errors import BundleError
from chaincal.pipeline import PipelineSettings, run_pipeline
from chaincal.planner import synthesize
from chaincal.robot import robot_pose

AXES = ["rx", "ry", "rz", "tx", "ty", "tz"]


@pytest.fixture(scope="module")
def design():
    bundle, dets, truth = synthesize({"scene": "A", "scale": 0.5, "captures": 3, "images_per_link": 2}, noise=False)
    return bundle, dets, truth


def _doc(bundle) -> dict:
    return bundle.model_dump(mode="json", exclude_none=True)


@pytest.mark.parametrize("path, value, field, words", [
    (("cameras", "robot", "std_deviations"), [1.0, 1.0, 0.5], "cameras.robot.std_deviations", "4 to 18 values"),
    (("cameras", "robot", "std_deviations"), [1.0, 1.0, -0.5, 0.5], "cameras.robot.std_deviations[2]", "negative"),
    (("cameras", "robot", "std_deviations"), [0.0005, 300.0, 0.5, 0.5], "cameras.robot.std_deviations[1]", "in px like fx"),
    (("cameras", "robot", "std_deviations"), [1, 1, 0.5, 0.5, 5.0], "cameras.robot.std_deviations[4]", "a percentage"),
    (("robot", "floor_tilt_sigma_deg"), 5.0, "robot.floor_tilt_sigma_deg", "mrad, arcmin or a percentage"),
    (("robot", "imu_tilt_sigma_deg"), -0.1, "robot.imu_tilt_sigma_deg", "between 0 and 2"),
])
def test_uncertainty_inputs_refused_naming_the_field(design, path, value, field, words):
    doc = _doc(design[0])
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    with pytest.raises(BundleError) as e:
        parse_session(doc)
    assert e.value.field == field and words in str(e.value), (e.value.field, str(e.value))


def test_imu_roll_pitch_validated_and_used(design):
    doc = _doc(design[0])
    rp = doc["captures"][0]["robot_pose"]
    rp["imu_roll_deg"] = 0.1
    with pytest.raises(BundleError) as e:
        parse_session(doc)
    assert "both imu_roll_deg and imu_pitch_deg" in str(e.value) and e.value.field == "captures[0].robot_pose"
    rp["imu_pitch_deg"] = 0.3
    rp["imu_roll_deg"] = 0.2
    b = parse_session(doc)
    H = robot_pose(b.captures[0].robot_pose, b.robot.reflector_rcs, None)
    R = H[:3, :3]
    assert math.degrees(-math.asin(R[2, 0])) == pytest.approx(0.3, abs=1e-9)  # pitch
    assert math.degrees(math.atan2(R[2, 1], R[2, 2])) == pytest.approx(0.2, abs=1e-9)  # roll
    np.testing.assert_allclose(H[:3, :3] @ np.array(b.robot.reflector_rcs) + H[:3, 3], rp["reflector_tcs"], atol=1e-9)
    rp["imu_roll_deg"] = 0.5 * 180 / math.pi * 1.0  # radians typed as degrees would be ~28
    rp["imu_roll_deg"] = 28.6
    with pytest.raises(BundleError) as e:
        parse_session(doc)
    assert e.value.field == "captures[0].robot_pose.imu_roll_deg" and "radians" in str(e.value)


def test_defaults_are_named_and_stated_values_used(design):
    bundle = design[0]
    inp = uncertainty_inputs(bundle, AdjustSettings())
    assert set(inp["defaults_used"]) >= {"cameras.robot.std_deviations", "cameras.aux.std_deviations",
                                        "robot.floor_tilt_sigma_deg"}
    cam = bundle.cameras["robot"]
    assert inp["cameras"]["robot"]["std_deviations"] == default_std_deviations(cam.K, len(cam.dist), cam.width, cam.height)
    doc = _doc(bundle)
    doc["cameras"]["robot"]["std_deviations"] = [0.9, 0.9, 0.3, 0.3, 1e-4, 2e-4, 1e-5, 1e-5, 2e-4]
    doc["robot"]["floor_tilt_sigma_deg"] = 0.03
    inp = uncertainty_inputs(parse_session(doc), AdjustSettings())
    assert inp["cameras"]["robot"]["source"] == "bundle" and inp["cameras"]["robot"]["std_deviations"][0] == 0.9
    assert inp["floor_tilt_sigma_deg"] == {"value": 0.03, "source": "bundle"}
    assert inp["defaults_used"] == ["cameras.aux.std_deviations"]


def test_systematic_terms_are_in_the_delivered_covariance_by_default(design):
    bundle, dets, _ = design
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    adj = adjust_result(bundle, res, AdjustSettings(corner_sigma=0.1))
    ideal = adjust_result(bundle, res, AdjustSettings.random_only(corner_sigma=0.1))
    groups = {g["group"]: g["kind"] for g in adj["budget"]["groups"]}
    for g in ("systematic: floor tilt (common to the poses)", "systematic: aux camera intrinsics",
              "systematic: robot camera intrinsics"):
        assert groups[g] == "systematic", groups
    assert groups["floor tilt (per pose, estimated)"] == "random"
    assert adj["covariance"]["includes_systematic"] and not ideal["covariance"]["includes_systematic"]
    C, C0 = (np.array(a["covariance"]["H_ccs_rcs"]["matrix"]) for a in (adj, ideal))
    assert np.trace(C[3:, 3:]) > 1.5 * np.trace(C0[3:, 3:])
    tot = sum(np.array(g["H_ccs_rcs"]["sigma"]) ** 2 for g in adj["budget"]["groups"])
    np.testing.assert_allclose(tot, np.diag(C), rtol=1e-6)  # the budget still adds up
    adv = adj["budget"]["advice"]
    assert adv["dominant"]["group"] == adv["terms"][0]["group"] and adv["dominant"]["action"] in adv["text"]
    for t in adv["terms"]:  # the figure an action buys: the sigma without that share
        assert t["sigma_t_without_mm"] <= t["sigma_t_mm"] + 1e-12


class _Observed:
    """A problem whose observations are moved by ``off`` (whitened): data generated with the
    consider parameters at a draw and with noise, solved with the nominal model."""

    def __init__(self, prob, off):
        self.p, self.off = prob, off

    def __getattr__(self, k):
        return getattr(self.p, k)

    def residuals(self, x, cvec=None, unweighted=False):
        return self.p.residuals(x, cvec) + self.off

    def residuals_and_jacobian(self, x):
        r, J = self.p.residuals_and_jacobian(x)
        return r + self.off, J


def test_monte_carlo_agrees_with_the_covariance_with_consider_terms(design):
    """Exact observations of Scene A (3 captures, 2 images per link), default systematic terms:
    each run draws the consider parameters (intrinsics, common floor tilt, held print scales,
    with their correlation) and whitened noise on every observation (the per-pose tilt priors
    too), and solves with the nominal model. MC sigma within 20 % of the predicted per axis; 95 %
    coverage of the predicted region 0.90-0.99."""
    bundle, dets, truth = design
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    s = AdjustSettings(corner_sigma=0.1, lsq_max_nfev=0, plate_scale="nominal", plate_scale_ppm=3000.0)
    inputs = uncertainty_inputs(bundle, s)
    obs = observations(bundle, res, s, inputs)
    prob, x0, r0, n = adjust_rounds(obs, s)
    rep = report(prob, x0, r0, res, obs.flags, s, n, dict(bundle.plates), obs.scale_test, inputs)
    C = np.array(rep["covariance"]["H_ccs_rcs"]["matrix"])
    names = [c[0] for c in prob.consider]
    assert any(nm.startswith("intr:") for nm in names) and "robot_roll" in names and "scale:P0" in names
    sig = np.array([c[2] for c in prob.consider])
    base = prob.residuals(x0)
    rng = np.random.default_rng(21)
    sx = prob.slices["H_ccs_rcs"]
    errs = []
    for _ in range(120):
        c = rng.normal(0.0, 1.0, len(sig)) * sig
        off = -(prob.residuals(x0, c) - base) - rng.normal(0.0, 1.0, prob.m)
        xh = solve(_Observed(prob, off), x0.copy(), "linear", 1.0, max_nfev=0).x
        d = xh[sx] - x0[sx]
        errs.append(np.r_[np.degrees(d[:3]), d[3:]])
    E = np.array(errs)
    std, pred = E.std(0), np.sqrt(np.diag(C))
    d2 = np.einsum("ij,jk,ik->i", E, np.linalg.inv(C), E)
    cover = float(np.mean(d2 <= 12.592))  # chi2(6) 95 %
    print("\naxis  predicted  MC std  ratio")
    for a, p_, m in zip(AXES, pred, std):
        print(f"{a:>4} {p_:10.5f} {m:8.5f} {m / p_:6.3f}")
    print(f"coverage of the 95 % region {cover:.3f}; mean squared Mahalanobis {d2.mean():.2f}")
    assert np.all(np.abs(std / pred - 1) <= 0.2)
    assert 0.90 <= cover <= 0.99


def test_cli_simulates_floor_tilt_and_intrinsics_error(tmp_path):
    import subprocess
    import sys
    bad = subprocess.run([sys.executable, "-m", "chaincal.cli", "simulate", "--scene", "A", "--scale", "0.1",
                          "--out", str(tmp_path / "x"), "--floor-tilt", "3"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--floor-tilt" in bad.stderr and "degrees" in bad.stderr, bad.stderr
    assert not (tmp_path / "x" / "session.json").exists()
    p = subprocess.run([sys.executable, "-m", "chaincal.cli", "simulate", "--scene", "A", "--scale", "0.1",
                        "--captures", "2", "--out", str(tmp_path / "a"), "--floor-tilt", "0.05",
                        "--intrinsics-error"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    session = json.loads((tmp_path / "a" / "session.json").read_text())
    truth = json.loads((tmp_path / "a" / "truth.json").read_text())
    assert session["robot"]["floor_tilt_sigma_deg"] == 0.05
    for name, cam in session["cameras"].items():
        true = truth["cameras_true"][name]
        std = np.array(cam["std_deviations"])
        dK = np.array(cam["K"]) - np.array(true["K"])
        z = np.r_[dK[0, 0], dK[1, 1], dK[0, 2], dK[1, 2], np.array(cam["dist"]) - np.array(true["dist"])] / std
        assert np.all(z != 0) and np.all(np.abs(z) < 5), (name, z)  # off by a draw of the stated std
    H = [np.array(c["H_tcs_rcs"]) for c in truth["captures"]]
    tilt = [math.degrees(math.acos(min(1.0, h[2, 2]))) for h in H]
    assert all(0 < t < 0.5 for t in tilt), tilt  # the floor tilts each pose
