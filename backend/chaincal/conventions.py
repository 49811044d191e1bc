"""A pose in the conventions people exchange it in (translation mm, angles deg).

Rotation conventions named explicitly:

- ``rotation_vector_deg``: axis * angle (OpenCV Rodrigues), degrees.
- ``quaternion_xyzw`` (scipy, ROS) and ``quaternion_wxyz`` (viser, Eigen's constructor order).
- ``euler_zyx_deg``: [yaw, pitch, roll] with R = Rz(yaw) Ry(pitch) Rx(roll) (ROS RPY).
- ``halcon_xyz_deg``: HALCON pose type 0: R = Rx(a) Ry(b) Rz(c).
"""

from __future__ import annotations

import numpy as np

from .geometry import inv_H


def pose_convention(H: np.ndarray) -> dict:
    """Translation and rotation of one transform (4, 4) in several conventions."""
    H = np.asarray(H, float)
    from scipy.spatial.transform import Rotation  # deferred: scipy.spatial loads on first use (chaincal run starts faster)

    r = Rotation.from_matrix(H[:3, :3])
    q = r.as_quat()  # x, y, z, w
    if q[3] < 0:
        q = -q
    return {
        "translation_mm": H[:3, 3].tolist(),
        "rotation_angle_deg": float(np.degrees(r.magnitude())),
        "rotation_vector_deg": np.degrees(r.as_rotvec()).tolist(),
        "quaternion_xyzw": q.tolist(),
        "quaternion_wxyz": [q[3], q[0], q[1], q[2]],
        "euler_zyx_deg": r.as_euler("ZYX", degrees=True).tolist(),
        "halcon_xyz_deg": r.as_euler("XYZ", degrees=True).tolist(),
    }


def pose_conventions(H_ccs_rcs: np.ndarray) -> dict:
    """Both directions of the calibration: H_ccs_rcs and its inverse H_rcs_ccs."""

    return {"H_ccs_rcs": pose_convention(H_ccs_rcs), "H_rcs_ccs": pose_convention(inv_H(H_ccs_rcs))}
