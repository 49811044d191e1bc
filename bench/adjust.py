"""Benchmark (not a test): joint adjustment vs the sequential pipeline on rendered Scene A and B.

Renders each scene for several seeds (3 robot captures, 2 images per link by default), runs the
pipeline as ``chaincal run`` does and prints, per scene and seed, the errors against truth.json of
the result's H_ccs_rcs (the solution it names) beside the sequential and the adjusted solution,
their means and ratios, the predicted sigmas, failing checks and the seconds.

    .venv/bin/python bench/adjust.py [--scale 0.5] [--seeds 10] [--scenes A B] [--captures 3]
                                     [--images-per-link 2] [--jobs 2]

``--timing`` instead times ``adjust_result`` alone (median of ``--repeat`` runs, after one warm-up)
on the two timed set-ups: Scene A with 1 capture and 30 shots, Scene B with 3 captures and 2
images per link, and prints the load average beside the figures.

    .venv/bin/python bench/adjust.py --timing [--scale 0.5] [--repeat 5]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from chaincal.adjust import adjust_result
from chaincal.bundle import load_bundle
from chaincal.errors import ChaincalError
from chaincal.geometry import pose_difference
from chaincal.pipeline import PipelineSettings, run_pipeline
from chaincal.simulate import simulate_scene


def one(job):
    scene, seed, root, scale, captures, ipl = job
    out = os.path.join(root, f"{scene}{seed}")
    t0 = time.perf_counter()
    truth = simulate_scene(scene, seed, out, scale=scale, captures=captures, images_per_link=ipl)
    t1 = time.perf_counter()
    lb = load_bundle(out)
    try:
        res = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes)  # as `chaincal run`
    except ChaincalError as e:  # e.g. a rendered view that shows too little of a plate
        return {"scene": scene, "seed": seed, "skipped": str(e)}
    t2 = time.perf_counter()
    adj = res["adjusted"]
    T = np.array(truth["H_ccs_rcs"])
    return {"scene": scene, "seed": seed, "seq": pose_difference(np.array(res["sequential"]["H_ccs_rcs"]), T),
            "adj": pose_difference(np.array(adj["H_ccs_rcs"]), T),
            "res": pose_difference(np.array(res["H_ccs_rcs"]), T), "solution": res["solution"],
            "n_fail": sum(c["status"] == "fail" for c in res["checks"]),
            "sig_t": float(np.linalg.norm(adj["sigmas"]["translation_mm"])),
            "sig_r": float(np.linalg.norm(adj["sigmas"]["rotation_deg"])),
            "n_out": len(adj["outliers"]), "t_render": t1 - t0, "t_run": t2 - t1}


def timing(scale: float, repeat: int) -> None:
    """Seconds of the joint adjustment alone (the detections are made once beforehand)."""
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    setups = (("A", dict(captures=1, shots=30, images_per_link=1), "Scene A, 1 capture, 30 shots"),
              ("B", dict(captures=3, shots=0, images_per_link=2), "Scene B, 3 captures, 2 images per link"))
    with tempfile.TemporaryDirectory() as root:
        for scene, kw, label in setups:
            out = os.path.join(root, scene)
            simulate_scene(scene, 0, out, scale=scale, **kw)
            lb = load_bundle(out)
            res = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes,
                               settings=PipelineSettings(adjust=False))
            adjust_result(lb.bundle, res)  # warm-up (imports, caches)
            ts, cs = [], []
            for _ in range(repeat):
                t, c = time.perf_counter(), time.process_time()
                adj = adjust_result(lb.bundle, res)
                ts.append(time.perf_counter() - t)
                cs.append(time.process_time() - c)
            print(f"{label}: adjustment {np.median(ts):.3f} s (median of {repeat}, min {min(ts):.3f}; "
                  f"cpu {np.median(cs):.3f} s), "
                  f"{adj['n_observations']} observations, {adj['n_unknowns']} unknowns, "
                  f"{adj['iterations']} residual evaluations")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--timing", action="store_true", help="time adjust_result alone")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scenes", nargs="+", default=["A", "B"])
    ap.add_argument("--captures", type=int, default=3)
    ap.add_argument("--images-per-link", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    if a.timing:
        return timing(a.scale, a.repeat)
    with tempfile.TemporaryDirectory() as root:
        jobs = [(sc, s, root, a.scale, a.captures, a.images_per_link) for sc in a.scenes for s in range(a.seeds)]
        with ProcessPoolExecutor(max_workers=a.jobs) as ex:
            rows = list(ex.map(one, jobs))
    print(f"scale {a.scale}, {a.captures} captures, {a.images_per_link} images per link; errors of "
          "H_ccs_rcs against truth.json: the result (top level, `solution`), the sequential and the "
          "adjusted solution")
    for sc in a.scenes:
        print(f"\nScene {sc}")
        for r in rows:
            if r["scene"] == sc and "skipped" in r:
                print(f"seed {r['seed']} skipped: {r['skipped']}")
        rs = [r for r in rows if r["scene"] == sc and "skipped" not in r]
        print(f"{'seed':>4} {'result mm':>9} {'seq mm':>8} {'adj mm':>8} {'result deg':>10} {'seq deg':>8} "
              f"{'adj deg':>8} {'solution':>10} {'sig_t':>6} {'sig_r':>7} {'outl':>4} {'fail':>4} {'run s':>6}")
        for r in rs:
            print(f"{r['seed']:>4} {r['res'][0]:9.3f} {r['seq'][0]:8.3f} {r['adj'][0]:8.3f} {r['res'][1]:10.4f} "
                  f"{r['seq'][1]:8.4f} {r['adj'][1]:8.4f} {r['solution']:>10} {r['sig_t']:6.3f} {r['sig_r']:7.4f} "
                  f"{r['n_out']:>4} {r['n_fail']:>4} {r['t_run']:6.2f}")
        s, d, x = (np.array([r[k] for r in rs]).mean(0) for k in ("seq", "adj", "res"))
        print(f"mean {x[0]:9.3f} {s[0]:8.3f} {d[0]:8.3f} {x[1]:10.4f} {s[1]:8.4f} {d[1]:8.4f}")
        print(f"ratio result/sequential: translation {x[0] / s[0]:.2f}, rotation {x[1] / s[1]:.2f}; "
              f"adjusted/sequential: {d[0] / s[0]:.2f}, {d[1] / s[1]:.2f} (the goal: <= 0.8 with "
              "several captures and 2 images per link, never worse with one capture)")

if __name__ == "__main__":
    main()
