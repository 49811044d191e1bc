"""Exports and imports round-trip through their import or a reference reader."""

from __future__ import annotations

import csv
import io
import math
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from chaincal import exports, imports
from chaincal.conventions import pose_conventions
from chaincal.geometry import inv_H, make_H
from support.exports import (ABC, DIVISION_DAT, EVIL_CSV, EVIL_SHELL, EVIL_XML, Rx, Ry, Rz, expected_pose,
                             pose_file, run_static_tf_script)


# camera looking forward along RCS x, slightly down; a realistic mount
H_RCS_CCS = make_H(np.column_stack([[0.05, -0.998, 0.03], [-0.06, -0.033, -0.997], [0.997, 0.048, -0.061]]),
                   [312.5, -41.25, 887.0])
U, _, Vt = np.linalg.svd(H_RCS_CCS[:3, :3])
H_RCS_CCS[:3, :3] = U @ Vt
H_CCS_RCS = inv_H(H_RCS_CCS)

CAMERA = {"model": "opencv", "width": 2664, "height": 2304,
          "K": [[2189.8, 0.0, 1334.6], [0.0, 2189.8, 1149.45], [0.0, 0.0, 1.0]],
          "dist": [-0.08, 0.1, 0.0004, -0.0003, -0.02]}


@pytest.fixture
def result() -> dict:
    shots = [{"shot": k, "e_perp_mm": 3.0 + k, "e_px": 2.0 * k + 0.5, "delta_px": [k + 0.25, -k],
              "projected_px": [1000.0 + k, 900.0], "point_px": [1000.0 - 0.25, 900.0 + k],
              "p_ccs_mm": [10.0, 20.0, 3000.0], "depth_mm": 3000.0} for k in range(3)]
    from chaincal.pipeline import accuracy_summary

    return {"format": "chaincal-result/1", "name": "Scene A / run 1",
            "H_ccs_rcs": H_CCS_RCS.tolist(), "H_rcs_ccs": H_RCS_CCS.tolist(),
            "conventions": pose_conventions(H_CCS_RCS),
            "evaluation": {"reference_point_tcs": [1, 2, 3], "shots": shots,
                           "summary": accuracy_summary([s["e_perp_mm"] for s in shots],
                                                       [s["e_px"] for s in shots])}}


def test_transforms_opencv_filestorage_roundtrip(result):
    ex = exports.transforms_opencv_yaml(result)
    assert ex.filename.endswith(".yml") and "/" not in ex.filename
    fs = cv2.FileStorage(ex.content, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    np.testing.assert_allclose(fs.getNode("H_ccs_rcs").mat(), H_CCS_RCS, atol=1e-12)
    np.testing.assert_allclose(fs.getNode("H_rcs_ccs").mat(), H_RCS_CCS, atol=1e-12)
    assert fs.getNode("units").string() == "mm"


def test_ros2_static_transform_command(result):
    ex = exports.ros2_static_transform_command(result)
    line = [l for l in ex.content.splitlines() if l.startswith("ros2 run")][0]
    tok = line.split()
    args = {tok[i][2:]: tok[i + 1] for i in range(len(tok)) if tok[i].startswith("--")}
    assert args["frame-id"] == "base_link" and args["child-frame-id"] == "camera_optical_frame"
    t = np.array([float(args[k]) for k in ("x", "y", "z")])
    q = np.array([float(args[k]) for k in ("qx", "qy", "qz", "qw")])
    np.testing.assert_allclose(t * 1000.0, H_RCS_CCS[:3, 3], atol=1e-9)  # metres, child in parent
    from scipy.spatial.transform import Rotation
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), H_RCS_CCS[:3, :3], atol=1e-12)
    assert "parent frame: base_link" in ex.content


def _urdf_origin_check(origin):
    xyz = np.array(origin.get("xyz").split(), float)
    roll, pitch, yaw = np.array(origin.get("rpy").split(), float)
    R = Rz(math.degrees(yaw)) @ Ry(math.degrees(pitch)) @ Rx(math.degrees(roll))  # URDF convention
    np.testing.assert_allclose(R, H_RCS_CCS[:3, :3], atol=1e-12)
    np.testing.assert_allclose(xyz * 1000, H_RCS_CCS[:3, 3], atol=1e-9)


