"""Imports of poses and cameras computed elsewhere: HALCON pose and camera-parameter files, OpenCV
FileStorage camera YAML and ROS ``camera_info`` YAML.

Cameras come back as chaincal camera spec dicts ``{model: "opencv", width, height, K, dist,
source}`` (validated with :class:`chaincal.bundle.CameraSpec`), poses as 4x4 transforms in mm.

HALCON camera models (``area_scan_division``, ``area_scan_polynomial``) describe the distortion
in the *undistortion* direction on the metric image plane; OpenCV's model distorts. The
conversion keeps the pinhole part exactly (fx = Focus/Sx, fy = Focus/Sy, cx = Cx, cy = Cy) and
fits OpenCV distortion coefficients by least squares so that OpenCV reprojects HALCON's
undistorted rays of a grid of pixels over the whole image onto those pixels; the RMS and maximum
of that reprojection residual are reported (pixels). HALCON and OpenCV both put pixel (0, 0) at
the centre of the top-left pixel, and HALCON's (Cx, Cy) are (column, row).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import cv2
import numpy as np
from pydantic import ValidationError
from scipy.optimize import least_squares

from .bundle import CameraSpec
from .errors import ChaincalError
from .halcon_pose import POSE_TYPES, pose_to_H
from .nesting import MAX_DEPTH, text_depth

__all__ = [
    "ImportFormatError",
    "read_halcon_pose",
    "HalconCamera",
    "CameraImport",
    "parse_halcon_camera",
    "halcon_to_opencv",
    "read_halcon_camera",
    "read_opencv_camera_yaml",
    "read_camera_info_yaml",
    "read_camera_file",
]


class ImportFormatError(ChaincalError):
    """An imported file is malformed, or uses a model/representation that chaincal cannot convert."""


# --------------------------------------------------------------------------------------------
# HALCON pose files
# --------------------------------------------------------------------------------------------
def _floats(tokens: list[str], n: int, what: str, file: str) -> list[float]:
    try:
        vals = [float(t) for t in tokens]
    except ValueError:
        raise ImportFormatError(f"{what}: expected {n} numbers, got {' '.join(tokens)!r}", file=file) from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ImportFormatError(f"{what}: expected {n} finite numbers, got {len(vals)}", file=file)
    return vals


def read_halcon_pose(text: str | bytes, file: str = "pose.dat") -> np.ndarray:
    """A HALCON pose file (``write_pose`` layout) as a 4x4 transform in mm.

    Every representation type ``f`` of MVTec's ``create_pose`` table is read (0-5 and 8-13:
    rotation 0 ``gba``, 2 ``abg``, 4 ``rodriguez``; +8 ``R(p-T)``; +1 ``coordinate_system``; see
    :mod:`chaincal.halcon_pose`). ``r`` angles in degrees (or the Rodriguez vector), ``t`` in
    metres. The returned ``H`` maps points as HALCON's
    ``affine_trans_point_3d(pose_to_hom_mat3d(Pose))`` does, so the file of ``XInYPose`` gives
    ``H_Y_X``.

    Raises
    ------
    ImportFormatError
        Missing ``f``, ``r`` or ``t`` line, non-numeric values, a type code not in the table.
    """
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    vals: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, *rest = line.split()
        key = key.lower()
        if key in ("f", "r", "t"):
            vals[key] = rest
    for k in ("f", "r", "t"):
        if k not in vals:
            raise ImportFormatError(f"no '{k}' line: not a HALCON pose file (write_pose layout: "
                                    "'f <type>', 'r <a> <b> <c>', 't <x> <y> <z>')", file=file)
    ftype_text = " ".join(vals["f"])
    if len(vals["f"]) != 1 or not vals["f"][0].isdigit():
        raise ImportFormatError(f"representation type {ftype_text!r} is not a whole number (HALCON codes "
                                "0-5 and 8-13)", field="f", file=file)
    ftype = int(vals["f"][0])
    r = _floats(vals["r"], 3, "rotation 'r'", file)
    t = _floats(vals["t"], 3, "translation 't'", file)
    if ftype not in POSE_TYPES:
        raise ImportFormatError(
            f"HALCON pose type {ftype} is not a create_pose code; valid codes are 0-5 and 8-13 "
            "(rotation 0 gba, 2 abg, 4 rodriguez; +8 R(p-T); +1 coordinate_system)", field="f", file=file)
    return pose_to_H(t, r, ftype)


# --------------------------------------------------------------------------------------------
# HALCON camera parameters
# --------------------------------------------------------------------------------------------
@dataclass
class HalconCamera:
    """HALCON internal camera parameters of an area-scan pinhole camera (SI units).

    Attributes
    ----------
    model : ``"area_scan_division"`` or ``"area_scan_polynomial"``.
    focus : focal length [m].
    kappa : division-model coefficient [1/m^2].
    poly : (K1 [1/m^2], K2 [1/m^4], K3 [1/m^6], P1 [1/m], P2 [1/m]) of the polynomial model.
    sx, sy : pixel pitch [m]; cx, cy : principal point [px] (column, row).
    width, height : image size [px].
    """

    model: str
    focus: float
    sx: float
    sy: float
    cx: float
    cy: float
    width: int
    height: int
    kappa: float = 0.0
    poly: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def undistort_image_plane(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """HALCON's undistortion of distorted image-plane coordinates (u, v) [m]."""
        r2 = u * u + v * v
        if self.model == "area_scan_division":
            f = 1.0 / (1.0 + self.kappa * r2)
            return u * f, v * f
        K1, K2, K3, P1, P2 = self.poly
        rad = K1 * r2 + K2 * r2**2 + K3 * r2**3
        uu = u + u * rad + P1 * (r2 + 2 * u * u) + 2 * P2 * u * v
        vv = v + v * rad + 2 * P1 * u * v + P2 * (r2 + 2 * v * v)
        return uu, vv

    def rays(self, px: np.ndarray) -> np.ndarray:
        """Undistorted normalised coordinates (N, 2) of pixels (N, 2) = (column, row)."""
        px = np.asarray(px, float).reshape(-1, 2)
        u = (px[:, 0] - self.cx) * self.sx
        v = (px[:, 1] - self.cy) * self.sy
        uu, vv = self.undistort_image_plane(u, v)
        return np.column_stack([uu, vv]) / self.focus

    def to_dict(self) -> dict:
        d = {"model": self.model, "focus_m": self.focus, "sx_m": self.sx, "sy_m": self.sy, "cx_px": self.cx,
             "cy_px": self.cy, "width": self.width, "height": self.height}
        if self.model == "area_scan_division":
            d["kappa"] = self.kappa
        else:
            d.update(dict(zip(["k1", "k2", "k3", "p1", "p2"], self.poly)))
        return d


