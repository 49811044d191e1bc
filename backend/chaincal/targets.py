"""Calibration plates (ChArUco), their detection in images, and plate poses by PnP.

Plate frame (PCS): OpenCV's ChArUco board frame. Origin at the board's top-left outer corner,
x to the right, y down, z into the board; lengths in mm. Corner ``k`` of a board with
``squares = (sx, sy)`` lies at ``((k % (sx-1) + 1) * square_mm, (k // (sx-1) + 1) * square_mm, 0)``.

Several plates may appear in one image. Markers are detected once per ArUco dictionary and split
between plates by their id ranges, so two plates in one image are identified by their ids (the
detection is in :mod:`chaincal.markers`, which needs no pydantic; its names are importable here).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .errors import DetectionError
from .geometry import CameraModel, H_from_rvec_tvec, rvec_tvec_from_H
# the detection itself lives in the light module markers (no pydantic); its names stay importable here
from .markers import BoardGeometry, PlateDetection, board_of, detect_plates, to_gray8  # noqa: F401

ARUCO_DICTIONARIES = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))


class PlateSpec(BaseModel):
    """A ChArUco plate: geometry in mm, dictionary, marker id range."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["charuco"] = "charuco"
    squares: tuple[int, int] = Field(description="Number of squares along x and y (columns, rows)")
    square_mm: float = Field(gt=0, description="Chessboard square side [mm]")
    marker_mm: float = Field(gt=0, description="ArUco marker side [mm]")
    dictionary: str = Field(description="OpenCV predefined ArUco dictionary, e.g. DICT_5X5_1000")
    first_marker_id: int = Field(0, ge=0, description="Id of the board's first marker")
    legacy_pattern: bool = Field(False, description="OpenCV < 4.6 ChArUco layout for even rows")

    @field_validator("squares")
    @classmethod
    def _squares(cls, v):
        if v[0] < 2 or v[1] < 2:
            raise ValueError("a ChArUco board needs at least 2 x 2 squares")
        return v

    @field_validator("dictionary")
    @classmethod
    def _dictionary(cls, v):
        if v not in ARUCO_DICTIONARIES:
            raise ValueError(f"unknown ArUco dictionary {v!r}; use one of OpenCV's, e.g. DICT_5X5_1000")
        return v

    @model_validator(mode="after")
    def _sizes(self):
        if self.marker_mm >= self.square_mm:
            raise ValueError(f"marker_mm ({self.marker_mm}) must be smaller than square_mm ({self.square_mm})")
        dict_size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        if self.first_marker_id + self.n_markers > dict_size:
            raise ValueError(
                f"marker ids {self.first_marker_id}..{self.last_marker_id} exceed {self.dictionary}, "
                f"which has {dict_size} markers"
            )
        return self

    @property
    def n_markers(self) -> int:
        return (self.squares[0] * self.squares[1]) // 2

    @property
    def n_corners(self) -> int:
        return (self.squares[0] - 1) * (self.squares[1] - 1)

    @property
    def last_marker_id(self) -> int:
        return self.first_marker_id + self.n_markers - 1

    @property
    def size_mm(self) -> tuple[float, float]:
        return (self.squares[0] * self.square_mm, self.squares[1] * self.square_mm)

    def corners_mm(self) -> np.ndarray:
        """Chessboard corners (n_corners, 3) in the plate frame [mm]."""
        return make_board(self).getChessboardCorners().astype(float).reshape(-1, 3)


def make_board(spec: PlateSpec) -> cv2.aruco.CharucoBoard:
    """OpenCV board of a plate (lengths in mm, ids from ``first_marker_id``)."""
    return board_of(BoardGeometry.of(spec))


def id_ranges_clash(plates: dict[str, PlateSpec]) -> list[tuple[str, str]]:
    """Pairs of plates with the same dictionary whose marker id ranges overlap."""
    names = sorted(plates)
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            pa, pb = plates[a], plates[b]
            if pa.dictionary == pb.dictionary and not (
                pa.last_marker_id < pb.first_marker_id or pb.last_marker_id < pa.first_marker_id
            ):
                out.append((a, b))
    return out


def render_plate(spec: PlateSpec, px_per_mm: float, margin_mm: float = 0.0) -> np.ndarray:
    """The plate as an 8-bit grey image at ``px_per_mm`` (for printing and simulation)."""
    w = int(round((spec.size_mm[0] + 2 * margin_mm) * px_per_mm))
    h = int(round((spec.size_mm[1] + 2 * margin_mm) * px_per_mm))
    return make_board(spec).generateImage((w, h), marginSize=int(round(margin_mm * px_per_mm)),
                                          borderBits=1)


