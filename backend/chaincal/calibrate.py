"""Intrinsic calibration of a camera from images of one ChArUco plate (pure: no web or database code).

Each image is searched for the plate with :func:`chaincal.targets.detect_plates`; the detected
ChArUco corners are matched to the board's object points with ``board.matchImagePoints`` and
the OpenCV pinhole model with 5 distortion coefficients (k1, k2, p1, p2, k3) is fitted by
``cv2.calibrateCameraExtended``. Pixels follow docs/conventions.md (x = column, y = row, (0, 0)
the centre of the top-left pixel); lengths are mm.

Four views are the least accepted; ten or more, tilted by 20-45 degrees and covering the whole
sensor, are recommended (fewer views leave the focal length and the distortion weakly
determined: compare the RMS and the reprojection, not K itself).

The result (:class:`CalibrationResult`) carries the camera spec ready for ``POST /api/sessions``
``cameras`` (``K``, ``dist``, ``width``, ``height``, ``source``), the overall RMS, per-image RMS,
max and corner count, the corners of every image (for a map of where corners fell on the
sensor), the standard deviations of the intrinsics, the sensor coverage and warnings.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from .errors import DetectionError, GeometryError, ImageError
from .targets import PlateDetection, PlateSpec, detect_plates, make_board

MIN_IMAGES = 4
RECOMMENDED_IMAGES = 10
MIN_CORNERS = 6
COVERAGE_GRID = (8, 6)  # cells across x, y for the sensor-coverage figure


@dataclass
class ViewResult:
    """One image of the calibration.

    ``used`` is False for an image that was left out (``reason`` says why); then ``rms_px`` and
    the pose figures are None.
    """

    image: str
    used: bool
    n_corners: int = 0
    n_markers: int = 0
    corners_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    rms_px: float | None = None
    max_px: float | None = None
    tilt_deg: float | None = None
    distance_mm: float | None = None
    reason: str | None = None

    def to_dict(self) -> dict:
        return {"image": self.image, "used": self.used, "n_corners": self.n_corners,
                "n_markers": self.n_markers, "rms_px": self.rms_px, "max_px": self.max_px,
                "tilt_deg": self.tilt_deg, "distance_mm": self.distance_mm, "reason": self.reason,
                "ids": [int(i) for i in self.ids],
                "corners_px": [[float(x), float(y)] for x, y in np.asarray(self.corners_px).reshape(-1, 2)]}


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate_camera`.

    Attributes
    ----------
    camera : camera spec (``model``, ``width``, ``height``, ``K``, ``dist``, ``source``).
    rms_px : overall reprojection RMS over all corners of the used images [px] (OpenCV's figure).
    views : every image, used or not, in the order given.
    intrinsics_std : 1-sigma standard deviations of fx, fy, cx, cy [px] and dist.
    coverage : fraction of the sensor's ``COVERAGE_GRID`` cells that hold a corner.
    warnings : what to improve (few images, an outlier image, poor coverage, little tilt, ...).
    """

    camera: dict
    rms_px: float
    views: list[ViewResult]
    intrinsics_std: dict
    coverage: float
    warnings: list[str]
    plate: PlateSpec
    flags: list[str]

    @property
    def used(self) -> list[ViewResult]:
        return [v for v in self.views if v.used]

    def to_dict(self) -> dict:
        used = self.used
        return {"camera": self.camera, "rms_px": self.rms_px, "n_images": len(self.views),
                "n_used": len(used), "n_corners": int(sum(v.n_corners for v in used)),
                "images": [v.to_dict() for v in self.views], "intrinsics_std": self.intrinsics_std,
                "coverage": self.coverage, "warnings": list(self.warnings),
                "plate": self.plate.model_dump(mode="json"), "flags": list(self.flags),
                "recommended_images": RECOMMENDED_IMAGES, "min_images": MIN_IMAGES}


def plate_text(spec: PlateSpec) -> str:
    """One line describing a plate: ``ChArUco 5x7, square 40 mm, marker 20 mm, DICT_6X6_250, ids 0-16``."""
    return (f"ChArUco {spec.squares[0]}x{spec.squares[1]}, square {spec.square_mm:g} mm, "
            f"marker {spec.marker_mm:g} mm, {spec.dictionary}, ids {spec.first_marker_id}-{spec.last_marker_id}"
            + (" (legacy pattern)" if spec.legacy_pattern else ""))


def _spans_plane(obj: np.ndarray) -> bool:
    """True when the corners are not (nearly) on one line of the plate."""
    if len(obj) < 3:
        return False
    c = obj[:, :2] - obj[:, :2].mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return s[1] > 1e-6 * max(s[0], 1e-12) and s[1] / max(s[0], 1e-12) > 0.05


