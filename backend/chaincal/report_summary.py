"""What page 1 of the calibration report states: the figures a reviewer signs.

- the camera pose on the robot (``H_rcs_ccs``: the camera centre in base_link / RCS, mm, and
  roll, pitch, yaw in degrees), each value with its sigma in RCS axes;
- the verdict of the checks (pass, warnings, failed checks);
- the SHA-256 of the result document, so that a printed report names the document it describes;
- how far the adjusted solution lies from the sequential one, in units of its sigma.

Pure: numbers in, numbers and short strings out. Frames and units as everywhere: ``H_a_b`` maps
frame b into frame a; mm and degrees.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from .geometry import inv_H

__all__ = ["RPY_CONVENTION", "PoseSummary", "pose_covariance_rcs", "robot_pose_summary", "verdict",
           "result_sha256", "solution_difference", "correlation"]

#: how roll, pitch and yaw are defined (ROS / URDF ``rpy``, HALCON's is different)
RPY_CONVENTION = ("roll, pitch, yaw about the fixed base_link (RCS) axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll) "
                  "(ROS / URDF rpy)")


def pose_covariance_rcs(result: Mapping[str, Any], which: str = "H_rcs_ccs") -> tuple[np.ndarray | None, str]:
    """Covariance of the camera pose on the robot ``H_rcs_ccs``, RCS axes (``which="H_ccs_rcs"``:
    of ``H_ccs_rcs``, CCS axes).

    The one place the report reads it (``adjusted.covariance.<which>``).

    Returns
    -------
    C : (6, 6) or None
        Order ``[rx, ry, rz, tx, ty, tz]``: rotation in degrees about the RCS axes (left
        perturbation ``R = Exp(r) R_hat``), translation in mm along the RCS axes (the camera
        centre). None when the result has no joint adjustment.
    where : str
        What the covariance is of (the adjustment, or why there is none).
    """
    adj = result.get("adjusted") or {}
    if not adj:
        return None, "no sigma: the joint adjustment was not run"
    if "error" in adj:
        return None, "no sigma: the joint adjustment failed"
    cov = (adj.get("covariance") or {}).get(which)
    if not isinstance(cov, Mapping) or cov.get("matrix") is None:
        return None, "no sigma: the result has no covariance in RCS axes"
    C = np.asarray(cov["matrix"], float).reshape(6, 6)
    if (result.get("solution") or "sequential") == "adjusted":
        return C, "of the joint adjustment (the solution given)"
    return C, "of the joint adjustment (the sequential solution given has none of its own)"


def _rpy(R: np.ndarray) -> np.ndarray:
    """[roll, pitch, yaw] in radians, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX")
    return np.array([roll, pitch, yaw])


