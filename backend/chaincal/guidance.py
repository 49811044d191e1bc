"""Next-best-view guidance: the one next image or robot pose that cuts the uncertainty most.

From a computed session (its joint adjustment at the estimated geometry) the candidates are
generated at the estimated plate, camera and robot poses:

* ``chain_image``: another image of each chain link from the left or right of the first one
  (turned about the vertical through the link's centre), from above, or nearer;
* ``capture``: another robot capture at a position and heading offset from the first capture
  (sideways and along the view by +-200 / 400 mm, heading +-10 deg);
* ``nest_stereo`` (nests from stereo images only): one more stereo image of the reference plate's
  nests; it acts through the nests' sigma, which reweights the nest rows;
* ``shot`` (with an evaluation block only): another evaluation shot at a range the shots so far
  do not cover. Shots do not enter the adjustment: the predicted sigma is the current one, they
  rank after every candidate that gains, and ``buys`` / ``evaluation`` say what they are for
  (the accuracy evaluation and its consistency check at that range).

A candidate whose plates the real camera would not see whole, at a usable angle and with squares
large enough to decode (the simulator's rules, :func:`chaincal.simulate.visibility.plate_detectable`)
is not offered. Each candidate's observations are synthesised at the estimated geometry (every
corner of its plates, the corner sigma the session's own images of those plates had; for a
capture the reflector and heading readings too) and their rows ``J_c`` added to the normal matrix
of the adjustment: the predicted covariance of ``H_ccs_rcs`` is ``(N + J_c^T J_c)^-1`` (its rows of
``H_ccs_rcs``) plus the consider (systematic) part computed the adjustment's way
(:func:`chaincal.adjust.report.consider_covariance`), and so are the print scales' sigmas.
Candidates are ranked by the predicted ``score = (sigma_t / target_t)^2 + (sigma_r / target_r)^2``
(``sigma_t``, ``sigma_r`` root sums of squares over the CCS axes, mm and deg).

Frames: P0 (reference plate) for the geometry, TCS (laser tracker, levelled: z up) for the robot
poses and the top view. ``H_plate_camera`` of a chain image is the camera pose in the frame of
``plate`` (maps camera coordinates into the plate frame), mm.

``nest_stereo`` candidates: ``H_plate_camera`` in the frame of the reference plate. Shots:
``robot_pose`` in the TCS like captures.

Pure core: numpy and the adjustment; no web or database code.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from . import budget_groups as bg
from .adjust import AdjustSettings, adjusted_problem, one_blas_thread
from .adjust.model import Capture, Corners, Problem
from .adjust.observations import stereo_sigma
from .adjust.report import consider_covariance, consider_jacobian, random_covariance
from .adjust.solve import jacobian, transfer
from .bundle import Bundle
from .checks import CheckSettings
from .consistency import predicted as consistency_predicted
from .evaluation import evaluation_shots
from .geometry import Rz_deg, inv_H, make_H, pose_difference, transform_points
from .pipeline import triangulation_covariance
from .robot import align_heading
from .simulate.render import ScenePlate
from .simulate.visibility import in_image, plate_detectable

DEFAULT_TARGET = {"translation_mm": 1.0, "rotation_deg": 0.05}
KINDS = ("chain_image", "capture", "nest_stereo", "shot")
CHAIN_ANGLE_RANGE = (18.0, 65.0)  # view angles the simulator takes chain images at
CAPTURE_ANGLE_RANGE = (15.0, 60.0)  # and robot captures
CHAIN_VIEWS = [("left", 25.0, 0.0, 1.0), ("left", 45.0, 0.0, 1.0), ("right", 25.0, 0.0, 1.0),
               ("right", 45.0, 0.0, 1.0), ("above", 0.0, 20.0, 1.0), ("nearer", 0.0, 0.0, 0.75)]
NEST_VIEWS = [(turn, up, dist) for turn in (-35.0, -20.0, 20.0, 35.0) for up in (20.0, 35.0)
              for dist in (450.0,)]  # nest stereo: (turn about the vertical [deg], raised [deg], distance [mm])
NEST_ANGLE_RANGE = (15.0, 60.0)  # view angles the simulator takes nest stereo images at
SHOT_RANGES_MM = [1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 4500.0]  # evaluation shot ranges offered
SHOT_RANGE_GAP_MM = 300.0  # a range this near an existing shot's is covered
SHOT_DEPTH_MM = (1400.0, 4600.0)  # the simulator's shots: the reference point 1.5-4.5 m from the camera
CAPTURE_OFFSETS = [(side, fwd, yaw) for side in (-400.0, -200.0, 0.0, 200.0, 400.0)
                   for fwd in (-200.0, 0.0, 200.0) for yaw in (-10.0, 0.0, 10.0)
                   if (side, fwd, yaw) != (0.0, 0.0, 0.0)]


@dataclass
class Prediction:
    """Predicted uncertainty: per-axis sigmas of ``H_ccs_rcs`` and the print scales' sigmas."""

    translation_mm: list[float]
    rotation_deg: list[float]
    plate_scale: dict[str, float] = field(default_factory=dict)
    cov: np.ndarray | None = field(default=None, repr=False)  # (6, 6) of H_ccs_rcs [deg, mm]

    @property
    def t(self) -> float:
        """Root sum of squares of the translation sigmas [mm]."""
        return float(np.linalg.norm(self.translation_mm))

    @property
    def r(self) -> float:
        """Root sum of squares of the rotation sigmas [deg]."""
        return float(np.linalg.norm(self.rotation_deg))

    def score(self, target: dict) -> float:
        return (self.t / target["translation_mm"]) ** 2 + (self.r / target["rotation_deg"]) ** 2

    def reached(self, target: dict) -> bool:
        return self.t <= target["translation_mm"] and self.r <= target["rotation_deg"]

    def to_dict(self, target: dict) -> dict:
        return {"translation_mm": self.t, "rotation_deg": self.r,
                "per_axis": {"translation_mm": self.translation_mm, "rotation_deg": self.rotation_deg},
                "plate_scale": self.plate_scale, "reached": self.reached(target)}


