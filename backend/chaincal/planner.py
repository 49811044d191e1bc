"""Chain-design planner: predicted sigma of H_ccs_rcs and its budget for candidate set-ups.

A design describes a set-up; the planner lays it out (the scene generator of
:mod:`chaincal.simulate`, without rendering), computes exact corner projections and readings,
and predicts the uncertainty of the calibration two ways:

* covariance propagation: the joint adjustment (:func:`chaincal.adjust.adjust_result`) on the
  noise-free observations with the stated sigmas gives the covariance and the budget;
* Monte Carlo: N runs with the observations perturbed by the stated noise (corners in px, tracker
  per the AT901 specification, heading), each through the sequential pipeline and the joint
  adjustment; the spread of the errors against the truth, per axis.

Design keys (all optional): ``name``; ``scene`` ("A" or "B": the paper's layouts);
``n_intermediate`` and ``span_mm`` (a custom straight chain instead: number of intermediate plates
and distance from the reference to the observed plate [mm]); ``images_per_link``; ``captures``;
``capture_spread_mm`` and ``capture_spread_deg`` (robot pose variation between captures);
``robot_distance_mm`` (camera to observed plate); ``scale`` (image scale of both cameras);
``cameras`` ({"aux": CameraSpec dict, "robot": ...}); ``corner_sigma_px``; ``heading_sigma_deg``;
``seed``; ``monte_carlo`` (runs); ``print_scale`` (plate name -> factor: the plate is printed that
much larger than the bundle states, e.g. ``{"P0": 0.9963}``) and ``print_scale_spread`` (the other
plates printed ``1 +- spread``, uniform, from the seed). ``candidates``: a list of designs (dicts of overrides of the base
design) compared side by side; without it, the base design and variants with more captures and
more images per link are compared.

Units: mm, deg, px. Sigmas are those of H_ccs_rcs in CCS axes, order [rx, ry, rz, tx, ty, tz]
(see :mod:`chaincal.adjust`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from . import budget_groups as bg
from . import simulate as sim
from .adjust import AXES, AdjustSettings, adjust_result, tracker_sigma_mm
from .adjust.lie import pose_error
from .bundle import Bundle, CameraSpec, ImageSource
from .errors import ChaincalError
from .geometry import CameraModel, inv_H, make_H, transform_points
from .pipeline import DetectionCache, PipelineSettings, run_pipeline
from .simulate import ScenePlate, plate_pose, plate_specs
from .targets import PlateDetection, PlateSpec

DEFAULT_DESIGN = {"scene": "A", "images_per_link": 2, "captures": 3, "capture_spread_mm": 100.0,
                  "capture_spread_deg": 5.0, "scale": 1.0, "corner_sigma_px": 0.1,
                  "heading_sigma_deg": 0.01, "seed": 0, "monte_carlo": 0}


# --------------------------------------------------------------------------------------------
# synthetic observations of a design
# --------------------------------------------------------------------------------------------
def _custom_layout(n_mid: int, span: float, rng):
    base = plate_specs("A")
    ref, mid, obs = base["P0"], base["P1"], base["P2"]
    specs = [ref] + [mid] * n_mid + [obs]
    n = len(specs)
    plates = []
    nests = np.array([[-16.0, -16.0], [176.0, -16.0], [-16.0, 128.0]])
    for k, sp in enumerate(specs):
        sp = PlateSpec(**{**sp.model_dump(), "first_marker_id": 100 * k})
        x = span * k / (n - 1)
        if k == 0:
            H = plate_pose(sp, [x, 0.0, 910.0], -90 + rng.uniform(-10, 10), rng.uniform(0, 12))
            plates.append(ScenePlate(f"P{k}", sp, H, 32.0, nests))
        elif k == n - 1:
            H = plate_pose(sp, [x, 0.0, 930.0], -90 + 27 * (1 if rng.random() < 0.5 else -1), 17.0)
            plates.append(ScenePlate(f"P{k}", sp, H, 20.0))
        else:
            H = plate_pose(sp, [x, rng.uniform(-20, 20), 810.0], -90 + rng.uniform(-15, 15), 55.0)
            plates.append(ScenePlate(f"P{k}", sp, H, 20.0))
    return plates


def synthesize(design: dict, seed: int | None = None, noise: bool = True):
    """Exact (or noisy) observations of a design.

    Returns
    -------
    (bundle, detections, truth)
        ``bundle`` a validated :class:`Bundle`; ``detections`` a :class:`DetectionCache` filled
        with the projected corners (no images); ``truth`` a dict with ``H_ccs_rcs`` (4, 4),
        ``H_pn_p0`` and the exact ``doc``/``dets`` to perturb.
    """
    d = {**DEFAULT_DESIGN, **design}
    seed = int(d["seed"] if seed is None else seed)
    # independent streams: more images or captures leave the rest of the geometry unchanged
    rng = np.random.default_rng([seed, 0])  # layout, tracker
    r_robot = np.random.default_rng([seed, 1])
    r_caps = np.random.default_rng([seed, 2])
    r_noise = np.random.default_rng([seed, 3])
    scale = float(d["scale"])
    cams = {"aux": sim.aux_camera(scale), "robot": sim.robot_camera(scale)}
    for k, v in (d.get("cameras") or {}).items():
        cams[k] = CameraSpec(**v).model_obj()
    if d.get("n_intermediate") is not None or d.get("span_mm") is not None:
        n_mid = int(d.get("n_intermediate") if d.get("n_intermediate") is not None else 1)
        plates = _custom_layout(n_mid, float(d.get("span_mm") or DEFAULT_SPAN_MM), rng)
        sides = ["front"] * (len(plates) - 1)
    else:
        plates = sim.plate_layout(d["scene"], rng)
        sides = {"A": ["front", "front"], "B": ["back", "top", "front"]}[d["scene"]]
    names = [p.name for p in plates]
    factors = _print_factors(d, names, seed)
    for p in plates:
        p.print_scale = factors[p.name]
    p0, pn = plates[0], plates[-1]
    # tracker frame
    phi = rng.uniform(-180, 180)
    centroid = np.mean([sim.plate_centre(p) for p in plates], axis=0)
    origin = centroid + rng.uniform(3000, 5000) * np.array([math.cos(math.radians(phi)), math.sin(math.radians(phi)), 0])
    origin[2] = rng.uniform(1200, 1600)
    H_w_tcs = make_H(sim.Rz_deg(rng.uniform(-180, 180)), origin)
    H_tcs_w = inv_H(H_w_tcs)
    sig_px = float(d["corner_sigma_px"]) if noise else 0.0
    dets: dict[str, dict[str, PlateDetection]] = {}

    def observe(cam: CameraModel, H_cam_w, which, image):
        out = {}
        for p in which:
            obj = p.spec.corners_mm()  # nominal: what a detection reports
            pc = transform_points(H_cam_w @ p.H_w_p, p.printed.corners_mm())
            uv = cam.project(pc)
            ok = (pc[:, 2] > 0) & (uv[:, 0] > 0) & (uv[:, 0] < cam.width - 1) & (uv[:, 1] > 0) & (uv[:, 1] < cam.height - 1)
            ids = np.where(ok)[0]
            px = uv[ids] + (r_noise.normal(0, sig_px, (len(ids), 2)) if sig_px else 0.0)
            out[p.name] = PlateDetection(p.name, ids, px, obj[ids])
        dets[image] = out

    chain = []
    k_img = 0
    for i, (a, b) in enumerate(zip(plates[:-1], plates[1:])):
        r_aux = np.random.default_rng([seed, 10 + i])
        for _ in range(max(1, int(d["images_per_link"]))):
            k_img += 1
            H_w_acs = sim.sample_chain_camera(cams["aux"], a, b, plates, sides[i], r_aux)
            img = f"chain/{k_img:02d}.png"
            observe(cams["aux"], inv_H(H_w_acs), [a, b], img)
            chain.append({"image": img, "camera": "aux", "plates": [a.name, b.name]})
    nests_p0 = np.column_stack([p0.nests_mm, np.zeros(len(p0.nests_mm))]) - [0, 0, sim.NEST_OFFSET_MM]
    H_tcs_p0 = H_tcs_w @ p0.H_w_p
    nest_names = ["r", "g", "b"][: len(nests_p0)]
    s = AdjustSettings()

    def track(p):
        return p + (r_noise.normal(0, tracker_sigma_mm(p, s), 3) if noise else 0.0)

    nests_tcs = {n: track(transform_points(H_tcs_p0, v)[0]).tolist() for n, v in zip(nest_names, nests_p0)}
    H_rcs_ccs, reflector_rcs = sim.robot_mount(r_robot)
    base_xy, base_yaw = sim.base_robot_pose(pn, H_rcs_ccs, r_robot)
    if d.get("robot_distance_mm"):
        c = sim.plate_centre(pn)[:2]
        fwd = sim.Rz_deg(base_yaw) @ H_rcs_ccs[:3, 2]
        fwd = fwd[:2] / np.linalg.norm(fwd[:2])
        cam_xy = c - float(d["robot_distance_mm"]) * fwd
        base_xy = cam_xy - (sim.Rz_deg(base_yaw) @ H_rcs_ccs[:3, 3])[:2]
    caps = []
    sp_mm, sp_deg = float(d["capture_spread_mm"]), float(d["capture_spread_deg"])
    for k in range(max(1, int(d["captures"]))):
        for attempt in range(1000):
            if k == 0 and attempt == 0:
                xy, yaw = base_xy.copy(), base_yaw
            else:
                xy = base_xy + r_caps.uniform(-sp_mm, sp_mm, 2)
                yaw = base_yaw + r_caps.uniform(-sp_deg, sp_deg)
            H_w_rcs = sim.robot_pose_w(xy, yaw)
            if sim.plate_ok(cams["robot"], H_w_rcs @ H_rcs_ccs, pn, plates, (10.0, 65.0)):
                break
        H_tcs_rcs = H_tcs_w @ H_w_rcs
        img = f"robot/{k + 1:02d}.png"
        observe(cams["robot"], inv_H(H_w_rcs @ H_rcs_ccs), [pn], img)
        yaw_t = math.degrees(math.atan2(H_tcs_rcs[1, 0], H_tcs_rcs[0, 0]))
        refl = track(transform_points(H_tcs_rcs, reflector_rcs)[0])
        caps.append({"image": img, "camera": "robot", "plate": pn.name,
                     "robot_pose": {"reflector_tcs": refl.tolist(),
                                    "yaw_deg": yaw_t + (r_noise.normal(0, d["heading_sigma_deg"]) if noise else 0.0)}})
    doc = {"format": "chaincal-bundle/1", "name": d.get("name") or "design",
           "cameras": {k: c.to_dict() for k, c in cams.items()},
           "plates": {p.name: {**p.spec.model_dump(mode="json"), "squares": list(p.spec.squares)} for p in plates},
           "reference_plate": p0.name,
           "nests_in_reference_plate": {n: v.tolist() for n, v in zip(nest_names, nests_p0)},
           "chain": chain, "tracker": {"nests": nests_tcs},
           "robot": {"reflector_rcs": reflector_rcs.tolist()}, "captures": caps}
    bundle = Bundle.model_validate(doc)
    cache = DetectionCache(bundle, ImageSource.from_dict({k: k.encode() for k in dets}))
    cache.cache.update(dets)
    cache.prefetch = lambda names, report: None
    truth = {"H_ccs_rcs": inv_H(H_rcs_ccs), "H_pn_p0": inv_H(pn.H_w_p) @ p0.H_w_p, "names": names,
             "plate_scale": factors}
    return bundle, cache, truth


def _print_factors(d: dict, names: list[str], seed: int) -> dict[str, float]:
    """Print scale factor per plate of a design (``print_scale``, ``print_scale_spread``)."""
    spread = float(d.get("print_scale_spread") or 0.0)
    rng = np.random.default_rng([seed, 15])
    u = rng.uniform(-1.0, 1.0, len(names))
    out = {n: 1.0 + spread * float(uk) for n, uk in zip(names, u)}
    out.update({k: float(v) for k, v in (d.get("print_scale") or {}).items() if k in out})
    return out


def _has_print_error(d: dict) -> bool:
    return bool(d.get("print_scale") or d.get("print_scale_spread"))


def _settings(d: dict, fast: bool = False, scales: bool | None = None) -> AdjustSettings:
    """Adjustment settings of a design: print scales estimated when the design has print errors
    (``scales`` None) or when asked; otherwise held at nominal, as the planner predicted before."""
    scales = _has_print_error(d) if scales is None else scales
    # the planner's observations are perturbed by random noise only: an ideal cell's settings
    s = AdjustSettings.random_only(heading_sigma_deg=float(d.get("heading_sigma_deg", 0.01)),
                                   plate_scale="estimate" if scales else "nominal")
    if fast:  # Monte Carlo: the stated corner sigma, no outlier rounds
        s.corner_sigma = float(d.get("corner_sigma_px", 0.1))
        s.max_rounds = 1
        s.lsq_max_nfev = 0
        s.loss = "linear"
    return s


def evaluate_design(design: dict, monte_carlo: int | None = None, rng_seed: int = 1) -> dict:
    """Predicted sigma and budget of one design; Monte Carlo spread if asked.

    Returns
    -------
    dict with ``design``, ``predicted`` (``sigmas``, ``budget``, ``covariance`` of H_ccs_rcs) and
    ``monte_carlo`` (``n``, ``sequential`` and ``adjusted``: ``std`` per axis [deg, deg, deg, mm,
    mm, mm], ``mean_translation_error_mm``, ``mean_rotation_error_deg``; ``coverage_95``: fraction
    of runs whose truth lies in the predicted 95 % region) or None.
    """
    d = {**DEFAULT_DESIGN, **design}
    n_mc = int(d["monte_carlo"] if monte_carlo is None else monte_carlo)
    t0 = time.perf_counter()
    bundle, dets, truth = synthesize(d, noise=False)
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    s = _settings(d, fast=True)
    adj = adjust_result(bundle, res, s)
    C = np.array(adj["covariance"]["H_ccs_rcs"]["matrix"])
    out = {"design": d, "n_links": res["calibration_object"]["n_links"],
           "predicted": {"sigmas": adj["sigmas"]["H_ccs_rcs"], "sigmas_rcs_ccs": adj["sigmas"]["H_rcs_ccs"],
                         "budget": adj["budget"], "covariance": adj["covariance"]["H_ccs_rcs"],
                         "plate_scale": adj.get("plate_scale", {})},
           "monte_carlo": None}
    if n_mc > 0:
        out["monte_carlo"] = monte_carlo_runs(d, n_mc, rng_seed, C)
    out["seconds"] = time.perf_counter() - t0
    return out


def scale_analysis(design: dict) -> dict:
    """Print-scale observability of a design: ``plate_scale`` (per plate, the adjustment's block
    with the scales estimated where observable), ``sigma_translation_mm`` with them estimated, and
    ``print_scale_effect_mm``: sigma [mm] (root sum of squares over the axes) that unmeasured
    prints (``plate_scale_prior_ppm``) of the plates it cannot estimate put into H_ccs_rcs."""
    d = {**DEFAULT_DESIGN, **design}
    bundle, dets, _ = synthesize(d, noise=False)
    res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
    s = dataclasses.replace(_settings(d, fast=True, scales=True), plate_scale_significance=False)
    adj = adjust_result(bundle, res, s)
    # with the scales estimated, a plate held as not observable is in the budget with its prior
    # sigma (PlateScale.held_sigma): its group is the effect of unmeasured prints
    g = [g for g in adj["budget"]["groups"] if g["group"] == bg.PRINT_SCALE]
    eff = _norm3(g[0]["H_ccs_rcs"]["sigma"][3:]) if g else 0.0
    return {"plate_scale": adj["plate_scale"], "print_scale_effect_mm": eff,
            "sigma_translation_mm": _norm3(adj["sigmas"]["H_ccs_rcs"]["translation_mm"])}


def _scale_advice(design: dict, spreads=(200.0, 300.0, 400.0, 500.0)) -> str:
    """How to make the design's print scales observable and what that buys (a few sentences)."""
    d = {**DEFAULT_DESIGN, **{k: v for k, v in design.items() if k != "candidates"}, "monte_carlo": 0}
    a = scale_analysis(d)
    ps = a["plate_scale"]
    held = [p for p, b in ps.items() if not b["observable"]]
    if not held:
        sig = ", ".join(f"{p} {100 * b['sigma']:.3f} %" for p, b in ps.items())
        return (f"Print scales: every plate's is observable and estimated (sigma {sig}); sigma_t with them "
                f"estimated {a['sigma_translation_mm']:.2f} mm.")
    eff = a["print_scale_effect_mm"]
    would = ", ".join(f"{100 * ps[p]['sigma_if_estimated']:.2f} %" for p in held)
    text = (f"Print scales of {', '.join(held)} are not observable (sigma would be {would}): unmeasured prints "
            f"(+-{AdjustSettings().plate_scale_prior_ppm / 1e4:.1f} %) put sigma_t {eff:.2f} mm into H_ccs_rcs; ")
    tries = []
    if int(d.get("captures") or 1) < 3:
        tries.append(({"captures": 3}, "3 captures from different robot positions (captures 3)"))
    tries += [({"capture_spread_mm": sp}, f"captures from robot positions up to {2 * sp:.0f} mm apart "
               f"(capture_spread_mm {sp:.0f})") for sp in spreads if sp > float(d.get("capture_spread_mm") or 0)]
    for change, what in tries:
        r = scale_analysis({**d, **change})
        if all(b["observable"] for b in r["plate_scale"].values()):
            return text + (f"{what} make them observable and give sigma_t {r['sigma_translation_mm']:.2f} mm "
                           "with the scales estimated; or measure the plates (plate_scale in the bundle)." + AUTO_NOTE)
    return text + ("measure the plates (plate_scale in the bundle): more captures and wider capture spreads do "
                   "not make them observable." + AUTO_NOTE)