def test_urdf_robot_check_urdf_and_yourdfpy(result, tmp_path):
    ex = exports.urdf_robot(result)
    assert ex.filename.endswith("_camera.urdf")
    path = tmp_path / ex.filename
    path.write_text(ex.content)
    # urdfdom's own parser (Debian liburdfdom-tools)
    assert shutil.which("check_urdf"), "check_urdf missing: apt-get install liburdfdom-tools (scripts/install.sh)"
    out = subprocess.run(["check_urdf", str(path)], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Successfully Parsed XML" in out.stdout and "root Link: base_link has 1 child(ren)" in out.stdout
    assert "child(1):  camera_optical_frame" in out.stdout
    # yourdfpy: the transform of the camera link in the base link is H_rcs_ccs (m)
    import yourdfpy

    u = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert sorted(u.link_map) == ["base_link", "camera_optical_frame"] and u.base_link == "base_link"
    T = u.get_transform("camera_optical_frame", "base_link")
    np.testing.assert_allclose(T[:3, :3], H_RCS_CCS[:3, :3], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3] * 1000.0, H_RCS_CCS[:3, 3], atol=1e-9)
    # and the numbers as written, with URDF's rpy convention worked out by hand
    root = ET.fromstring(ex.content)
    assert root.tag == "robot"
    assert [l.get("name") for l in root.findall("link")] == ["base_link", "camera_optical_frame"]
    _urdf_origin_check(root.find("joint/origin"))


def test_urdf_joint_snippet_is_named_as_one(result):
    ex = exports.urdf_joint(result, "base", "cam")
    assert ex.filename.endswith("_camera_joint_snippet.xml") and "snippet for pasting" in ex.content
    root = ET.fromstring(ex.content)
    assert root.tag == "joint" and root.get("type") == "fixed"
    assert root.find("parent").get("link") == "base" and root.find("child").get("link") == "cam"
    _urdf_origin_check(root.find("origin"))
    with pytest.raises(exports.ExportError, match="parent_frame must be a ROS frame name"):
        exports.urdf_joint(result, 'a" type="floating')


@pytest.mark.parametrize("code", [0, 1, 2, 3, 4, 5, 8, 9, 10, 11, 12, 13])
def test_halcon_pose_every_type_code(code):
    r, H = expected_pose(code)
    np.testing.assert_allclose(imports.read_halcon_pose(pose_file(code, r)), H, atol=1e-12)
    # export in the same type, import: the same matrix (numbers written as repr floats)
    text = exports.halcon_pose_text(H, code)
    assert f"\nf {code}\n" in text
    np.testing.assert_allclose(imports.read_halcon_pose(text), H, atol=1e-12)


def test_halcon_pose_worked_numbers():
    # type 4 (Rodriguez): (0, 0, tan 15 deg) is 30 deg about z
    H = imports.read_halcon_pose(pose_file(4, (0, 0, math.tan(math.radians(15)))))
    np.testing.assert_allclose(H[:3, :3], [[math.sqrt(3) / 2, -0.5, 0], [0.5, math.sqrt(3) / 2, 0], [0, 0, 1]],
                               atol=1e-15)
    np.testing.assert_allclose(H[:3, 3], [100.0, -50.0, 1200.0], atol=1e-12)
    # type 8 (R(p-T), gba): 90 deg about z, T = (1, 0, 0) m: the origin goes to R(-T) = (0, -1000, 0) mm
    H8 = imports.read_halcon_pose(pose_file(8, (0, 0, 90), (1, 0, 0)))
    np.testing.assert_allclose(H8 @ [0, 0, 0, 1], [0, -1000, 0, 1], atol=1e-9)
    # type 9 (coordinate_system): +90 deg of the coordinate system is -90 deg for points
    H9 = imports.read_halcon_pose(pose_file(9, (0, 0, 90), (1, 0, 0)))
    np.testing.assert_allclose(H9 @ [0, 0, 0, 1], [0, 1000, 0, 1], atol=1e-9)
    # type 1 is Rp+T: the translation is kept as it is (it is not R(p-T))
    np.testing.assert_allclose(imports.read_halcon_pose(pose_file(1, ABC))[:3, 3], [100, -50, 1200], atol=1e-12)


@pytest.mark.parametrize("bad", ["6", "7", "14", "15", "16", "17", "-1", "2.5", "x"])
def test_halcon_pose_refuses_codes_outside_the_table(bad):
    with pytest.raises(imports.ImportFormatError, match="0-5 and 8-13"):
        imports.read_halcon_pose(pose_file(bad, ABC))

