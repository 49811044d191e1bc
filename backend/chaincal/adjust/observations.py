"""Observations and start values of the joint adjustment, from a sequential result.

Start values: per chain link, the plate poses of every image that agree with the other images of
the link (both IPPE solutions are candidates: a flipped sequential pose is re-initialised and
flagged); plates chained from the reference plate by the mean relative pose per link. Nests whose
tracker reading disagrees with the others are left out (or reduced to their normal component)
before the adjustment.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .. import budget_groups as bg
from ..bundle import Bundle
from ..geometry import CameraModel, inv_H, make_H, mean_pose, pose_difference, register_points, transform_points
from .lie import Rz, project, yaw_deg
from .model import Capture, Corners, Nest, PlateScale
from .settings import AdjustSettings, tracker_sigma_mm
from .systematic import capture_tilt, intrinsics_consider, resolve_tilt, tilt_consider, uncertainty_inputs


@dataclass
class Observations:
    """Everything :class:`.model.Problem` is built from (see its parameters), and the flags."""

    ref: str
    plates: list[str]
    images: list[int]
    corners: list[Corners]
    nests: list[Nest]
    captures: list[Capture]
    refl_rcs: np.ndarray
    starts: dict[str, np.ndarray]
    consider: list[tuple[str, str, float]]
    flags: list[dict]
    scales: dict[str, PlateScale] = None
    scale_test: dict | None = None  # significance test of the estimated print scales (solve)

    def all_consider(self, s: AdjustSettings) -> list[tuple[str, str, float]]:
        """The consider terms plus the print scale of every plate that is held (not estimated),
        with :meth:`PlateScale.held_sigma` (0: none)."""
        out = list(self.consider)
        for p, sc in (self.scales or {}).items():
            if sc.estimate:
                continue
            sig = sc.held_sigma(s)
            if sig > 0:
                out.append((f"scale:{p}", bg.PRINT_SCALE, sig))
        return out


def observations(bundle: Bundle, result: dict, s: AdjustSettings, inputs: dict | None = None) -> Observations:
    """Observation blocks, start values and consider terms of ``result`` (sequential) for
    ``bundle``; ``inputs`` (:func:`.systematic.uncertainty_inputs`, computed when None) the
    cameras' standard deviations and the tilt sigmas."""
    if inputs is None:
        inputs = uncertainty_inputs(bundle, s)
    s = resolve_tilt(s, inputs)
    co = result["calibration_object"]
    ref = co["reference_plate"]
    specs = dict(bundle.plates)
    cams = {k: v.model_obj() for k, v in bundle.cameras.items()}
    links = co["links"]
    flags: list[dict] = []

    # ---- start values
    chosen = _consensus_links(links, cams, specs, s.link_consistency_deg, flags)
    H_p_p0 = _link_start(links, chosen, ref)
    plates = [p for p in H_p_p0 if p != ref]
    starts: dict[str, np.ndarray] = {f"plate:{p}": H_p_p0[p] for p in plates}
    images = []
    corners: list[Corners] = []
    for l in links:
        a, b = l["from"], l["to"]
        if a not in H_p_p0 or b not in H_p_p0:
            continue
        j = l["index"]
        images.append(j)
        starts[f"image:{j}"] = chosen[j][a] @ H_p_p0[a]
        pair = "-".join(sorted((a, b)))
        for p in (a, b):
            det = l["detections"][p]
            ids = np.asarray(det["ids"], int)
            sig = max(float(l["rms_px"][p]) / math.sqrt(2), s.corner_sigma_floor_px)
            corners.append(Corners("chain", l["image"], p, cams[l["camera"]], ids, specs[p].corners_mm()[ids],
                                   np.asarray(det["corners_px"], float).reshape(-1, 2), sig, j,
                                   bg.chain_link(pair), camera=l["camera"]))
    H_p0_tcs = np.array(co["H_p0_tcs"], float)
    starts["tracker"] = H_p0_tcs
    nests = []
    nests_p0 = co["nests_p0_mm"]
    for name in sorted(nests_p0):
        p_tcs = np.array(bundle.tracker.nests[name], float)
        stereo = stereo_sigma(co, name)
        sig = math.hypot(tracker_sigma_mm(p_tcs, s), s.nest_certificate_sigma_mm, stereo)
        nests.append(Nest(name, np.array(nests_p0[name], float), p_tcs, sig,
                          in_print=bundle.nest_stereo is not None))
    _check_nests(nests, s.outlier_sigma, flags)
    refl_rcs = np.array(bundle.robot.reflector_rcs, float)
    captures, Xs = [], []
    for c in result["captures"]:
        k = c["index"]
        T = np.array(c["H_tcs_rcs"], float)
        refl = transform_points(T, refl_rcs)[0]
        rp = bundle.captures[k].robot_pose
        if rp.reflector_tcs is not None:
            refl = np.array(rp.reflector_tcs, float)
        tilt0, tilt_sigma, tilt_held, imu = capture_tilt(rp, s, inputs)
        captures.append(Capture(k, c["image"], refl, yaw_deg(T), tracker_sigma_mm(refl, s),
                                make_H(Rz(math.radians(yaw_deg(T))), T[:3, 3]), tilt0=tilt0,
                                tilt_sigma=tilt_sigma, tilt_held=tilt_held, imu_tilt=imu))
        p = c["plate"]
        starts[f"robot:{k}"] = captures[-1].H0
        det = c["detection"]
        ids = np.asarray(det["ids"], int)
        corners.append(Corners("capture", c["image"], p, cams[c["camera"]], ids, specs[p].corners_mm()[ids],
                               np.asarray(det["corners_px"], float).reshape(-1, 2),
                               max(float(c["rms_px"]) / math.sqrt(2), s.corner_sigma_floor_px), k,
                               bg.ROBOT_CAPTURES, camera=c["camera"]))
        if p in H_p_p0:
            Xs.append(np.array(c["H_ccs_pn"], float) @ H_p_p0[p] @ H_p0_tcs @ T)
    starts["H_ccs_rcs"] = Xs[0] if len(Xs) == 1 else mean_pose(np.array(Xs))
    if isinstance(s.corner_sigma, (int, float)):
        for b in corners:
            b.sigma = float(s.corner_sigma)

    # ---- consider parameters (systematic terms): (name, group, sigma internal)
    consider = []
    if (s.robot_tilt_systematic_deg or 0) > 0 and not all(c.imu_tilt for c in captures):
        sg = math.radians(s.robot_tilt_systematic_deg)
        consider += [("robot_roll", bg.FLOOR_TILT_COMMON, sg),
                     ("robot_pitch", bg.FLOOR_TILT_COMMON, sg)]
    if s.tracker_levelling_deg > 0:
        consider += [("level_x", bg.TRACKER_LEVELLING, math.radians(s.tracker_levelling_deg)),
                     ("level_y", bg.TRACKER_LEVELLING, math.radians(s.tracker_levelling_deg))]
    hs = s.heading_offset_sigma_deg
    if hs is None and result.get("heading_alignment"):
        ha = result["heading_alignment"]
        n_r = max(len(ha.get("residuals_deg", [])), 1)
        hs = max(float(ha.get("rms_deg", 0.0)), s.heading_sigma_deg) / math.sqrt(n_r)
    if hs:
        consider.append(("yaw_bias", bg.HEADING_OFFSET, math.radians(hs)))
    consider += tilt_consider(captures) + intrinsics_consider(inputs, {b.camera for b in corners})
    measured = bundle.plate_scale or {}
    scales = {p: (PlateScale(p, measured[p].factor, measured[p].sigma, True) if p in measured
                  else PlateScale(p, 1.0, s.plate_scale_prior_ppm * 1e-6))
              for p in [ref] + plates}
    return Observations(ref, plates, images, corners, nests, captures, refl_rcs, starts, consider, flags,
                        scales)