AUTO_NOTE = (" A calibration estimates them only with settings.plate_scale estimate, or auto with nest "
             "stereo (whose nests tie P0's scale to the tracker; docs/adjustment.md).")


def monte_carlo_runs(design: dict, n: int, rng_seed: int = 1, C_pred: np.ndarray | None = None) -> dict:
    """``n`` noisy repetitions of a design (same geometry): errors of sequential and adjusted."""
    from scipy.stats import chi2  # deferred: scipy.stats (~0.3 s) only for the Monte Carlo's coverage; the service starts without it
    d = {**DEFAULT_DESIGN, **design}
    e_seq, e_adj, inside, significant = [], [], [], []
    scales: dict[str, dict[str, list]] = {}
    thr = chi2.ppf(0.95, 6)
    s = _settings(d, fast=True)
    for k in range(n):
        bundle, dets, truth = _noisy_copy(d, rng_seed * 100003 + k)
        res = run_pipeline(bundle, dets.images, detections=dets, settings=PipelineSettings(adjust=False))
        adj = adjust_result(bundle, res, s)
        if adj.get("plate_scale_test"):
            significant.append(bool(adj["plate_scale_test"]["significant"]))
        for p, b in adj.get("plate_scale", {}).items():
            if b["observable"]:
                e = scales.setdefault(p, {"error": [], "sigma": []})
                e["error"].append(b["estimate"] - truth["plate_scale"][p])
                e["sigma"].append(b["sigma"])
        T = truth["H_ccs_rcs"]
        e1 = pose_error(np.array(res["H_ccs_rcs"]), T)
        e2 = pose_error(np.array(adj["H_ccs_rcs"]), T)
        e_seq.append(e1)
        e_adj.append(e2)
        C = np.array(adj["covariance"]["H_ccs_rcs"]["matrix"])
        inside.append(float(e2 @ np.linalg.solve(C, e2)) <= thr)
    e_seq, e_adj = np.array(e_seq), np.array(e_adj)

    def summ(E):
        return {"std": np.sqrt(np.mean(E**2, axis=0)).tolist(), "mean": E.mean(0).tolist(),
                "mean_translation_error_mm": float(np.mean(np.linalg.norm(E[:, 3:], axis=1))),
                "mean_rotation_error_deg": float(np.mean(np.linalg.norm(E[:, :3], axis=1)))}

    plate_scale = {p: {"n": len(v["error"]), "std": float(np.sqrt(np.mean(np.square(v["error"])))),
                       "mean_error": float(np.mean(v["error"])),
                       "predicted_sigma": float(np.sqrt(np.mean(np.square(v["sigma"]))))}
                   for p, v in scales.items()}
    return {"n": n, "axes": AXES, "sequential": summ(e_seq), "adjusted": summ(e_adj),
            "plate_scale": plate_scale,
            "scale_test": {"runs": len(significant), "significant": int(sum(significant))},
            "coverage_95": float(np.mean(inside)), "errors_adjusted": e_adj.tolist(),
            "errors_sequential": e_seq.tolist()}


