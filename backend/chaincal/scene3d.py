"""The 3D view of a computed session (viser).

:func:`build_scene` draws a session into a viser scene API (``server.scene`` of a
``viser.ViserServer``, or ``client.scene`` of one connected client), in the **tracker frame TCS**
(levelled, z up), in **metres** (viser's unit; chaincal's mm are divided by 1000):

- frames with labels (laid out so that none covers another in the initial view, moved ones with a
  leader line to their anchor): ``TCS``, ``RCS`` and ``CCS`` (per robot capture), ``P0``..``Pn``
  (``PCS_i``, at each board's origin: top-left outer corner), ``ACS_i`` (auxiliary camera of
  chain image i);
- camera frustums (OpenCV convention, as viser's) with a downscaled thumbnail of their image;
- the plates as rectangles of their true chessboard size;
- the nest centres from the plate (certificate/stereo, green) and from the tracker (red), the
  tracker's shown at ``plate + magnify * residual``, joined by a line;
- the robot reflector per capture;
- when the TCS origin lies far from the set-up, an arrow pointing to it (``/tcs_direction``);
- for the evaluation: the reference point and each shot's line of sight (from the camera centre
  to 1.2 x the reference point's depth).

Scene node names (stable, for the wizard and tests): ``/tcs``, ``/plates/<P>``,
``/plates/<P>/frame``, ``/chain/<i>/acs``, ``/chain/<i>/frustum``, ``/captures/<k>/rcs``,
``/captures/<k>/ccs``, ``/captures/<k>/frustum``, ``/captures/<k>/reflector``,
``/nests/plate/<n>``, ``/nests/tracker/<n>``, ``/nests/residuals``, ``/evaluation/reference``,
``/evaluation/rays``, ``/labels/<...>``.

:func:`scene_html` builds the same scene in a temporary loopback server and exports it as a
self-contained HTML page (viser's ``scene.as_html``).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from .bundle import Bundle, ImageSource
from .geometry import inv_H, transform_points
from .pipeline import align_heading, evaluation_shots

MM = 1e-3  # viser scene unit: metre
THUMB_PX = 320

__all__ = ["build_scene", "scene_html", "scene_view", "scene_points", "session_frames", "thumbnail", "label_box_px",
           "MM"]


def _wxyz(R: np.ndarray) -> np.ndarray:
    q = Rotation.from_matrix(R).as_quat()  # x y z w
    return np.array([q[3], q[0], q[1], q[2]])


def thumbnail(img: np.ndarray, max_px: int = THUMB_PX) -> np.ndarray:
    """RGB uint8 thumbnail (longest side ``max_px``) of an 8/16-bit grey or BGR(A) image."""
    import cv2  # deferred: OpenCV only for the thumbnails

    a = np.asarray(img)
    if a.dtype != np.uint8:
        a = cv2.convertScaleAbs(a, alpha=255.0 / max(float(a.max()), 1.0))
    s = max_px / max(a.shape[:2])
    if s < 1:
        a = cv2.resize(a, (max(1, int(a.shape[1] * s)), max(1, int(a.shape[0] * s))), interpolation=cv2.INTER_AREA)
    if a.ndim == 2:
        return cv2.cvtColor(a, cv2.COLOR_GRAY2RGB)
    if a.shape[2] == 4:
        return cv2.cvtColor(a, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(a, cv2.COLOR_BGR2RGB)


def session_frames(bundle: Bundle, result: Mapping[str, Any]) -> dict:
    """Every frame of a computed session as ``H_tcs_<frame>`` (4x4, mm).

    Returns ``{"plates": {P: H_tcs_P}, "acs": [H_tcs_acs per chain image], "captures":
    [{"H_tcs_rcs", "H_tcs_ccs", "reflector_tcs"}], "shots": [{"H_tcs_ccs", "point_px",
    "camera"}]}``. Plates not connected to P0 by a chain image are left out.
    """
    co = result["calibration_object"]
    ref = co["reference_plate"]
    H_tcs_p = {ref: inv_H(np.asarray(co["H_p0_tcs"], float))}
    links = co["links"]
    changed = True
    while changed:  # breadth over links: H_tcs_to = H_tcs_from @ inv(H_to_from)
        changed = False
        for l in links:
            H = np.asarray(l["H_to_from"], float)
            if l["from"] in H_tcs_p and l["to"] not in H_tcs_p:
                H_tcs_p[l["to"]] = H_tcs_p[l["from"]] @ inv_H(H)
                changed = True
            elif l["to"] in H_tcs_p and l["from"] not in H_tcs_p:
                H_tcs_p[l["from"]] = H_tcs_p[l["to"]] @ H
                changed = True
    acs = []
    for l in links:
        p = l["from"] if l["from"] in H_tcs_p else l["to"]
        acs.append(H_tcs_p[p] @ inv_H(np.asarray(l[f"H_acs_{p}"], float)) if p in H_tcs_p else None)
    H_rcs_ccs = np.asarray(result["H_rcs_ccs"], float)
    refl_rcs = np.asarray(bundle.robot.reflector_rcs, float)
    caps = []
    for c in result["captures"]:
        H_tcs_rcs = np.asarray(c["H_tcs_rcs"], float)
        caps.append({"H_tcs_rcs": H_tcs_rcs, "H_tcs_ccs": H_tcs_rcs @ H_rcs_ccs,
                     "reflector_tcs": transform_points(H_tcs_rcs, refl_rcs)[0]})
    shots = []
    if bundle.evaluation and bundle.evaluation.shots:
        heading = None
        if bundle.heading_alignment is not None:
            heading = align_heading([(np.array(r.reflector_tcs), r.imu_yaw_deg)
                                     for r in bundle.heading_alignment.readings], refl_rcs)
        for k, (px, H_tcs_rcs) in enumerate(evaluation_shots(bundle, heading)):
            shots.append({"H_tcs_ccs": H_tcs_rcs @ H_rcs_ccs, "point_px": px,
                          "camera": bundle.shot_camera(bundle.evaluation.shots[k])})
    return {"plates": H_tcs_p, "acs": acs, "captures": caps, "shots": shots}


def _scene_api(target):
    return target.scene if hasattr(target, "scene") and hasattr(target.scene, "add_frame") else target


LABEL_VIEW_PX = (1280, 800)  # window the labels are laid out for (the height sets the scale)
LABEL_CHAR_PX, LABEL_HEIGHT_PX = 7.6, 22.0  # viser's labels: 12 CSS px font, 0.2 em padding
LABEL_RADII_PX = (0.0, 30.0, 48.0, 70.0, 96.0, 130.0)


def label_box_px(text: str) -> tuple[float, float]:
    """Width and height (CSS px) a viser label of ``text`` takes, with a little margin."""
    return LABEL_CHAR_PX * len(text) + 12.0, LABEL_HEIGHT_PX


class _LabelLayout:
    """A scene API whose labels are placed so that none covers another in the initial view.

    Labels are collected as they are added (the most important first); :meth:`place` then
    projects their anchors with the view's camera (:func:`scene_view`, a window
    :data:`LABEL_VIEW_PX`), puts each label centred on its anchor or, when that box would cover an
    earlier one, on the nearest free spot around it (:data:`LABEL_RADII_PX`, 16 directions) with a
    leader line from the anchor, and leaves out a label that finds no free spot (its node is still
    drawn). Every other call goes to the wrapped scene API.
    """

    def __init__(self, scene, view: dict, draw_labels: bool = True):
        self._scene = scene
        self.view = view
        self.draw_labels = draw_labels
        self.wanted: list[tuple[str, str, np.ndarray]] = []
        self.placed: list[tuple[str, np.ndarray]] = []
        self.boxes: dict[str, list[float]] = {}
        self.skipped: list[str] = []

    def add_label(self, name: str, text: str, position=(0.0, 0.0, 0.0), **kw):
        self.wanted.append((name, text, np.asarray(position, float)))

    def __getattr__(self, name):
        return getattr(self._scene, name)

    def _basis(self):
        pos = np.asarray(self.view["position"], float)
        f = np.asarray(self.view["look_at"], float) - pos
        f /= np.linalg.norm(f)
        r = np.cross(f, self.view["up"])
        r /= np.linalg.norm(r)
        return pos, r, np.cross(r, f), f, LABEL_VIEW_PX[1] / 2 / math.tan(math.radians(self.view["fov_deg"]) / 2)

    def place(self) -> None:
        pos, r, u, f, s = self._basis()
        W, H = LABEL_VIEW_PX
        taken: list[tuple[float, float, float, float]] = []
        leaders = []
        for name, text, p in self.wanted:
            q = p - pos
            z = float(q @ f)
            w, h = label_box_px(text)
            if z <= 1e-6:  # behind the initial view: at its anchor, for when the view is turned
                self.placed.append((text, p))
                if self.draw_labels:
                    self._scene.add_label(name, text, position=p, anchor="center-center")
                continue
            x0, y0 = s * float(q @ r) / z, -s * float(q @ u) / z  # px from the view's centre, y down
            spot = None
            for rad in LABEL_RADII_PX:
                for k in range(1 if rad == 0 else 16):
                    a = 2 * math.pi * k / 16 - math.pi / 2
                    x, y = x0 + rad * math.cos(a), y0 + rad * math.sin(a)
                    box = (x - w / 2, y - h / 2, x + w / 2, y + h / 2)
                    if not any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in taken):
                        spot = (x, y, box, rad)
                        break
                if spot:
                    break
            if spot is None:
                self.skipped.append(text)
                continue
            x, y, box, rad = spot
            taken.append(box)
            at = pos + z * f + r * (x * z / s) - u * (y * z / s)
            self.placed.append((text, at))
            self.boxes[text] = [box[0] + W / 2, box[1] + H / 2, box[2] + W / 2, box[3] + H / 2]
            if self.draw_labels:
                self._scene.add_label(name, text, position=at, anchor="center-center")
            if rad > 0:
                leaders.append([p, at])
        if leaders:
            self._scene.add_line_segments("/labels/leaders", np.array(leaders), colors=(90, 90, 90), thickness=1.0,
                                          thickness_units="screen")


def _image(images: ImageSource | None, name: str | None):
    if images is None or not name:
        return None
    try:
        return thumbnail(images.get(name))
    except Exception:  # a missing or unreadable image must not break the 3D view
        return None


def _frame(scene, name: str, H_mm: np.ndarray, label: str, axes_m: float, label_prefix: str = "/labels",
           parent_H_mm: np.ndarray | None = None):
    """Axes of the frame ``H_tcs_frame`` (mm) and its label. viser poses a node relative to its
    parent node: when ``name`` is a child of a node posed at ``parent_H_mm``, the relative pose is
    given to viser (the label, a root node, stays at the world position)."""
    rel = H_mm if parent_H_mm is None else inv_H(parent_H_mm) @ H_mm
    scene.add_frame(name, axes_length=axes_m, axes_radius=axes_m * 0.04, wxyz=_wxyz(rel[:3, :3]),
                    position=rel[:3, 3] * MM)
    scene.add_label(f"{label_prefix}{name}", label, position=H_mm[:3, 3] * MM)


def _frustum(scene, name: str, cam, H_mm: np.ndarray, image, scale_m: float, color):
    fov = 2.0 * math.atan(cam.height / 2.0 / cam.K[1, 1])
    kw = {"image": image} if image is not None else {}
    scene.add_camera_frustum(name, fov=fov, aspect=cam.width / cam.height, scale=scale_m, color=color,
                             thickness=1.5, thickness_units="screen", wxyz=_wxyz(H_mm[:3, :3]),
                             position=H_mm[:3, 3] * MM, **kw)


def build_scene(server_or_scene_api, bundle: Bundle, result: Mapping[str, Any], images: ImageSource | None,
                magnify: float = 1.0, thumb_px: int = THUMB_PX, hide: frozenset = frozenset()) -> dict:
    """Populate a viser scene with a computed session (see the module docstring).

    Parameters
    ----------
    server_or_scene_api : a ``viser.ViserServer`` / ``ClientHandle`` (its ``.scene`` is used) or a
        scene API itself. The scene is reset first.
    bundle, result : the session and its ``chaincal-result/1``.
    images : image source for the frustum thumbnails (None: frustums without images).
    magnify : factor applied to the nest registration residuals when drawing the tracker nests.
    thumb_px : longest side of the thumbnails.
    hide : parts left out: ``"labels"`` (their leader lines stay), ``"plates"`` (the boards and
        their outlines); for pictures that show what these parts cover.

    Returns
    -------
    dict
        Counts of what was drawn (``frames``, ``frustums``, ``plates``, ``nests``, ``rays``) and
        the node names, for callers and tests.
    """
    fr = session_frames(bundle, result)
    view = scene_view(bundle, result)
    scene = _LabelLayout(_scene_api(server_or_scene_api), view, draw_labels="labels" not in hide)
    scene.reset()
    co = result["calibration_object"]
    names = {"frames": [], "frustums": [], "plates": [], "rays": []}
    frame_pts = scene_points(bundle, result)["frame"] * MM
    span = float(np.max(np.linalg.norm(frame_pts[:, None] - frame_pts[None], axis=2))) if len(frame_pts) > 1 else 1.0
    axes = float(np.clip(span * 0.05, 0.03, 0.3))
    _frame(scene, "/tcs", np.eye(4), "TCS", axes * 1.5)
    names["frames"].append("/tcs")
    tcs_arrow = _tcs_arrow(scene, frame_pts, span, axes)

    # plates
    for p, H in fr["plates"].items():
        spec = bundle.plates[p]
        sx, sy = spec.size_mm
        quad = np.array([[0, 0, 0], [sx, 0, 0], [sx, sy, 0], [0, sy, 0]], float) * MM
        scene.add_frame(f"/plates/{p}", show_axes=False, wxyz=_wxyz(H[:3, :3]), position=H[:3, 3] * MM)
        if "plates" not in hide:
            scene.add_mesh_simple(f"/plates/{p}/board", quad, np.array([[0, 1, 2], [0, 2, 3]]),
                                  color=(235, 235, 225) if p != co["reference_plate"] else (250, 230, 200),
                                  side="double", opacity=0.85)
            scene.add_line_segments(f"/plates/{p}/outline", np.stack([quad, np.roll(quad, -1, axis=0)], axis=1),
                                    colors=(40, 40, 40), thickness=2.0, thickness_units="screen")
        _frame(scene, f"/plates/{p}/frame", H, f"PCS {p}", axes * 0.6, parent_H_mm=H)
        names["plates"].append(f"/plates/{p}")
        names["frames"].append(f"/plates/{p}/frame")

    # auxiliary cameras
    for i, (l, H) in enumerate(zip(co["links"], fr["acs"])):
        if H is None:
            continue
        cam = bundle.cameras[l["camera"]].model_obj()
        _frame(scene, f"/chain/{i}/acs", H, f"ACS_{i + 1}", axes * 0.5)
        _frustum(scene, f"/chain/{i}/frustum", cam, H, _image(images, l["image"]) if thumb_px else None,
                 axes * 0.9, (30, 90, 200))
        names["frames"].append(f"/chain/{i}/acs")
        names["frustums"].append(f"/chain/{i}/frustum")

    # robot captures
    for k, (c, cd) in enumerate(zip(result["captures"], fr["captures"])):
        suffix = "" if k == 0 else f" #{k + 1}"
        cam = bundle.cameras[c["camera"]].model_obj()
        _frame(scene, f"/captures/{k}/rcs", cd["H_tcs_rcs"], f"RCS{suffix}", axes)
        _frame(scene, f"/captures/{k}/ccs", cd["H_tcs_ccs"], f"CCS{suffix}", axes * 0.6)
        _frustum(scene, f"/captures/{k}/frustum", cam, cd["H_tcs_ccs"], _image(images, c["image"]),
                 axes * 0.9, (200, 60, 30))
        scene.add_icosphere(f"/captures/{k}/reflector", radius=min(0.019, axes * 0.2), color=(230, 180, 20),
                            position=cd["reflector_tcs"] * MM)
        scene.add_label(f"/labels/captures/{k}/reflector", f"reflector{suffix}", position=cd["reflector_tcs"] * MM)
        names["frames"] += [f"/captures/{k}/rcs", f"/captures/{k}/ccs"]
        names["frustums"].append(f"/captures/{k}/frustum")

    # nests: plate (green) vs tracker (red), residual magnified
    H_tcs_p0 = fr["plates"][co["reference_plate"]]
    reg = co["registration"]
    segs = []
    for n in reg["nests"]:
        p_p0 = np.asarray(co["nests_p0_mm"][n], float)
        res = np.asarray(reg["residuals_mm"][n], float)
        a = transform_points(H_tcs_p0, p_p0)[0] * MM
        b = transform_points(H_tcs_p0, p_p0 + magnify * res)[0] * MM
        scene.add_icosphere(f"/nests/plate/{n}", radius=0.006, color=(40, 180, 60), position=a)
        scene.add_icosphere(f"/nests/tracker/{n}", radius=0.004, color=(220, 40, 40), position=b)
        scene.add_label(f"/labels/nests/{n}", f"nest {n}", position=a)
        segs.append([a, b])
    if segs:
        scene.add_line_segments("/nests/residuals", np.array(segs), colors=(220, 40, 40), thickness=2.0,
                                thickness_units="screen")

    # evaluation
    ev = result.get("evaluation")
    if ev and fr["shots"]:
        p_ref = np.asarray(bundle.evaluation.reference_point_tcs, float)
        scene.add_icosphere("/evaluation/reference", radius=0.015, color=(150, 30, 200), position=p_ref * MM)
        scene.add_label("/labels/evaluation/reference", "reference point", position=p_ref * MM)
        rays = []
        for s in fr["shots"]:
            cam = bundle.cameras[s["camera"]].model_obj()
            H = s["H_tcs_ccs"]
            d = H[:3, :3] @ cam.line_of_sight(np.asarray(s["point_px"], float).reshape(1, 2))[0]
            depth = float(np.linalg.norm(p_ref - H[:3, 3]))
            rays.append([H[:3, 3] * MM, (H[:3, 3] + 1.2 * depth * d) * MM])
        scene.add_line_segments("/evaluation/rays", np.array(rays), colors=(150, 30, 200), thickness=1.0,
                                thickness_units="screen")
        names["rays"].append("/evaluation/rays")
    scene.place()
    return {"frames": len(names["frames"]), "frustums": len(names["frustums"]), "plates": len(names["plates"]),
            "nests": len(segs), "rays": len(fr["shots"]) if ev else 0, "names": names,
            "labels": {text: p.tolist() for text, p in scene.placed}, "labels_skipped": scene.skipped,
            "label_boxes_px": scene.boxes, "tcs_arrow": tcs_arrow, "view": view}


def _tcs_arrow(scene, frame_pts: np.ndarray, span: float, axes: float) -> bool:
    """When the TCS origin lies far from the set-up (more than its span from the centre), an
    arrow at the set-up's edge points towards it, labelled with the distance."""
    centre = (frame_pts.min(axis=0) + frame_pts.max(axis=0)) / 2
    d = float(np.linalg.norm(centre))
    if d <= max(span, 1e-9):
        return False
    u = -centre / d
    start = centre + u * 0.3 * span
    length = 0.2 * span
    scene.add_arrows("/tcs_direction", np.array([[start, start + u * length]]), colors=(60, 60, 60),
                     shaft_radius=axes * 0.06, head_radius=axes * 0.16, head_length=axes * 0.4)
    scene.add_label("/labels/tcs_direction", f"TCS origin {d:.1f} m", position=start + u * length)
    return True