def _ippe_candidates(obj, px, cam: CameraModel) -> list[np.ndarray]:
    """Both IPPE solutions of a plate, each refined by LM: list of H_cam_plate (4, 4)."""
    out = []
    try:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj.reshape(-1, 1, 3), px.reshape(-1, 1, 2), cam.K,
                                                 cam.dist, flags=cv2.SOLVEPNP_IPPE)
    except cv2.error:
        return out
    for k in range(n):
        rv, tv = cv2.solvePnPRefineLM(obj.reshape(-1, 1, 3), px.reshape(-1, 1, 2), cam.K, cam.dist,
                                      rvecs[k].copy(), tvecs[k].copy())
        R, _ = cv2.Rodrigues(rv)
        out.append(make_H(R, tv.reshape(3)))
    return out


def _rms_px(cam, H, obj, px) -> float:
    r = project(cam, transform_points(H, obj)) - px
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


def _consensus_links(links: list[dict], cams: dict, specs: dict, tol_deg: float, flags: list):
    """Choose, per chain image, the plate poses that agree with the other images of the link.

    Returns per link index the chosen (H_acs_from, H_acs_to). Candidates are the sequential poses
    and both IPPE solutions re-estimated from the detections.
    """
    cand: dict[int, dict[str, list[tuple[np.ndarray, float, bool]]]] = {}
    for l in links:
        cam = cams[l["camera"]]
        cd = {}
        for p in (l["from"], l["to"]):
            det = l["detections"][p]
            ids = np.asarray(det["ids"], int)
            obj = specs[p].corners_mm()[ids]
            px = np.asarray(det["corners_px"], float).reshape(-1, 2)
            H_seq = np.array(l[f"H_acs_{p}"], float)
            lst = [(H_seq, _rms_px(cam, H_seq, obj, px), True)]
            for H in _ippe_candidates(obj, px, cam):
                if H[2, 3] > 0 and min(pose_difference(H, c[0])[1] for c in lst) > 0.01:
                    lst.append((H, _rms_px(cam, H, obj, px), False))
            cd[p] = lst
        cand[l["index"]] = cd
    by_pair: dict[tuple[str, str], list[dict]] = {}
    for l in links:
        key = tuple(sorted((l["from"], l["to"])))
        by_pair.setdefault(key, []).append(l)
    chosen = {}
    for (a, b), ls in by_pair.items():
        options = []  # per image: list of (H_b_a, H_acs_a, H_acs_b, cost, is_seq)
        for l in ls:
            ca, cb = cand[l["index"]][a], cand[l["index"]][b]
            opts = []
            best = min(x[1] for x in ca) + min(x[1] for x in cb)
            for (Ha, ra, sa), (Hb, rb, sb) in itertools.product(ca, cb):
                # a candidate whose reprojection is clearly worse than the best is not an option
                if ra + rb > 3.0 * best + 0.5:
                    continue
                opts.append((inv_H(Hb) @ Ha, Ha, Hb, ra + rb, sa and sb))
            options.append(opts)
        if len(ls) == 1:
            pick = [min(range(len(options[0])), key=lambda k: (options[0][k][3], not options[0][k][4]))]
        else:
            best_cost, pick = None, None
            for combo in itertools.islice(itertools.product(*[range(len(o)) for o in options]), 4096):
                Hs = [options[i][k][0] for i, k in enumerate(combo)]
                dis = sum(pose_difference(Hs[i], Hs[j])[1] for i in range(len(Hs)) for j in range(i + 1, len(Hs)))
                cost = (dis, sum(options[i][k][3] for i, k in enumerate(combo)))
                if best_cost is None or cost < best_cost:
                    best_cost, pick = cost, combo
        for l, opts, k in zip(ls, options, pick):
            _, Ha, Hb, _, _ = opts[k]
            chosen[l["index"]] = {a: Ha, b: Hb}
            for p, H in ((a, Ha), (b, Hb)):
                ang = pose_difference(H, np.array(l[f"H_acs_{p}"], float))[1]
                if ang > tol_deg:
                    flags.append({"kind": "start_pose", "image": l["image"], "plate": p,
                                  "angle_deg": float(ang),
                                  "message": f"chain image {l['image']}: the sequential pose of plate {p} "
                                             f"disagrees with the other images of link {a}-{b} by "
                                             f"{ang:.2f} deg (IPPE flip); started from the other solution"})
    return chosen


