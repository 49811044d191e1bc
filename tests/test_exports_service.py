"""Downloads through a real ``chaincal serve`` (user text cannot inject into a download): a session whose name carries
shell, XML-comment and spreadsheet-formula injections, and a 12-coefficient robot camera.

Each download is read by its consumer: the ROS 2 script is run by bash with a fake ``ros2`` on
PATH, the URDF by urdfdom's ``check_urdf`` and an XML parser, the CSV by Python's csv reader;
the listing says why the 12-coefficient camera has no camera_info.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from support.exports import EVIL_CSV, EVIL_SHELL, EVIL_XML, run_static_tf_script
from support.service import import_and_run, server_fixture, simulated, zip_folder

pytestmark = pytest.mark.timeout(180)
EVIL_TEX = r" $\foo{$ $$"  # matplotlib mathtext in the PDF report
EVIL_NAME = EVIL_CSV + EVIL_SHELL + " " + EVIL_XML + EVIL_TEX


server = server_fixture("exports")


@pytest.fixture(scope="module")
def evil_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("evil") / "bundle"
    shutil.copytree(simulated("A", 1, 0.25, 1, 3), folder)
    doc = json.loads((folder / "session.json").read_text())
    doc["name"] = EVIL_NAME
    cam = doc["cameras"]["robot"]
    cam["dist"] = list(cam["dist"]) + [0.0] * (12 - len(cam["dist"]))  # thin-prism model, same projection
    (folder / "session.json").write_text(json.dumps(doc))
    return folder


@pytest.fixture(scope="module")
def evil_session(server, evil_folder):
    with server.client() as c:
        sid, res = import_and_run(c, zip_folder(evil_folder))
    assert res["name"] == EVIL_NAME
    return sid, res


def test_listing_says_why_no_camera_info(server, evil_session):
    sid, _ = evil_session
    with server.client() as c:
        lst = c.get(f"/api/sessions/{sid}/downloads").json()
    kinds = {d["kind"] for d in lst["downloads"]}
    assert {"urdf", "urdf-joint", "ros2-static-tf", "metrics", "camera-opencv/robot", "camera-info/aux"} <= kinds
    assert "camera-info/robot" not in kinds
    why = {u["kind"]: u["message"] for u in lst["unavailable"]}
    assert why["camera-info/robot"].startswith("no ROS camera_info for camera 'robot': a camera with 12 distortion "
                                               "coefficients"), why
    assert "plumb_bob (5) and rational_polynomial (8)" in why["camera-info/robot"]
    assert all("\n" not in d["filename"] and "/" not in d["filename"] for d in lst["downloads"])


def test_ros2_script_download_runs_no_injected_command(server, evil_session, tmp_path):
    sid, res = evil_session
    with server.client() as c:
        r = c.get(f"/api/sessions/{sid}/downloads/ros2-static-tf")
    assert r.status_code == 200
    calls, left = run_static_tf_script(r.text, tmp_path)
    assert left == [] and len(calls) == 1, (calls, left)  # 'touch pwned' did not run
    args = dict(zip(calls[0][3::2], calls[0][4::2]))
    np.testing.assert_allclose([float(args[k]) * 1000 for k in ("--x", "--y", "--z")],
                               np.asarray(res["H_rcs_ccs"])[:3, 3], atol=1e-6)


def test_urdf_download_comment_cannot_break_out(server, evil_session, tmp_path):
    sid, res = evil_session
    with server.client() as c:
        r = c.get(f"/api/sessions/{sid}/downloads/urdf")
        assert r.headers["cache-control"] == "private, no-cache"  # no shared cache keeps a result
        robot = r.text
        snippet = c.get(f"/api/sessions/{sid}/downloads/urdf-joint").text
    root = ET.fromstring(robot)
    assert sum(1 for _ in root.iter()) == 7 and [j.get("name") for j in root.iter("joint")] == [
        "base_link_to_camera_optical_frame"]
    assert sum(1 for _ in ET.fromstring(snippet).iter()) == 4  # joint, parent, child, origin
    path = tmp_path / "robot.urdf"
    path.write_text(robot)
    out = subprocess.run(["check_urdf", str(path)], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "INJECTED" not in out.stdout, out.stdout + out.stderr
    xyz = np.array(root.find("joint/origin").get("xyz").split(), float) * 1000
    np.testing.assert_allclose(xyz, np.asarray(res["H_rcs_ccs"])[:3, 3], atol=1e-6)


def test_metrics_csv_download_has_no_formula(server, evil_session):
    sid, res = evil_session
    with server.client() as c:
        text = c.get(f"/api/sessions/{sid}/downloads/metrics").text
    rows = list(csv.reader(io.StringIO(text)))
    assert len(rows) == 1 + len(res["evaluation"]["shots"])
    assert all(r[0].startswith("'=HYPERLINK(") and "\n" not in r[0] for r in rows[1:]), rows[1]
    assert [float(r[2]) for r in rows[1:]] == [s["e_perp_mm"] for s in res["evaluation"]["shots"]]


def test_report_download_prints_the_name_as_text(server, evil_session):
    sid, res = evil_session
    with server.client() as c:
        r = c.get(f"/api/sessions/{sid}/downloads/report")
    assert r.status_code == 200 and r.content[:5] == b"%PDF-", r.text[:300]
    text = subprocess.run(["pdftotext", "-layout", "-f", "1", "-l", "1", "-", "-"], input=r.content,
                          capture_output=True, timeout=60).stdout.decode()
    assert r"$\foo{$ $$" in text and "touch pwned" in text  # printed literally, one line


def test_cli_export_says_why_no_camera_info(evil_session, evil_folder, tmp_path):
    _, res = evil_session
    (tmp_path / "r.json").write_text(json.dumps(res))
    out = subprocess.run([sys.executable, "-m", "chaincal.cli", "export", str(tmp_path / "r.json"), "--bundle",
                          str(evil_folder), "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert "robot_opencv.yml" in names and "aux_camera_info.yaml" in names and "robot_camera_info.yaml" not in names
    assert ("chaincal: note: no camera_info for camera 'robot': a camera with 12 distortion coefficients"
            in out.stderr), out.stderr


def test_halcon_pose_import_every_table_code(server):
    """POST /api/imports/halcon-pose reads type 10 (R(p-T), abg) and refuses 16 with the table."""
    from support.exports import expected_pose, pose_file

    with server.client() as c:
        r, H = expected_pose(10)
        got = c.post("/api/imports/halcon-pose", files={"file": ("p.dat", pose_file(10, r).encode())})
        assert got.status_code == 200, got.text
        np.testing.assert_allclose(got.json()["H"], H, atol=1e-9)
        bad = c.post("/api/imports/halcon-pose", files={"file": ("p.dat", pose_file(16, r).encode())})
    assert bad.status_code == 422 and "0-5 and 8-13" in bad.json()["detail"]["message"], bad.text
    assert bad.json()["detail"]["field"] == "f"
