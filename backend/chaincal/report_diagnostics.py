"""Residual diagnostics and observation geometry of the calibration report.

Of the kind mrcal, Kalibr and HALCON show:

- the pooled corner residuals, each component divided by the corner sigma the joint adjustment
  estimated for its (image, plate), against N(0, 1);
- the RMS per image and plate as bars;
- the residual norm against the position on the sensor (distance from the image centre);
- per camera, where on the sensor the corners fell (a heat map) and how much of it they cover;
- per view, the plate's distance and tilt, and how much of the plate was seen.

Residuals are projected minus detected (px, OpenCV convention); lengths mm, angles deg.
Matplotlib ``Figure`` objects only (no pyplot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .report_figures import ImageResiduals, plate_colour

__all__ = ["COVERAGE_GRID", "LOW_COVERAGE", "SAME_VIEW_MM", "SAME_VIEW_DEG", "ViewGeometry", "view_geometry",
           "sensor_coverage", "normalised_residuals", "diagnostics_figure", "coverage_figure"]

COVERAGE_GRID = (16, 12)  # cells across and down the sensor
LOW_COVERAGE = 0.3  # a camera whose corners fall in less of its sensor than this warns
SAME_VIEW_MM, SAME_VIEW_DEG = 20.0, 2.0  # robot captures closer than both are one view


@dataclass
class ViewGeometry:
    """How one plate was seen in one image.

    Attributes
    ----------
    kind, image, camera, plate : which view.
    corners, total : corners found and the plate's chessboard corners.
    distance_mm : camera centre to the plate's centre.
    tilt_deg : angle between the plate's normal and the line of sight to its centre (0: seen
        face-on).
    """

    kind: str
    image: str
    camera: str
    plate: str
    corners: int
    total: int
    distance_mm: float
    tilt_deg: float


def _geometry(kind, image, camera, plate, n, H_cam_plate, spec) -> ViewGeometry:
    H = np.asarray(H_cam_plate, float)
    w, h = spec.size_mm
    c = H[:3, :3] @ np.array([w / 2, h / 2, 0.0]) + H[:3, 3]
    normal = H[:3, 2]
    tilt = math.degrees(math.acos(min(1.0, abs(float(normal @ c)) / max(float(np.linalg.norm(c)), 1e-12))))
    return ViewGeometry(kind, image, camera, plate, int(n), spec.n_corners, float(np.linalg.norm(c)), tilt)


def view_geometry(result: Mapping[str, Any], bundle) -> list[ViewGeometry]:
    """Distance and tilt of every plate of every chain image and robot capture (result poses)."""
    out = []
    for l in result["calibration_object"]["links"]:
        for p in l["plates"]:
            out.append(_geometry("chain", l["image"], l["camera"], p, l["corners"][p], l[f"H_acs_{p}"],
                                 bundle.plates[p]))
    for c in result["captures"]:
        out.append(_geometry("capture", c["image"], c["camera"], c["plate"], c["corners"], c["H_ccs_pn"],
                             bundle.plates[c["plate"]]))
    return out


def sensor_coverage(residuals: Sequence[ImageResiduals], grid: tuple[int, int] = COVERAGE_GRID) -> dict:
    """Corner counts per sensor cell of every camera.

    Returns
    -------
    dict
        ``{camera: {"counts": (rows, cols) int array, "fraction": share of cells with a corner,
        "size": (width, height), "n_images": images, "n_corners": corners}}``.
    """
    out: dict[str, dict] = {}
    gx, gy = grid
    for ir in residuals:
        if not ir.corners or not ir.size[0]:
            continue
        W, H = ir.size
        d = out.setdefault(ir.camera, {"counts": np.zeros((gy, gx), int), "size": (W, H), "n_images": 0,
                                       "n_corners": 0})
        d["n_images"] += 1
        for c in ir.corners.values():
            ix = np.clip((c[:, 0] / W * gx).astype(int), 0, gx - 1)
            iy = np.clip((c[:, 1] / H * gy).astype(int), 0, gy - 1)
            np.add.at(d["counts"], (iy, ix), 1)
            d["n_corners"] += len(c)
    for d in out.values():
        d["fraction"] = float((d["counts"] > 0).mean())
    return out


def _sigma_of(result: Mapping[str, Any]) -> dict:
    adj = result.get("adjusted") or {}
    rows = ((adj.get("residuals") or {}).get("corners") or []) if "error" not in adj else []
    return {(r["image"], r["plate"]): r["sigma_px"] for r in rows if r.get("sigma_px")}


def normalised_residuals(residuals: Sequence[ImageResiduals], result: Mapping[str, Any]) -> tuple[np.ndarray, str]:
    """Every residual component (dx and dy) divided by its corner sigma.

    The sigma is the joint adjustment's estimate for the (image, plate) (``adjusted.residuals.
    corners[].sigma_px``); without it, the pooled RMS per component of all residuals.

    Returns
    -------
    z : (M,) normalised components.
    by : what they were divided by.
    """
    sig = _sigma_of(result)
    parts, used_adj = [], True
    pooled = None
    allr = [r for ir in residuals for r in ir.residuals.values() if len(r)]
    if allr:
        pooled = float(np.sqrt(np.mean(np.concatenate(allr) ** 2)))
    for ir in residuals:
        for p, r in ir.residuals.items():
            s = sig.get((ir.image, p))
            if s is None:
                used_adj = False
                s = pooled
            if s:
                parts.append(np.asarray(r, float).reshape(-1) / s)
    z = np.concatenate(parts) if parts else np.zeros(0)
    by = ("the corner sigma the joint adjustment estimated for each (image, plate)" if used_adj and sig
          else f"the pooled RMS per component ({pooled:.3f} px)" if pooled else "nothing")
    return z, by


def diagnostics_figure(residuals: Sequence[ImageResiduals], result: Mapping[str, Any], plates: list[str]):
    """Three panels: normalised residual histogram vs N(0, 1), RMS per image and plate (bars),
    |residual| against the distance from the image centre."""
    import matplotlib  # deferred: matplotlib (~0.4 s) loads on the first figure
    from matplotlib.figure import Figure  # deferred: matplotlib (~0.4 s) loads on the first figure

    with matplotlib.rc_context({"text.parse_math": False}):
        fig = Figure(figsize=(7.1, 5.6))
        a = fig.add_axes([0.08, 0.58, 0.38, 0.32])
        b = fig.add_axes([0.57, 0.58, 0.41, 0.36])
        c = fig.add_axes([0.08, 0.08, 0.9, 0.34])
        z, by = normalised_residuals(residuals, result)
        if len(z):
            lim = max(4.0, min(float(np.abs(z).max()) * 1.05, 10.0))
            a.hist(np.clip(z, -lim, lim), bins=np.linspace(-lim, lim, 41), density=True, color="0.6",
                   label=f"residual / sigma ({len(z)} components)")
            x = np.linspace(-lim, lim, 200)
            a.plot(x, np.exp(-x**2 / 2) / math.sqrt(2 * math.pi), color="darkred", lw=1.2, label="N(0, 1)")
            out3 = int((np.abs(z) > 3).sum())
            a.set_title(f"pooled normalised residuals: std {np.std(z):.2f}, |z| > 3: {out3} "
                        f"({100 * out3 / len(z):.2f} %, N(0,1): 0.27 %)", fontsize=6.5)
            a.legend(fontsize=5.5, frameon=False, loc="upper left")
        a.set_xlabel("component / sigma", fontsize=7)
        a.tick_params(labelsize=6)
        fig.text(0.08, 0.995, f"Normalised by {by}.", fontsize=6.5, va="top")
        names, vals, cols = [], [], []
        for ir in residuals:
            for p, rms in ir.rms.items():
                names.append(f"{ir.image} {p}")
                vals.append(rms)
                cols.append(plate_colour(plates, p))
        b.bar(np.arange(len(vals)), vals, color=cols)
        b.set_xticks(np.arange(len(vals)), names, rotation=60, ha="right", fontsize=5)
        b.set_ylabel("RMS (px)", fontsize=7)
        b.tick_params(axis="y", labelsize=6)
        b.set_title("reprojection RMS per image and plate", fontsize=7)
        for ir in residuals:
            if not ir.size[0]:
                continue
            W, H = ir.size
            half = math.hypot(W, H) / 2
            for p, r in ir.residuals.items():
                cc = ir.corners[p]
                rad = np.hypot(cc[:, 0] - W / 2, cc[:, 1] - H / 2) / half
                c.scatter(rad, np.linalg.norm(r, axis=1), s=3, color=plate_colour(plates, p), linewidths=0)
        c.set_xlim(0, 1)
        c.set_xlabel("distance of the corner from the image centre (fraction of the half diagonal)", fontsize=7)
        c.set_ylabel("|residual| (px)", fontsize=7)
        c.tick_params(labelsize=6)
        c.set_title("residuals against position on the sensor (all images; colour: plate). A rise towards the "
                    "corners of the image points to the distortion model", fontsize=6.5)
    return fig


def coverage_figure(coverage: Mapping[str, dict]):
    """Per camera, the corner count per sensor cell (heat map, the image's aspect)."""
    import matplotlib  # deferred: matplotlib (~0.4 s) loads on the first figure
    from matplotlib.figure import Figure  # deferred: matplotlib (~0.4 s) loads on the first figure

    cams = list(coverage)
    with matplotlib.rc_context({"text.parse_math": False}):
        fig = Figure(figsize=(7.1, 2.4))
        for k, cn in enumerate(cams):
            d = coverage[cn]
            W, H = d["size"]
            ax = fig.add_axes([0.02 + k * 0.96 / len(cams), 0.08, 0.96 / len(cams) * 0.8, 0.72])
            im = ax.imshow(np.where(d["counts"] > 0, d["counts"], np.nan), cmap="viridis",
                           extent=(0, W, H, 0), interpolation="nearest")
            ax.set_facecolor("#f2f2f2")
            ax.set_xlim(0, W)
            ax.set_ylim(H, 0)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=5)
            low = d["fraction"] < LOW_COVERAGE
            ax.set_title(f"camera {cn}: {d['n_corners']} corners in {d['n_images']} images\n"
                         f"{100 * d['fraction']:.0f} % of the sensor" + (" - LOW" if low else ""), fontsize=6.5,
                         color="darkred" if low else "black")
            cb = fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
            cb.ax.tick_params(labelsize=5)
    return fig
