"""Render one more observation into an existing simulated bundle: a chain image, a robot
capture, a nest stereo image or an evaluation shot.

The observation is given as the next-best-view guidance (:mod:`chaincal.guidance`) suggests it:

* a chain image: ``{"kind": "chain_image", "plate": "P1", "plates": ["P1", "P2"], "camera":
  "aux", "H_plate_camera": 4x4}``, the camera pose in the frame of ``plate`` (mm). The operator
  places the camera relative to the real plate, so the image is rendered from the *true* plate
  pose composed with ``H_plate_camera``;
* a robot capture: ``{"kind": "capture", "robot_pose": {"reflector_tcs": [x, y, z], "yaw_deg":
  a}}`` in the tracker frame (the robot is driven until its reflector reads there). The true
  robot pose follows from the true lever arm; the bundle gets the tracker and heading readings
  with the simulator's noise;
* a nest stereo image: ``{"kind": "nest_stereo", "plate": "P0", "camera": "aux", "H_plate_camera":
  4x4}`` (bundles simulated with ``--nest-stereo``): rendered like a chain image of the reference
  plate, appended to ``nest_stereo.images`` with the nests' surface centres projected and read
  with the simulator's pick noise (as :func:`chaincal.simulate.scene._nest_stereo` does);
* an evaluation shot: ``{"kind": "shot", "robot_pose": {...}}`` like a capture (bundles simulated
  with ``--shots N``): the reference point's pixel (with pick noise) and the pose readings are
  appended to ``evaluation.shots`` (an ``eval/NN.png`` image with the mark when the bundle's
  shots have images).

The scene is rebuilt from ``truth.json`` (plate poses in TCS, printed sizes, cameras, robot
mount). Frames and units as in :mod:`chaincal.simulate`; W is the TCS here.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from ..bundle import CameraSpec
from ..geometry import Rz_deg, inv_H, make_H, transform_points
from ..targets import PlateSpec
from .cameras import PIXEL_SIGMA, YAW_SIGMA_DEG, tracker_sigma_mm
from .render import ScenePlate, new_scene, render_view
from .visibility import in_image, plate_detectable

REF_MARGIN_MM, PLATE_MARGIN_MM = 32.0, 20.0  # the white borders of the scenes' plates (layout)
NEST_RANGES = (15.0, 60.0)  # view angles of the simulator's nest stereo images [deg]
SHOT_DEPTH_MM = (1400.0, 4600.0)  # the simulator's evaluation shots: reference point 1.5-4.5 m away


def truth_plates(truth: dict) -> list[ScenePlate]:
    """The scene's plates in the TCS (true poses, printed at their true scale)."""
    nominal = truth["plates_nominal"]
    out = []
    for k, (name, H) in enumerate(truth["H_tcs_p"].items()):
        spec = PlateSpec(**nominal[name])
        nests = np.zeros((0, 2))
        if k == 0 and truth.get("nest_surface_p0"):
            nests = np.array([v[:2] for v in truth["nest_surface_p0"].values()], float)
        out.append(ScenePlate(name, spec, np.array(H, float), REF_MARGIN_MM if k == 0 else PLATE_MARGIN_MM,
                              nests, 0.95, float(truth.get("plate_scale", {}).get(name, 1.0))))
    return out


def _next_name(folder: Path, sub: str) -> str:
    k = 1
    while (folder / sub / f"{k:02d}.png").exists():
        k += 1
    return f"{sub}/{k:02d}.png"


