"""Print scale per plate in the joint adjustment (docs/adjustment.md, "Plate print scale"), on the planner's exact observations.

Rendered scenes are in tests/test_adjust_scale_rendered.py; bench/plate_scale.py has more seeds.
"""
from __future__ import annotations

import numpy as np
import pytest

from chaincal.adjust import AdjustSettings, adjust_result
from chaincal.adjust.observations import observations
from chaincal.adjust.solve import build_problem
from chaincal.bundle import Bundle
from chaincal.errors import BundleError
from chaincal.geometry import pose_difference
from chaincal.pipeline import PipelineSettings, run_pipeline
from chaincal.planner import evaluate_design, monte_carlo_runs, synthesize

#: Scene A with captures from robot positions +-300 mm apart: every print scale observable
WIDE = {"scene": "A", "scale": 0.5, "images_per_link": 2, "captures": 3, "capture_spread_mm": 300.0,
        "corner_sigma_px": 0.1, "seed": 2}
PRINT = {"P0": 0.9963, "P1": 1.0021, "P2": 1.0035}
EST = AdjustSettings(corner_sigma=0.1, plate_scale="estimate")


def _run(design, noise=False, settings=None):
    bundle, dets, truth = synthesize(design, noise=noise)
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    return bundle, res, truth, adjust_result(bundle, res, settings or EST)


def test_analytic_scale_columns_equal_central_differences():
    bundle, dets, _ = synthesize({**WIDE, "print_scale": PRINT}, noise=True)
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    s = AdjustSettings(corner_sigma=0.1, robot_tilt_sigma_deg=0.05, plate_scale="estimate")
    obs = observations(bundle, res, s)
    for sc in obs.scales.values():
        sc.estimate = True
    obs.nests[1].in_print = True  # a nest triangulated from images: its row depends on P0's scale
    obs.nests[1].normal_only = np.array([0.0, 0.6, 0.8])
    obs.nests[2].in_print = True
    prob = build_problem(obs, s)
    assert "scale:P0" in prob.deps("nest", obs.nests[2]) and "scale:P0" not in prob.deps("nest", obs.nests[0])
    cols = [prob.slices[f"scale:{p}"].start for p in ("P0", "P1", "P2")]
    x = np.random.default_rng(1).normal(0.0, 1e-3, prob.n)
    Ja, Jf = prob.jacobian(x).toarray(), prob.fd_jacobian(x)
    rel = np.abs(Ja - Jf).max(axis=0) / np.abs(Jf).max(axis=0)
    print(f"\nworst relative difference: scale columns {rel[cols].max():.1e}, all {rel.max():.1e}")
    assert np.all(rel <= 1e-6) and np.all(np.abs(Ja[:, cols]).max(axis=0) > 0)
    assert np.count_nonzero(Ja[~prob.sparsity().toarray().astype(bool)]) == 0


def test_exact_observations_recover_every_print_scale():
    """Exact observations: the truth, up to the pull of the prior (nominal +- 0.3 %), and exactly
    with a flat prior."""
    bundle, res, truth, adj = _run({**WIDE, "print_scale": PRINT})
    flat = adjust_result(bundle, res, AdjustSettings(corner_sigma=0.1, plate_scale="estimate", plate_scale_prior_ppm=1e7))
    for p, f in PRINT.items():
        b = adj["plate_scale"][p]
        assert b["observable"] and b["source"] == "nominal" and b["prior_sigma"] == 0.003
        assert 0 < b["sigma"] < 7.5e-4
        # the prior pulls by about (sigma / prior sigma)^2 of the offset
        assert abs(b["estimate"] - f) <= 2 * (b["sigma"] / 0.003) ** 2 * abs(f - 1)
        assert flat["plate_scale"][p]["estimate"] == pytest.approx(f, abs=1e-6)
    dt, dr = pose_difference(np.array(flat["H_ccs_rcs"]), truth["H_ccs_rcs"])
    seq = pose_difference(np.array(res["H_ccs_rcs"]), truth["H_ccs_rcs"])
    print(f"\nexact observations, plates printed {PRINT}: sequential {seq[0]:.3f} mm, adjusted {dt:.2e} mm")
    assert dt < 1e-3 and dr < 1e-5 and seq[0] > 1.0
    assert {c["status"] for c in adj["checks"]} == {"warn"}
    msg = next(c["message"] for c in adj["checks"] if c["field"] == "plate_scale.P2")
    expected = 312.0 * adj["plate_scale"]["P2"]["estimate"]  # 12 squares of 26 mm
    assert "plate P2 is printed 0.35 % large" in msg and "312.00 mm" in msg and f"{expected:.2f} mm" in msg
    assert abs(expected - 312.0 * 1.0035) < 0.05


