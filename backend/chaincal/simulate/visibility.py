"""Visibility checks used while sampling camera and robot poses."""

from __future__ import annotations

import numpy as np

from ..geometry import CameraModel, inv_H, transform_points
from .render import ScenePlate


def r_max(cam: CameraModel) -> float:
    corners = np.array([[0, 0], [cam.width - 1, 0], [0, cam.height - 1],
                        [cam.width - 1, cam.height - 1]], float)
    return float(np.max(np.linalg.norm(cam.normalize(corners), axis=1)))


def in_image(cam: CameraModel, p_cam: np.ndarray, margin_frac: float = 0.03) -> bool:
    """True when all points (N, 3) of the camera frame project well inside the image."""
    p = np.asarray(p_cam, float).reshape(-1, 3)
    if np.any(p[:, 2] <= 10.0):
        return False
    xy = p[:, :2] / p[:, 2:3]
    if np.any(np.linalg.norm(xy, axis=1) >= 0.98 * r_max(cam)):
        return False
    uv = cam.project(p)
    m = margin_frac * max(cam.width, cam.height)
    return bool(np.all((uv[:, 0] > m) & (uv[:, 0] < cam.width - 1 - m)
                       & (uv[:, 1] > m) & (uv[:, 1] < cam.height - 1 - m)))


def view_angle_deg(H_w_cam: np.ndarray, plate: ScenePlate) -> float:
    """Angle between the plate's front normal and the direction from the plate centre to the camera.

    Returns 180 if the camera is behind the plate.
    """
    sx, sy = plate.spec.size_mm
    c = transform_points(plate.H_w_p, [[sx / 2, sy / 2, 0]])[0]
    n = -plate.H_w_p[:3, 2]
    d = H_w_cam[:3, 3] - c
    d /= np.linalg.norm(d)
    return float(np.degrees(np.arccos(np.clip(n @ d, -1, 1))))


def occluded(H_w_cam: np.ndarray, pts_w: np.ndarray, target: str, plates: list[ScenePlate]) -> bool:
    """True when any ray camera -> point (N, 3) hits another plate before reaching the point."""
    eye = H_w_cam[:3, 3]
    pts_w = np.asarray(pts_w, float).reshape(-1, 3)
    for pl in plates:
        if pl.name == target:
            continue
        H_p_w = inv_H(pl.H_w_p)
        e = transform_points(H_p_w, eye[None])[0]
        q = transform_points(H_p_w, pts_w)
        dz = q[:, 2] - e[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -e[2] / dz
        hit = (lam > 0) & (lam < 1)
        X = e[0] + lam * (q[:, 0] - e[0])
        Y = e[1] + lam * (q[:, 1] - e[1])
        x0, y0, x1, y1 = pl.extent()
        if np.any(hit & (X > x0 - 5) & (X < x1 + 5) & (Y > y0 - 5) & (Y < y1 + 5)):
            return True
    return False


def plate_points(plate: ScenePlate, with_margin: bool = False) -> np.ndarray:
    """Chessboard corners and outline (N, 3) of a plate in the scene frame."""
    sx, sy = plate.spec.size_mm
    m = plate.margin_mm if with_margin else 0.0
    outline = np.array([[-m, -m, 0], [sx + m, -m, 0], [-m, sy + m, 0], [sx + m, sy + m, 0]])
    pts = np.vstack([plate.spec.corners_mm(), outline])
    return transform_points(plate.H_w_p, pts)


def plate_ok(cam: CameraModel, H_w_cam: np.ndarray, plate: ScenePlate, plates: list[ScenePlate],
              angle_range=(18.0, 65.0)) -> bool:
    ang = view_angle_deg(H_w_cam, plate)
    if not (angle_range[0] <= ang <= angle_range[1]):
        return False
    pts = plate_points(plate)
    if not in_image(cam, transform_points(inv_H(H_w_cam), pts)):
        return False
    return not occluded(H_w_cam, pts, plate.name, plates)


MIN_SQUARE_PX = 20.0  # smallest projected square edge [px] the rendered plates are decoded whole at (15-16 px lost most corners)


def min_square_px(cam: CameraModel, H_cam_w: np.ndarray, plate: ScenePlate) -> float:
    """Shortest projected edge [px] between neighbouring chessboard corners of ``plate`` seen by
    ``cam`` at ``H_cam_w`` (4, 4, scene frame -> camera frame): the size its markers are read at."""
    nx, ny = plate.spec.squares
    c = plate.spec.corners_mm()  # (nx - 1) * (ny - 1) inner corners, row by row
    uv = cam.project(transform_points(H_cam_w @ plate.H_w_p, c)).reshape(ny - 1, nx - 1, 2)
    dx = np.linalg.norm(np.diff(uv, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(uv, axis=0), axis=2)
    return float(min(dx.min(initial=np.inf), dy.min(initial=np.inf)))


def plate_detectable(cam: CameraModel, H_w_cam: np.ndarray, plate: ScenePlate, plates: list[ScenePlate],
                     angle_range=(18.0, 65.0), min_px: float = MIN_SQUARE_PX) -> bool:
    """True when the simulator's rules see the whole ``plate`` from the camera at ``H_w_cam``
    (4, 4, camera -> scene frame): viewed within ``angle_range`` [deg] of its normal, every corner
    and its outline inside the image, not hidden by another of ``plates``, and its squares at
    least ``min_px`` pixels (smaller markers are not decoded reliably)."""
    if not plate_ok(cam, H_w_cam, plate, plates, angle_range):
        return False
    return min_square_px(cam, inv_H(H_w_cam), plate) >= min_px
