"""Noise-free (or noisy) synthetic geometry for the pipeline: exact projected corners, exact readings.

Builds a chain of ``n`` links P0 -> ... -> Pn, auxiliary cameras that see each pair, a robot whose
camera sees Pn, and feeds the exact corner projections to the pipeline as detections.
"""

from __future__ import annotations

import numpy as np

from chaincal.bundle import Bundle, ImageSource
from chaincal.geometry import CameraModel, Rz_deg, inv_H, make_H, transform_points
from chaincal.pipeline import DetectionCache
from chaincal.targets import PlateDetection, PlateSpec


def look_at(eye, target, up=(0, 0, 1.0)) -> np.ndarray:
    """H_world_cam of a camera at ``eye`` looking at ``target``: z forward, x right, y down."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_H(np.column_stack([x, y, z]), eye)


def rot_small(rng, deg):
    from scipy.spatial.transform import Rotation
    return Rotation.from_rotvec(np.radians(deg) * rng.normal(size=3) / np.sqrt(3)).as_matrix()


AUX = {"model": "opencv", "width": 5136, "height": 3856,
       "K": [[3428.6, 0, 2570.3], [0, 3428.6, 1925.8], [0, 0, 1]],
       "dist": [-0.21, 0.08, 0.0004, -0.0003, -0.015]}
ROBOT = {"model": "opencv", "width": 5328, "height": 4608,
         "K": [[4379.6, 0, 2660.1], [0, 4379.6, 2306.4], [0, 0, 1]],
         "dist": [-0.08, 0.11, 0.0002, 0.0001, -0.02, 0.001, 0.0, 0.0]}


def plate_spec(i: int, big: bool) -> dict:
    if big:
        return {"kind": "charuco", "squares": [12, 9], "square_mm": 26.0, "marker_mm": 19.0,
                "dictionary": "DICT_5X5_1000", "first_marker_id": 100 * i, "legacy_pattern": False}
    return {"kind": "charuco", "squares": [10, 7], "square_mm": 16.0, "marker_mm": 12.0,
            "dictionary": "DICT_5X5_1000", "first_marker_id": 100 * i, "legacy_pattern": False}


def make_synthetic(n: int, seed: int = 0, corner_noise_px: float = 0.0, tracker_noise_mm: float = 0.0,
                   captures: int = 1, shots: int = 0, nest_stereo: float | None = None):
    """Returns (bundle, detections, truth)."""
    rng = np.random.default_rng(seed)
    names = [f"P{i}" for i in range(n + 1)]
    plates = {p: plate_spec(i, big=(i == n and n > 0)) for i, p in enumerate(names)}
    specs = {p: PlateSpec(**v) for p, v in plates.items()}
    # plates stand upright along the TCS x axis, facing -y (viewers stand at negative y)
    H_tcs_p = {}
    for i, p in enumerate(names):
        c = np.array([2000.0 + 450.0 * i, 3000.0, 800.0 + 40 * rng.normal()])
        facing = Rz_deg(rng.uniform(-25, 25)) @ np.array([0, 1.0, 0])
        H = look_at(c - facing, c)
        H[:3, :3] = H[:3, :3] @ rot_small(rng, 8)
        w, h = specs[p].size_mm
        H = H @ make_H(np.eye(3), [-w / 2, -h / 2, 0])  # board origin at the top-left corner
        H_tcs_p[p] = H
    cams = {"aux": CameraModel(np.array(AUX["K"]), np.array(AUX["dist"]), AUX["width"], AUX["height"]),
            "robot": CameraModel(np.array(ROBOT["K"]), np.array(ROBOT["dist"]), ROBOT["width"], ROBOT["height"])}

    def centre(p):
        w, h = specs[p].size_mm
        return transform_points(H_tcs_p[p], [w / 2, h / 2, 0])[0]

    det_cache: dict[str, dict[str, PlateDetection]] = {}

    def observe(cam: CameraModel, H_cam_tcs, plate_names, image):
        dets = {}
        for p in plate_names:
            obj = specs[p].corners_mm()
            px = cam.project_H(H_cam_tcs @ H_tcs_p[p], obj)
            px = px + rng.normal(scale=corner_noise_px, size=px.shape) if corner_noise_px else px
            dets[p] = PlateDetection(p, np.arange(len(obj)), px, obj)
        det_cache[image] = dets

    chain = []
    for i in range(1, n + 1):
        a, b = names[i - 1], names[i]
        mid = 0.5 * (centre(a) + centre(b))
        eye = mid + np.array([rng.normal(0, 40), -650.0, 150.0 + rng.normal(0, 40)])
        H_tcs_a = look_at(eye, mid)
        img = f"chain/{i:02d}.png"
        observe(cams["aux"], inv_H(H_tcs_a), [a, b], img)
        chain.append({"image": img, "camera": "aux", "plates": [a, b]})

    nests_p0 = {"r": [-12.0, 20.0, -18.0], "g": [172.0, 15.0, -18.0], "b": [80.0, 128.0, -18.0]}
    H_tcs_p0 = H_tcs_p[names[0]]
    nests_tcs = {k: (transform_points(H_tcs_p0, v)[0] + rng.normal(scale=tracker_noise_mm, size=3)
                     if tracker_noise_mm else transform_points(H_tcs_p0, v)[0]).tolist()
                 for k, v in nests_p0.items()}

    stereo = None
    if nest_stereo is not None:  # reflector offset D: surface point = reflector centre + D * z_P0
        imgs = []
        for k, dx in enumerate((-250.0, 260.0, 30.0)):
            c0 = centre(names[0])
            H_tcs_a = look_at(c0 + np.array([dx, -550.0, 120.0 * (k - 1)]), c0)
            H_a_p0 = inv_H(H_tcs_a) @ H_tcs_p0
            img = f"nests/{k + 1:02d}.png"
            observe(cams["aux"], inv_H(H_tcs_a), [names[0]], img)
            px = {m: cams["aux"].project_H(H_a_p0, np.array(v) + [0, 0, nest_stereo])[0].tolist()
                  for m, v in nests_p0.items()}
            imgs.append({"image": img, "nests_px": px})
        stereo = {"camera": "aux", "reflector_offset_mm": nest_stereo, "images": imgs}

    reflector_rcs = np.array([-150.0, 80.0, 600.0])
    # robot camera, fixed on the robot, looking forward (RCS x) and slightly down
    H_rcs_ccs = look_at([250.0, -30.0, 450.0], [1500.0, 0.0, 350.0])
    H_rcs_ccs[:3, :3] = H_rcs_ccs[:3, :3] @ rot_small(rng, 2)
    H_ccs_rcs = inv_H(H_rcs_ccs)
    pn = names[-1]
    target = centre(pn)
    n_normal = H_tcs_p[pn][:3, 2]  # into the board; the robot stands in front of it
    base = target - 1300.0 * n_normal
    yaw0 = np.degrees(np.arctan2(n_normal[1], n_normal[0]))

    def robot_at(k):
        yaw = yaw0 + rng.uniform(-4, 4)
        R = Rz_deg(yaw)
        cam_in_rcs = H_rcs_ccs[:3, 3]
        pos = base - R @ cam_in_rcs + np.array([rng.uniform(-80, 80), rng.uniform(-80, 80), 0.0])
        pos[2] = 0.0 + rng.normal(0, 3)
        H_tcs_rcs = make_H(R, pos)
        H_tcs_rcs[2, 3] = target[2] - (R @ H_rcs_ccs[:3, 3])[2] - 50  # camera about level with the plate
        return H_tcs_rcs, yaw

    caps, true_robot = [], []
    for k in range(captures):
        H_tcs_rcs, yaw = robot_at(k)
        img = f"robot/{k + 1:02d}.png"
        observe(cams["robot"], H_ccs_rcs @ inv_H(H_tcs_rcs), [pn], img)
        refl = transform_points(H_tcs_rcs, reflector_rcs)[0]
        caps.append({"image": img, "camera": "robot", "plate": pn,
                     "robot_pose": {"reflector_tcs": refl.tolist(), "yaw_deg": float(yaw)}})
        true_robot.append(H_tcs_rcs)

    doc = {"format": "chaincal-bundle/1", "name": f"synthetic n={n}",
           "units": {"length": "mm", "angle": "deg"}, "cameras": {"aux": AUX, "robot": ROBOT},
           "plates": plates, "reference_plate": names[0], "nests_in_reference_plate": nests_p0,
           "chain": chain, "tracker": {"nests": nests_tcs}, "robot": {"reflector_rcs": reflector_rcs.tolist()},
           "captures": caps}
    if stereo:
        del doc["nests_in_reference_plate"]
        doc["nest_stereo"] = stereo
    if shots:
        p_ref = target + np.array([0.0, 0.0, 200.0]) - 200.0 * n_normal
        sh = []
        for k in range(shots):
            H_tcs_rcs, yaw = robot_at(k)
            px = cams["robot"].project(transform_points(H_ccs_rcs @ inv_H(H_tcs_rcs), p_ref))[0]
            refl = transform_points(H_tcs_rcs, reflector_rcs)[0]
            sh.append({"point_px": px.tolist(), "robot_pose": {"reflector_tcs": refl.tolist(), "yaw_deg": yaw}})
        doc["evaluation"] = {"reference_point_tcs": p_ref.tolist(), "shots": sh}
    bundle = Bundle.model_validate(doc)
    images = ImageSource.from_dict({k: k.encode() for k in det_cache})
    dets = DetectionCache(bundle, images)
    dets.cache.update(det_cache)
    dets.prefetch = lambda names, report: None
    H_pn_p0 = inv_H(H_tcs_p[pn]) @ H_tcs_p0
    truth = {"H_ccs_rcs": H_ccs_rcs, "H_pn_p0": H_pn_p0, "H_p0_tcs": inv_H(H_tcs_p0), "H_tcs_p": H_tcs_p,
             "robot": true_robot, "doc": doc}
    return bundle, dets, truth
