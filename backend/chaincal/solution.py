"""The result's solution and checks: adjusted or sequential, evaluation, named checks, no NaN.

Pure core (the result-format contract is in docs/formats.md). :func:`finish_result` completes
the document that :func:`chaincal.pipeline.run_pipeline` assembled from the paper's sequential
chain: it adds the joint adjustment, chooses the solution the top-level ``H_ccs_rcs`` carries
(``solution``, ``solution_reason``, ``solution_sigma``; the other one in ``sequential`` or
``adjusted``), evaluates the shots with it, lists the :mod:`chaincal.checks` and replaces any
non-finite number by null.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import numpy as np

from . import checks as ck
from .adjust import adjust_result
from .bundle import Bundle
from .consistency import sigma_consistency_check
from .conventions import pose_conventions
from .errors import ChaincalError
from .evaluation import accuracy, accuracy_summary, evaluation_shots
from .geometry import inv_H

SOLUTIONS = ("adjusted", "sequential")


def _adjust(bundle: Bundle, result: dict) -> dict:
    """The ``adjusted`` block (or ``{"error": ...}``), with its outliers among the warnings."""

    warnings = result["warnings"]
    try:
        adj = adjust_result(bundle, result)
    except (ChaincalError, np.linalg.LinAlgError, ValueError, FloatingPointError) as e:
        warnings.append(f"joint adjustment failed: {e}")
        return {"error": str(e)}
    outl = adj.get("outliers", [])
    for o in outl:
        if o.get("kind") != "corner":
            warnings.append(f"joint adjustment: {o.get('message')}")
    corners: dict[str, int] = {}
    for o in outl:
        if o.get("kind") == "corner":
            key = f"{o['image']} ({o['plate']})"
            corners[key] = corners.get(key, 0) + 1
    if corners:
        warnings.append("joint adjustment left out outlying corners: "
                        + ", ".join(f"{n} in {k}" for k, n in sorted(corners.items())))
    return adj


def _finite_H(H) -> bool:
    try:
        a = np.asarray(H, float)
    except (TypeError, ValueError):
        return False
    return a.shape == (4, 4) and bool(np.all(np.isfinite(a)))


COVERAGE_K = 2.0  # expanded uncertainty U = k sigma (GUM, about 95 %)


def _axes_sigma(sg) -> dict | None:
    try:
        out = {k: [float(v) for v in sg[k]] for k in ("translation_mm", "rotation_deg")}
    except (KeyError, TypeError, ValueError):
        return None
    if any(len(v) != 3 or not all(math.isfinite(x) for x in v) for v in out.values()):
        return None
    return out


def adjusted_sigma(adjusted: dict | None) -> dict | None:
    """The delivered uncertainty of the adjustment, or None.

    ``{"translation_mm": [3], "rotation_deg": [3]}`` of H_ccs_rcs along the CCS axes, plus
    ``H_rcs_ccs`` (the same for the camera pose in the robot frame, along the RCS axes),
    ``includes_systematic``, ``terms`` (the budget groups the sigma includes), ``defaults_used``
    (inputs taken from documented defaults), ``coverage_factor`` k and ``expanded`` (k sigma of
    both, about 95 %).
    """
    try:
        out = _axes_sigma(adjusted["sigmas"]["H_ccs_rcs"])
    except (KeyError, TypeError):
        return None
    if out is None:
        return None
    inv = _axes_sigma((adjusted.get("sigmas") or {}).get("H_rcs_ccs") or {})
    cov = adjusted.get("covariance") or {}
    out["H_rcs_ccs"] = inv
    out["includes_systematic"] = bool(cov.get("includes_systematic"))
    out["terms"] = list(cov.get("terms") or [])
    out["defaults_used"] = list((adjusted.get("uncertainty_inputs") or {}).get("defaults_used") or [])
    out["coverage_factor"] = COVERAGE_K
    out["expanded"] = {"H_ccs_rcs": {k: [COVERAGE_K * v for v in out[k]] for k in ("translation_mm", "rotation_deg")},
                       "H_rcs_ccs": ({k: [COVERAGE_K * v for v in inv[k]] for k in inv} if inv else None)}
    return out


def choose_solution(adjusted: dict | None, preference: str, n_captures: int = 2) -> tuple[str, str]:
    """(``"adjusted"`` or ``"sequential"``, one sentence why).

    The adjusted solution when it converged with a finite solution and uncertainty, with one robot
    capture too: its covariance (with the systematic terms) describes it, not the sequential
    chain, whose error against it was up to 108 (squared Mahalanobis distance) on rendered real
    cells (docs/decisions.md).
    """
    if preference == "sequential":
        return "sequential", "the bundle's settings ask for the sequential solution (settings.solution)"
    if adjusted is None:
        return "sequential", "the joint adjustment was not run (--no-adjust)"
    if "error" in adjusted:
        return "sequential", f"the joint adjustment failed: {adjusted['error']}"
    if not adjusted.get("converged", False):
        return "sequential", "the joint adjustment did not converge"
    if not _finite_H(adjusted.get("H_ccs_rcs")) or adjusted_sigma(adjusted) is None:
        return "sequential", "the joint adjustment gave no finite solution or uncertainty"
    if n_captures < 2:
        return "adjusted", ("the joint adjustment converged; with a single robot capture too it is the solution "
                            "its covariance (systematic terms included) describes, and on rendered scenes it was "
                            "as accurate as the sequential chain with systematic errors and more accurate without")
    return "adjusted", ("the joint adjustment converged and its checks pass; it uses every corner, nest "
                        "and pose reading at once and is more accurate than the sequential chain")


def _set_solution(result: dict, adjusted: dict | None, preference: str) -> None:
    """Top-level H of the chosen solution; ``sequential``, ``solution``, ``solution_reason``, ``solution_sigma``.

    ``solution_sigma`` is the adjustment's sigma whenever the adjustment converged (for the
    sequential solution of a single capture too: both use the same observations), else None.
    """
    H_seq = np.asarray(result["H_ccs_rcs"], float)
    result["sequential"] = {"H_ccs_rcs": H_seq.tolist(), "H_rcs_ccs": inv_H(H_seq).tolist(),
                            "conventions": pose_conventions(H_seq)}
    n_cap = len(result.get("captures") or [])
    sol, why = choose_solution(adjusted, preference, n_cap)
    result["solution"], result["solution_reason"] = sol, why
    ok = adjusted is not None and "error" not in adjusted and adjusted.get("converged", False)
    result["solution_sigma"] = adjusted_sigma(adjusted) if ok and (sol == "adjusted" or n_cap < 2) else None
    if sol == "adjusted":
        H = np.asarray(adjusted["H_ccs_rcs"], float)
        result["H_ccs_rcs"], result["H_rcs_ccs"] = H.tolist(), inv_H(H).tolist()
        result["conventions"] = pose_conventions(H)


def _evaluate(result: dict, bundle: Bundle, heading, cs: ck.CheckSettings) -> list[ck.Check]:
    """``evaluation`` of the top-level solution (and the sequential summary); its checks."""

    if not (bundle.evaluation and bundle.evaluation.shots):
        return []
    p_tcs = np.array(bundle.evaluation.reference_point_tcs, float)
    H = np.asarray(result["H_ccs_rcs"], float)
    acc = accuracy([("result", H), ("sequential", np.asarray(result["sequential"]["H_ccs_rcs"], float))],
                   bundle, heading)
    shots = [{k: v for k, v in p.items() if k != "calibration"} for p in acc["pairs"] if p["calibration"] == "result"]
    seq = [p for p in acc["pairs"] if p["calibration"] == "sequential"]

    result["evaluation"] = {"reference_point_tcs": p_tcs.tolist(), "shots": shots,
                            "summary": accuracy_summary([p["e_perp_mm"] for p in shots], [p["e_px"] for p in shots]),
                            "solution": result["solution"]}
    result["sequential"]["evaluation_summary"] = accuracy_summary([p["e_perp_mm"] for p in seq],
                                                                  [p["e_px"] for p in seq])
    cams = [bundle.cameras[bundle.shot_camera(s)].model_obj() for s in bundle.evaluation.shots]
    shots = evaluation_shots(bundle, heading)
    out = ck.evaluation_checks(H, shots, cams, p_tcs, cs.shot_offset_frac, cs.shot_max_e_perp_mm)
    if all(c.status == "pass" for c in out):
        cons = _consistency(result, bundle, H, shots, cams, p_tcs, cs)
        out += [cons] if cons is not None else []
    return out


def _consistency(result: dict, bundle: Bundle, H, shots, cams, p_tcs, cs: ck.CheckSettings):
    """``evaluation.consistency`` of the shots against the adjustment's covariance (None without it)."""

    adj = result.get("adjusted")
    if not adj or "error" in adj or not adj.get("converged"):
        return None
    try:
        C = np.asarray(adj["covariance"]["H_ccs_rcs"]["matrix"], float)
    except (KeyError, TypeError, ValueError):
        return None
    if C.shape != (6, 6) or not np.all(np.isfinite(C)):
        return None
    inputs = adj.get("uncertainty_inputs") or {}
    tilt = float(((inputs.get("floor_tilt_sigma_deg") or {}).get("value")) or 0.0)
    heading = float((adj.get("settings") or {}).get("heading_sigma_deg") or 0.01)
    return sigma_consistency_check(H, C, shots, cams, p_tcs, np.asarray(bundle.robot.reflector_rcs, float),
                                   tilt, heading, cs.shot_pick_sigma_px, adj["covariance"].get("terms") or [])


