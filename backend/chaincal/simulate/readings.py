"""Random streams, instrument readings and the state the stages of :func:`simulate_scene` share."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..geometry import CameraModel, transform_points
from .cameras import PIXEL_SIGMA, YAW_SIGMA_DEG, wrap_deg, tracker_sigma_mm
from .render import ScenePlate

_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1]


def as_list(a) -> list:
    return np.asarray(a, float).tolist()


@dataclass
class Streams:
    """The eight independent random streams of a scene, spawned from ``(seed, scene)``."""

    layout: np.random.Generator
    aux: np.random.Generator
    robot: np.random.Generator
    track: np.random.Generator
    img: np.random.Generator
    evaluation: np.random.Generator
    nest: np.random.Generator
    imu: np.random.Generator

    @classmethod
    def spawn(cls, scene: str, seed: int) -> Streams:
        ss = np.random.SeedSequence([int(seed), 20240611 + (0 if scene == "A" else 1)])
        return cls(*[np.random.default_rng(s) for s in ss.spawn(8)])


@dataclass
class Readings:
    """Simulated instrument readings (laser tracker, robot heading, pixel picks).

    All noise comes from the tracker stream ``rng`` in call order; ``noise=False`` reads exactly.
    """

    rng: np.random.Generator
    noise: bool
    imu: bool
    heading_offset: float

    def track(self, p_tcs: np.ndarray) -> np.ndarray:
        """Tracker reading (3,) [mm, TCS] of the true point ``p_tcs`` (3,) [mm, TCS]."""
        p = np.asarray(p_tcs, float).reshape(3)
        if not self.noise:
            return p.copy()
        return p + self.rng.normal(0.0, tracker_sigma_mm(float(np.linalg.norm(p))), 3)

    def yaw(self, yaw: float) -> float:
        """Heading reading [deg] of the true yaw [deg], wrapped to (-180, 180]."""
        return wrap_deg(yaw + (self.rng.normal(0.0, YAW_SIGMA_DEG) if self.noise else 0.0))

    def px(self, uv: np.ndarray) -> np.ndarray:
        """Picked pixel position (2,) [px] of the true position ``uv`` (2,) [px]."""
        return uv + (self.rng.normal(0.0, PIXEL_SIGMA, 2) if self.noise else 0.0)

    def pose(self, H_tcs_rcs: np.ndarray, reflector_rcs: np.ndarray) -> dict:
        """Bundle ``robot_pose`` of the robot at ``H_tcs_rcs`` (4, 4) with reflector (3,) [mm, RCS].

        ``reflector_tcs`` (tracker reading) and ``yaw_deg``, or ``imu_yaw_deg`` (yaw minus the
        heading offset) when simulating an IMU.
        """
        yaw = math.degrees(math.atan2(H_tcs_rcs[1, 0], H_tcs_rcs[0, 0]))
        refl = self.track(transform_points(H_tcs_rcs, reflector_rcs)[0])
        if self.imu:
            return {"reflector_tcs": as_list(refl), "imu_yaw_deg": wrap_deg(self.yaw(yaw) - self.heading_offset)}
        return {"reflector_tcs": as_list(refl), "yaw_deg": self.yaw(yaw)}


@dataclass
class Floor:
    """The floor's tilt at the robot poses: a common (pitch, roll) plus one per pose, each normal
    with ``sigma_deg / sqrt 2`` per axis (so ``sigma_deg`` per pose in all), from its own stream."""

    rng: np.random.Generator
    sigma_deg: float = 0.0
    common: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        if self.sigma_deg > 0:
            self.common = tuple(float(v) for v in self.rng.normal(0.0, self.sigma_deg / math.sqrt(2), 2))

    def tilt(self) -> tuple[float, float]:
        """(pitch, roll) [deg] of the next robot pose."""
        if self.sigma_deg <= 0:
            return (0.0, 0.0)
        per = self.rng.normal(0.0, self.sigma_deg / math.sqrt(2), 2)
        return (self.common[0] + float(per[0]), self.common[1] + float(per[1]))


@dataclass
class Setup:
    """What the stages share: output folder, cameras, plates (W), the tracker pose, streams."""

    out_dir: Path
    cam_aux: CameraModel
    cam_rob: CameraModel
    plates: list[ScenePlate]
    H_tcs_w: np.ndarray
    rng: Streams
    read: Readings
    noise: bool
    floor: Floor | None = None

    def tilt(self) -> tuple[float, float]:
        """(pitch, roll) [deg] the floor gives the next robot pose (zero on a flat floor)."""
        return self.floor.tilt() if self.floor is not None else (0.0, 0.0)

    @property
    def p0(self) -> ScenePlate:
        """The reference plate (first of the chain)."""
        return self.plates[0]

    @property
    def pn(self) -> ScenePlate:
        """The observed plate (last of the chain)."""
        return self.plates[-1]

    def write(self, rel: str, img: np.ndarray) -> None:
        """Write the (height, width) uint8 image to ``out_dir / rel`` (PNG)."""
        cv2.imwrite(str(self.out_dir / rel), img, _PNG)


@dataclass
class SimRobot:
    """The simulated robot: camera mount, reflector lever arm and nominal pose in W."""

    H_rcs_ccs: np.ndarray  # (4, 4) camera -> robot
    reflector_rcs: np.ndarray  # (3,) reflector centre [mm, RCS]
    base_xy: np.ndarray  # (2,) nominal robot position [mm, W]
    base_yaw: float  # nominal robot yaw [deg, W]
