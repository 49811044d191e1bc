"""Precision and accuracy of calibrations (the paper's Section 3): e_perp, e_px, Table 1.

Pure core. Lengths mm, angles deg, pixels in OpenCV's convention.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .bundle import Bundle
from .errors import ConsistencyError, GeometryError
from .geometry import (CameraModel, inv_H, mean_rotation, point_to_line_distance, pose_differences,
                       rotation_angle_deg, transform_points)
from .robot import HeadingAlignment, align_heading, robot_pose

# --------------------------------------------------------------------------------------------
# Evaluation (the paper's Section 3)
# --------------------------------------------------------------------------------------------
def stats(values: Sequence[float]) -> dict:
    v = np.asarray(values, float)
    if len(v) == 0:
        return {"mean": None, "rms": None, "max": None, "median": None, "n": 0}
    return {"mean": float(v.mean()), "rms": float(np.sqrt(np.mean(v**2))), "max": float(v.max()),
            "median": float(np.median(v)), "n": int(len(v))}


def precision(Hs: Sequence[np.ndarray], names: Sequence[str] | None = None) -> dict:
    """Precision of a group of calibrations H_ccs_rcs (N, 4, 4), as in the paper's Table 1.

    RMS of the distances of the translations to their mean translation [mm]; RMS of the rotation
    angles to the chordal L2 mean rotation [deg]; maximum pairwise translation distance and
    rotation angle. ``deviations_mm`` are translation minus mean translation (x, y, z in CCS).
    """
    Hs = np.asarray(Hs, float).reshape(-1, 4, 4)
    n = len(Hs)
    if n < 2:
        raise GeometryError(f"precision needs at least 2 calibrations, got {n}")
    names = list(names) if names is not None else [f"#{i + 1}" for i in range(n)]
    t = Hs[:, :3, 3]
    t_mean = t.mean(axis=0)
    R_mean = mean_rotation(Hs[:, :3, :3])
    dev = t - t_mean
    d_t = np.linalg.norm(dev, axis=1)
    d_r = np.array([rotation_angle_deg(R_mean, H[:3, :3]) for H in Hs])
    pair_t, pair_r = 0.0, 0.0
    for i in range(n - 1):  # each calibration against the later ones at once: O(n) calls
        dt, dr = pose_differences(Hs[i], Hs[i + 1:])
        pair_t, pair_r = max(pair_t, float(dt.max())), max(pair_r, float(dr.max()))
    return {
        "n": n,
        "rms_translation_mm": float(np.sqrt(np.mean(d_t**2))),
        "rms_rotation_deg": float(np.sqrt(np.mean(d_r**2))),
        "max_pair_translation_mm": pair_t,
        "max_pair_rotation_deg": pair_r,
        "mean_translation_mm": t_mean.tolist(),
        "mean_rotation": R_mean.tolist(),
        "deviations_mm": {nm: dv.tolist() for nm, dv in zip(names, dev)},
        "rotation_deviations_deg": {nm: float(a) for nm, a in zip(names, d_r)},
    }


def evaluate_shot(H_ccs_rcs: np.ndarray, H_tcs_rcs: np.ndarray, p_tcs: np.ndarray,
                  point_px: np.ndarray, camera: CameraModel) -> dict:
    """e_perp (Eq. 2, mm) and e_px (Eq. 3, px) of one evaluation shot.

    ``H_ccs_tcs = H_ccs_rcs @ inv(H_tcs_rcs)``; ``delta_px = project(p_ccs) - point_px`` as
    (dx, dy) = (column, row) in OpenCV's convention (the paper writes (row, col)).
    """
    H_ccs_tcs = H_ccs_rcs @ inv_H(H_tcs_rcs)
    p_ccs = transform_points(H_ccs_tcs, np.asarray(p_tcs, float))[0]
    d = camera.line_of_sight(np.asarray(point_px, float).reshape(1, 2))[0]
    e_perp = point_to_line_distance(p_ccs, d)
    if p_ccs[2] <= 0 or not np.all(np.isfinite(p_ccs)):
        # behind the camera: no projection (None, never NaN; the evaluation check names it)
        return {"e_perp_mm": float(e_perp) if np.isfinite(e_perp) else None, "e_px": None,
                "delta_px": None, "projected_px": None, "point_px": list(map(float, point_px)),
                "p_ccs_mm": p_ccs.tolist(), "depth_mm": float(p_ccs[2]), "behind_camera": True}
    proj = camera.project(p_ccs.reshape(1, 3))[0]
    delta = proj - np.asarray(point_px, float)
    return {"e_perp_mm": e_perp, "e_px": float(np.linalg.norm(delta)), "delta_px": delta.tolist(),
            "projected_px": proj.tolist(), "point_px": list(map(float, point_px)),
            "p_ccs_mm": p_ccs.tolist(), "depth_mm": float(p_ccs[2])}


def _finite(values: Sequence[float | None]) -> np.ndarray:
    v = np.array([np.nan if x is None else x for x in values], float)
    return v[np.isfinite(v)]


def accuracy_summary(e_perp: Sequence[float | None], e_px: Sequence[float | None]) -> dict:
    """Statistics of e_perp [mm] and e_px [px] over the shots that have them (None: behind camera)."""
    e_perp, e_px = _finite(e_perp), _finite(e_px)
    within = int(np.sum(e_perp <= 10.0))
    return {"e_perp_mm": stats(e_perp), "e_px": stats(e_px), "n": int(len(e_perp)),
            "n_within_10mm": within,
            "percent_within_10mm": float(100.0 * within / len(e_perp)) if len(e_perp) else None}


def evaluation_shots(bundle: Bundle, heading: HeadingAlignment | None) -> list[tuple[np.ndarray, np.ndarray]]:
    """(point_px (2,), H_tcs_rcs (4, 4)) for each evaluation shot of a bundle."""
    out = []
    for i, s in enumerate(bundle.evaluation.shots if bundle.evaluation else []):
        H = robot_pose(s.robot_pose, bundle.robot.reflector_rcs, heading,
                       field=f"evaluation.shots[{i}].robot_pose")
        out.append((np.array(s.point_px, float), H))
    return out


def accuracy(calibrations: Sequence[tuple[str, np.ndarray]], bundle: Bundle,
             heading: HeadingAlignment | None = None) -> dict:
    """Accuracy of calibrations against the evaluation shots of a bundle (every calibration x shot)."""
    if not bundle.evaluation or not bundle.evaluation.shots:
        raise ConsistencyError("the bundle has no evaluation shots", field="evaluation.shots")
    if heading is None and bundle.heading_alignment is not None:
        heading = align_heading([(np.array(r.reflector_tcs), r.imu_yaw_deg)
                                 for r in bundle.heading_alignment.readings], bundle.robot.reflector_rcs)
    shots = evaluation_shots(bundle, heading)
    p_tcs = np.array(bundle.evaluation.reference_point_tcs, float)
    pairs = []
    for name, H in calibrations:
        for k, (px, H_tcs_rcs) in enumerate(shots):
            cam = bundle.cameras[bundle.shot_camera(bundle.evaluation.shots[k])].model_obj()
            r = evaluate_shot(np.asarray(H, float), H_tcs_rcs, p_tcs, px, cam)
            pairs.append({"calibration": name, "shot": k, **r})
    return {"pairs": pairs, "summary": accuracy_summary([p["e_perp_mm"] for p in pairs],
                                                        [p["e_px"] for p in pairs])}
