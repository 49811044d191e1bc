"""Rigid transforms, rotation averaging, point-set registration and the camera model.

Conventions (see ``docs/conventions.md``): a transform ``H_a_b`` is a 4x4 homogeneous matrix that
maps points from frame ``b`` into frame ``a``: ``p_a = H_a_b @ p_b``. Lengths are millimetres,
angles at every interface are degrees. Pixels follow OpenCV: x = column, y = row, (0, 0) is the
centre of the top-left pixel.

This module is pure: it imports numpy, scipy and OpenCV only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from .errors import GeometryError

SUPPORTED_DIST_LENGTHS = (0, 4, 5, 8, 12, 14)


# --------------------------------------------------------------------------------------------
# Rigid transforms
# --------------------------------------------------------------------------------------------
def make_H(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build a 4x4 transform from a rotation (3, 3) and a translation (3,) in mm."""
    H = np.eye(4)
    H[:3, :3] = np.asarray(R, dtype=float)
    H[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return H


def inv_H(H: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform: ``inv_H(H_a_b) == H_b_a`` (4, 4)."""
    R = H[:3, :3]
    t = H[:3, 3]
    return make_H(R.T, -R.T @ t)


def compose(*Hs: np.ndarray) -> np.ndarray:
    """Product ``Hs[0] @ Hs[1] @ ...``; labels must chain (``H_a_b, H_b_c -> H_a_c``)."""
    out = np.eye(4)
    for H in Hs:
        out = out @ H
    return out


def transform_points(H_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Map points (N, 3) from frame b into frame a."""
    p_b = np.asarray(p_b, dtype=float).reshape(-1, 3)
    return p_b @ H_a_b[:3, :3].T + H_a_b[:3, 3]


def H_from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """Transform from an OpenCV Rodrigues vector (3,) [rad] and translation (3,) [mm]."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
    return make_H(R, np.asarray(tvec, dtype=float).reshape(3))


def rvec_tvec_from_H(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`H_from_rvec_tvec`: returns rvec (3,) [rad], tvec (3,) [mm]."""
    rvec, _ = cv2.Rodrigues(np.ascontiguousarray(H[:3, :3]))
    return rvec.reshape(3), H[:3, 3].copy()


def Rz_deg(yaw_deg: float) -> np.ndarray:
    """Rotation (3, 3) by ``yaw_deg`` degrees about z."""
    from scipy.spatial.transform import Rotation  # deferred: scipy.spatial loads on first use (chaincal run starts faster)

    return Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()


def is_rigid(H: np.ndarray, tol: float = 1e-6) -> bool:
    """True when H (4, 4) is a proper rigid transform within ``tol``."""
    H = np.asarray(H, dtype=float)
    if H.shape != (4, 4) or not np.all(np.isfinite(H)):
        return False
    R = H[:3, :3]
    return (
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
        and np.allclose(H[3], [0, 0, 0, 1], atol=tol)
    )


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray | None = None) -> float:
    """Geodesic angle in degrees between two rotations (3, 3) (or of one rotation)."""
    R = R_a if R_b is None else R_a.T @ R_b
    from scipy.spatial.transform import Rotation  # deferred: scipy.spatial loads on first use (chaincal run starts faster)

    return float(np.degrees(Rotation.from_matrix(R).magnitude()))


def mean_rotation(Rs: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Chordal L2 mean of rotations (N, 3, 3), projected onto SO(3). Returns (3, 3).

    This is the rotation closest in Frobenius norm to the (weighted) arithmetic mean of the
    matrices; scipy's ``Rotation.mean`` computes exactly this mean.
    """
    Rs = np.asarray(Rs, dtype=float).reshape(-1, 3, 3)
    from scipy.spatial.transform import Rotation  # deferred: scipy.spatial loads on first use (chaincal run starts faster)

    return Rotation.from_matrix(Rs).mean(weights=weights).as_matrix()


def mean_pose(Hs: np.ndarray) -> np.ndarray:
    """Mean of poses (N, 4, 4): arithmetic mean translation, chordal L2 mean rotation."""
    Hs = np.asarray(Hs, dtype=float).reshape(-1, 4, 4)
    return make_H(mean_rotation(Hs[:, :3, :3]), Hs[:, :3, 3].mean(axis=0))


def pose_difference(H_a: np.ndarray, H_b: np.ndarray) -> tuple[float, float]:
    """Translation distance [mm] and rotation angle [deg] between two poses (4, 4)."""
    return (
        float(np.linalg.norm(H_a[:3, 3] - H_b[:3, 3])),
        rotation_angle_deg(H_a[:3, :3], H_b[:3, :3]),
    )


def pose_differences(H_a: np.ndarray, Hs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pose_difference` of one pose (4, 4) against each of poses (N, 4, 4): translation
    distances [mm] (N,) and rotation angles [deg] (N,)."""
    from scipy.spatial.transform import Rotation  # deferred: scipy.spatial loads on first use (chaincal run starts faster)

    Hs = np.asarray(Hs, float).reshape(-1, 4, 4)
    dt = np.linalg.norm(Hs[:, :3, 3] - H_a[:3, 3], axis=1)
    R = np.einsum("ji,njk->nik", H_a[:3, :3], Hs[:, :3, :3])  # R_a.T @ R_b for each b
    return dt, np.degrees(Rotation.from_matrix(R).magnitude())


# --------------------------------------------------------------------------------------------
# Rigid point-set registration
# --------------------------------------------------------------------------------------------
@dataclass
class Registration:
    """Result of :func:`register_points`.

    Attributes
    ----------
    H_dst_src : (4, 4) transform mapping source points into the destination frame.
    residuals : (N, 3) ``H_dst_src @ p_src - p_dst`` per point, in the destination frame [mm].
    rms : root mean square of the residual norms [mm].
    max : largest residual norm [mm].
    """

    H_dst_src: np.ndarray
    residuals: np.ndarray
    rms: float
    max: float
    norms: np.ndarray = field(default_factory=lambda: np.zeros(0))


def check_not_collinear(p: np.ndarray, what: str = "points", min_spread_mm: float = 1e-3,
                        ratio: float = 1e-3) -> None:
    """Raise :class:`GeometryError` unless points (N, 3) span a plane (N >= 3, not collinear)."""
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    if len(p) < 3:
        raise GeometryError(f"{what}: need at least 3 points, got {len(p)}")
    c = p - p.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    if s[0] < min_spread_mm or s[1] < ratio * s[0]:
        raise GeometryError(
            f"{what} are (nearly) collinear (singular values {s[0]:.3g}, {s[1]:.3g} mm): "
            "a rigid registration needs three points that span a triangle"
        )


def register_points(p_src: np.ndarray, p_dst: np.ndarray,
                    weights: np.ndarray | None = None) -> Registration:
    """Least-squares rigid transform with ``p_dst ~= H_dst_src @ p_src`` (Kabsch / Umeyama, no scale).

    Parameters
    ----------
    p_src, p_dst : (N, 3) corresponding points [mm], N >= 3, not collinear.
    weights : (N,) non-negative weights, optional.

    Returns
    -------
    Registration
    """
    p_src = np.asarray(p_src, dtype=float).reshape(-1, 3)
    p_dst = np.asarray(p_dst, dtype=float).reshape(-1, 3)
    if p_src.shape != p_dst.shape:
        raise GeometryError(f"registration: {len(p_src)} source points but {len(p_dst)} targets")
    check_not_collinear(p_src, "registration source points")
    check_not_collinear(p_dst, "registration target points")
    w = np.ones(len(p_src)) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if len(w) != len(p_src) or np.any(w < 0) or w.sum() <= 0:
        raise GeometryError("registration weights must be non-negative, one per point, not all zero")
    w = w / w.sum()
    c_src = w @ p_src
    c_dst = w @ p_dst
    A = (p_src - c_src).T @ ((p_dst - c_dst) * w[:, None])  # 3x3 cross-covariance
    U, _, Vt = np.linalg.svd(A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    t = c_dst - R @ c_src
    H = make_H(R, t)
    res = transform_points(H, p_src) - p_dst
    norms = np.linalg.norm(res, axis=1)
    return Registration(H, res, float(np.sqrt(np.mean(norms**2))), float(norms.max()), norms)


# --------------------------------------------------------------------------------------------
# Camera model
# --------------------------------------------------------------------------------------------
@dataclass
class CameraModel:
    """OpenCV pinhole camera with 0, 4, 5, 8, 12 or 14 distortion coefficients.

    Attributes
    ----------
    K : (3, 3) camera matrix [px].
    dist : (k,) distortion coefficients in OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6
        [, s1, s2, s3, s4[, tau_x, tau_y]]]]).
    width, height : image size [px].
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    def __post_init__(self):
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        self.dist = np.asarray(self.dist, dtype=float).reshape(-1)
        if len(self.dist) not in SUPPORTED_DIST_LENGTHS:
            raise GeometryError(
                f"dist has {len(self.dist)} coefficients; OpenCV accepts 4, 5, 8, 12 or 14"
            )

    @property
    def size(self) -> tuple[int, int]:
        return (int(self.width), int(self.height))

    def project(self, p_ccs: np.ndarray) -> np.ndarray:
        """Project points (N, 3) given in the camera frame to pixels (N, 2)."""
        p = np.asarray(p_ccs, dtype=float).reshape(-1, 3)
        if len(p) == 0:
            return np.zeros((0, 2))
        uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(-1, 2)

    def project_H(self, H_ccs_x: np.ndarray, p_x: np.ndarray) -> np.ndarray:
        """Project points (N, 3) of frame x seen from pose ``H_ccs_x`` (4, 4) to pixels (N, 2)."""
        return self.project(transform_points(H_ccs_x, p_x))

    def normalize(self, uv: np.ndarray, tol_px: float = 1e-10, max_iter: int = 50) -> np.ndarray:
        """Undistorted normalised coordinates (N, 2) of pixels (N, 2), iterated to convergence.

        OpenCV's iterative undistortion is the starting guess (with an explicit convergence
        criterion); Gauss-Newton on the forward model then drives the reprojection error of every
        point below ``tol_px``.
        """
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if len(uv) == 0:
            return np.zeros((0, 2))
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
        xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.dist,
                                 criteria=crit).reshape(-1, 2)
        if len(self.dist) == 0 or not np.any(self.dist):
            return xy
        h = 1e-7
        for _ in range(max_iter):
            pts = np.concatenate([xy, xy + [h, 0], xy + [0, h]])
            proj = self.project(np.column_stack([pts, np.ones(len(pts))]))
            n = len(xy)
            f0, fx, fy = proj[:n], proj[n:2 * n], proj[2 * n:]
            r = f0 - uv
            if np.max(np.abs(r)) < tol_px:
                break
            J = np.stack([(fx - f0) / h, (fy - f0) / h], axis=2)  # (n, 2, 2)
            step = np.linalg.solve(J, r[..., None])[..., 0]
            xy = xy - step
        return xy

    def line_of_sight(self, uv: np.ndarray) -> np.ndarray:
        """Unit rays (N, 3) in the camera frame through pixels (N, 2)."""
        xy = self.normalize(uv)
        d = np.column_stack([xy, np.ones(len(xy))])
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def to_dict(self) -> dict:
        return {"model": "opencv", "width": int(self.width), "height": int(self.height),
                "K": self.K.tolist(), "dist": self.dist.tolist()}


def point_to_line_distance(p_ccs: np.ndarray, d_ccs: np.ndarray) -> float:
    """Orthogonal distance [mm] of a point (3,) from a line of sight through the origin.

    Eq. (2) of the paper: ``e_perp = || P - (d^T P) d ||`` with a unit vector ``d`` (3,).
    """
    p = np.asarray(p_ccs, dtype=float).reshape(3)
    d = np.asarray(d_ccs, dtype=float).reshape(3)
    d = d / np.linalg.norm(d)
    return float(np.linalg.norm(p - (d @ p) * d))