def _link_start(links, chosen, ref) -> dict[str, np.ndarray]:
    """H_p_p0 of every plate reachable from ``ref``: mean relative pose per link, breadth first."""
    rel: dict[tuple[str, str], list[np.ndarray]] = {}
    for l in links:
        a, b = l["from"], l["to"]
        H_b_a = inv_H(chosen[l["index"]][b]) @ chosen[l["index"]][a]
        rel.setdefault((a, b), []).append(H_b_a)
        rel.setdefault((b, a), []).append(inv_H(H_b_a))
    out = {ref: np.eye(4)}
    frontier = [ref]
    while frontier:
        nxt = []
        for u in frontier:
            for (a, b), Hs in sorted(rel.items()):
                if a == u and b not in out:
                    out[b] = (Hs[0] if len(Hs) == 1 else mean_pose(np.array(Hs))) @ out[a]
                    nxt.append(b)
        frontier = nxt
    return out


def stereo_sigma(co: dict, name: str) -> float:
    """Per-coordinate sigma [mm] of a nest triangulated from ``n`` rays (0 for certificate nests):
    the larger of the pick sigma propagated through the rays' geometry (in the plate plane,
    ``sigma_mm`` of the pipeline's report) and the RMS distance of its rays from the point /
    sqrt(n - 1) (with 2 or 3 rays that estimate alone is often far too small)."""
    rep = (co.get("nest_stereo") or {}).get(name)
    if not rep:
        return 0.0
    d = np.asarray(rep.get("ray_distances_mm") or [], float)
    from_rays = float(np.sqrt(np.mean(d**2)) / math.sqrt(max(len(d) - 1, 1))) if len(d) else 0.0
    return max(from_rays, float(rep.get("sigma_mm") or 0.0))