def test_observability_is_decided_per_plate():
    """Default capture spread (+-100 mm): the common scale of the chain is weak; with an
    observability limit of 750 ppm the plate with the largest sigma is held at nominal, with its
    prior sigma in the budget, and the rest re-evaluated. ``nominal`` holds them all."""
    design = {**WIDE, "capture_spread_mm": 100.0}
    bundle, res, truth, adj = _run(design, noise=True, settings=AdjustSettings(
        corner_sigma=0.1, plate_scale="estimate", plate_scale_observable_ppm=750.0))
    held = adjust_result(bundle, res, AdjustSettings(corner_sigma=0.1, plate_scale="nominal"))
    ps = adj["plate_scale"]
    print("\nsigma if estimated [%]:", {p: round(100 * b["sigma_if_estimated"], 4) for p, b in ps.items()},
          "observable:", [p for p, b in ps.items() if b["observable"]])
    assert not ps["P0"]["observable"] and ps["P0"]["sigma_if_estimated"] > 7.5e-4
    # held where nothing narrowed its prior: the prior sigma (0.3 %) is a systematic term
    assert ps["P0"]["estimate"] == 1.0 and ps["P0"]["sigma"] == ps["P0"]["prior_sigma"] == 0.003
    assert adj["budget"]["systematic_terms"]["scale:P0"]["sigma"] == 0.003
    for b in ps.values():
        if b["held"] == "not significant":  # held at the prior: its error is what the prior says
            assert b["sigma"] == b["prior_sigma"] and b["sigma_if_estimated"] <= 7.5e-4 and b["estimate"] == 1.0
    assert adj["n_unknowns"] == held["n_unknowns"] + sum(b["observable"] for b in ps.values())
    assert not any(b["observable"] for b in held["plate_scale"].values())
    C = np.array(adj["covariance"]["H_ccs_rcs"]["matrix"])
    e = np.r_[pose_difference(np.array(adj["H_ccs_rcs"]), truth["H_ccs_rcs"])]
    assert e[0] < 3 * np.sqrt(np.trace(C[3:, 3:]))
    # exact prints: the observable plates' factors are not significant, so they are held too
    assert adj["plate_scale_test"]["plates"] == [p for p, b in ps.items() if b["sigma_if_estimated"] <= 7.5e-4]
    assert not adj["plate_scale_test"]["significant"]
    assert ps["P0"]["held"] == "not observable"
    assert {b["held"] for p, b in ps.items() if p != "P0"} == {"not significant"}
    assert adj["checks"][0]["status"] == "pass" and "P0 held (not observable)" in adj["checks"][0]["message"]
    assert "agree with the nominal size (largest deviation" in adj["checks"][0]["message"]


def test_measured_scale_is_held_with_its_sigma_in_the_budget():
    design = {**WIDE, "capture_spread_mm": 100.0, "print_scale": {"P0": 0.9963}}
    bundle, res, truth, nominal = _run(design, settings=AdjustSettings(corner_sigma=0.1, plate_scale="nominal"))
    doc = bundle.model_dump(mode="json", exclude_none=True)
    doc["plate_scale"] = {"P0": {"factor": 0.9963, "sigma": 0.0002}}
    b2 = Bundle.model_validate(doc)
    adj = adjust_result(b2, res, AdjustSettings(corner_sigma=0.1))
    b = adj["plate_scale"]["P0"]
    assert b == {**b, "estimate": 0.9963, "sigma": 0.0002, "observable": False, "source": "measured"}
    e_meas = pose_difference(np.array(adj["H_ccs_rcs"]), truth["H_ccs_rcs"])[0]
    e_nom = pose_difference(np.array(nominal["H_ccs_rcs"]), truth["H_ccs_rcs"])[0]
    print(f"\nP0 printed 0.37 % small: held at nominal {e_nom:.3f} mm, at the measured factor {e_meas:.2e} mm")
    assert e_meas < 1e-3 < 1.0 < e_nom
    groups = {g["group"]: g for g in adj["budget"]["groups"]}
    assert groups["systematic: plate print scale"]["kind"] == "systematic"
    assert adj["budget"]["systematic_terms"]["scale:P0"]["sigma"] == 0.0002


