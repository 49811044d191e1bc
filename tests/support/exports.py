"""Export and import test data: injection strings, the ROS 2 script runner, HALCON files."""

from __future__ import annotations

import math
import subprocess

import numpy as np


def Rx(a):
    a = math.radians(a)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def Ry(a):
    a = math.radians(a)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def Rz(a):
    a = math.radians(a)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


# --------------------------------------------------------------------------------------------
# HALCON poses: every create_pose type code (MVTec's table: rotation 0 gba, 2 abg, 4 rodriguez;
# +8 R(p-T); +1 coordinate_system), expected matrices written out by hand
# --------------------------------------------------------------------------------------------
ABC = (10.0, 20.0, 30.0)          # degrees (gba, abg)


RODRIGUEZ = (0.1, -0.2, 0.3)      # axis * tan(angle / 2)


T_M = (0.1, -0.05, 1.2)           # metres


def rodrigues_hand(v):
    """R about v/|v| by the angle 2 atan(|v|): Rodrigues' formula I + sin K + (1 - cos) K^2."""
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    k = v / n
    th = 2.0 * math.atan(n)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def expected_pose(code):
    a, b, c = ABC
    s = -1.0 if code & 1 else 1.0  # coordinate_system: the rotation parameters change sign
    rot = code & 6
    if rot == 0:    # gba
        R, r = Rx(s * a) @ Ry(s * b) @ Rz(s * c), ABC
    elif rot == 2:  # abg
        R, r = Rz(s * c) @ Ry(s * b) @ Rx(s * a), ABC
    else:           # rodriguez
        R, r = rodrigues_hand(s * np.array(RODRIGUEZ)), RODRIGUEZ
    T = np.array(T_M) * 1000.0
    t = -R @ T if code & 8 else T  # R(p-T): p' = R p - R T
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = R, t
    return r, H


def pose_file(code, r, t=T_M):
    return (f"# 3D POSE PARAMETERS: rotation and translation\n\n# Used representation type:\nf {code}\n\n"
            f"# Rotation angles [deg] or Rodriguez vector:\nr {r[0]} {r[1]} {r[2]}\n\n"
            f"# Translation vector (x y z [m]):\nt {t[0]} {t[1]} {t[2]}\n\n")


# --------------------------------------------------------------------------------------------
# user text (session names) cannot inject into the downloads (docs/results.md)
# --------------------------------------------------------------------------------------------
EVIL_SHELL = "evil\ntouch pwned #"


EVIL_XML = 'x --><joint name="INJECTED" type="floating"/><!-- '


EVIL_CSV = '=HYPERLINK("http://evil.example/?leak="&A1,"click")'


def run_static_tf_script(script: str, tmp_path) -> tuple[list[str], list[str]]:
    """Run a downloaded ROS 2 script with bash in an empty folder, a fake ``ros2`` first on PATH.

    Returns the arguments ``ros2`` was called with (one list per call) and the files the run left
    in the folder (other than the script and the call log)."""
    work = tmp_path / "run"
    bin_dir = tmp_path / "bin"
    work.mkdir(parents=True)
    bin_dir.mkdir()
    log = tmp_path / "ros2_calls.txt"
    fake = bin_dir / "ros2"
    fake.write_text(f'#!/bin/sh\nfor a in "$@"; do printf "%s\\t" "$a"; done >> {log}\necho >> {log}\n')
    fake.chmod(0o755)
    (work / "static_tf.sh").write_text(script)
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "HOME": str(tmp_path)}
    out = subprocess.run(["bash", "static_tf.sh"], cwd=work, env=env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    calls = [line.rstrip("\t").split("\t") for line in log.read_text().splitlines()] if log.exists() else []
    left = sorted(p.name for p in work.iterdir() if p.name != "static_tf.sh")
    return calls, left


# --------------------------------------------------------------------------------------------
# HALCON camera parameters
# --------------------------------------------------------------------------------------------
DIVISION_DAT = """\
# INTERNAL CAMERA PARAMETERS

ParGroup: Camera: Parameter;
  "Internal camera parameters";

Focus:foc:      0.012;
  DOUBLE:0.0:;
  "Focal length of the lens [meter]";

Kappa:kappa:   -1500.0;
  DOUBLE::;
  "Radial distortion coefficient [1/(meter*meter)]";

Sx:sx:   2.74e-06;
  DOUBLE:0.0:;
  "Width of a cell on the sensor";

Sy:sy:   2.74e-06;
  DOUBLE:0.0:;
  "Height of a cell on the sensor";

Cx:cx:   1338.2;
  DOUBLE::;
  "X-coordinate of the image center";

Cy:cy:   1146.9;
  DOUBLE::;
  "Y-coordinate of the image center";

ImageWidth:imgw:  2664;
  INT:1:32768;
  "Width of the images";

ImageHeight:imgh:  2304;
  INT:1:32768;
  "Height of the images";
"""
