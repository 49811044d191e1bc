"""The report of the joint adjustment: covariance, sigmas, error budget, residuals, outliers.

The covariance ``(J^T J)^-1`` (whitened residuals) and the budget come from the same Jacobian as
the solve (:func:`.solve.jacobian`): the budget splits the covariance of ``H_ccs_rcs`` exactly into
``N^-1 J_g^T J_g N^-1`` per observation group g; systematic terms are propagated linearly as
consider parameters (their residual derivatives by central differences) and added.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import inv_H, pose_difference, transform_points
from .lie import REPORT_UNITS, inverse_jacobian, project
from .advice import advice
from .model import Problem
from .scale import scale_block, scale_checks
from .settings import AXES, AXIS_UNITS, AdjustSettings
from .solve import jacobian


def random_covariance(Ninv: np.ndarray, prob: Problem) -> np.ndarray:
    """Covariance (6, 6) of ``H_ccs_rcs`` without systematic terms, reported units (deg, mm),
    from the inverse normal matrix ``Ninv`` (n, n) of ``prob``."""
    sx = prob.slices["H_ccs_rcs"]
    return REPORT_UNITS @ Ninv[sx, sx] @ REPORT_UNITS


def report(prob: Problem, x, res, result, flags, s: AdjustSettings, n_iter, plates=None,
           scale_test: dict | None = None, inputs: dict | None = None) -> dict:
    """The ``adjusted`` block (see :func:`chaincal.adjust.adjust_result`) of the solution ``x``;
    ``plates`` (name -> PlateSpec) names the sizes to measure in the print-scale check,
    ``scale_test`` is the significance test of the estimated scales (or None), ``inputs`` what
    the systematic terms were taken from (:func:`.systematic.uncertainty_inputs`)."""
    J = jacobian(prob, x)
    N = J.T @ J
    Ninv = np.linalg.inv(N)
    sx = prob.slices["H_ccs_rcs"]
    A = Ninv[sx, :]  # (6, n)
    H_ccs_rcs = prob.block_pose(x, "H_ccs_rcs")
    C_rand = random_covariance(Ninv, prob)
    G = inverse_jacobian(H_ccs_rcs)
    budget, C_sys, sens_out = _budget(prob, x, J, A)
    C_tot = C_rand + C_sys
    var_tot = np.diag(C_tot)

    def sig(C):
        d = np.sqrt(np.maximum(np.diag(C), 0))
        return {"rotation_deg": d[:3].tolist(), "translation_mm": d[3:].tolist()}

    def cov_doc(C, frame, desc):
        return {"order": AXES, "units": AXIS_UNITS, "frame": frame, "perturbation": desc, "matrix": C.tolist()}

    desc_c = "left: R = Exp(r) R_hat with r [deg] about CCS axes; t = t_hat + dt [mm] along CCS axes (t of H_ccs_rcs)"
    desc_r = "left: R = Exp(r) R_hat with r [deg] about RCS axes; t = t_hat + dt [mm] along RCS axes (camera centre in RCS)"
    budget_doc = []
    for name, kind, C in budget:
        d = np.diag(C)
        Ci = G @ C @ G.T
        budget_doc.append({
            "group": name, "kind": kind,
            "H_ccs_rcs": {"sigma": np.sqrt(np.maximum(d, 0)).tolist(),
                          "variance_fraction": (d / np.where(var_tot > 0, var_tot, 1)).tolist()},
            "H_rcs_ccs": {"sigma": np.sqrt(np.maximum(np.diag(Ci), 0)).tolist(),
                          "variance_fraction": (np.diag(Ci) / np.maximum(np.diag(G @ C_tot @ G.T), 1e-300)).tolist()},
        })
    resid, outliers = _residuals(prob, x, flags)
    rw = prob.residuals(x)
    dof = prob.m - prob.n
    vf = float(rw @ rw / dof) if dof > 0 else None
    plate_scale = scale_block(prob, x, Ninv, s)
    H_p0_tcs = prob.block_pose(x, "tracker")
    obs = result["calibration_object"]["observed_plate"]
    H_pn_p0 = prob.plate_pose(x, obs)
    H_seq = np.array(result["H_ccs_rcs"], float)
    dt, dr = pose_difference(H_ccs_rcs, H_seq)
    return {
        "method": "joint sparse nonlinear least squares (scipy least_squares, "
                  f"{s.loss} loss with f_scale {s.f_scale} sigma, then linear loss without outliers)",
        "H_ccs_rcs": H_ccs_rcs.tolist(),
        "H_rcs_ccs": inv_H(H_ccs_rcs).tolist(),
        "H_pn_p0": H_pn_p0.tolist(),
        "H_p0_tcs": H_p0_tcs.tolist(),
        "plates": {p: prob.plate_pose(x, p).tolist() for p in [prob.ref] + [k.split(":")[1] for k in prob.slices if k.startswith("plate:")]},
        "captures": [{"capture": c.index, "image": c.image, "H_tcs_rcs": prob.robot_pose(x, c, {})[0].tolist()}
                     for c in prob.captures],
        "covariance": {
            "H_ccs_rcs": cov_doc(C_tot, "CCS", desc_c),
            "H_rcs_ccs": cov_doc(G @ C_tot @ G.T, "RCS", desc_r),
            "random": {"H_ccs_rcs": C_rand.tolist(), "H_rcs_ccs": (G @ C_rand @ G.T).tolist()},
            "includes_systematic": bool(prob.consider),
            "terms": [name for name, _, _ in budget],
        },
        "sigmas": {"H_ccs_rcs": sig(C_tot), "H_rcs_ccs": sig(G @ C_tot @ G.T),
                   "translation_mm": sig(C_tot)["translation_mm"], "rotation_deg": sig(C_tot)["rotation_deg"],
                   "frame": "translation_mm and rotation_deg: H_ccs_rcs, CCS axes"},
        "budget": {"axes": AXES, "units": AXIS_UNITS,
                   "note": "sigma: square root of the group's share of the variance; shares add up to the total",
                   "groups": budget_doc, "systematic_terms": sens_out,
                   "advice": advice(budget, C_tot, inputs or {})},
        "uncertainty_inputs": inputs,
        "outliers": outliers,
        "plate_scale": plate_scale,
        "plate_scale_test": scale_test,
        "checks": scale_checks(plate_scale, plates, s.plate_scale, s.plate_scale_observable_ppm * 1e-6,
                               s.plate_scale_reason, scale_test),
        "residuals": resid,
        "sequential": {"H_ccs_rcs": H_seq.tolist(), "difference_translation_mm": dt, "difference_rotation_deg": dr},
        "variance_factor": vf,
        "redundancy": int(dof),
        "n_observations": int(prob.m),
        "n_unknowns": int(prob.n),
        "iterations": int(n_iter),
        "converged": bool(res.status > 0),
        "settings": s.to_dict(),
    }


def _budget(prob: Problem, x, J: np.ndarray, A: np.ndarray):
    """Budget entries ``(group, kind, C (6, 6) reported units)``, the systematic covariance and
    the consider terms' sensitivities. ``A``: the rows of ``N^-1`` of ``H_ccs_rcs`` (6, n)."""
    budget = []
    for name, rows in prob.group_rows().items():
        B = J[rows] @ A.T  # (m_g, 6)
        C = REPORT_UNITS @ (B.T @ B) @ REPORT_UNITS
        budget.append((name, "random", C))
    # systematic (consider) terms
    sens_out = {}
    groups, C_sys = consider_covariance(prob.consider, A, J.T @ consider_jacobian(prob, x))
    for cname, grp, sig, S in groups:
        sens_out[cname] = {"sigma": float(sig), "group": grp, "effect_of_1_sigma": (S * sig).tolist()}
    by_group: dict[str, np.ndarray] = {}
    for cname, grp, sig, S in groups:
        by_group[grp] = by_group.get(grp, 0) + np.outer(S, S) * sig**2
    for grp, C in by_group.items():
        budget.append((grp, "systematic", C))
    return budget, C_sys, sens_out