def sanitize(doc: Any, path: str = "", found: list[str] | None = None) -> Any:
    """A copy of a JSON-like document with every NaN/infinity replaced by None (paths in ``found``)."""
    if isinstance(doc, dict):
        return {k: sanitize(v, f"{path}.{k}" if path else str(k), found) for k, v in doc.items()}
    if isinstance(doc, (list, tuple)):
        return [sanitize(v, f"{path}[{i}]", found) for i, v in enumerate(doc)]
    if isinstance(doc, (float, np.floating)):
        f = float(doc)
        if not math.isfinite(f):
            if found is not None:
                found.append(path)
            return None
        return f
    if isinstance(doc, np.integer):
        return int(doc)
    return doc


def finish_result(result: dict, bundle: Bundle, settings, heading, poses: list, tracker,
                  report: Callable[[float, str], None], extra_checks: Sequence[ck.Check] = ()) -> dict:
    """Complete a sequential result in place: adjustment, solution, evaluation, checks, no NaN.

    Parameters
    ----------
    result : the sequential ``chaincal-result/1`` document (top-level H: the sequential mean).
    settings : :class:`~chaincal.pipeline.PipelineSettings` (bundle settings applied).
    heading : the heading alignment or None.
    poses : (field, description, PlatePose) of every plate pose (chain images, captures).
    tracker : the tracker registration, :class:`chaincal.pipeline.TrackerRegistration` (``nests_p0``,
        ``H_p0_tcs``, ``fit``, ``names``).
    extra_checks : checks of earlier stages (``chain.images``), listed after the plate poses'.
    """
    cs = settings.checks
    adjusted = None
    if settings.adjust:
        report(0.93, "joint adjustment and uncertainty")
        adjusted = _adjust(bundle, result)
        result["adjusted"] = adjusted
    _set_solution(result, adjusted, settings.solution)
    report(0.97, "evaluation and checks")
    found: list = []
    checks: list[ck.Check] = []
    checks.append(ck.nest_distance_check(tracker.nests_p0, {k: np.array(v, float) for k, v in bundle.tracker.nests.items()},
                                         settings.nest_distance_tolerance_mm))
    checks.append(ck.registration_check(tracker.fit.norms, tracker.names, settings.registration_tolerance_mm))
    checks += ck.pose_checks(poses, settings.link_rms_warn_px, cs.small_plate_corners, settings.pose_limits.ippe_ratio)
    checks += list(extra_checks)
    checks += ck.weak_link_checks(poses, {p: spec.n_corners for p, spec in bundle.plates.items()}, cs)
    checks += ck.tracker_range_checks(ck.tracker_readings(bundle), cs.tracker_range_mm)
    readings = [c.robot_pose for c in bundle.captures]
    checks += ck.lever_arm_checks(result["captures"], tracker.H_p0_tcs, bundle.robot.reflector_rcs, readings,
                                  cs.robot_size_mm)
    checks += ck.reflector_rcs_checks(bundle.robot.reflector_rcs, np.asarray(result["H_rcs_ccs"], float),
                                      cs.robot_size_mm)
    checks += ck.capture_checks(result["captures"], readings,
                                adjusted if adjusted and "error" not in adjusted else None, cs)
    checks.append(ck.adjustment_check(adjusted))
    if adjusted and "error" not in adjusted:  # plates.print_scale (chaincal.adjust.scale)
        checks += [ck.Check(**c) for c in adjusted.get("checks", [])]
    ev = _evaluate(result, bundle, heading, cs)
    upstream = [c.id for c in checks if c.status == "fail" and c.id.split(".")[0] in ("robot", "captures", "tracker")]
    for c in ev:
        if c.status == "fail" and upstream:
            c.message += f"; {upstream[0]} fails too: fix that first, the evaluation depends on it"
    checks += ev
    clean = sanitize(result, "", found)
    result.clear()
    result.update(clean)
    if found:
        checks.append(ck.Check("result.finite", "warn",
                               f"{len(found)} values could not be computed and are null: "
                               + ", ".join(found[:5]) + ("..." if len(found) > 5 else ""), found[0]))
    result["checks"] = [c.to_dict() for c in checks]
    for c in ck.failing(result["checks"]):
        result["warnings"].append(f"check {c['id']} failed: {c['message']}")
    return result