def test_halcon_pose_hand_worked_example():
    # R = Rx(10) Ry(20) Rz(30), t = (100, -50, 1200) mm: the file must say r 10 20 30, t 0.1 -0.05 1.2
    H = make_H(Rx(10) @ Ry(20) @ Rz(30), [100.0, -50.0, 1200.0])
    text = exports.halcon_pose_text(H)
    lines = [l for l in text.splitlines() if l and not l.startswith("#")]
    assert lines[0] == "f 0"
    r = np.array(lines[1].split()[1:], float)
    t = np.array(lines[2].split()[1:], float)
    assert lines[1].startswith("r ") and lines[2].startswith("t ")
    np.testing.assert_allclose(r, [10, 20, 30], atol=1e-10)
    np.testing.assert_allclose(t, [0.1, -0.05, 1.2], atol=1e-13)
    assert "# Rotation angles [deg] or Rodriguez vector:" in text
    np.testing.assert_allclose(imports.read_halcon_pose(text), H, atol=1e-9)


def test_halcon_pose_roundtrip_and_reader(result):
    for which, H in (("H_ccs_rcs", H_CCS_RCS), ("H_rcs_ccs", H_RCS_CCS)):
        ex = exports.halcon_pose(result, which)
        assert ex.filename.endswith(".dat")
        np.testing.assert_allclose(imports.read_halcon_pose(ex.content), H, atol=1e-9)
    # HALCON's documented example file: f 0, r -17.8134 1.83816 0.288092, t 0.280164 0.150644 1.7554
    doc = ("# 3D POSE PARAMETERS: rotation and translation\n\n# Used representation type:\nf 0\n\n"
           "# Rotation angles [deg] or Rodriguez vector:\nr -17.8134 1.83816 0.288092\n\n"
           "# Translation vector (x y z [m]):\nt 0.280164 0.150644 1.7554\n")
    H = imports.read_halcon_pose(doc)
    np.testing.assert_allclose(H[:3, :3], Rx(-17.8134) @ Ry(1.83816) @ Rz(0.288092), atol=1e-12)
    np.testing.assert_allclose(H[:3, 3], [280.164, 150.644, 1755.4], atol=1e-9)
    # type 2 (abg): R = Rz(c) Ry(b) Rx(a); type 8: R(p-T)
    H2 = imports.read_halcon_pose(doc.replace("f 0", "f 2"))
    np.testing.assert_allclose(H2[:3, :3], Rz(0.288092) @ Ry(1.83816) @ Rx(-17.8134), atol=1e-12)
    H8 = imports.read_halcon_pose(doc.replace("f 0", "f 8"))
    np.testing.assert_allclose(H8[:3, 3], -H[:3, :3] @ [280.164, 150.644, 1755.4], atol=1e-9)
    with pytest.raises(imports.ImportFormatError, match="no 't' line"):
        imports.read_halcon_pose("f 0\nr 1 2 3\n")


def test_camera_opencv_yaml_roundtrip():
    ex = exports.camera_opencv_yaml(CAMERA, "robot")
    fs = cv2.FileStorage(ex.content, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), CAMERA["K"])
    np.testing.assert_allclose(fs.getNode("distortion_coefficients").mat().ravel(), CAMERA["dist"])
    back = imports.read_opencv_camera_yaml(ex.content).camera
    assert (back["width"], back["height"]) == (2664, 2304)
    np.testing.assert_allclose(back["K"], CAMERA["K"])
    np.testing.assert_allclose(back["dist"], CAMERA["dist"])
    # an OpenCV-4 style file written by hand (%YAML:1.0, calibration sample keys)
    old = ("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
           "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]\n"
           "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
           "   data: [ -0.1, 0.01, 0., 0., 0. ]\n")
    cam = imports.read_camera_file(old, "old.yml").camera
    assert cam["width"] == 640 and cam["dist"][0] == -0.1