def _noisy_copy(d: dict, seed: int):
    """The design's geometry (its own seed) with fresh noise from ``seed``."""
    bundle, dets, truth = synthesize(d, noise=False)
    rng = np.random.default_rng(seed)
    s = AdjustSettings()
    sig = float(d["corner_sigma_px"])
    for img, dd in dets.cache.items():
        for p, det in dd.items():
            dd[p] = PlateDetection(p, det.ids, det.corners_px + rng.normal(0, sig, det.corners_px.shape), det.object_mm)
    doc = bundle.model_dump(mode="json")
    for n, v in doc["tracker"]["nests"].items():
        v = np.array(v)
        doc["tracker"]["nests"][n] = (v + rng.normal(0, tracker_sigma_mm(v, s), 3)).tolist()
    for c in doc["captures"]:
        v = np.array(c["robot_pose"]["reflector_tcs"])
        c["robot_pose"]["reflector_tcs"] = (v + rng.normal(0, tracker_sigma_mm(v, s), 3)).tolist()
        c["robot_pose"]["yaw_deg"] += rng.normal(0, float(d["heading_sigma_deg"]))
        for key in ("H_tcs_rcs", "imu_yaw_deg"):
            c["robot_pose"].pop(key, None)
    doc = {k: v for k, v in doc.items() if v is not None}
    b2 = Bundle.model_validate(doc)
    dets.bundle = b2
    return b2, dets, truth


