"""The paper's pipeline: calibration object, tracker registration, robot pose, H_ccs_rcs, evaluation.

Pure core: no web or database code. Entry point for a whole bundle: :func:`run_pipeline`. Robot
poses are in :mod:`chaincal.robot`, the evaluation in :mod:`chaincal.evaluation` (their names
are importable from here too), the checks in :mod:`chaincal.checks`, the choice of the solution
in :mod:`chaincal.solution`.

Frame names: TCS tracker, RCS robot, CCS robot camera, ACS auxiliary camera, plates by their
bundle names (``P0`` ...). ``H_a_b`` maps points from frame b into frame a.
"""

from __future__ import annotations

import copy
import platform
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import cv2
import numpy as np

from . import __version__
from .bundle import Bundle, ImageSource, sha256
from .checks import Check, CheckSettings
from .concurrent_detect import detect_images
from .conventions import pose_conventions
from .errors import ConsistencyError, DetectionError, GeometryError
from .geometry import (CameraModel, Registration, check_not_collinear, inv_H, mean_pose,
                       point_to_line_distance, register_points)
from .imagefiles import header_size
from .targets import PlateDetection, PlatePose, PoseLimits, detect_plates, estimate_pose
# robot poses and the evaluation live in their own modules; their names stay importable from here
from .robot import (HeadingAlignment, align_heading, fit_circle, robot_pose,  # noqa: F401
                    robot_pose_from_reflector)
from .evaluation import (accuracy, accuracy_summary, evaluate_shot, evaluation_shots,  # noqa: F401
                         precision, stats)

RESULT_FORMAT = "chaincal-result/1"
Progress = Callable[[float, str], None]


@dataclass
class PipelineSettings:
    """Tolerances of the pipeline (lengths mm, angles deg, pixels px).

    ``robot_size_mm`` and ``solution`` (``"adjusted"`` or ``"sequential"``: which one the
    top-level ``H_ccs_rcs`` carries when both are good), like ``pose_limits.min_corners``, are
    taken from the bundle's ``settings`` block when it has one.
    """

    pose_limits: PoseLimits = field(default_factory=PoseLimits)
    nest_distance_tolerance_mm: float = 1.0  # plate vs tracker inter-nest distances
    registration_tolerance_mm: float = 0.5  # warn above this per-nest residual
    link_rms_warn_px: float = 0.5
    adjust: bool = True  # add the joint adjustment (``adjusted`` block) to the result
    robot_size_mm: float = 2500.0
    solution: str = "adjusted"
    checks: CheckSettings = field(default_factory=CheckSettings)


# --------------------------------------------------------------------------------------------
# Calibration object: chain of plates
# --------------------------------------------------------------------------------------------
@dataclass
class Link:
    """One chain image: ``H_to_from`` maps points of plate ``frm`` into plate ``to``."""

    index: int
    image: str
    camera: str
    frm: str
    to: str
    H_to_from: np.ndarray
    poses: dict[str, PlatePose]

    def to_dict(self) -> dict:
        return {
            "index": self.index,
            "image": self.image,
            "camera": self.camera,
            "plates": [self.frm, self.to],
            "from": self.frm,
            "to": self.to,
            f"H_{self.to}_{self.frm}": self.H_to_from.tolist(),
            "H_to_from": self.H_to_from.tolist(),
            "corners": {p: pp.n for p, pp in self.poses.items()},
            "rms_px": {p: pp.rms_px for p, pp in self.poses.items()},
            f"H_acs_{self.frm}": self.poses[self.frm].H_cam_plate.tolist(),
            f"H_acs_{self.to}": self.poses[self.to].H_cam_plate.tolist(),
            "detections": {p: pp.detection.to_dict() for p, pp in self.poses.items()},
        }