# --------------------------------------------------------------------------------------------
# Pose
# --------------------------------------------------------------------------------------------
@dataclass
class PoseLimits:
    """Thresholds under which a plate pose is refused."""

    min_corners: int = 4  # never below 4 (non-collinear); a board with fewer needs all of them
    max_rms_px: float = 2.0
    ippe_ratio: float = 1.5  # second IPPE solution must be this many times worse than the best
    ippe_margin_px: float = 0.05  # ... or worse by this much (px), for near-noise-free data
    board_corners: dict[str, int] = field(default_factory=dict)  # plate name -> corners of its board

    def needed(self, plate: str) -> int:
        """Corners a pose of ``plate`` needs: ``min_corners``, or all of a smaller board, >= 4."""
        n_board = self.board_corners.get(plate)
        need = self.min_corners if n_board is None else min(self.min_corners, n_board)
        return max(4, need)


@dataclass
class PlatePose:
    """Pose of a plate in a camera: ``H_cam_plate`` maps plate points into the camera frame.

    Attributes
    ----------
    H_cam_plate : (4, 4).
    residuals_px : (N, 2) projected minus detected corner positions.
    rms_px : reprojection RMS [px].
    alt_rms_px : RMS of the second IPPE solution (inf if there is none).
    """

    plate: str
    H_cam_plate: np.ndarray
    residuals_px: np.ndarray
    rms_px: float
    detection: PlateDetection
    alt_rms_px: float = float("inf")
    H_alt: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.detection.n


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) if len(r) else float("nan")


def estimate_pose(det: PlateDetection, camera: CameraModel, image: str = "image",
                  limits: PoseLimits | None = None) -> PlatePose:
    """Plate pose from its detected corners: IPPE (both solutions) then Levenberg-Marquardt.

    Raises
    ------
    DetectionError
        Too few corners, collinear corners, an IPPE flip ambiguity, or a reprojection RMS above
        ``limits.max_rms_px``; the message names the image and the plate.
    """
    limits = limits or PoseLimits()
    where = f"image {image}, plate {det.plate}"
    need = limits.needed(det.plate)
    if det.n < need:
        raise DetectionError(
            f"{where}: only {det.n} corners found, at least {need} are needed (a pose needs 4 "
            "corners that are not on one line); bring the camera closer or show more of the plate"
        )
    obj = det.object_mm
    c = obj - obj.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    if s[1] < 1e-3 * max(s[0], 1e-12):
        raise DetectionError(f"{where}: the {det.n} detected corners are collinear; no pose can be computed")
    img = det.corners_px.reshape(-1, 1, 2)
    n_sol, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj.reshape(-1, 1, 3), img, camera.K, camera.dist,
                                                    flags=cv2.SOLVEPNP_IPPE)
    if n_sol == 0:
        raise DetectionError(f"{where}: PnP found no pose")
    candidates = []
    for k in range(n_sol):
        rvec, tvec = cv2.solvePnPRefineLM(obj.reshape(-1, 1, 3), img, camera.K, camera.dist,
                                          rvecs[k].copy(), tvecs[k].copy(),
                                          criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                                    100, 1e-12))
        H = H_from_rvec_tvec(rvec, tvec)
        r = camera.project_H(H, obj) - det.corners_px
        candidates.append((_rms(r), H, r))
    candidates.sort(key=lambda c: c[0])
    rms, H, res = candidates[0]
    alt_rms, H_alt = float("inf"), None
    if len(candidates) > 1:
        H2 = candidates[1][1]
        dR = np.degrees(np.arccos(np.clip((np.trace(H[:3, :3].T @ H2[:3, :3]) - 1) / 2, -1, 1)))
        if dR > 0.05:  # refinement did not merge the two IPPE solutions: a genuine alternative
            alt_rms, H_alt = candidates[1][0], H2
    if H[2, 3] <= 0:
        raise DetectionError(f"{where}: the plate pose lies behind the camera; check the camera "
                             "intrinsics (fx, fy, cx, cy in px) and the plate specification", camera_fit=True)
    if rms > limits.max_rms_px:
        raise DetectionError(f"{where}: reprojection RMS {rms:.3f} px exceeds {limits.max_rms_px} px; "
                             "check the camera intrinsics and the plate specification", camera_fit=True)
    if alt_rms < max(limits.ippe_ratio * rms, rms + limits.ippe_margin_px):
        raise DetectionError(
            f"{where}: pose is ambiguous (IPPE flip: the two solutions reproject with {rms:.3f} px "
            f"and {alt_rms:.3f} px); view the plate more obliquely or from closer"
        )
    return PlatePose(det.plate, H, res, rms, det, alt_rms, H_alt)


def pose_with_refine(obj: np.ndarray, px: np.ndarray, camera: CameraModel,
                     H0: np.ndarray) -> np.ndarray:
    """LM refinement of a pose ``H_cam_obj`` (4, 4) from a start value."""
    rvec, tvec = rvec_tvec_from_H(H0)
    rvec, tvec = cv2.solvePnPRefineLM(obj.reshape(-1, 1, 3), px.reshape(-1, 1, 2), camera.K, camera.dist,
                                      rvec.reshape(3, 1), tvec.reshape(3, 1))
    return H_from_rvec_tvec(rvec, tvec)
