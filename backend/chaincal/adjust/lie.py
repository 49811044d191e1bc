"""Small SO(3)/SE(3) helpers of the joint adjustment: pose blocks and their derivatives.

A pose block is ``H = [Exp(w) R0 | t0 + v]`` with ``w`` (3,) a rotation vector [rad] of a left
perturbation and ``v`` (3,) [mm]; ``R0``, ``t0`` are the block's start pose. Derivatives use the
left Jacobian of SO(3): ``Exp(w + d) ~ Exp(J_l(w) d) Exp(w)``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import CameraModel, inv_H

REPORT_UNITS = np.diag([180.0 / math.pi] * 3 + [1.0] * 3)  # internal (rad, mm) -> reported (deg, mm)


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrices: (3,) -> (3, 3), or (n, 3) -> (n, 3, 3)."""
    a = np.asarray(a, float)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = a[..., 2], -a[..., 1], a[..., 0]
    return K


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of the rotation vector ``w`` (3,) [rad]."""
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th**2 * (K @ K)


def left_jacobian(w: np.ndarray) -> np.ndarray:
    """Left Jacobian ``J_l(w)`` (3, 3) of SO(3): ``Exp(w + d) ~ Exp(J_l(w) d) Exp(w)``."""
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-8:
        return np.eye(3) + 0.5 * K + (K @ K) / 6.0
    return np.eye(3) + (1 - math.cos(th)) / th**2 * K + (th - math.sin(th)) / th**3 * (K @ K)


def log_so3(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def pose(p: np.ndarray, H0: np.ndarray) -> np.ndarray:
    """The pose (4, 4) of block parameters ``p`` (6,) = (w [rad], v [mm]) at start ``H0``."""
    H = np.eye(4)
    H[:3, :3] = exp_so3(p[:3]) @ H0[:3, :3]
    H[:3, 3] = H0[:3, 3] + p[3:6]
    return H


def pose_error(H: np.ndarray, H_ref: np.ndarray) -> np.ndarray:
    """[rx, ry, rz] deg (R = Exp(r) R_ref) and [tx, ty, tz] mm (t - t_ref): (6,)."""
    return np.r_[np.degrees(log_so3(H[:3, :3] @ H_ref[:3, :3].T)), H[:3, 3] - H_ref[:3, 3]]


def _D_inv(e: np.ndarray) -> np.ndarray:
    return np.r_[np.radians(e[:3]), e[3:]]


def inverse_jacobian(H: np.ndarray) -> np.ndarray:
    """d(error of inv(H)) / d(error of H) in the reported convention (6, 6), numerically."""
    Hi = inv_H(H)
    J = np.zeros((6, 6))
    for k in range(6):
        e = np.zeros(6)
        h = 1e-6 if k < 3 else 1e-4
        e[k] = h
        ep = pose_error(inv_H(pose(_D_inv(e), H)), Hi)
        em = pose_error(inv_H(pose(_D_inv(-e), H)), Hi)
        J[:, k] = (ep - em) / (2 * h)
    return J


def yaw_deg(H: np.ndarray) -> float:
    return math.degrees(math.atan2(H[1, 0], H[0, 0]))


def wrap_rad(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def dRx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[0, 0, 0], [0, -s, -c], [0, c, -s]])


def dRy(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0, c], [0, 0, 0], [-c, 0, -s]])


def dRz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, -c, 0], [c, -s, 0], [0, 0, 0]])


def project(cam: CameraModel, p_cam: np.ndarray, jac: bool = False):
    """Pixels (n, 2) of camera-frame points ``p_cam`` (n, 3) [mm]; with ``jac`` also
    d(pixels)/d(p_cam) (n, 2, 3) from OpenCV's own projection Jacobian (distortion included)."""
    z = np.zeros(3)
    uv, J = cv2.projectPoints(np.ascontiguousarray(p_cam, float).reshape(-1, 1, 3), z, z, cam.K, cam.dist)
    uv = uv.reshape(-1, 2)
    if not jac:
        return uv
    return uv, J[:, 3:6].reshape(-1, 2, 3)  # d/d tvec = d/d p_cam (rvec = 0)
