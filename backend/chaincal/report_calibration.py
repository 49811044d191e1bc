"""The calibration report (PDF): see :mod:`chaincal.report`."""

from __future__ import annotations

import datetime as _dt
import re
import textwrap
from typing import Any, Mapping

import numpy as np

from . import __version__
from .geometry import inv_H, rotation_angle_deg
from .report_summary import (RPY_CONVENTION, correlation, pose_covariance_rcs, result_sha256, robot_pose_summary,
                             solution_difference, verdict)
from .report_writer import ReportWriter
from .report_writer import fmt_num as _f
from . import report_diagnostics as rd
from .report_figures import eperp_distance_figure, image_figure, image_residuals, registration_figure
from .report_guidance import guidance_section
from .studies import StudyGroup, calibration_from_result, compute_study, plot_accuracy

__all__ = ["calibration_report"]


# --------------------------------------------------------------------------------------------
# calibration report
# --------------------------------------------------------------------------------------------
def _conventions_table(w: ReportWriter, conv: Mapping[str, Any]) -> None:
    for key, label in (("H_ccs_rcs", "H_ccs_rcs (robot -> camera)"), ("H_rcs_ccs", "H_rcs_ccs (camera pose on robot)")):
        c = conv[key]
        w.heading(label, 2)
        w.table(["quantity", "values", "unit / convention"], [
            ["translation", "  ".join(_f(v, 4) for v in c["translation_mm"]), "mm"],
            ["rotation angle", _f(c["rotation_angle_deg"], 5), "deg"],
            ["rotation vector", "  ".join(_f(v, 5) for v in c["rotation_vector_deg"]), "axis*angle, deg"],
            ["quaternion xyzw", "  ".join(_f(v, 8) for v in c["quaternion_xyzw"]), "x y z w (ROS, scipy)"],
            ["quaternion wxyz", "  ".join(_f(v, 8) for v in c["quaternion_wxyz"]), "w x y z (viser, Eigen)"],
            ["euler zyx", "  ".join(_f(v, 5) for v in c["euler_zyx_deg"]), "yaw pitch roll, R=Rz Ry Rx, deg"],
            ["HALCON type 0", "  ".join(_f(v, 5) for v in c["halcon_xyz_deg"]), "a b c, R=Rx Ry Rz, deg"],
        ], align="llll")


def _single_study(result: Mapping[str, Any], bundle) -> dict | None:
    """A one-calibration 'study' of the result's own evaluation (for the offset plot)."""
    if not result.get("evaluation") or bundle is None or not bundle.evaluation:
        return None

    return compute_study([StudyGroup("this calibration", [calibration_from_result(result, "result")], "own")],
                         {"own": bundle})


