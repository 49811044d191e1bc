"""Figures of the calibration report: what a calibration engineer looks at.

- every chain and capture image with its detected ChArUco corners, the plates coloured as in the
  paper (P0 green, P1 red, P2 blue, ...), the reprojection residual vectors (magnified, the factor
  is printed) and a histogram of the residual norms per plate;
- the tracker registration residual per nest against its tolerance;
- e_perp per evaluation shot against the distance from the camera (the paper's accuracy plot).

Images are downscaled (longest side :data:`DRAW_PX`) before drawing; corners are detected on the
full image, as the pipeline does. Matplotlib ``Figure`` objects only (no pyplot); lengths in mm,
pixels in OpenCV's convention (x = column, y = row) of the full-resolution image.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import cv2
import numpy as np

from .errors import ChaincalError
from .targets import PoseLimits, detect_plates, estimate_pose, to_gray8

__all__ = ["PLATE_COLOURS", "plate_colour", "ImageResiduals", "image_residuals", "image_figure",
           "registration_figure", "eperp_distance_figure", "predicted_eperp_mm"]

# the wizard's colours (frontend/src/lib/plates.ts), those of the paper's figure
PLATE_COLOURS = ["#1f9d3a", "#d62828", "#1f5fd6", "#e08a00", "#8e3fc4", "#00a3a3", "#c2185b", "#6d6d00"]
DRAW_PX = 900


def _plain_text(make):
    """Build the figure with mathtext off: names from the user ("$...$" in an image, plate, nest or
    shot name) are drawn as they are and cannot break the rendering."""

    @functools.wraps(make)
    def wrapper(*a, **kw):
        import matplotlib  # deferred: matplotlib (~0.4 s) loads on the first figure

        with matplotlib.rc_context({"text.parse_math": False}):
            return make(*a, **kw)

    return wrapper


def plate_colour(plates: list[str], plate: str) -> str:
    """Colour of ``plate`` by its position in the bundle's plate list (P0 first: green)."""
    i = plates.index(plate) if plate in plates else len(plates)
    return PLATE_COLOURS[i % len(PLATE_COLOURS)]


@dataclass
class ImageResiduals:
    """Detected corners and reprojection residuals of the wanted plates of one image.

    Attributes
    ----------
    kind : ``"chain"`` or ``"capture"``.
    image : bundle path of the image.
    camera : camera name.
    title : caption.
    corners : {plate: (N, 2) detected corners, px}.
    residuals : {plate: (N, 2) projected minus detected, px}.
    rms : {plate: RMS px}.
    size : (width, height) of the image, px.
    notes : problems (a plate not found, an image missing).
    """

    kind: str
    image: str
    camera: str
    title: str
    corners: dict = field(default_factory=dict)
    residuals: dict = field(default_factory=dict)
    rms: dict = field(default_factory=dict)
    size: tuple[int, int] = (0, 0)
    gray: np.ndarray | None = None
    notes: list = field(default_factory=list)


def _downscaled_gray(img: np.ndarray) -> np.ndarray:
    g = to_gray8(img)
    s = DRAW_PX / max(g.shape[:2])
    if s < 1:
        g = cv2.resize(g, (max(1, round(g.shape[1] * s)), max(1, round(g.shape[0] * s))), interpolation=cv2.INTER_AREA)
    return g