class Session:
    """A computed session's adjustment, ready to predict the effect of added observations.

    Parameters
    ----------
    bundle : the session.
    result : its ``chaincal-result/1`` document (with the sequential chain; the joint adjustment is
        solved again here to get its problem).
    settings : :class:`AdjustSettings` of the adjustment (defaults if None).
    """

    def __init__(self, bundle: Bundle, result: dict, settings: AdjustSettings | None = None):
        a = _solved(bundle, result, settings)
        self.bundle, self.result = bundle, result
        self.prob, self.x = a.problem, a.x
        J = jacobian(self.prob, self.x)
        D = consider_jacobian(self.prob, self.x)
        self.N = J.T @ J
        self.JtD = J.T @ D
        # the nest rows (whitened by their sigma) and their consider derivatives: a new nest
        # stereo image changes the nests' sigma, which reweights these rows
        self.nest_rows = {o.name: (o, J[sl], D[sl]) for kind, o, sl in self.prob.rows if kind == "nest"}
        self.cams = {k: v.model_obj() for k, v in bundle.cameras.items()}
        self.specs = dict(bundle.plates)
        co = result["calibration_object"]
        self.links = [l for l in co["links"] if f"image:{l['index']}" in self.prob.slices]
        self.ref = self.prob.ref
        self.H_p0_tcs = self.prob.block_pose(self.x, "tracker")
        self.X = self.prob.block_pose(self.x, "H_ccs_rcs")
        self.H_p0_p = {p: inv_H(self.prob.plate_pose(self.x, p)) for p in self.specs}
        up = self.H_p0_tcs[:3, :3] @ np.array([0.0, 0.0, 1.0])  # the vertical (levelled tracker) in P0
        self.up = up / np.linalg.norm(up)
        self.scene = [ScenePlate(p, spec, self.H_p0_p[p], 32.0 if p == self.ref else 20.0)
                      for p, spec in self.specs.items()]
        self.observed = co["observed_plate"]

    # ---- geometry helpers
    def centre(self, p: str) -> np.ndarray:
        """Centre (3,) of plate ``p`` [mm, P0]."""
        sx, sy = self.specs[p].size_mm
        return transform_points(self.H_p0_p[p], [[sx / 2, sy / 2, 0.0]])[0]

    def sigma(self, kind: str, plate: str) -> float:
        """Corner sigma [px] of a new observation: the median of the session's own (estimated)
        sigmas of that plate in that kind of image (or of all images of the kind)."""
        same = [b.sigma for b in self.prob.corners if b.kind == kind and b.plate == plate]
        anyk = [b.sigma for b in self.prob.corners if b.kind == kind]
        return float(np.median(same or anyk or [0.1]))

    def corners_block(self, kind, plate, cam_name, H_cam_p0, index, group) -> Corners:
        spec = self.specs[plate]
        obj = spec.corners_mm()
        cam = self.cams[cam_name]
        f = self.prob.scale_factor(self.x, plate)
        px = cam.project(transform_points(H_cam_p0 @ self.H_p0_p[plate], obj * f))
        return Corners(kind, f"next-best {kind}", plate, cam, np.arange(len(obj)), obj, px,
                       self.sigma(kind, plate), index, group, camera=cam_name)

    # ---- prediction
    def predict(self, new_images: dict[int, np.ndarray] | None = None, blocks: list | None = None,
                new_captures: list[Capture] | None = None,
                nest_sigma: dict[str, float] | None = None) -> Prediction:
        """Predicted sigmas after adding ``blocks`` (corner blocks), with the new chain image
        blocks ``new_images`` (index -> start ``H_acs_p0``) and ``new_captures``; ``nest_sigma``
        (nest name -> new sigma of its row [mm]) reweights the nest rows (a nest stereo image)."""
        base = self.prob
        new_images, blocks, new_captures = new_images or {}, blocks or [], new_captures or []
        N0, JtD0 = self.N, self.JtD
        if nest_sigma:
            N0, JtD0 = N0.copy(), JtD0.copy()
            for name, sig in nest_sigma.items():
                nst, Jn, Dn = self.nest_rows[name]
                w2 = (nst.sigma / sig) ** 2 - 1.0  # rows whitened by 1/sigma: J'^T J' = (s_old/s_new)^2 J^T J
                N0 += w2 * (Jn.T @ Jn)
                JtD0 += w2 * (Jn.T @ Dn)
        starts = dict(base.starts)
        starts.update({f"image:{j}": H for j, H in new_images.items()})
        starts.update({f"robot:{c.index}": c.H0 for c in new_captures})
        images = [int(k.split(":")[1]) for k in base.slices if k.startswith("image:")] + list(new_images)
        plates = [k.split(":")[1] for k in base.slices if k.startswith("plate:")]
        rows = Problem(base.ref, plates, images, blocks, [], base.captures + new_captures, base.refl_rcs,
                       base.s, starts, base.consider, base.scales)
        x = transfer(base, self.x, rows)
        idx = np.concatenate([np.arange(rows.slices[k].start, rows.slices[k].stop) for k in base.slices])
        N = np.zeros((rows.n, rows.n))
        N[np.ix_(idx, idx)] = N0
        JtD = np.zeros((rows.n, JtD0.shape[1]))
        JtD[idx] = JtD0
        mine = {id(o) for o in [*blocks, *new_captures]}
        sel = np.concatenate([np.arange(sl.start, sl.stop) for _, o, sl in rows.rows if id(o) in mine]
                             or [np.zeros(0, int)])
        if len(sel):
            Jr, Dr = self._new_rows(rows, x, plates, list(new_images), starts, blocks, new_captures, sel)
            N += Jr.T @ Jr
            if rows.consider:
                JtD += Jr.T @ Dr
        Ninv = np.linalg.inv(N)
        C = random_covariance(Ninv, rows)
        if rows.consider:
            C = C + consider_covariance(rows.consider, Ninv[rows.slices["H_ccs_rcs"], :], JtD)[1]
        d = np.sqrt(np.maximum(np.diag(C), 0.0))
        scales = {k.split(":")[1]: math.sqrt(max(float(Ninv[sl, sl][0, 0]), 0.0))
                  for k, sl in rows.slices.items() if k.startswith("scale:")}
        return Prediction(d[3:].tolist(), d[:3].tolist(), scales, C)

    def _new_rows(self, rows: Problem, x: np.ndarray, plates, images, starts, blocks, new_captures, sel):
        """``(J, dr/dc)`` of the added rows ``sel`` of ``rows`` (columns in its layout).

        Computed on a problem that holds only the added observations and new image blocks
        ``images`` (the consider derivatives
        are central differences of the residuals: evaluating the whole session's rows for each
        candidate cost ten times more); the whole problem when its block sizes differ."""
        base = self.prob
        small = Problem(base.ref, plates, images, blocks, [], new_captures, base.refl_rcs, base.s, starts,
                        base.consider, base.scales)
        if any(rows.slices[k].stop - rows.slices[k].start != sl.stop - sl.start for k, sl in small.slices.items()):
            D = consider_jacobian(rows, x)[sel] if rows.consider else np.zeros((len(sel), 0))
            return jacobian(rows, x)[sel], D
        xs = transfer(rows, x, small)
        mine = {id(o) for o in [*blocks, *new_captures]}
        ssel = np.concatenate([np.arange(sl.start, sl.stop) for _, o, sl in small.rows if id(o) in mine])
        Js = jacobian(small, xs)[ssel]
        J = np.zeros((len(ssel), rows.n))
        for k, sl in small.slices.items():
            J[:, rows.slices[k]] = Js[:, sl]
        D = _consider_forward(small, xs)[ssel] if rows.consider else np.zeros((len(ssel), 0))
        return J, D

    # ---- candidates
    def chain_candidates(self) -> list[dict]:
        """Another image of every link from the left, right, above and nearer (visible ones)."""
        out = []
        next_j = max([int(k.split(":")[1]) for k in self.prob.slices if k.startswith("image:")] + [0]) + 1
        seen = set()
        for l in self.links:
            a, b = l["from"], l["to"]
            pair = tuple(sorted((a, b)))
            if pair in seen:
                continue
            seen.add(pair)
            H_acs_p0 = self.prob.block_pose(self.x, f"image:{l['index']}")
            eye0 = inv_H(H_acs_p0)[:3, 3]
            target = 0.5 * (self.centre(a) + self.centre(b))
            cam = l["camera"]
            for side, turn, raise_deg, dist_f in CHAIN_VIEWS:
                eye = _moved_eye(eye0, target, self.up, -turn if side == "left" else turn, raise_deg, dist_f)
                H_p0_cam = _look(eye, target, self.centre(b) - self.centre(a))
                if not all(plate_detectable(self.cams[cam], H_p0_cam, self._plate(p), self.scene,
                                            CHAIN_ANGLE_RANGE) for p in (a, b)):
                    continue
                H_acs_p0n = inv_H(H_p0_cam)
                blocks = [self.corners_block("chain", p, cam, H_acs_p0n, next_j, bg.chain_link('-'.join(pair)))
                          for p in (a, b)]
                pred = self.predict({next_j: H_acs_p0n}, blocks)
                dist_m = np.linalg.norm(eye - target) / 1000.0
                words = (f"Take another image of {a}–{b} from about {turn:.0f}° {side} of the first, {dist_m:.1f} m away"
                         if side in ("left", "right") else
                         f"Take another image of {a}–{b} from about {raise_deg:.0f}° higher than the first, {dist_m:.1f} m away"
                         if side == "above" else
                         f"Take another image of {a}–{b} from the first one's direction but nearer, {dist_m:.1f} m away")
                H_plate_camera = inv_H(self.H_p0_p[a]) @ H_p0_cam
                out.append({"kind": "chain_image", "link": f"{a}-{b}", "plates": [a, b], "camera": cam,
                            "plate": a, "H_plate_camera": H_plate_camera.tolist(), "view": side,
                            "instruction": words + ".", "prediction": pred,
                            "position_tcs": self._tcs(eye), "look_at_tcs": self._tcs(target)})
        return out

    def capture_candidates(self) -> list[dict]:
        """Another robot capture offset from the first one (visible ones, not repeating a capture)."""
        if not self.prob.captures:
            return []
        c0 = self.prob.captures[0]
        T0 = self.prob.robot_pose(self.x, c0, {})[0]
        yaw0 = math.degrees(math.atan2(T0[1, 0], T0[0, 0]))
        H_tcs_ccs0 = T0 @ inv_H(self.X)
        fwd = H_tcs_ccs0[:3, 2].copy()
        fwd[2] = 0.0
        fwd /= np.linalg.norm(fwd)
        right = np.array([-fwd[1], fwd[0], 0.0]) * -1.0  # camera's right seen from above (z up)
        existing = [self.prob.robot_pose(self.x, c, {})[0] for c in self.prob.captures]
        cam_name = next((c["camera"] for c in self.result["captures"]), "robot")
        cam = self.cams.get(cam_name)
        refl_rcs = self.prob.refl_rcs
        k_new = max(c.index for c in self.prob.captures) + 1
        sig_refl = float(np.median([c.sigma_refl for c in self.prob.captures]))
        out = []
        for side, along, dyaw in CAPTURE_OFFSETS:
            yaw = yaw0 + dyaw
            t = T0[:3, 3] + side * right + along * fwd
            T = make_H(Rz_deg(yaw), t)
            if any(np.linalg.norm(E[:3, 3] - t) < 50.0 and
                   abs(_wrap(math.degrees(math.atan2(E[1, 0], E[0, 0])) - yaw)) < 3.0 for E in existing):
                continue
            H_p0_ccs = self.H_p0_tcs @ T @ inv_H(self.X)
            if cam is None or not plate_detectable(cam, H_p0_ccs, self._plate(self.observed), self.scene,
                                                   CAPTURE_ANGLE_RANGE):
                continue
            refl = transform_points(T, refl_rcs)[0]
            like = self.prob.captures[0]  # the new pose stands on the same floor as the others
            cap = Capture(k_new, "next-best capture", refl, yaw, sig_refl, T, tilt_sigma=like.tilt_sigma,
                          tilt_held=like.tilt_held)
            block = self.corners_block("capture", self.observed, cam_name, inv_H(H_p0_ccs), k_new, bg.ROBOT_CAPTURES)
            pred = self.predict(blocks=[block], new_captures=[cap])
            out.append({"kind": "capture", "camera": cam_name, "plate": self.observed,
                        "robot_pose": {"reflector_tcs": refl.tolist(), "yaw_deg": _wrap(yaw)},
                        "offset": {"sideways_mm": side, "forward_mm": along, "turn_deg": dyaw},
                        "instruction": _capture_words(side, along, dyaw, refl, yaw),
                        "prediction": pred, "position_tcs": (T @ inv_H(self.X))[:3, 3].tolist(),
                        "look_at_tcs": self._tcs(self.centre(self.observed))})
        return out

    def nest_stereo_candidates(self) -> list[dict]:
        """One more nest stereo image of the reference plate (its nests from the stereo images):
        from the left or right of its face and above, visible ones; none for certificate nests
        or a result without the stereo rays."""
        ns = self.bundle.nest_stereo
        rep = (self.result["calibration_object"].get("nest_stereo") or {})
        if ns is None or not rep or not all(r.get("rays") for r in rep.values()):
            return []
        cam_name = ns.camera
        cam = self.cams[cam_name]
        ref = self.ref
        c = self.centre(ref)
        front = self.H_p0_p[ref][:3, :3] @ np.array([0.0, 0.0, -1.0])  # the printed face looks along -z
        surf = {n: np.array(r["surface_point_mm"], float) for n, r in rep.items()}
        pts = np.array(list(surf.values()))
        H_p_p0 = inv_H(self.H_p0_p[ref])
        surf_p = {n: transform_points(H_p_p0, X)[0] for n, X in surf.items()}  # in the plate frame
        out = []
        for turn, raise_deg, dist in NEST_VIEWS:
            eye = _moved_eye(c + dist * front, c, self.up, turn, raise_deg, 1.0)
            H_p0_cam = _look(eye, c, np.cross(self.up, front) if abs(front @ self.up) < 0.95 else
                             self.H_p0_p[ref][:3, 0])
            if not (plate_detectable(cam, H_p0_cam, self._plate(ref), self.scene, NEST_ANGLE_RANGE)
                    and in_image(cam, transform_points(inv_H(H_p0_cam), pts))):
                continue
            new_sig, nest_rep = {}, {}
            for n, r in rep.items():
                stereo_now = stereo_sigma(self.result["calibration_object"], n)
                after = _stereo_after(r, eye, surf[n], ns.pick_sigma_px, float(np.sqrt(cam.K[0, 0] * cam.K[1, 1])))
                nst = self.nest_rows[n][0] if n in self.nest_rows else None
                if nst is None:
                    continue
                other2 = max(nst.sigma**2 - stereo_now**2, 0.0)  # the tracker's and the certificate's part
                new_sig[n] = math.sqrt(other2 + after**2)
                nest_rep[n] = {"stereo_now_mm": stereo_now, "stereo_predicted_mm": after,
                               "row_now_mm": nst.sigma, "row_predicted_mm": new_sig[n]}
            pred = self.predict(nest_sigma=new_sig)
            side = "left" if turn < 0 else "right"
            words = (f"Take another nest stereo image of {ref} from about {abs(turn):.0f}° {side} of its face and "
                     f"{raise_deg:.0f}° above, {np.linalg.norm(eye - c) / 1000.0:.2f} m away, with every nest in view, "
                     "and tap the nests' centres.")
            out.append({"kind": "nest_stereo", "camera": cam_name, "plate": ref, "plates": [ref],
                        "H_plate_camera": (H_p_p0 @ H_p0_cam).tolist(), "view": side, "instruction": words,
                        "prediction": pred, "nest_sigma_mm": nest_rep,
                        "nests_px": {n: cam.project(transform_points(inv_H(H_p0_cam) @ self.H_p0_p[ref], X))[0].tolist()
                                     for n, X in surf_p.items()},
                        "position_tcs": self._tcs(eye), "look_at_tcs": self._tcs(c)})
        return out

    def shot_candidates(self, current: Prediction) -> list[dict]:
        """More evaluation shots of the reference point at ranges the shots so far do not cover.

        Evaluation shots do not enter the adjustment: their ``predicted_sigma`` is the current
        one. What a shot buys is the evaluation's reach: the accuracy evaluation and its
        consistency check (``evaluation.consistency``) then test the delivered sigma at that
        range. Offered only when the bundle has an evaluation block (the reference point)."""
        ev = self.bundle.evaluation
        if ev is None or not ev.shots:
            return []
        heading = None
        if self.bundle.heading_alignment is not None:
            heading = align_heading([(np.array(r.reflector_tcs), r.imu_yaw_deg)
                                     for r in self.bundle.heading_alignment.readings], self.bundle.robot.reflector_rcs)
        shots = evaluation_shots(self.bundle, heading)
        p_ref = np.array(ev.reference_point_tcs, float)
        cam_name = self.bundle.shot_camera(ev.shots[0])
        cam = self.cams[cam_name]
        X = self.X
        depths = [float(transform_points(X @ inv_H(H), p_ref)[0][2]) for _, H in shots]
        T1 = shots[0][1]
        H_tcs_c1 = T1 @ inv_H(X)
        c1, z_cam = H_tcs_c1[:3, 3], H_tcs_c1[:3, 2]
        v = p_ref - c1
        vh = np.array([v[0], v[1], 0.0])
        vh /= np.linalg.norm(vh)
        yaw = math.degrees(math.atan2(T1[1, 0], T1[0, 0]))
        adj = self.result.get("adjusted") or {}
        inputs = adj.get("uncertainty_inputs") or {}
        tilt = float(((inputs.get("floor_tilt_sigma_deg") or {}).get("value")) or 0.0)
        heading_sigma = float((adj.get("settings") or {}).get("heading_sigma_deg") or 0.01)
        pick = CheckSettings().shot_pick_sigma_px
        refl_rcs = np.array(self.bundle.robot.reflector_rcs, float)
        covered = f"{min(depths) / 1000:.1f}-{max(depths) / 1000:.1f} m" if len(depths) > 1 else f"{depths[0] / 1000:.1f} m"
        out = []
        for r in SHOT_RANGES_MM:
            gap = min(abs(r - d) for d in depths)
            if gap < SHOT_RANGE_GAP_MM:
                continue
            step = (depths[0] - r) / float(z_cam @ vh)
            T = T1.copy()
            T[:3, 3] = T1[:3, 3] + step * vh
            p_c = transform_points(X @ inv_H(T), p_ref)
            depth = float(p_c[0, 2])
            if not (SHOT_DEPTH_MM[0] < depth < SHOT_DEPTH_MM[1] and in_image(cam, p_c, 0.05)):
                continue
            px = cam.project(p_c)[0]
            _, P = consistency_predicted(X, current.cov, [(px, T)], [cam], p_ref, refl_rcs, tilt, heading_sigma, pick)
            e_perp = math.sqrt(float(np.trace(P)))
            refl = transform_points(T, refl_rcs)[0]
            buys = (f"tests the delivered sigma at {depth / 1000:.1f} m, where the {len(depths)} shot(s) so far "
                    f"({covered}) do not reach: the accuracy evaluation and its consistency check then cover that range "
                    f"(expect e_perp about {e_perp:.1f} mm); it does not enter the adjustment, so the sigma of H_ccs_rcs "
                    f"stays {current.t:.2f} mm / {current.r:.3f}°")
            out.append({"kind": "shot", "camera": cam_name, "plate": None,
                        "robot_pose": {"reflector_tcs": refl.tolist(), "yaw_deg": _wrap(yaw)},
                        "instruction": (f"Drive the robot {abs(step):.0f} mm {'towards' if step > 0 else 'away from'} "
                                        f"the reference point from the first shot (reflector at {refl[0]:.0f}, {refl[1]:.0f}, "
                                        f"{refl[2]:.0f} mm in the tracker frame, heading {_wrap(yaw):.1f}°) and take an "
                                        f"evaluation shot of it, {depth / 1000:.1f} m away."),
                        "buys": buys[0].upper() + buys[1:] + ".",
                        "evaluation": {"range_mm": depth, "ranges_covered_mm": sorted(depths),
                                       "range_gap_mm": gap, "predicted_e_perp_mm": e_perp,
                                       "n_shots_after": len(depths) + 1, "point_px": px.tolist()},
                        "prediction": current, "position_tcs": (T @ inv_H(X))[:3, 3].tolist(),
                        "look_at_tcs": p_ref.tolist()})
        return out

    def _plate(self, name: str) -> ScenePlate:
        return next(p for p in self.scene if p.name == name)

    def _tcs(self, p_p0: np.ndarray) -> list[float]:
        return transform_points(inv_H(self.H_p0_tcs), p_p0)[0].tolist()

    def top_view(self) -> dict:
        """Plan view (TCS x, y [mm]) of the plates, the chain cameras and the robot camera."""
        to_tcs = inv_H(self.H_p0_tcs)
        chain = [{"link": f"{l['from']}-{l['to']}", "image": l["image"],
                  "position_tcs": (to_tcs @ inv_H(self.prob.block_pose(self.x, f"image:{l['index']}")))[:3, 3].tolist()}
                 for l in self.links]
        caps = [{"image": c.image,
                 "position_tcs": (self.prob.robot_pose(self.x, c, {})[0] @ inv_H(self.X))[:3, 3].tolist()}
                for c in self.prob.captures]
        return {"frame": "TCS (levelled: x, y horizontal), mm",
                "plates": [{"name": p, "centre_tcs": self._tcs(self.centre(p))} for p in self.specs],
                "chain_images": chain, "captures": caps}


