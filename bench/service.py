"""Benchmark of the service (not a test): upload throughput, upload-to-detection latency, and the
server's peak memory during a full-resolution session run.

Run: ``.venv/bin/python bench/service.py`` (about a minute). It starts ``chaincal serve`` on a free
loopback port with a temporary data directory and prints:

* upload throughput (MB/s) of a 25 MB PNG through ``POST /api/images`` (new and deduplicated);
* time from the start of a chain-image / capture upload to the answer listing the plates found
  (``POST /api/images`` + ``POST /api/sessions/{id}/chain`` or ``/captures``), full resolution;
* peak resident memory of the server process while it runs a full-resolution session (the
  server is restarted first so earlier uploads do not count), and the job's wall time.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from support.service import Server, wait_job, zip_folder  # noqa: E402


def rss_kb(pid: int, key: str = "VmRSS") -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0


def noise_png(mb: float = 25.0, seed: int = 0) -> bytes:
    """A PNG of about ``mb`` megabytes (grey noise at the robot camera's 5328 px width)."""
    rng = np.random.default_rng(seed)
    w = 5328
    h = int(mb * 1e6 / w)
    img = rng.integers(0, 256, (h, w), dtype=np.uint8)
    return cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 0])[1].tobytes()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="image scale of the simulated session")
    ap.add_argument("--captures", type=int, default=3)
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory")
    args = ap.parse_args()

    from chaincal.simulate import simulate_scene

    tmp = Path(tempfile.mkdtemp(prefix="chaincal-bench-service-"))
    srv = Server(tmp / "data", args=["--workers", "1"])
    try:
        print(f"simulating Scene A at scale {args.scale} ...", flush=True)
        t = time.perf_counter()
        folder = tmp / "sceneA"
        simulate_scene("A", 2, folder, scale=args.scale, captures=args.captures, shots=0)
        print(f"  {time.perf_counter() - t:.1f} s", flush=True)
        doc = json.loads((folder / "session.json").read_text())
        srv.start()
        with srv.client(timeout=600) as c:
            # 1. upload throughput
            png = noise_png(25.0)
            mb = len(png) / 1e6
            t = time.perf_counter()
            r = c.post("/api/images", files={"file": ("noise.png", png, "image/png")})
            dt_new = time.perf_counter() - t
            assert r.status_code == 201, r.text
            t = time.perf_counter()
            r = c.post("/api/images", files={"file": ("noise.png", png, "image/png")})
            dt_dup = time.perf_counter() - t
            assert r.json()["deduplicated"]
            print(f"upload of a {mb:.1f} MB PNG: {mb / dt_new:.1f} MB/s new ({dt_new:.2f} s), "
                  f"{mb / dt_dup:.1f} MB/s deduplicated ({dt_dup:.2f} s)")

            # 2. upload -> detected plates, step by step
            r = c.post("/api/sessions", json={"name": "bench", "robot": {"reflector_rcs": doc["robot"]["reflector_rcs"]},
                                              "cameras": doc["cameras"], "plates": doc["plates"],
                                              "reference_plate": doc["reference_plate"]})
            sid = r.json()["id"]
            for link in doc["chain"]:
                data = (folder / link["image"]).read_bytes()
                t = time.perf_counter()
                img = c.post("/api/images", files={"file": ("c.png", data)}).json()
                t_up = time.perf_counter() - t
                r = c.post(f"/api/sessions/{sid}/chain", json={"image_id": img["id"], "camera": link["camera"],
                                                               "plates": link["plates"]})
                t_all = time.perf_counter() - t
                det = r.json()["detection"]
                corners = ", ".join(f"{d['plate']} {d['n_corners']} corners {d['rms_px']:.3f} px"
                                    for d in det["detections"])
                print(f"chain image {link['image']} ({len(data) / 1e6:.1f} MB, {img['width']}x{img['height']}): "
                      f"upload {t_up:.2f} s, upload -> plates found {t_all:.2f} s [{corners}]")
            cap = doc["captures"][0]
            data = (folder / cap["image"]).read_bytes()
            t = time.perf_counter()
            img = c.post("/api/images", files={"file": ("r.png", data)}).json()
            r = c.post(f"/api/sessions/{sid}/captures", json={"image_id": img["id"], "camera": cap["camera"],
                                                              "plate": cap["plate"], "robot_pose": cap["robot_pose"]})
            print(f"robot capture {cap['image']} ({len(data) / 1e6:.1f} MB): upload -> plates found "
                  f"{time.perf_counter() - t:.2f} s (found {r.json()['detection']['found']})")

            # bundle import of the whole session
            z = zip_folder(folder)
            t = time.perf_counter()
            r = c.post("/api/bundles", files={"file": ("b.zip", z, "application/zip")})
            dt = time.perf_counter() - t
            bundle_sid = r.json()["session_id"]
            print(f"bundle import ({len(z) / 1e6:.1f} MB zip, {r.json()['images']} images): {dt:.2f} s, "
                  f"{len(z) / 1e6 / dt:.1f} MB/s")

        # 3. peak memory during a run, on a fresh server process
        srv.stop()
        srv.start()
        pid = srv.proc.pid
        base = rss_kb(pid)
        peak = [base]
        stop = threading.Event()

        def sample():
            while not stop.is_set():
                try:
                    peak[0] = max(peak[0], rss_kb(pid))
                except OSError:
                    return
                time.sleep(0.02)

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        with srv.client(timeout=600) as c:
            t = time.perf_counter()
            job = c.post(f"/api/sessions/{bundle_sid}/run").json()
            j = wait_job(c, job["job_id"], timeout=600)
            dt = time.perf_counter() - t
        stop.set()
        th.join()
        hwm = rss_kb(pid, "VmHWM")
        w, h = doc["cameras"]["robot"]["width"], doc["cameras"]["robot"]["height"]
        n_img = len(doc["chain"]) + len(doc["captures"])
        print(f"session run ({n_img} images, robot camera {w}x{h}): job {j['state']} in {dt:.2f} s; "
              f"server RSS {base / 1024:.0f} MB idle, peak {peak[0] / 1024:.0f} MB during the run "
              f"(VmHWM {hwm / 1024:.0f} MB)")
    finally:
        srv.stop()
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