def image_residuals(result: Mapping[str, Any], bundle, images) -> list[ImageResiduals]:
    """Corners and residuals of every chain image (both plates) and robot capture (its plate).

    The plates are detected on the full image and their poses estimated with the bundle's
    camera (:func:`chaincal.targets.estimate_pose`), as in the pipeline.
    """

    todo = [("chain", l["image"], l["camera"], list(l["plates"]),
             f"chain image {l['index']}: {l['image']} ({l['camera']}, {l['from']}->{l['to']})")
            for l in result["calibration_object"]["links"]]
    todo += [("capture", c["image"], c["camera"], [c["plate"]],
              f"robot capture {c['index']}: {c['image']} ({c['camera']}, plate {c['plate']})")
             for c in result["captures"]]
    limits = PoseLimits(max_rms_px=math.inf, ippe_ratio=0.0, ippe_margin_px=-math.inf)
    out = []
    for kind, name, cam_name, wanted, title in todo:
        ir = ImageResiduals(kind, name, cam_name, title)
        try:
            img = images.get(name)
        except ChaincalError as e:
            ir.notes.append(str(e))
            out.append(ir)
            continue
        ir.size = (int(img.shape[1]), int(img.shape[0]))
        ir.gray = _downscaled_gray(img)
        dets = detect_plates(img, {p: bundle.plates[p] for p in wanted})
        cam = bundle.cameras[cam_name].model_obj()
        for p in wanted:
            if p not in dets:
                ir.notes.append(f"plate {p} not detected")
                continue
            try:
                pose = estimate_pose(dets[p], cam, name, limits)
            except ChaincalError as e:
                ir.notes.append(str(e))
                continue
            ir.corners[p] = dets[p].corners_px
            ir.residuals[p] = pose.residuals_px
            ir.rms[p] = pose.rms_px
        out.append(ir)
    return out


def _nice(x: float) -> float:
    """1, 2 or 5 times a power of ten, at most ``x``."""
    if not math.isfinite(x) or x <= 0:
        return 1.0
    e = 10 ** math.floor(math.log10(x))
    return max(m * e for m in (1, 2, 5) if m * e <= x)


