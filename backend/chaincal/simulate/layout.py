"""Scene layout: plates, auxiliary camera poses, robot mount and robot poses in the scene frame W."""

from __future__ import annotations

import math

import numpy as np

from ..geometry import CameraModel, Rz_deg, inv_H, make_H, transform_points
from ..robot import tilt_rotation
from .cameras import look_at, plate_pose, plate_specs
from .render import ScenePlate
from .visibility import in_image, plate_ok


def plate_layout(scene: str, rng: np.random.Generator) -> list[ScenePlate]:
    """Plates in the scene frame W (floor z = 0, robot side at -y)."""
    specs = plate_specs(scene)
    names = list(specs)
    u = rng.uniform
    s = lambda: float(rng.choice([-1.0, 1.0]))  # noqa: E731
    plates: list[ScenePlate] = []
    nests = np.array([[-16.0, -16.0], [176.0, -16.0], [-16.0, 128.0]]) + rng.normal(0, 0.3, (3, 2))
    if scene == "A":
        span = u(860.0, 940.0)
        xs = [0.0, span / 2 + u(-40, 40), span]
        poses = [
            dict(az=-90 + u(-15, 15), el=u(0, 15), roll=u(-4, 4), z=u(880, 940)),
            dict(az=-90 + u(-20, 20), el=u(45, 65), roll=u(-10, 10), z=u(790, 830)),
            dict(az=-90 + s() * u(22, 32), el=u(12, 22), roll=u(-4, 4), z=u(900, 960)),
        ]
        ys = [u(-30, 30), u(-30, 60), u(-30, 30)]
    elif scene == "B":
        span = u(1260.0, 1340.0)
        xs = [0.0, span / 3 + u(-30, 30), 2 * span / 3 + u(-30, 30), span]
        poses = [
            dict(az=90 + 180 * 0 + u(-15, 15), el=u(0, 12), roll=u(-4, 4), z=u(880, 940)),
            dict(az=90 + u(-20, 20), el=u(50, 68), roll=u(-10, 10), z=u(790, 830)),
            dict(az=-90 + u(-20, 20), el=u(50, 68), roll=u(-10, 10), z=u(790, 830)),
            dict(az=-90 + s() * u(22, 32), el=u(12, 22), roll=u(-4, 4), z=u(900, 960)),
        ]
        ys = [u(-30, 30), u(-20, 40), u(-40, 20), u(-30, 30)]
    else:
        raise ValueError(f"unknown scene {scene!r}; use 'A' or 'B'")
    for k, name in enumerate(names):
        p = poses[k]
        H = plate_pose(specs[name], [xs[k], ys[k], p["z"]], p["az"], p["el"], p["roll"])
        if k == 0:
            plates.append(ScenePlate(name, specs[name], H, 32.0, nests, float(u(0.9, 1.0))))
        else:
            plates.append(ScenePlate(name, specs[name], H, 20.0, brightness=float(u(0.85, 1.0))))
    return plates


def plate_centre(plate: ScenePlate) -> np.ndarray:
    sx, sy = plate.spec.size_mm
    return transform_points(plate.H_w_p, [[sx / 2, sy / 2, 0]])[0]


def sample_chain_camera(cam: CameraModel, a: ScenePlate, b: ScenePlate, plates: list[ScenePlate],
                         side: str, rng: np.random.Generator) -> np.ndarray:
    """H_w_acs (4, 4) of an auxiliary camera seeing plates a and b obliquely."""
    ca, cb = plate_centre(a), plate_centre(b)
    target0 = 0.5 * (ca + cb)
    for attempt in range(2000):
        widen = 1.0 + attempt / 400.0
        if side == "top":
            el = rng.uniform(55, 78)
            az = -90 + rng.uniform(-35, 35) + (180 if rng.random() < 0.5 else 0)
        else:
            el = rng.uniform(25, 45)
            az = (-90 if side == "front" else 90) + rng.uniform(-25, 25)
        dist = rng.uniform(600, 800) * widen
        d = np.array([math.cos(math.radians(el)) * math.cos(math.radians(az)),
                      math.cos(math.radians(el)) * math.sin(math.radians(az)),
                      math.sin(math.radians(el))])
        target = target0 + rng.normal(0, 30, 3)
        eye = target + dist * d
        # roll so that the pair lies along the image x axis (landscape)
        H = look_at(eye, target)
        ab_cam = inv_H(H)[:3, :3] @ (cb - ca)
        roll = math.degrees(math.atan2(ab_cam[1], ab_cam[0])) + rng.uniform(-6, 6)
        H = H @ make_H(Rz_deg(roll), np.zeros(3))
        if plate_ok(cam, H, a, plates) and plate_ok(cam, H, b, plates):
            return H
    raise RuntimeError(f"could not place an auxiliary camera for {a.name}-{b.name}")


