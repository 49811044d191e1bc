"""Benchmark (not a test): is the delivered sigma honest in a real cell? (docs/adjustment.md)

Renders Scenes A and B with 1 and 3 captures (2 images per link, scale 0.5, evaluation shots),
each with the three systematic errors of a real cell -- every plate printed 0.15-0.45 % off its
nominal size, a floor that tilts the robot (``--floor-tilt``, common plus per pose), camera
intrinsics off by their stated standard deviations -- and the same seeds without them (clean).
Each bundle is run with the default settings (``run_pipeline``) and the delivered H_ccs_rcs is
compared with truth.json:

* squared Mahalanobis distance ``e^T C^-1 e`` of its error (6 dof, left perturbation, CCS axes,
  deg/mm) under the delivered covariance ``C`` (an honest covariance gives about 6),
* per-axis 95 % coverage (``|e_i| <= 1.96 sigma_i``),
* delivered vs plain sequential error (translation mm, rotation deg),
* the evaluation consistency check's status.

``--json OUT`` writes the rows (e.g. a run before a change of the defaults, ``--compare`` it).

    .venv/bin/python bench/honest_sigma.py [--seeds 3] [--scenes A B] [--captures 1 3] [--jobs 2]
                                           [--clean-only | --effects-only] [--json rows.json]
                                           [--compare before.json]
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy.spatial.transform import Rotation

from chaincal.bundle import load_bundle
from chaincal.geometry import pose_difference
from chaincal.pipeline import run_pipeline
from chaincal.simulate import simulate_scene
from chaincal.simulate.cameras import plate_specs


def print_errors(scene: str, seed: int, lo: float = 0.0015, hi: float = 0.0045) -> dict:
    """Every plate off by a magnitude uniform in [lo, hi] with a random sign (own stream)."""
    rng = np.random.default_rng([seed, 15])
    return {p: 1.0 + float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi)) for p in plate_specs(scene)}


def error_vector(H: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(6,) error of ``H`` against the truth ``T`` as the covariance's left perturbation:
    ``R_T = Exp(r) R_H`` (r deg about CCS axes), ``t_T = t_H + dt`` (mm)."""
    r = Rotation.from_matrix(T[:3, :3] @ H[:3, :3].T).as_rotvec(degrees=True)
    return np.r_[r, T[:3, 3] - H[:3, 3]]


def one(job):
    scene, seed, captures, root, scale, effects, tilt, shots = job
    out = os.path.join(root, f"{scene}{seed}c{captures}{'e' if effects else 'c'}")
    kw = {}
    if effects:
        kw = {"print_scale": print_errors(scene, seed), "floor_tilt_deg": tilt, "intrinsics_error": True}
    truth = simulate_scene(scene, seed, out, scale=scale, captures=captures, images_per_link=2,
                           shots=shots, **kw)
    lb = load_bundle(out)
    res = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes)
    T = np.array(truth["H_ccs_rcs"])
    H = np.array(res["H_ccs_rcs"])
    adj = res.get("adjusted") or {}
    C = np.array(((adj.get("covariance") or {}).get("H_ccs_rcs") or {}).get("matrix") or np.full((6, 6), np.nan))
    Cd = res.get("solution_covariance", {}).get("H_ccs_rcs", {}).get("matrix") if isinstance(
        res.get("solution_covariance"), dict) else None
    if Cd is not None:
        C = np.array(Cd)
    e = error_vector(H, T)
    d2 = float(e @ np.linalg.solve(C, e)) if np.all(np.isfinite(C)) else float("nan")
    ea = error_vector(np.array(adj["H_ccs_rcs"]), T) if adj.get("H_ccs_rcs") else e
    d2_adj = float(ea @ np.linalg.solve(C, ea)) if np.all(np.isfinite(C)) else float("nan")
    sig = np.sqrt(np.diag(C))
    checks = {c["id"]: c["status"] for c in res["checks"]}
    return {"scene": scene, "seed": seed, "captures": captures, "effects": effects,
            "delivered": pose_difference(H, T), "sequential": pose_difference(np.array(res["sequential"]["H_ccs_rcs"]), T),
            "solution": res["solution"], "d2": d2, "d2_adjusted": d2_adj,
            "adjusted": pose_difference(np.array(adj["H_ccs_rcs"]), T) if adj.get("H_ccs_rcs") else None, "covered": (np.abs(e) <= 1.96 * sig).tolist(),
            "z": (e / sig).tolist(),
            "sigma_t": float(np.linalg.norm(sig[3:])), "sigma_r": float(np.linalg.norm(sig[:3])),
            "consistency": checks.get("evaluation.consistency"),
            "warns": sorted(k for k, v in checks.items() if v != "pass")}