def _bbox(c: np.ndarray, W: int, H: int, pad: float = 0.08) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) around the corners ``c`` (N, 2) px, padded, square-ish, inside the image."""
    x0, y0 = c.min(axis=0)
    x1, y1 = c.max(axis=0)
    side = max(x1 - x0, y1 - y0, 20.0) * (1 + 2 * pad)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    return cx - side / 2, cx + side / 2, cy - side / 2, cy + side / 2


@_plain_text
def image_figure(ir: ImageResiduals, plates: list[str]):
    """One image: the detected corners on the image with a box per plate (left), each plate's
    corners zoomed with its residual vectors magnified and a scale arrow (middle), the
    residual-norm histogram per plate as outlines that do not hide each other (right).
    Residuals are projected minus detected."""
    from matplotlib.figure import Figure  # deferred: matplotlib (~0.4 s) loads on the first figure
    from matplotlib.patches import Rectangle  # deferred: matplotlib (~0.4 s) loads on the first figure

    fig = Figure(figsize=(7.1, 3.1))
    ax = fig.add_axes([0.0, 0.02, 0.38, 0.84])
    hx = fig.add_axes([0.82, 0.17, 0.17, 0.66])
    fig.text(0.01, 0.985, ir.title, fontsize=8, weight="bold", va="top")
    if ir.gray is None:
        ax.text(0.5, 0.5, "; ".join(ir.notes) or "image not available", ha="center", va="center", fontsize=7,
                wrap=True, transform=ax.transAxes)
        ax.set_axis_off()
        hx.set_axis_off()
        return fig
    W, H = ir.size
    ax.imshow(ir.gray, cmap="gray", vmin=0, vmax=255, extent=(-0.5, W - 0.5, H - 0.5, -0.5))
    found = [p for p in ir.corners if len(ir.corners[p])]
    n_in = max(len(found), 1)
    for k, p in enumerate(found):
        col = plate_colour(plates, p)
        c, r = ir.corners[p], ir.residuals[p]
        ax.scatter(c[:, 0], c[:, 1], s=3, c=col, linewidths=0)
        x0, x1, y0, y1 = _bbox(c, W, H)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor=col, lw=0.8))
        ax.text(x0, y0, p, color=col, fontsize=6, va="bottom", weight="bold")
        wd = 0.4 / n_in
        ins = fig.add_axes([0.39 + k * wd, 0.04, wd * 0.94, 0.8])
        _residual_inset(ins, c, r, (x0, x1, y0, y1), col, f"{p}: {len(c)} corners, RMS {ir.rms[p]:.3f} px")
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_axis_off()
    fig.text(0.01, 0.925, "detected corners; zoom per plate: residual vectors (projected - detected)", fontsize=6.5,
             va="top")
    if ir.notes:
        ax.text(0.01, 0.01, "; ".join(ir.notes)[:200], color="darkred", fontsize=6, transform=ax.transAxes)
    allnorm = np.concatenate([np.linalg.norm(r, axis=1) for r in ir.residuals.values()]) if ir.residuals else np.zeros(0)
    if len(allnorm):
        bins = np.linspace(0, max(float(allnorm.max()), 1e-6) * 1.02, 16)
        for p, r in ir.residuals.items():
            n = np.linalg.norm(r, axis=1)
            hx.hist(n, bins=bins, color=plate_colour(plates, p), histtype="step", lw=1.4,
                    weights=np.full(len(n), 100.0 / max(len(n), 1)), label=f"{p} ({len(n)})")
        hx.legend(fontsize=5.5, loc="upper right", frameon=False)
    hx.set_xlabel("|residual| (px)", fontsize=7)
    hx.set_ylabel("% of the plate's corners", fontsize=7)
    hx.tick_params(labelsize=6)
    return fig


def _residual_inset(ax, c: np.ndarray, r: np.ndarray, box, col: str, title: str) -> None:
    """Corners ``c`` of one plate in its box with residual vectors ``r`` magnified so that the
    95th percentile is a twelfth of the box, and a scale arrow of a round number of px."""
    x0, x1, y0, y1 = box
    side = x1 - x0
    p95 = float(np.percentile(np.linalg.norm(r, axis=1), 95)) if len(r) else 0.0
    mag = _nice(side / 12.0 / p95) if p95 > 0 else 1.0
    ax.scatter(c[:, 0], c[:, 1], s=2, c="0.55", linewidths=0)
    ax.quiver(c[:, 0], c[:, 1], r[:, 0] * mag, r[:, 1] * mag, color=col, angles="xy", scale_units="xy", scale=1.0,
              width=0.006, headwidth=3, headlength=3.5)
    L = _nice(max(p95, 1e-6))
    ax_x, ax_y = x0 + 0.05 * side, y1 - 0.06 * side
    ax.annotate("", xy=(ax_x + L * mag, ax_y), xytext=(ax_x, ax_y),
                arrowprops={"arrowstyle": "->", "color": "black", "lw": 1.0})
    ax.text(ax_x, ax_y - 0.03 * side, f"{L:g} px (x{mag:g})", fontsize=5.5, va="bottom")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for sp in ax.spines.values():
        sp.set_edgecolor(col)
    ax.set_title(title, fontsize=6, pad=2)


@_plain_text
def registration_figure(reg: Mapping[str, Any]):
    """Registration residual per nest: components x y z and norm (mm), the tolerance dashed."""
    from matplotlib.figure import Figure  # deferred: matplotlib (~0.4 s) loads on the first figure

    nests = list(reg["nests"])
    res = np.array([reg["residuals_mm"][n] for n in nests], float).reshape(-1, 3)
    norms = np.array([reg["residual_norms_mm"][n] for n in nests], float)
    tol = float(reg["tolerance_mm"])
    fig = Figure(figsize=(6.0, 2.3))
    ax = fig.add_axes([0.1, 0.18, 0.62, 0.72])
    x = np.arange(len(nests))
    zero = []
    for k, (lab, col) in enumerate((("x", "#d62828"), ("y", "#1f9d3a"), ("z", "#1f5fd6"))):
        if np.all(np.abs(res[:, k]) <= 1e-6 * max(float(norms.max(initial=0.0)), 1e-9)):
            zero.append(lab)  # a bar of height 0 is not drawn: no legend entry either
            continue
        ax.bar(x + (k - 1.5) * 0.2, res[:, k], 0.2, color=col, label=f"residual {lab}")
    if zero:
        ax.text(1.01, 0.0, f"residual {', '.join(zero)}: 0 at every nest", transform=ax.transAxes, fontsize=6,
                va="bottom")
    ax.bar(x + 1.5 * 0.2, norms, 0.2, color=["0.3" if v <= tol else "darkred" for v in norms], label="|residual|")
    if float(norms.max(initial=0.0)) >= tol / 5:
        ax.axhline(tol, ls="--", color="darkred", lw=1, label=f"tolerance {tol:g} mm")
    else:  # the residuals would be invisible on the tolerance's scale
        ax.text(1.01, 0.12, f"tolerance {tol:g} mm: off the scale,\n{tol / max(float(norms.max(initial=0.0)), 1e-12):.0f}"
                " x the largest residual", transform=ax.transAxes, fontsize=6, va="bottom")
    ax.axhline(0, color="black", lw=0.5)
    ax.set_xticks(x, [f"nest {n}" for n in nests], fontsize=7)
    ax.set_ylabel("mm", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.set_title(f"tracker registration residual per nest (RMS {reg['rms_mm']:.4f} mm, max {reg['max_mm']:.4f} mm)",
                 fontsize=7)
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return fig


def predicted_eperp_mm(cov_ccs: np.ndarray, H_ccs_rcs: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
    """RMS e_perp (mm) that the calibration's own uncertainty predicts for a point on the optical
    axis at ``depth_mm`` (N,).

    A left perturbation ``(r, dt)`` of ``H_ccs_rcs`` (``cov_ccs``: 6x6, r in deg about the CCS
    axes, dt in mm) moves a point ``p`` of the CCS by ``r x (p - t) + dt`` (``t``: translation of
    ``H_ccs_rcs``); e_perp is the part normal to the line of sight: ``sqrt(trace(P S P))`` with
    ``P = I - z z^T``. Robot pose and tracker errors of the shots are not included.
    """
    C = np.asarray(cov_ccs, float).copy()
    D = np.diag([math.pi / 180.0] * 3 + [1.0] * 3)
    C = D @ C @ D
    t = np.asarray(H_ccs_rcs, float)[:3, 3]
    P = np.diag([1.0, 1.0, 0.0])
    out = []
    for d in np.asarray(depth_mm, float):
        q = np.array([0.0, 0.0, d]) - t
        J = np.hstack([-np.array([[0, -q[2], q[1]], [q[2], 0, -q[0]], [-q[1], q[0], 0]]), np.eye(3)])
        out.append(math.sqrt(max(float(np.trace(P @ J @ C @ J.T @ P)), 0.0)))
    return np.array(out)


@_plain_text
def eperp_distance_figure(shots: list[Mapping[str, Any]], predicted=None):
    """e_perp (mm) of each evaluation shot against its distance from the camera (mm).

    ``predicted``: optional ``(cov_ccs (6, 6), H_ccs_rcs (4, 4))`` for the curve of
    :func:`predicted_eperp_mm`. Reference lines are drawn (and in the legend) only when they lie
    inside the plot.
    """
    from matplotlib.figure import Figure  # deferred: matplotlib (~0.4 s) loads on the first figure

    d = np.array([s["depth_mm"] for s in shots], float)
    e = np.array([s["e_perp_mm"] for s in shots], float)
    fig = Figure(figsize=(5.5, 2.8))
    ax = fig.add_axes([0.12, 0.16, 0.84, 0.74])
    ax.scatter(d, e, s=14, color="#8e3fc4", label="shots")
    for s, x, y in zip(shots, d, e):
        ax.annotate(str(s["shot"]), (x, y), fontsize=5, xytext=(2, 2), textcoords="offset points")
    top = max(float(e.max()) * 1.15, 1.0)
    if predicted is not None:
        dd = np.linspace(max(float(d.min()) * 0.9, 1.0), float(d.max()) * 1.1, 40)
        pe = predicted_eperp_mm(predicted[0], predicted[1], dd)
        ax.plot(dd, pe, color="#1f5fd6", lw=1.2, label="predicted RMS from the calibration's sigma")
        ax.plot(dd, 2 * pe, color="#1f5fd6", lw=0.8, ls="--", label="2 x predicted")
        top = max(top, float(2 * pe.max()) * 1.1)
    ax.axhline(float(np.mean(e)), ls="--", color="0.4", lw=1, label=f"mean {np.mean(e):.3f} mm")
    if 10.0 <= top:
        ax.axhline(10.0, ls=":", color="darkred", lw=1, label="10 mm")
    ax.set_xlabel("distance of the reference point from the camera (mm)", fontsize=7)
    ax.set_ylabel("e_perp (mm)", fontsize=7)
    ax.set_ylim(0, top)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, frameon=False)
    ax.set_title("accuracy per shot: distance of the reference point from its line of sight", fontsize=7)
    return fig