def nest_camera(cam: CameraModel, p0: ScenePlate, k: int, plates: list[ScenePlate],
                 rng: np.random.Generator) -> np.ndarray:
    c = plate_centre(p0)
    n = -p0.H_w_p[:3, 2]
    az0 = math.degrees(math.atan2(n[1], n[0]))
    for attempt in range(2000):
        az = az0 + (-1) ** k * rng.uniform(20, 40)
        el = rng.uniform(20, 40)
        dist = rng.uniform(380, 550) * (1 + attempt / 500)
        d = np.array([math.cos(math.radians(el)) * math.cos(math.radians(az)),
                      math.cos(math.radians(el)) * math.sin(math.radians(az)),
                      math.sin(math.radians(el))])
        H = look_at(c + dist * d, c + rng.normal(0, 15, 3), rng.uniform(-8, 8))
        pts = transform_points(p0.H_w_p, np.column_stack([p0.nests_mm, np.zeros(len(p0.nests_mm))]))
        if (plate_ok(cam, H, p0, plates, (15.0, 60.0))
                and in_image(cam, transform_points(inv_H(H), pts))):
            return H
    raise RuntimeError("could not place an auxiliary camera for the nest stereo images")


def robot_mount(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(H_rcs_ccs (4, 4), reflector_rcs (3,)): camera looking forward along RCS x, slightly down."""
    u = rng.uniform
    reflector = np.array([-150.0, 80.0, 600.0]) + rng.uniform(-20, 20, 3)
    c = np.array([u(250, 350), u(-60, 60), u(830, 930)])
    yaw, pitch, roll = u(-3, 3), u(-3, 3), u(-2, 2)
    fwd = np.array([math.cos(math.radians(pitch)) * math.cos(math.radians(yaw)),
                    math.cos(math.radians(pitch)) * math.sin(math.radians(yaw)),
                    -math.sin(math.radians(pitch))])
    H = look_at(c, c + fwd, roll)
    return H, reflector


def robot_pose_w(pos_xy: np.ndarray, yaw_deg: float, tilt_deg: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """H_w_rcs (4, 4) of the robot at ``pos_xy`` [mm] with heading ``yaw_deg``, tilted by the floor
    by ``tilt_deg`` = (pitch, roll) [deg]: R = Rz(yaw) Ry(pitch) Rx(roll) about its floor contact."""
    return make_H(tilt_rotation(yaw_deg, tilt_deg[0], tilt_deg[1]), [pos_xy[0], pos_xy[1], 0.0])


def base_robot_pose(pn: ScenePlate, H_rcs_ccs: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Nominal robot position (2,) and yaw [deg] in W so that the camera sees P_n from ~1.2 m."""
    c = plate_centre(pn)
    dist = rng.uniform(1050, 1350)
    az = -90 + rng.uniform(-8, 8)
    cam_xy = c[:2] + dist * np.array([math.cos(math.radians(az)), math.sin(math.radians(az))])
    look = c[:2] - cam_xy
    fwd_rcs = H_rcs_ccs[:3, 2]
    yaw = math.degrees(math.atan2(look[1], look[0]) - math.atan2(fwd_rcs[1], fwd_rcs[0]))
    pos = cam_xy - (Rz_deg(yaw) @ H_rcs_ccs[:3, 3])[:2]
    return pos, yaw