_KEY_ALIASES = {
    "focus": "focus", "foc": "focus", "f": "focus",
    "kappa": "kappa",
    "poly1": "k1", "k1": "k1", "poly2": "k2", "k2": "k2", "poly3": "k3", "k3": "k3",
    "poly4": "p1", "p1": "p1", "poly5": "p2", "p2": "p2",
    "sx": "sx", "sy": "sy", "cx": "cx", "cy": "cy",
    "imagewidth": "width", "imgw": "width", "imageheight": "height", "imgh": "height",
}
_UNSUPPORTED_KEYS = {"tilt", "rot", "imageplanedist", "magnification", "vx", "vy", "vz"}
_MODELS = ("area_scan_division", "area_scan_polynomial")


def _model_from_tuple(text: str, file: str) -> HalconCamera | None:
    """A HALCON camera-parameter tuple ``['area_scan_division', Focus, Kappa, Sx, Sy, Cx, Cy, W, H]``."""
    m = re.search(r"['\"](area_scan_\w+|line_scan)['\"]\s*,([^\]\)]*)", text)
    if not m or "ParGroup" in text:
        return None
    model = m.group(1)
    if model not in _MODELS:
        raise ImportFormatError(f"HALCON camera model {model!r} is not supported; chaincal converts "
                                f"{' and '.join(_MODELS)}", file=file)
    nums = _floats([t for t in re.split(r"[,\s]+", m.group(2).strip()) if t], 8 if model == _MODELS[0] else 12,
                   f"{model} parameter tuple", file)
    if model == _MODELS[0]:
        f, kappa, sx, sy, cx, cy, w, h = nums
        return HalconCamera(model, f, sx, sy, cx, cy, int(w), int(h), kappa=kappa)
    f, k1, k2, k3, p1, p2, sx, sy, cx, cy, w, h = nums
    return HalconCamera(model, f, sx, sy, cx, cy, int(w), int(h), poly=(k1, k2, k3, p1, p2))


