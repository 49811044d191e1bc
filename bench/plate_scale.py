"""Benchmark (not a test): print-scale estimation on rendered Scene A and B (docs/adjustment.md).

Renders each scene for several seeds with every plate printed off its nominal size (uniform in
+-``--spread``, from the seed) and without print error, runs the sequential pipeline, the joint
adjustment with the plates held at nominal (``plate_scale="nominal"``, the adjustment before issue
15) and with the scales estimated, and prints the errors of H_ccs_rcs against truth.json, each
plate's estimate against its true factor (z = error / sigma) and the means.

    .venv/bin/python bench/plate_scale.py [--seeds 5] [--scenes A B] [--spread 0.0045] [--print-min 0.0015]
                                          [--capture-spread 300] [--scale 0.5] [--jobs 2] [--nest-stereo]
"""
from __future__ import annotations

import argparse
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from chaincal.adjust import AdjustSettings, adjust_result
from chaincal.bundle import load_bundle
from chaincal.geometry import pose_difference
from chaincal.pipeline import PipelineSettings, run_pipeline
from chaincal.simulate import simulate_scene
from chaincal.simulate.cameras import plate_specs


def print_errors(scene: str, seed: int, lo: float, hi: float) -> dict:
    """Every plate off by a magnitude uniform in [lo, hi] with a random sign (the issue's
    "every plate 0.15-0.45 % off"), from a stream of its own; ``chaincal.simulate.print_scales``
    draws the uniform +-spread case (its stream differs, and the figures in docs/adjustment.md
    were drawn with this one)."""
    rng = np.random.default_rng([seed, 15])
    return {p: 1.0 + float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi)) for p in plate_specs(scene)}


def one(job):
    scene, seed, root, scale, spread, cspread, captures, ipl, stereo, lo = job
    out = os.path.join(root, f"{scene}{seed}_{spread}")
    kw = ({"print_scale": print_errors(scene, seed, lo, spread)} if lo > 0 and spread > 0
          else {"print_scale_spread": spread})
    truth = simulate_scene(scene, seed, out, scale=scale, captures=captures, images_per_link=ipl,
                           capture_spread_mm=cspread, nest_stereo=stereo, **kw)
    lb = load_bundle(out)
    # triangulated nests of a plate printed 0.45 % off disagree with the tracker by ~1 mm
    ps = PipelineSettings(adjust=False, nest_distance_tolerance_mm=3.0 if stereo else 1.0)
    res = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes, settings=ps)
    held = adjust_result(lb.bundle, res, AdjustSettings(plate_scale="nominal"))
    est = adjust_result(lb.bundle, res, AdjustSettings(plate_scale="estimate"))
    T = np.array(truth["H_ccs_rcs"])
    scales = {p: (b["estimate"], b["sigma"], b["observable"], truth["plate_scale"][p])
              for p, b in est["plate_scale"].items()}
    return {"scene": scene, "seed": seed, "spread": spread,
            "seq": pose_difference(np.array(res["H_ccs_rcs"]), T),
            "held": pose_difference(np.array(held["H_ccs_rcs"]), T),
            "est": pose_difference(np.array(est["H_ccs_rcs"]), T),
            "sig_t": float(np.linalg.norm(est["sigmas"]["translation_mm"])), "scales": scales,
            "checks": [c["status"] for c in est["checks"]],
            "max_z": (est.get("plate_scale_test") or {}).get("max_z")}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--scenes", nargs="+", default=["A", "B"])
    ap.add_argument("--spread", type=float, default=0.0045)
    ap.add_argument("--print-min", type=float, default=0.0,
                    help="every plate at least this far off (magnitude uniform in [min, spread], random sign)")
    ap.add_argument("--capture-spread", type=float, default=300.0)
    ap.add_argument("--captures", type=int, default=3)
    ap.add_argument("--images-per-link", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--nest-stereo", action="store_true", help="nests triangulated from images (tie P0's scale)")
    a = ap.parse_args()
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    spreads = (a.spread, 0.0) if a.spread > 0 else (0.0,)  # --spread 0: exact prints only
    with tempfile.TemporaryDirectory() as root:
        jobs = [(sc, s, root, a.scale, sp, a.capture_spread, a.captures, a.images_per_link, a.nest_stereo, a.print_min)
                for sc in a.scenes for s in seeds for sp in spreads]
        with ProcessPoolExecutor(max_workers=a.jobs) as ex:
            rows = list(ex.map(one, jobs))
    print(f"scale {a.scale}, {a.captures} captures +-{a.capture_spread:g} mm, {a.images_per_link} images per "
          f"link{', nest stereo' if a.nest_stereo else ''}; print error "
          + (f"{100 * a.print_min:.2f}-{100 * a.spread:.2f} % (random sign)" if a.print_min > 0 else f"uniform +-{100 * a.spread:.2f} %")
          + " or none; errors of H_ccs_rcs [mm, deg]")
    for sc in a.scenes:
        for sp in spreads:
            rs = [r for r in rows if r["scene"] == sc and r["spread"] == sp]
            print(f"\nScene {sc}, print error +-{100 * sp:.2f} %")
            print(f"{'seed':>4} {'seq mm':>7} {'held mm':>7} {'est mm':>7} {'seq deg':>7} {'est deg':>7} "
                  f"{'sig_t':>6}  plate: estimate-1 % (truth-1 %, z) observable")
            for r in rs:
                sc_txt = "  ".join(
                    f"{p}: {100 * (e - 1):+.3f} ({100 * (t - 1):+.3f}, "
                    + (f"z {(e - t) / s:+.1f}" if o else "held") + ")"
                    for p, (e, s, o, t) in r["scales"].items())
                print(f"{r['seed']:>4} {r['seq'][0]:7.3f} {r['held'][0]:7.3f} {r['est'][0]:7.3f} "
                      f"{r['seq'][1]:7.4f} {r['est'][1]:7.4f} {r['sig_t']:6.3f}  {sc_txt}  {','.join(r['checks'])}"
                      + (f"  max z {r['max_z']:.1f}" if r["max_z"] is not None else ""))
            m = {k: np.array([r[k] for r in rs]).mean(0) for k in ("seq", "held", "est")}
            print(f"mean {m['seq'][0]:7.3f} {m['held'][0]:7.3f} {m['est'][0]:7.3f} {m['seq'][1]:7.4f} "
                  f"{m['est'][1]:7.4f}   ratio estimated/sequential: translation {m['est'][0] / m['seq'][0]:.2f}, "
                  f"rotation {m['est'][1] / m['seq'][1]:.2f}")
            zs = [(e - t) / s for r in rs for (e, s, o, t) in r["scales"].values() if o]
            if zs:
                print(f"scale z-scores: n {len(zs)}, RMS {np.sqrt(np.mean(np.square(zs))):.2f}, "
                      f"max |z| {np.max(np.abs(zs)):.2f}")


if __name__ == "__main__":
    main()