class DetectionCache:
    """Plate detections per image name: each image is decoded and searched once.

    Subclass (or fill ``self.cache``) to feed synthetic detections to the pipeline. ``sizes``
    holds the (width, height) [px] of the images decoded for it (filled by :meth:`prefetch`, or
    with the detections handed in), which the size check reads instead of the file headers.
    """

    def __init__(self, bundle: Bundle, images: ImageSource):
        self.bundle = bundle
        self.images = images
        self.cache: dict[str, dict[str, PlateDetection]] = {}
        self.sizes: dict[str, tuple[int, int]] = {}

    def prefetch(self, names: Sequence[str], report: Progress) -> None:
        """Decode and detect every image up front, concurrently and with few decoded images alive
        (:func:`chaincal.concurrent_detect.detect_images`), so that a missing or unreadable one
        fails fast.

        Raises
        ------
        ConsistencyError
            An image's size differs from its camera's ``width`` x ``height`` (every image decoded
            for this cache is checked: by its decoded size, else by its header).
        """
        todo = [n for n in names if n not in self.cache]
        self.cache.update(detect_images(self.images, dict(self.bundle.plates), todo, report,
                                        sizes=self.sizes))
        check_image_sizes(self.bundle, self.images, [n for n in names if n in self.sizes or n in todo],
                          self.sizes)

    def get(self, name: str) -> dict[str, PlateDetection]:
        if name not in self.cache:
            self.cache[name] = detect_plates(self.images.decode(name), dict(self.bundle.plates))
        return self.cache[name]


def check_image_sizes(bundle: Bundle, images: ImageSource, names: Sequence[str],
                      sizes: dict[str, tuple[int, int]] | None = None) -> None:
    """Every image must have its camera's size (the intrinsics belong to one resolution).

    Parameters
    ----------
    sizes : image name -> (width, height) [px] of images already decoded; the others are read
        from their file headers (:func:`chaincal.imagefiles.header_size`, a few bytes).

    Raises
    ------
    ConsistencyError
        Naming ``cameras.<camera>.width`` (or ``.height``) and the image.
    """
    cam_of = bundle.image_cameras()
    sizes = sizes or {}
    for n in names:
        spec = bundle.cameras.get(cam_of.get(n, ""))
        if spec is None:
            continue
        size = sizes.get(n) or header_size(images.raw(n))
        if size is not None and size != (spec.width, spec.height):
            cam = cam_of[n]
            which = "width" if size[0] != spec.width else "height"
            raise ConsistencyError(
                f"image {n} is {size[0]}x{size[1]} px but camera {cam} is {spec.width}x{spec.height} px; "
                "give the size the intrinsics were calibrated at (and images of that size)",
                field=f"cameras.{cam}.{which}", file=n)


def plate_poses_in_image(dets: dict[str, PlateDetection], image_name: str, wanted: Sequence[str],
                         camera: CameraModel, limits: PoseLimits,
                         camera_key: str | None = None) -> dict[str, PlatePose]:
    """Poses of the ``wanted`` plates among the detections of one image.

    Raises
    ------
    DetectionError
        A wanted plate was not found (the message says which plates were seen instead).
    """
    out = {}
    for p in wanted:
        if p not in dets:
            seen = ", ".join(f"{k} ({d.n} corners)" for k, d in dets.items()) or "no plate"
            raise DetectionError(
                f"plate {p} not found (seen: {seen}); make sure both plates of the link are in view "
                f"and that plates.{p} describes the printed board", file=image_name,
            )
        try:
            out[p] = estimate_pose(dets[p], camera, image_name, limits)
        except DetectionError as e:
            if e.field is None and camera_key and e.camera_fit:
                e.field = f"cameras.{camera_key}"  # intrinsics (or the plate) do not fit the image
            raise
    return out


@dataclass
class LeftOut:
    """A chain image the run left out: a plate of it has no usable pose, and its link has
    another image that does."""

    index: int
    image: str
    plates: tuple[str, str]
    reason: str

    def check(self) -> Check:
        return Check("chain.images", "warn",
                     f"chain image {self.image} ({self.plates[0]} -> {self.plates[1]}) was left out: "
                     f"{self.reason}. The link's other image(s) were used; retake or remove this one",
                     f"chain[{self.index}]")