def parse_halcon_camera(text: str | bytes, file: str = "camera.dat") -> HalconCamera:
    """Parse a HALCON camera-parameter file (``write_cam_par`` layout) or parameter tuple.

    The file lists ``Name:short: value;`` entries (``Focus:foc``, ``Kappa:kappa`` or
    ``Poly1:poly1`` ... ``Poly5:poly5``, ``Sx:sx``, ``Sy:sy``, ``Cx:cx``, ``Cy:cy``,
    ``ImageWidth:imgw``, ``ImageHeight:imgh``). The model is taken from a quoted model name if
    the file has one, else from the presence of Kappa (division) or Poly1..5 (polynomial).
    Telecentric, tilt and line-scan models are refused.
    """
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    cam = _model_from_tuple(text, file)
    if cam is not None:
        return cam
    vals: dict[str, float] = {}
    model = None
    for m in re.finditer(r"^\s*([A-Za-z][\w ]*?)\s*:\s*(\w+)\s*:\s*([^;\n]*);", text, re.M):
        name, short, raw = m.group(1).strip().lower(), m.group(2).lower(), m.group(3).strip()
        q = re.match(r"['\"](\w+)['\"]", raw)
        if q:
            if q.group(1).startswith(("area_scan", "line_scan")):
                model = q.group(1)
            continue
        if name in _UNSUPPORTED_KEYS or short in _UNSUPPORTED_KEYS:
            if "magnification" in (name, short):
                model = model or "area_scan_telecentric"
            elif name in ("tilt", "rot", "imageplanedist") or short in ("tilt", "rot"):
                model = model or "area_scan_tilt"
            else:
                model = model or "line_scan"
            continue
        key = _KEY_ALIASES.get(name.replace(" ", "")) or _KEY_ALIASES.get(short)
        if key is None:
            continue
        try:
            vals[key] = float(raw)
        except ValueError:
            raise ImportFormatError(f"{m.group(1).strip()}: value {raw!r} is not a number", file=file) from None
    if model is None:
        if "kappa" in vals:
            model = "area_scan_division"
        elif any(k in vals for k in ("k1", "k2", "k3", "p1", "p2")):
            model = "area_scan_polynomial"
    if model is None:
        raise ImportFormatError("not a HALCON camera-parameter file: no Kappa nor Poly1..Poly5 entry "
                                "(expected lines like 'Kappa:kappa: -1234.5;')", file=file)
    if model not in _MODELS:
        raise ImportFormatError(f"HALCON camera model {model!r} is not supported; chaincal converts "
                                f"{' and '.join(_MODELS)} (pinhole, no tilt)", file=file)
    missing = [k for k in ("focus", "sx", "sy", "cx", "cy", "width", "height") if k not in vals]
    if missing:
        raise ImportFormatError(f"HALCON camera parameters miss {', '.join(missing)}", file=file)
    if vals["focus"] <= 0:
        raise ImportFormatError("Focus is 0: a telecentric camera cannot be converted to OpenCV's pinhole "
                                "model", file=file, field="Focus")
    if vals["sx"] <= 0 or vals["sy"] <= 0:
        raise ImportFormatError("Sx and Sy must be positive (pixel pitch in m)", file=file, field="Sx")
    return HalconCamera(model, vals["focus"], vals["sx"], vals["sy"], vals["cx"], vals["cy"],
                        int(round(vals["width"])), int(round(vals["height"])),
                        kappa=vals.get("kappa", 0.0),
                        poly=tuple(vals.get(k, 0.0) for k in ("k1", "k2", "k3", "p1", "p2")))


