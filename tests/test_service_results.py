"""Downloads, imports and studies through the service. A real server process.

Every download round-trips through a reference reader (OpenCV FileStorage, a YAML parser, an
XML parser, chaincal's own importers) and equals the result; the PDF report opens and holds the
registration table; the study tables equal :func:`chaincal.studies.compute_study` recomputed here
from the per-session results; imports refuse bad files naming the problem.
"""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
import yaml
from chaincal.geometry import inv_H
from chaincal.imports import read_camera_file, read_halcon_pose
from scipy.spatial.transform import Rotation
from support.exports import DIVISION_DAT
from support.service import import_and_run, server_fixture, simulated, zip_folder

pytestmark = pytest.mark.timeout(240)
ROBOT_SEED = 7
A_SEEDS, B_SEEDS = (1, 2, 4, 5), (2, 3, 4)
EVAL_SEED, N_SHOTS = 5, 30


server = server_fixture("results", env={"CHAINCAL_WORKERS": "2"})


@pytest.fixture(scope="module")
def computed(server):
    """Scene A x4 (one with 30 evaluation shots) and Scene B x3, one robot (robot_seed)."""
    out = {"A": [], "B": []}
    with server.client() as c:
        for scene, seeds in (("A", A_SEEDS), ("B", B_SEEDS)):
            for seed in seeds:
                shots = N_SHOTS if (scene, seed) == ("A", EVAL_SEED) else 0
                folder = simulated(scene, seed, 0.25, 1, shots, robot_seed=ROBOT_SEED)
                sid, res = import_and_run(c, zip_folder(folder))
                out[scene].append((sid, res))
    return out


@pytest.fixture(scope="module")
def evaluated(computed):
    return next((sid, r) for sid, r in computed["A"] if r.get("evaluation"))


def _get(c, url, **kw):
    r = c.get(url, **kw)
    assert r.status_code == 200, (url, r.status_code, r.text[:400])
    return r


def test_download_list_and_headers(server, evaluated):
    sid, res = evaluated
    with server.client() as c:
        lst = _get(c, f"/api/sessions/{sid}/downloads").json()
        kinds = {d["kind"] for d in lst["downloads"]}
        assert {"result", "transforms-opencv", "ros2-static-tf", "urdf-joint", "halcon-base-in-cam",
                "halcon-cam-in-base", "metrics", "metrics-summary", "report", "scene", "camera-opencv/aux",
                "camera-info/aux", "camera-opencv/robot", "camera-info/robot"} <= kinds, kinds
        assert lst["session_id"] == sid and lst["unavailable"] == []
        for d in lst["downloads"]:
            if d["kind"] in ("report", "scene"):
                continue
            r = _get(c, d["url"])
            assert r.headers["content-disposition"] == f'attachment; filename="{d["filename"]}"'
            assert r.headers["content-type"].split(";")[0] == d["media_type"].split(";")[0]
        # the session route and the result route serve the same bytes
        rid = lst["result_id"]
        a = _get(c, f"/api/sessions/{sid}/downloads/transforms-opencv").content
        b = _get(c, f"/api/results/{rid}/downloads/transforms-opencv").content
        c2 = _get(c, f"/api/sessions/{sid}/downloads/transforms-opencv", params={"result_id": rid}).content
        assert a == b == c2
        for url, field in ((f"/api/sessions/{sid}/downloads/nonsense", "kind"),
                           (f"/api/sessions/{sid}/downloads/camera-opencv/nope", "camera"),
                           ("/api/sessions/9999/downloads", "session_id"),
                           ("/api/results/9999/downloads/result", "result_id")):
            r = c.get(url)
            assert r.status_code == 404 and r.json()["detail"]["field"] == field, (url, r.text)
        r = c.get(f"/api/sessions/{sid}/downloads/ros2-static-tf", params={"parent_frame": "a b"})
        assert r.status_code == 422 and r.json()["detail"]["field"] == "parent_frame"
        # a session without evaluation lists the metrics as unavailable
        other = _get(c, "/api/results", params={"limit": 1000}).json()
        no_eval = next(x for x in other if x["session_id"] != sid)
        lst2 = _get(c, f"/api/results/{no_eval['id']}/downloads").json()
        assert {u["kind"] for u in lst2["unavailable"]} == {"metrics", "metrics-summary"}
        assert c.get(f"/api/results/{no_eval['id']}/downloads/metrics").status_code == 404


