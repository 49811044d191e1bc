"""The analytic Jacobian of the joint adjustment against finite differences.

The model's derivatives (:meth:`chaincal.adjust.model.Problem.jacobian`) are compared entry by
entry with central differences, and whole adjustments with the analytic and the finite-difference
Jacobian (``AdjustSettings.jacobian``) must give the same calibration (1e-6 mm, 1e-7 deg) and the
same covariance.
"""
from __future__ import annotations

import numpy as np
import pytest

from chaincal.adjust import AdjustSettings, adjust_result
from chaincal.adjust.observations import observations
from chaincal.adjust.solve import build_problem
from chaincal.geometry import pose_difference
from chaincal.pipeline import PipelineSettings, run_pipeline
from chaincal.planner import synthesize
from support.synth import make_synthetic


@pytest.fixture(scope="module")
def noisy():
    """Scene A laid out by the planner, corners with 0.1 px noise, 3 captures (no rendering)."""
    bundle, dets, truth = synthesize({"scene": "A", "scale": 0.5, "seed": 4, "captures": 3,
                                      "corner_sigma_px": 0.1}, noise=True)
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    return bundle, res


@pytest.mark.parametrize("tilt", [0.0, 0.05])
def test_analytic_jacobian_equals_central_differences(tilt):
    bundle, dets, _ = make_synthetic(2, seed=3, captures=3)
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    s = AdjustSettings(corner_sigma=0.1, robot_tilt_sigma_deg=tilt)
    prob = build_problem(observations(bundle, res, s), s)
    x = np.random.default_rng(0).normal(0.0, 1e-3, prob.n)  # away from the start: J_l(w) != I
    Ja = prob.jacobian(x).toarray()
    Jf = prob.fd_jacobian(x)  # central differences, 1e-5 rad / 1e-3 mm steps
    assert Ja.shape == (prob.m, prob.n)
    scale = np.abs(Jf).max(axis=0)  # per column (px/rad and px/mm differ by orders of magnitude)
    rel = np.abs(Ja - Jf).max(axis=0) / scale
    print(f"\nworst relative difference per column: {rel.max():.1e}")
    assert np.all(rel <= 1e-6)
    assert np.count_nonzero(Ja[~prob.sparsity().toarray().astype(bool)]) == 0
    # every block has columns that something depends on
    assert np.all(np.abs(Ja).max(axis=0) > 0)


@pytest.mark.parametrize("extra", [{}, {"robot_tilt_sigma_deg": 0.02, "plate_scale_ppm": 50.0}])
def test_adjustment_equals_finite_difference_version(noisy, extra):
    bundle, res = noisy
    a = adjust_result(bundle, res, AdjustSettings(**extra))
    f = adjust_result(bundle, res, AdjustSettings(jacobian="finite-difference", **extra))
    assert a["settings"]["jacobian"] == "analytic" and f["settings"]["jacobian"] == "finite-difference"
    dt, dr = pose_difference(np.array(a["H_ccs_rcs"]), np.array(f["H_ccs_rcs"]))
    print(f"\nanalytic vs finite-difference: {dt:.2e} mm, {dr:.2e} deg")
    assert dt <= 1e-6 and dr <= 1e-7
    for p in a["plates"]:
        dt, dr = pose_difference(np.array(a["plates"][p]), np.array(f["plates"][p]))
        assert dt <= 1e-6 and dr <= 1e-7, p
    Ca = np.array(a["covariance"]["H_ccs_rcs"]["matrix"])
    Cf = np.array(f["covariance"]["H_ccs_rcs"]["matrix"])
    np.testing.assert_allclose(Ca, Cf, rtol=1e-4, atol=1e-12 * np.abs(Cf).max())
    ga = {g["group"]: g["H_ccs_rcs"]["sigma"] for g in a["budget"]["groups"]}
    gf = {g["group"]: g["H_ccs_rcs"]["sigma"] for g in f["budget"]["groups"]}
    assert ga.keys() == gf.keys()
    for k in ga:
        np.testing.assert_allclose(ga[k], gf[k], rtol=1e-4, atol=1e-9)
    assert len(a["outliers"]) == len(f["outliers"])
    assert a["variance_factor"] == pytest.approx(f["variance_factor"], rel=1e-6)


def test_unknown_jacobian_setting_is_refused(noisy):
    bundle, res = noisy
    with pytest.raises(ValueError, match="AdjustSettings.jacobian"):
        adjust_result(bundle, res, AdjustSettings(jacobian="automatic"))
