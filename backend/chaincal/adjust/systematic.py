"""What a real cell knows about its systematic errors, as inputs of the joint adjustment.

Three effects every real cell has enter the delivered covariance by default (docs/adjustment.md):

* the cameras' intrinsics are a calibration's estimate: ``cameras.<name>.std_deviations``
  (OpenCV's stdDeviationsIntrinsics order) or :func:`.settings.default_std_deviations`; consider
  parameters ``intr:<camera>:<k>`` common to every image of that camera;
* the floor tilts the robot: ``robot.floor_tilt_sigma_deg`` (default
  :data:`.settings.DEFAULT_FLOOR_TILT_DEG`) per horizontal axis, half of its variance common to all
  poses (indistinguishable from the calibration's rotation: a consider parameter,
  ``robot_roll``/``robot_pitch``) and half per pose (estimated per capture with that prior; with
  ``robot_tilt_sigma_deg = 0`` held, as consider parameters ``tilt_roll:<k>``/``tilt_pitch:<k>``);
  poses with IMU roll/pitch use the readings with the IMU's sigma instead, without the common part;
* plates are printed off their nominal size: the print-scale prior (0.3 %), estimated where the
  data make it observable and significant, carried as a consider term where not
  (:mod:`.scale`, :mod:`.solve`).

:func:`uncertainty_inputs` says, per input, the value used and whether it came from the bundle or
is a default (the result names the defaults).
"""

from __future__ import annotations

import dataclasses
import math

from .. import budget_groups as bg
from ..bundle import Bundle, PoseReading
from .settings import (DEFAULT_FLOOR_TILT_DEG, DEFAULT_IMU_TILT_SIGMA_DEG, AdjustSettings,
                       default_std_deviations)

INTRINSIC_NAMES = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
                   "s1", "s2", "s3", "s4", "tau_x", "tau_y"]


def uncertainty_inputs(bundle: Bundle, s: AdjustSettings) -> dict:
    """``{cameras: {name: {std_deviations, names, source}}, floor_tilt_sigma_deg: {value, source},
    imu_tilt_sigma_deg: {value, source}, plate_scale_prior: {ppm, source}, defaults_used: [str]}``;
    ``source`` is ``"bundle"``, ``"default"`` or ``"settings"``."""
    cams, used = {}, []
    for name, cam in bundle.cameras.items():
        nd = len(cam.dist)
        if cam.std_deviations is not None:
            sd, src = [float(v) for v in cam.std_deviations[:4 + nd]], "bundle"
        else:
            sd, src = default_std_deviations(cam.K, nd, cam.width, cam.height), "default"
            used.append(f"cameras.{name}.std_deviations")
        cams[name] = {"std_deviations": sd, "names": INTRINSIC_NAMES[:len(sd)], "source": src}
    if s.floor_tilt_sigma_deg is not None:
        tilt, tsrc = float(s.floor_tilt_sigma_deg), "settings"
    elif bundle.robot.floor_tilt_sigma_deg is not None:
        tilt, tsrc = float(bundle.robot.floor_tilt_sigma_deg), "bundle"
    else:
        tilt, tsrc = DEFAULT_FLOOR_TILT_DEG, "default"
        used.append("robot.floor_tilt_sigma_deg")
    imu = bundle.robot.imu_tilt_sigma_deg
    has_imu = any(c.robot_pose.imu_roll_deg is not None for c in bundle.captures)
    if imu is None and has_imu:
        used.append("robot.imu_tilt_sigma_deg")
    measured = sorted(bundle.plate_scale or {})
    return {"cameras": cams,
            "intrinsics": s.intrinsics,
            "floor_tilt_sigma_deg": {"value": tilt, "source": tsrc},
            "imu_tilt_sigma_deg": {"value": float(imu if imu is not None else DEFAULT_IMU_TILT_SIGMA_DEG),
                                   "source": "bundle" if imu is not None else "default", "used": has_imu},
            "plate_scale_prior": {"ppm": s.plate_scale_prior_ppm, "measured": measured,
                                  "source": "default" if len(measured) < len(bundle.plates) else "bundle"},
            "defaults_used": used}


def resolve_tilt(s: AdjustSettings, inputs: dict) -> AdjustSettings:
    """``s`` with the floor tilt's common part where not given."""
    f = inputs["floor_tilt_sigma_deg"]["value"] / math.sqrt(2.0)
    return dataclasses.replace(
        s, floor_tilt_sigma_deg=inputs["floor_tilt_sigma_deg"]["value"],
        robot_tilt_systematic_deg=f if s.robot_tilt_systematic_deg is None else s.robot_tilt_systematic_deg)


def capture_tilt(rp: PoseReading, s: AdjustSettings, inputs: dict) -> tuple[tuple[float, float], float, float, bool]:
    """``((pitch, roll) [rad] the pose is read with, prior sigma [rad] of its estimated tilt (0:
    held), sigma [rad] of its held tilt (a consider parameter), IMU?)``."""
    if rp.imu_roll_deg is not None:
        t0, sig, imu = (math.radians(rp.imu_pitch_deg), math.radians(rp.imu_roll_deg)), \
            math.radians(inputs["imu_tilt_sigma_deg"]["value"]), True
    else:
        t0, sig, imu = (0.0, 0.0), math.radians(inputs["floor_tilt_sigma_deg"]["value"]) / math.sqrt(2.0), False
    if s.robot_tilt_sigma_deg is None:  # estimated, the floor's per-pose part (or the IMU's) as prior
        return t0, sig, 0.0, imu
    if s.robot_tilt_sigma_deg > 0:  # estimated with this prior instead
        return t0, math.radians(s.robot_tilt_sigma_deg), 0.0, imu
    return t0, 0.0, sig, imu  # held at the reading: a consider parameter


def tilt_consider(captures) -> list[tuple[str, str, float]]:
    """Consider terms of the held per-pose tilts (``Capture.tilt_held`` > 0)."""
    out = []
    for c in captures:
        if c.tilt_held > 0:
            out += [(f"tilt_pitch:{c.index}", bg.FLOOR_TILT_PER_POSE, c.tilt_held),
                    (f"tilt_roll:{c.index}", bg.FLOOR_TILT_PER_POSE, c.tilt_held)]
    return out


def intrinsics_consider(inputs: dict, cameras: set[str]) -> list[tuple[str, str, float]]:
    """Consider terms ``(intr:<camera>:<k>, group, sigma)`` of the cameras that saw corners."""
    if inputs["intrinsics"] != "consider":
        return []
    out = []
    for name in sorted(cameras):
        sd = inputs["cameras"][name]["std_deviations"]
        out += [(f"intr:{name}:{k}", bg.camera_intrinsics(name), float(v))
                for k, v in enumerate(sd) if v > 0]
    return out