def test_camera_info_yaml_roundtrip():
    ex = exports.camera_info_yaml(CAMERA, "robot")
    doc = yaml.safe_load(ex.content)
    assert doc["distortion_model"] == "plumb_bob" and doc["image_width"] == 2664
    np.testing.assert_allclose(np.reshape(doc["camera_matrix"]["data"], (3, 3)), CAMERA["K"])
    np.testing.assert_allclose(doc["distortion_coefficients"]["data"], CAMERA["dist"])
    P = np.reshape(doc["projection_matrix"]["data"], (3, 4))
    np.testing.assert_allclose(P[:, :3], CAMERA["K"])
    back = imports.read_camera_info_yaml(ex.content).camera
    np.testing.assert_allclose(back["K"], CAMERA["K"])
    np.testing.assert_allclose(back["dist"], CAMERA["dist"])
    assert imports.read_camera_file(ex.content).source_format == "ros-camera-info"
    # rational model and refusal of thin-prism models
    cam8 = dict(CAMERA, dist=CAMERA["dist"][:4] + [0.01, 0.001, 0.002, 0.003])
    assert yaml.safe_load(exports.camera_info_yaml(cam8).content)["distortion_model"] == "rational_polynomial"
    with pytest.raises(exports.ExportError, match="12 distortion"):
        exports.camera_info_yaml(dict(CAMERA, dist=[0.0] * 12))
    # ROS 2 message dump layout
    msg = {"height": 480, "width": 640, "distortion_model": "plumb_bob", "d": [0.1, 0, 0, 0, 0],
           "k": [500, 0, 320, 0, 500, 240, 0, 0, 1]}
    assert imports.read_camera_info_yaml(yaml.safe_dump(msg)).camera["K"][0][0] == 500
    with pytest.raises(imports.ImportFormatError, match="equidistant"):
        imports.read_camera_info_yaml(yaml.safe_dump(dict(msg, distortion_model="equidistant")))


ECHO = Path(__file__).parent / "data" / "ros2_echo_camera_info.yaml"


def test_camera_info_from_ros2_topic_echo():
    """`ros2 topic echo --once /camera_info > ci.yaml` (header, k/d/r/p lists, roi, a closing '---'):
    the message is read and the note says the first of the stream was taken; a longer echo
    stream gives its first message."""
    text = ECHO.read_text()
    assert text.rstrip().endswith("---")
    with pytest.raises(yaml.YAMLError, match="expected a single document"):
        yaml.safe_load(text)  # what the import tripped over
    imp = imports.read_camera_file(text, "ci.yaml")
    assert imp.source_format == "ros-camera-info"
    assert (imp.camera["width"], imp.camera["height"]) == (1280, 720)
    np.testing.assert_allclose(imp.camera["K"], [[912.1234130859375, 0, 645.9683837890625],
                                                 [0, 911.1591796875, 372.0396728515625], [0, 0, 1]])
    assert imp.camera["dist"][0] == pytest.approx(-0.05614006519317627) and len(imp.camera["dist"]) == 5
    assert imp.notes == ["ci.yaml is a stream of 1 message (ros2 topic echo layout, '---' after each); "
                         "the first was taken"]
    second = text.replace("height: 720\nwidth: 1280", "height: 480\nwidth: 640")
    imp2 = imports.read_camera_info_yaml(text + second, "stream.yaml")
    assert imp2.camera["width"] == 1280 and "stream of 2 messages" in imp2.notes[0]
    # a plain single-document file has no note
    assert imports.read_camera_info_yaml(exports.camera_info_yaml(CAMERA, "robot").content).notes == []
    with pytest.raises(imports.ImportFormatError, match="YAML mapping"):
        imports.read_camera_info_yaml("---\n---\n", "empty.yaml")


def test_metrics_csv(result):
    ex = exports.metrics_csv(result)
    rows = list(csv.DictReader(io.StringIO(ex.content)))
    assert len(rows) == 3 and rows[0]["calibration"] == "Scene A / run 1"
    for r, s in zip(rows, result["evaluation"]["shots"]):
        assert float(r["e_perp_mm"]) == s["e_perp_mm"] and float(r["dx_px"]) == s["delta_px"][0]
        assert float(r["dy_px"]) == s["delta_px"][1] and float(r["depth_mm"]) == s["depth_mm"]
    summ = list(csv.DictReader(io.StringIO(exports.metrics_summary_csv(result["evaluation"]["summary"]).content)))
    e = {r["metric"]: r for r in summ}
    assert float(e["e_perp_mm"]["mean"]) == pytest.approx(4.0)
    assert float(e["e_perp_mm"]["rms"]) == pytest.approx(math.sqrt((9 + 16 + 25) / 3))
    assert float(e["e_px"]["max"]) == pytest.approx(4.5)
    assert int(e["e_perp_mm"]["n_within_10mm"]) == 3
    with pytest.raises(exports.ExportError):
        exports.metrics_csv({"name": "x", "evaluation": None})


