"""ChArUco detection on OpenCV and numpy alone: one marker pass per image and dictionary, the
corners of every plate interpolated from its own markers.

This module imports no pydantic (``chaincal run`` starts decoding and detecting before the
bundle's models are built, :mod:`chaincal.concurrent_detect`). A plate is anything with the
attributes of :class:`chaincal.targets.PlateSpec` that define its board: ``squares``,
``square_mm``, ``marker_mm``, ``dictionary``, ``first_marker_id``, ``legacy_pattern``
(:class:`BoardGeometry` is the light one).

Plate frame (PCS): OpenCV's ChArUco board frame, lengths in mm (see :mod:`chaincal.targets`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Mapping

import cv2
import numpy as np


@dataclass(frozen=True)
class BoardGeometry:
    """What defines a plate's OpenCV board (lengths in mm); hashable, equal for equal boards."""

    squares: tuple[int, int]
    square_mm: float
    marker_mm: float
    dictionary: str
    first_marker_id: int = 0
    legacy_pattern: bool = False

    @classmethod
    def of(cls, plate) -> "BoardGeometry":
        """The geometry of a plate spec (or of a :class:`BoardGeometry`)."""
        if isinstance(plate, BoardGeometry):
            return plate
        return cls((int(plate.squares[0]), int(plate.squares[1])), float(plate.square_mm),
                   float(plate.marker_mm), str(plate.dictionary), int(plate.first_marker_id),
                   bool(plate.legacy_pattern))

    @classmethod
    def from_json(cls, doc: dict) -> "BoardGeometry":
        """From a plate's raw ``session.json`` entry (KeyError, TypeError, ValueError if malformed)."""
        sx, sy = doc["squares"]
        return cls((int(sx), int(sy)), float(doc["square_mm"]), float(doc["marker_mm"]),
                   str(doc["dictionary"]), int(doc.get("first_marker_id", 0)),
                   bool(doc.get("legacy_pattern", False)))

    @property
    def n_markers(self) -> int:
        return (self.squares[0] * self.squares[1]) // 2

    @property
    def last_marker_id(self) -> int:
        return self.first_marker_id + self.n_markers - 1


@lru_cache(maxsize=64)
def board_of(geometry: BoardGeometry) -> cv2.aruco.CharucoBoard:
    """OpenCV board of a plate geometry (lengths in mm, ids from ``first_marker_id``)."""
    g = geometry
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, g.dictionary))
    ids = np.arange(g.first_marker_id, g.first_marker_id + g.n_markers, dtype=np.int32)
    board = cv2.aruco.CharucoBoard(tuple(g.squares), float(g.square_mm), float(g.marker_mm),
                                   dictionary, ids)
    board.setLegacyPattern(bool(g.legacy_pattern))
    return board


@lru_cache(maxsize=64)
def _board_corners(geometry: BoardGeometry) -> np.ndarray:
    return board_of(geometry).getChessboardCorners().astype(float).reshape(-1, 3)


@dataclass
class PlateDetection:
    """Detected ChArUco corners of one plate in one image.

    Attributes
    ----------
    plate : plate name.
    ids : (N,) chessboard-corner ids.
    corners_px : (N, 2) sub-pixel corner positions [px, OpenCV convention].
    object_mm : (N, 3) the same corners in the plate frame [mm].
    marker_ids : ids of the ArUco markers of this plate that were found.
    """

    plate: str
    ids: np.ndarray
    corners_px: np.ndarray
    object_mm: np.ndarray
    marker_ids: list[int] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(len(self.ids))

    def to_dict(self) -> dict:
        return {"plate": self.plate, "ids": self.ids.tolist(), "corners_px": self.corners_px.tolist(),
                "marker_ids": list(self.marker_ids)}


def to_gray8(image: np.ndarray) -> np.ndarray:
    """8-bit single-channel version of an 8/16-bit grey or colour image."""
    img = image
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        elif img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        else:
            img = img[:, :, 0]
    if img.dtype == np.uint16:
        img = (img / 257.0 + 0.5).astype(np.uint8)
    elif img.dtype != np.uint8:
        lo, hi = float(np.min(img)), float(np.max(img))
        img = ((img - lo) / max(hi - lo, 1e-12) * 255 + 0.5).astype(np.uint8)
    return np.ascontiguousarray(img)


def _detector_params() -> cv2.aruco.DetectorParameters:
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE  # ChArUco corners are refined instead
    return p


def detect_plates(image: np.ndarray, plates: Mapping[str, object]) -> dict[str, PlateDetection]:
    """Detect every given plate in one image.

    Markers are detected once per dictionary (one ``ArucoDetector.detectMarkers`` pass shared by
    all the plates of that dictionary); each plate keeps the markers of its id range and its
    chessboard corners are interpolated from those alone (``CharucoDetector.detectBoard`` given
    those markers), so adjacent plates cannot be confused.

    Parameters
    ----------
    image : (H, W) or (H, W, C) image, 8 or 16 bit.
    plates : plate name -> spec (:class:`chaincal.targets.PlateSpec` or :class:`BoardGeometry`).

    Returns
    -------
    dict plate name -> PlateDetection, for the plates with at least one corner.
    """
    gray = to_gray8(image)
    geo = {name: BoardGeometry.of(spec) for name, spec in plates.items()}
    by_dict: dict[str, list[str]] = {}
    for name, g in geo.items():
        by_dict.setdefault(g.dictionary, []).append(name)
    out: dict[str, PlateDetection] = {}
    for dict_name, names in by_dict.items():
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dict_name))
        detector = cv2.aruco.ArucoDetector(dictionary, _detector_params())
        m_corners, m_ids, _ = detector.detectMarkers(gray)
        if m_ids is None or len(m_ids) == 0:
            continue
        m_ids = np.asarray(m_ids).reshape(-1)
        for name in names:
            g = geo[name]
            sel = np.where((m_ids >= g.first_marker_id) & (m_ids <= g.last_marker_id))[0]
            if len(sel) == 0:
                continue
            corners_sel = tuple(np.asarray(m_corners[i], dtype=np.float32).reshape(1, 4, 2) for i in sel)
            ids_sel = m_ids[sel].astype(np.int32).reshape(-1, 1)
            cparams = cv2.aruco.CharucoParameters()
            cparams.tryRefineMarkers = False
            cdet = cv2.aruco.CharucoDetector(board_of(g), cparams)
            ch_corners, ch_ids, _, _ = cdet.detectBoard(gray, markerCorners=corners_sel,
                                                          markerIds=ids_sel)
            if ch_ids is None or len(ch_ids) == 0:
                continue
            ids = np.asarray(ch_ids).reshape(-1).astype(int)
            order = np.argsort(ids)
            ids = ids[order]
            px = np.asarray(ch_corners, dtype=float).reshape(-1, 2)[order]
            obj = _board_corners(g)[ids]
            out[name] = PlateDetection(name, ids, px, obj, sorted(int(i) for i in m_ids[sel]))
    return out
