"""Print scale estimation on rendered scenes, through ``run_pipeline`` and the bundle's settings:
scale 0.5, 3 captures (+-100 mm, the default), 2 images per link, nests by stereo, every plate
printed 0.15-0.45 % off its nominal size (the issue's scenario; fixed factors below; Scene A
seed 1, Scene B seed 0), and the same bundles with exact prints.

``settings.plate_scale = "auto"`` estimates the scales with nest stereo: at most half the
sequential chain's error with print errors, every factor within 3 sigma of its true value (issue
15's done-when; bench/plate_scale.py shows it over 10 seeds); with exact prints the significance
test holds them, so the result is the nominal adjustment's. With certificate nests "auto" holds
them and says why.

The renderer's floor is flat here and the bundles say so (``robot.floor_tilt_sigma_deg`` 0), so
the print scale is the only systematic effect. A bundle that says nothing gets the default floor
prior (0.05 deg): each pose's roll/pitch is then estimated, which costs Scene A seed 1 about
3 mm (0.74 -> 3.1 mm), and the delivered covariance covers it (checked below).
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from chaincal.bundle import load_bundle
from chaincal.geometry import pose_difference
from chaincal.pipeline import PipelineSettings, run_pipeline
from chaincal.simulate import simulate_scene

PRINTS = {"A": {"P0": 0.9963, "P1": 1.0021, "P2": 1.0035},
          "B": {"P0": 1.0030, "P1": 0.9975, "P2": 1.0041, "P3": 0.9982}}
SEEDS = {"A": 1, "B": 0}


def _render(tmp_path_factory, scene: str, prints: dict | None, nest_stereo: bool = True):
    out = tmp_path_factory.mktemp(f"scale_{scene}")
    truth = simulate_scene(scene, SEEDS[scene], out, scale=0.5, captures=3, images_per_link=2,
                           nest_stereo=nest_stereo, print_scale=prints)
    return out, truth


@pytest.fixture(scope="module", params=["A", "B"])
def scene(request, tmp_path_factory):
    sc = request.param
    return sc, _render(tmp_path_factory, sc, PRINTS[sc]), _render(tmp_path_factory, sc, None)


def _run(out, plate_scale: str | None, flat_floor: bool = True):
    doc = json.loads((out / "session.json").read_text())
    doc.pop("settings", None)
    doc["robot"]["floor_tilt_sigma_deg"] = 0.0 if flat_floor else None
    if plate_scale:
        doc["settings"] = {"plate_scale": plate_scale}
    (out / "session.json").write_text(json.dumps(doc))
    lb = load_bundle(out)
    # triangulated nests of a plate printed 0.4 % off disagree with the tracker by ~1 mm
    return run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes,
                        settings=PipelineSettings(nest_distance_tolerance_mm=3.0))


def _mahalanobis2(res, truth) -> float:
    H, T = np.array(res["H_ccs_rcs"]), np.array(truth["H_ccs_rcs"])
    e = np.r_[Rotation.from_matrix(T[:3, :3] @ H[:3, :3].T).as_rotvec(degrees=True), T[:3, 3] - H[:3, 3]]
    return float(e @ np.linalg.solve(np.array(res["adjusted"]["covariance"]["H_ccs_rcs"]["matrix"]), e))


def _errors(truth, auto, nominal):
    T = np.array(truth["H_ccs_rcs"])
    return {k: pose_difference(np.array(r[src]["H_ccs_rcs"]), T)
            for k, r, src in (("sequential", auto, "sequential"), ("nominal", nominal, "adjusted"),
                              ("auto", auto, "adjusted"))}


def test_print_errors_estimated_halve_the_error(scene):
    sc, (out, truth), _ = scene
    auto, nominal = _run(out, "auto"), _run(out, "nominal")
    e = _errors(truth, auto, nominal)
    print(f"\nScene {sc} seed {SEEDS[sc]}, plates printed", {p: round(100 * (f - 1), 3) for p, f in truth["plate_scale"].items()},
          "% off: error of H_ccs_rcs [mm, deg]", {k: (round(v[0], 3), round(v[1], 4)) for k, v in e.items()})
    assert auto["adjusted"]["settings"]["plate_scale"] == "estimate"
    assert "nest stereo" in auto["adjusted"]["settings"]["plate_scale_reason"]
    assert auto["solution"] == "adjusted" and auto["H_ccs_rcs"] == auto["adjusted"]["H_ccs_rcs"]
    assert e["auto"][0] <= 0.5 * e["sequential"][0]
    test = auto["adjusted"]["plate_scale_test"]
    assert test["significant"] and test["max_z"] > test["limit"] == 4.0
    for p, b in auto["adjusted"]["plate_scale"].items():
        z = (b["estimate"] - truth["plate_scale"][p]) / b["sigma"]
        print(f"  {p}: {100 * (b['estimate'] - 1):+.3f} % +- {100 * b['sigma']:.3f} % (truth "
              f"{100 * (truth['plate_scale'][p] - 1):+.3f} %, z {z:+.2f})")
        assert b["observable"] and b["held"] is None
        assert abs(z) <= 3.0 and 0 < b["sigma"] < 1e-3
        assert (b["estimate"] - 1) * (truth["plate_scale"][p] - 1) > 0
    # the result's checks name the plates that are off and the size to measure
    warn = [c for c in auto["checks"] if c["id"] == "plates.print_scale" and c["status"] == "warn"]
    ps = auto["adjusted"]["plate_scale"]
    off = {f"plate_scale.{p}" for p, b in ps.items()
           if abs(b["estimate"] - b["prior"]) > 3 * b["sigma"] and abs(b["estimate"] - 1) > 5e-4}
    assert off and {c["field"] for c in warn} == off
    assert all("measure plate" in c["message"] and "mm" in c["message"] for c in warn)
    # nominal: held by the setting, and the check says they could be estimated
    hc = [c for c in nominal["checks"] if c["id"] == "plates.print_scale"]
    assert [c["status"] for c in hc] == ["pass"] and "settings.plate_scale = estimate" in hc[0]["message"]
    assert {b["held"] for b in nominal["adjusted"]["plate_scale"].values()} == {"setting"}
    # a bundle silent about its floor: the default floor prior; the error stays within the
    # delivered covariance
    silent = _run(out, "auto", flat_floor=False)
    d2 = _mahalanobis2(silent, truth)
    print(f"  floor prior by default: error {_errors(truth, silent, nominal)['auto']}, d2 {d2:.2f}")
    assert silent["adjusted"]["covariance"]["includes_systematic"] and d2 < 30


def test_exact_prints_are_held_and_nothing_gets_worse(scene):
    sc, _, (out, truth) = scene
    auto, nominal = _run(out, "auto"), _run(out, "nominal")
    e = _errors(truth, auto, nominal)
    test = auto["adjusted"]["plate_scale_test"]
    print(f"\nScene {sc} seed {SEEDS[sc]}, exact prints: error of H_ccs_rcs [mm, deg]",
          {k: (round(v[0], 3), round(v[1], 4)) for k, v in e.items()}, f"largest z {test['max_z']:.2f}")
    assert not test["significant"] and test["max_z"] <= 4.0
    ps = auto["adjusted"]["plate_scale"]
    assert {b["held"] for b in ps.values()} == {"not significant"}
    assert all(b["estimate"] == 1.0 and b["sigma"] == b["prior_sigma"] and b["sigma_if_estimated"] > 0
               for b in ps.values())  # held at the prior: its sigma is the prior's
    # the same solution as the nominal adjustment (within a small fraction of its sigma), with the
    # held factors' sigma in the budget
    dt, dr = pose_difference(np.array(auto["H_ccs_rcs"]), np.array(nominal["H_ccs_rcs"]))
    sig_t = float(np.linalg.norm(nominal["adjusted"]["sigmas"]["translation_mm"]))
    assert dt <= 0.1 * sig_t
    assert e["auto"][0] <= e["nominal"][0] + 0.1 * sig_t
    groups = {g["group"] for g in auto["adjusted"]["budget"]["groups"]}
    assert "systematic: plate print scale" in groups
    msg = next(c["message"] for c in auto["checks"] if c["id"] == "plates.print_scale")
    assert "agree with the nominal size (largest deviation" in msg


def test_certificate_nests_hold_the_scales_and_say_why(tmp_path_factory):
    out, truth = _render(tmp_path_factory, "B", PRINTS["B"], nest_stereo=False)
    auto = _run(out, "auto")
    assert auto["adjusted"]["settings"]["plate_scale"] == "nominal"
    ps = auto["adjusted"]["plate_scale"]
    assert {b["held"] for b in ps.values()} == {"setting"}
    msg = next(c["message"] for c in auto["checks"] if c["id"] == "plates.print_scale")
    assert "certificate nests" in msg and "nest stereo or measured plates" in msg