# --------------------------------------------------------------------------------------------
# plan: compare candidates
# --------------------------------------------------------------------------------------------
def _candidates(design: dict) -> list[dict]:
    base = {k: v for k, v in design.items() if k != "candidates"}
    if design.get("candidates"):
        return [{**base, **c} for c in design["candidates"]]
    d = {**DEFAULT_DESIGN, **base}
    nm = d.get("name") or (f"Scene {d['scene']}" if d.get("n_intermediate") is None else "design")
    K, I = int(d["captures"]), int(d["images_per_link"])
    return [{**base, "name": f"{nm}: {K} captures, {I} images/link"},
            {**base, "captures": 2 * K, "name": f"{nm}: {2 * K} captures, {I} images/link"},
            {**base, "images_per_link": I + 2, "name": f"{nm}: {K} captures, {I + 2} images/link"},
            {**base, "captures": 2 * K, "images_per_link": I + 2, "name": f"{nm}: {2 * K} captures, {I + 2} images/link"}]


def _norm3(v):
    return float(np.linalg.norm(v))


_NUMERIC = {"images_per_link": 1, "captures": 1, "capture_spread_mm": 0, "capture_spread_deg": 0,
            "scale": 0.05, "corner_sigma_px": 1e-6, "heading_sigma_deg": 1e-9, "monte_carlo": 0,
            "n_intermediate": 0, "span_mm": 100.0, "robot_distance_mm": 300.0, "print_scale_spread": 0}