def test_all_exports(result):
    skipped = []
    names = [e.filename for e in exports.all_exports(result, {"robot": CAMERA}, skipped=skipped)]
    assert len(names) == len(set(names)) == 11 and skipped == []
    assert all("/" not in n and " " not in n for n in names)
    # a 12-coefficient camera gets no camera_info, and the reason is given
    names = [e.filename for e in exports.all_exports(dict(result, evaluation=None),
                                                     {"wide": dict(CAMERA, dist=[0.01] * 12)}, skipped=skipped)]
    assert "wide_opencv.yml" in names and not any("camera_info" in n for n in names)
    assert any(s.startswith("no camera_info for camera 'wide': a camera with 12 distortion coefficients") and
               "plumb_bob (5) and rational_polynomial (8)" in s for s in skipped), skipped
    assert any("no metrics CSV" in s for s in skipped)


SIGMA = {"translation_mm": [0.4, 0.25, 1.5], "rotation_deg": [0.02, 0.03, 0.01]}
SIGMA_RCS = {"translation_mm": [1.1, 0.7, 0.3], "rotation_deg": [0.03, 0.01, 0.02]}
FULL_SIGMA = {**SIGMA, "H_rcs_ccs": SIGMA_RCS, "includes_systematic": True, "coverage_factor": 2.0,
              "terms": ["robot captures", "systematic: plate print scale", "systematic: robot camera intrinsics"],
              "defaults_used": ["robot.floor_tilt_sigma_deg"]}


