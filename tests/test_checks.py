"""Three operator slips, each caught by the check that names it, on a rendered Scene A bundle with 3 captures:
the robot reflector reading in metres, the evaluation reference point in metres (no NaN, no
traceback), one capture's heading 5 deg off. Plus the check functions on exact inputs."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from chaincal.bundle import load_bundle
from chaincal import budget_groups as bg
from chaincal.checks import Check, capture_checks, CheckSettings, capture_sigmas, failing, lever_arm_checks
from chaincal.geometry import Rz_deg, inv_H, make_H
from chaincal.pipeline import run_pipeline
from support.service import simulated

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def folder():
    return simulated("A", 1, 0.25, 3, 10)  # shared with test_service_api (rendered once per run)


def _run(folder, tmp_path, edit):
    dst = tmp_path / "b"
    shutil.copytree(folder, dst)
    doc = json.loads((dst / "session.json").read_text())
    edit(doc)
    (dst / "session.json").write_text(json.dumps(doc))
    lb = load_bundle(dst)
    r = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes)
    json.dumps(r, allow_nan=False)  # no NaN or infinity anywhere
    return r, failing(r["checks"])


def test_clean_bundle_passes(folder, tmp_path):
    r, bad = _run(folder, tmp_path, lambda d: None)
    assert bad == [] and r["solution"] == "adjusted"


def test_capture_sigma_is_read_from_the_adjustments_budget(folder, tmp_path):
    """The captures' tolerance comes from the budget groups the adjustment makes (shared names,
    :mod:`chaincal.budget_groups`): a renamed group cannot silently leave only the floors."""
    r, _ = _run(folder, tmp_path, lambda d: None)
    adj = r["adjusted"]
    names = {g["group"] for g in adj["budget"]["groups"]}
    assert set(bg.PER_CAPTURE) <= names
    s_r, s_t = capture_sigmas(adj, 3)
    own = [g["H_rcs_ccs"]["sigma"] for g in adj["budget"]["groups"] if g["group"] in bg.PER_CAPTURE]
    s = np.array(own)
    assert s_t == pytest.approx(math.sqrt(3 * np.sum(s[:, 3:] ** 2)), rel=1e-12) and s_t > 0
    assert s_r == pytest.approx(math.sqrt(3 * np.sum(s[:, :3] ** 2)), rel=1e-12) and s_r > 0
    # a budget without them is an error, not a skipped check
    renamed = {**adj, "budget": {**adj["budget"], "groups": [
        {**g, "group": g["group"].upper()} for g in adj["budget"]["groups"]]}}
    with pytest.raises(ValueError, match="robot captures"):
        capture_sigmas(renamed, 3)
    assert capture_sigmas(None, 3) == (0.0, 0.0)
    assert capture_sigmas({**adj, "converged": False}, 3) == (0.0, 0.0)


def test_reflector_reading_in_metres(folder, tmp_path):
    def edit(d):
        rp = d["captures"][0]["robot_pose"]
        rp["reflector_tcs"] = [v / 1000 for v in rp["reflector_tcs"]]

    r, bad = _run(folder, tmp_path, edit)
    lever = [c for c in bad if c["id"] == "robot.lever_arm"]
    assert [c["field"] for c in lever] == ["captures[0].robot_pose.reflector_tcs"]
    assert "metres" in lever[0]["message"] and lever[0]["value"] > 2500
    # the distance is the camera centre (chain and registration) to the reading, computed here too
    c = r["captures"][0]
    H = np.array(c["H_ccs_pn"]) @ np.array(c["H_pn_p0"]) @ np.array(r["calibration_object"]["H_p0_tcs"])
    refl = np.array(json.loads((tmp_path / "b" / "session.json").read_text())["captures"][0]["robot_pose"]["reflector_tcs"])
    assert lever[0]["value"] == pytest.approx(np.linalg.norm(inv_H(H)[:3, 3] - refl), rel=1e-9)


def test_reference_point_in_metres(folder, tmp_path):
    def edit(d):
        d["evaluation"]["reference_point_tcs"] = [v / 1000 for v in d["evaluation"]["reference_point_tcs"]]

    r, bad = _run(folder, tmp_path, edit)
    ev = [c for c in bad if c["id"] == "evaluation.reference_point"]
    assert len(ev) == 1 and ev[0]["field"] == "evaluation.reference_point_tcs" and "metres" in ev[0]["message"]
    assert r["evaluation"]["summary"]["n"] == 10  # every shot is still reported


def test_one_heading_five_degrees_off(folder, tmp_path):
    def edit(d):
        d["captures"][1]["robot_pose"]["yaw_deg"] += 5.0

    r, bad = _run(folder, tmp_path, edit)
    cap = [c for c in bad if c["id"] == "captures.consistency"]
    assert [c["field"] for c in cap] == ["captures[1].robot_pose.yaw_deg"], cap
    assert "capture 2 (" in cap[0]["message"] and cap[0]["value"] > 1  # numbered from 1, as the wizard


def test_capture_checks_name_both_of_two_and_pass_within_tolerance():
    X = make_H(Rz_deg(10.0), [100.0, -50.0, 900.0])  # H_ccs_rcs
    yaw_err = make_H(Rz_deg(2.0), [0.0, 0.0, 0.0])  # rotation about the RCS z axis
    caps = [{"H_ccs_rcs": X.tolist()}, {"H_ccs_rcs": (X @ yaw_err).tolist()}]
    out = capture_checks(caps, [None, None], None, CheckSettings())
    assert [c.status for c in out] == ["fail", "fail"]
    assert [c.field for c in out] == ["captures[0].robot_pose.yaw_deg", "captures[1].robot_pose.yaw_deg"]
    assert out[0].value == pytest.approx(2.0 / 0.25, rel=1e-6)  # 2 deg against the 0.25 deg floor
    small = make_H(Rz_deg(0.1), [1.0, 0.0, 0.0])
    ok = capture_checks([{"H_ccs_rcs": X.tolist()}, {"H_ccs_rcs": (X @ small).tolist()}], [None, None], None,
                        CheckSettings())
    assert [c.status for c in ok] == ["pass"] and ok[0].field == "captures"


def test_lever_arm_unit_slip_hint_and_limit():
    class Reading:
        reflector_tcs = (2.0, 0.5, 0.3)  # metres
        H_tcs_rcs = None

    H_ccs_tcs = make_H(np.eye(3), [-2000.0, -500.0, -300.0])  # camera centre at (2000, 500, 300) mm
    cap = {"H_ccs_pn": np.eye(4).tolist(), "H_pn_p0": np.eye(4).tolist(), "H_tcs_rcs": np.eye(4).tolist()}
    out = lever_arm_checks([cap], H_ccs_tcs, np.zeros(3), [Reading()], 1500.0)
    assert out[0].status == "fail" and "metres" in out[0].message
    assert out[0].value == pytest.approx(math.dist((2000, 500, 300), (2.0, 0.5, 0.3)))
    Reading.reflector_tcs = (2000.0, 500.0, 1500.0)
    out = lever_arm_checks([cap], H_ccs_tcs, np.zeros(3), [Reading()], 1500.0)
    assert out[0].status == "pass" and out[0].value == pytest.approx(1200.0)


def test_check_refuses_an_unknown_status():
    with pytest.raises(ValueError, match="status"):
        Check("x", "ok", "m")