def consider_jacobian(prob: Problem, x: np.ndarray) -> np.ndarray:
    """Derivative (m, k) of the whitened residuals of ``prob`` at ``x`` with respect to its k
    consider parameters (``prob.consider``, internal units), by central differences."""
    out = np.zeros((prob.m, len(prob.consider)))
    for i, (_, _, sig) in enumerate(prob.consider):
        e = np.zeros(len(prob.consider))
        h = max(sig, 1e-9) * 1e-3
        e[i] = h
        out[:, i] = (prob.residuals(x, e) - prob.residuals(x, -e)) / (2 * h)
    return out


def consider_covariance(consider: list[tuple[str, str, float]], A: np.ndarray, JtD: np.ndarray):
    """The consider parameters' effect on ``H_ccs_rcs``: ``dx/dc = -N^-1 J^T dr/dc``.

    Parameters
    ----------
    consider : ``(name, group, sigma)`` per consider parameter (``Problem.consider``).
    A : (6, n) the rows of ``N^-1`` of ``H_ccs_rcs`` (internal units).
    JtD : (n, k) ``J^T dr/dc`` (:func:`consider_jacobian`).

    Returns
    -------
    (list of ``(name, group, sigma, S)`` with ``S`` (6,) the effect per internal unit in reported
    units (deg, mm), the systematic covariance ``sum S S^T sigma^2`` (6, 6) in reported units)
    """
    out, C = [], np.zeros((6, 6))
    for i, (cname, grp, sig) in enumerate(consider):
        S = -REPORT_UNITS @ (A @ JtD[:, i])
        out.append((cname, grp, sig, S))
        C += np.outer(S, S) * sig**2
    return out, C


