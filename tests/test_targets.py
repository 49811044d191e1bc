"""Detection and PnP on real photographs (OpenCV's ChArUco tutorial) and on rendered boards."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from chaincal.errors import DetectionError
from chaincal.geometry import CameraModel, H_from_rvec_tvec
from chaincal.targets import PlateDetection, PlateSpec, detect_plates, estimate_pose, id_ranges_clash, render_plate

DATA = Path(__file__).parent / "data" / "opencv-charuco-tutorial"
BOARD = PlateSpec(squares=(5, 7), square_mm=40, marker_mm=20, dictionary="DICT_6X6_250")


def tutorial_camera():
    fs = cv2.FileStorage(str(DATA / "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
    return CameraModel(fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat(),
                       int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))


@pytest.mark.parametrize("name", ["img_00", "img_01", "img_02", "img_03"])
def test_real_photographs_all_corners_and_pnp_rms(name):
    img = cv2.imread(str(DATA / f"{name}.jpg"))
    det = detect_plates(img, {"B": BOARD})["B"]
    assert det.n == 24 and len(det.marker_ids) == 17
    pose = estimate_pose(det, tutorial_camera(), name)
    assert pose.rms_px < 0.3
    assert 300 < np.linalg.norm(pose.H_cam_plate[:3, 3]) < 500  # board 0.3-0.5 m away (mm)


def test_real_occluded_photograph():
    img = cv2.imread(str(DATA / "chocclusion_original.jpg"))
    det = detect_plates(img, {"B": BOARD})["B"]
    assert det.n == 16 and len(det.marker_ids) == 13


def _render_two_plates(squares=(6, 5), square_mm=20.0, poses=None):
    """Two plates of different id ranges rendered side by side into one image by homography."""
    a = PlateSpec(squares=squares, square_mm=square_mm, marker_mm=0.75 * square_mm, dictionary="DICT_5X5_1000",
                  first_marker_id=0)
    b = PlateSpec(squares=squares, square_mm=square_mm, marker_mm=0.75 * square_mm, dictionary="DICT_5X5_1000",
                  first_marker_id=100)
    poses = poses or ((-160.0, [0.3, 0.2, 0.05]), (40.0, [0.25, -0.3, -0.1]))
    K = np.array([[1200.0, 0, 799.5], [0, 1200, 599.5], [0, 0, 1]])
    cam = CameraModel(K, [], 1600, 1200)
    ss = 4  # supersampling for anti-aliasing
    canvas = np.full((1200 * ss, 1600 * ss), 128, np.uint8)
    # supersampled pixel (X, Y) has its centre at image position ((X + 0.5) / ss - 0.5, ...)
    A = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1]])
    truth = {}
    for spec, name, (x0, rv) in zip((a, b), "AB", poses):
        ppm = 8.0
        tex = render_plate(spec, ppm, margin_mm=10)
        H = H_from_rvec_tvec(rv, [x0, -50.0, 700.0])
        truth[name] = H
        # texture pixel (u, v) -> plate mm (u/ppm - 10, v/ppm - 10) -> image via K [R|t]
        # texture pixel u has its centre at plate x = (u + 0.5) / ppm - 10 mm
        S = np.array([[1 / ppm, 0, 0.5 / ppm - 10], [0, 1 / ppm, 0.5 / ppm - 10], [0, 0, 1]])
        Hom = A @ K @ np.column_stack([H[:3, 0], H[:3, 1], H[:3, 3]]) @ S
        size = (1600 * ss, 1200 * ss)
        warped = cv2.warpPerspective(tex, Hom, size, flags=cv2.INTER_LINEAR, borderValue=0)
        mask = cv2.warpPerspective(np.full_like(tex, 255), Hom, size, flags=cv2.INTER_NEAREST)
        canvas[mask > 0] = warped[mask > 0]
    canvas = cv2.resize(canvas, (1600, 1200), interpolation=cv2.INTER_AREA)
    return {"A": a, "B": b}, cam, canvas, truth


def test_two_plates_in_one_image_identified_by_ids():
    plates, cam, img, truth = _render_two_plates()
    dets = detect_plates(img, plates)
    assert set(dets) == {"A", "B"}
    assert all(0 <= m < 100 for m in dets["A"].marker_ids)
    assert all(100 <= m < 200 for m in dets["B"].marker_ids)
    for name in ("A", "B"):
        pose = estimate_pose(dets[name], cam, "two.png")
        assert pose.rms_px < 0.3
        assert np.linalg.norm(pose.H_cam_plate[:3, 3] - truth[name][:3, 3]) < 3.0


def test_small_3x3_boards_as_a_chain_link():
    """Two 3x3 ChArUco boards (4 corners each) in one image give the link transform."""
    from chaincal.checks import pose_checks
    from chaincal.geometry import inv_H, pose_difference
    from chaincal.targets import PoseLimits

    plates, cam, img, truth = _render_two_plates((3, 3), 40.0, ((-140.0, [0.35, 0.25, 0.05]), (30.0, [0.3, -0.35, -0.1])))
    dets = detect_plates(img, plates)
    assert {k: d.n for k, d in dets.items()} == {"A": 4, "B": 4}
    poses = {k: estimate_pose(dets[k], cam, "small.png") for k in "AB"}  # default: 4 corners suffice
    H_b_a = inv_H(poses["B"].H_cam_plate) @ poses["A"].H_cam_plate
    dt, dr = pose_difference(H_b_a, inv_H(truth["B"]) @ truth["A"])
    assert dt < 2.0 and dr < 0.5, (dt, dr)
    # a bundle asking for 6 corners still takes all 4 corners of these boards
    lim = PoseLimits(min_corners=6, board_corners={k: p.n_corners for k, p in plates.items()})
    assert estimate_pose(dets["A"], cam, "small.png", lim).n == 4
    # ... and the result warns that the poses rest on few corners, naming the chain image
    checks = pose_checks([("chain[0]", "chain image small.png", poses[k]) for k in "AB"], 0.5, 6, 1.5)
    warn = [c for c in checks if c.id == "plates.corners"]
    assert [c.status for c in warn] == ["warn", "warn"] and warn[0].field == "chain[0]" and warn[0].value == 4


@pytest.mark.parametrize("name", ["img_00", "img_01", "img_02", "img_03"])
def test_real_photographs_four_corners_give_the_pose(name):
    """4 non-collinear corners of the tutorial photographs (a small plate's worth) give the
    full board's pose within 5 mm and 1 degree (measured: up to 3.1 mm, 0.53 deg)."""
    from chaincal.geometry import pose_difference

    img = cv2.imread(str(DATA / f"{name}.jpg"))
    det = detect_plates(img, {"B": BOARD})["B"]
    cam = tutorial_camera()
    full = estimate_pose(det, cam, name)
    sel = np.isin(det.ids, [6, 7, 10, 11])  # a 2x2 block of corners in the middle of the board
    small = PlateDetection("B", det.ids[sel], det.corners_px[sel], det.object_mm[sel])
    pose = estimate_pose(small, cam, name)
    dt, dr = pose_difference(pose.H_cam_plate, full.H_cam_plate)
    assert pose.n == 4 and dt < 5.0 and dr < 1.0, (dt, dr)


def test_id_range_clash_is_reported():
    a = PlateSpec(squares=(6, 5), square_mm=20, marker_mm=15, dictionary="DICT_5X5_1000", first_marker_id=0)
    b = PlateSpec(squares=(6, 5), square_mm=20, marker_mm=15, dictionary="DICT_5X5_1000", first_marker_id=10)
    assert id_ranges_clash({"P0": a, "P1": b}) == [("P0", "P1")]


def _det(obj, px):
    return PlateDetection("P1", np.arange(len(obj)), px, obj)


def test_pose_refuses_too_few_corners():
    obj = BOARD.corners_mm()[[0, 1, 4]]
    with pytest.raises(DetectionError, match=r"image x\.png, plate P1: only 3 corners found, at least 4"):
        estimate_pose(_det(obj, np.zeros((3, 2))), tutorial_camera(), "x.png")


def test_min_corners_setting_and_small_boards():
    from chaincal.targets import PoseLimits

    cam = tutorial_camera()
    H = H_from_rvec_tvec([0.3, -0.2, 0.1], [-80, -120, 450])
    obj = BOARD.corners_mm()[[0, 1, 4, 5]]  # 4 non-collinear corners of a 24-corner board
    px = cam.project_H(H, obj)
    # the default minimum is 4 non-collinear corners: the pose is computed and exact
    pose = estimate_pose(_det(obj, px), cam, "x.png")
    np.testing.assert_allclose(pose.H_cam_plate, H, atol=1e-6)
    # a bundle asking for 6 refuses 4 of a big board ...
    lim = PoseLimits(min_corners=6, board_corners={"P1": BOARD.n_corners})
    with pytest.raises(DetectionError, match="only 4 corners found, at least 6 are needed"):
        estimate_pose(_det(obj, px), cam, "x.png", lim)
    # ... but accepts all 4 corners of a 3x3 board
    assert PoseLimits(min_corners=6, board_corners={"P1": 4}).needed("P1") == 4
    assert PoseLimits(min_corners=6, board_corners={"P1": 2}).needed("P1") == 4


def test_pose_refuses_collinear_corners():
    obj = BOARD.corners_mm()[[0, 1, 2, 3, 0, 1, 2, 3]][:8]
    obj = BOARD.corners_mm()[::4][:6]  # corners of one column: collinear
    assert np.linalg.matrix_rank(obj - obj.mean(0), tol=1e-6) == 1
    with pytest.raises(DetectionError, match="collinear"):
        estimate_pose(_det(obj, np.random.default_rng(0).uniform(0, 400, (len(obj), 2))), tutorial_camera(), "x.png")


def test_pose_refuses_high_rms():
    cam = tutorial_camera()
    obj = BOARD.corners_mm()
    px = cam.project_H(H_from_rvec_tvec([0.3, -0.2, 0.1], [-80, -120, 450]), obj)
    px = px + np.random.default_rng(1).normal(scale=4.0, size=px.shape)
    with pytest.raises(DetectionError, match="reprojection RMS .* exceeds"):
        estimate_pose(_det(obj, px), cam, "x.png")


def test_pose_refuses_ippe_flip_ambiguity():
    # a small plate far away, seen almost fronto-parallel, with noise: both IPPE solutions fit
    cam = CameraModel(np.array([[450.0, 0, 320], [0, 450, 240], [0, 0, 1]]), [], 640, 480)
    spec = PlateSpec(squares=(3, 3), square_mm=10, marker_mm=7, dictionary="DICT_4X4_50")
    obj = spec.corners_mm()
    H = H_from_rvec_tvec([0.02, 0.01, 0.0], [-15, -15, 3000])
    px = cam.project_H(H, obj) + np.random.default_rng(2).normal(scale=0.2, size=(4, 2))
    with pytest.raises(DetectionError, match="ambiguous"):
        estimate_pose(PlateDetection("P1", np.arange(4), px, obj), cam, "far.png",
                      limits=__import__("chaincal.targets", fromlist=["PoseLimits"]).PoseLimits(min_corners=4))


def test_header_size_reads_png_jpeg_bmp_without_pil_and_others_with_it():
    """The size check's header reader: PNG, JPEG (baseline and progressive), BMP from a few bytes
    (as PIL reads them), TIFF through PIL; None for what is not an image."""
    import io
    import subprocess
    import sys

    from PIL import Image

    from chaincal.imagefiles import header_size

    img = (np.arange(37 * 53) % 251).astype(np.uint8).reshape(37, 53)
    blobs = [cv2.imencode(".png", img)[1].tobytes(), cv2.imencode(".png", np.dstack([img] * 3))[1].tobytes(),
             cv2.imencode(".png", img.astype(np.uint16) * 200)[1].tobytes(),
             cv2.imencode(".jpg", img)[1].tobytes(),
             cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1].tobytes(),
             cv2.imencode(".bmp", img)[1].tobytes(), cv2.imencode(".tif", img)[1].tobytes()]
    for data in blobs:
        with Image.open(io.BytesIO(data)) as im:
            assert header_size(data) == im.size == (53, 37)
    assert header_size(b"not an image") is None and header_size(b"") is None
    code = ("import sys, cv2, numpy as np; from chaincal.imagefiles import header_size; "
            "img = np.zeros((7, 9), np.uint8); "
            "assert [header_size(cv2.imencode(e, img)[1].tobytes()) for e in ('.png', '.jpg', '.bmp')] == [(9, 7)] * 3; "
            "print('PIL' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "False", p.stderr