def compute_links(bundle: Bundle, dets: DetectionCache, settings: PipelineSettings,
                  progress: Progress | None = None, left_out: list[LeftOut] | None = None) -> list[Link]:
    """``H_pi_pim1 = inv(H_ai_pi) @ H_ai_pim1`` for every usable chain image.

    An image in which a plate of its link has no usable pose is left out (appended to
    ``left_out``) when another image of the same pair of plates is usable; a pair without any
    usable image stops the run with that image's error.

    Raises
    ------
    DetectionError
        Every image of a pair of plates lacks one of its plates (the first such image named).
    """
    links, failed = [], []
    for i, c in enumerate(bundle.chain):
        if progress:
            progress(i / max(len(bundle.chain), 1), f"chain image {i + 1}/{len(bundle.chain)}: {c.image}")
        cam = bundle.cameras[c.camera].model_obj()
        try:
            poses = plate_poses_in_image(dets.get(c.image), c.image, c.plates, cam, settings.pose_limits, c.camera)
        except DetectionError as e:
            failed.append((i, c, e))
            continue
        frm, to = c.plates
        H_to_from = inv_H(poses[to].H_cam_plate) @ poses[frm].H_cam_plate
        links.append(Link(i, c.image, c.camera, frm, to, H_to_from, poses))
    usable = {frozenset((l.frm, l.to)) for l in links}
    for i, c, e in failed:
        if frozenset(c.plates) not in usable:
            raise e
        if left_out is not None:
            left_out.append(LeftOut(i, c.image, (c.plates[0], c.plates[1]), e.message))
    return links


def chain_images_check(left_out: Sequence[LeftOut], n_images: int) -> list[Check]:
    """``chain.images``: a warning per image left out, else a pass."""
    if left_out:
        return [x.check() for x in left_out]
    return [Check("chain.images", "pass", f"every chain image ({n_images}) links its two plates")]


def chain_path(links: Iterable[Link], start: str, goal: str) -> list[str]:
    """Plates from ``start`` to ``goal`` along the links (breadth-first: fewest links).

    Raises
    ------
    ConsistencyError
        No sequence of chain images connects the two plates.
    """
    adj: dict[str, set[str]] = {}
    for l in links:
        adj.setdefault(l.frm, set()).add(l.to)
        adj.setdefault(l.to, set()).add(l.frm)
    prev = {start: None}
    q = deque([start])
    while q:
        u = q.popleft()
        if u == goal:
            break
        for v in sorted(adj.get(u, ())):
            if v not in prev:
                prev[v] = u
                q.append(v)
    if goal not in prev:
        reach = sorted(prev)
        raise ConsistencyError(
            f"no chain of images connects the reference plate {start} to the captured plate {goal} "
            f"(plates reachable from {start}: {', '.join(reach)}); add a chain image that shows "
            f"{goal} together with one of them",
            field="chain",
        )
    path = [goal]
    while path[-1] != start:
        path.append(prev[path[-1]])
    return path[::-1]


def link_transform(links: Sequence[Link], frm: str, to: str) -> np.ndarray:
    """``H_to_from`` from all links between two plates (mean pose if several images)."""
    Hs = [l.H_to_from for l in links if (l.frm, l.to) == (frm, to)]
    Hs += [inv_H(l.H_to_from) for l in links if (l.frm, l.to) == (to, frm)]
    return Hs[0] if len(Hs) == 1 else mean_pose(np.array(Hs))


def chain_transform(links: Sequence[Link], path: Sequence[str]) -> np.ndarray:
    """``H_pn_p0`` along ``path = [P0, P1, ..., Pn]``: product from the left."""
    H = np.eye(4)
    for a, b in zip(path[:-1], path[1:]):
        H = link_transform(links, a, b) @ H
    return H