@dataclass
class CameraImport:
    """A camera imported from another tool.

    Attributes
    ----------
    camera : chaincal camera spec dict (``model``, ``width``, ``height``, ``K``, ``dist``, ``source``).
    source_format : ``"halcon"``, ``"opencv-yaml"`` or ``"ros-camera-info"``.
    residual_rms_px, residual_max_px : conversion residual (0 for lossless formats).
    n_samples : number of grid pixels the conversion was fitted and checked on.
    original : the original parameters (HALCON in SI units), for the report.
    notes : human-readable remarks (e.g. residual above the tolerance).
    """

    camera: dict
    source_format: str
    residual_rms_px: float = 0.0
    residual_max_px: float = 0.0
    n_samples: int = 0
    original: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"camera": self.camera, "source_format": self.source_format,
                "residual_rms_px": self.residual_rms_px, "residual_max_px": self.residual_max_px,
                "n_samples": self.n_samples, "original": self.original, "notes": list(self.notes)}


def _fit_dist(xy_u: np.ndarray, xy_d: np.ndarray, fx: float, fy: float, n: int) -> np.ndarray:
    """OpenCV coefficients (n = 5, 8 or 12) mapping undistorted (N, 2) to distorted (N, 2) normalised points."""
    x, y = xy_u[:, 0], xy_u[:, 1]
    r2 = x * x + y * y
    # linear 5-coefficient model: x_d = x (1 + k1 r2 + k2 r4 + k3 r6) + 2 p1 x y + p2 (r2 + 2 x^2)
    Ax = np.column_stack([x * r2, x * r2**2, 2 * x * y, r2 + 2 * x * x, x * r2**3]) * fx
    Ay = np.column_stack([y * r2, y * r2**2, r2 + 2 * y * y, 2 * x * y, y * r2**3]) * fy
    A = np.vstack([Ax, Ay])
    b = np.concatenate([(xy_d[:, 0] - x) * fx, (xy_d[:, 1] - y) * fy])
    c5, *_ = np.linalg.lstsq(A, b, rcond=None)
    if n == 5:
        return c5

    def model(c):
        k1, k2, p1, p2, k3, k4, k5, k6 = c[:8]
        rad = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        if n == 12:  # thin prism s1..s4
            xd = xd + c[8] * r2 + c[9] * r2**2
            yd = yd + c[10] * r2 + c[11] * r2**2
        return np.concatenate([(xd - xy_d[:, 0]) * fx, (yd - xy_d[:, 1]) * fy])

    sol = least_squares(model, np.r_[c5, np.zeros(n - 5)], method="lm", xtol=1e-15, ftol=1e-15,
                        max_nfev=20000)
    return sol.x