def _rpy_jacobian(R: np.ndarray) -> np.ndarray:
    """d[roll, pitch, yaw] / d r (3x3, rad/rad) for a left perturbation ``Exp(r) R``."""
    eps = 1e-7
    J = np.zeros((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        a = _rpy(Rotation.from_rotvec(d).as_matrix() @ R)
        b = _rpy(Rotation.from_rotvec(-d).as_matrix() @ R)
        J[:, k] = (np.angle(np.exp(1j * (a - b)))) / (2 * eps)
    return J


@dataclass
class PoseSummary:
    """The camera pose on the robot with its sigma.

    Attributes
    ----------
    xyz_mm : (3,) camera centre in RCS [mm] (translation of ``H_rcs_ccs``).
    rpy_deg : (3,) roll, pitch, yaw [deg] (:data:`RPY_CONVENTION`).
    sigma_xyz_mm : (3,) sigma along the RCS axes [mm], or None.
    sigma_rpy_deg : (3,) sigma of roll, pitch and yaw [deg], or None (also near pitch +-90 deg,
        where roll and yaw are not separable).
    where : what the sigma is of (:func:`pose_covariance_rcs`).
    """

    xyz_mm: np.ndarray
    rpy_deg: np.ndarray
    sigma_xyz_mm: np.ndarray | None
    sigma_rpy_deg: np.ndarray | None
    where: str


def robot_pose_summary(result: Mapping[str, Any]) -> PoseSummary:
    """The delivered ``H_rcs_ccs`` as x, y, z and roll, pitch, yaw, each with its sigma in RCS axes.

    The rotation sigma (about the RCS axes) is propagated to roll, pitch and yaw with the
    Jacobian of the angles (numerical, central differences).
    """
    H = np.asarray(result["H_rcs_ccs"], float)
    R = H[:3, :3]
    rpy = _rpy(R)
    C, where = pose_covariance_rcs(result)
    s_xyz = s_rpy = None
    if C is not None:
        s_xyz = np.sqrt(np.maximum(np.diag(C)[3:], 0.0))
        if abs(math.cos(rpy[1])) > 1e-6:
            J = _rpy_jacobian(R)
            s_rpy = np.sqrt(np.maximum(np.diag(J @ C[:3, :3] @ J.T), 0.0))  # deg in, deg out
    return PoseSummary(H[:3, 3].copy(), np.degrees(rpy), s_xyz, s_rpy, where)


def verdict(checks: Sequence[Mapping[str, Any]]) -> tuple[str, str]:
    """``(status, text)`` of a result's checks: ``fail`` (some fail), ``warn`` (some warn, none
    fails), ``pass``, or ``none`` (no checks recorded)."""
    checks = [c for c in checks if isinstance(c, Mapping)]
    fails = [c for c in checks if c.get("status") == "fail"]
    warns = [c for c in checks if c.get("status") == "warn"]
    if not checks:
        return "none", "NO CHECKS RECORDED: the result was written before checks existed"
    if fails:
        return "fail", (f"FAILED CHECKS: {len(fails)} of {len(checks)} checks fail"
                        + (f", {len(warns)} warn" if warns else "") + f" ({', '.join(sorted({c.get('id', '?') for c in fails}))})")
    if warns:
        return "warn", (f"PASS WITH WARNINGS: {len(warns)} of {len(checks)} checks warn "
                        f"({', '.join(sorted({c.get('id', '?') for c in warns}))})")
    return "pass", f"PASS: all {len(checks)} checks pass"


def result_sha256(result: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the result document as computed: without the sign-off the service adds on
    download (``finalisation``), serialised as ``json.dumps(doc, sort_keys=True,
    separators=(",", ":"), ensure_ascii=False)`` in UTF-8."""
    doc = {k: v for k, v in result.items() if k != "finalisation"}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def correlation(C: np.ndarray) -> np.ndarray:
    """Correlation matrix of a covariance (0 where a variance is 0)."""
    C = np.asarray(C, float)
    s = np.sqrt(np.maximum(np.diag(C), 0.0))
    d = np.outer(s, s)
    return np.divide(C, d, out=np.zeros_like(C), where=d > 0)


def solution_difference(result: Mapping[str, Any]) -> dict | None:
    """Adjusted minus sequential camera pose on the robot, in mm / deg and in units of the sigma.

    Returns
    -------
    dict or None
        ``rotation_deg`` (3,) rotation vector of ``R_adj R_seq^T`` about the RCS axes,
        ``translation_mm`` (3,) camera centre difference along the RCS axes, ``sigma_units`` (6,)
        each divided by its sigma (order rx ry rz tx ty tz), ``mahalanobis`` (the 6-D distance in
        sigma, with the correlations) and ``norm_mm``. None without both solutions and a
        covariance.
    """
    adj = result.get("adjusted") or {}
    seq = (adj.get("sequential") or {}).get("H_ccs_rcs")
    C, _ = pose_covariance_rcs(result)
    if C is None or seq is None or adj.get("H_rcs_ccs") is None:
        return None
    A = np.asarray(adj["H_rcs_ccs"], float)
    S = inv_H(np.asarray(seq, float))
    dr = np.degrees(Rotation.from_matrix(A[:3, :3] @ S[:3, :3].T).as_rotvec())
    dt = A[:3, 3] - S[:3, 3]
    d = np.concatenate([dr, dt])
    s = np.sqrt(np.maximum(np.diag(C), 0.0))
    units = np.divide(d, s, out=np.full(6, np.nan), where=s > 0)
    try:
        maha = float(math.sqrt(max(float(d @ np.linalg.solve(C, d)), 0.0)))
    except np.linalg.LinAlgError:
        maha = None
    return {"rotation_deg": dr, "translation_mm": dt, "sigma_units": units, "mahalanobis": maha,
            "norm_mm": float(np.linalg.norm(dt))}
