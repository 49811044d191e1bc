"""Robot poses from tracker readings, and the IMU heading alignment (the paper's Section 2.3).

Pure core. ``H_tcs_rcs`` maps RCS points into the TCS; lengths mm, angles deg.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .bundle import PoseReading
from .errors import ConsistencyError, GeometryError
from .geometry import Rz_deg, make_H

# --------------------------------------------------------------------------------------------
# Robot pose
# --------------------------------------------------------------------------------------------
def tilt_rotation(yaw_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (3, 3): the robot's orientation in the levelled TCS."""
    p, r = np.radians(pitch_deg), np.radians(roll_deg)
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    return Rz_deg(yaw_deg) @ Ry @ Rx


def robot_pose_from_reflector(reflector_tcs: np.ndarray, yaw_deg: float,
                              reflector_rcs: np.ndarray, pitch_deg: float = 0.0,
                              roll_deg: float = 0.0) -> np.ndarray:
    """``H_tcs_rcs = [R | reflector_tcs - R @ reflector_rcs]`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``
    (roll and pitch zero unless an IMU reads them)."""
    R = tilt_rotation(yaw_deg, pitch_deg, roll_deg)
    return make_H(R, np.asarray(reflector_tcs, float) - R @ np.asarray(reflector_rcs, float))


@dataclass
class HeadingAlignment:
    """Yaw offset between the IMU heading and the TCS: ``yaw_tcs = imu_yaw + offset_deg``."""

    offset_deg: float
    centre_tcs: np.ndarray  # (2,) rotation centre in the TCS xy plane [mm]
    radius_mm: float
    residuals_deg: np.ndarray  # (N,) per-reading heading residual
    circle_residuals_mm: np.ndarray  # (N,) radial residuals

    def to_dict(self) -> dict:
        return {"offset_deg": self.offset_deg, "centre_tcs_xy": self.centre_tcs.tolist(),
                "radius_mm": self.radius_mm, "residuals_deg": self.residuals_deg.tolist(),
                "circle_residuals_mm": self.circle_residuals_mm.tolist(),
                "rms_deg": float(np.sqrt(np.mean(self.residuals_deg**2)))}


def _wrap_deg(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Circle through points (N, 2): algebraic (Kasa) start, geometric least-squares refinement."""
    xy = np.asarray(xy, float)
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    b = (xy**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c0 = sol[:2]
    r0 = np.sqrt(max(sol[2] + c0 @ c0, 1e-12))

    def res(p):
        return np.linalg.norm(xy - p[:2], axis=1) - p[2]

    from scipy.optimize import least_squares  # deferred: scipy.optimize (~0.3 s) only for the heading circle fit

    p = least_squares(res, np.r_[c0, r0], method="lm").x
    return p[:2], float(abs(p[2]))


def align_heading(readings: Sequence[tuple[np.ndarray, float]], reflector_rcs: np.ndarray) -> HeadingAlignment:
    """Estimate the IMU-to-TCS yaw offset from reflector readings while the robot turns on the spot.

    The reflector moves on a circle about the (vertical) rotation axis: ``p_tcs = c + Rz(yaw) @
    r_rcs`` in the xy plane. With the centre ``c`` from a circle fit, each reading gives the TCS
    yaw ``atan2(p - c) - atan2(r_rcs)``; the offset is the circular mean of yaw - imu_yaw.

    Parameters
    ----------
    readings : sequence of (reflector_tcs (3,), imu_yaw_deg).
    reflector_rcs : (3,) reflector lever arm in the RCS [mm]; its xy part must not vanish.
    """
    p = np.array([r[0] for r in readings], float)
    imu = np.array([r[1] for r in readings], float)
    r_xy = np.asarray(reflector_rcs, float)[:2]
    if np.linalg.norm(r_xy) < 10.0:
        raise GeometryError(
            "the robot reflector is within 10 mm of the rotation axis: turning on the spot does not "
            "reveal the heading", field="robot.reflector_rcs")
    if np.ptp(_wrap_deg(imu - imu[0])) < 30.0:
        raise GeometryError("heading alignment needs readings spread over at least 30 deg of heading",
                            field="heading_alignment.readings")
    c, radius = fit_circle(p[:, :2])
    phi = np.degrees(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
    yaw = phi - np.degrees(np.arctan2(r_xy[1], r_xy[0]))
    diff = np.radians(_wrap_deg(yaw - imu))
    offset = float(np.degrees(np.arctan2(np.sin(diff).mean(), np.cos(diff).mean())))
    resid = _wrap_deg(yaw - imu - offset)
    circ = np.linalg.norm(p[:, :2] - c, axis=1) - radius
    return HeadingAlignment(offset, c, radius, resid, circ)


def robot_pose(reading: PoseReading, reflector_rcs, heading: HeadingAlignment | None,
               field: str = "robot_pose") -> np.ndarray:
    """``H_tcs_rcs`` (4, 4) of one pose reading."""
    if reading.H_tcs_rcs is not None:
        return np.array(reading.H_tcs_rcs, float)
    if reading.yaw_deg is not None:
        yaw = reading.yaw_deg
    else:
        if heading is None:
            raise ConsistencyError("imu_yaw_deg needs a heading_alignment block", field=f"{field}.imu_yaw_deg")
        yaw = reading.imu_yaw_deg + heading.offset_deg
    return robot_pose_from_reflector(np.array(reading.reflector_tcs), yaw, np.array(reflector_rcs),
                                     reading.imu_pitch_deg or 0.0, reading.imu_roll_deg or 0.0)