def _consider_forward(prob: Problem, x: np.ndarray) -> np.ndarray:
    """:func:`chaincal.adjust.report.consider_jacobian` by forward differences (k + 1 residual
    evaluations instead of 2k; the step is 1e-3 of each consider sigma, so the difference from
    the central one is far below the prediction's other approximations) for the added rows."""
    out = np.zeros((prob.m, len(prob.consider)))
    r0 = prob.residuals(x, np.zeros(len(prob.consider)))
    for i, (_, _, sig) in enumerate(prob.consider):
        e = np.zeros(len(prob.consider))
        h = max(sig, 1e-9) * 1e-3
        e[i] = h
        out[:, i] = (prob.residuals(x, e) - r0) / h
    return out


def _solved(bundle: Bundle, result: dict, settings: AdjustSettings | None):
    """The adjustment's problem at its solution. Gauss-Newton from the start values alone (no
    sparse trust-region stage) is tried first, 40 % quicker; when its H_ccs_rcs is not the one the
    result reports (within 1e-3 mm and 1e-5 deg) the adjustment is solved as it was."""
    s = settings or AdjustSettings()
    a = adjusted_problem(bundle, result, dataclasses.replace(s, lsq_max_nfev=0))
    reported = (result.get("adjusted") or {}).get("H_ccs_rcs")
    if reported is not None:
        dt, dr = pose_difference(a.problem.block_pose(a.x, "H_ccs_rcs"), np.array(reported, float))
        if dt < 1e-3 and dr < 1e-5:
            return a
    return adjusted_problem(bundle, result, s)


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _stereo_after(rep: dict, eye: np.ndarray, X: np.ndarray, pick_sigma_px: float, f_px: float) -> float:
    """Predicted stereo sigma [mm] of a nest (the adjustment's :func:`stereo_sigma`) after one
    more ray from the camera centre ``eye`` (3,) [mm, P0] to its surface point ``X`` (3,).

    The pick sigma through the rays' geometry (``sigma_mm``) is recomputed with the new ray; the
    estimate from the rays' distances is scaled by its expected change: with ``n`` rays the
    squared distances sum to ``2n - 3`` times a ray's variance, so ``mean(d^2) / (n - 1)`` goes
    by ``(2n - 1)(n - 1) / ((n + 1)(2n - 3))`` with one more ray."""
    rays = [(np.array(r["origin_mm"], float), np.array(r["direction"], float), float(r["f_px"])) for r in rep["rays"]]
    d = (X - eye) / np.linalg.norm(X - eye)
    cov = triangulation_covariance(X, rays + [(eye, d, f_px)], pick_sigma_px)
    geom = float(np.sqrt(np.mean(np.diag(cov)[:2])))
    dist = np.asarray(rep.get("ray_distances_mm") or [], float)
    n = len(dist)
    from_rays = float(np.sqrt(np.mean(dist**2)) / math.sqrt(max(n - 1, 1))) if n else 0.0
    if n >= 2:
        from_rays *= math.sqrt((2 * n - 1) * (n - 1) / ((n + 1) * (2 * n - 3)))
    return max(from_rays, geom)


