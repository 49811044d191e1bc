"""The evaluation put to work as a check on the sigma: do the shots agree with the covariance?

The paper evaluates a calibration independently: the robot camera taps a tracker-measured
reference point from several robot poses, and ``e_perp`` is the distance of the point from the
line of sight of the tapped pixel (``e_px`` its image offset). The delivered covariance of
``H_ccs_rcs`` predicts how large those offsets should be. :func:`sigma_consistency_check` stacks
every shot's perpendicular offset (the vector whose length is e_perp, in the CCS) and tests it
against the predicted covariance:

* the calibration's covariance ``C`` (6x6, deg/mm, left perturbation about the CCS axes),
  common to every shot (so the shots are correlated),
* per shot: the tapped pixel (``pick_sigma_px``), the shot pose's heading
  (``heading_sigma_deg``) and its roll/pitch: the floor's tilt, half of its variance common to
  every shot, half per shot (as in the adjustment).

``chi2 = d^T P^+ d`` with ``dof = rank P`` (2 per shot). Above the 99.9 % quantile the check warns
and names the size (``sqrt(chi2 / dof)``: how many times the offsets exceed their prediction) and
the likely causes: a systematic error the sigma does not cover.

Pure core. Lengths mm, angles deg, pixels px.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .checks import Check
from .geometry import CameraModel, inv_H, make_H, transform_points
from .robot import tilt_rotation

CHECK_ID = "evaluation.consistency"
QUANTILE = 0.999


def _shot_point(X: np.ndarray, H_tcs_rcs: np.ndarray, p_tcs: np.ndarray) -> np.ndarray:
    return transform_points(X @ inv_H(H_tcs_rcs), p_tcs)[0]


def _pose_angles(H: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) [deg] of ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    R = H[:3, :3]
    return (math.degrees(math.atan2(R[1, 0], R[0, 0])), math.degrees(-math.asin(max(-1.0, min(1.0, R[2, 0])))),
            math.degrees(math.atan2(R[2, 1], R[2, 2])))


def _pose_jacobian(X, H_tcs_rcs, p_tcs, reflector_rcs) -> np.ndarray:
    """d p_ccs / d (yaw, pitch, roll) [mm/deg] (3, 3) of a shot whose pose is read through its
    reflector: the angles turn the robot about the reflector reading."""
    yaw, pitch, roll = _pose_angles(H_tcs_rcs)
    refl = transform_points(H_tcs_rcs, reflector_rcs)[0]
    out = np.zeros((3, 3))
    h = 1e-4
    for i in range(3):
        ang = np.array([yaw, pitch, roll])
        pts = []
        for sgn in (1, -1):
            a = ang.copy()
            a[i] += sgn * h
            R = tilt_rotation(*a)
            pts.append(_shot_point(X, make_H(R, refl - R @ reflector_rcs), p_tcs))
        out[:, i] = (pts[0] - pts[1]) / (2 * h)
    return out


def predicted(X: np.ndarray, C: np.ndarray, shots: Sequence[tuple[np.ndarray, np.ndarray]],
              cameras: Sequence[CameraModel], p_tcs: np.ndarray, reflector_rcs: np.ndarray,
              tilt_sigma_deg: float, heading_sigma_deg: float, pick_sigma_px: float):
    """Stacked perpendicular offsets ``d`` (3M,) and their predicted covariance ``P`` (3M, 3M)."""
    M = len(shots)
    d = np.zeros(3 * M)
    A = np.zeros((3 * M, 6))
    G = np.zeros((3 * M, 2))  # the floor's common tilt moves every shot alike
    P = np.zeros((3 * M, 3 * M))
    t = X[:3, 3]
    for k, ((px, H), cam) in enumerate(zip(shots, cameras)):
        p = _shot_point(X, H, p_tcs)
        u = cam.line_of_sight(np.asarray(px, float).reshape(1, 2))[0]
        u = u / np.linalg.norm(u)
        Pi = np.eye(3) - np.outer(u, u)
        sl = slice(3 * k, 3 * k + 3)
        d[sl] = Pi @ p
        J = np.zeros((3, 6))
        q = p - t
        J[:, :3] = -np.array([[0, -q[2], q[1]], [q[2], 0, -q[0]], [-q[1], q[0], 0]]) * math.pi / 180
        J[:, 3:] = np.eye(3)
        A[sl] = Pi @ J
        B = Pi @ _pose_jacobian(X, H, p_tcs, reflector_rcs)
        G[sl] = B[:, 1:]
        s2 = np.diag([heading_sigma_deg**2, tilt_sigma_deg**2 / 2, tilt_sigma_deg**2 / 2])
        f = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
        pix = (pick_sigma_px * float(np.linalg.norm(p)) / f) ** 2
        P[sl, sl] += B @ s2 @ B.T + pix * Pi
    P += A @ C @ A.T + G @ G.T * (tilt_sigma_deg**2 / 2)
    return d, P


def chi2_quantile(q: float, dof: int) -> float:
    from scipy.stats import chi2
    return float(chi2.ppf(q, dof))


def sigma_consistency_check(X: np.ndarray, C: np.ndarray, shots, cameras, p_tcs, reflector_rcs,
                            tilt_sigma_deg: float, heading_sigma_deg: float, pick_sigma_px: float,
                            terms: Sequence[str] = ()) -> Check | None:
    """``evaluation.consistency``: the shots' e_perp against the delivered covariance ``C``.

    Parameters
    ----------
    X : (4, 4) delivered H_ccs_rcs; C : (6, 6) its covariance [deg, mm] (left perturbation, CCS).
    shots : per shot (point_px (2,), H_tcs_rcs (4, 4)); cameras : per shot its camera.
    p_tcs : (3,) reference point [mm, TCS]; reflector_rcs : (3,) lever arm [mm, RCS].
    tilt_sigma_deg, heading_sigma_deg : sigma of a shot pose's roll/pitch and heading [deg].
    pick_sigma_px : sigma of a tapped pixel [px].
    terms : the budget groups the covariance includes (named in the message).

    Returns None without shots (nothing to test).
    """
    shots = [s for s in shots]
    if not shots:
        return None
    X, C = np.asarray(X, float), np.asarray(C, float)
    d, P = predicted(X, C, shots, cameras, np.asarray(p_tcs, float), np.asarray(reflector_rcs, float),
                     tilt_sigma_deg, heading_sigma_deg, pick_sigma_px)
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    keep = w > 1e-9 * max(w.max(), 1e-300)
    z = (V[:, keep].T @ d) / np.sqrt(w[keep])
    chi2, dof = float(z @ z), int(keep.sum())
    lim = chi2_quantile(QUANTILE, dof)
    ratio = math.sqrt(chi2 / dof)
    e_perp = [float(np.linalg.norm(d[3 * k:3 * k + 3])) for k in range(len(shots))]
    rms = math.sqrt(float(np.mean(np.square(e_perp))))
    pred = math.sqrt(float(np.trace(P)) / len(shots))
    if chi2 <= lim:
        return Check(CHECK_ID, "pass",
                     f"the {len(shots)} evaluation shots agree with the delivered sigma (e_perp RMS {rms:.2f} mm, "
                     f"predicted {pred:.2f} mm; chi2 {chi2:.1f} for {dof} dof, limit {lim:.1f})",
                     "evaluation.shots", chi2, lim, "chi2")
    covers = ", ".join(t for t in terms if t.startswith("systematic")) or "no systematic term"
    return Check(CHECK_ID, "warn",
                 f"the evaluation shots disagree with the delivered sigma: e_perp RMS {rms:.2f} mm where "
                 f"{pred:.2f} mm is predicted, {ratio:.1f} times the predicted size (chi2 {chi2:.0f} for {dof} dof, "
                 f"limit {lim:.0f}). A systematic error is not covered by the sigma (it includes {covers}); likely "
                 "causes: plates printed off their size while plate_scale claims them measured, camera "
                 "intrinsics worse than their std_deviations, a floor tilt above robot.floor_tilt_sigma_deg, "
                 "or a wrong reference point or tapped shots",
                 "evaluation.shots", chi2, lim, "chi2")
