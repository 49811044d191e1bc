"""The model of the joint adjustment: parameter blocks, residuals and their analytic Jacobian.

Parameter blocks (each a slice of the parameter vector ``x``, see :class:`Problem`):

* ``plate:<p>`` (6): ``H_p_p0`` of every plate but the reference plate,
* ``image:<j>`` (6): ``H_acs_p0`` of chain image ``j``,
* ``tracker`` (6): ``H_p0_tcs``,
* ``H_ccs_rcs`` (6): the calibration,
* ``robot:<k>`` (4 or 6): ``H_tcs_rcs`` of capture ``k`` as [d yaw rad, dx, dy, dz mm] (+ [pitch,
  roll] rad when a capture has a tilt prior: the floor tilt, ``robot_tilt_sigma_deg``, or IMU roll/pitch).
* ``scale:<p>`` (1): the print-scale factor of plate ``p`` (printed / nominal size) minus its
  prior value, for the plates whose scale is estimated (:class:`PlateScale`); the plate's corners
  are ``factor * nominal`` about the plate origin, in the plate plane. Each has a prior row
  ``factor - prior`` with the prior sigma (nominal 1 or the operator's measured value).

Pose blocks are ``[Exp(w) R0 | t0 + v]`` (:mod:`.lie`). Residual terms (rows) are whitened by
their sigma: corners (2 per kept corner), nests (3, or 1 along the nest-plane normal), robot
reflector readings (3), headings (1) and the tilt prior (2).

Each term is evaluated by one function that returns its residuals and, on request, its
derivative with respect to every block it depends on; :meth:`Problem.jacobian` assembles them into
the sparse Jacobian, so residuals and Jacobian cannot disagree about the model. A new block (e.g.
a print-scale factor per plate) is one more entry of ``slices`` and one more key in the
derivative dict of the terms it affects: in :meth:`Problem._corner_term`, ``M`` is
``d p_cam / d p_p0``, so the print-scale column of plate p (points ``factor * p_nominal``) is
``(d uv / d p_cam) @ M @ R_p_p0^T @ p_nominal``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, lil_matrix

from .. import budget_groups as bg
from ..geometry import CameraModel, inv_H, make_H, transform_points
from .lie import Rx, Ry, Rz, dRx, dRy, dRz, left_jacobian, pose, project, skew, wrap_rad
from .settings import AdjustSettings


@dataclass
class Corners:
    """Corners of one plate in one image. ``kind`` is "chain" or "capture"."""

    kind: str
    image: str
    plate: str
    cam: CameraModel
    ids: np.ndarray  # (n,)
    obj: np.ndarray  # (n, 3) plate frame [mm]
    px: np.ndarray  # (n, 2)
    sigma: float  # px, per coordinate
    index: int  # chain image index or capture index
    group: str  # budget group
    keep: np.ndarray = None  # (n,) bool
    camera: str = ""  # camera name (its intrinsics are consider parameters ``intr:<camera>:<k>``)

    def __post_init__(self):
        if self.keep is None:
            self.keep = np.ones(len(self.ids), bool)


@dataclass
class Nest:
    name: str
    p_p0: np.ndarray
    p_tcs: np.ndarray
    sigma: float
    normal_only: np.ndarray | None = None  # unit normal: keep only this component (outlier of 3)
    in_print: bool = False  # p_p0 triangulated from images (nest stereo): in the print's units


@dataclass
class Capture:
    index: int
    image: str
    refl_tcs: np.ndarray
    yaw_deg: float
    sigma_refl: float
    H0: np.ndarray  # start H_tcs_rcs
    active: bool = True
    tilt0: tuple[float, float] = (0.0, 0.0)  # (pitch, roll) [rad] the pose is read with (IMU or 0)
    tilt_sigma: float = 0.0  # prior sigma [rad] of this pose's own roll/pitch (0: held at tilt0)
    tilt_held: float = 0.0  # sigma [rad] of the held roll/pitch (consider ``tilt_pitch:<k>``)
    imu_tilt: bool = False  # roll/pitch read by an IMU: the floor's common tilt does not apply


@dataclass
class PlateScale:
    """Print scale of one plate: its prior value and sigma, and whether it is estimated.

    Attributes
    ----------
    plate : plate name.
    prior : printed / nominal size before the adjustment (1, or the measured factor).
    prior_sigma : sigma of ``prior`` (the settings' typical print error, or the measured sigma).
    measured : True when ``prior`` comes from the bundle's ``plate_scale`` block.
    estimate : True when the factor is a parameter (observable); False: held at ``prior``.
    sigma_if_estimated : posterior sigma the data gave when observability was decided.
    insignificant : True when the plate was observable but the significance test (docs/
        adjustment.md) found the estimated factors consistent with their priors: it is then held
        at the prior, with ``sigma_if_estimated`` as a systematic term of the budget.
    """

    plate: str
    prior: float
    prior_sigma: float
    measured: bool = False
    estimate: bool = False
    sigma_if_estimated: float | None = None
    insignificant: bool = False

    def held_sigma(self, s) -> float:
        """Sigma of the factor when held (a systematic term of the budget; 0: none).

        Measured: its measured sigma. Unmeasured: ``plate_scale_ppm`` of the settings ``s``; when
        the scales are estimated (``s.plate_scale == "estimate"``) but this plate is not
        observable, at least its prior sigma: nothing narrowed what a print is known to be.
        Insignificant: the prior sigma (at least the posterior the data gave): held at the prior,
        its error is what was known of the print before the adjustment (with the posterior
        instead, real prints 2-3 posterior sigma off made the delivered sigma optimistic, a
        squared Mahalanobis distance of 56 in rendered Scene B seed 0).
        """
        sig = self.prior_sigma if self.measured else s.plate_scale_ppm * 1e-6
        if self.insignificant:
            return max(sig, self.prior_sigma, self.sigma_if_estimated or 0.0)
        if s.plate_scale == "estimate":
            sig = max(sig, self.prior_sigma)
        return sig


def _fwd(H: np.ndarray, w: np.ndarray, y: np.ndarray):
    """For ``y' = R y + t`` of a pose block: d y'/d(w, v) (n, 3, 6) at ``y' = y`` (n, 3) mapped."""
    n = len(y)
    d = np.empty((n, 3, 6))
    d[:, :, :3] = -skew(y - H[:3, 3]) @ left_jacobian(w)
    d[:, :, 3:] = np.eye(3)
    return d


def _inv(H: np.ndarray, w: np.ndarray, x: np.ndarray):
    """For ``y = R^T (x - t)`` of a pose block: d y/d(w, v) (n, 3, 6) at points ``x`` (n, 3)."""
    Rt = H[:3, :3].T
    n = len(x)
    d = np.empty((n, 3, 6))
    d[:, :, :3] = Rt @ skew(x - H[:3, 3]) @ left_jacobian(w)
    d[:, :, 3:] = -Rt
    return d


class Problem:
    """Parameter layout, residuals and Jacobian of one joint adjustment."""

    def __init__(self, ref, plates, images, corners, nests, captures, refl_rcs, s: AdjustSettings,
                 starts: dict, consider: list[tuple[str, str, float]],
                 scales: dict[str, PlateScale] | None = None):
        self.ref, self.s = ref, s
        self.corners = corners
        self.nests = nests
        self.captures = [c for c in captures if c.active]
        self.refl_rcs = refl_rcs
        self.starts = starts  # block name -> H0
        self.consider = consider  # (name, kind, sigma in internal units)
        self.tilt = any(c.tilt_sigma > 0 for c in captures if c.active)
        self.slices: dict[str, slice] = {}
        n = 0
        for p in plates:
            self.slices[f"plate:{p}"] = slice(n, n + 6); n += 6
        for j in images:
            self.slices[f"image:{j}"] = slice(n, n + 6); n += 6
        self.slices["tracker"] = slice(n, n + 6); n += 6
        self.slices["H_ccs_rcs"] = slice(n, n + 6); n += 6
        nr = 6 if self.tilt else 4
        for c in self.captures:
            self.slices[f"robot:{c.index}"] = slice(n, n + nr); n += nr
        self.scales = scales or {}
        for p, sc in self.scales.items():
            if sc.estimate:
                self.slices[f"scale:{p}"] = slice(n, n + 1); n += 1
        self.n = n
        self._build_rows()

    # -- layout of residual rows
    def _build_rows(self):
        rows, r = [], 0
        for b in self.corners:
            m = int(b.keep.sum()) * 2
            rows.append(("corners", b, slice(r, r + m))); r += m
        for nst in self.nests:
            m = 1 if nst.normal_only is not None else 3
            rows.append(("nest", nst, slice(r, r + m))); r += m
        for c in self.captures:
            rows.append(("reflector", c, slice(r, r + 3))); r += 3
            rows.append(("yaw", c, slice(r, r + 1))); r += 1
            if self.tilt:
                rows.append(("tilt", c, slice(r, r + 2))); r += 2
        for p, sc in self.scales.items():
            if sc.estimate and sc.prior_sigma > 0:
                rows.append(("scale_prior", sc, slice(r, r + 1))); r += 1
        self.rows, self.m = rows, r

    def deps(self, kind, obj) -> list[str]:
        if kind == "corners":
            if obj.kind == "chain":
                d = [f"image:{obj.index}"]
            else:
                d = ["H_ccs_rcs", f"robot:{obj.index}", "tracker"]
            d += [f"plate:{obj.plate}"] if obj.plate != self.ref else []
            return d + ([f"scale:{obj.plate}"] if f"scale:{obj.plate}" in self.slices else [])
        if kind == "nest":
            sc = f"scale:{self.ref}"
            return ["tracker"] + ([sc] if obj.in_print and sc in self.slices else [])
        if kind == "scale_prior":
            return [f"scale:{obj.plate}"]
        return [f"robot:{obj.index}"]

    def scale_factor(self, x, p: str) -> float:
        """Print-scale factor (printed / nominal) of plate ``p``: estimated or held."""
        sc = self.scales.get(p)
        if sc is None:
            return 1.0
        sl = self.slices.get(f"scale:{p}")
        return sc.prior + (float(x[sl][0]) if sl is not None else 0.0)

    def sparsity(self):
        A = lil_matrix((self.m, self.n), dtype=int)
        for kind, obj, sl in self.rows:
            for d in self.deps(kind, obj):
                A[sl, self.slices[d]] = 1
        return A

    # -- poses from the parameter vector
    def plate_pose(self, x, p):  # H_p_p0
        if p == self.ref:
            return np.eye(4)
        return pose(x[self.slices[f"plate:{p}"]], self.starts[f"plate:{p}"])

    def block_pose(self, x, name):
        return pose(x[self.slices[name]], self.starts[name])

    def robot_pose(self, x, c: Capture, cons: dict, jac: bool = False):
        """``(H_tcs_rcs, yaw, pitch, roll)`` [rad] of capture ``c``; with ``jac`` also
        d R / d(yaw, pitch, roll) (3, 3, 3) (last index: the angle)."""
        q = x[self.slices[f"robot:{c.index}"]]
        H0 = self.starts[f"robot:{c.index}"]
        yaw = math.atan2(H0[1, 0], H0[0, 0]) + q[0]
        common = 0.0 if c.imu_tilt else 1.0  # the floor's common tilt (consider parameter)
        pitch = (c.tilt0[0] + (q[4] if self.tilt else 0.0) + common * cons.get("robot_pitch", 0.0)
                 + cons.get(f"tilt_pitch:{c.index}", 0.0))
        roll = (c.tilt0[1] + (q[5] if self.tilt else 0.0) + common * cons.get("robot_roll", 0.0)
                + cons.get(f"tilt_roll:{c.index}", 0.0))
        L = np.eye(3)
        if "level_x" in cons or "level_y" in cons:
            L = Rx(cons.get("level_x", 0.0)) @ Ry(cons.get("level_y", 0.0))
        Z, Y, Xr = Rz(yaw), Ry(pitch), Rx(roll)
        out = (make_H(L @ Z @ Y @ Xr, H0[:3, 3] + q[1:4]), yaw, pitch, roll)
        if not jac:
            return out
        dR = np.stack([L @ dRz(yaw) @ Y @ Xr, L @ Z @ dRy(pitch) @ Xr, L @ Z @ Y @ dRx(roll)], axis=-1)
        return out + (dR,)

    # -- residual terms: (residuals, {block: d residuals / d block} or None)
    def poses(self, x) -> dict[str, np.ndarray]:
        """Pose (4, 4) of every pose block (plates, images, tracker, H_ccs_rcs) and of the reference plate."""
        P = {name: self.block_pose(x, name) for name in self.slices
             if not name.startswith(("robot:", "scale:"))}
        P[f"plate:{self.ref}"] = np.eye(4)
        return P

    def camera(self, b: Corners, cons: dict) -> CameraModel:
        """The camera of corners ``b``, its intrinsics moved by the consider parameters
        ``intr:<camera>:<k>`` (OpenCV's stdDeviationsIntrinsics order: fx, fy, cx, cy, dist...)."""
        pre = f"intr:{b.camera}:"
        dv = [(int(k[len(pre):]), v) for k, v in cons.items() if k.startswith(pre) and v != 0.0]
        if not dv:
            return b.cam
        K, dist = b.cam.K.copy(), b.cam.dist.copy()
        for k, v in dv:
            if k < 4:
                K[(0, 1, 0, 1)[k], (0, 1, 2, 2)[k]] += v
            else:
                dist[k - 4] += v
        return CameraModel(K, dist, b.cam.width, b.cam.height)

    def _corner_term(self, x, b: Corners, cons: dict, P: dict, robots: dict, jac: bool):
        """Reprojection residuals (2 per kept corner) of corners ``b`` and their derivatives.

        The corner points (n, 3) go plate p -> P0 -> (chain image: ACS of that image; capture: TCS
        -> RCS -> CCS), ``p_cam`` being the point in the camera that saw them; ``M`` (3, 3) is
        ``d p_cam / d p_p0``, which the plate and print-scale columns share.
        """
        cam = self.camera(b, cons)
        p_nominal = b.obj[b.keep] * (1.0 + cons.get(f"scale:{b.plate}", 0.0))  # (n, 3) plate frame
        p_p = p_nominal * self.scale_factor(x, b.plate)  # as printed
        d: dict[str, np.ndarray] = {}
        H_p_p0 = P[f"plate:{b.plate}"]
        p_p0 = (p_p - H_p_p0[:3, 3]) @ H_p_p0[:3, :3]
        if b.kind == "chain":
            name = f"image:{b.index}"
            H_acs_p0 = P[name]
            p_cam = p_p0 @ H_acs_p0[:3, :3].T + H_acs_p0[:3, 3]  # p_acs
            if jac:
                d[name] = _fwd(H_acs_p0, x[self.slices[name]], p_cam)
                M = H_acs_p0[:3, :3]  # d p_acs / d p_p0
        else:
            H_tcs_rcs, dR = robots[b.index][0], robots[b.index][4]
            H_p0_tcs, H_ccs_rcs = P["tracker"], P["H_ccs_rcs"]
            p_tcs = (p_p0 - H_p0_tcs[:3, 3]) @ H_p0_tcs[:3, :3]
            p_rcs = (p_tcs - H_tcs_rcs[:3, 3]) @ H_tcs_rcs[:3, :3]
            p_cam = p_rcs @ H_ccs_rcs[:3, :3].T + H_ccs_rcs[:3, 3]  # p_ccs
            if jac:
                R_ccs_rcs = H_ccs_rcs[:3, :3]
                d["H_ccs_rcs"] = _fwd(H_ccs_rcs, x[self.slices["H_ccs_rcs"]], p_cam)
                R_ccs_tcs = R_ccs_rcs @ H_tcs_rcs[:3, :3].T  # d p_ccs / d p_tcs
                nr = 6 if self.tilt else 4
                dp_rcs = np.empty((len(p_cam), 3, nr))  # d p_rcs / d robot block
                y = p_tcs - H_tcs_rcs[:3, 3]
                dp_rcs[:, :, 0] = y @ dR[:, :, 0]  # (dR/dyaw)^T y
                dp_rcs[:, :, 1:4] = -H_tcs_rcs[:3, :3].T
                if self.tilt:
                    dp_rcs[:, :, 4] = y @ dR[:, :, 1]
                    dp_rcs[:, :, 5] = y @ dR[:, :, 2]
                d[f"robot:{b.index}"] = R_ccs_rcs @ dp_rcs
                d["tracker"] = R_ccs_tcs @ _inv(H_p0_tcs, x[self.slices["tracker"]], p_p0)
                M = R_ccs_tcs @ H_p0_tcs[:3, :3].T  # d p_ccs / d p_p0
        if not jac:
            return (project(cam, p_cam) - b.px[b.keep]).reshape(-1), None
        uv, duv = project(cam, p_cam, jac=True)
        if b.plate != self.ref:
            name = f"plate:{b.plate}"
            d[name] = M @ _inv(H_p_p0, x[self.slices[name]], p_p)
        if f"scale:{b.plate}" in self.slices:  # d p_cam / d factor = (d p_cam / d p_p) @ nominal point
            d[f"scale:{b.plate}"] = (p_nominal @ (M @ H_p_p0[:3, :3].T).T)[:, :, None]
        jd = {k: (duv @ v).reshape(-1, v.shape[-1]) for k, v in d.items()}
        return (uv - b.px[b.keep]).reshape(-1), jd

    def _nest_term(self, x, nst: Nest, P: dict, cons: dict, jac: bool):
        """Tracker nest reading against its centre in P0: certificate nests are physical; nests
        triangulated from images (``in_print``) are in the print's units and scale with P0."""
        H_p0_tcs = P["tracker"]
        p_p0_read = transform_points(H_p0_tcs, nst.p_tcs)[0]  # the tracker's reading, in P0
        f = 1.0
        if nst.in_print:
            p_p0 = nst.p_p0 * (1.0 + cons.get(f"scale:{self.ref}", 0.0))
            f = self.scale_factor(x, self.ref)
        else:
            p_p0 = nst.p_p0
        r = p_p0_read - f * p_p0
        d = {"tracker": _fwd(H_p0_tcs, x[self.slices["tracker"]], p_p0_read[None])[0]} if jac else None
        name = f"scale:{self.ref}"
        if jac and nst.in_print and name in self.slices:
            d[name] = -p_p0[:, None]
        if nst.normal_only is not None:
            r = np.array([nst.normal_only @ r])
            d = {k: nst.normal_only[None] @ v for k, v in d.items()} if jac else None
        return r, d

    def _robot_terms(self, kind, c: Capture, cons: dict, robots: dict, jac: bool):
        H_tcs_rcs, yaw, pitch, roll, dR = robots[c.index]
        name = f"robot:{c.index}"
        nr = 6 if self.tilt else 4
        if kind == "reflector":
            r = transform_points(H_tcs_rcs, self.refl_rcs)[0] - c.refl_tcs
            if not jac:
                return r, None
            d = np.zeros((3, nr))
            d[:, 0] = dR[:, :, 0] @ self.refl_rcs
            d[:, 1:4] = np.eye(3)
            if self.tilt:
                d[:, 4], d[:, 5] = dR[:, :, 1] @ self.refl_rcs, dR[:, :, 2] @ self.refl_rcs
            return r, {name: d}
        if kind == "yaw":
            r = np.array([wrap_rad(yaw - math.radians(c.yaw_deg) + cons.get("yaw_bias", 0.0))])
            d = np.zeros((1, nr)); d[0, 0] = 1.0
            return r, ({name: d} if jac else None)
        common = 0.0 if c.imu_tilt else 1.0  # tilt prior: the pose's own part, about its reading
        x4 = pitch - c.tilt0[0] - common * cons.get("robot_pitch", 0.0) - cons.get(f"tilt_pitch:{c.index}", 0.0)
        x5 = roll - c.tilt0[1] - common * cons.get("robot_roll", 0.0) - cons.get(f"tilt_roll:{c.index}", 0.0)
        r = np.array([x4, x5])
        d = np.zeros((2, nr)); d[0, 4] = d[1, 5] = 1.0
        return r, ({name: d} if jac else None)

    def _sigma(self, kind, obj) -> float:
        if kind == "corners":
            return obj.sigma
        if kind == "nest":
            return obj.sigma
        if kind == "reflector":
            return obj.sigma_refl
        if kind == "yaw":
            return math.radians(self.s.heading_sigma_deg)
        if kind == "scale_prior":
            return obj.prior_sigma
        return max(obj.tilt_sigma, 1e-8)  # tilt prior of a capture [rad]

    def evaluate(self, x, cvec=None, unweighted=False, jac=False):
        """Residuals (m,) and, with ``jac``, the Jacobian as a list of (rows, block, (k, 6|4) array)."""
        cons = {}
        if cvec is not None:
            cons = {name: v for (name, _, _), v in zip(self.consider, cvec)}
        out = np.empty(self.m)
        parts = []
        P = self.poses(x)
        robots = {c.index: self.robot_pose(x, c, cons, jac=True) for c in self.captures}
        for kind, obj, sl in self.rows:
            if kind == "corners":
                r, d = self._corner_term(x, obj, cons, P, robots, jac)
            elif kind == "nest":
                r, d = self._nest_term(x, obj, P, cons, jac)
            elif kind == "scale_prior":
                name = f"scale:{obj.plate}"
                r, d = x[self.slices[name]].copy(), {name: np.ones((1, 1))}
            else:
                r, d = self._robot_terms(kind, obj, cons, robots, jac)
            w = 1.0 if unweighted else 1.0 / self._sigma(kind, obj)
            out[sl] = r * w
            if jac:
                parts.extend((sl, self.slices[k], v * w) for k, v in d.items())
        return (out, parts) if jac else out

    def residuals(self, x, cvec=None, unweighted=False):
        return self.evaluate(x, cvec, unweighted)

    def residuals_and_jacobian(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Whitened residuals (m,) and their dense analytic Jacobian (m, n), in one pass."""
        r, parts = self.evaluate(x, jac=True)
        J = np.zeros((self.m, self.n))
        for rs, cs, v in parts:
            J[rs, cs] = v
        return r, J

    def jacobian(self, x, sparse: bool = True):
        """Analytic Jacobian of the whitened residuals (m, n): scipy CSR, or dense with ``sparse=False``."""
        if not sparse:
            return self.residuals_and_jacobian(x)[1]
        _, parts = self.evaluate(x, jac=True)
        rows, cols, vals = [], [], []
        for rs, cs, v in parts:
            rr, cc = np.meshgrid(np.arange(rs.start, rs.stop), np.arange(cs.start, cs.stop), indexing="ij")
            rows.append(rr.ravel()); cols.append(cc.ravel()); vals.append(v.ravel())
        return coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(self.m, self.n)).tocsr()

    def fd_steps(self) -> np.ndarray:
        """Steps (n,) near the optimum of central differences: 1e-5 rad for angles, 1e-3 mm for lengths."""
        step = np.full(self.n, 1e-3)
        for name, sl in self.slices.items():
            if name.startswith("scale:"):
                step[sl] = 1e-6
                continue
            ang = [0, 4, 5] if name.startswith("robot:") else [0, 1, 2]
            step[[sl.start + k for k in ang if sl.start + k < sl.stop]] = 1e-5
        return step

    def fd_jacobian(self, x, method: str = "3-point", abs_step=None) -> np.ndarray:
        """Finite-difference Jacobian (m, n) of the whitened residuals, grouped by the sparsity
        (the reference the analytic one is tested against; ``AdjustSettings.jacobian``).
        ``abs_step``: a number or one step per parameter (n,); default :meth:`fd_steps`."""
        from scipy.optimize._numdiff import approx_derivative, group_columns  # deferred: scipy's finite differences serve only the Jacobian check
        A = self.sparsity().tocsc()
        abs_step = self.fd_steps() if abs_step is None else abs_step
        J = approx_derivative(self.residuals, x, method=method, abs_step=abs_step, sparsity=(A, group_columns(A)))
        return J.toarray() if hasattr(J, "toarray") else np.asarray(J)

    def group_rows(self) -> dict[str, np.ndarray]:
        g: dict[str, list[int]] = {}
        for kind, obj, sl in self.rows:
            if kind == "corners":
                name = obj.group
            elif kind == "nest":
                name = bg.TRACKER_REGISTRATION
            elif kind == "scale_prior":
                name = bg.PLATE_SCALE_PRIOR
            elif kind == "tilt":
                name = bg.FLOOR_TILT_ESTIMATED
            else:
                name = bg.ROBOT_POSE_READINGS
            g.setdefault(name, []).extend(range(sl.start, sl.stop))
        return {k: np.array(v, int) for k, v in g.items()}

    def cam_pose(self, x, b: Corners) -> np.ndarray:
        """``H_cam_p`` (4, 4) of the camera that saw corners ``b``."""
        H_p_p0 = self.plate_pose(x, b.plate)
        if b.kind == "chain":
            return self.block_pose(x, f"image:{b.index}") @ inv_H(H_p_p0)
        c = next(c for c in self.captures if c.index == b.index)
        H_tcs_rcs = self.robot_pose(x, c, {})[0]
        return self.block_pose(x, "H_ccs_rcs") @ inv_H(H_tcs_rcs) @ inv_H(self.block_pose(x, "tracker")) @ inv_H(H_p_p0)