def calibration_report(result: Mapping[str, Any], bundle=None, extra: Mapping[str, Any] | None = None,
                       images=None, guidance: Mapping[str, Any] | None = None,
                       sign_off: Mapping[str, Any] | None = None) -> bytes:
    """PDF report of one calibration.

    Parameters
    ----------
    result : the ``chaincal-result/1`` document.
    bundle : the validated :class:`chaincal.bundle.Bundle` it was computed from (for the set-up
        section and the evaluation plot; without it these sections say so).
    extra : optional ``{label: value}`` lines for the header (e.g. session id, operator).
    images : the bundle's :class:`chaincal.bundle.ImageSource`, for the per-image pages (chain and
        capture images with detected corners and residuals); without it these are left out.
    guidance : ``{"history": rows of :func:`chaincal.report_guidance.sigma_history`, "target":
        {translation_mm, rotation_deg, source}}``: the sigma after each added observation against
        the guidance's target (a last section); None leaves it out.
    sign_off : what the service knows of the result: ``session_id``, ``result_id``, ``operator``
        (who ran the calibration) and ``reviewer`` (who signed it off); the sign-off time, note and
        override reason are the result's ``finalisation`` block. Page 1 says "not recorded" for
        what is missing and "NOT FINALISED" without a ``finalisation``.

    Returns
    -------
    bytes
        The PDF.
    """
    name = result.get("name") or "unnamed"
    w = ReportWriter(f"chaincal calibration report - {name}")
    w.heading(f"Calibration report: {name}", 0)
    sw = result.get("software") or {}
    about = [("generated", _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")),
             ("result format", result.get("format")),
             ("software", f"{sw.get('name', 'chaincal')} {sw.get('version', '?')} (report: chaincal {__version__})"),
             ("libraries", f"OpenCV {sw.get('opencv', '?')}, numpy {sw.get('numpy', '?')}, Python {sw.get('python', '?')}"),
             *((str(k), str(v)) for k, v in (extra or {}).items())]
    _section_result(w, result, sign_off or {}, about)
    w.para("Frames: TCS laser tracker (levelled, z up), RCS robot base_link (z up), CCS robot camera (OpenCV: "
           "x right, y down, z forward), plates P0..Pn (ChArUco board frame). H_a_b maps points of frame b into "
           "frame a; lengths in mm, angles in degrees, pixels in OpenCV's convention (x = column, y = row). "
           "Reprojection residuals everywhere: projected minus detected (dx, dy).")
    residuals = None
    if bundle is not None and images is not None:

        residuals = image_residuals(result, bundle, images)
    _section_inputs(w, result)
    _section_setup(w, result, bundle)
    _section_links(w, result, bundle, residuals)
    _section_registration(w, result)
    _section_captures(w, result, bundle, residuals)
    _section_evaluation(w, result, bundle)
    _adjusted_section(w, result)
    _section_diagnostics(w, result, bundle, residuals)
    if guidance:

        guidance_section(w, guidance["history"], guidance["target"])
    return w.close()


def _section_diagnostics(w: ReportWriter, result: Mapping[str, Any], bundle, residuals) -> None:
    """Section 9: residual diagnostics, sensor coverage, observation geometry."""

    w.heading("9. Residual diagnostics and observation geometry")
    if bundle is None:
        w.para("The bundle was not attached to this report: no diagnostics.")
        return
    geo = rd.view_geometry(result, bundle)
    w.heading("Distance and tilt per view", 2)
    w.table(["kind", "image", "camera", "plate", "corners", "of plate", "distance mm", "tilt deg"],
            [[g.kind, g.image, g.camera, g.plate, f"{g.corners} / {g.total}", f"{100 * g.corners / g.total:.0f} %",
              _f(g.distance_mm, 0), _f(g.tilt_deg, 1)] for g in geo], align="llllrrrr")
    w.para("tilt: angle between the plate's normal and the line of sight to its centre (0 = face-on). Views "
           "at one distance and tilt constrain a camera's focal length and the plate's distance together; "
           "varied ones separate them.")
    sp = result.get("capture_spread")
    if sp and len(result["captures"]) > 1 and (sp["max_pair_translation_mm"] < rd.SAME_VIEW_MM
                                              and sp["max_pair_rotation_deg"] < rd.SAME_VIEW_DEG):
        w.para(f"Low view diversity: the {len(result['captures'])} robot captures differ by at most "
               f"{sp['max_pair_translation_mm']:.1f} mm and {sp['max_pair_rotation_deg']:.2f} deg (less than "
               f"{rd.SAME_VIEW_MM:g} mm and {rd.SAME_VIEW_DEG:g} deg): they average the corner noise but not the "
               "errors common to one view; move the robot between captures.", color="darkred")
    if residuals is None:
        w.para("Images not attached to this report: no residual diagnostics or sensor coverage.")
        return
    plates = list(bundle.plates)
    w.heading("Residuals", 2)
    w.figure(rd.diagnostics_figure(residuals, result, plates), dpi=150)
    cov = rd.sensor_coverage(residuals)
    if cov:
        w.heading("Sensor coverage (corner observations per cell of a 16 x 12 grid)", 2)
        w.figure(rd.coverage_figure(cov), dpi=150)
        for cn, d in cov.items():
            if d["fraction"] < rd.LOW_COVERAGE:
                w.para(f"Low coverage: the corners of camera {cn} fall in {100 * d['fraction']:.0f} % of its "
                       f"sensor (less than {100 * rd.LOW_COVERAGE:.0f} %): its intrinsics and distortion are tested "
                       "only there; show the plates in more of the image.", color="darkred")


def _solution_sigma(result: Mapping[str, Any]) -> tuple[dict | None, str]:
    """sigma per axis of H_ccs_rcs and where it comes from (contract ``solution_sigma``; else the
    joint adjustment's, labelled as such)."""
    sg = result.get("solution_sigma")
    if sg:
        return sg, "of the solution above (adjustment covariance)"
    adj = result.get("adjusted") or {}
    sg = ((adj.get("sigmas") or {}).get("H_ccs_rcs")) if "error" not in adj else None
    if sg:
        return sg, "of the joint adjustment's H_ccs_rcs (section 8); the sequential solution has no covariance"
    return None, "unknown: the joint adjustment was not run"


STATUS_COLOUR = {"pass": "darkgreen", "warn": "darkorange", "fail": "darkred"}
BANNER_COLOUR = {"pass": "#1b7a33", "warn": "#c26a00", "fail": "#a31515", "none": "#555555"}


def check_value(v: Any, unit: str | None) -> str:
    """A check's value or limit: counts and whole numbers without decimals, others with 4 (3 from 100 up)."""
    if v is None:
        return "-"
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if unit in ("corners", "images", "captures", "links") or (x.is_integer() and abs(x) >= 1):
        return str(int(round(x)))
    return f"{x:.{3 if abs(x) >= 100 else 4}f}"


def check_line(c: Mapping[str, Any]) -> str:
    """``STATUS  id: message (field = value unit, limit L unit)``; what is not recorded is left out."""
    unit = f" {c['unit']}" if c.get("unit") else ""
    parts = []
    if c.get("value") is not None:
        parts.append((f"{c['field']} = " if c.get("field") else "") + f"{check_value(c['value'], c.get('unit'))}{unit}")
    elif c.get("field"):
        parts.append(str(c["field"]))
    if c.get("limit") is not None:
        parts.append(f"limit {check_value(c['limit'], c.get('unit'))}{unit}")
    tail = f" ({', '.join(parts)})" if parts else ""
    return f"{str(c.get('status', '?')).upper():4}  {c.get('id', '')}: {c.get('message', '')}{tail}"


def _sign_off_rows(result: Mapping[str, Any], sign_off: Mapping[str, Any]) -> tuple[list, str | None]:
    fin = result.get("finalisation")
    if not isinstance(fin, Mapping):
        return [("finalisation", "NOT FINALISED (printed before the sign-off)"), ("operator (ran the calibration)", sign_off.get("operator") or "not recorded")], None
    rows = [("finalisation", f"FINALISED at {fin.get('finalised_at') or 'unknown time'}"),
            ("operator (ran the calibration)", sign_off.get("operator") or "not recorded"),
            ("reviewer (signed off)", sign_off.get("reviewer") or "not recorded"),
            ("override reason", fin.get("override_reason") or "none (no failing check overridden)")]
    if fin.get("note"):
        rows.append(("note", str(fin["note"])))
    return rows, fin.get("override_reason")


def _pose_table(w: ReportWriter, result: Mapping[str, Any]) -> None:
    """The camera pose on the robot, each value with its sigma in base_link (RCS) axes."""
    ps = robot_pose_summary(result)
    w.heading("Camera pose on the robot (H_rcs_ccs: camera optical frame CCS in base_link RCS)", 2)
    sx = ps.sigma_xyz_mm if ps.sigma_xyz_mm is not None else [None] * 3
    sr = ps.sigma_rpy_deg if ps.sigma_rpy_deg is not None else [None] * 3
    rows = [[f"{a} (mm)", _f(v, 3), _f(s, 3), f"along base_link {a}"] for a, v, s in zip("xyz", ps.xyz_mm, sx)]
    rows += [[f"{a} (deg)", _f(v, 4), _f(s, 4), f"about base_link {ax}"]
             for a, ax, v, s in zip(("roll", "pitch", "yaw"), "xyz", ps.rpy_deg, sr)]
    w.table(["quantity", "value", "sigma (1 s.d.)", "axis"], rows, align="lrrl")
    w.para(f"x, y, z: the camera centre in base_link. Angles: {RPY_CONVENTION}. Sigma {ps.where}, "
           "in base_link (RCS) axes.")


def _section_result(w: ReportWriter, result: Mapping[str, Any], sign_off: Mapping[str, Any],
                    about: list) -> None:
    checks = [c for c in (result.get("checks") or []) if isinstance(c, dict)]
    status, text = verdict(checks)
    w.banner(text, BANNER_COLOUR[status])
    rows, override = _sign_off_rows(result, sign_off)
    w.kv([("session id", sign_off.get("session_id") if sign_off.get("session_id") is not None else "not recorded"),
          ("result id", sign_off.get("result_id") if sign_off.get("result_id") is not None else "not recorded"),
          ("result document sha256", result_sha256(result)), *rows, *about])
    if override:
        w.para(f"Failing checks overridden because: {override}", color="darkred")
    w.heading("1. Result")
    _pose_table(w, result)
    solution = result.get("solution") or "sequential"
    w.kv([("solution", f"{solution} ({'joint adjustment' if solution == 'adjusted' else 'sequential chain, as in the paper'})")])
    w.para("Why: " + (result.get("solution_reason") or "result written before the solution was chosen: sequential"))
    diff = solution_difference(result)
    if diff is not None and diff["mahalanobis"] is not None and diff["mahalanobis"] > DIFFERENCE_NOTE_SIGMA:
        w.para(_difference_comment(diff), color="darkred")
    sg, where = _solution_sigma(result)
    if sg:
        _sigma_table(w, sg)
        w.para(f"sigma {where}.")
        _sigma_covers(w, result, sg)
    else:
        w.kv([("sigma per axis", where)])
    w.heading("Checks", 2)
    if not checks:
        w.lines(["no checks recorded (result written before checks existed)"])
    for c in checks:
        text = check_line(c)
        w.lines(textwrap.wrap(text, 108, subsequent_indent="      ") or [text],
                color=STATUS_COLOUR.get(str(c.get("status")), "black"))
    w.heading("Warnings", 2)
    warns = result.get("warnings") or []
    w.lines([f"! {x}" for x in warns] if warns else ["none"], color="darkred" if warns else "black")
    w.new_page()
    w.heading("Transforms")
    w.para("Rotation entries with 6 decimals, translations (last column) in mm with 3, as their sigma.")
    w.matrix("H_ccs_rcs", result["H_ccs_rcs"], nd_last=3)
    w.matrix("H_rcs_ccs", result["H_rcs_ccs"], nd_last=3)
    _conventions_table(w, result["conventions"])
    seq = result.get("sequential")
    if seq and solution != "sequential":
        w.heading("Sequential solution (the paper's)", 2)
        w.matrix("H_ccs_rcs (sequential)", seq["H_ccs_rcs"], nd_last=3)


DIFFERENCE_NOTE_SIGMA = 3.0  # adjusted - sequential beyond this (6-D, in sigma) is commented on


def _difference_comment(diff: Mapping[str, Any]) -> str:
    return (f"The adjusted and the sequential solutions differ by {diff['norm_mm']:.2f} mm, "
            f"{diff['mahalanobis']:.1f} sigma (more than {DIFFERENCE_NOTE_SIGMA:g}): more than their uncertainty "
            "explains. The sequential chain uses one image per link and the mean of the captures; a difference this "
            "large points to a weak link or a capture that disagrees (see the checks, the chain links and the "
            "residuals) rather than to noise.")


def _sigma_table(w: ReportWriter, sg: Mapping[str, Any]) -> None:
    """1-sigma and the expanded uncertainty (k = 2) of H_ccs_rcs (CCS axes) and, when the result
    has it, of H_rcs_ccs (RCS axes)."""
    k = float(sg.get("coverage_factor") or 2.0)
    rows = []
    for label, s3 in (("H_ccs_rcs, CCS axes", sg), ("H_rcs_ccs, RCS axes", sg.get("H_rcs_ccs"))):
        if not s3:
            continue
        rows += [[f"{label}: translation mm", *(_f(v, 3) for v in s3["translation_mm"]),
                  *(_f(k * v, 3) for v in s3["translation_mm"])],
                 [f"{label}: rotation deg", *(_f(v, 4) for v in s3["rotation_deg"]),
                  *(_f(k * v, 4) for v in s3["rotation_deg"])]]
    w.table(["uncertainty", "sigma x", "y", "z", f"U (k={k:g}) x", "y", "z"], rows, align="lrrrrrr")


def _sigma_covers(w: ReportWriter, result: Mapping[str, Any], sg: Mapping[str, Any]) -> None:
    """What the sigma includes, the defaults it used and the term that dominates it."""
    terms = [t.removeprefix("systematic: ") for t in (sg.get("terms") or []) if str(t).startswith("systematic")]
    if sg.get("includes_systematic") and terms:
        w.para("The sigma includes the random measurement noise (corners, tracker, robot readings) and the "
               "systematic terms " + ", ".join(terms) + ".")
    else:
        w.para("The sigma covers the random measurement noise only: systematic errors (print scale, floor "
               "tilt, camera intrinsics) are not included.", color="darkred")
    if sg.get("defaults_used"):
        w.para("Documented defaults were used for: " + ", ".join(sg["defaults_used"]) + " (docs/adjustment.md).")
    adv = (((result.get("adjusted") or {}).get("budget") or {}).get("advice") or {})
    if adv.get("text"):
        w.para("What cuts it: " + adv["text"] + ".")


def _section_inputs(w: ReportWriter, result: Mapping[str, Any]) -> None:
    w.heading("2. Inputs (SHA-256)")
    inp = result.get("inputs") or {}
    w.kv([("session.json", inp.get("session_json_sha256") or "not recorded")])
    w.table(["image", "sha256"], [[k, v] for k, v in (inp.get("images") or {}).items()], align="ll")


def _section_setup(w: ReportWriter, result: Mapping[str, Any], bundle) -> None:
    w.heading("3. Set-up")
    co = result["calibration_object"]
    if bundle is not None:
        w.heading("Cameras", 2)
        rows = []
        for cn, c in bundle.cameras.items():
            K = np.asarray(c.K)
            rows.append([cn, f"{c.width} x {c.height}", _f(K[0, 0], 2), _f(K[1, 1], 2), _f(K[0, 2], 2),
                         _f(K[1, 2], 2), intrinsics_rms(c.source), " ".join(f"{v:.4g}" for v in c.dist) or "-"])
        w.table(["camera", "size px", "fx", "fy", "cx", "cy", "intr. RMS px", "dist (OpenCV order)"], rows,
                align="llrrrrrl")
        w.table(["camera", "intrinsics source"], [[cn, c.source or "not stated in the bundle"]
                                                  for cn, c in bundle.cameras.items()], align="ll")
        w.heading("Plates", 2)
        rows = [[pn, f"{p.squares[0]} x {p.squares[1]}", _f(p.square_mm, 2), _f(p.marker_mm, 2),
                 f"{p.size_mm[0]:.1f} x {p.size_mm[1]:.1f}", p.dictionary,
                 f"{p.first_marker_id}..{p.first_marker_id + p.n_markers - 1}",
                 "ref" if pn == bundle.reference_plate else ""] for pn, p in bundle.plates.items()]
        w.table(["plate", "squares", "square mm", "marker mm", "size mm", "dictionary", "ids", ""], rows,
                align="llrrllll")
        w.heading("Tracker and robot", 2)
        rows = [[n, *(_f(v, 4) for v in xyz)] for n, xyz in bundle.tracker.nests.items()]
        w.table(["nest (TCS)", "x mm", "y mm", "z mm"], rows)
        w.kv([("robot.reflector_rcs (lever arm)", "  ".join(_f(v, 3) for v in bundle.robot.reflector_rcs) + " mm"),
              ("captures", len(bundle.captures)),
              ("evaluation shots", len(bundle.evaluation.shots) if bundle.evaluation else 0)])
    else:
        w.para("The bundle was not attached to this report: camera and plate definitions are not listed; "
               "see the inputs' hashes above.", color="darkred")
    w.heading("Chain", 2)
    w.kv([("reference plate", co["reference_plate"]), ("observed plate", co["observed_plate"]),
          ("path", " -> ".join(co["path"])), ("links used (n)", co["n_links"])])
    w.matrix("H_pn_p0", co["H_pn_p0"])
    w.matrix("H_p0_tcs", co["H_p0_tcs"])


def intrinsics_rms(source: str | None) -> str:
    """The reprojection / conversion RMS a camera's ``source`` states (chaincal's calibration and
    HALCON conversion write it there), or ``not stated``."""
    m = re.search(r"RMS\s+([0-9.]+)\s*px", source or "")
    return m.group(1) if m else "not stated"


def _image_pages(w: ReportWriter, residuals, kind: str, bundle) -> None:
    if residuals is None:
        w.para("Images not attached to this report: no per-image corners and residuals.")
        return

    plates = list(bundle.plates)
    for ir in residuals:
        if ir.kind == kind:
            w.figure(image_figure(ir, plates), dpi=150)


def _section_links(w: ReportWriter, result: Mapping[str, Any], bundle, residuals) -> None:
    co = result["calibration_object"]
    w.heading("4. Chain links (auxiliary camera images)")
    rows = []
    for l in co["links"]:
        H = np.asarray(l["H_to_from"], float)
        for p in l["plates"]:
            rows.append([l["index"], l["image"], l["camera"], f"{l['from']}->{l['to']}", p, l["corners"][p],
                         _f(l["rms_px"][p], 3), _f(np.linalg.norm(H[:3, 3]), 2),
                         _f(rotation_angle_deg(H[:3, :3]), 3)])
    w.table(["#", "image", "camera", "link", "plate", "corners", "RMS px", "|t| mm", "rot deg"], rows,
            align="rlllrrrrr")
    w.para("Each image: the detected corners of its plates (P0 green, P1 red, P2 blue, ...), the reprojection "
           "residual vectors (projected minus detected, magnified by the factor given) and the histogram of "
           "their norms per plate.")
    _image_pages(w, residuals, "chain", bundle)


def _section_registration(w: ReportWriter, result: Mapping[str, Any]) -> None:
    co = result["calibration_object"]
    reg = co["registration"]
    w.heading("5. Tracker registration (nests)")
    tol = reg["tolerance_mm"]
    rows = []
    for n in reg["nests"]:
        r = reg["residuals_mm"][n]
        nm = reg["residual_norms_mm"][n]
        p0 = co["nests_p0_mm"][n]
        rows.append([n, *(_f(v, 3) for v in p0), *(_f(v, 4) for v in r), _f(nm, 4), "pass" if nm <= tol else "FAIL"])
    w.table(["nest", "P0 x", "P0 y", "P0 z", "res x", "res y", "res z", "|res| mm", f"tol {tol}"], rows)
    if len(reg["nests"]) == 3:
        w.para("With 3 nests the residuals lie in the plane of the nests: their component normal to that plane is "
               "zero by construction (a rigid fit of 3 points leaves 3 in-plane degrees of freedom), so it tests "
               "nothing out of plane.")
    w.kv([("residual = H_p0_tcs p_tcs - p_p0, in", reg["frame"]), ("RMS mm", _f(reg["rms_mm"], 4)),
          ("max mm", _f(reg["max_mm"], 4)),
          ("verdict", "PASS" if reg["max_mm"] <= tol else f"FAIL (max {reg['max_mm']:.4f} > {tol} mm)")])

    w.figure(registration_figure(reg), dpi=150)
    ns = co.get("nest_stereo")
    if ns:
        w.heading("Nest stereo", 2)
        w.table(["nest", "surface x", "surface y", "surface z", "ray distances mm"],
                [[n, *(_f(v, 3) for v in d["surface_point_mm"]), " ".join(_f(v, 3) for v in d["ray_distances_mm"])]
                 for n, d in ns.items()], align="lrrrl")
    ha = result.get("heading_alignment")
    if ha:
        w.heading("Heading alignment (IMU)", 2)
        w.kv([("offset deg", _f(ha["offset_deg"], 4)), ("rotation centre TCS xy", "  ".join(_f(v, 2) for v in ha["centre_tcs_xy"])),
              ("radius mm", _f(ha["radius_mm"], 2)), ("RMS deg", _f(ha["rms_deg"], 4)),
              ("residuals deg", " ".join(_f(v, 3) for v in ha["residuals_deg"]))])


def _section_captures(w: ReportWriter, result: Mapping[str, Any], bundle, residuals) -> None:
    w.heading("6. Robot captures")
    rows = []
    for c in result["captures"]:
        H = np.asarray(c["H_ccs_rcs"], float)
        t = inv_H(H)[:3, 3]
        rows.append([c["index"], c["image"], c["plate"], c["corners"], _f(c["rms_px"], 3),
                     "  ".join(_f(v, 2) for v in t)])
    w.table(["#", "image", "plate", "corners", "RMS px", "camera position in RCS (mm)"], rows, align="rllrrl")
    sp = result.get("capture_spread")
    if sp:
        w.kv([("capture spread RMS mm / deg", f"{_f(sp['rms_translation_mm'])} / {_f(sp['rms_rotation_deg'], 4)}"),
              ("max pair mm / deg", f"{_f(sp['max_pair_translation_mm'])} / {_f(sp['max_pair_rotation_deg'], 4)}")])
    _image_pages(w, residuals, "capture", bundle)


def _section_evaluation(w: ReportWriter, result: Mapping[str, Any], bundle) -> None:
    ev = result.get("evaluation")
    w.heading("7. Evaluation")
    if not ev:
        w.para("The bundle has no evaluation shots.")
        return
    s = ev["summary"]
    w.kv([("reference point TCS mm", "  ".join(_f(v, 3) for v in ev["reference_point_tcs"])),
          ("shots", s["n"]), ("within 10 mm", f"{s['n_within_10mm']} ({_f(s['percent_within_10mm'], 1)} %)")])
    w.table(["metric", "mean", "RMS", "max", "median", "N"],
            [["e_perp (mm)", *(_f(s["e_perp_mm"][k], 3) for k in ("mean", "rms", "max", "median")), s["n"]],
             ["e_px (px)", *(_f(s["e_px"][k], 3) for k in ("mean", "rms", "max", "median")), s["n"]]])

    C, _ = pose_covariance_rcs(result, "H_ccs_rcs")
    w.figure(eperp_distance_figure(ev["shots"], None if C is None else (C, np.asarray(result["H_ccs_rcs"], float))),
             dpi=150)
    w.table(["shot", "e_perp mm", "e_px", "dx px", "dy px", "measured x", "measured y", "distance mm"],
            [[p["shot"], _f(p["e_perp_mm"], 3), _f(p["e_px"], 3), _f(p["delta_px"][0], 2), _f(p["delta_px"][1], 2),
              _f(p["point_px"][0], 2), _f(p["point_px"][1], 2), _f(p["depth_mm"], 1)] for p in ev["shots"]])
    st = _single_study(result, bundle)
    if st is not None:

        w.figure(plot_accuracy(st, width_in=5.0), height_in=5.2)


AXIS_LABELS = ("rx", "ry", "rz", "tx", "ty", "tz")


def _difference_table(w: ReportWriter, diff: Mapping[str, Any] | None) -> None:
    """Adjusted minus sequential camera pose on the robot, per RCS axis, in mm / deg and in sigma."""
    if diff is None:
        return
    w.heading("Adjusted - sequential (camera pose on the robot, RCS axes)", 2)
    vals = [*diff["rotation_deg"], *diff["translation_mm"]]
    w.table(["", *AXIS_LABELS],
            [["difference (deg / mm)", *(_f(v, 4 if k < 3 else 3) for k, v in enumerate(vals))],
             ["in sigma", *(_f(v, 1) for v in diff["sigma_units"])]], align="lrrrrrr")
    m = diff["mahalanobis"]
    text = (f"|dt| = {diff['norm_mm']:.3f} mm; 6-D distance with the correlations: "
            + (f"{m:.1f} sigma." if m is not None else "not defined (singular covariance)."))
    if m is not None and m > DIFFERENCE_NOTE_SIGMA:
        w.para(text + " " + _difference_comment(diff), color="darkred")
    else:
        w.para(text + f" Within {DIFFERENCE_NOTE_SIGMA:g} sigma: the two solutions agree within their uncertainty.")


def _correlation_table(w: ReportWriter, result: Mapping[str, Any]) -> None:
    """The 6x6 correlation matrix of the camera pose on the robot (RCS axes)."""
    C, where = pose_covariance_rcs(result)
    if C is None:
        return
    w.heading("Correlation matrix of the camera pose on the robot (RCS axes)", 2)
    R = correlation(C)
    w.table(["", *AXIS_LABELS], [[a, *(f"{v:+.2f}" for v in R[i])] for i, a in enumerate(AXIS_LABELS)],
            align="lrrrrrr")
    w.para("rx ry rz: rotation about the base_link axes (deg), tx ty tz: camera centre along them (mm); "
           f"covariance {where}. |r| near 1 means the data separate the two poorly.")


def _adjusted_section(w: "ReportWriter", result: Mapping[str, Any]) -> None:
    """Section 8: joint adjustment, sigmas and the error budget (``adjusted`` block)."""
    adj = result.get("adjusted")
    w.heading("8. Joint adjustment and uncertainty")
    if not adj:
        w.para("The joint adjustment was not run for this result (chaincal run --no-adjust).")
        return
    if "error" in adj:
        w.para(f"The joint adjustment failed: {adj['error']}", color="darkred")
        return
    w.para("One least-squares problem over every corner of every image, the tracker nest readings and the "
           "robot pose readings (robust loss; weights from the stated standard deviations). The sequential "
           "result above is kept unchanged.")
    w.matrix("H_ccs_rcs (adjusted)", adj["H_ccs_rcs"])
    seq = adj.get("sequential") or {}
    w.kv([("adjusted - sequential", f"{_f(seq.get('difference_translation_mm'), 3)} mm, "
                                    f"{_f(seq.get('difference_rotation_deg'), 4)} deg"),
          ("variance factor", _f(adj.get("variance_factor"), 3)), ("redundancy", adj.get("redundancy")),
          ("observations / unknowns", f"{adj.get('n_observations')} / {adj.get('n_unknowns')}")])
    sg = adj["sigmas"]["H_ccs_rcs"]
    w.table(["sigma (1 s.d.)", "x", "y", "z"],
            [["rotation deg (CCS axes)", *(_f(v, 4) for v in sg["rotation_deg"])],
             ["translation mm (CCS axes)", *(_f(v, 3) for v in sg["translation_mm"])]], align="lrrr")
    _difference_table(w, solution_difference(result))
    _correlation_table(w, result)
    w.heading("Error budget (sigma contributed per group, H_ccs_rcs)", 2)
    rows = []
    for g in adj["budget"]["groups"]:
        sgm = g["H_ccs_rcs"]["sigma"]
        rows.append([g["group"], *(_f(v, 4) for v in sgm[:3]), *(_f(v, 3) for v in sgm[3:])])
    w.table(["group", "rx deg", "ry deg", "rz deg", "tx mm", "ty mm", "tz mm"], rows, align="lrrrrrr")
    _plate_scale_table(w, adj.get("plate_scale"))
    outl = adj.get("outliers") or []
    w.heading("Outliers", 2)
    w.lines([o.get("message", str(o)) for o in outl[:40]] or ["none"], color="darkred" if outl else "black")
    if len(outl) > 40:
        w.lines([f"... and {len(outl) - 40} more"])


def _plate_scale_table(w: "ReportWriter", ps: Mapping[str, Any] | None) -> None:
    """Print scale per plate (``adjusted.plate_scale``, docs/adjustment.md); nothing for older results."""
    if not ps:
        return
    w.heading("Plate print scale (printed / nominal size)", 2)
    rows = []
    for p, b in ps.items():
        est, sig = b.get("estimate"), b.get("sigma")
        rows.append([p, f"{100 * (est - 1):+.3f}" if est is not None else "-",
                     f"{100 * sig:.3f}" if sig else "-",
                     "estimated" if b.get("observable") else f"held ({b.get('source', 'nominal')})",
                     f"{100 * b['sigma_if_estimated']:.3f}" if b.get("sigma_if_estimated") else "-"])
    w.table(["plate", "off nominal %", "sigma %", "", "sigma if estimated %"], rows, align="lrrlr")

