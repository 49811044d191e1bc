"""Studies (the paper's Section 3): groups of calibrations, their precision and their accuracy.

A study groups calibrations (e.g. "Scene A", "Scene B"); each group may name an evaluation set
(a bundle with an ``evaluation`` block: tracker-measured reference point and robot shots). For
each group :func:`compute_study` gives

- the precision table (:func:`chaincal.pipeline.precision`: N, RMS to the group mean in mm and
  deg, maximum pair distance in mm and deg) and the deviation scatter (translation of
  ``H_ccs_rcs`` minus the group mean, x y z in CCS, mm);
- against the evaluation set (:func:`chaincal.pipeline.accuracy`, every calibration x shot): the
  accuracy table (mean, RMS, max, median of e_perp in cm and of e_px in px, N experiments, share
  within 1 cm) and the offset scatter: measured image point minus the reprojected ground truth
  (``-delta_px``, x = column, y = row), with, per shot, the image curves of points 1 cm and 4 cm
  from the reference point perpendicular to the line of sight (projected with the group's mean
  calibration).

The output is the JSON-ready ``chaincal-study/1`` dict; :func:`plot_precision` and
:func:`plot_accuracy` draw it with matplotlib (no pyplot: safe in threads), :func:`figure_bytes`
renders a figure to PNG/SVG/PDF bytes.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .bundle import Bundle
from .errors import ConsistencyError
from .geometry import inv_H, is_rigid, mean_pose, transform_points
from .pipeline import accuracy, align_heading, evaluation_shots, precision

STUDY_FORMAT = "chaincal-study/1"
CIRCLE_RADII_MM = (10.0, 40.0)
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")

__all__ = ["StudyCalibration", "StudyGroup", "calibration_from_result", "compute_study",
           "offset_circles", "plot_precision", "plot_accuracy", "figure_bytes", "STUDY_FORMAT"]


@dataclass
class StudyCalibration:
    """One calibration in a study.

    Attributes
    ----------
    name : unique within the study (shown when a point is tapped).
    H_ccs_rcs : (4, 4) calibration [mm].
    result : the ``chaincal-result/1`` document it came from, if any (for the report).
    """

    name: str
    H_ccs_rcs: np.ndarray
    result: dict | None = None


@dataclass
class StudyGroup:
    """A group of calibrations (e.g. one scene) and the evaluation set it is tested against."""

    name: str
    calibrations: list[StudyCalibration]
    evaluation_set: str | None = None
    meta: dict = field(default_factory=dict)


def calibration_from_result(result: Mapping[str, Any], name: str | None = None) -> StudyCalibration:
    """A :class:`StudyCalibration` from a ``chaincal-result/1`` document."""
    H = np.asarray(result.get("H_ccs_rcs"), float)
    if H.shape != (4, 4) or not is_rigid(H, 1e-6):
        raise ConsistencyError("the result has no rigid 4x4 H_ccs_rcs", field="H_ccs_rcs")
    return StudyCalibration(name or result.get("name") or "calibration", H, dict(result))


def offset_circles(H_ccs_rcs: np.ndarray, bundle: Bundle, radii_mm: Sequence[float] = CIRCLE_RADII_MM,
                   n: int = 73) -> list[dict]:
    """Per evaluation shot, image offsets of points ``r`` mm from the reference point.

    For each shot the reference point ``P`` (in CCS via ``H_ccs_rcs`` and the shot's robot pose)
    is moved by ``r`` mm perpendicular to its line of sight ``d = P / |P|``, in ``n`` directions;
    the offsets are ``project(P + r e) - project(P)`` [px] (dx = column, dy = row).
    """
    heading = None
    if bundle.heading_alignment is not None:
        heading = align_heading([(np.array(r.reflector_tcs), r.imu_yaw_deg)
                                 for r in bundle.heading_alignment.readings], bundle.robot.reflector_rcs)
    p_tcs = np.asarray(bundle.evaluation.reference_point_tcs, float)
    out = []
    t = np.linspace(0.0, 2.0 * math.pi, n)
    for k, (px, H_tcs_rcs) in enumerate(evaluation_shots(bundle, heading)):
        cam = bundle.cameras[bundle.shot_camera(bundle.evaluation.shots[k])].model_obj()
        P = transform_points(np.asarray(H_ccs_rcs, float) @ inv_H(H_tcs_rcs), p_tcs)[0]
        d = P / np.linalg.norm(P)
        a = np.cross(d, [0.0, 1.0, 0.0] if abs(d[1]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(d, a)
        c0 = cam.project(P.reshape(1, 3))[0]
        entry = {"shot": k, "depth_mm": float(P[2]), "offsets_px": {}}
        for r in radii_mm:
            pts = P + r * (np.outer(np.cos(t), a) + np.outer(np.sin(t), b))
            entry["offsets_px"][f"{float(r):g}"] = (cam.project(pts) - c0).tolist()
        out.append(entry)
    return out


def _cm(st: Mapping[str, Any]) -> dict:
    return {k: (None if st.get(k) is None else st[k] / 10.0) for k in ("mean", "rms", "max", "median")}


def compute_study(groups: Sequence[StudyGroup], evaluation_sets: Mapping[str, Bundle] | None = None,
                  name: str | None = None, radii_mm: Sequence[float] = CIRCLE_RADII_MM) -> dict:
    """Precision and accuracy of each group; returns the ``chaincal-study/1`` document.

    Parameters
    ----------
    groups : the groups; calibration names must be unique across the study.
    evaluation_sets : evaluation bundles by name (a group's ``evaluation_set`` names one).
    name : study name.
    radii_mm : offsets of the projected circles (default 10 and 40 mm).

    Returns
    -------
    dict
        ``format``, ``name``, ``groups[]`` (``name``, ``evaluation_set``, ``calibrations``
        [names], ``precision`` (pipeline.precision output, null below 2 calibrations),
        ``deviation_scatter`` [{calibration, x_mm, y_mm, z_mm, rotation_deg}], ``accuracy``
        (pipeline.accuracy output or null), ``offset_scatter`` [{calibration, shot, dx_px,
        dy_px, e_perp_mm, e_px}], ``circles`` (per shot, see :func:`offset_circles`),
        ``inputs`` (per calibration: the result's ``inputs`` hashes or null)),
        ``precision_table`` and ``accuracy_table`` (one row per group; e_perp in cm, e_px in px,
        ``within_1cm_percent``).

    Raises
    ------
    ConsistencyError
        Duplicate calibration names, an unknown evaluation set, or a set without shots.
    """
    evaluation_sets = evaluation_sets or {}
    seen: set[str] = set()
    for g in groups:
        for c in g.calibrations:
            if c.name in seen:
                raise ConsistencyError(f"calibration name {c.name!r} is used twice; names must be unique "
                                       "in a study", field=f"groups.{g.name}")
            seen.add(c.name)
    out_groups, prec_rows, acc_rows = [], [], []
    for g in groups:
        names = [c.name for c in g.calibrations]
        Hs = np.array([np.asarray(c.H_ccs_rcs, float) for c in g.calibrations]).reshape(-1, 4, 4)
        prec = precision(Hs, names) if len(Hs) >= 2 else None
        if prec is not None:
            rot = prec["rotation_deviations_deg"]
            scatter = [{"calibration": n, "x_mm": v[0], "y_mm": v[1], "z_mm": v[2], "rotation_deg": rot[n]}
                       for n, v in prec["deviations_mm"].items()]
            prec_rows.append({"group": g.name, "n": prec["n"], "rms_translation_mm": prec["rms_translation_mm"],
                              "rms_rotation_deg": prec["rms_rotation_deg"],
                              "max_pair_translation_mm": prec["max_pair_translation_mm"],
                              "max_pair_rotation_deg": prec["max_pair_rotation_deg"]})
        else:
            scatter = []
        acc, offsets, circles = None, [], []
        if g.evaluation_set is not None:
            if g.evaluation_set not in evaluation_sets:
                raise ConsistencyError(f"group {g.name!r} names evaluation set {g.evaluation_set!r}, which "
                                       f"the study does not have ({', '.join(sorted(evaluation_sets)) or 'none'})",
                                       field=f"groups.{g.name}.evaluation_set")
            ev = evaluation_sets[g.evaluation_set]
            acc = accuracy(list(zip(names, Hs)), ev)
            for p in acc["pairs"]:
                dx, dy = p["delta_px"]
                offsets.append({"calibration": p["calibration"], "shot": p["shot"], "dx_px": dx, "dy_px": dy,
                                "e_perp_mm": p["e_perp_mm"], "e_px": p["e_px"]})
            H_mean = Hs[0] if len(Hs) == 1 else mean_pose(Hs)
            circles = offset_circles(H_mean, ev, radii_mm)
            s = acc["summary"]
            acc_rows.append({"group": g.name, "evaluation_set": g.evaluation_set, "n": s["n"],
                             "n_calibrations": len(Hs), "n_shots": len(ev.evaluation.shots),
                             "e_perp_cm": _cm(s["e_perp_mm"]),
                             "e_px": {k: s["e_px"][k] for k in ("mean", "rms", "max", "median")},
                             "n_within_1cm": s["n_within_10mm"], "within_1cm_percent": s["percent_within_10mm"]})
        out_groups.append({"name": g.name, "evaluation_set": g.evaluation_set, "calibrations": names,
                           "H_ccs_rcs": {c.name: np.asarray(c.H_ccs_rcs, float).tolist() for c in g.calibrations},
                           "precision": prec, "deviation_scatter": scatter, "accuracy": acc,
                           "offset_scatter": offsets, "circles": circles, "meta": dict(g.meta),
                           "inputs": {c.name: (c.result or {}).get("inputs") for c in g.calibrations}})
    return {"format": STUDY_FORMAT, "name": name, "groups": out_groups, "precision_table": prec_rows,
            "accuracy_table": acc_rows, "circle_radii_mm": [float(r) for r in radii_mm]}


# --------------------------------------------------------------------------------------------
# plots
# --------------------------------------------------------------------------------------------
def _figure(w_in: float, h_in: float):
    from matplotlib.figure import Figure  # deferred: matplotlib (~0.4 s) loads on the first figure

    return Figure(figsize=(w_in, h_in), dpi=100, layout="constrained")


def plot_precision(study: Mapping[str, Any], width_in: float = 7.5):
    """Deviation scatter of the translations of ``H_ccs_rcs`` about each group's mean.

    Three panels (x-y, x-z, y-z in CCS, mm); one marker and colour per group (blue circles for
    the first group, orange squares for the second, as in the paper). Returns a matplotlib Figure.
    """
    fig = _figure(width_in, width_in * 0.36)
    axes = fig.subplots(1, 3)
    pairs = (("x_mm", "y_mm"), ("x_mm", "z_mm"), ("y_mm", "z_mm"))
    lim = 1.0
    for gi, g in enumerate(study["groups"]):
        pts = g["deviation_scatter"]
        if not pts:
            continue
        for ax, (a, b) in zip(axes, pairs):
            ax.scatter([p[a] for p in pts], [p[b] for p in pts], marker=MARKERS[gi % len(MARKERS)],
                       facecolors="none", edgecolors=COLORS[gi % len(COLORS)], s=36, label=g["name"])
        lim = max(lim, max(abs(p[k]) for p in pts for k in ("x_mm", "y_mm", "z_mm")))
    lim *= 1.15
    for ax, (a, b) in zip(axes, pairs):
        ax.axhline(0, color="0.8", lw=0.6)
        ax.axvline(0, color="0.8", lw=0.6)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{a[0]} deviation [mm]")
        ax.set_ylabel(f"{b[0]} deviation [mm]")
        ax.grid(True, lw=0.3, alpha=0.5)
    if any(g["deviation_scatter"] for g in study["groups"]):
        axes[0].legend(fontsize=7, loc="best")
    fig.suptitle("Precision: translation of H_ccs_rcs minus group mean (CCS)", fontsize=9)
    return fig


def _median_depth_shot(circles: list[dict]) -> dict | None:
    if not circles:
        return None
    depths = np.array([c["depth_mm"] for c in circles])
    return circles[int(np.argsort(depths)[len(depths) // 2])]


def plot_accuracy(study: Mapping[str, Any], width_in: float = 6.0):
    """Offset scatter: reprojected ground truth minus measured image point [px] (the sign of
    ``delta_px`` and the metrics CSV), per group, with the projected 1 cm and 4 cm circles of the
    shot at the median depth (grey dashed, once per evaluation set). When the points fill less than
    a quarter of the axes (the circles set the scale), an inset shows them zoomed."""
    fig = _figure(width_in, width_in * 0.8)
    ax = fig.add_subplot(1, 1, 1)
    lim = 5.0
    drawn: set = set()
    for gi, g in enumerate(study["groups"]):
        pts = g["offset_scatter"]
        if not pts:
            continue
        col = COLORS[gi % len(COLORS)]
        ax.scatter([p["dx_px"] for p in pts], [p["dy_px"] for p in pts], marker=MARKERS[gi % len(MARKERS)],
                   facecolors="none", edgecolors=col, s=14, lw=0.7, label=f"{g['name']} (N = {len(pts)})")
        lim = max(lim, max(max(abs(p["dx_px"]), abs(p["dy_px"])) for p in pts))
        c = _median_depth_shot(g["circles"])
        if c is not None and g.get("evaluation_set") not in drawn:
            drawn.add(g.get("evaluation_set"))
            for r, curve in c["offsets_px"].items():
                arr = np.asarray(curve)
                ax.plot(arr[:, 0], arr[:, 1], ls="--", lw=0.8, color="0.45")
                k = int(np.argmax(arr[:, 0]))
                ax.annotate(f"{float(r) / 10:g} cm", arr[k], fontsize=7, color="0.3",
                            xytext=(3, 0), textcoords="offset points")
                lim = max(lim, float(np.abs(arr).max()))
    lim *= 1.1
    ax.set_xlim(-lim, lim)
    ax.set_ylim(lim, -lim)  # image rows point down
    ax.set_aspect("equal")
    ax.axhline(0, color="0.7", lw=0.6)
    ax.axvline(0, color="0.7", lw=0.6)
    ax.set_xlabel("column offset dx [px]")
    ax.set_ylabel("row offset dy [px]")
    ax.grid(True, lw=0.3, alpha=0.5)
    if any(g["offset_scatter"] for g in study["groups"]):
        ax.legend(fontsize=7, loc="upper right")
        _offset_inset(ax, study, lim)
    ax.set_title("Accuracy: reprojected ground truth - measured image point (dx, dy)\n"
                 "dashed: points 1 cm / 4 cm from the reference point (shot at median depth)", fontsize=8)
    return fig


def _offset_inset(ax, study: Mapping[str, Any], lim: float) -> None:
    """Zoomed inset (lower left) of the offset points when they fill less than a quarter of ``lim``."""
    pts = [p for g in study["groups"] for p in g["offset_scatter"]]
    ext = max(max(abs(p["dx_px"]), abs(p["dy_px"])) for p in pts)
    if ext <= 0 or ext > lim / 4:
        return
    ins = ax.inset_axes([0.03, 0.03, 0.36, 0.36])
    for gi, g in enumerate(study["groups"]):
        if g["offset_scatter"]:
            ins.scatter([p["dx_px"] for p in g["offset_scatter"]], [p["dy_px"] for p in g["offset_scatter"]],
                        marker=MARKERS[gi % len(MARKERS)], facecolors="none", edgecolors=COLORS[gi % len(COLORS)],
                        s=10, lw=0.6)
    e = ext * 1.25
    ins.set_xlim(-e, e)
    ins.set_ylim(e, -e)
    ins.set_aspect("equal")
    ins.axhline(0, color="0.7", lw=0.5)
    ins.axvline(0, color="0.7", lw=0.5)
    ins.tick_params(labelsize=5)
    ins.set_title(f"zoom: +-{e:.2g} px", fontsize=6)
    ax.indicate_inset_zoom(ins, edgecolor="0.4")


def figure_bytes(fig, fmt: str = "png", dpi: int = 150) -> bytes:
    """Render a matplotlib Figure to ``png``, ``svg`` or ``pdf`` bytes."""
    if fmt not in ("png", "svg", "pdf"):
        raise ValueError(f"unsupported figure format {fmt!r}; use png, svg or pdf")
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    return buf.getvalue()