def _check_nests(nests: list[Nest], thr: float, flags: list) -> None:
    """Flag a nest whose reading disagrees with the others (modifies ``nests`` in place).

    With >= 4 nests: leave-one-out rigid fit, the worst nest is dropped while it exceeds ``thr``
    sigma. With 3 nests: inter-nest distances; the nest common to the two inconsistent distances
    is flagged and only its component along the normal of the nest plane is kept (the in-plane
    components are what the distances test; the normal component cannot be checked with 3 nests).
    """
    while len(nests) >= 4:
        worst, wk = 0.0, -1
        for k in range(len(nests)):
            others = [n for i, n in enumerate(nests) if i != k]
            reg = register_points(np.array([n.p_tcs for n in others]), np.array([n.p_p0 for n in others]))
            r = transform_points(reg.H_dst_src, nests[k].p_tcs)[0] - nests[k].p_p0
            z = np.linalg.norm(r) / (nests[k].sigma * math.sqrt(3))
            if z > worst:
                worst, wk = z, k
        if worst <= thr:
            return
        n = nests.pop(wk)
        flags.append({"kind": "nest", "nest": n.name, "normalized": float(worst),
                      "message": f"nest {n.name}: the tracker reading disagrees with the other nests "
                                 f"({worst:.1f} sigma); left out"})
    if len(nests) != 3:
        return
    bad = []
    for i, j in itertools.combinations(range(3), 2):
        dp = np.linalg.norm(nests[i].p_p0 - nests[j].p_p0)
        dt = np.linalg.norm(nests[i].p_tcs - nests[j].p_tcs)
        s = math.hypot(nests[i].sigma, nests[j].sigma)
        bad.append(((i, j), abs(dp - dt) / s, dp - dt))
    flagged = [b for b in bad if b[1] > thr]
    if len(flagged) == 2 and len(set(flagged[0][0]) & set(flagged[1][0])) == 1:
        k = (set(flagged[0][0]) & set(flagged[1][0])).pop()
        P = np.array([n.p_p0 for n in nests])
        nrm = np.cross(P[1] - P[0], P[2] - P[0])
        nests[k].normal_only = nrm / np.linalg.norm(nrm)
        worst = max(b[1] for b in flagged)
        flags.append({"kind": "nest", "nest": nests[k].name, "normalized": float(worst),
                      "distance_errors_mm": {f"{nests[i].name}-{nests[j].name}": float(d) for (i, j), _, d in bad},
                      "message": f"nest {nests[k].name}: its distances to the other nests disagree between "
                                 f"plate and tracker ({worst:.1f} sigma); only its component normal to the "
                                 "nest plane is used"})
    elif flagged:
        flags.append({"kind": "nest", "nest": None, "normalized": float(max(b[1] for b in flagged)),
                      "message": "tracker registration: nest distances disagree but no single nest explains "
                                 "it; all nests kept"})