def test_downloads_round_trip(server, evaluated, tmp_path):
    sid, res = evaluated
    H = np.asarray(res["H_ccs_rcs"])
    Hi = np.asarray(res["H_rcs_ccs"])
    base = f"/api/sessions/{sid}/downloads"
    with server.client() as c:
        assert json.loads(_get(c, f"{base}/result").content) == res
        # OpenCV FileStorage (mm)
        fs = cv2.FileStorage(_get(c, f"{base}/transforms-opencv").text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
        np.testing.assert_allclose(fs.getNode("H_ccs_rcs").mat(), H, atol=1e-9)
        np.testing.assert_allclose(fs.getNode("H_rcs_ccs").mat(), Hi, atol=1e-9)
        fs.release()
        # ROS 2 command: the child's (camera's) pose in the parent (robot), metres
        cmd = _get(c, f"{base}/ros2-static-tf", params={"parent_frame": "base", "child_frame": "cam"}).text
        args = dict(re.findall(r"--([a-z-]+) (\S+)", cmd))
        assert args["frame-id"] == "base" and args["child-frame-id"] == "cam"
        t = np.array([float(args[k]) for k in ("x", "y", "z")]) * 1000
        q = [float(args[k]) for k in ("qx", "qy", "qz", "qw")]
        np.testing.assert_allclose(t, Hi[:3, 3], atol=1e-6)
        np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), Hi[:3, :3], atol=1e-9)
        # URDF joint (XML)
        j = ET.fromstring(_get(c, f"{base}/urdf-joint").text.split("?>")[-1].strip())
        joint = j if j.tag == "joint" else j.find(".//joint")
        assert joint.get("type") == "fixed"
        assert joint.find("parent").get("link") == "base_link"
        assert joint.find("child").get("link") == "camera_optical_frame"
        xyz = np.array(joint.find("origin").get("xyz").split(), float) * 1000
        rpy = np.array(joint.find("origin").get("rpy").split(), float)
        np.testing.assert_allclose(xyz, Hi[:3, 3], atol=1e-6)
        np.testing.assert_allclose(Rotation.from_euler("xyz", rpy).as_matrix(), Hi[:3, :3], atol=1e-9)
        # HALCON pose files, both directions, through chaincal's reader
        np.testing.assert_allclose(read_halcon_pose(_get(c, f"{base}/halcon-base-in-cam").text), H, atol=1e-6)
        np.testing.assert_allclose(read_halcon_pose(_get(c, f"{base}/halcon-cam-in-base").text), Hi, atol=1e-6)
        np.testing.assert_allclose(inv_H(Hi), H, atol=1e-9)
        # intrinsics: OpenCV YAML and ROS camera_info, per camera, against the session's cameras
        cams = _get(c, f"/api/sessions/{sid}").json()["cameras"]
        for key in ("aux", "robot"):
            y = _get(c, f"{base}/camera-opencv/{key}").text
            fs = cv2.FileStorage(y, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
            K = fs.getNode("camera_matrix").mat()
            fs.release()
            ci = yaml.safe_load(_get(c, f"{base}/camera-info/{key}").text)
            np.testing.assert_allclose(np.reshape(ci["camera_matrix"]["data"], (3, 3)), K, atol=1e-9)
            imp_cv, imp_ros = read_camera_file(y, f"{key}.yml"), read_camera_file(yaml.safe_dump(ci), f"{key}.yaml")
            np.testing.assert_allclose(imp_cv.camera["K"], K, atol=1e-9)
            np.testing.assert_allclose(imp_ros.camera["K"], K, atol=1e-9)
            assert (imp_cv.camera["width"], imp_cv.camera["height"]) == (ci["image_width"], ci["image_height"])
            np.testing.assert_allclose(cams[key]["spec"]["K"], K, atol=1e-9)
        # metrics CSV: one row per shot, equal to the result's evaluation
        rows = list(csv.DictReader(io.StringIO(_get(c, f"{base}/metrics").text)))
        shots = res["evaluation"]["shots"]
        assert len(rows) == len(shots) == N_SHOTS
        np.testing.assert_allclose([float(r["e_perp_mm"]) for r in rows], [s["e_perp_mm"] for s in shots], rtol=1e-9)
        summ = list(csv.DictReader(io.StringIO(_get(c, f"{base}/metrics-summary").text)))
        e = next(r for r in summ if r["metric"] == "e_perp_mm")
        assert float(e["mean"]) == pytest.approx(res["evaluation"]["summary"]["e_perp_mm"]["mean"], rel=1e-9)
        # PDF report: opens, holds the registration table
        pdf = _get(c, f"{base}/report").content
        assert pdf.startswith(b"%PDF")
        out = tmp_path / "report.pdf"
        out.write_bytes(pdf)
        if shutil.which("pdftotext"):
            text = subprocess.run(["pdftotext", "-layout", str(out), "-"], capture_output=True, text=True,
                                  timeout=60).stdout
            assert re.search(r"registration", text, re.I), text[:2000]
            for n in res["calibration_object"]["registration"]["nests"]:
                assert re.search(rf"\b{re.escape(n)}\b", text)
        if shutil.which("pdftoppm"):
            from pathlib import Path

            dst = Path("test-output/service_results")
            dst.mkdir(parents=True, exist_ok=True)
            subprocess.run(["pdftoppm", "-r", "50", "-png", str(out), str(dst / "report")], check=True, timeout=120)
            assert list(dst.glob("report*.png"))
        # the 3D scene as a self-contained page
        html = _get(c, f"{base}/scene").text
        assert html.lstrip().lower().startswith("<!doctype html") and "__VISER_EMBED_DATA__" in html


def _upload(c, url, name, data, **form):
    return c.post(url, files={"file": (name, data)}, data=form)


def test_imports(server, evaluated):
    sid, res = evaluated
    H = np.asarray(res["H_ccs_rcs"])
    with server.client() as c:
        pose = _get(c, f"/api/sessions/{sid}/downloads/halcon-base-in-cam").content
        r = _upload(c, "/api/imports/halcon-pose", "BaseInCamPose.dat", pose)
        assert r.status_code == 200, r.text
        np.testing.assert_allclose(r.json()["H"], H, atol=1e-6)
        assert r.json()["robot_pose"]["units"] == "mm"
        # a hand-worked HALCON pose: r = 90 0 0 deg (R = Rx(90)), t = 0.1 0.2 0.3 m
        hand = "f 0\nr 90 0 0\nt 0.1 0.2 0.3\n"
        r = _upload(c, "/api/imports/halcon-pose", "hand.dat", hand.encode())
        assert r.status_code == 200, r.text
        np.testing.assert_allclose(r.json()["H"], [[1, 0, 0, 100], [0, 0, -1, 200], [0, 1, 0, 300], [0, 0, 0, 1]],
                                   atol=1e-9)
        # bad pose files: 4xx naming the problem
        for name, data in (("bad.dat", b"f 0\nr 1 2\nt 0 0 0\n"), ("bad.dat", b"hello world\n"),
                           ("bin.dat", b"\x00\x01\x02"), ("empty.dat", b"")):
            r = _upload(c, "/api/imports/halcon-pose", name, data)
            assert 400 <= r.status_code < 500, (name, r.status_code, r.text)
            d = r.json()["detail"]
            assert d["message"] and (d.get("field") or d.get("file")), d
        # cameras: OpenCV YAML and ROS camera_info downloads import back; HALCON with its residual
        y = _get(c, f"/api/sessions/{sid}/downloads/camera-opencv/robot").content
        r = _upload(c, "/api/imports/camera", "robot.yml", y)
        assert r.status_code == 200 and r.json()["source_format"] == "opencv-yaml", r.text
        cam = r.json()["camera"]
        ci = _get(c, f"/api/sessions/{sid}/downloads/camera-info/robot").content
        r = _upload(c, "/api/imports/camera", "robot_info.yaml", ci)
        assert r.status_code == 200 and r.json()["source_format"] == "ros-camera-info", r.text
        np.testing.assert_allclose(r.json()["camera"]["K"], cam["K"], atol=1e-9)
        r = _upload(c, "/api/imports/camera", "robot.dat", DIVISION_DAT.encode())
        assert r.status_code == 200, r.text
        h = r.json()
        assert h["source_format"] == "halcon" and h["n_samples"] > 0
        assert 0 <= h["residual_rms_px"] <= h["residual_max_px"] < 1.0
        np.testing.assert_allclose(h["camera"]["K"][0][0], 0.012 / 2.74e-6, rtol=1e-9)
        # the imported camera is usable in session creation
        sess = _get(c, f"/api/sessions/{sid}").json()
        r = c.post("/api/sessions", json={"robot": {"reflector_rcs": [0, 0, 100]},
                                          "cameras": {"robot": h["camera"]},
                                          "plates": {"P0": sess["object"]["plates"]["P0"]["spec"]},
                                          "reference_plate": "P0"})
        assert r.status_code == 201, r.text
        # bad camera files
        for name, data, form in (("bad.yml", b"%YAML:1.0\n---\nfoo: 1\n", {}),
                                 ("bad.dat", b"Camera:Type: 'area_scan_division';\nFocus: 0.008;\n", {}),
                                 ("x.yml", y, {"n_dist": "7"})):
            r = _upload(c, "/api/imports/camera", name, data, **form)
            assert 400 <= r.status_code < 500, (name, r.status_code, r.text)
            d = r.json()["detail"]
            assert d["message"] and (d.get("field") or d.get("file")), d


def test_study_tables_equal_recomputation(server, computed, evaluated):
    from chaincal.bundle import load_bundle
    from chaincal.studies import StudyGroup, calibration_from_result, compute_study

    ev_sid, _ = evaluated
    groups = {f"Scene {k}": v for k, v in computed.items()}
    body = {"name": "Scene A vs Scene B", "groups": [
        {"name": g, "evaluation_session_id": ev_sid, "members": [{"session_id": sid} for sid, _ in v]}
        for g, v in groups.items()]}
    with server.client() as c:
        r = c.post("/api/studies", json=body)
        assert r.status_code == 201, r.text
        url = r.json()["url"]
        doc = _get(c, url).json()
        assert [s["name"] for s in _get(c, "/api/studies").json()] == ["Scene A vs Scene B"]
        # independent recomputation from the per-session results and the evaluation bundle
        ev_bundle = load_bundle(simulated("A", EVAL_SEED, 0.25, 1, N_SHOTS, robot_seed=ROBOT_SEED)).bundle
        names = {(m["session_id"]): n for n, m in doc["members"].items()}
        ref = compute_study([StudyGroup(g, [calibration_from_result(res, names[sid]) for sid, res in v], "ev")
                             for g, v in groups.items()], {"ev": ev_bundle}, name="Scene A vs Scene B")
        assert doc["format"] == "chaincal-study/1"
        for key in ("precision_table", "accuracy_table"):
            got, want = doc[key], ref[key]
            assert len(got) == len(want) == 2
            for a, b in zip(got, want):
                assert a.keys() == b.keys()
                for k in a:
                    if isinstance(a[k], dict):
                        for kk in a[k]:
                            assert a[k][kk] == pytest.approx(b[k][kk], rel=1e-9, abs=1e-12), (key, k, kk)
                    elif isinstance(a[k], float):
                        assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12), (key, k)
                    elif k != "evaluation_set":
                        assert a[k] == b[k], (key, k)
        acc = {row["group"]: row for row in doc["accuracy_table"]}
        assert acc["Scene A"]["n"] == 4 * N_SHOTS and acc["Scene B"]["n"] == 3 * N_SHOTS
        for g, rg in zip(doc["groups"], ref["groups"]):
            assert len(g["deviation_scatter"]) == len(rg["deviation_scatter"])
            assert len(g["offset_scatter"]) == len(rg["offset_scatter"])
        # plots and the study report
        for p, media in (("precision.svg", "image/svg+xml"), ("accuracy.svg", "image/svg+xml"),
                         ("precision.png", "image/png"), ("accuracy.png", "image/png")):
            r = _get(c, f"{url}/plots/{p}")
            assert r.headers["content-type"].startswith(media)
        assert _get(c, f"{url}/plots/accuracy.png").content.startswith(b"\x89PNG")
        pdf = _get(c, f"{url}/report.pdf").content
        assert pdf.startswith(b"%PDF")
        assert c.get(f"{url}/plots/nope.svg").status_code == 404
        assert c.get(f"{url}/plots/precision.gif").status_code == 404
        # refusals name the field
        bad = [({"name": "x", "groups": [{"name": "g", "members": [{"session_id": 9999}]}]},
                "groups[0].members[0].session_id"),
               ({"name": "x", "groups": [{"name": "g", "members": [{"result_id": 9999}]}]},
                "groups[0].members[0].result_id"),
               ({"name": "x", "groups": [{"name": "g", "members": [{"session_id": computed["B"][0][0]}],
                                          "evaluation_session_id": computed["B"][0][0]}]},
                "groups[0].evaluation_session_id"),
               ({"name": "x", "groups": [{"name": "g", "members": [{"session_id": ev_sid}, {"session_id": ev_sid}]}]},
                "groups[0].members[1]"),
               ({"name": "x", "groups": [{"name": "g", "members": [{"session_id": ev_sid}]},
                                         {"name": "g", "members": [{"session_id": computed["B"][0][0]}]}]},
                "groups")]
        for b, field in bad:
            r = c.post("/api/studies", json=b)
            assert r.status_code == 422 and r.json()["detail"]["field"] == field, (field, r.text)
        r = c.post("/api/studies", json={"name": "x", "groups": [{"name": "g", "members": [{}]}]})
        assert r.status_code == 422
        assert c.get("/api/studies/9999").status_code == 404
        sid2 = c.post("/api/studies", json={"name": "tmp", "groups": [
            {"name": "g", "members": [{"session_id": ev_sid}]}]}).json()["id"]
        assert c.delete(f"/api/studies/{sid2}").status_code == 204
        assert c.get(f"/api/studies/{sid2}").status_code == 404