def _moved_eye(eye0, target, up, turn_deg, raise_deg, dist_f) -> np.ndarray:
    """The camera centre ``eye0`` (3,) turned about the vertical ``up`` through ``target`` by
    ``turn_deg`` (positive: counter-clockwise seen from above, to the right of an operator at
    ``eye0`` facing ``target``), raised by ``raise_deg`` and its distance
    scaled by ``dist_f``."""
    v = eye0 - target
    v = Rotation.from_rotvec(up * math.radians(turn_deg)).apply(v)
    if raise_deg:
        axis = np.cross(v, up)
        axis /= np.linalg.norm(axis)
        v = Rotation.from_rotvec(axis * math.radians(raise_deg)).apply(v)
    return target + dist_f * v


def _look(eye, target, along) -> np.ndarray:
    """``H_w_cam`` (4, 4) of an OpenCV camera at ``eye`` looking at ``target``, image x along
    ``along`` (the link a -> b lies across the landscape image)."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = along - (along @ z) * z
    x /= np.linalg.norm(x)
    return make_H(np.column_stack([x, np.cross(z, x), z]), eye)


def _capture_words(side, along, dyaw, refl, yaw) -> str:
    """One sentence for a robot capture offset ``side``/``along`` [mm] and turned ``dyaw`` [deg]
    (positive: to the left, counter-clockwise from above) from the first capture."""
    parts = []
    if side:
        parts.append(f"{abs(side):.0f} mm {'right' if side > 0 else 'left'}")
    if along:
        parts.append(f"{abs(along):.0f} mm {'towards the plate' if along > 0 else 'back'}")
    turn = f"turn it {abs(dyaw):.0f}° {'left' if dyaw > 0 else 'right'}" if dyaw else ""
    if parts:
        act = f"Drive the robot {' and '.join(parts)} from the first capture" + (f", {turn}," if turn else "")
    else:
        act = (f"At the first capture's place, turn the robot {abs(dyaw):.0f}° {'left' if dyaw > 0 else 'right'}"
               if dyaw else "At the first capture's place,")
    return (f"{act} and take another capture (reflector at {refl[0]:.0f}, {refl[1]:.0f}, {refl[2]:.0f} mm "
            f"in the tracker frame, heading {_wrap(yaw):.1f}°).")


def next_best(bundle: Bundle, result: dict, target: dict | None = None,
              settings: AdjustSettings | None = None, limit: int = 10) -> dict:
    """Ranked next-best-view candidates of a computed session.

    Parameters
    ----------
    bundle, result : the session and its computed ``chaincal-result/1`` document.
    target : ``{"translation_mm", "rotation_deg"}`` (root sums of squares of the per-axis sigmas
        of ``H_ccs_rcs``); default :data:`DEFAULT_TARGET`.
    settings : the adjustment's settings (defaults if None).
    limit : this many candidates, best first, then the best of each kind not among them; the
        lowest-ranked offered one is in ``lowest``.

    Returns
    -------
    dict
        ``target``, ``current`` (sigma, ``reached``), ``candidates[]`` (``kind``, ``rank``,
        ``predicted_sigma``, ``gain`` (fraction of the score removed), ``instruction``, for chain
        and nest stereo images ``camera``, ``plate``, ``H_plate_camera`` (4x4 mm; chain images
        also ``link``; nest stereo ``nest_sigma_mm`` per nest), for captures and shots
        ``robot_pose`` (``reflector_tcs``, ``yaw_deg``; shots also ``buys`` and
        ``evaluation``)), ``n_offered``, ``lowest`` and ``top_view``.
    """
    target = dict(target or DEFAULT_TARGET)
    with one_blas_thread():
        ses = Session(bundle, result, settings)
        current = ses.predict()
        cands = (ses.chain_candidates() + ses.capture_candidates() + ses.nest_stereo_candidates()
                 + ses.shot_candidates(current))
    base = current.score(target)
    for c in cands:
        p = c.pop("prediction")
        c["predicted_sigma"] = p.to_dict(target)
        c["gain"] = 1.0 - p.score(target) / base if base > 0 else 0.0
        c["score"] = p.score(target)
        if c["kind"] == "shot":  # the adjustment gains nothing from it (exactly)
            c["gain"], c["score"] = 0.0, base
    # by the predicted score; a shot after every candidate that gains (ties: shots last), the
    # shots among themselves by how far their range is from the covered ones
    cands.sort(key=lambda c: (c["score"], c["kind"] == "shot",
                              -(c.get("evaluation") or {}).get("range_gap_mm", 0.0)))
    for i, c in enumerate(cands):
        c["rank"] = i + 1
    shown = cands[:limit]
    for kind in KINDS:  # the best of every kind is listed too
        best = next((c for c in cands if c["kind"] == kind), None)
        if best is not None and best not in shown:
            shown.append(best)
    return {"target": target, "current": current.to_dict(target), "candidates": shown,
            "n_offered": len(cands), "lowest": cands[-1] if cands else None, "top_view": ses.top_view()}
