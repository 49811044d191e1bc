"""The main entry point :func:`simulate_scene`, its set-up stages and the aux-camera images.

The stages draw from eight independent random streams (:class:`Streams`) and run in a fixed
order (layout and tracker; chain images; nests; robot captures; heading alignment; evaluation),
which fixes the order of the draws within each stream (image noise and tracker readings are
shared by several stages): a seed always renders the same bundle, byte for byte. Keep that
order when changing a stage. Frames and units as in :mod:`chaincal.simulate`.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from ..errors import DetectionError
from ..geometry import CameraModel, Rz_deg, inv_H, make_H, transform_points
from ..targets import detect_plates, estimate_pose
from .cameras import NEST_OFFSET_MM, aux_camera, print_scales, robot_camera, stated_camera, stated_std_deviations
from .layout import nest_camera, plate_centre, plate_layout, sample_chain_camera
from .readings import Floor, Readings, Setup, Streams, as_list
from .render import ScenePlate, new_scene, render_view
from .robot import evaluation_block, heading_readings, make_robot, robot_captures

BUNDLE_FORMAT = "chaincal-bundle/1"
NEST_NAMES = ["r", "g", "b"]


# --------------------------------------------------------------------------------------------
# Stages: tracker, truth and bundle headers, chain and nest images
# --------------------------------------------------------------------------------------------
def _place_tracker(plates: list[ScenePlate], rng: np.random.Generator) -> np.ndarray:
    """H_w_tcs (4, 4): a levelled tracker 3-5 m from the plates' centroid, arbitrary heading."""
    phi = rng.uniform(-180, 180)
    dist_t = rng.uniform(3000, 5000)
    centroid = np.mean([plate_centre(p) for p in plates], axis=0)
    origin = centroid + np.array([dist_t * math.cos(math.radians(phi)),
                                  dist_t * math.sin(math.radians(phi)), 0.0])
    origin[2] = rng.uniform(1200, 1600)
    psi = float(rng.uniform(-180, 180))
    return make_H(Rz_deg(psi), origin)


def _reference_nests(p0: ScenePlate) -> tuple[np.ndarray, np.ndarray]:
    """(nest surface centres (3, 3), reflector centres (3, 3)) [mm, PCS of P0].

    The reflector centres sit ``NEST_OFFSET_MM`` in front of the surface (-z is the front).
    """
    nests_surface = np.column_stack([p0.nests_mm, np.zeros(3)])
    nests_p0 = nests_surface - np.array([0.0, 0.0, NEST_OFFSET_MM])  # reflector centres, -z = front
    return nests_surface, nests_p0


def _truth_frames(scene: str, seed: int, scale: float, noise: bool, H_w_tcs: np.ndarray,
                  plates: list[ScenePlate], nests_surface: np.ndarray, nests_p0: np.ndarray) -> dict:
    """The truth's header: set-up, plate poses (TCS, P0, links) and the nests (P0 and TCS)."""
    p0, pn = plates[0], plates[-1]
    H_tcs_w = inv_H(H_w_tcs)
    truth: dict = {"scene": scene, "seed": int(seed), "scale": float(scale), "noise": bool(noise),
                   "frames": "H_a_b maps points of frame b into frame a; mm",
                   "H_w_tcs": as_list(H_w_tcs)}
    truth["H_tcs_p"] = {p.name: as_list(H_tcs_w @ p.H_w_p) for p in plates}
    H_tcs_p0 = H_tcs_w @ p0.H_w_p
    truth["H_p0_tcs"] = as_list(inv_H(H_tcs_p0))
    truth["H_pn_p0"] = as_list(inv_H(pn.H_w_p) @ p0.H_w_p)
    truth["plate_links"] = {f"{a.name}->{b.name}": as_list(inv_H(b.H_w_p) @ a.H_w_p)
                            for a, b in zip(plates[:-1], plates[1:])}
    truth["nests_p0"] = {k: as_list(v) for k, v in zip(NEST_NAMES, nests_p0)}
    truth["nest_surface_p0"] = {k: as_list(v) for k, v in zip(NEST_NAMES, nests_surface)}
    truth["reflector_offset_mm"] = NEST_OFFSET_MM
    nests_tcs = transform_points(H_tcs_p0, nests_p0)
    truth["nests_tcs"] = {k: as_list(v) for k, v in zip(NEST_NAMES, nests_tcs)}
    return truth


def _stated_cameras(scene: str, seed: int, cams: dict[str, CameraModel], scale: float,
                    intrinsics_error: bool) -> dict:
    """The cameras as the bundle states them: with their ``std_deviations`` and, with
    ``intrinsics_error``, intrinsics off by a draw of them (own stream of the seed)."""
    rng = np.random.default_rng([int(seed), 21, 0 if scene == "A" else 1]) if intrinsics_error else None
    return {name: stated_camera(cam, stated_std_deviations(cam, scale), rng) for name, cam in cams.items()}