@pytest.mark.parametrize("block, field", [
    ({"P0": {"factor": 99.63, "sigma": 0.0002}}, "plate_scale.P0.factor"),
    ({"P0": {"factor": 0.9963, "sigma": 0.3}}, "plate_scale.P0.sigma"),
    ({"P9": {"factor": 0.9963, "sigma": 0.0002}}, "plate_scale.P9"),
    ({"P0": {"factor": 0.9963, "sigma": -1}}, "plate_scale.P0.sigma"),
])
def test_bad_measured_scale_is_refused_by_name(block, field):
    bundle, _, _ = synthesize({"scene": "A", "scale": 0.2}, noise=False)
    doc = bundle.model_dump(mode="json", exclude_none=True)
    doc["plate_scale"] = block
    from chaincal.bundle import parse_session
    with pytest.raises(BundleError) as e:
        parse_session(doc)
    assert field in str(e.value)


def test_predicted_scale_sigma_matches_monte_carlo():
    """150 noisy repetitions of the wide design with print errors: sigma of each scale and of
    H_ccs_rcs within 20 % of the prediction, no bias, 95 % coverage."""
    design = {**WIDE, "print_scale": PRINT}
    pred = evaluate_design(design)["predicted"]["sigmas"]
    sig = np.r_[pred["rotation_deg"], pred["translation_mm"]]
    mc = monte_carlo_runs(design, 150, rng_seed=3)
    std = np.array(mc["adjusted"]["std"])
    print("\nplate  predicted %   MC std %   mean error %")
    for p, v in mc["plate_scale"].items():
        print(f"{p:>5} {100 * v['predicted_sigma']:11.4f} {100 * v['std']:10.4f} {100 * v['mean_error']:+11.4f}")
    print("H_ccs_rcs MC/predicted per axis:", np.round(std / sig, 3), f"coverage {mc['coverage_95']:.3f}")
    assert set(mc["plate_scale"]) == set(PRINT)
    for v in mc["plate_scale"].values():
        assert v["n"] == 150
        assert abs(v["std"] / v["predicted_sigma"] - 1) <= 0.2
        assert abs(v["mean_error"]) < 3 * v["predicted_sigma"] / np.sqrt(150) + 1e-5
    assert np.all(np.abs(std / sig - 1) <= 0.2)
    assert 0.90 <= mc["coverage_95"] <= 0.99


def test_planner_says_how_to_make_the_scales_observable():
    from chaincal.planner import _scale_advice, scale_analysis
    one = {"scene": "A", "scale": 0.5, "seed": 2, "captures": 1}
    base = scale_analysis(one)
    held = [p for p, b in base["plate_scale"].items() if not b["observable"]]
    # one capture: nothing ties the last plate's scale (unmeasured 0.3 % prints: mm in H_ccs_rcs)
    assert held == ["P2"] and base["plate_scale"]["P2"]["sigma_if_estimated"] > 1.5e-3
    assert base["print_scale_effect_mm"] > 1.0
    tip = _scale_advice(one)
    print("\n" + tip)
    assert f"Print scales of {', '.join(held)} are not observable" in tip
    assert f"sigma_t {base['print_scale_effect_mm']:.2f} mm" in tip
    at = scale_analysis({**one, "captures": 3})
    assert "3 captures from different robot positions (captures 3) make them observable" in tip
    assert all(b["observable"] for b in at["plate_scale"].values()) and at["print_scale_effect_mm"] == 0.0
    assert f"sigma_t {at['sigma_translation_mm']:.2f} mm with the scales estimated" in tip
    assert "or auto with nest stereo" in tip
    # three captures close together: a wider spread is what the advice can offer, or nothing
    assert "Print scales: every plate's is observable" in _scale_advice({**one, "captures": 3})


def test_significance_test_holds_exact_prints():
    """Clean data (exact prints, 0.1 px corner noise, wide design): the significance test holds the
    observable factors at nominal in at least 95 % of 100 runs (a plate must be more than 4 sigma
    off its prior to be kept), so estimating print scales does not add their noise to H_ccs_rcs
    when there is no print error."""
    design = {**WIDE, "print_scale": {"P0": 1.0, "P1": 1.0, "P2": 1.0}}
    mc = monte_carlo_runs(design, 100, rng_seed=5)
    print("\nexact prints: significant in", mc["scale_test"]["significant"], "of", mc["scale_test"]["runs"], "runs")
    assert mc["scale_test"]["runs"] == 100
    assert mc["scale_test"]["significant"] <= 5
