"""Named plausibility checks of a result (docs/formats.md, checks): what a person gets wrong on a shop floor.

Pure core: no web or database code. Every check is a :class:`Check` with an ``id`` (e.g.
``robot.lever_arm``), a ``status`` (``pass``, ``warn`` or ``fail``), a ``message`` saying what is
wrong and what to do, the ``field`` of the input it names (a bundle field path such as
``captures[1].robot_pose.yaw_deg``), and the ``value`` that was tested against the ``limit`` in
``unit``. The result document carries them as ``checks`` (docs/formats.md).

Frames and units as everywhere: ``H_a_b`` maps frame b into frame a; mm, degrees, OpenCV pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from . import budget_groups as bg
from .geometry import (CameraModel, inv_H, mean_pose, point_to_line_distance, pose_difference,
                       transform_points)

STATUSES = ("pass", "warn", "fail")
#: scale factors tried when a value does not fit: (factor, what the slip would be)
UNIT_SLIPS = ((1000.0, "typed in metres instead of millimetres (x1000 fits)"),
              (0.001, "x1000 too big: typed in micrometres, or metres converted twice (/1000 fits)"))


@dataclass
class Check:
    """One named check of a result.

    Attributes
    ----------
    id : dotted name of the check (``robot.lever_arm``, ``evaluation.reference_point`` ...).
    status : ``"pass"``, ``"warn"`` or ``"fail"``.
    message : what is wrong and what to do (or what was found, for a pass).
    field : bundle field path of the input the check names, or None.
    value, limit : the tested value and its limit (finite numbers or None), in ``unit``.
    """

    id: str
    status: str
    message: str
    field: str | None = None
    value: float | None = None
    limit: float | None = None
    unit: str | None = None

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"check status must be one of {STATUSES}, got {self.status!r}")

    def to_dict(self) -> dict:
        return {"id": self.id, "status": self.status, "message": self.message, "field": self.field,
                "value": _num(self.value), "limit": _num(self.limit), "unit": self.unit}


@dataclass
class CheckSettings:
    """Limits of the checks (lengths mm, angles deg, pixels px).

    Attributes
    ----------
    robot_size_mm : largest distance between two points of one robot (camera centre, reflector).
    small_plate_corners : a plate pose from fewer corners than this warns.
    capture_sigma_factor : captures disagreeing by more than this many sigma fail.
    capture_floor_mm, capture_floor_deg : ... and by at least this much (uncertainty floors).
    shot_offset_frac : the reference point may project this far (fraction of the image diagonal)
        from the tapped point of a shot; ``shot_max_e_perp_mm`` from its line of sight.
    tracker_range_mm : farthest a tracker reading can be from the tracker.
    weak_link_corners, weak_link_fraction, weak_link_ippe_ratio : a plate of a chain image seen
        with fewer corners than ``weak_link_corners``, less than ``weak_link_fraction`` of its
        corners, and a second IPPE solution less than ``weak_link_ippe_ratio`` times worse (its
        tilt barely determined; 1.5 stops the run) makes a weak link (a warning).
    shot_pick_sigma_px : sigma of a tapped evaluation point [px] (the ``evaluation.consistency``
        check's prediction of e_perp).
    """

    robot_size_mm: float = 2500.0
    small_plate_corners: int = 6
    capture_sigma_factor: float = 5.0
    capture_floor_mm: float = 5.0
    capture_floor_deg: float = 0.25
    shot_offset_frac: float = 0.05
    shot_max_e_perp_mm: float = 50.0
    tracker_range_mm: float = 160000.0
    weak_link_corners: int = 20
    weak_link_fraction: float = 1.0 / 3.0
    weak_link_ippe_ratio: float = 10.0
    shot_pick_sigma_px: float = 0.5


def _num(v) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def failing(checks: Iterable[dict | Check]) -> list[dict]:
    """The failing checks of a list (dicts as in a result document, or :class:`Check`)."""
    out = []
    for c in checks or []:
        d = c.to_dict() if isinstance(c, Check) else c
        if isinstance(d, dict) and d.get("status") == "fail":
            out.append(d)
    return out


def _slip(fits) -> str | None:
    """The unit slip under which ``fits(factor)`` holds, or None."""
    for factor, what in UNIT_SLIPS:
        try:
            if fits(factor):
                return what
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            continue
    return None


# --------------------------------------------------------------------------------------------
# Robot lever arm
# --------------------------------------------------------------------------------------------
def lever_arm_checks(captures: Sequence[dict], H_p0_tcs: np.ndarray, reflector_rcs: np.ndarray,
                     readings: Sequence, robot_size_mm: float) -> list[Check]:
    """Camera centre through the chain and registration vs the robot reflector, per capture.

    Both points sit on the robot, so they must lie within ``robot_size_mm`` of each other.

    Parameters
    ----------
    captures : result capture dicts with ``H_ccs_pn``, ``H_pn_p0`` and ``H_tcs_rcs`` (4x4 lists).
    H_p0_tcs : (4, 4) tracker registration.
    reflector_rcs : (3,) robot reflector lever arm in the RCS [mm].
    readings : the bundle's :class:`~chaincal.bundle.PoseReading` of each capture.
    robot_size_mm : limit.
    """
    out = []
    r_rcs = np.asarray(reflector_rcs, float)
    for i, (c, rd) in enumerate(zip(captures, readings)):
        H_ccs_tcs = np.asarray(c["H_ccs_pn"], float) @ np.asarray(c["H_pn_p0"], float) @ H_p0_tcs
        cam_tcs = inv_H(H_ccs_tcs)[:3, 3]
        if rd.reflector_tcs is not None:
            refl = np.asarray(rd.reflector_tcs, float)
            field = f"captures[{i}].robot_pose.reflector_tcs"
        else:
            refl = transform_points(np.asarray(c["H_tcs_rcs"], float), r_rcs)[0]
            field = f"captures[{i}].robot_pose.H_tcs_rcs"
        d = float(np.linalg.norm(cam_tcs - refl))
        if d <= robot_size_mm:
            out.append(Check("robot.lever_arm", "pass",
                             f"{capture_label(i, c)}: the robot camera is {d:.0f} mm from the robot reflector",
                             field, d, robot_size_mm, "mm"))
            continue
        slip = _slip(lambda f: np.linalg.norm(cam_tcs - f * refl) <= robot_size_mm)
        hint = (f"the reflector reading looks {slip}; enter it in mm" if slip else
                "check the reflector reading of this capture, the tracker nest readings and the chain")
        out.append(Check("robot.lever_arm", "fail",
                         f"{capture_label(i, c)}: the robot camera (through the chain and the tracker registration) "
                         f"is {d:.0f} mm from the robot reflector, more than a robot's size "
                         f"({robot_size_mm:.0f} mm); {hint}", field, d, robot_size_mm, "mm"))
    return out


def capture_label(i: int, capture: dict | None = None) -> str:
    """``"capture 2 (robot/02.png)"`` for index 1: numbered from 1 as the wizard and the audit
    trail count; the ``field`` of a check keeps the 0-based JSON path (``captures[1]``)."""
    image = (capture or {}).get("image")
    return f"capture {i + 1}" + (f" ({image})" if image else "")


def reflector_rcs_checks(reflector_rcs: np.ndarray, H_rcs_ccs: np.ndarray,
                         robot_size_mm: float) -> list[Check]:
    """The lever arm and the camera centre in the RCS must be within the robot's size."""
    r = np.asarray(reflector_rcs, float)
    field = "robot.reflector_rcs"
    out = []
    n = float(np.linalg.norm(r))
    if n > robot_size_mm:
        slip = _slip(lambda f: np.linalg.norm(f * r) <= robot_size_mm and np.linalg.norm(f * r) >= 10.0)
        out.append(Check("robot.reflector_rcs", "fail",
                         f"the robot reflector is {n:.0f} mm from the RCS origin, more than a robot's size "
                         f"({robot_size_mm:.0f} mm); " + (f"it looks {slip}; enter it in mm" if slip else
                                                          "check the lever arm (mm, RCS axes)"),
                         field, n, robot_size_mm, "mm"))
    elif 0.0 < n < 10.0:
        # a lever arm shifts the RCS origin rigidly, so no measurement reveals a wrong one; a
        # reflector within 10 mm of the robot's origin is implausible, one that fits x1000 a slip
        metres = 10.0 <= 1000.0 * n <= robot_size_mm
        out.append(Check("robot.reflector_rcs", "fail" if metres else "warn",
                         f"the robot reflector is only {n:.3f} mm from the RCS origin; "
                         + ("it looks typed in metres instead of millimetres (x1000 fits); enter it in mm"
                            if metres else "check the lever arm (mm, RCS axes)"), field, n, 10.0, "mm"))
    else:
        out.append(Check("robot.reflector_rcs", "pass",
                         f"the robot reflector is {n:.0f} mm from the RCS origin", field, n, robot_size_mm, "mm"))
    c = float(np.linalg.norm(np.asarray(H_rcs_ccs, float)[:3, 3]))
    ok = c <= robot_size_mm
    out.append(Check("robot.camera_centre", "pass" if ok else "fail",
                     f"the robot camera centre is {c:.0f} mm from the RCS origin"
                     + ("" if ok else f", more than a robot's size ({robot_size_mm:.0f} mm); check the lever "
                                      "arm robot.reflector_rcs and the units of the robot pose readings"),
                     None, c, robot_size_mm, "mm"))  # computed (H_rcs_ccs), not an input field
    return out


def tracker_readings(bundle) -> list[tuple[str, np.ndarray]]:
    """(field, point in the TCS [mm]) of every tracker reading of a bundle."""
    out = [(f"tracker.nests.{n}", v) for n, v in bundle.tracker.nests.items()]
    poses = [(f"captures[{i}].robot_pose", c.robot_pose) for i, c in enumerate(bundle.captures)]
    if bundle.evaluation:
        out.append(("evaluation.reference_point_tcs", bundle.evaluation.reference_point_tcs))
        poses += [(f"evaluation.shots[{k}].robot_pose", s.robot_pose) for k, s in enumerate(bundle.evaluation.shots)]
    for f, rp in poses:
        if rp.reflector_tcs is not None:
            out.append((f"{f}.reflector_tcs", rp.reflector_tcs))
        elif rp.H_tcs_rcs is not None:
            out.append((f"{f}.H_tcs_rcs", np.asarray(rp.H_tcs_rcs, float)[:3, 3]))
    if bundle.heading_alignment:
        out += [(f"heading_alignment.readings[{k}].reflector_tcs", r.reflector_tcs)
                for k, r in enumerate(bundle.heading_alignment.readings)]
    return [(f, np.asarray(v, float)) for f, v in out]


def tracker_range_checks(readings: Sequence[tuple[str, np.ndarray]], range_mm: float) -> list[Check]:
    """Every tracker reading within the tracker's range (a reading x1000 is kilometres away)."""
    out, far = [], 0.0
    for field, p in readings:
        d = float(np.linalg.norm(p))
        far = max(far, d)
        if d > range_mm:
            slip = _slip(lambda f: np.linalg.norm(f * p) <= range_mm and f < 1)
            out.append(Check("tracker.range", "fail",
                             f"{field} is {d / 1000:.0f} m from the tracker, beyond its range "
                             f"({range_mm / 1000:.0f} m); " + (f"it looks {slip}; enter it in mm" if slip else
                                                               "check the reading (mm, TCS)"),
                             field, d, range_mm, "mm"))
    if not out:
        out.append(Check("tracker.range", "pass", f"every tracker reading lies within {far / 1000:.1f} m of the "
                         "tracker", None, far, range_mm, "mm"))
    return out


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------
def _shot_fit(cam: CameraModel, H_ccs_tcs: np.ndarray, p_tcs: np.ndarray, px: np.ndarray,
              max_px: float, max_mm: float = math.inf) -> tuple[bool, str, float | None]:
    """(fits, how, e_px): in front, inside the image, within ``max_px`` of the tapped point and
    within ``max_mm`` of its line of sight."""
    p = transform_points(H_ccs_tcs, p_tcs)[0]
    if not np.all(np.isfinite(p)):
        return False, "is not a finite point", None
    if p[2] <= 0:
        return False, f"lies {-p[2]:.0f} mm behind the camera", None
    uv = cam.project(p.reshape(1, 3))[0]
    if not (np.all(np.isfinite(uv)) and 0 <= uv[0] <= cam.width and 0 <= uv[1] <= cam.height):
        return False, (f"projects to ({uv[0]:.0f}, {uv[1]:.0f}) px, outside the "
                       f"{cam.width}x{cam.height} image"), None
    e = float(np.linalg.norm(uv - px))
    e_mm = point_to_line_distance(p, cam.line_of_sight(np.asarray(px, float).reshape(1, 2))[0])
    if e > max_px or e_mm > max_mm:
        return False, (f"projects to ({uv[0]:.0f}, {uv[1]:.0f}) px, {e:.0f} px from the tapped point "
                       f"({px[0]:.0f}, {px[1]:.0f}), {e_mm:.0f} mm from its line of sight"), e
    return True, f"projects {e:.1f} px from the tapped point", e


def evaluation_checks(H_ccs_rcs: np.ndarray, shots: Sequence[tuple[np.ndarray, np.ndarray]],
                      cameras: Sequence[CameraModel], p_tcs: np.ndarray,
                      max_offset_frac: float = 0.05, max_e_perp_mm: float = 50.0) -> list[Check]:
    """The reference point must lie in front of the camera, project inside the image and near the
    tapped point (within ``max_offset_frac`` of the image diagonal, and within ``max_e_perp_mm``
    of its line of sight: e_perp) in every shot.

    A unit slip of the reference point (all shots miss, x1000 or /1000 fits) or of one shot's
    tapped point is named as such.

    Parameters
    ----------
    H_ccs_rcs : (4, 4) the result's calibration.
    shots : per shot (point_px (2,), H_tcs_rcs (4, 4)).
    cameras : the camera model of each shot.
    p_tcs : (3,) reference point in the TCS [mm].
    """
    p_tcs = np.asarray(p_tcs, float)
    out: list[Check] = []
    bad, worst = [], 0.0
    for k, ((px, H_tcs_rcs), cam) in enumerate(zip(shots, cameras)):
        px = np.asarray(px, float)
        lim = max_offset_frac * math.hypot(cam.width, cam.height)
        if not (0 <= px[0] <= cam.width and 0 <= px[1] <= cam.height):
            out.append(Check("evaluation.point_px", "fail",
                             f"shot {k + 1}: the tapped point ({px[0]:.0f}, {px[1]:.0f}) px lies outside the "
                             f"{cam.width}x{cam.height} image; tap the reference mark in the image",
                             f"evaluation.shots[{k}].point_px", None, None, "px"))
            continue
        H_ccs_tcs = H_ccs_rcs @ inv_H(np.asarray(H_tcs_rcs, float))
        ok, how, e = _shot_fit(cam, H_ccs_tcs, p_tcs, px, lim, max_e_perp_mm)
        if ok:
            worst = max(worst, e / lim)
        else:
            bad.append((k, how, H_ccs_tcs, cam, px, lim, e))
    if not bad:
        if not out:
            out.append(Check("evaluation.reference_point", "pass",
                             f"the reference point lies in front of the camera and projects near the tapped "
                             f"point in all {len(shots)} shots", "evaluation.reference_point_tcs",
                             worst, 1.0, "x tolerance"))
        return out
    if len(bad) == len(shots) and len(shots) > 0:
        slip = _slip(lambda f: all(_shot_fit(c, H, f * p_tcs, px, lim, max_e_perp_mm)[0] for _, _, H, c, px, lim, _ in bad))
        k, how = bad[0][0], bad[0][1]
        hint = (f"evaluation.reference_point_tcs looks {slip}; enter it in mm" if slip else
                "check the reference point's tracker reading, the robot poses of the shots and the "
                "robot checks above")
        out.append(Check("evaluation.reference_point", "fail",
                         f"the reference point misses in all {len(shots)} shots (shot {k + 1}: it {how}); " + hint,
                         "evaluation.reference_point_tcs", len(bad), 0, "shots"))
        return out
    for k, how, H, cam, px, lim, e in bad:
        if e is not None:  # seen, but far from the tapped point
            slip = _slip(lambda f: _shot_fit(cam, H, p_tcs, f * px, lim, max_e_perp_mm)[0])
            out.append(Check("evaluation.point_px", "fail",
                             f"shot {k + 1}: the reference point {how} (more than {lim:.0f} px); "
                             + (f"point_px looks {slip}" if slip else
                                "tap the mark again or check this shot's robot pose reading"),
                             f"evaluation.shots[{k}].point_px", e, lim, "px"))
            continue
        out.append(Check("evaluation.reference_point", "fail",
                         f"shot {k + 1}: the reference point {how} while the other shots see it; check this "
                         "shot's robot pose reading (mm, degrees)", f"evaluation.shots[{k}].robot_pose",
                         1, 0, "shots"))
    return out


# --------------------------------------------------------------------------------------------
# Captures against each other
# --------------------------------------------------------------------------------------------
SIGMA_SANE_DEG, SIGMA_SANE_MM = 5.0, 500.0  # per-capture sigmas beyond these are no measurement


def capture_sigmas(adjusted: dict | None, n: int) -> tuple[float, float]:
    """Per-capture sigma (rotation deg, camera-centre translation mm) from the adjustment budget.

    The variance of the budget groups that are each capture's own (:data:`.budget_groups.
    PER_CAPTURE`, random, H_rcs_ccs along the RCS axes) times the number of captures ``n``.
    (0, 0) -- the floors alone decide -- without an adjustment (None), when it did not converge
    or when its sigma is no measurement (beyond ``SIGMA_SANE_*``: e.g. on a heading typed 1000x).
    A budget without those groups is an error of the adjustment's output, not a reason to skip
    the check: it raises ``ValueError``.
    """
    if not adjusted:
        return 0.0, 0.0
    groups = [g for g in adjusted["budget"]["groups"] if g["kind"] == "random" and g["group"] in bg.PER_CAPTURE]
    if not groups:
        raise ValueError(f"the adjustment's budget has none of the groups {bg.PER_CAPTURE}")
    s = np.array([g["H_rcs_ccs"]["sigma"] for g in groups], float)  # (groups, 6) deg, mm
    s_r, s_t = math.sqrt(float(np.sum(s[:, :3] ** 2)) * n), math.sqrt(float(np.sum(s[:, 3:] ** 2)) * n)
    if adjusted.get("converged", True) and s_r < SIGMA_SANE_DEG and s_t < SIGMA_SANE_MM:
        return s_r, s_t
    return 0.0, 0.0


def _pose_field(i: int, reading, E_rcs: np.ndarray, dr: float, tol_r: float) -> str:
    """The input a disagreeing capture most likely got wrong: heading, reflector, or the image."""
    axis = np.array([E_rcs[2, 1] - E_rcs[1, 2], E_rcs[0, 2] - E_rcs[2, 0], E_rcs[1, 0] - E_rcs[0, 1]])
    about_z = np.linalg.norm(axis) > 0 and abs(axis[2]) / np.linalg.norm(axis) > 0.9
    base = f"captures[{i}].robot_pose"
    if reading is not None and reading.H_tcs_rcs is not None:
        return f"{base}.H_tcs_rcs"
    if dr > tol_r and about_z:
        return f"{base}.{'imu_yaw_deg' if reading is not None and reading.imu_yaw_deg is not None else 'yaw_deg'}"
    if dr > tol_r:
        return f"captures[{i}].image"
    return f"{base}.reflector_tcs"


def capture_checks(captures: Sequence[dict], readings: Sequence, adjusted: dict | None,
                   settings: CheckSettings) -> list[Check]:
    """With >= 2 captures: name the capture whose H_ccs_rcs disagrees with the others.

    Two captures disagree when their camera poses in the RCS differ by more than
    ``capture_sigma_factor`` times the per-capture uncertainty (from the adjustment's budget of
    the robot capture groups) and the floors. With three or more, a capture that disagrees with
    most of the others is named; with two, both are. A capture the adjustment left out as an
    outlier is named too.
    """
    n = len(captures)
    if n < 2:
        return []
    H = [inv_H(np.asarray(c["H_ccs_rcs"], float)) for c in captures]  # H_rcs_ccs per capture
    s_r, s_t = capture_sigmas(adjusted, n)
    k = settings.capture_sigma_factor * math.sqrt(2.0)
    tol_r = max(k * s_r, settings.capture_floor_deg)
    tol_t = max(k * s_t, settings.capture_floor_mm)
    disagree = np.zeros((n, n), bool)
    worst = np.zeros((n, 2))
    for i in range(n):
        for j in range(i + 1, n):
            dt, dr = pose_difference(H[i], H[j])
            disagree[i, j] = disagree[j, i] = dt > tol_t or dr > tol_r
            for a in (i, j):
                worst[a] = np.maximum(worst[a], [dt, dr])
    named = {}
    for i in range(n):
        others = int(disagree[i].sum())
        if others == 0 or (n >= 3 and others * 2 <= n - 1):
            continue
        X_others = mean_pose(np.array([H[j] for j in range(n) if j != i]))
        E = H[i] @ inv_H(X_others)  # error in the RCS: H_rcs_ccs[i] = E @ H_rcs_ccs[others]
        dt, dr = pose_difference(H[i], X_others)
        named[i] = (dt, dr, _pose_field(i, readings[i] if i < len(readings) else None, E, dr, tol_r))
    outl = [o for o in ((adjusted or {}).get("outliers") or []) if o.get("kind") == "capture"]
    for o in outl:
        i = o.get("capture", o.get("index"))
        if isinstance(i, int) and 0 <= i < n and i not in named:
            named[i] = (float(worst[i][0]), float(worst[i][1]), f"captures[{i}].robot_pose")
    out = []
    for i in sorted(named):
        dt, dr, field = named[i]
        ratio = max(dt / tol_t, dr / tol_r)
        both = " (with two captures it cannot be told which one is wrong)" if n == 2 else ""
        out.append(Check("captures.consistency", "fail",
                         f"{capture_label(i, captures[i])} disagrees with the other captures by {dt:.1f} mm and {dr:.2f} deg "
                         f"(its uncertainty allows {tol_t:.1f} mm and {tol_r:.2f} deg){both}; check {field} "
                         "or retake the capture", field, ratio, 1.0, "x tolerance"))
    if not out:
        mt, mr = worst.max(axis=0)
        out.append(Check("captures.consistency", "pass",
                         f"the {n} captures agree within {mt:.2f} mm and {mr:.3f} deg "
                         f"(tolerance {tol_t:.1f} mm, {tol_r:.2f} deg)", "captures",
                         max(mt / tol_t, mr / tol_r), 1.0, "x tolerance"))
    return out


# --------------------------------------------------------------------------------------------
# Existing checks in the same list
# --------------------------------------------------------------------------------------------
def nest_distance_check(p0: dict, tcs: dict, tol_mm: float) -> Check:
    """Largest plate-vs-tracker inter-nest distance difference (a larger one stops the run)."""
    names = sorted(set(p0) & set(tcs))
    worst, pair = 0.0, None
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            d = abs(np.linalg.norm(np.subtract(p0[a], p0[b])) - np.linalg.norm(np.subtract(tcs[a], tcs[b])))
            if d >= worst:
                worst, pair = float(d), (a, b)
    msg = (f"inter-nest distances on the plate and from the tracker agree within {worst:.3f} mm"
           + (f" (worst {pair[0]}-{pair[1]})" if pair else ""))
    return Check("nests.distances", "pass", msg, "tracker.nests", worst, tol_mm, "mm")


def registration_check(norms: Sequence[float], names: Sequence[str], tol_mm: float) -> Check:
    k = int(np.argmax(norms))
    mx = float(norms[k])
    if mx > tol_mm:
        return Check("registration.residuals", "warn",
                     f"tracker registration: nest {names[k]} has a residual of {mx:.3f} mm (tolerance "
                     f"{tol_mm} mm); re-measure that nest or check that its reflector sat fully",
                     f"tracker.nests.{names[k]}", mx, tol_mm, "mm")
    return Check("registration.residuals", "pass",
                 f"tracker registration residuals at most {mx:.3f} mm", "tracker.nests", mx, tol_mm, "mm")


def pose_checks(poses: Sequence[tuple[str, str, object]], link_rms_warn_px: float,
                small_corners: int, ippe_ratio: float) -> list[Check]:
    """Reprojection RMS, corner count and IPPE margin of every plate pose.

    Parameters
    ----------
    poses : (field, description, :class:`~chaincal.targets.PlatePose`) per plate pose.
    """
    out = []
    worst_rms, worst_ratio, fewest = 0.0, math.inf, None
    for field, what, pp in poses:
        if pp.rms_px > link_rms_warn_px:
            bad = pp.rms_px > 2 * link_rms_warn_px
            lim = 2 * link_rms_warn_px if bad else link_rms_warn_px
            out.append(Check("plates.rms", "fail" if bad else "warn",
                             f"{what}: plate {pp.plate} reprojects with {pp.rms_px:.2f} px RMS (more than "
                             f"{lim} px); check the camera's intrinsics and distortion, the plate's size, "
                             "focus and lighting, or retake the image", field, pp.rms_px, lim, "px"))
        worst_rms = max(worst_rms, pp.rms_px)
        if pp.n < small_corners:
            out.append(Check("plates.corners", "warn",
                             f"{what}: plate {pp.plate} has only {pp.n} corners (fewer than {small_corners}); "
                             "its pose is less certain: show more of the plate or use a bigger board",
                             field, pp.n, small_corners, "corners"))
        fewest = pp.n if fewest is None else min(fewest, pp.n)
        if pp.rms_px > 0 and math.isfinite(pp.alt_rms_px):
            worst_ratio = min(worst_ratio, pp.alt_rms_px / pp.rms_px)
    if not any(c.id == "plates.rms" for c in out):
        out.append(Check("plates.rms", "pass", f"every plate pose reprojects within {worst_rms:.3f} px RMS",
                         None, worst_rms, link_rms_warn_px, "px"))
    if not any(c.id == "plates.corners" for c in out):
        out.append(Check("plates.corners", "pass", f"every plate pose has at least {fewest} corners",
                         None, fewest, small_corners, "corners"))
    out.append(Check("plates.ippe", "pass",
                     "no plate pose is ambiguous (the second IPPE solution reprojects "
                     + (f"at least {worst_ratio:.1f} times worse)" if math.isfinite(worst_ratio) else "far worse)"),
                     None, worst_ratio if math.isfinite(worst_ratio) else None, ippe_ratio, "ratio"))
    return out


def weak_link_checks(poses: Sequence[tuple[str, str, object]], plate_corners: dict[str, int],
                     settings: CheckSettings) -> list[Check]:
    """Chain links whose plate pose rests on a small part of its plate or is nearly ambiguous.

    A chain image carries every plate beyond it: a plate seen with few of its corners, in one
    patch, gives a pose whose tilt and distance are poorly known, and the error reaches the
    robot camera undiminished (the sequential chain uses that one image). The other checks pass
    such a view (enough corners for a pose, an IPPE margin above the hard limit).

    Parameters
    ----------
    poses : (field, description, :class:`~chaincal.targets.PlatePose`) per plate pose; only the
        chain images' (field ``chain[i]``) are tested.
    plate_corners : chessboard corners per plate (``PlateSpec.n_corners``).
    """
    out = []
    fewest = None
    for field, what, pp in poses:
        if not field.startswith("chain["):
            continue
        total = plate_corners.get(pp.plate) or 0
        frac = pp.n / total if total else 1.0
        ratio = pp.alt_rms_px / pp.rms_px if pp.rms_px > 0 and math.isfinite(pp.alt_rms_px) else math.inf
        fewest = frac if fewest is None else min(fewest, frac)
        if (pp.n < settings.weak_link_corners and frac < settings.weak_link_fraction
                and ratio < settings.weak_link_ippe_ratio):
            out.append(Check("chain.weak_link", "warn",
                             f"{what}: plate {pp.plate} is seen with only {pp.n} of its {total} corners "
                             f"({100 * frac:.0f} %) and its second IPPE solution reprojects only {ratio:.1f} times "
                             f"worse (its tilt is barely determined): a weak link, every plate after it in the chain "
                             f"inherits its uncertainty; retake the image with more of {pp.plate} in view "
                             f"(at least {settings.weak_link_corners} corners or a third of the plate)",
                             field, pp.n, settings.weak_link_corners, "corners"))
    if not out and fewest is not None:
        out.append(Check("chain.weak_link", "pass",
                         f"every plate of a chain image is seen with at least {settings.weak_link_corners} corners, "
                         f"a third of the plate, or a clear IPPE margin (fewest: {100 * fewest:.0f} % of a plate)",
                         None, None, None, None))
    return out


def adjustment_check(adjusted: dict | None) -> Check:
    """Whether the joint adjustment ran and converged (a warning when not: the sequential stands)."""
    if adjusted is None:
        return Check("adjustment.converged", "pass", "the joint adjustment was not asked for", None)
    if "error" in adjusted:
        return Check("adjustment.converged", "warn",
                     f"the joint adjustment failed ({adjusted['error']}); the result is the sequential solution",
                     None)
    if not adjusted.get("converged", False):
        return Check("adjustment.converged", "warn",
                     f"the joint adjustment did not converge in {adjusted.get('iterations')} iterations; "
                     "the result is the sequential solution", None)
    return Check("adjustment.converged", "pass",
                 f"the joint adjustment converged in {adjusted.get('iterations')} iterations", None,
                 adjusted.get("variance_factor"), None, "variance factor")