def validate_design(design: dict, where: str = "design") -> None:
    """Raise :class:`ChaincalError` naming the field of a design that cannot be planned."""
    if not isinstance(design, dict):
        raise ChaincalError("a design must be a JSON object", field=where)
    known = set(DEFAULT_DESIGN) | set(_NUMERIC) | {"name", "cameras", "candidates", "scene", "seed", "print_scale"}
    for k, v in design.items():
        if k not in known:
            raise ChaincalError(f"unknown design field; use one of {sorted(known)}", field=f"{where}.{k}")
        if k == "scene" and v not in ("A", "B"):
            raise ChaincalError(f"scene must be 'A' or 'B' (got {v!r})", field=f"{where}.scene")
        if k in _NUMERIC and v is not None:
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < _NUMERIC[k]:
                raise ChaincalError(f"must be a number >= {_NUMERIC[k]} (got {v!r})", field=f"{where}.{k}")
    ps = design.get("print_scale")
    if ps is not None:
        if not isinstance(ps, dict):
            raise ChaincalError("print_scale maps plate names to factors, e.g. {\"P0\": 0.9963}",
                                field=f"{where}.print_scale")
        for k, v in ps.items():
            if (not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v)
                    or abs(v - 1) > 0.05):
                raise ChaincalError(f"a print scale is a factor within 1 +- 0.05 (got {v!r})",
                                    field=f"{where}.print_scale.{k}")
    for i, c in enumerate(design.get("candidates") or []):
        validate_design(c, f"{where}.candidates[{i}]")