def test_exports_state_their_solution(result):
    # an older result (no contract fields): sequential, sigma unknown
    info = exports.solution_info(result)
    assert (info["solution"], info["solution_reason"], info["solution_sigma"]) == ("sequential", None, None)
    fs = cv2.FileStorage(exports.transforms_opencv_yaml(result).content, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    assert fs.getNode("solution").string() == "sequential" and fs.getNode("solution_sigma_translation_mm").empty()
    new = dict(result, solution="adjusted", solution_reason="the adjustment passed its checks", solution_sigma=SIGMA)
    fs = cv2.FileStorage(exports.transforms_opencv_yaml(new).content, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    assert fs.getNode("solution").string() == "adjusted"
    np.testing.assert_allclose(fs.getNode("solution_sigma_translation_mm").mat().ravel(), SIGMA["translation_mm"])
    np.testing.assert_allclose(fs.getNode("solution_sigma_rotation_deg").mat().ravel(), SIGMA["rotation_deg"])
    # a result with only the CCS-axis sigma: the HALCON BaseInCamPose (H_ccs_rcs) gives it; the
    # files in base_link axes say that their axes' sigma is not known instead of mixing frames
    assert ("1-sigma of H_ccs_rcs along the CCS (camera) axes: translation x y z = 0.4 0.25 1.5 mm, "
            "rotation about x y z = 0.02 0.03 0.01 deg") in exports.halcon_pose(new).content
    for ex in (exports.ros2_static_transform_command(new), exports.urdf_robot(new)):
        assert "solution: adjusted" in ex.content, ex.filename
        assert "1-sigma of H_rcs_ccs along the RCS (robot, base_link) axes: not in this result" in ex.content
    assert "solution: sequential" in exports.urdf_robot(result).content
    assert "1-sigma of H_ccs_rcs: unknown" in exports.halcon_pose(result).content


def test_exports_give_the_sigma_in_their_own_axes_with_k2_and_terms(result):
    new = dict(result, solution="adjusted", solution_sigma=FULL_SIGMA)
    rcs = ("1-sigma of H_rcs_ccs along the RCS (robot, base_link) axes: translation x y z = 1.1 0.7 0.3 mm, "
           "rotation about x y z = 0.03 0.01 0.02 deg")
    k2 = "expanded uncertainty (k = 2, about 95 %): translation x y z = 2.2 1.4 0.6 mm"
    for ex in (exports.ros2_static_transform_command(new), exports.urdf_robot(new), exports.urdf_joint(new),
               exports.halcon_pose(new, "H_rcs_ccs")):
        assert rcs in ex.content and k2 in ex.content, ex.filename
        assert "0.4 0.25 1.5" not in ex.content, ex.filename  # no CCS-axis sigma beside base_link numbers
        assert "systematic terms: plate print scale, robot camera intrinsics" in ex.content
        assert "documented defaults used for: robot.floor_tilt_sigma_deg" in ex.content
    halcon = exports.halcon_pose(new).content
    assert "along the CCS (camera) axes: translation x y z = 0.4 0.25 1.5 mm" in halcon
    assert "translation x y z = 0.8 0.5 3 mm" in halcon
    fs = cv2.FileStorage(exports.transforms_opencv_yaml(new).content, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    np.testing.assert_allclose(fs.getNode("solution_sigma_rcs_translation_mm").mat().ravel(), SIGMA_RCS["translation_mm"])
    random_only = dict(new, solution_sigma={**FULL_SIGMA, "includes_systematic": False, "terms": ["robot captures"]})
    assert "covers the random measurement noise only" in exports.urdf_robot(random_only).content


def test_injection_ros2_script_runs_only_ros2(result, tmp_path):
    names = (EVIL_SHELL, "a\rtouch pwned2", "a\u2028touch pwned3", "$(touch pwned4) `touch pwned5`")
    for i, name in enumerate(names):
        script = exports.ros2_static_transform_command(dict(result, name=name)).content
        calls, left = run_static_tf_script(script, tmp_path / f"case{i}")
        assert left == [], (name, left)          # no 'pwned' file: touch never ran
        assert len(calls) == 1 and calls[0][:3] == ["run", "tf2_ros", "static_transform_publisher"], calls
        args = dict(zip(calls[0][3::2], calls[0][4::2]))
        np.testing.assert_allclose([float(args[k]) * 1000 for k in ("--x", "--y", "--z")], H_RCS_CCS[:3, 3],
                                   atol=1e-9)
        assert args["--frame-id"] == "base_link" and args["--child-frame-id"] == "camera_optical_frame"
    with pytest.raises(exports.ExportError, match="child_frame must be a ROS frame name"):
        exports.ros2_static_transform_command(result, child_frame="cam;touch pwned")


def _element_count(xml_text: str) -> int:
    return sum(1 for _ in ET.fromstring(xml_text).iter())


def test_injection_urdf_comment_breakout(result, tmp_path):
    clean = exports.urdf_robot(dict(result, name="plain"))
    for name in (EVIL_XML, "x-", "--", "a---b\n-->"):
        ex = exports.urdf_robot(dict(result, name=name))
        assert _element_count(ex.content) == _element_count(clean.content) == 7  # robot, 2 links, joint + 3 children
        root = ET.fromstring(ex.content)
        assert [j.get("name") for j in root.iter("joint")] == ["base_link_to_camera_optical_frame"]
        snippet = exports.urdf_joint(dict(result, name=name))
        assert _element_count(snippet.content) == _element_count(exports.urdf_joint(result).content)
        path = tmp_path / "evil.urdf"
        path.write_text(ex.content)
        out = subprocess.run(["check_urdf", str(path)], capture_output=True, text=True, timeout=30)
        assert out.returncode == 0 and "INJECTED" not in out.stdout, out.stdout + out.stderr


def test_injection_csv_formula(result):
    for lead in ("=", "+", "-", "@", "\t", "\r"):
        name = lead + 'HYPERLINK("http://evil.example")'
        ev = dict(result["evaluation"], shots=[dict(s, shot=lead + "1") for s in result["evaluation"]["shots"]])
        rows = list(csv.reader(io.StringIO(exports.metrics_csv(dict(result, name=name, evaluation=ev)).content)))
        shown = "'" + (" " if lead in "\t\r" else lead)  # control characters become spaces, after the quote
        assert len(rows) == 4 and all(r[0] == shown + name[1:] and r[1] == shown + "1" for r in rows[1:]), rows
        summ = list(csv.reader(io.StringIO(exports.metrics_summary_csv({name: result["evaluation"]["summary"]}).content)))
        assert summ[1][0] == shown + name[1:]
    # ordinary names and negative numbers are untouched
    rows = list(csv.DictReader(io.StringIO(exports.metrics_csv(result).content)))
    assert rows[0]["calibration"] == "Scene A / run 1"
    neg = dict(result["evaluation"]["shots"][1], delta_px=[-1.5, -2.0])
    rows = list(csv.DictReader(io.StringIO(exports.metrics_csv([neg]).content)))
    assert rows[0]["dx_px"] == "-1.5"


def test_injection_through_the_cli_exporter(result, tmp_path):
    import json
    import sys

    doc = dict(result, name=EVIL_CSV + EVIL_SHELL + " " + EVIL_XML)
    (tmp_path / "r.json").write_text(json.dumps(doc))
    out = subprocess.run([sys.executable, "-m", "chaincal.cli", "export", str(tmp_path / "r.json"), "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    files = {p.name: p for p in (tmp_path / "out").iterdir()}
    sh = next(p for n, p in files.items() if n.endswith("_static_tf.sh"))
    calls, left = run_static_tf_script(sh.read_text(), tmp_path / "sh")
    assert left == [] and len(calls) == 1
    urdf = next(p for n, p in files.items() if n.endswith("_camera.urdf"))
    assert _element_count(urdf.read_text()) == 7
    assert subprocess.run(["check_urdf", str(urdf)], capture_output=True, timeout=30).returncode == 0
    rows = list(csv.reader(io.StringIO(next(p for n, p in files.items() if n.endswith("_metrics.csv")).read_text())))
    assert rows[1][0].startswith("'=HYPERLINK(")


def _halcon_division_project(p, f, kappa, sx, sy, cx, cy):
    """HALCON's forward division model, written out independently (closed form)."""
    u = f * p[:, 0] / p[:, 2]
    v = f * p[:, 1] / p[:, 2]
    s = 2.0 / (1.0 + np.sqrt(1.0 - 4.0 * kappa * (u * u + v * v)))
    return np.column_stack([u * s / sx + cx, v * s / sy + cy])


def test_halcon_division_to_opencv():
    imp = imports.read_camera_file(DIVISION_DAT, "robot.dat")
    assert imp.source_format == "halcon" and imp.original["model"] == "area_scan_division"
    cam = imp.camera
    fx = 0.012 / 2.74e-6
    np.testing.assert_allclose(cam["K"], [[fx, 0, 1338.2], [0, fx, 1146.9], [0, 0, 1]])
    assert imp.residual_max_px < 0.05 and imp.residual_rms_px <= imp.residual_max_px
    assert imp.n_samples == 41 * 31
    # independent check: 3D points inside the field of view, HALCON forward model vs OpenCV
    rng = np.random.default_rng(3)
    px = rng.uniform([0, 0], [2663, 2303], (500, 2))
    xy = (px - [1338.2, 1146.9]) / fx  # rough directions, then projected by both models
    p = np.column_stack([xy * 0.9, np.ones(len(xy))]) * 2000.0
    ref = _halcon_division_project(p, 0.012, -1500.0, 2.74e-6, 2.74e-6, 1338.2, 1146.9)
    ocv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), np.array(cam["K"]), np.array(cam["dist"]))
    err = np.linalg.norm(ocv.reshape(-1, 2) - ref, axis=1)
    assert err.max() < imp.residual_max_px + 1e-3
    # barrel distortion (kappa < 0 in HALCON) is k1 < 0 in OpenCV; first order: k1 ~ kappa f^2
    assert cam["dist"][0] == pytest.approx(-1500.0 * 0.012**2, rel=0.1)


def test_halcon_polynomial_to_opencv():
    tup = ("['area_scan_polynomial', 0.0048, 1200.0, -2.0e6, 0.0, 0.05, -0.03, 1.4e-06, 1.4e-06, "
           "2559.3, 1933.2, 5136, 3856]")
    imp = imports.read_halcon_camera(tup)
    assert imp.original["k1"] == 1200.0 and imp.original["p1"] == 0.05
    cam = np.array(imp.camera["K"]), np.array(imp.camera["dist"])
    assert imp.residual_max_px < 0.1 and len(imp.camera["dist"]) in (5, 8, 12)
    # independent check: HALCON undistortion of pixels (written out), OpenCV reprojection
    rng = np.random.default_rng(4)
    px = rng.uniform([0, 0], [5135, 3855], (400, 2))
    u = (px[:, 0] - 2559.3) * 1.4e-6
    v = (px[:, 1] - 1933.2) * 1.4e-6
    r2 = u * u + v * v
    rad = 1200.0 * r2 - 2.0e6 * r2 * r2
    uu = u + u * rad + 0.05 * (r2 + 2 * u * u) + 2 * (-0.03) * u * v
    vv = v + v * rad + 2 * 0.05 * u * v + (-0.03) * (r2 + 2 * v * v)
    p = np.column_stack([uu / 0.0048, vv / 0.0048, np.ones(len(u))])
    ocv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), *cam)
    assert np.linalg.norm(ocv.reshape(-1, 2) - px, axis=1).max() < imp.residual_max_px + 1e-3
    # K1 > 0 in HALCON's undistortion direction is barrel: OpenCV k1 ~ -K1 f^2 < 0
    k1 = imports.read_halcon_camera(tup, n_dist=5).camera["dist"][0]
    assert k1 == pytest.approx(-1200.0 * 0.0048**2, rel=0.2)


def test_halcon_camera_errors():
    with pytest.raises(imports.ImportFormatError, match="not supported"):
        imports.parse_halcon_camera("['area_scan_telecentric_division', 0, 1, 2, 3, 4, 5, 6, 7, 8]")
    with pytest.raises(imports.ImportFormatError, match="Sx, sy|miss"):
        imports.parse_halcon_camera(DIVISION_DAT.replace("Sx:sx:", "Qx:qx:").replace("Sy:sy:", "Qy:qy:"))
    with pytest.raises(imports.ImportFormatError, match="tilt"):
        imports.parse_halcon_camera(DIVISION_DAT + "\nTilt:tilt: 0.5;\n")
    # no distortion: lossless
    imp = imports.read_halcon_camera(DIVISION_DAT.replace("-1500.0", "0.0"))
    assert imp.camera["dist"] == [] and imp.residual_max_px < 1e-9


# ------------------------------------------------------------------------------------------
# Names in the OpenCV YAML files read back equal with OpenCV and with PyYAML; URDF well-formed
# ------------------------------------------------------------------------------------------
QUOTED_NAMES = ['"a"b"', "'x'y'", "O'Brien's cell", '"a" #c"', 'back\\slash "and" quote', "- # : [x] {y}",
                "%YAML", "ünï 板 ✓"]


class _OpenCVYaml(yaml.SafeLoader):
    """PyYAML for an OpenCV FileStorage file: matrices as dicts (OpenCV 4's ``%YAML:1.0`` line,
    which is no YAML directive, dropped)."""


_OpenCVYaml.add_constructor("tag:yaml.org,2002:opencv-matrix", lambda loader, node: loader.construct_mapping(node))


def _pyyaml(text: str) -> dict:
    if text.startswith("%YAML:"):
        text = text.split("\n", 1)[1]
    return yaml.load(text, Loader=_OpenCVYaml)


@pytest.mark.parametrize("name", QUOTED_NAMES)
def test_yaml_names_read_back_with_opencv_and_pyyaml(result, name):
    ex = exports.transforms_opencv_yaml(dict(result, name=name))
    fs = cv2.FileStorage(ex.content, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    assert fs.getNode("name").string() == name and fs.getNode("units").string() == "mm"
    np.testing.assert_allclose(fs.getNode("H_ccs_rcs").mat(), H_CCS_RCS, atol=1e-12)
    doc = _pyyaml(ex.content)
    assert doc["name"] == name and doc["units"] == "mm" and doc["convention"] == "p_a = H_a_b @ p_b"
    np.testing.assert_allclose(np.reshape(doc["H_rcs_ccs"]["data"], (4, 4)), H_RCS_CCS, atol=1e-12)
    cam = exports.camera_opencv_yaml(CAMERA, name)
    fs = cv2.FileStorage(cam.content, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    assert fs.getNode("camera_name").string() == name and fs.getNode("image_width").real() == 2664
    doc = _pyyaml(cam.content)
    assert doc["camera_name"] == name and doc["image_height"] == 2304
    np.testing.assert_allclose(imports.read_opencv_camera_yaml(cam.content).camera["K"], CAMERA["K"])


def test_urdf_is_well_formed_with_characters_xml_does_not_allow(result):
    import xml.parsers.expat

    for ex in (exports.urdf_robot(dict(result, name="cell \ufffe 7 \uffff end")),
               exports.urdf_joint(dict(result, name="\uffff")), exports.urdf_robot(dict(result, name="ok"))):
        parser = xml.parsers.expat.ParserCreate()
        parser.Parse(ex.content.encode("utf-8"), True)  # raises ExpatError when not well-formed
        assert "\ufffe" not in ex.content and "\uffff" not in ex.content
    assert "cell   7   end" in exports.urdf_robot(dict(result, name="cell \ufffe 7 \uffff end")).content


def test_download_file_names_fit_a_linux_file_name(result, tmp_path):
    """A 200-character name of accented letters (400 UTF-8 bytes) gives file names under 255 bytes
    that can be written (ENAMETOOLONG otherwise), cut at a character boundary."""
    doc = {**result, "name": "é" * 200}
    names = [exports.transforms_opencv_yaml(doc).filename, exports.result_json(doc).filename,
             exports.ros2_static_transform_command(doc).filename]
    for n in names:
        assert len(n.encode("utf-8")) <= 255, n
        (tmp_path / n).write_text("x")
        assert n.startswith("é" * 10)
    assert exports.cap_bytes("aé", 2) == "a"
