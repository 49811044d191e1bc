"""Downloads of a calibration: transforms, camera intrinsics and evaluation metrics in other formats.

Every function is pure: it takes a ``chaincal-result/1`` dict (and, for intrinsics, a camera spec
of the bundle) and returns an :class:`Export` (text, suggested file name, media type). The
service serves ``Export.content`` with ``Export.media_type`` and
``Content-Disposition: attachment; filename=<Export.filename>``.

Frames and units (see ``docs/conventions.md`` and ``docs/results.md``):

- ``H_ccs_rcs`` maps points of the robot frame RCS into the camera frame CCS; ``H_rcs_ccs`` is
  its inverse (the pose of the camera on the robot).
- chaincal files are in millimetres; ROS, URDF and HALCON poses are in metres (converted here).
- ROS/URDF: the **parent** frame is the robot (``base_link`` = RCS), the **child** frame is the
  camera optical frame (CCS, OpenCV/REP 103 optical convention: x right, y down, z forward), so
  the published transform is ``H_rcs_ccs`` (the child's pose in the parent).
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import shlex
import unicodedata
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from .errors import ChaincalError
from .geometry import inv_H, is_rigid
from .halcon_pose import H_to_pose, HalconPoseError, pose_type_name

__all__ = [
    "Export",
    "ExportError",
    "transforms_opencv_yaml",
    "ros2_static_transform_command",
    "urdf_robot",
    "urdf_joint",
    "solution_info",
    "halcon_pose",
    "halcon_pose_text",
    "camera_opencv_yaml",
    "camera_info_yaml",
    "metrics_csv",
    "metrics_summary_csv",
    "result_json",
    "all_exports",
]


class ExportError(ChaincalError):
    """A result or camera cannot be written in the requested format (missing block, unsupported model)."""


@dataclass(frozen=True)
class Export:
    """One downloadable file.

    Attributes
    ----------
    content : str
        The file's text (UTF-8).
    filename : str
        Suggested file name (no directory).
    media_type : str
        MIME type for the HTTP response.
    """

    content: str
    filename: str
    media_type: str = "text/plain"

    def to_bytes(self) -> bytes:
        return self.content.encode("utf-8")


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
#: longest file-name stem of a download [UTF-8 bytes]: with its suffix the name stays well under
#: the 255 bytes a Linux file name may have (a 200-character name of accented letters is 400)
MAX_STEM_BYTES = 120


def cap_bytes(text: str, limit: int) -> str:
    """``text`` cut to at most ``limit`` UTF-8 bytes, at a character boundary."""
    return text.encode("utf-8")[:limit].decode("utf-8", "ignore")


def file_slug(name: str | None, default: str = "calibration") -> str:
    s = "".join(c if c.isalnum() or c in "-_." else "_" for c in (name or default)).strip("_.")
    return cap_bytes(s, MAX_STEM_BYTES).strip("_.") or default


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")
#: characters XML 1.0 does not allow anywhere (section 2.2), not even escaped: surrogates,
#: U+FFFE and U+FFFF; an expat-based parser refuses the whole file
_NOT_XML = re.compile("[\ud800-\udfff\ufffe\uffff]")
_FRAME = re.compile(r"[A-Za-z_][A-Za-z0-9_/]*")


def _one_line(text: Any, limit: int = 200) -> str:
    """User text (a session name) made safe for a comment line: control characters (newline,
    carriage return, tab, NUL, ...), the Unicode line separators and the characters XML does not
    allow (U+FFFE, U+FFFF, surrogates) become spaces; cut at ``limit``."""
    s = unicodedata.normalize("NFC", str(text or ""))
    s = _NOT_XML.sub(" ", _CONTROL.sub(" ", s)).strip()
    return s[:limit] + ("..." if len(s) > limit else "")


def _xml_comment_text(text: Any) -> str:
    """User text for inside ``<!-- ... -->``: one line, no ``--`` (which would end or break the
    comment, XML 1.0 section 2.5) and not ending in ``-``."""
    s = _one_line(text, limit=4000)
    while "--" in s:
        s = s.replace("--", "- -")
    return s + " " if s.endswith("-") else s


_CSV_FORMULA = ("=", "+", "-", "@", "\t", "\r")


def _csv_text(value: Any) -> Any:
    """A user-text CSV cell safe from formula injection (OWASP "CSV injection"): a cell starting
    with ``= + - @``, tab or carriage return gets a leading ``'`` so spreadsheets show it as text.
    Control characters (newline, carriage return, tab) inside the text become spaces, so a cell
    stays one cell on one line. Numbers are left alone."""
    if not isinstance(value, str):
        return value
    lead = "'" if value.startswith(_CSV_FORMULA) else ""
    return lead + _CONTROL.sub(" ", value)


def _frame_name(value: str, field: str) -> str:
    """A ROS frame / URDF link name: letters, digits, ``_`` and ``/``, starting with a letter or ``_``."""
    if not isinstance(value, str) or len(value) > 200 or not _FRAME.fullmatch(value):
        raise ExportError(f"{field} must be a ROS frame name (letters, digits, '_' and '/', starting with a "
                          f"letter or '_'), got {value!r}", field=field)
    return value


class _TextFields:
    """User text (names) for an OpenCV FileStorage YAML file, written so that OpenCV and YAML
    parsers (PyYAML) both read back the same text.

    FileStorage writes a string unchanged when it starts and ends with the same quote (``"a"b"``
    then breaks the file) and escapes an apostrophe as ``\\'``, which is no YAML escape. Each
    text is written through FileStorage as a placeholder, which :meth:`finish` replaces by a YAML
    double-quoted scalar escaping only ``\\`` and ``"`` (both parsers read those two escapes
    alike; control characters were made spaces by :func:`_one_line`).
    """

    def __init__(self, fs):
        self.fs = fs
        self.texts: dict[str, str] = {}

    def write(self, key: str, text: str) -> None:
        mark = f"chaincalTextField{len(self.texts)}x"
        self.texts[mark] = '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
        self.fs.write(key, mark)

    def finish(self) -> str:
        out = self.fs.releaseAndGetString()
        for mark, quoted in self.texts.items():
            out = out.replace(f": {mark}\n", f": {quoted}\n", 1)
        return out


def _sigma3(sg) -> dict | None:
    ok = (isinstance(sg, Mapping)
          and all(len(sg.get(k) or []) == 3 for k in ("translation_mm", "rotation_deg")))
    return {k: [float(v) for v in sg[k]] for k in ("translation_mm", "rotation_deg")} if ok else None


def solution_info(result: Mapping[str, Any]) -> dict:
    """Which solution a result's top-level transform is (the result-format contract of docs/formats.md).

    Returns ``{"solution": "adjusted" | "sequential", "solution_reason": str | None,
    "solution_sigma": {"translation_mm": [3], "rotation_deg": [3]} | None}`` (H_ccs_rcs, CCS
    axes), ``"sigma_rcs"`` (the same for H_rcs_ccs along the RCS axes, or None), ``"terms"`` (what
    the sigma includes), ``"includes_systematic"``, ``"defaults_used"`` and ``"k"`` (coverage
    factor of the expanded uncertainty); results written before the contract default to
    ``"sequential"`` and no sigma.
    """
    sol = result.get("solution") or "sequential"
    sigma = result.get("solution_sigma")
    sg = _sigma3(sigma)
    extra = sigma if isinstance(sigma, Mapping) and sg else {}
    return {"solution": str(sol), "solution_reason": result.get("solution_reason"), "solution_sigma": sg,
            "sigma_rcs": _sigma3(extra.get("H_rcs_ccs")), "terms": [str(t) for t in extra.get("terms") or []],
            "includes_systematic": bool(extra.get("includes_systematic")),
            "defaults_used": [str(t) for t in extra.get("defaults_used") or []],
            "k": float(extra.get("coverage_factor") or 2.0)}


def _fmt3(v: Sequence[float]) -> str:
    return " ".join(f"{x:.3g}" for x in v)


def sigma_lines(result: Mapping[str, Any], which: str = "H_ccs_rcs") -> list[str]:
    """Comment lines with the sigma of the transform a file holds, along the axes its numbers are
    in (``which`` "H_ccs_rcs": CCS axes; "H_rcs_ccs": RCS / base_link axes), the expanded
    uncertainty (k = 2) and the terms the sigma includes (no user text)."""
    info = solution_info(result)
    sg = info["solution_sigma"] if which == "H_ccs_rcs" else info["sigma_rcs"]
    axes = "CCS (camera) axes" if which == "H_ccs_rcs" else "RCS (robot, base_link) axes"
    if sg is None:
        if info["solution_sigma"] is not None:
            return [f"1-sigma of {which} along the {axes}: not in this result (older result: only the CCS-axis "
                    "sigma of H_ccs_rcs is known: translation x y z = "
                    f"{_fmt3(info['solution_sigma']['translation_mm'])} mm, rotation x y z = "
                    f"{_fmt3(info['solution_sigma']['rotation_deg'])} deg)"]
        return [f"1-sigma of {which}: unknown (no adjustment covariance in the result)"]
    k = info["k"]
    lines = [f"1-sigma of {which} along the {axes}: translation x y z = {_fmt3(sg['translation_mm'])} mm, "
             f"rotation about x y z = {_fmt3(sg['rotation_deg'])} deg",
             f"expanded uncertainty (k = {k:g}, about 95 %): translation x y z = "
             f"{_fmt3([k * v for v in sg['translation_mm']])} mm, rotation about x y z = "
             f"{_fmt3([k * v for v in sg['rotation_deg']])} deg"]
    sys_terms = [t.removeprefix("systematic: ") for t in info["terms"] if t.startswith("systematic")]
    if info["includes_systematic"] and sys_terms:
        lines.append("the sigma includes the random measurement noise and the systematic terms: "
                     + ", ".join(sys_terms))
    else:
        lines.append("the sigma covers the random measurement noise only (no systematic terms)")
    if info["defaults_used"]:
        lines.append("documented defaults used for: " + ", ".join(info["defaults_used"]))
    return lines


def _solution_lines(result: Mapping[str, Any], which: str = "H_ccs_rcs") -> list[str]:
    """Comment lines naming the solution and the sigma of ``which`` (no user text)."""
    info = solution_info(result)
    return [f"solution: {info['solution']} (H_ccs_rcs of the "
            f"{'joint adjustment' if info['solution'] == 'adjusted' else 'sequential chain, as in the paper'})",
            *sigma_lines(result, which)]


def _H(result: Mapping[str, Any], key: str = "H_ccs_rcs") -> np.ndarray:
    if key not in ("H_ccs_rcs", "H_rcs_ccs"):
        raise ExportError(f"unknown transform {key!r}; use 'H_ccs_rcs' or 'H_rcs_ccs'", field=key)
    if "H_ccs_rcs" not in result:
        raise ExportError("the result has no H_ccs_rcs (is it a chaincal-result/1 document?)",
                          field="H_ccs_rcs")
    H = np.asarray(result["H_ccs_rcs"], float)
    if H.shape != (4, 4) or not is_rigid(H, 1e-6):
        raise ExportError("H_ccs_rcs is not a 4x4 rigid transform", field="H_ccs_rcs")
    return H if key == "H_ccs_rcs" else inv_H(H)


def _num(x: float) -> str:
    """Shortest round-tripping text of a float (``repr``), ``-0`` written as ``0``."""
    x = float(x)
    if x == 0.0:
        return "0"
    return repr(x)


def _camera_arrays(camera: Any) -> tuple[np.ndarray, np.ndarray, int, int]:
    if hasattr(camera, "model_dump"):
        camera = camera.model_dump()
    elif hasattr(camera, "to_dict"):
        camera = camera.to_dict()
    try:
        K = np.asarray(camera["K"], float).reshape(3, 3)
        dist = np.asarray(camera.get("dist", []) or [], float).reshape(-1)
        w, h = int(camera["width"]), int(camera["height"])
    except (KeyError, TypeError, ValueError) as e:
        raise ExportError(f"camera spec needs K (3x3), dist, width, height ({e})", field="cameras") from None
    return K, dist, w, h


# --------------------------------------------------------------------------------------------
# transforms
# --------------------------------------------------------------------------------------------
def transforms_opencv_yaml(result: Mapping[str, Any]) -> Export:
    """``H_ccs_rcs`` and ``H_rcs_ccs`` (4x4, mm) as an OpenCV FileStorage YAML file.

    Read back with ``cv2.FileStorage(path, cv2.FILE_STORAGE_READ).getNode("H_ccs_rcs").mat()``.
    Also holds ``units`` (``"mm"``), ``convention`` (``"p_a = H_a_b @ p_b"``), ``solution``
    (``"adjusted"`` or ``"sequential"``) and, when known, ``solution_sigma_translation_mm`` and
    ``solution_sigma_rotation_deg`` (1x3, per axis of ``H_ccs_rcs``, CCS axes) and
    ``solution_sigma_rcs_translation_mm`` / ``_rotation_deg`` (``H_rcs_ccs``, RCS axes).
    """
    H = _H(result)
    info = solution_info(result)
    fs = cv2.FileStorage("transforms.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
                         | cv2.FILE_STORAGE_FORMAT_YAML)
    fs.writeComment("chaincal camera-to-robot calibration; H_a_b maps points of frame b into frame a")
    fs.writeComment("rcs = robot (base_link), ccs = robot camera (OpenCV optical frame); lengths in mm")
    for line in _solution_lines(result) + sigma_lines(result, "H_rcs_ccs"):
        fs.writeComment(line)
    texts = _TextFields(fs)
    texts.write("name", _one_line(result.get("name")))
    fs.write("units", "mm")
    fs.write("convention", "p_a = H_a_b @ p_b")
    fs.write("solution", info["solution"])
    if info["solution_sigma"]:
        fs.write("solution_sigma_translation_mm", np.array([info["solution_sigma"]["translation_mm"]]))
        fs.write("solution_sigma_rotation_deg", np.array([info["solution_sigma"]["rotation_deg"]]))
    if info["sigma_rcs"]:  # the camera pose in the robot frame, along the RCS axes
        fs.write("solution_sigma_rcs_translation_mm", np.array([info["sigma_rcs"]["translation_mm"]]))
        fs.write("solution_sigma_rcs_rotation_deg", np.array([info["sigma_rcs"]["rotation_deg"]]))
    fs.write("H_ccs_rcs", H)
    fs.write("H_rcs_ccs", inv_H(H))
    text = texts.finish()
    return Export(text, f"{file_slug(result.get('name'))}_transforms.yml", "application/x-yaml")


def _xyz_quat_m(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = Rotation.from_matrix(H[:3, :3]).as_quat()  # x y z w
    if q[3] < 0:
        q = -q
    return H[:3, 3] / 1000.0, q


def ros2_static_transform_command(result: Mapping[str, Any], parent_frame: str = "base_link",
                                  child_frame: str = "camera_optical_frame") -> Export:
    """ROS 2 ``static_transform_publisher`` command publishing the camera on the robot.

    Parent frame ``parent_frame`` is the robot frame RCS, child frame ``child_frame`` is the
    camera optical frame CCS; the published transform is ``H_rcs_ccs`` (translation in metres,
    quaternion x y z w), new-style arguments (ROS 2 Humble and later). The session name appears
    only in a comment, on one line (control characters replaced), and frame names must be ROS
    names (and are shell-quoted), so no user text can run a command.
    """
    parent_frame = _frame_name(parent_frame, "parent_frame")
    child_frame = _frame_name(child_frame, "child_frame")
    t, q = _xyz_quat_m(_H(result, "H_rcs_ccs"))
    cmd = (
        "ros2 run tf2_ros static_transform_publisher "
        f"--x {_num(t[0])} --y {_num(t[1])} --z {_num(t[2])} "
        f"--qx {_num(q[0])} --qy {_num(q[1])} --qz {_num(q[2])} --qw {_num(q[3])} "
        f"--frame-id {shlex.quote(parent_frame)} --child-frame-id {shlex.quote(child_frame)}"
    )
    comments = [
        f"chaincal calibration {_one_line(result.get('name'))}",
        f"parent frame: {parent_frame} (robot, RCS); child frame: {child_frame} (camera optical",
        "frame, CCS: x right, y down, z forward). Transform = pose of the camera in the robot frame",
        "(H_rcs_ccs), translation in metres, rotation as quaternion x y z w.",
        *_solution_lines(result, "H_rcs_ccs"),
    ]
    text = "#!/bin/sh\n" + "".join(f"# {c}\n" for c in comments) + f"{cmd}\n"
    return Export(text, f"{file_slug(result.get('name'))}_static_tf.sh", "text/x-shellscript")


def _urdf_origin(result: Mapping[str, Any]) -> dict:
    H = _H(result, "H_rcs_ccs")
    t = H[:3, 3] / 1000.0
    yaw, pitch, roll = Rotation.from_matrix(H[:3, :3]).as_euler("ZYX")
    return {"xyz": f"{_num(t[0])} {_num(t[1])} {_num(t[2])}", "rpy": f"{_num(roll)} {_num(pitch)} {_num(yaw)}"}


def _urdf_joint_element(result, parent_link, child_link, joint_name) -> ET.Element:
    parent_link = _frame_name(parent_link, "parent_frame")
    child_link = _frame_name(child_link, "child_frame")
    joint = ET.Element("joint", name=joint_name or f"{parent_link}_to_{child_link}", type="fixed")
    ET.SubElement(joint, "parent", link=parent_link)
    ET.SubElement(joint, "child", link=child_link)
    ET.SubElement(joint, "origin", _urdf_origin(result))
    return joint


def _urdf_comment(result: Mapping[str, Any]) -> str:
    lines = [f"chaincal calibration {_one_line(result.get('name'))}: pose of the camera optical frame "
             "(child, CCS) in the robot frame (parent, RCS); xyz in m, rpy in rad (R = Rz(y) Ry(p) Rx(r))",
             *_solution_lines(result, "H_rcs_ccs")]
    return "".join(f"<!-- {_xml_comment_text(line)} -->\n" for line in lines)


def urdf_robot(result: Mapping[str, Any], parent_link: str = "base_link",
               child_link: str = "camera_optical_frame", joint_name: str | None = None,
               robot_name: str = "chaincal_camera_calibration") -> Export:
    """A complete URDF ``<robot>``: links ``parent_link`` (RCS) and ``child_link`` (CCS) and the fixed
    joint between them, accepted by urdfdom's ``check_urdf`` and ``yourdfpy``.

    ``<origin xyz rpy>`` is ``H_rcs_ccs``: xyz in metres, rpy in radians with
    R = Rz(yaw) Ry(pitch) Rx(roll) (URDF fixed-axis roll, pitch, yaw). The session name appears only
    in an XML comment, with ``--`` broken up, so it cannot end the comment.
    """
    robot = ET.Element("robot", name=_frame_name(robot_name, "robot_name"))
    joint = _urdf_joint_element(result, parent_link, child_link, joint_name)
    ET.SubElement(robot, "link", name=joint.find("parent").get("link"))
    ET.SubElement(robot, "link", name=joint.find("child").get("link"))
    robot.append(joint)
    ET.indent(robot)
    text = '<?xml version="1.0"?>\n' + _urdf_comment(result) + ET.tostring(robot, encoding="unicode") + "\n"
    return Export(text, f"{file_slug(result.get('name'))}_camera.urdf", "application/xml")


def urdf_joint(result: Mapping[str, Any], parent_link: str = "base_link",
               child_link: str = "camera_optical_frame", joint_name: str | None = None) -> Export:
    """A URDF ``<joint type="fixed">`` **snippet** to paste into an existing robot description (the
    parent link must exist there; for a file that tools read alone, use :func:`urdf_robot`)."""
    joint = _urdf_joint_element(result, parent_link, child_link, joint_name)
    ET.indent(joint)
    text = ("<!-- snippet for pasting into a <robot>; not a URDF file on its own -->\n"
            + _urdf_comment(result) + ET.tostring(joint, encoding="unicode") + "\n")
    return Export(text, f"{file_slug(result.get('name'))}_camera_joint_snippet.xml", "application/xml")


def halcon_pose_text(H: np.ndarray, pose_type: int = 0, comments: Sequence[str] = ()) -> str:
    """A 4x4 transform (mm) as a HALCON pose file in ``write_pose`` layout.

    ``pose_type`` is a ``create_pose`` code (0-5, 8-13, see :mod:`chaincal.halcon_pose`); the
    default 0 is ``Rp+T, gba, point``: ``r`` are the angles a, b, c in degrees with
    R = Rx(a) Ry(b) Rz(c). ``t`` is the translation in metres. The HALCON pose ``XInYPose`` of
    frame X in frame Y is ``H_Y_X`` (it maps X coordinates into Y). ``comments`` (no user text)
    are written as ``#`` lines after HALCON's header.
    """
    H = np.asarray(H, float)
    if H.shape != (4, 4) or not is_rigid(H, 1e-6):
        raise ExportError("a HALCON pose needs a 4x4 rigid transform")
    try:
        t, r = H_to_pose(H, pose_type)
    except HalconPoseError as e:
        raise ExportError(e.message, field="pose_type") from None
    comments = [*comments, f"representation type {int(pose_type)}: {pose_type_name(pose_type)}"]
    head = "".join(f"# {_one_line(c)}\n" for c in comments)
    return (
        "# 3D POSE PARAMETERS: rotation and translation\n"
        + head +
        "\n"
        "# Used representation type:\n"
        f"f {int(pose_type)}\n"
        "\n"
        "# Rotation angles [deg] or Rodriguez vector:\n"
        f"r {_num(r[0])} {_num(r[1])} {_num(r[2])}\n"
        "\n"
        "# Translation vector (x y z [m]):\n"
        f"t {_num(t[0])} {_num(t[1])} {_num(t[2])}\n"
        "\n"
    )


def halcon_pose(result: Mapping[str, Any], which: str = "H_ccs_rcs", pose_type: int = 0) -> Export:
    """HALCON pose file (``.dat``) of ``H_ccs_rcs`` (the robot base in the camera, HALCON
    ``BaseInCamPose``) or ``H_rcs_ccs`` (``CamInBasePose``), of type ``pose_type`` (default 0)."""
    H = _H(result, which)
    halcon_name = "BaseInCamPose" if which == "H_ccs_rcs" else "CamInBasePose"
    text = halcon_pose_text(H, pose_type, [f"chaincal {halcon_name} ({which}, mm in chaincal, m here)",
                                           *_solution_lines(result, which)])
    return Export(text, f"{file_slug(result.get('name'))}_{halcon_name}.dat", "text/plain")


# --------------------------------------------------------------------------------------------
# camera intrinsics
# --------------------------------------------------------------------------------------------
def camera_opencv_yaml(camera: Any, name: str = "camera") -> Export:
    """Camera intrinsics as OpenCV FileStorage YAML (keys of OpenCV's calibration sample).

    Keys: ``camera_name``, ``image_width``, ``image_height``, ``camera_matrix`` (3x3),
    ``distortion_coefficients`` (1xN, OpenCV order). Pixels in OpenCV's convention.
    """
    K, dist, w, h = _camera_arrays(camera)
    fs = cv2.FileStorage("camera.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
                         | cv2.FILE_STORAGE_FORMAT_YAML)
    fs.writeComment("chaincal camera intrinsics (OpenCV pinhole model, pixel (0,0) = centre of the top-left pixel)")
    texts = _TextFields(fs)
    texts.write("camera_name", _one_line(name))
    fs.write("image_width", int(w))
    fs.write("image_height", int(h))
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", dist.reshape(1, -1) if len(dist) else np.zeros((1, 0)))
    return Export(texts.finish(), f"{file_slug(name, 'camera')}_opencv.yml", "application/x-yaml")


def camera_info_yaml(camera: Any, name: str = "camera") -> Export:
    """Camera intrinsics as a ROS ``camera_info`` YAML file (camera_calibration_parsers layout).

    ``distortion_model`` is ``plumb_bob`` (k1 k2 p1 p2 k3; 0 or 4 coefficients are padded with
    zeros) or ``rational_polynomial`` (8 coefficients). OpenCV models with thin-prism or tilt
    terms (12, 14 coefficients) have no ROS equivalent and raise :class:`ExportError`.
    ``rectification_matrix`` is the identity and ``projection_matrix`` = [K | 0] (monocular).
    """
    import yaml  # deferred: PyYAML only for the YAML exports

    K, dist, w, h = _camera_arrays(camera)
    n = len(dist)
    if n in (0, 4, 5):
        d = np.zeros(5)
        d[:n] = dist
        model = "plumb_bob"
    elif n == 8:
        d, model = dist, "rational_polynomial"
    else:
        raise ExportError(f"a camera with {n} distortion coefficients (thin prism / tilt terms) has no "
                          "ROS camera_info equivalent; ROS supports plumb_bob (5) and rational_polynomial (8)",
                          field="dist")
    P = np.zeros((3, 4))
    P[:, :3] = K
    doc = {
        "image_width": int(w),
        "image_height": int(h),
        "camera_name": name,
        "camera_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in K.ravel()]},
        "distortion_model": model,
        "distortion_coefficients": {"rows": 1, "cols": int(len(d)), "data": [float(v) for v in d]},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in np.eye(3).ravel()]},
        "projection_matrix": {"rows": 3, "cols": 4, "data": [float(v) for v in P.ravel()]},
    }
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    return Export(text, f"{file_slug(name, 'camera')}_camera_info.yaml", "application/x-yaml")


# --------------------------------------------------------------------------------------------
# evaluation metrics
# --------------------------------------------------------------------------------------------
PAIR_COLUMNS = ["calibration", "shot", "e_perp_mm", "e_px", "dx_px", "dy_px", "projected_x_px",
                "projected_y_px", "point_x_px", "point_y_px", "depth_mm"]


def _pairs(source: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> list[dict]:
    """Evaluation pairs of a result (``evaluation.shots``), an evaluate/accuracy output (``pairs``)
    or a list of pairs."""
    if isinstance(source, Mapping):
        if "pairs" in source:
            return [dict(p) for p in source["pairs"]]
        ev = source.get("evaluation")
        if not ev or not ev.get("shots"):
            raise ExportError("the result has no evaluation shots", field="evaluation")
        name = source.get("name") or "result"
        return [{"calibration": name, **s} for s in ev["shots"]]
    return [dict(p) for p in source]


def metrics_csv(source: Mapping[str, Any] | Sequence[Mapping[str, Any]],
                filename: str | None = None) -> Export:
    """Per-shot evaluation metrics as CSV, one row per (calibration, shot).

    Columns: ``calibration, shot, e_perp_mm, e_px, dx_px, dy_px`` (``delta_px`` = projected -
    measured, x = column, y = row), ``projected_x_px, projected_y_px, point_x_px, point_y_px,
    depth_mm``. ``source`` is a result, an ``accuracy``/``evaluate`` output, or a list of pairs.
    Text cells (calibration and shot names) that a spreadsheet would run as a formula are
    prefixed with ``'`` (see :func:`_csv_text`).
    """
    pairs = _pairs(source)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(PAIR_COLUMNS)
    for p in pairs:
        dx, dy = (p.get("delta_px") or [math.nan, math.nan])[:2]
        px, py = (p.get("projected_px") or [math.nan, math.nan])[:2]
        mx, my = (p.get("point_px") or [math.nan, math.nan])[:2]
        w.writerow([_csv_text(p.get("calibration", "")), _csv_text(p.get("shot", "")), _num(p["e_perp_mm"]),
                    _num(p["e_px"]),
                    _num(dx), _num(dy), _num(px), _num(py), _num(mx), _num(my),
                    _num(p.get("depth_mm", math.nan))])
    name = filename or (f"{file_slug(source.get('name'))}_metrics.csv" if isinstance(source, Mapping)
                        and source.get("name") else "evaluation_metrics.csv")
    return Export(buf.getvalue(), name, "text/csv")


SUMMARY_COLUMNS = ["group", "metric", "unit", "n", "mean", "rms", "max", "median", "n_within_10mm",
                   "percent_within_10mm"]


def metrics_summary_csv(summaries: Mapping[str, Mapping[str, Any]] | Mapping[str, Any],
                        filename: str = "evaluation_summary.csv") -> Export:
    """Summary of the evaluation as CSV: one row per (group, metric) with mean, RMS, max, median.

    ``summaries`` is either one ``summary`` block (``pipeline.accuracy_summary``; a result's
    ``evaluation.summary``; group name ``all``) or a mapping group name -> summary block.
    """
    if "e_perp_mm" in summaries:
        summaries = {"all": summaries}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_COLUMNS)
    for g, s in summaries.items():
        for metric, unit in (("e_perp_mm", "mm"), ("e_px", "px")):
            st = s[metric]
            w.writerow([_csv_text(g), metric, unit, st.get("n", s.get("n")),
                        *(_num(st[k]) if st.get(k) is not None else "" for k in ("mean", "rms", "max", "median")),
                        s.get("n_within_10mm", ""),
                        _num(s["percent_within_10mm"]) if s.get("percent_within_10mm") is not None else ""])
    return Export(buf.getvalue(), filename, "text/csv")


def result_json(result: Mapping[str, Any]) -> Export:
    """The result document itself (``chaincal-result/1``), pretty-printed."""
    return Export(json.dumps(result, indent=2, allow_nan=False), f"{file_slug(result.get('name'))}_result.json",
                  "application/json")


def all_exports(result: Mapping[str, Any], cameras: Mapping[str, Any] | None = None,
                parent_frame: str = "base_link", child_frame: str = "camera_optical_frame",
                skipped: list[str] | None = None) -> list[Export]:
    """Every download of a result: JSON, transforms (OpenCV, ROS 2, URDF robot and snippet, HALCON
    x2), the intrinsics of each camera (OpenCV YAML and ROS camera_info, where representable) and
    metrics CSVs. Files that cannot be written (camera_info of a 12/14-coefficient camera, metrics
    without an evaluation) are left out; why is appended to ``skipped`` when given."""
    skipped = skipped if skipped is not None else []
    out = [result_json(result), transforms_opencv_yaml(result),
           ros2_static_transform_command(result, parent_frame, child_frame),
           urdf_robot(result, parent_frame, child_frame), urdf_joint(result, parent_frame, child_frame),
           halcon_pose(result, "H_ccs_rcs"), halcon_pose(result, "H_rcs_ccs")]
    for name, cam in (cameras or {}).items():
        out.append(camera_opencv_yaml(cam, name))
        try:
            out.append(camera_info_yaml(cam, name))
        except ExportError as e:
            skipped.append(f"no camera_info for camera {name!r}: {e.message}")
    ev = result.get("evaluation")
    if ev and ev.get("shots"):
        out.append(metrics_csv(result))
        out.append(metrics_summary_csv(ev["summary"], f"{file_slug(result.get('name'))}_summary.csv"))
    else:
        skipped.append("no metrics CSV: the result has no evaluation (no reference point and shots)")
    return out


def scene_page(bundle, result: Mapping[str, Any], images=None) -> Export:
    """The session's 3D view as a self-contained HTML page (:func:`chaincal.scene3d.scene_html`;
    needs the bundle the result was computed from, and viser)."""
    from .scene3d import scene_html  # deferred: the 3D scene (scene3d) loads on the first scene page; the service starts without it

    return Export(scene_html(bundle, result, images), f"{file_slug(result.get('name'))}_scene.html",
                  "text/html; charset=utf-8")