def plan(design: dict) -> dict:
    """Compare candidate designs: predicted sigma (covariance propagation) and Monte Carlo.

    Parameters
    ----------
    design : dict, see the module docstring (``candidates`` optional).

    Returns
    -------
    dict with ``candidates`` (one :func:`evaluate_design` result each, plus ``name`` and the
    summary numbers ``sigma_translation_mm`` = root sum of squares of the per-axis translation
    sigmas, ``sigma_rotation_deg`` likewise), ``table`` (text), ``recommendation`` (text) and
    ``axes``.
    """
    validate_design(design)
    rows = []
    for c in _candidates(design):
        r = evaluate_design(c)
        sg = r["predicted"]["sigmas"]
        r["name"] = c.get("name") or f"candidate {len(rows) + 1}"
        r["sigma_translation_mm"] = _norm3(sg["translation_mm"])
        r["sigma_rotation_deg"] = _norm3(sg["rotation_deg"])
        if r["monte_carlo"]:
            st = np.array(r["monte_carlo"]["adjusted"]["std"])
            r["mc_sigma_translation_mm"] = _norm3(st[3:])
            r["mc_sigma_rotation_deg"] = _norm3(st[:3])
            sq = np.array(r["monte_carlo"]["sequential"]["std"])
            r["mc_sequential_translation_mm"] = _norm3(sq[3:])
        # the largest budget contributor to the translation variance
        groups = r["predicted"]["budget"]["groups"]
        share = [(sum(g["H_ccs_rcs"]["sigma"][i] ** 2 for i in (3, 4, 5)), g["group"]) for g in groups]
        r["dominant_group"] = max(share)[1] if share else None
        rows.append(r)
    lines = [f"{'design':<40} {'links':>5} {'sigma t [mm]':>12} {'sigma r [deg]':>13} {'MC adj t':>9} "
             f"{'MC seq t':>9} {'MC cover':>8}  dominant"]
    for r in rows:
        mc = r["monte_carlo"]
        lines.append(f"{r['name'][:40]:<40} {r['n_links']:>5} {r['sigma_translation_mm']:>12.3f} "
                     f"{r['sigma_rotation_deg']:>13.4f} "
                     + (f"{r['mc_sigma_translation_mm']:>9.3f} {r['mc_sequential_translation_mm']:>9.3f} "
                        f"{mc['coverage_95']:>8.2f}" if mc else f"{'-':>9} {'-':>9} {'-':>8}")
                     + f"  {r['dominant_group']}")
    best = min(rows, key=lambda r: r["sigma_translation_mm"])
    base = rows[0]
    advice = {bg.CHAIN_LINK: "more images of that link from different viewpoints, or a shorter chain",
              bg.ROBOT_CAPTURES: "more robot captures",
              bg.ROBOT_POSE_READINGS: "a more precise heading or a wider spread of the capture poses",
              bg.TRACKER_REGISTRATION: "more or better spread nests",
              bg.SYSTEMATIC: "controlling that systematic effect (it does not average out)"}
    dom = best["dominant_group"] or ""
    tip = next((v for k, v in advice.items() if dom.startswith(k)), "more observations there")
    rec = (f"Best predicted: '{best['name']}' with sigma_t {best['sigma_translation_mm']:.3f} mm and sigma_r "
           f"{best['sigma_rotation_deg']:.4f} deg ({comparison_text(best, rows)}). "
           f"Its largest share of the translation variance comes from '{dom}': "
           f"{tip} would help most. Each chain link adds its own variance: keep the chain short.")
    scale_tip = _scale_advice(_candidates(design)[0])
    if scale_tip:
        rec += " " + scale_tip
    return {"axes": AXES, "candidates": rows, "table": "\n".join(lines), "recommendation": rec,
            "print_scale": scale_tip}