def _session_header(scene: str, seed: int, cameras: dict, plates: list[ScenePlate]) -> dict:
    """The bundle's header: format, name, units, cameras, nominal plates, reference plate."""
    session: dict = {
        "format": BUNDLE_FORMAT,
        "name": f"Scene {scene} seed {seed}",
        "units": {"length": "mm", "angle": "deg"},
        "cameras": cameras,
        "plates": {p.name: p.spec.model_dump(mode="json") for p in plates},
        "reference_plate": plates[0].name,
    }
    for v in session["plates"].values():
        v["squares"] = list(v["squares"])
    return session


def _chain_images(st: Setup, scene: str, images_per_link: int) -> tuple[list, list, list[float]]:
    """Render the auxiliary-camera chain images (``chain/NN.png``), pair by pair of plates.

    Returns
    -------
    (bundle ``chain`` entries, truth entries with ``H_tcs_acs`` (4, 4), render times [s])
    """
    plates = st.plates
    sides = {"A": ["front", "front"], "B": ["back", "top", "front"]}[scene]
    chain, truth_chain = [], []
    k_img = 0
    t_chain = []
    for i, (a, b) in enumerate(zip(plates[:-1], plates[1:])):
        for _ in range(max(1, int(images_per_link))):
            k_img += 1
            t0 = time.perf_counter()
            H_w_acs, img = _usable_chain_view(st, a, b, sides[i])
            rel = f"chain/{k_img:02d}.png"
            st.write(rel, img)
            t_chain.append(time.perf_counter() - t0)
            chain.append({"image": rel, "camera": "aux", "plates": [a.name, b.name]})
            truth_chain.append({"image": rel, "plates": [a.name, b.name],
                                "H_tcs_acs": as_list(st.H_tcs_w @ H_w_acs)})
    return chain, truth_chain, t_chain


#: Views drawn for one chain image before keeping the first (a view is redrawn when a plate of
#: its link gives no usable pose in the rendered image, e.g. too few corners detected).
CHAIN_VIEW_ATTEMPTS = 8


def _usable_chain_view(st: Setup, a: ScenePlate, b: ScenePlate, side: str) -> tuple[np.ndarray, np.ndarray]:
    """(H_w_acs (4, 4), rendered image) of an auxiliary view in which both plates of the link are
    detected with a usable pose, as the pipeline will search them; redrawn otherwise.

    A view whose first draw is usable is the one an earlier simulator rendered (same draws), so
    seeds whose chain images were all usable give the same bundle, byte for byte. When no draw of
    :data:`CHAIN_VIEW_ATTEMPTS` is usable (images too small to detect anything, e.g. scale 0.1
    for geometry-only tests) the first one is kept.
    """

    specs = {a.name: a.spec, b.name: b.spec}
    first = None
    for _ in range(CHAIN_VIEW_ATTEMPTS):
        H_w_acs = sample_chain_camera(st.cam_aux, a, b, st.plates, side, st.rng.aux)
        img = render_view(st.cam_aux, inv_H(H_w_acs), st.plates, st.rng.img, st.noise)
        first = first or (H_w_acs, img)
        dets = detect_plates(img, specs)
        try:
            for name in specs:
                if name not in dets:
                    raise DetectionError(f"plate {name} not found")
                estimate_pose(dets[name], st.cam_aux, "chain view")
        except DetectionError:
            continue
        return H_w_acs, img
    return first


def _nest_stereo(st: Setup, nests_p0: np.ndarray) -> tuple[dict, list]:
    """Render three auxiliary images of P0 (``nests/NN.png``) with the nests' pixel positions.

    ``nests_p0`` (3, 3) are the reflector centres [mm, PCS of P0]; the pixel positions are those
    of the nest *surface* centres (reflector centre + ``NEST_OFFSET_MM`` e_z), read with noise.

    Returns
    -------
    (bundle ``nest_stereo`` block, truth entries with ``H_tcs_acs`` (4, 4) and exact pixels)
    """
    cam_aux, p0 = st.cam_aux, st.p0
    (st.out_dir / "nests").mkdir(parents=True, exist_ok=True)
    images, truth_nests = [], []
    for k in range(3):
        H_w_acs = nest_camera(cam_aux, p0, k, st.plates, st.rng.nest)
        img = render_view(cam_aux, inv_H(H_w_acs), st.plates, st.rng.img, st.noise)
        rel = f"nests/{k + 1:02d}.png"
        st.write(rel, img)
        H_acs_p0 = inv_H(H_w_acs) @ p0.H_w_p
        # nests_px: the nest *surface* centre = reflector centre + D e_z(P0)
        uv = cam_aux.project_H(H_acs_p0, nests_p0 + np.array([0.0, 0.0, NEST_OFFSET_MM]))
        images.append({"image": rel,
                       "nests_px": {n: as_list(st.read.px(uv[j])) for j, n in enumerate(NEST_NAMES)}})
        truth_nests.append({"image": rel, "H_tcs_acs": as_list(st.H_tcs_w @ H_w_acs),
                            "nests_px": {n: as_list(uv[j]) for j, n in enumerate(NEST_NAMES)}})
    block = {"camera": "aux", "reflector_offset_mm": NEST_OFFSET_MM, "images": images}
    return block, truth_nests

