"""Cameras, plates and tracker noise of the synthetic scenes.

Camera models of the robot and the auxiliary camera, the plates of Scene A and B and their print
scale factors, the laser tracker's noise model and small pose helpers (``look_at``,
``plate_pose``). Frames and units as in :mod:`chaincal.simulate`.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import CameraModel, Rz_deg, make_H
from ..targets import PlateSpec

NEST_OFFSET_MM = 19.05  # 1.5-inch corner-cube reflector: centre 19.05 mm in front of the nest surface
YAW_SIGMA_DEG = 0.01
PIXEL_SIGMA = 0.3


def scaled_camera(width: int, height: int, f_px: float, dist, scale: float,
                   dc: tuple[float, float]) -> CameraModel:
    W = int(round(width * scale))
    H = int(round(height * scale))
    fx = f_px * scale
    fy = f_px * scale
    cx = (W - 1) / 2.0 + dc[0] * scale
    cy = (H - 1) / 2.0 + dc[1] * scale
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return CameraModel(K, np.asarray(dist, dtype=float), W, H)


def robot_camera(scale: float = 1.0) -> CameraModel:
    """Robot camera: IDS 5328 x 4608 px, 2.74 um pixels, 12 mm lens, modest distortion."""
    return scaled_camera(5328, 4608, 12.0 / 0.00274, [-0.08, 0.10, 4e-4, -3e-4, -0.02], scale,
                          (6.3, -4.1))


def aux_camera(scale: float = 1.0) -> CameraModel:
    """Auxiliary camera: IDS 5136 x 3856 px, 1.40 um pixels, 4.8 mm wide-angle lens."""
    return scaled_camera(5136, 3856, 4.8 / 0.0014, [-0.25, 0.08, 2e-4, -1e-4, -0.01], scale,
                          (-8.7, 5.2))


def stated_std_deviations(cam: CameraModel, scale: float = 1.0) -> list[float]:
    """Standard deviations of a simulated camera's intrinsics, as its calibration would state them
    (OpenCV's stdDeviationsIntrinsics order, 4 + len(dist)): fx, fy 0.025 %, cx, cy 0.6 px at full
    scale, k1 2e-4, k2 5e-4, p1, p2 2e-5, k3 5e-4 (of the order calibrateCameraExtended reports for
    20-30 tilted views of a good board)."""
    dist = [2e-4, 5e-4, 2e-5, 2e-5, 5e-4] + [5e-4] * 9
    return [2.5e-4 * float(cam.K[0, 0]), 2.5e-4 * float(cam.K[1, 1]), 0.6 * scale, 0.6 * scale] + dist[:len(cam.dist)]


def stated_camera(cam: CameraModel, std: list[float], rng: np.random.Generator | None) -> dict:
    """The camera spec a bundle states: ``cam``'s intrinsics, off by a draw of ``std`` when
    ``rng`` is given (a calibration's estimate), with ``std_deviations``."""
    K, dist = cam.K.copy(), cam.dist.copy()
    if rng is not None:
        e = rng.normal(0.0, 1.0, len(std)) * np.asarray(std)
        K[0, 0] += e[0]; K[1, 1] += e[1]; K[0, 2] += e[2]; K[1, 2] += e[3]
        dist = dist + e[4:4 + len(dist)]
    return {**CameraModel(K, dist, cam.width, cam.height).to_dict(), "std_deviations": [float(v) for v in std]}


def plate_specs(scene: str) -> dict[str, PlateSpec]:
    """Plates of a scene: P0 reference (160 mm), intermediates (240 mm), observed (312 mm).

    All use DICT_5X5_1000 with disjoint id ranges (P<k> starts at id 100 k).
    """
    ref = dict(squares=(10, 7), square_mm=16.0, marker_mm=12.0)
    mid = dict(squares=(12, 9), square_mm=20.0, marker_mm=15.0)
    obs = dict(squares=(12, 9), square_mm=26.0, marker_mm=19.5)
    kinds = [ref, mid, obs] if scene == "A" else [ref, mid, mid, obs]
    return {f"P{k}": PlateSpec(dictionary="DICT_5X5_1000", first_marker_id=100 * k, **kw)
            for k, kw in enumerate(kinds)}


MAX_PRINT_ERROR = 0.05  # |s - 1| allowed for a simulated print scale


def print_scales(scene: str, seed: int, print_scale: dict[str, float] | None = None,
                 spread: float = 0.0) -> dict[str, float]:
    """Print scale factor of every plate of a scene (1 = printed at the nominal size).

    Parameters
    ----------
    scene : "A" or "B".
    seed : scene seed; the random factors come from their own stream of it (the rest of the
        scene does not change with ``spread``).
    print_scale : explicit factors by plate name (e.g. ``{"P0": 0.9963}``); they take
        precedence over the random ones.
    spread : random relative print error: every plate not named in ``print_scale`` gets
        ``1 + u`` with ``u`` uniform in ``[-spread, spread]``.

    Returns
    -------
    dict plate name -> factor, every plate of the scene.

    Raises
    ------
    ValueError naming the plate or the spread when a factor is not finite, not in
    ``1 +- MAX_PRINT_ERROR`` or names a plate the scene does not have.
    """
    names = list(plate_specs(scene))
    if not (math.isfinite(spread) and 0.0 <= spread <= MAX_PRINT_ERROR):
        raise ValueError(f"print scale spread must be between 0 and {MAX_PRINT_ERROR} (got {spread!r})")
    rng = np.random.default_rng([int(seed), 15, 0 if scene == "A" else 1])
    u = rng.uniform(-1.0, 1.0, len(names))
    out = {n: 1.0 + float(spread * uk) if spread > 0 else 1.0 for n, uk in zip(names, u)}
    for name, f in (print_scale or {}).items():
        if name not in out:
            raise ValueError(f"print scale of {name!r}: Scene {scene} has plates {', '.join(names)}")
        f = float(f)
        if not (math.isfinite(f) and abs(f - 1.0) <= MAX_PRINT_ERROR):
            raise ValueError(f"print scale of {name} must be a factor within 1 +- {MAX_PRINT_ERROR} "
                             f"(e.g. 0.9963 for 0.37 % small; got {f!r})")
        out[name] = f
    return out


def scaled_spec(spec: PlateSpec, factor: float) -> PlateSpec:
    """The plate as printed at ``factor`` times its nominal size (squares and markers)."""
    if factor == 1.0:
        return spec
    return spec.model_copy(update={"square_mm": spec.square_mm * factor,
                                   "marker_mm": spec.marker_mm * factor})


def tracker_sigma_mm(distance_mm: float) -> float:
    """Per-axis standard deviation [mm] of a Leica AT901 point: (15 um + 6 um/m * d) / 2."""
    return (0.015 + 0.006 * distance_mm / 1000.0) / 2.0


def wrap_deg(a: float) -> float:
    a = (a + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


def look_at(eye: np.ndarray, target: np.ndarray, roll_deg: float = 0.0,
             up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """H_w_cam (4, 4) of an OpenCV camera at ``eye`` looking at ``target`` (x right, y down)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    R = R @ Rz_deg(roll_deg)
    return make_H(R, eye)


def plate_pose(spec: PlateSpec, centre_w, az_deg: float, el_deg: float,
                roll_deg: float = 0.0) -> np.ndarray:
    """H_w_p (4, 4) of a plate whose printed face looks along azimuth/elevation, centred at centre_w.

    ``el_deg`` = 0: upright plate facing horizontally; 90: lying face up. The plate's y axis
    points "down the slope", its x axis to the right seen from the front.
    """
    a, e = math.radians(az_deg), math.radians(el_deg)
    n = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    z = -n
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.column_stack([x, y, z]) @ Rz_deg(roll_deg)
    sx, sy = spec.size_mm
    t = np.asarray(centre_w, float) - R @ np.array([sx / 2, sy / 2, 0.0])
    return make_H(R, t)
