"""Benchmark (not a test): seconds per pipeline stage, and whole processes against plain OpenCV.

1. Per image, in this process: decode / detect / pose, next to plain OpenCV
   ``CharucoDetector(board).detectBoard`` run once per plate on the same decoded images.
2. Whole processes, measured alternately (``--rounds`` rounds of: the plain-OpenCV baseline
   process ``bench/plain_opencv.py``, the ``chaincal run`` process with the joint adjustment, and
   the service path): wall time of each, their medians and the ratio ``chaincal run`` / plain.
   The service path is upload -> result on a ``chaincal serve`` started once beforehand (not
   timed): ``POST /api/bundles`` (zip, images checked and decoded), ``POST /api/sessions/{id}/run``,
   the job, ``GET /api/sessions/{id}/result``. Its first round detects; later rounds import the
   same images (deduplicated) and the job reuses their stored detections.

The load average is printed before and after (the machine may be shared).

    .venv/bin/python bench/pipeline.py [--scale 1.0] [--scene A] [--shots 30] [--rounds 3]
                                       [--no-service]
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from chaincal.bundle import load_bundle
from chaincal.simulate import simulate_scene
from chaincal.targets import detect_plates, estimate_pose, make_board, to_gray8

ROOT = Path(__file__).resolve().parents[1]


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def stages(out: Path) -> None:
    """Per-image decode / detect / pose seconds in this process, next to plain detectBoard."""
    b = load_bundle(out).bundle
    plates = dict(b.plates)
    items = [(c.image, c.camera, list(c.plates)) for c in b.chain] + \
            [(c.image, c.camera, [c.plate]) for c in b.captures]
    print(f"{'image':<16} {'Mpx':>5} {'decode s':>9} {'detect s':>9} {'pose s':>8} {'plain detectBoard s':>20}")
    tot = {"decode": 0.0, "detect": 0.0, "pose": 0.0, "plain": 0.0}
    for name, cam_name, wanted in items:
        raw = (out / name).read_bytes()
        t = time.perf_counter()
        img = cv2.imdecode(np.frombuffer(raw, "uint8"), cv2.IMREAD_UNCHANGED)
        td = time.perf_counter() - t
        t = time.perf_counter()
        dets = detect_plates(img, plates)
        tdet = time.perf_counter() - t
        cam = b.cameras[cam_name].model_obj()
        t = time.perf_counter()
        for p in wanted:
            estimate_pose(dets[p], cam, name)
        tp = time.perf_counter() - t
        gray = to_gray8(img)
        t = time.perf_counter()
        for p in plates:  # plain OpenCV: one detector per plate, each detecting markers itself
            cv2.aruco.CharucoDetector(make_board(plates[p])).detectBoard(gray)
        tplain = time.perf_counter() - t
        for k, v in (("decode", td), ("detect", tdet), ("pose", tp), ("plain", tplain)):
            tot[k] += v
        print(f"{name:<16} {img.shape[0] * img.shape[1] / 1e6:5.1f} {td:9.3f} {tdet:9.3f} {tp:8.3f} {tplain:20.3f}")
    print(f"{'total':<16} {'':>5} {tot['decode']:9.3f} {tot['detect']:9.3f} {tot['pose']:8.3f} {tot['plain']:20.3f}")
    print(f"decode + plain detectBoard once per plate: {tot['decode'] + tot['plain']:.3f} s")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd: list[str]) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one process."""
    c0, t = _children_cpu(), time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()[-500:]}")
    return dt, _children_cpu() - c0