def halcon_to_opencv(cam: HalconCamera, n_dist: int | str = "auto", tolerance_px: float = 0.05,
                     grid: tuple[int, int] = (41, 31)) -> CameraImport:
    """Convert HALCON parameters to OpenCV's model, reporting the conversion residual.

    Parameters
    ----------
    cam : parsed HALCON parameters.
    n_dist : 5 (k1 k2 p1 p2 k3), 8 (rational), 12 (rational + thin prism) or ``"auto"``: the
        first of 5, 8, 12 whose maximum residual is within ``tolerance_px``, else the best. (HALCON's
        decentering terms act in the undistortion direction; their products with the radial terms
        have no exact OpenCV counterpart, which is the usual source of a residual.)
    tolerance_px : residual tolerance used by ``"auto"`` and for the note in the result.
    grid : pixels sampled along x and y, from edge to edge of the image (pixel centres
        -0.5 .. W-0.5 included).

    Returns
    -------
    CameraImport
        ``residual_rms_px`` / ``residual_max_px``: OpenCV reprojection (``cv2.projectPoints``)
        of HALCON's undistorted ray of each grid pixel, minus the pixel.
    """
    fx, fy = cam.focus / cam.sx, cam.focus / cam.sy
    K = np.array([[fx, 0.0, cam.cx], [0.0, fy, cam.cy], [0.0, 0.0, 1.0]])
    us = np.linspace(-0.5, cam.width - 0.5, grid[0])
    vs = np.linspace(-0.5, cam.height - 0.5, grid[1])
    U, V = np.meshgrid(us, vs)
    px = np.column_stack([U.ravel(), V.ravel()])
    xy_u = cam.rays(px)
    xy_d = np.column_stack([(px[:, 0] - cam.cx) / fx, (px[:, 1] - cam.cy) / fy])
    if cam.model == "area_scan_division" and cam.kappa == 0 or cam.model == "area_scan_polynomial" and not any(cam.poly):
        cands = [0]
    elif n_dist == "auto":
        cands = [5, 8, 12]
    elif n_dist in (5, 8, 12):
        cands = [int(n_dist)]
    else:
        raise ImportFormatError(f"n_dist must be 5, 8, 12 or 'auto', got {n_dist!r}")
    best = None
    for n in cands:
        dist = np.zeros(0) if n == 0 else _fit_dist(xy_u, xy_d, fx, fy, n)
        proj, _ = cv2.projectPoints(np.column_stack([xy_u, np.ones(len(xy_u))]), np.zeros(3), np.zeros(3), K, dist)
        err = np.linalg.norm(proj.reshape(-1, 2) - px, axis=1)
        cand = (float(np.sqrt(np.mean(err**2))), float(err.max()), dist)
        # a longer model only if it is clearly better (its extra coefficients are less well
        # determined, and a rational model can misbehave outside the sampled image)
        if best is None or cand[1] < 0.75 * best[1]:
            best = cand
        if best[1] <= tolerance_px:
            break
    rms, mx, dist = best
    notes = []
    if mx > tolerance_px:
        notes.append(f"conversion residual up to {mx:.3f} px exceeds {tolerance_px} px: OpenCV's "
                     f"{len(dist)}-coefficient model does not follow the HALCON {cam.model} model exactly")
    spec = {"model": "opencv", "width": cam.width, "height": cam.height, "K": K.tolist(),
            "dist": [float(v) for v in dist],
            "source": f"HALCON {cam.model} converted by chaincal (residual RMS {rms:.4f} px, max {mx:.4f} px)"}
    _validate_spec(spec, "HALCON camera")
    return CameraImport(spec, "halcon", rms, mx, len(px), cam.to_dict(), notes)


def read_halcon_camera(text: str | bytes, file: str = "camera.dat", n_dist: int | str = "auto",
                       tolerance_px: float = 0.05) -> CameraImport:
    """Parse a HALCON camera-parameter file and convert it (:func:`parse_halcon_camera`,
    :func:`halcon_to_opencv`)."""
    return halcon_to_opencv(parse_halcon_camera(text, file), n_dist, tolerance_px)


# --------------------------------------------------------------------------------------------
# OpenCV FileStorage and ROS camera_info
# --------------------------------------------------------------------------------------------
def _validate_spec(spec: dict, file: str) -> dict:
    try:
        return CameraSpec.model_validate(spec).model_dump()
    except ValidationError as e:
        err = e.errors()[0]
        msg = err["msg"].removeprefix("Value error, ")
        loc = ".".join(str(p) for p in err["loc"])
        raise ImportFormatError(f"camera is not a valid OpenCV camera: {msg}", field=loc or None, file=file) from None


def _std_for(std: np.ndarray, n_dist: int) -> list[float]:
    """The intrinsics' standard deviations a camera with ``n_dist`` coefficients uses: OpenCV's
    18 ``stdDeviationsIntrinsics`` cut to fx, fy, cx, cy and the model's distortion terms."""
    return [float(v) for v in std[:4 + n_dist]] if len(std) > 4 + n_dist else [float(v) for v in std]