def _residuals(prob: Problem, x, flags: list[dict]):
    """Residual summaries per observation group and the outliers (the flags, then left-out corners)."""
    ru = prob.residuals(x, unweighted=True)
    resid = {"corners": [], "nests": {}, "captures": []}
    outliers = list(flags)
    for kind, obj, sl in prob.rows:
        if kind == "corners":
            rr = ru[sl].reshape(-1, 2)
            nrm = np.linalg.norm(rr, axis=1)
            resid["corners"].append({"kind": obj.kind, "image": obj.image, "plate": obj.plate,
                                     "n": int(len(rr)), "n_rejected": int((~obj.keep).sum()),
                                     "sigma_px": obj.sigma, "rms_px": float(np.sqrt(np.mean(nrm**2))),
                                     "max_px": float(nrm.max()) if len(nrm) else None})
        elif kind == "nest":
            resid["nests"][obj.name] = {"residual_mm": ru[sl].tolist(), "sigma_mm": obj.sigma,
                                        "normal_only": obj.normal_only is not None}
        elif kind == "reflector":
            resid["captures"].append({"capture": obj.index, "image": obj.image,
                                      "reflector_residual_mm": ru[sl].tolist(), "sigma_mm": obj.sigma_refl})
        elif kind == "yaw":
            resid["captures"][-1]["yaw_residual_deg"] = math.degrees(float(ru[sl][0]))
    for b in prob.corners:
        for k in np.where(~b.keep)[0]:
            H = prob.cam_pose(x, b)
            r = project(b.cam, transform_points(H, b.obj[k:k + 1] * prob.scale_factor(x, b.plate)))[0] - b.px[k]
            outliers.append({"kind": "corner", "image": b.image, "plate": b.plate, "corner_id": int(b.ids[k]),
                             "residual_px": r.tolist(), "normalized": float(np.linalg.norm(r) / b.sigma),
                             "message": f"image {b.image}, plate {b.plate}, corner {int(b.ids[k])}: "
                                        f"{np.linalg.norm(r):.2f} px off ({np.linalg.norm(r) / b.sigma:.1f} sigma); "
                                        "left out"})
    return resid, outliers