def comparison_text(best: dict, rows: list[dict]) -> str:
    """How far ``best`` lies below the first candidate, or below the next best when it is the
    first one itself (never "0 % below" itself)."""
    others = [r for r in rows if r is not best]
    if not others:
        return "the only candidate"
    ref = rows[0] if rows[0] is not best else min(others, key=lambda r: r["sigma_translation_mm"])
    pct = 100 * (1 - best["sigma_translation_mm"] / ref["sigma_translation_mm"])
    which = "" if ref is rows[0] else "the next best, "
    return f"{pct:.0f} % below {which}'{ref['name']}'"


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
#: span of a custom chain when ``span_mm`` is not given, and the least span per gap between
#: plates (P0 .. Pn) at which the simulator can place an auxiliary camera for each link
DEFAULT_SPAN_MM = 900.0
MIN_SPAN_PER_GAP_MM = 300.0


def layout_refusal(design: dict, err: RuntimeError) -> tuple[str, str]:
    """(message, field) for a design the simulator cannot lay out (``err`` from the layout)."""
    custom = any(k in d for d in [design, *(design.get("candidates") or [])] if isinstance(d, dict)
                 for k in ("n_intermediate", "span_mm"))
    if not custom:
        return f"this design cannot be laid out: {err}; change the design", "design"
    return (f"this design cannot be laid out: {err}; give a longer span_mm for that many "
            f"intermediate plates (default {DEFAULT_SPAN_MM:.0f} mm; at least about "
            f"{MIN_SPAN_PER_GAP_MM:.0f} mm per gap between plates, i.e. "
            f"{MIN_SPAN_PER_GAP_MM:.0f} x (n_intermediate + 1))", "span_mm")