def detect_views(images: Sequence[tuple[str, np.ndarray]], plate: PlateSpec) -> list[tuple[str, PlateDetection | None, tuple[int, int], str | None]]:
    """Find the plate in every image: (name, detection or None, (width, height), reason)."""
    out = []
    for name, img in images:
        if img is None or getattr(img, "size", 0) == 0:
            raise ImageError("the image is empty or could not be decoded", file=name)
        size = (int(img.shape[1]), int(img.shape[0]))
        found = detect_plates(img, {"plate": plate}).get("plate")
        reason = None
        if found is None:
            reason = (f"no corner of the plate ({plate_text(plate)}) was found; check that the plate "
                      "is in view, sharp and matches the dictionary and id range")
        elif found.n < MIN_CORNERS:
            reason = (f"only {found.n} corner(s) of the plate were found (at least {MIN_CORNERS} are "
                      "needed); move closer or show more of the plate")
        elif not _spans_plane(found.object_mm):
            reason = "the corners found lie on one line of the plate; show more rows and columns"
        out.append((name, found, size, reason))
    return out


def calibrate_camera(images: Sequence[tuple[str, np.ndarray]], plate: PlateSpec, *,
                     skip_unusable: bool = True, fix_k3: bool = False, zero_tangent: bool = False,
                     fix_aspect: bool = False, min_images: int = MIN_IMAGES) -> CalibrationResult:
    """Calibrate a camera from images of one ChArUco plate.

    Parameters
    ----------
    images : (name, pixels) pairs; the names appear in errors, warnings and the result.
    plate : the plate shown in every image.
    skip_unusable : leave out an image in which the plate is missing or too small (with a warning
        naming it) instead of refusing the whole set.
    fix_k3, zero_tangent, fix_aspect : OpenCV flags ``CALIB_FIX_K3``, ``CALIB_ZERO_TANGENT_DIST``,
        ``CALIB_FIX_ASPECT_RATIO`` (the default, all False, fits k1, k2, p1, p2, k3, fx, fy, cx, cy).
    min_images : fewest usable images accepted.

    Raises
    ------
    DetectionError
        An image without the plate (``skip_unusable=False``), or fewer than ``min_images`` usable
        images; the message names the images.
    ImageError
        Images of different sizes (names the first that differs), or an empty image.
    """
    if len(images) < min_images:
        raise DetectionError(f"{len(images)} image(s) given; calibrating a camera needs at least "
                             f"{min_images} images of the plate ({RECOMMENDED_IMAGES} or more recommended)",
                             field="files")
    views = detect_views(images, plate)
    size0 = views[0][2]
    for name, _, size, _ in views[1:]:
        if size != size0:
            raise ImageError(f"the image is {size[0]}x{size[1]} px but {views[0][0]} is "
                             f"{size0[0]}x{size0[1]} px; calibrate one camera at one resolution", file=name)
    bad = [(name, reason) for name, _, _, reason in views if reason]
    if bad and not skip_unusable:
        name, reason = bad[0]
        raise DetectionError(reason, file=name)
    good = [(name, det) for name, det, _, reason in views if not reason]
    if len(good) < min_images:
        detail = "; ".join(f"{n}: {r}" for n, r in bad)
        raise DetectionError(f"only {len(good)} of {len(views)} images show the plate well enough; at least "
                             f"{min_images} are needed" + (f" ({detail})" if detail else ""),
                             field="files", file=", ".join(n for n, _ in bad) or None)
    return calibrate_from_detections(good, plate, size0, fix_k3=fix_k3, zero_tangent=zero_tangent,
                                     fix_aspect=fix_aspect, skipped=bad, order=[v[0] for v in views],
                                     min_images=min_images)