def _scene_view(session: dict, truth: dict, view: dict):
    """``(camera name, H_w_cam (4, 4), plates it must see, plates, H_tcs_rcs or None)`` of a view
    in the true scene (W = TCS); ValueError naming the field when it is malformed or not seen."""
    plates = truth_plates(truth)
    by_name = {p.name: p for p in plates}
    kind = view.get("kind")
    H_tcs_rcs = None
    if kind == "chain_image":
        plate = view.get("plate")
        if plate not in by_name:
            raise ValueError(f"view.plate {plate!r}: the bundle has plates {', '.join(by_name)}")
        names = view.get("plates") or []
        if len(names) != 2 or any(n not in by_name for n in names):
            raise ValueError("view.plates: give the two plates of the link, e.g. ['P1', 'P2']")
        cam_name = view.get("camera") or "aux"
        H_pc = np.array(view.get("H_plate_camera"), float)
        if H_pc.shape != (4, 4):
            raise ValueError("view.H_plate_camera: a 4x4 camera pose in the plate's frame [mm]")
        H_w_cam = by_name[plate].H_w_p @ H_pc
        targets, ranges = list(names), (18.0, 65.0)
    elif kind == "nest_stereo":
        if not truth.get("nest_surface_p0") or "nest_stereo" not in session:
            raise ValueError("view.kind 'nest_stereo': the bundle's nests do not come from stereo images "
                             "(simulate it with --nest-stereo)")
        ref = plates[0].name
        if view.get("plate", ref) != ref:
            raise ValueError(f"view.plate {view.get('plate')!r}: nest stereo images show the reference plate {ref}")
        cam_name = view.get("camera") or session["nest_stereo"].get("camera") or "aux"
        H_pc = np.array(view.get("H_plate_camera"), float)
        if H_pc.shape != (4, 4):
            raise ValueError("view.H_plate_camera: a 4x4 camera pose in the plate's frame [mm]")
        H_w_cam = plates[0].H_w_p @ H_pc
        targets, ranges = [ref], NEST_RANGES
    elif kind in ("capture", "shot"):
        rp = view.get("robot_pose") or {}
        try:
            refl = np.array(rp["reflector_tcs"], float).reshape(3)
            yaw = float(rp["yaw_deg"])
        except (KeyError, TypeError, ValueError):
            raise ValueError("view.robot_pose: give reflector_tcs [x, y, z] mm and yaw_deg") from None
        R = Rz_deg(yaw)
        H_tcs_rcs = make_H(R, refl - R @ np.array(truth["reflector_rcs"], float))
        cam_name = "robot"
        H_w_cam = H_tcs_rcs @ np.array(truth["H_rcs_ccs"], float)
        targets, ranges = ([plates[-1].name], (15.0, 60.0)) if kind == "capture" else ([], None)
    else:
        raise ValueError(f"view.kind {kind!r}: use 'chain_image', 'capture', 'nest_stereo' or 'shot'")
    if cam_name not in session["cameras"]:
        raise ValueError(f"view.camera {cam_name!r}: the bundle has cameras {', '.join(session['cameras'])}")
    cam = CameraSpec(**session["cameras"][cam_name]).model_obj()
    for n in targets:
        if not plate_detectable(cam, H_w_cam, by_name[n], plates, ranges):
            raise ValueError(f"plate {n} would not be seen whole and decodable from this view")
    if kind == "nest_stereo":
        surf = transform_points(plates[0].H_w_p, _nest_surface(truth))
        if not in_image(cam, transform_points(inv_H(H_w_cam), surf)):
            raise ValueError("the nests would not all be in the image from this view")
    if kind == "shot":
        if "reference_point_tcs" not in truth or not session.get("evaluation"):
            raise ValueError("view.kind 'shot': the bundle has no evaluation (simulate it with --shots N)")
        p_c = transform_points(inv_H(H_w_cam), np.array(truth["reference_point_tcs"], float))
        if not (SHOT_DEPTH_MM[0] < p_c[0, 2] < SHOT_DEPTH_MM[1] and in_image(cam, p_c, 0.05)):
            raise ValueError(f"the reference point would not be in the image {SHOT_DEPTH_MM[0]:.0f}-"
                             f"{SHOT_DEPTH_MM[1]:.0f} mm away from this robot pose")
    return cam_name, cam, H_w_cam, targets, plates, H_tcs_rcs


def _nest_surface(truth: dict) -> np.ndarray:
    """The nests' surface centres (N, 3) [mm, P0], in the order of ``nest_surface_p0``."""
    return np.array(list(truth["nest_surface_p0"].values()), float)


def _marks(view: dict, truth: dict) -> list | None:
    """The reference mark of an evaluation shot's image (W = TCS), else None."""
    if view.get("kind") == "shot":
        return [(np.array(truth["reference_point_tcs"], float), 6.0)]
    return None


def render_suggested(bundle_dir: Path, view: dict, seed: int = 0, noise: bool = True):
    """Render ``view`` in the true scene of a simulated bundle without changing it.

    Returns
    -------
    (image (height, width) uint8, camera name, names of the plates the view must show)
    """
    folder = Path(bundle_dir)
    session = json.loads((folder / "session.json").read_text())
    truth = json.loads((folder / "truth.json").read_text())
    cam_name, cam, H_w_cam, targets, plates, _ = _scene_view(session, truth, view)
    rng = np.random.default_rng([int(seed), 2025])
    new_scene()  # as the command line renders it, whatever this process rendered before
    shown = [] if view.get("kind") == "shot" else plates
    return render_view(cam, inv_H(H_w_cam), shown, rng, noise, marks=_marks(view, truth)), cam_name, targets