def add_plan_command(subparsers) -> None:
    """Register ``chaincal plan`` on an argparse subparsers object."""
    p = subparsers.add_parser("plan", help="predict the uncertainty of candidate chain designs")
    p.add_argument("--design", help="design JSON file (see docs/adjustment.md)")
    p.add_argument("--scene", nargs="+", choices=["A", "B"], help="the paper's scenes (compared if several)")
    p.add_argument("--captures", type=int, help="robot captures")
    p.add_argument("--images-per-link", type=int, help="chain images per link")
    p.add_argument("--monte-carlo", type=int, default=None, help="Monte Carlo runs per candidate (0: none)")
    p.add_argument("--scale", type=float, help="image scale of both cameras")
    p.add_argument("--out", help="write the plan JSON here")
    p.set_defaults(func=cmd_plan)


def cmd_plan(args) -> int:
    design: dict = {}
    if args.design:
        path = Path(args.design)
        try:
            design = json.loads(path.read_text())
        except FileNotFoundError:
            raise ChaincalError("no such design file", file=args.design) from None
        except json.JSONDecodeError as e:
            raise ChaincalError(f"not valid JSON ({e})", file=args.design) from None
        if not isinstance(design, dict):
            raise ChaincalError("the design must be a JSON object", file=args.design)
    for key, val in (("captures", args.captures), ("images_per_link", args.images_per_link),
                     ("monte_carlo", args.monte_carlo), ("scale", args.scale)):
        if val is not None:
            design[key] = val
    if args.scene and len(args.scene) > 1 and "candidates" not in design:
        design["candidates"] = [{"scene": sc, "name": f"Scene {sc}"} for sc in args.scene]
    elif args.scene:
        design["scene"] = args.scene[0]
    try:
        out = plan(design)
    except RuntimeError as e:  # the simulator cannot lay the design out (e.g. plates too close)
        msg, fld = layout_refusal(design, e)
        raise ChaincalError(msg, file=args.design, field=fld) from None
    print(out["table"])
    print(out["recommendation"])
    if args.out:
        slim = {**out, "candidates": [{k: v for k, v in c.items() if k != "monte_carlo"} |
                                      {"monte_carlo": ({k: v for k, v in c["monte_carlo"].items()
                                                        if not k.startswith("errors_")} if c["monte_carlo"] else None)}
                                      for c in out["candidates"]]}
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(slim, indent=2))
    return 0


def main_plan(argv=None) -> int:
    """Stand-alone entry: ``python -m chaincal.planner --scene A B``."""
    ap = argparse.ArgumentParser(prog="chaincal")
    sub = ap.add_subparsers(dest="command", required=True)
    add_plan_command(sub)
    args = ap.parse_args(["plan", *(argv or [])])
    return args.func(args)


if __name__ == "__main__":
    import sys
    raise SystemExit(main_plan(sys.argv[1:]))