class ServicePath:
    """upload -> result on a running ``chaincal serve`` (started once, not timed)."""

    def __init__(self, tmp: Path, folder: Path):
        sys.path.insert(0, str(ROOT / "tests"))
        from support.service import Server, zip_folder

        self.zip = zip_folder(folder)
        self.srv = Server(tmp / "data", args=["--workers", "1"]).start()
        self.client = self.srv.client(timeout=600)

    def __call__(self) -> tuple[float, float]:
        """Wall seconds of upload -> result and the server's CPU seconds meanwhile."""
        import psutil

        proc = psutil.Process(self.srv.proc.pid)
        cpu0 = sum(proc.cpu_times()[:2])
        c = self.client
        t = time.perf_counter()
        r = c.post("/api/bundles", files={"file": ("b.zip", self.zip, "application/zip")})
        assert r.status_code == 201, r.text
        sid = r.json()["session_id"]
        job = c.post(f"/api/sessions/{sid}/run").json()["job_id"]
        while True:
            j = c.get(f"/api/jobs/{job}").json()
            if j["state"] in ("succeeded", "failed"):
                break
            time.sleep(0.02)
        assert j["state"] == "succeeded", j
        doc = c.get(f"/api/sessions/{sid}/result").json()
        assert doc.get("adjusted"), "the service result has no joint adjustment"
        return time.perf_counter() - t, sum(proc.cpu_times()[:2]) - cpu0

    def close(self):
        self.client.close()
        self.srv.stop()


def processes(out: Path, tmp: Path, rounds: int, service: bool, shots: int) -> None:
    chaincal = Path(sys.executable).parent / "chaincal"
    cli = [str(chaincal)] if chaincal.exists() else [sys.executable, "-m", "chaincal.cli"]
    runs = {"plain": [], "cli": [], "service": []}  # (wall s, cpu s) per round
    svc = ServicePath(tmp, out) if service else None
    try:
        print(f"\nwhole processes, alternating, {rounds} rounds (load average before: {load()})")
        print("wall s (cpu s: user + system of the process; for the service, of the server)")
        print(f"{'round':>5} {'plain OpenCV':>17} {'chaincal run':>17} {'service':>17}")
        for k in range(rounds):
            runs["plain"].append(timed([sys.executable, str(ROOT / "bench" / "plain_opencv.py"), str(out)]))
            runs["cli"].append(timed(cli + ["run", str(out), "--out", str(tmp / "r.json"), "--quiet"]))
            if svc:
                runs["service"].append(svc())
            cells = [f"{w:7.3f} ({c:6.3f})" for w, c in (runs["plain"][-1], runs["cli"][-1])]
            cells.append(f"{runs['service'][-1][0]:7.3f} ({runs['service'][-1][1]:6.3f})" if svc else "-")
            print(f"{k + 1:>5} " + " ".join(f"{x:>17}" for x in cells))
    finally:
        if svc:
            svc.close()
    med = {k: statistics.median(w for w, _ in v) for k, v in runs.items() if v}
    cpu = {k: statistics.median(c for _, c in v) for k, v in runs.items() if v}
    print(f"median: plain OpenCV process {med['plain']:.3f} s (decode + detectBoard per plate + solvePnP); "
          f"chaincal run process {med['cli']:.3f} s (whole calibration with the joint adjustment, "
          f"{shots} shots); ratio {med['cli'] / med['plain']:.2f} (cpu {cpu['cli'] / cpu['plain']:.2f})")
    if svc:
        print(f"service path (upload -> result): first {runs['service'][0][0]:.3f} s, median "
              f"{med['service']:.3f} s; ratio to plain {med['service'] / med['plain']:.2f}")
    print(f"load average after: {load()}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--scene", default="A")
    ap.add_argument("--shots", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the alternating process timing")
    ap.add_argument("--no-service", action="store_true", help="leave out the service path")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bundle"
        t0 = time.perf_counter()
        simulate_scene(args.scene, args.seed, out, scale=args.scale, shots=args.shots)
        print(f"simulate Scene {args.scene} at scale {args.scale}: {time.perf_counter() - t0:.2f} s "
              f"(load average {load()})")
        stages(out)
        processes(out, Path(tmp), args.rounds, not args.no_service, args.shots)


if __name__ == "__main__":
    main()