def add_view(bundle_dir: Path, view: dict, seed: int = 0, noise: bool = True) -> dict:
    """Render ``view`` (a chain image, capture, nest stereo image or shot; module docstring) into
    the bundle folder.

    Parameters
    ----------
    bundle_dir : a folder written by :func:`chaincal.simulate.simulate_scene` (``session.json``
        and ``truth.json``); both are updated, the image is written beside the others.
    view : the observation (a next-best-view candidate).
    seed : seed of the image noise and the readings' noise.
    noise : add image and reading noise.

    Returns
    -------
    dict: the bundle entry added (``chain[]``, ``captures[]``, ``nest_stereo.images[]`` or
    ``evaluation.shots[]``).

    Raises
    ------
    ValueError naming the field when the view is malformed, its plates would not be seen whole
    and decodable (the simulator's rules), its nests or reference point not in the image, or the
    bundle has no nest stereo block or evaluation for such a view.
    """
    folder = Path(bundle_dir)
    session = json.loads((folder / "session.json").read_text())
    truth = json.loads((folder / "truth.json").read_text())
    cam_name, cam, H_w_cam, targets, plates, H_tcs_rcs = _scene_view(session, truth, view)
    kind = view["kind"]
    rng = np.random.default_rng([int(seed), 2025])
    new_scene()  # as the command line renders it, whatever this process rendered before
    rel = None
    if kind != "shot" or any("image" in sh for sh in session["evaluation"]["shots"]):
        img = render_view(cam, inv_H(H_w_cam), [] if kind == "shot" else plates, rng, noise,
                          marks=_marks(view, truth))
        sub = {"chain_image": "chain", "capture": "robot", "nest_stereo": "nests", "shot": "eval"}[kind]
        rel = _next_name(folder, sub)
        (folder / sub).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / rel), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if kind == "nest_stereo":
        H_cam_p0 = inv_H(H_w_cam) @ plates[0].H_w_p
        uv = cam.project(transform_points(H_cam_p0, _nest_surface(truth)))
        names = list(truth["nest_surface_p0"])
        read = uv + (rng.normal(0.0, PIXEL_SIGMA, uv.shape) if noise else 0.0)
        entry = {"image": rel, "nests_px": {n: read[j].tolist() for j, n in enumerate(names)}}
        if cam_name != session["nest_stereo"].get("camera"):
            entry["camera"] = cam_name
        session["nest_stereo"]["images"].append(entry)
        truth.setdefault("nest_stereo", []).append({"image": rel, "H_tcs_acs": H_w_cam.tolist(),
                                                    "nests_px": {n: uv[j].tolist() for j, n in enumerate(names)}})
    elif kind == "shot":
        p_ref = np.array(truth["reference_point_tcs"], float)
        uv = cam.project(transform_points(inv_H(H_w_cam), p_ref))[0]
        entry = {"point_px": (uv + (rng.normal(0.0, PIXEL_SIGMA, 2) if noise else 0.0)).tolist(),
                 "robot_pose": _pose_reading(session, truth, view, H_tcs_rcs, rng, noise)}
        if rel is not None:
            entry["image"] = rel
        session["evaluation"]["shots"].append(entry)
        truth.setdefault("evaluation", {"shots": []})["shots"].append(
            {"H_tcs_rcs": H_tcs_rcs.tolist(), "point_px": uv.tolist()})
    elif H_tcs_rcs is None:
        entry = {"image": rel, "camera": cam_name, "plates": targets}
        session["chain"].append(entry)
        truth.setdefault("chain", []).append({"image": rel, "plates": targets, "H_tcs_acs": H_w_cam.tolist()})
    else:
        yaw = float(view["robot_pose"]["yaw_deg"])
        p = transform_points(H_tcs_rcs, np.array(truth["reflector_rcs"], float))[0]
        pose = _pose_reading(session, truth, view, H_tcs_rcs, rng, noise)
        entry = {"image": rel, "camera": cam_name, "plate": targets[0], "robot_pose": pose}
        session["captures"].append(entry)
        truth.setdefault("captures", []).append({"image": rel, "H_tcs_rcs": H_tcs_rcs.tolist(), "yaw_deg": yaw,
                                                 "reflector_tcs": p.tolist()})
    (folder / "session.json").write_text(json.dumps(session, indent=2))
    (folder / "truth.json").write_text(json.dumps(truth, indent=2))
    return entry


def _pose_reading(session: dict, truth: dict, view: dict, H_tcs_rcs: np.ndarray, rng, noise: bool) -> dict:
    """The bundle's ``robot_pose`` of the robot at ``H_tcs_rcs``: the reflector read by the
    tracker and the heading (``imu_yaw_deg`` when the bundle's captures have it), with noise."""
    yaw = float(view["robot_pose"]["yaw_deg"])
    p = transform_points(H_tcs_rcs, np.array(truth["reflector_rcs"], float))[0]
    read = p + (rng.normal(0.0, tracker_sigma_mm(float(np.linalg.norm(p))), 3) if noise else 0.0)
    y = yaw + (rng.normal(0.0, YAW_SIGMA_DEG) if noise else 0.0)
    pose = {"reflector_tcs": read.tolist()}
    if any("imu_yaw_deg" in c["robot_pose"] for c in session["captures"]):
        pose["imu_yaw_deg"] = _wrap(y - float(truth.get("heading_offset_deg", 0.0)))
    else:
        pose["yaw_deg"] = _wrap(y)
    return pose


def _wrap(a: float) -> float:
    return float((a + 180.0) % 360.0 - 180.0)


__all__ = ["add_view", "render_suggested", "truth_plates"]