def read_opencv_camera_yaml(text: str | bytes, file: str = "camera.yml") -> CameraImport:
    """An OpenCV FileStorage camera file (YAML, XML or JSON) as a camera spec.

    Accepts the keys of OpenCV's calibration sample (``camera_matrix``,
    ``distortion_coefficients``, ``image_width``, ``image_height``) and common variants
    (``K``/``cameraMatrix``, ``D``/``dist``/``distCoeffs``/``dist_coeffs``, ``image_size`` or
    ``width``/``height``).
    """
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    if not text.strip():
        raise ImportFormatError("file is empty", file=file)
    check_nesting(text, file)
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except cv2.error as e:
        raise ImportFormatError(f"not an OpenCV FileStorage file ({str(e).strip().splitlines()[-1]})", file=file) from None

    def node(*names):
        for n in names:
            nd = fs.getNode(n)
            if not nd.empty():
                return nd
        return None

    Kn = node("camera_matrix", "cameraMatrix", "K", "camera_intrinsics", "intrinsics")
    if Kn is None or Kn.mat() is None:
        raise ImportFormatError("no camera matrix (camera_matrix / K) found", file=file)
    K = np.asarray(Kn.mat(), float)
    if K.size != 9:
        raise ImportFormatError(f"camera matrix has {K.size} entries, expected 3x3", file=file, field="camera_matrix")
    Dn = node("distortion_coefficients", "dist_coeffs", "distCoeffs", "D", "dist", "distortion")
    dist = np.zeros(0) if Dn is None or Dn.mat() is None else np.asarray(Dn.mat(), float).reshape(-1)
    w = node("image_width", "width", "imageWidth")
    h = node("image_height", "height", "imageHeight")
    size = node("image_size", "imageSize")
    if w is not None and h is not None:
        W, H = int(w.real()), int(h.real())
    elif size is not None:
        s = size.mat()
        if s is None:
            s = [size.at(i).real() for i in range(size.size())]
        s = np.asarray(s, float).reshape(-1)
        W, H = int(s[0]), int(s[1])
    else:
        raise ImportFormatError("no image size (image_width/image_height or image_size) found", file=file)
    Sn = node("std_deviations", "std_deviations_intrinsics", "stdDeviationsIntrinsics", "std_intrinsics")
    std = None if Sn is None or Sn.mat() is None else np.asarray(Sn.mat(), float).reshape(-1)
    fs.release()
    spec = {"model": "opencv", "width": W, "height": H, "K": K.reshape(3, 3).tolist(),
            "dist": dist.tolist(), "source": f"OpenCV FileStorage {file}"}
    if std is not None:  # the calibration's own uncertainty (OpenCV's stdDeviationsIntrinsics order)
        spec["std_deviations"] = _std_for(std, len(dist))
    return CameraImport(_validate_spec(spec, file), "opencv-yaml")