def calibrate_from_detections(detections: Sequence[tuple[str, PlateDetection]], plate: PlateSpec,
                              size: tuple[int, int], *, fix_k3: bool = False, zero_tangent: bool = False,
                              fix_aspect: bool = False, skipped: Sequence[tuple[str, str]] = (),
                              order: Sequence[str] | None = None,
                              min_images: int = MIN_IMAGES) -> CalibrationResult:
    """Calibrate from ChArUco corners already detected (``(name, detection)``) in images of ``size`` (w, h)."""
    if len(detections) < min_images:
        raise DetectionError(f"{len(detections)} usable view(s); at least {min_images} are needed", field="files")
    board = make_board(plate)
    obj_pts, img_pts = [], []
    for name, det in detections:
        obj, img = board.matchImagePoints(det.corners_px.reshape(-1, 1, 2).astype(np.float32),
                                          det.ids.reshape(-1, 1).astype(np.int32))
        if obj is None or len(obj) < MIN_CORNERS:
            raise DetectionError("too few corners match the board", file=name)
        obj_pts.append(obj.reshape(-1, 1, 3).astype(np.float32))
        img_pts.append(img.reshape(-1, 1, 2).astype(np.float32))

    flags, names = 0, []
    for on, flag, label in ((fix_k3, cv2.CALIB_FIX_K3, "CALIB_FIX_K3"),
                            (zero_tangent, cv2.CALIB_ZERO_TANGENT_DIST, "CALIB_ZERO_TANGENT_DIST"),
                            (fix_aspect, cv2.CALIB_FIX_ASPECT_RATIO, "CALIB_FIX_ASPECT_RATIO")):
        if on:
            flags |= flag
            names.append(label)
    K0 = None
    if fix_aspect:  # the ratio fx/fy is taken from the initial guess: start from a square-pixel one
        f0 = float(max(size))
        K0 = np.array([[f0, 0, size[0] / 2 - 0.5], [0, f0, size[1] / 2 - 0.5], [0, 0, 1]], float)
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, K, dist, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(
            obj_pts, img_pts, tuple(int(v) for v in size), K0, None, flags=flags, criteria=crit)
    except cv2.error as e:
        raise GeometryError(f"OpenCV could not calibrate from these views ({e.err}); use more, "
                            "differently tilted views of the plate", field="files") from None
    K = np.asarray(K, float)
    dist = np.asarray(dist, float).reshape(-1)[:5]
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise GeometryError("the calibration diverged (non-finite or negative focal length); use more, "
                            "differently tilted views of the plate", field="files")
    K[0, 1] = K[1, 0] = K[2, 0] = K[2, 1] = 0.0
    K[2, 2] = 1.0
    std = np.asarray(std_in, float).reshape(-1)

    by_name: dict[str, ViewResult] = {}
    for (name, det), obj, img, rv, tv in zip(detections, obj_pts, img_pts, rvecs, tvecs):
        proj, _ = cv2.projectPoints(obj, rv, tv, K, dist)
        r = np.linalg.norm(proj.reshape(-1, 2) - img.reshape(-1, 2), axis=1)
        R, _ = cv2.Rodrigues(rv)
        tilt = float(np.degrees(np.arccos(np.clip(abs(R[2, 2]), 0.0, 1.0))))
        by_name[name] = ViewResult(image=name, used=True, n_corners=det.n, n_markers=len(det.marker_ids),
                                   corners_px=det.corners_px.copy(), ids=det.ids.copy(),
                                   rms_px=float(np.sqrt(np.mean(r ** 2))), max_px=float(r.max()),
                                   tilt_deg=tilt, distance_mm=float(np.linalg.norm(tv)))
    for name, reason in skipped:
        by_name[name] = ViewResult(image=name, used=False, reason=reason)
    views = [by_name[n] for n in (order or [n for n, _ in detections])]

    used = [v for v in views if v.used]
    allpx = np.concatenate([v.corners_px for v in used])
    gx, gy = COVERAGE_GRID
    cx = np.clip((allpx[:, 0] + 0.5) / size[0] * gx, 0, gx - 1e-9).astype(int)
    cy = np.clip((allpx[:, 1] + 0.5) / size[1] * gy, 0, gy - 1e-9).astype(int)
    coverage = len(set(zip(cx.tolist(), cy.tolist()))) / (gx * gy)

    warnings = []
    for name, reason in skipped:
        warnings.append(f"{name}: left out: {reason}")
    if len(used) < RECOMMENDED_IMAGES:
        warnings.append(f"{len(used)} images used; {RECOMMENDED_IMAGES} or more are recommended (tilted 20-45 "
                        "degrees, the plate in every part of the image): with few views the focal length "
                        "and distortion are weakly determined")
    rms_views = np.array([v.rms_px for v in used])
    med = float(np.median(rms_views))
    for v in used:
        if v.rms_px > max(3 * med, 0.5):
            warnings.append(f"{v.image}: reprojection RMS {v.rms_px:.2f} px, well above the others "
                            f"(median {med:.2f} px); the image may be blurred or the plate bent; "
                            "consider leaving it out")
    if coverage < 0.5:
        warnings.append(f"the corners cover {coverage:.0%} of the sensor; add views with the plate near the "
                        "edges and corners of the image so that the distortion is measured there")
    if max(v.tilt_deg for v in used) < 15:
        warnings.append("every view faces the camera almost square-on (tilt below 15 degrees); tilted views "
                        "are needed to determine the focal length")
    rel_f = float(std[0] / K[0, 0]) if len(std) else 0.0
    if rel_f > 0.01:
        warnings.append(f"the focal length is uncertain by {rel_f:.1%} (1 sigma); add more, tilted views")
    if float(rms) > 1.0:
        warnings.append(f"the overall RMS is {rms:.2f} px; a good calibration gives well under 0.5 px")

    nd = len(dist)
    intrinsics_std = {"fx": float(std[0]), "fy": float(std[1]), "cx": float(std[2]), "cy": float(std[3]),
                      "dist": [float(v) for v in std[4:4 + nd]]}
    source = (f"calibrated by chaincal from {len(used)} images of a {plate_text(plate)} plate, "
              f"RMS {float(rms):.3f} px" + (f", flags {'|'.join(names)}" if names else ""))
    camera = {"model": "opencv", "width": int(size[0]), "height": int(size[1]),
              "K": [[float(v) for v in row] for row in K], "dist": [float(v) for v in dist],
              "source": source, "std_deviations": [float(v) for v in std[:4 + nd]]}
    return CalibrationResult(camera=camera, rms_px=float(rms), views=views, intrinsics_std=intrinsics_std,
                             coverage=float(coverage), warnings=warnings, plate=plate, flags=names)