def _write_bundle(out_dir: Path, session: dict, truth: dict, plates: list[ScenePlate],
                  factors: dict[str, float], timings: dict[str, float]) -> None:
    """Complete the truth (timings, printed and nominal plates, cameras); write both JSON files."""
    truth["timings"] = timings
    truth["plates"] = {p.name: {**p.printed.model_dump(mode="json"), "squares": list(p.printed.squares)}
                       for p in plates}
    truth["plates_nominal"] = session["plates"]
    truth["plate_scale"] = factors
    truth["cameras"] = session["cameras"]
    (out_dir / "session.json").write_text(json.dumps(session, indent=2))
    (out_dir / "truth.json").write_text(json.dumps(truth, indent=2))


# --------------------------------------------------------------------------------------------
# Main entry point
# --------------------------------------------------------------------------------------------
def simulate_scene(scene: str, seed: int, out_dir: Path, scale: float = 1.0, captures: int = 1,
                   shots: int = 0, images_per_link: int = 1, nest_stereo: bool = False,
                   imu: bool = False, shot_images: bool = False, noise: bool = True,
                   robot_seed: int | None = None, print_scale: dict[str, float] | None = None,
                   print_scale_spread: float = 0.0, capture_spread_mm: float = 100.0,
                   floor_tilt_deg: float = 0.0, intrinsics_error: bool = False) -> dict:
    """Render a synthetic ``chaincal-bundle/1`` folder of Scene A or B and return the truth.

    Parameters
    ----------
    scene : "A" (P0 -> P1 -> P2, ~0.9 m, 2 chain images) or "B" (P0 turned ~180 deg,
        P0 -> P1 -> P2 -> P3, ~1.3 m, 3 chain images).
    seed : random seed; plate layout, robot mount, camera poses and noise follow from it.
    out_dir : output folder (created). Writes ``session.json``, ``truth.json``,
        ``chain/NN.png``, ``robot/NN.png`` and, when asked, ``nests/NN.png``, ``eval/NN.png``.
    scale : image scale factor applied to width, height, fx, fy, cx, cy of both cameras.
    captures : number K of robot captures of the observed plate (robot pose varied by
        +-``capture_spread_mm`` and +-5 deg).
    shots : number M of evaluation shots of a tracker-measured reference point (0: no
        ``evaluation`` block).
    images_per_link : chain images per pair of adjacent plates.
    nest_stereo : write a ``nest_stereo`` block (aux images of P0 with nest pixel positions)
        instead of ``nests_in_reference_plate``.
    imu : robot poses carry ``imu_yaw_deg`` (= yaw - heading offset) instead of ``yaw_deg``, and
        a ``heading_alignment`` block with ~12 readings of the robot turning on the spot.
    shot_images : also render an image per evaluation shot with the reference mark.
    noise : add measurement noise (tracker, yaw, pixel readings) and image noise. With
        ``noise=False`` all readings are exact.
    robot_seed : if given, the robot (camera mount H_rcs_ccs, reflector lever arm) depends on
        this seed only, so that bundles of different seeds calibrate the same robot (studies).
    print_scale : print scale factor by plate name (e.g. ``{"P0": 0.9963, "P2": 1.002}``):
        the plate is printed that much larger than the bundle states (see :func:`print_scales`).
    print_scale_spread : random print error of the other plates, uniform in ``+-spread``
        (e.g. 0.003), drawn from its own stream of ``seed``.
    capture_spread_mm : half range of the robot position between captures (x and y, uniform);
        a wider spread makes the plates' print scales observable (docs/adjustment.md).
    floor_tilt_deg : the floor tilts every robot pose (captures and evaluation shots) by a
        common (pitch, roll) plus one per pose, each normal with ``floor_tilt_deg / sqrt 2`` per
        axis (own stream); the readings stay those of a level robot, the bundle states
        ``robot.floor_tilt_sigma_deg``.
    intrinsics_error : the bundle's intrinsics are a calibration's estimate, off by a draw of the
        ``std_deviations`` it states (every bundle states them); the images are rendered with the
        true cameras (``truth.json`` ``cameras_true``).

    Returns
    -------
    dict
        The truth (also written to ``truth.json``): ``H_ccs_rcs``, ``H_pn_p0``, ``H_p0_tcs``,
        ``H_tcs_p`` (per plate), ``captures[k].H_tcs_rcs``, ``chain[i].H_tcs_acs``,
        ``nests_p0``, ``heading_offset_deg``, ``reference_point_tcs``, ``plate_scale`` (factor
        per plate), ``plates`` (the printed sizes; the bundle has the nominal ones) ... (4x4 as
        nested lists).
    """
    if scene not in ("A", "B"):
        raise ValueError(f"unknown scene {scene!r}; use 'A' or 'B'")
    factors = print_scales(scene, seed, print_scale, print_scale_spread)
    out_dir = Path(out_dir)
    (out_dir / "chain").mkdir(parents=True, exist_ok=True)
    (out_dir / "robot").mkdir(parents=True, exist_ok=True)
    rng = Streams.spawn(scene, seed)
    new_scene()  # textures of an earlier scene in this process would change the images
    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    cam_aux = aux_camera(scale)
    cam_rob = robot_camera(scale)
    plates = plate_layout(scene, rng.layout)
    for p in plates:  # printed at the true scale; the layout (poses, nests) stays nominal
        p.print_scale = factors[p.name]
    H_w_tcs = _place_tracker(plates, rng.layout)
    heading_offset = float(np.round(rng.imu.uniform(-170, 170), 1)) if imu else 0.0
    if not (math.isfinite(floor_tilt_deg) and 0.0 <= floor_tilt_deg <= 2.0):
        raise ValueError(f"floor tilt must be between 0 and 2 deg (got {floor_tilt_deg!r})")
    floor = Floor(np.random.default_rng([int(seed), 21, 2 if scene == "A" else 3]), float(floor_tilt_deg))
    st = Setup(out_dir, cam_aux, cam_rob, plates, inv_H(H_w_tcs), rng,
                Readings(rng.track, noise, imu, heading_offset), noise, floor)

    nests_surface, nests_p0 = _reference_nests(st.p0)
    truth = _truth_frames(scene, seed, scale, noise, H_w_tcs, plates, nests_surface, nests_p0)
    session = _session_header(scene, seed, _stated_cameras(scene, seed, {"aux": cam_aux, "robot": cam_rob},
                                                           scale, intrinsics_error), plates)
    truth["cameras_true"] = {"aux": cam_aux.to_dict(), "robot": cam_rob.to_dict()}
    truth["floor_tilt"] = {"sigma_deg": float(floor_tilt_deg), "common_deg": list(floor.common)}

    session["chain"], truth["chain"], t_chain = _chain_images(st, scene, images_per_link)
    timings["chain_image_s"] = float(np.mean(t_chain))

    if nest_stereo:
        session["nest_stereo"], truth["nest_stereo"] = _nest_stereo(st, nests_p0)
    else:
        session["nests_in_reference_plate"] = {k: as_list(v) for k, v in zip(NEST_NAMES, nests_p0)}
    nests_tcs = transform_points(st.H_tcs_w @ st.p0.H_w_p, nests_p0)
    session["tracker"] = {"nests": {k: as_list(st.read.track(v)) for k, v in zip(NEST_NAMES, nests_tcs)}}

    rob = make_robot(st, robot_seed)
    truth.update({"H_ccs_rcs": as_list(inv_H(rob.H_rcs_ccs)), "H_rcs_ccs": as_list(rob.H_rcs_ccs),
                  "reflector_rcs": as_list(rob.reflector_rcs), "heading_offset_deg": heading_offset})
    session["robot"] = {"reflector_rcs": as_list(rob.reflector_rcs)}
    if floor_tilt_deg > 0:
        session["robot"]["floor_tilt_sigma_deg"] = float(floor_tilt_deg)
    session["captures"], truth["captures"], t_rob = robot_captures(st, rob, captures, capture_spread_mm)
    if t_rob:
        timings["robot_image_s"] = float(np.mean(t_rob))

    if imu:
        session["heading_alignment"], truth["heading_alignment"] = heading_readings(st, rob)

    if shots > 0:
        truth["reference_point_tcs"], session["evaluation"], truth["evaluation"] = evaluation_block(
            st, rob, shots, shot_images)

    timings["total_s"] = time.perf_counter() - t_start
    _write_bundle(out_dir, session, truth, plates, factors, timings)
    return truth