# --------------------------------------------------------------------------------------------
# Nests and tracker registration
# --------------------------------------------------------------------------------------------
def triangulate_rays(origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares intersection of rays; returns the point (3,) and distances to each ray (N,).

    Parameters
    ----------
    origins : (N, 3) ray origins, directions : (N, 3) unit directions, all in one frame.
    """
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for o, d in zip(origins, directions):
        d = d / np.linalg.norm(d)
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ o
    if np.linalg.cond(A) > 1e8:
        raise GeometryError("the rays are (nearly) parallel; take the stereo images from different positions")
    X = np.linalg.solve(A, b)
    dist = [point_to_line_distance(X - o, d) for o, d in zip(origins, directions)]
    return X, np.array(dist)


def nests_by_stereo(bundle: Bundle, dets: DetectionCache, settings: PipelineSettings) -> tuple[dict, dict]:
    """Reflector centres in P0 [mm] from the nest stereo block, and a report of ray residuals."""
    ns = bundle.nest_stereo
    ref = bundle.reference_plate
    names = None
    rays: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for i, im in enumerate(ns.images):
        cam = bundle.cameras[im.camera or ns.camera].model_obj()
        pose = plate_poses_in_image(dets.get(im.image), im.image, [ref], cam, settings.pose_limits)[ref]
        if names is None:
            names = set(im.nests_px)
        elif set(im.nests_px) != names:
            raise ConsistencyError(
                f"nest names {sorted(im.nests_px)} differ from those of the first image {sorted(names)}",
                field=f"nest_stereo.images[{i}].nests_px",
            )
        H_p0_a = inv_H(pose.H_cam_plate)
        f_px = float(np.sqrt(cam.K[0, 0] * cam.K[1, 1]))
        for n, px in im.nests_px.items():
            d_a = cam.line_of_sight(np.array([px]))[0]
            rays.setdefault(n, []).append((H_p0_a[:3, 3], H_p0_a[:3, :3] @ d_a, f_px))
    nests, report = {}, {}
    e_z = np.array([0.0, 0.0, 1.0])
    for n, rs in sorted(rays.items()):
        X, dist = triangulate_rays(np.array([r[0] for r in rs]), np.array([r[1] for r in rs]))
        nests[n] = X - ns.reflector_offset_mm * e_z
        cov = triangulation_covariance(X, rs, ns.pick_sigma_px)
        report[n] = {"surface_point_mm": X.tolist(), "ray_distances_mm": dist.tolist(),
                     "sigma_mm": float(np.sqrt(np.mean(np.diag(cov)[:2]))),
                     "sigma_normal_mm": float(np.sqrt(cov[2, 2])),
                     # the rays (camera centre [mm, P0], unit direction, focal length [px]): what
                     # the next-best-view guidance adds one more to
                     "rays": [{"origin_mm": o.tolist(), "direction": (d / np.linalg.norm(d)).tolist(), "f_px": f}
                              for o, d, f in rs]}
    return nests, report


def triangulation_covariance(X: np.ndarray, rays: list, pick_sigma_px: float) -> np.ndarray:
    """Covariance (3, 3) [mm^2, P0 axes] of a point triangulated from ``rays`` (origin (3,),
    direction (3,), focal length [px]) whose pixels each have ``pick_sigma_px`` per axis: a ray
    at range r is then off by ``pick_sigma_px * r / f`` across its direction."""
    A = np.zeros((3, 3))
    for o, d, f in rays:
        d = d / np.linalg.norm(d)
        s = pick_sigma_px * float(np.linalg.norm(X - o)) / f
        A += (np.eye(3) - np.outer(d, d)) / s**2
    return np.linalg.inv(A)


def check_nests(p0: dict[str, np.ndarray], tcs: dict[str, np.ndarray], tol_mm: float,
                p0_field: str = "nests_in_reference_plate") -> list[str]:
    """Names must agree, >= 3 nests, not collinear, inter-nest distances agree within ``tol_mm``."""
    if set(p0) != set(tcs):
        raise ConsistencyError(
            f"nest names differ: plate has {sorted(p0)}, tracker has {sorted(tcs)}; "
            "name the tracker readings like the nests of the reference plate",
            field="tracker.nests",
        )
    names = sorted(p0)
    if len(names) < 3:
        raise ConsistencyError(f"{len(names)} nests given; the registration needs at least 3",
                               field="tracker.nests")
    try:
        check_not_collinear(np.array([p0[n] for n in names]), "nests of the reference plate")
    except GeometryError as e:
        raise GeometryError(e.message, field=p0_field) from None
    try:
        check_not_collinear(np.array([tcs[n] for n in names]), "tracker nest readings")
    except GeometryError as e:
        raise GeometryError(e.message, field="tracker.nests") from None
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            dp = np.linalg.norm(np.subtract(p0[a], p0[b]))
            dt = np.linalg.norm(np.subtract(tcs[a], tcs[b]))
            if abs(dp - dt) > tol_mm:
                raise ConsistencyError(
                    f"distance {a}-{b} is {dp:.3f} mm on the plate but {dt:.3f} mm from the tracker "
                    f"(differs by {abs(dp - dt):.3f} mm > {tol_mm} mm); the units may be wrong "
                    "(readings must be in mm) or a reflector sat in the wrong nest",
                    field=f"tracker.nests.{a}",
                )
    return names


def register_tracker(p0: dict[str, np.ndarray], tcs: dict[str, np.ndarray], settings: PipelineSettings,
                     p0_field: str = "nests_in_reference_plate") -> tuple[np.ndarray, Registration, list[str]]:
    """``H_p0_tcs`` from the nests: ``p_p0 ~= H_p0_tcs @ p_tcs``; residuals in P0 [mm]."""
    names = check_nests(p0, tcs, settings.nest_distance_tolerance_mm, p0_field)
    reg = register_points(np.array([tcs[n] for n in names]), np.array([p0[n] for n in names]))
    return reg.H_dst_src, reg, names


# --------------------------------------------------------------------------------------------
# Whole bundle
# --------------------------------------------------------------------------------------------
def _software() -> dict:
    return {"name": "chaincal", "version": __version__, "opencv": cv2.__version__,
            "numpy": np.__version__, "python": platform.python_version()}


def settings_for(bundle: Bundle, settings: PipelineSettings | None = None) -> PipelineSettings:
    """The pipeline settings with the bundle's ``settings`` block applied (a copy)."""

    s = copy.deepcopy(settings or PipelineSettings())
    bs = bundle.settings
    if bs is not None:
        s.pose_limits.min_corners = bs.min_plate_corners
        s.robot_size_mm = bs.robot_size_mm
        s.solution = bs.solution
    s.pose_limits.board_corners = {k: p.n_corners for k, p in bundle.plates.items()}
    s.checks.robot_size_mm = s.robot_size_mm
    return s


@dataclass
class TrackerRegistration:
    """The nests in P0, the point fit mapping them into the tracker frame, and the nest names."""

    nests_p0: dict
    stereo_report: dict | None
    H_p0_tcs: np.ndarray
    fit: Registration  # H_p0_tcs from the nests; residuals, norms, rms, max [mm]
    names: list[str]

    def to_dict(self, tol_mm: float, ref: str) -> dict:
        n = self.names
        return {"nests": n,
                "residuals_mm": {x: self.fit.residuals[k].tolist() for k, x in enumerate(n)},
                "residual_norms_mm": {x: float(self.fit.norms[k]) for k, x in enumerate(n)},
                "rms_mm": self.fit.rms, "max_mm": self.fit.max, "tolerance_mm": tol_mm, "frame": ref}


def _registration(bundle: Bundle, dets: DetectionCache, settings: PipelineSettings) -> TrackerRegistration:
    stereo_report = None
    if bundle.nest_stereo is not None:
        nests_p0, stereo_report = nests_by_stereo(bundle, dets, settings)
    else:
        nests_p0 = {k: np.array(v, float) for k, v in bundle.nests_in_reference_plate.items()}
    nests_tcs = {k: np.array(v, float) for k, v in bundle.tracker.nests.items()}
    H_p0_tcs, fit, names = register_tracker(nests_p0, nests_tcs, settings,
                                            "nest_stereo" if stereo_report is not None else "nests_in_reference_plate")
    return TrackerRegistration(nests_p0, stereo_report, H_p0_tcs, fit, names)


def heading_of(bundle: Bundle) -> HeadingAlignment | None:
    """The heading alignment of a bundle's ``heading_alignment`` block (None without one)."""
    if bundle.heading_alignment is None:
        return None
    return align_heading([(np.array(r.reflector_tcs), r.imu_yaw_deg)
                          for r in bundle.heading_alignment.readings], bundle.robot.reflector_rcs)


def _captures(bundle: Bundle, dets: DetectionCache, links: list[Link], H_p0_tcs: np.ndarray,
              heading: HeadingAlignment | None, settings: PipelineSettings,
              report: Progress) -> tuple[list[dict], list[PlatePose], dict]:
    """Per robot capture ``H_ccs_rcs = H_ccs_pn @ H_pn_p0 @ H_p0_tcs @ H_tcs_rcs`` (Eq. 1)."""
    captures, poses, paths = [], [], {}
    ref = bundle.reference_plate
    for i, c in enumerate(bundle.captures):
        report(0.7 + 0.2 * i / len(bundle.captures), f"robot capture {i + 1}/{len(bundle.captures)}: {c.image}")
        if c.plate not in paths:
            paths[c.plate] = chain_path(links, ref, c.plate)
        path = paths[c.plate]
        H_pn_p0 = chain_transform(links, path)
        cam = bundle.cameras[c.camera].model_obj()
        pose = plate_poses_in_image(dets.get(c.image), c.image, [c.plate], cam,
                                    settings.pose_limits, c.camera)[c.plate]
        H_ccs_pn = pose.H_cam_plate
        H_tcs_rcs = robot_pose(c.robot_pose, bundle.robot.reflector_rcs, heading,
                               field=f"captures[{i}].robot_pose")
        H_ccs_rcs = H_ccs_pn @ H_pn_p0 @ H_p0_tcs @ H_tcs_rcs
        poses.append(pose)
        captures.append({
            "index": i, "image": c.image, "camera": c.camera, "plate": c.plate, "path": path,
            "H_ccs_pn": H_ccs_pn.tolist(), "H_pn_p0": H_pn_p0.tolist(), "H_tcs_rcs": H_tcs_rcs.tolist(),
            "H_ccs_rcs": H_ccs_rcs.tolist(), "corners": pose.n, "rms_px": pose.rms_px,
            "detection": pose.detection.to_dict(),
        })
    return captures, poses, paths


def run_pipeline(bundle: Bundle, images: ImageSource, progress: Progress | None = None,
                 session_bytes: bytes | None = None,
                 settings: PipelineSettings | None = None,
                 detections: DetectionCache | None = None) -> dict:
    """Compute the calibration of a bundle; returns the ``chaincal-result/1`` document.

    The sequential chain of the paper, then (unless ``settings.adjust`` is off) the joint
    adjustment; the top-level ``H_ccs_rcs`` is the solution named by ``solution``, the other one
    stays in ``sequential`` / ``adjusted``; ``checks`` lists the named plausibility checks
    (:mod:`chaincal.checks`). No NaN or infinity reaches the document.

    Parameters
    ----------
    bundle : validated session.
    images : image source; every image is decoded once.
    progress : callback ``(fraction 0..1, message)``.
    session_bytes : the raw session.json, for its SHA-256 in ``inputs``.
    settings : tolerances; the bundle's ``settings`` block overrides its fields.
    detections : detection cache (default: detect in ``images``).
    """
    from .solution import finish_result  # deferred: loads scipy; up to the detections a run imports none (cli.AFTER_DETECTION)

    settings = settings_for(bundle, settings)
    warnings: list[str] = []

    def report(frac: float, msg: str):
        if progress:
            progress(float(min(max(frac, 0.0), 1.0)), msg)

    dets = detections or DetectionCache(bundle, images)
    names = bundle.image_names()
    dets.prefetch(names, lambda f, m: report(0.3 * f, m))

    left_out: list[LeftOut] = []
    links = compute_links(bundle, dets, settings, lambda f, m: report(0.3 + 0.3 * f, m), left_out)
    warnings += [f"chain image {x.image} was left out: {x.reason}" for x in left_out]
    for l in links:
        for p, pp in l.poses.items():
            if pp.rms_px > settings.link_rms_warn_px:
                warnings.append(f"chain image {l.image}: plate {p} reprojects with {pp.rms_px:.2f} px RMS")
    ref = bundle.reference_plate
    report(0.6, "nests and tracker registration")
    tracker = _registration(bundle, dets, settings)
    if tracker.fit.max > settings.registration_tolerance_mm:
        worst = tracker.names[int(np.argmax(tracker.fit.norms))]
        warnings.append(f"tracker registration: nest {worst} has a residual of {tracker.fit.max:.3f} mm "
                        f"(tolerance {settings.registration_tolerance_mm} mm)")
    heading = heading_of(bundle)
    captures, capture_poses, paths = _captures(bundle, dets, links, tracker.H_p0_tcs, heading, settings, report)
    Hs = np.array([c["H_ccs_rcs"] for c in captures])
    H_ccs_rcs = Hs[0] if len(Hs) == 1 else mean_pose(Hs)
    capture_spread = None
    if len(Hs) > 1:
        capture_spread = precision(Hs, [c["image"] for c in captures])
        if capture_spread["max_pair_translation_mm"] > 5.0:
            warnings.append(f"robot captures disagree by up to {capture_spread['max_pair_translation_mm']:.2f} mm")
    observed = bundle.captures[0].plate
    path = paths[observed]
    result = {
        "format": RESULT_FORMAT,
        "name": bundle.name,
        "H_ccs_rcs": H_ccs_rcs.tolist(),
        "H_rcs_ccs": inv_H(H_ccs_rcs).tolist(),
        "conventions": pose_conventions(H_ccs_rcs),
        "calibration_object": {
            "reference_plate": ref, "observed_plate": observed, "path": path, "n_links": len(path) - 1,
            "H_pn_p0": chain_transform(links, path).tolist(), "H_p0_tcs": tracker.H_p0_tcs.tolist(),
            "links": [l.to_dict() for l in links],
            "left_out": [{"index": x.index, "image": x.image, "plates": list(x.plates), "reason": x.reason}
                         for x in left_out],
            "nests_p0_mm": {k: v.tolist() for k, v in tracker.nests_p0.items()},
            "nest_stereo": tracker.stereo_report,
            "registration": tracker.to_dict(settings.registration_tolerance_mm, ref),
        },
        "heading_alignment": heading.to_dict() if heading else None,
        "captures": captures,
        "capture_spread": capture_spread,
        "evaluation": None,
        "warnings": warnings,
        "inputs": {"session_json_sha256": sha256(session_bytes) if session_bytes is not None else None,
                   "images": {n: images.sha256(n) for n in names}},
        "software": _software(),
    }
    poses = [(f"chain[{l.index}]", f"chain image {l.image}", pp) for l in links for pp in l.poses.values()]
    poses += [(f"captures[{i}].image", f"robot capture {c['image']}", pp)
              for i, (c, pp) in enumerate(zip(captures, capture_poses))]
    finish_result(result, bundle, settings, heading, poses, tracker, report,
                  chain_images_check(left_out, len(bundle.chain)))
    report(1.0, "done")
    return result