VIEW_FOV_DEG = 50.0
VIEW_MIN_ASPECT = 1.25  # the framing fits windows at least 5:4 (tablets in landscape, 16:10 and 16:9 screens)


def scene_points(bundle: Bundle, result: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """What the 3D view draws, as points in TCS (mm): ``plate_corners``, ``frame`` (those, chain cameras,
    robot cameras: what the initial view is framed on), ``setup`` (those plus the robot frames and
    reflector, the reference point) and ``all`` (those plus the TCS origin, the nests and the
    evaluation cameras), each (N, 3)."""
    fr = session_frames(bundle, result)
    setup = []
    for p, H in fr["plates"].items():
        w, h = bundle.plates[p].size_mm
        setup += list(transform_points(H, np.array([[0, 0, 0], [w, 0, 0], [0, h, 0], [w, h, 0]], float)))
    plate_corners = list(setup)
    setup += [H[:3, 3] for H in fr["acs"] if H is not None]
    frame = setup + [c["H_tcs_ccs"][:3, 3] for c in fr["captures"]]
    for c in fr["captures"]:
        setup += [c["H_tcs_rcs"][:3, 3], c["H_tcs_ccs"][:3, 3], c["reflector_tcs"]]
    if bundle.evaluation is not None and result.get("evaluation"):
        setup.append(np.asarray(bundle.evaluation.reference_point_tcs, float))
    extra = [np.zeros(3)] + [s["H_tcs_ccs"][:3, 3] for s in fr["shots"]]
    extra += [np.asarray(v, float) for v in bundle.tracker.nests.values()]
    setup = np.array(setup, float).reshape(-1, 3)
    return {"plate_corners": np.array(plate_corners, float).reshape(-1, 3),
            "frame": np.array(frame, float).reshape(-1, 3), "setup": setup,
            "all": np.vstack([setup, np.array(extra, float).reshape(-1, 3)])}


def _view_basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right, up and forward unit vectors of a camera looking along ``-direction``, world z up."""
    f = -np.asarray(direction, float) / np.linalg.norm(direction)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    return r, np.cross(r, f), f


def _framing(q: np.ndarray, direction: np.ndarray, fov_deg: float, min_aspect: float, margin: float):
    """Basis (r, u, f) of a camera looking along ``-direction`` and the distance from the centre at
    which every point ``q`` (relative to the centre, m) is inside the view."""
    r, u, f = _view_basis(direction)
    tv = math.tan(math.radians(fov_deg) / 2.0) * (1.0 - margin)
    th = math.tan(math.radians(fov_deg) / 2.0) * min(1.0, min_aspect) * (1.0 - margin)
    # a point q (relative to the centre) is at depth dist + q.f; inside when |q.r| <= th * depth, |q.u| <= tv * depth
    need = np.maximum(np.abs(q @ r) / th, np.abs(q @ u) / tv) - q @ f
    return r, u, f, max(float(need.max()), float(np.abs(q @ f).max()) + 0.2, 0.5)


def _view_directions() -> list[np.ndarray]:
    """Candidate directions from the set-up towards the viewer: every 10 deg of azimuth at 5 to
    85 deg of elevation in steps of 10 (z up)."""
    out = []
    for el in range(5, 90, 10):
        for az in range(0, 360, 10):
            a, e = math.radians(az), math.radians(el)
            out.append(np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]))
    return out


def scene_view(bundle: Bundle, result: Mapping[str, Any], fov_deg: float = VIEW_FOV_DEG,
               min_aspect: float = VIEW_MIN_ASPECT, margin: float = 0.04) -> dict:
    """Initial camera of the 3D view, framed on the plates and the cameras (metres, TCS, z up).

    The camera looks at the centre of the bounding box of the plates, the chain cameras and the
    robot cameras (:func:`scene_points` ``frame``), as close as it can while those stay inside the
    vertical field of view ``fov_deg`` and the horizontal one of a window of aspect ``min_aspect``
    (width / height), ``margin`` (fraction of the half-width) kept free at the borders. Of the
    directions of :func:`_view_directions` it takes the one where the plates' bounding box covers
    most of a 16:10 window, weighted by how squarely the plates face the viewer (a plate seen
    edge-on is a line). A far-away TCS origin is not framed (the scene points to it with an arrow),
    nor are the robot bases, the reference point or the rays.

    Returns
    -------
    dict
        ``look_at`` (3,), ``position`` (3,), ``up`` (3,), ``fov_deg``, ``distance`` (m), and
        ``plates_fraction``: the share of a 16:10 window the plates' bounding box covers.
    """
    sp = scene_points(bundle, result)
    pts = sp["frame"] * MM
    corners = sp["plate_corners"] * MM
    normals = np.array([H[:3, 2] for H in session_frames(bundle, result)["plates"].values()], float)
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
    W, H = 1.6, 1.0  # the window, in units of its height
    s = H / 2 / math.tan(math.radians(fov_deg) / 2.0)
    best = None
    for d in _view_directions():
        r, u, f, dist = _framing(pts - centre, d, fov_deg, min_aspect, margin)
        q = corners - (centre - dist * f)
        z = np.maximum(q @ f, 1e-9)
        x, y = np.clip(s * (q @ r) / z, -W / 2, W / 2), np.clip(s * (q @ u) / z, -H / 2, H / 2)
        area = float(np.ptp(x) * np.ptp(y)) / (W * H)
        facing = float(np.mean(np.abs(normals @ f))) if len(normals) else 1.0
        score = area * (0.8 + 0.2 * facing)
        if best is None or score > best[0] + 1e-12:
            best = (score, f, dist, area)
    _, f, dist, area = best
    return {"look_at": centre, "position": centre - dist * f, "up": np.array([0.0, 0.0, 1.0]),
            "fov_deg": float(fov_deg), "distance": dist, "plates_fraction": area}


def scene_html(bundle: Bundle, result: Mapping[str, Any], images: ImageSource | None, magnify: float = 1.0,
               dark_mode: bool = False, hide: frozenset = frozenset()) -> str:
    """Self-contained HTML page of the session's 3D view (viser's ``scene.as_html``), z up, its
    initial camera framed on the plates and cameras (:func:`scene_view`), labels laid out for it.

    A temporary viser server on a free loopback port is started, filled and stopped. ``hide``: as
    :func:`build_scene`'s.
    """
    import viser  # deferred: viser (~1 s) only for the scene page

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        build_scene(server, bundle, result, images, magnify, hide=frozenset(hide))
        server.scene.set_up_direction("+z")
        view = scene_view(bundle, result)
        cam = server.initial_camera
        cam.fov = math.radians(view["fov_deg"])
        cam.up = tuple(view["up"])
        cam.look_at = tuple(view["look_at"])
        cam.position = tuple(view["position"])
        return server.scene.as_html(dark_mode=dark_mode)
    finally:
        server.stop()
