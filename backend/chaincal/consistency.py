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

``chi2 = d^T P^+ d`` with ``dof = rank P`` (2 per shot), and the same offsets along the directions
an error of the calibration moves them (:func:`chi2_tests`: at most 6 dof, so the sharper test of
an error the sigma does not cover, e.g. plates claimed measured but printed off). When either
lies above its quantile (99.95 % each, 99.9 % together) the check warns and names the size
(``sqrt(chi2 / dof)``: how many times the offsets exceed their prediction) and the likely causes:
a systematic error the sigma does not cover.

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
    d, P, _ = _predicted(X, C, shots, cameras, p_tcs, reflector_rcs, tilt_sigma_deg, heading_sigma_deg,
                         pick_sigma_px)
    return d, P


def _predicted(X, C, shots, cameras, p_tcs, reflector_rcs, tilt_sigma_deg, heading_sigma_deg, pick_sigma_px):
    """``(d (3M,), P (3M, 3M), A (3M, 6))``: :func:`predicted` and ``A = d d / d (error of
    H_ccs_rcs)`` [mm/deg, mm/mm] (left perturbation about the CCS axes, as ``C``)."""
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
    return d, P, A


def chi2_tests(d: np.ndarray, P: np.ndarray, A: np.ndarray):
    """``((chi2, dof, limit) of all offsets, (chi2, dof, limit) along the calibration's directions)``.

    Whitened by ``P`` (``z``, standard normal when the sigma is honest), all offsets give
    ``|z|^2`` over ``rank P`` dof. An error of the calibration itself moves every shot through
    ``A`` (3M, 6): its whole signal lies in the (at most 6-dimensional) span of the whitened
    ``A``, while the shots' own errors (floor tilt, tapped pixel) spread over all ``rank P``. The
    projection of ``z`` on that span is again a chi-square (its rank as dof) when the sigma is
    honest, and keeps the calibration's signal with 6 instead of 2M dof: the sharper test of
    what the check is for. Each is tested at ``1 - (1 - QUANTILE) / 2`` (together at most
    ``1 - QUANTILE`` false alarms on honest data).
    """
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    keep = w > 1e-9 * max(w.max(), 1e-300)
    sq = np.sqrt(w[keep])
    z = (V[:, keep].T @ d) / sq
    Aw = (V[:, keep].T @ A) / sq[:, None]
    U, sv, _ = np.linalg.svd(Aw, full_matrices=False)
    Q = U[:, sv > 1e-9 * max(sv.max(initial=0.0), 1e-300)]
    q = 1.0 - (1.0 - QUANTILE) / 2.0
    chi2, dof = float(z @ z), int(keep.sum())
    zc = Q.T @ z
    chi2_c, dof_c = float(zc @ zc), int(Q.shape[1])
    return (chi2, dof, chi2_quantile(q, dof)), (chi2_c, dof_c, chi2_quantile(q, max(dof_c, 1)))


def chi2_quantile(q: float, dof: int) -> float:
    """The ``q`` quantile of the chi-square distribution with ``dof`` degrees of freedom.

    ``2 gammaincinv(dof / 2, q)``, which is what ``scipy.stats.chi2.ppf`` evaluates (the same
    float), without importing scipy.stats (most of a second of start-up for one number).
    """
    from scipy.special import gammaincinv  # deferred: scipy loads after the detections (chaincal run)
    return float(2.0 * gammaincinv(dof / 2.0, q))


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
    d, P, A = _predicted(X, C, shots, cameras, np.asarray(p_tcs, float), np.asarray(reflector_rcs, float),
                         tilt_sigma_deg, heading_sigma_deg, pick_sigma_px)
    (chi2, dof, lim), (chi2_c, dof_c, lim_c) = chi2_tests(d, P, A)
    ratio, size = math.sqrt(chi2 / dof), "the offsets are"
    if chi2_c / lim_c > chi2 / lim:  # the calibration's own directions disagree most
        ratio, size = math.sqrt(chi2_c / dof_c), "along the calibration's directions they are"
    e_perp = [float(np.linalg.norm(d[3 * k:3 * k + 3])) for k in range(len(shots))]
    rms = math.sqrt(float(np.mean(np.square(e_perp))))
    pred = math.sqrt(float(np.trace(P)) / len(shots))
    both = (f"chi2 {chi2:.1f} for {dof} dof, limit {lim:.1f}; along the calibration's {dof_c} directions "
            f"chi2 {chi2_c:.1f}, limit {lim_c:.1f}")
    if chi2 <= lim and chi2_c <= lim_c:
        return Check(CHECK_ID, "pass",
                     f"the {len(shots)} evaluation shots agree with the delivered sigma (e_perp RMS {rms:.2f} mm, "
                     f"predicted {pred:.2f} mm; {both})",
                     "evaluation.shots", max(chi2 / lim, chi2_c / lim_c), 1.0, "x limit")
    covers = ", ".join(t for t in terms if t.startswith("systematic")) or "no systematic term"
    return Check(CHECK_ID, "warn",
                 f"the evaluation shots disagree with the delivered sigma: e_perp RMS {rms:.2f} mm where "
                 f"{pred:.2f} mm is predicted; {size} {ratio:.1f} times their predicted size ({both}). A systematic "
                 f"error is not covered by the sigma (it includes {covers}); likely "
                 "causes: plates printed off their size while plate_scale claims them measured, camera "
                 "intrinsics worse than their std_deviations, a floor tilt above robot.floor_tilt_sigma_deg, "
                 "or a wrong reference point or tapped shots",
                 "evaluation.shots", max(chi2 / lim, chi2_c / lim_c), 1.0, "x limit")