def summary(rows: list[dict], label: str) -> None:
    if not rows:
        return
    d2 = np.array([r["d2"] for r in rows])
    cov = np.array([r["covered"] for r in rows], float).mean(0)
    dl = np.array([r["delivered"] for r in rows]).mean(0)
    sq = np.array([r["sequential"] for r in rows]).mean(0)
    print(f"\n{label}: {len(rows)} bundles")
    print(f"  squared Mahalanobis distance: mean {np.mean(d2):.2f}, max {np.max(d2):.2f} (honest: about 6)")
    print("  per-axis 95 % coverage rx ry rz tx ty tz: " + " ".join(f"{v:.2f}" for v in cov)
          + f" (all axes {cov.mean():.2f}; with {len(rows)} bundles an honest sigma covers all of them on an "
          f"axis with probability {0.95 ** len(rows):.2f})")
    if all("z" in r for r in rows):
        z = np.array([r["z"] for r in rows])
        print("  per-axis RMS of error / sigma rx ry rz tx ty tz: " + " ".join(f"{v:.2f}" for v in np.sqrt((z ** 2).mean(0)))
              + " (honest: about 1)")
    print(f"  mean error delivered {dl[0]:.3f} mm {dl[1]:.4f} deg, plain sequential {sq[0]:.3f} mm "
          f"{sq[1]:.4f} deg (ratio {dl[0] / sq[0]:.2f} / {dl[1] / sq[1]:.2f})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--scenes", nargs="+", default=["A", "B"])
    ap.add_argument("--captures", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--floor-tilt", type=float, default=0.05)
    ap.add_argument("--shots", type=int, default=6)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--clean-only", action="store_true", help="only the bundles without systematic errors")
    ap.add_argument("--effects-only", action="store_true", help="only the bundles with the systematic errors")
    ap.add_argument("--json", help="write the rows to this file")
    ap.add_argument("--compare", help="rows of an earlier run (--json): clean-bundle errors against them")
    a = ap.parse_args()
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    kinds = [False] if a.clean_only else [True] if a.effects_only else [True, False]
    with tempfile.TemporaryDirectory() as root:
        jobs = [(sc, s, k, root, a.scale, e, a.floor_tilt, a.shots)
                for e in kinds for sc in a.scenes for k in a.captures for s in seeds]
        with ProcessPoolExecutor(max_workers=a.jobs) as ex:
            rows = list(ex.map(one, jobs))
    print(f"scale {a.scale}, 2 images per link, {a.shots} shots; systematic errors: prints 0.15-0.45 % off, "
          f"floor tilt {a.floor_tilt} deg, intrinsics off by their std")
    print(f"{'bundle':>12} {'deliv mm':>8} {'seq mm':>7} {'deliv deg':>9} {'seq deg':>8} {'sig_t':>6} "
          f"{'sig_r':>6} {'d2':>7} {'adj mm':>7} {'adj d2':>7}  solution  consistency  warnings")
    for r in rows:
        name = f"{r['scene']}{r['seed']} c{r['captures']} {'sys' if r['effects'] else 'clean'}"
        print(f"{name:>12} {r['delivered'][0]:8.3f} {r['sequential'][0]:7.3f} {r['delivered'][1]:9.4f} "
              f"{r['sequential'][1]:8.4f} {r['sigma_t']:6.3f} {r['sigma_r']:6.4f} {r['d2']:7.2f} "
              f"{(r.get('adjusted') or [float('nan')])[0]:7.3f} {r.get('d2_adjusted', float('nan')):7.2f}  "
              f"{r['solution']:<9} {str(r['consistency']):<11}  {','.join(r['warns'])}")
    summary([r for r in rows if r["effects"]], "with systematic errors")
    summary([r for r in rows if not r["effects"]], "clean (no systematic errors)")
    if a.compare:
        before = {(r["scene"], r["seed"], r["captures"]): r for r in json.load(open(a.compare)) if not r["effects"]}
        pairs = [(r, before[(r["scene"], r["seed"], r["captures"])]) for r in rows
                 if not r["effects"] and (r["scene"], r["seed"], r["captures"]) in before]
        if pairs:
            now = np.array([r["delivered"] for r, _ in pairs]).mean(0)
            then = np.array([b["delivered"] for _, b in pairs]).mean(0)
            print(f"\nclean bundles against {a.compare} ({len(pairs)} bundles): mean error now {now[0]:.3f} mm "
                  f"{now[1]:.4f} deg, before {then[0]:.3f} mm {then[1]:.4f} deg (ratio {now[0] / then[0]:.3f} / "
                  f"{now[1] / then[1]:.3f})")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