def read_camera_info_yaml(text: str | bytes, file: str = "camera_info.yaml") -> CameraImport:
    """A ROS ``camera_info`` YAML file (camera_calibration_parsers layout, or a ROS 2
    ``sensor_msgs/CameraInfo`` message dump with ``width``, ``height``, ``k``, ``d``) as a camera spec.

    A ``ros2 topic echo`` dump is a stream of YAML documents, each message followed by a ``---``
    line (``--once`` writes one message and its ``---``): the first message is taken and a note
    says so (``CameraImport.notes``).

    ``distortion_model`` must be ``plumb_bob`` or ``rational_polynomial`` (``equidistant``
    fisheye cameras are refused).
    """
    import yaml  # deferred: PyYAML only for camera_info files

    check_nesting(text.decode("utf-8", errors="replace") if isinstance(text, bytes) else text, file)
    try:
        docs = list(yaml.safe_load_all(text))
    except yaml.YAMLError as e:
        raise ImportFormatError(f"not valid YAML ({e})", file=file) from None
    messages = [d for d in docs if d is not None]
    doc = messages[0] if messages else None
    if not isinstance(doc, dict):
        raise ImportFormatError("camera_info must be a YAML mapping", file=file)
    notes = []
    if len(docs) > 1:  # `ros2 topic echo` ends every message with a '---' line
        notes.append(f"{file} is a stream of {len(messages)} message{'s' if len(messages) != 1 else ''} "
                     "(ros2 topic echo layout, '---' after each); the first was taken")

    def mat(*keys):
        for k in keys:
            if k in doc and doc[k] is not None:
                v = doc[k]
                return v.get("data") if isinstance(v, dict) else v
        return None

    K = mat("camera_matrix", "k", "K")
    D = mat("distortion_coefficients", "d", "D")
    W = doc.get("image_width", doc.get("width"))
    H = doc.get("image_height", doc.get("height"))
    if K is None or W is None or H is None:
        raise ImportFormatError("camera_info needs camera_matrix (or k), image_width and image_height", file=file)
    model = str(doc.get("distortion_model", "plumb_bob") or "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial"):
        raise ImportFormatError(f"distortion_model {model!r} is not OpenCV's pinhole model; chaincal accepts "
                                "plumb_bob and rational_polynomial", file=file, field="distortion_model")
    try:
        Karr = np.asarray(K, float).reshape(3, 3)
        Darr = np.asarray(D or [], float).reshape(-1)
    except (ValueError, TypeError):
        raise ImportFormatError("camera_matrix must have 9 numbers, distortion_coefficients numbers", file=file) from None
    spec = {"model": "opencv", "width": int(W), "height": int(H), "K": Karr.tolist(), "dist": Darr.tolist(),
            "source": f"ROS camera_info {doc.get('camera_name') or file}"}
    S = mat("std_deviations", "std_deviations_intrinsics")
    if S is not None:
        try:
            spec["std_deviations"] = _std_for(np.asarray(S, float).reshape(-1), len(Darr))
        except (ValueError, TypeError):
            raise ImportFormatError("std_deviations must be numbers", file=file, field="std_deviations") from None
    return CameraImport(_validate_spec(spec, file), "ros-camera-info", notes=notes)


MAX_CAMERA_FILE_CHARS = 1_000_000


def check_nesting(text: str, file: str) -> None:
    """Refuse a camera file over 1 MB (real ones are a few KB) or nested deeper than
    :data:`chaincal.nesting.MAX_DEPTH` before a recursive parser sees it."""
    if len(text) > MAX_CAMERA_FILE_CHARS:
        raise ImportFormatError(f"the file has {len(text)} characters; a camera file has a few thousand "
                                f"(at most {MAX_CAMERA_FILE_CHARS} are read)", file=file)
    depth = text_depth(text)
    if depth > MAX_DEPTH:
        raise ImportFormatError(f"the file nests more than {MAX_DEPTH} levels (at least {depth}); a camera "
                                "file nests 3, export it again from the calibration tool", file=file)


def read_camera_file(data: str | bytes, filename: str = "camera") -> CameraImport:
    """Import a camera from any supported file, dispatching on its content.

    HALCON (``ParGroup`` / ``Focus:foc`` / parameter tuple), OpenCV FileStorage
    (``%YAML:1.0``, ``%YAML 1.2``, ``<opencv_storage>``, ``!!opencv-matrix``) or ROS camera_info.
    """
    text = data.decode("utf-8", errors="replace") if isinstance(data, bytes) else data
    head = text.lstrip()[:4000]
    if "ParGroup" in head or re.search(r"^\s*Focus\s*:", head, re.M) or re.search(r"['\"]area_scan_", head):
        return read_halcon_camera(text, filename)
    if head.startswith("%YAML") or "opencv-matrix" in head or "<opencv_storage>" in head:
        return read_opencv_camera_yaml(text, filename)
    return read_camera_info_yaml(text, filename)
