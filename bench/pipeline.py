"""Benchmark (not a test): ``chaincal run`` as a whole process against plain OpenCV.

Whole processes, timed from outside and alternating (``--rounds`` rounds, each of):

1. **plain OpenCV** (the baseline): ``bench/plain_opencv.py``, what a hand-written script does:
   decode every image, ``CharucoDetector.detectBoard`` for each plate the image is meant to show
   (2 per chain image, 1 per capture), ``solvePnP``;
2. **plain OpenCV, all plates** (the earlier baseline, for reference): ``detectBoard`` for every
   plate of the bundle on every image (``bench/plain_opencv.py --all-plates``);
3. **chaincal run**: the whole calibration with the joint adjustment, the result written;
4. **service** (unless ``--no-service``): upload -> result on a ``chaincal serve`` started once
   beforehand (not timed): ``POST /api/bundles`` (zip, images checked and decoded),
   ``POST /api/sessions/{id}/run``, the job, ``GET /api/sessions/{id}/result``. Its first round
   detects; later rounds import the same images (deduplicated) and the job reuses their stored
   detections. Each round also times the upload of a fresh copy of the capture (one pixel
   changed) and its 1600 px preview (``POST /api/images`` + ``GET /api/images/{id}/preview``).

Printed: ``chaincal --help`` beside a bare ``python -c pass`` (median of 5); then wall and CPU
seconds (user + system) of every process and round, the medians, the ratios of ``chaincal run``
to both baselines, and the load average before and after (the wall ratio is the target on an
otherwise idle machine; under load, when no core is idle, it approaches the CPU ratio).
``--stages`` adds the per-image decode / detect / pose seconds in this process.

    .venv/bin/python bench/pipeline.py [--scale 1.0] [--scene A] [--shots 30] [--rounds 3]
                                       [--all-plates-rounds N] [--bundle DIR] [--no-service]
                                       [--stages]

``--bundle DIR`` times an existing bundle folder instead of simulating one (the simulation of a
full-resolution bundle takes 10-20 s).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def describe(folder: Path) -> str:
    """The images of a bundle, their size and the plates each is meant to show."""
    import cv2  # deferred: this process imports OpenCV only for what it prints

    doc = json.loads((folder / "session.json").read_text())
    items = [(c["image"], c["plates"]) for c in doc["chain"]] + [(c["image"], [c["plate"]]) for c in doc["captures"]]
    parts = []
    for name, plates in items:
        h, w = cv2.imread(str(folder / name), cv2.IMREAD_UNCHANGED).shape[:2]
        parts.append(f"{name} {w * h / 1e6:.1f} Mpx ({', '.join(plates)})")
    return f"{len(items)} images, {len(doc['plates'])} plates: " + "; ".join(parts)


def stages(out: Path) -> None:
    """Per-image decode / detect / pose seconds in this process, next to plain detectBoard."""
    import cv2  # deferred: only with --stages
    import numpy as np  # deferred: only with --stages

    from chaincal.bundle import load_bundle  # deferred: only with --stages
    from chaincal.targets import detect_plates, estimate_pose, make_board, to_gray8  # deferred: as above

    b = load_bundle(out).bundle
    plates = dict(b.plates)
    items = [(c.image, c.camera, list(c.plates)) for c in b.chain] + \
            [(c.image, c.camera, [c.plate]) for c in b.captures]
    print(f"\nper image, in this process (one thread): decode, chaincal's detection (one marker pass for "
          f"every plate), pose, and plain detectBoard for the plates the image shows")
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
        for p in wanted:  # plain OpenCV: one detector per plate, each detecting markers itself
            cv2.aruco.CharucoDetector(make_board(plates[p])).detectBoard(gray)
        tplain = time.perf_counter() - t
        for k, v in (("decode", td), ("detect", tdet), ("pose", tp), ("plain", tplain)):
            tot[k] += v
        print(f"{name:<16} {img.shape[0] * img.shape[1] / 1e6:5.1f} {td:9.3f} {tdet:9.3f} {tp:8.3f} {tplain:20.3f}")
    print(f"{'total':<16} {'':>5} {tot['decode']:9.3f} {tot['detect']:9.3f} {tot['pose']:8.3f} {tot['plain']:20.3f}")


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
        from support.service import Server, zip_folder  # deferred: only with the service path

        self.folder = folder
        self.zip = zip_folder(folder)
        self.srv = Server(tmp / "data", args=["--workers", "1"]).start()
        self.client = self.srv.client(timeout=600)
        self.rounds = 0

    def __call__(self) -> tuple[float, float]:
        """Wall seconds of upload -> result and the server's CPU seconds meanwhile."""
        import psutil  # deferred: only with the service path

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

    def upload_preview(self) -> tuple[float, str]:
        """Seconds of uploading a fresh copy of the bundle's capture and getting its 1600 px preview."""
        import cv2  # deferred: only with the service path

        name = json.loads((self.folder / "session.json").read_text())["captures"][0]["image"]
        img = cv2.imread(str(self.folder / name), cv2.IMREAD_UNCHANGED)
        self.rounds += 1
        img.reshape(-1)[0] ^= (self.rounds & 0xFF) or 1  # new bytes: no deduplication, no cached pixels
        data = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])[1].tobytes()
        t = time.perf_counter()
        r = self.client.post("/api/images", files={"file": ("capture.png", data, "image/png")})
        assert r.status_code == 201, r.text
        p = self.client.get(f"/api/images/{r.json()['id']}/preview", params={"max": 1600})
        assert p.status_code == 200 and p.content[:2] == b"\xff\xd8", p.text[:200]
        return time.perf_counter() - t, f"{img.shape[1] * img.shape[0] / 1e6:.1f} Mpx, {len(data) / 1e6:.1f} MB"

    def close(self):
        self.client.close()
        self.srv.stop()


def startup(n: int = 5) -> None:
    """``chaincal --help`` (imports no numpy, OpenCV, scipy or pydantic) next to a bare Python."""
    chaincal = Path(sys.executable).parent / "chaincal"
    cli = [str(chaincal)] if chaincal.exists() else [sys.executable, "-m", "chaincal.cli"]
    runs = {"help": [], "bare": []}
    for _ in range(n):
        runs["help"].append(timed(cli + ["--help"]))
        runs["bare"].append(timed([sys.executable, "-c", "pass"]))
    med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for k, v in runs.items()}
    print(f"start-up, median of {n}: chaincal --help {med['help'][0]:.3f} s (cpu {med['help'][1]:.3f}); "
          f"python -c pass {med['bare'][0]:.3f} s (cpu {med['bare'][1]:.3f}) (load average {load()})")


def processes(out: Path, tmp: Path, rounds: int, service: bool, all_rounds: int | None = None) -> None:
    chaincal = Path(sys.executable).parent / "chaincal"
    cli = [str(chaincal)] if chaincal.exists() else [sys.executable, "-m", "chaincal.cli"]
    plain = [sys.executable, str(ROOT / "bench" / "plain_opencv.py"), str(out)]
    cmds = {"plain": plain, "all": plain + ["--all-plates"],
            "cli": cli + ["run", str(out), "--out", str(tmp / "r.json"), "--quiet"]}
    shots = len((json.loads((out / "session.json").read_text()).get("evaluation") or {}).get("shots") or [])
    runs: dict[str, list[tuple[float, float]]] = {"plain": [], "all": [], "cli": [], "service": []}
    previews: list[float] = []
    svc = ServicePath(tmp, out) if service else None
    heads = {"plain": "plain OpenCV", "all": "plain, all plates", "cli": "chaincal run", "service": "service"}
    keys = ["plain", "all", "cli"] + (["service"] if svc else [])
    all_rounds = rounds if all_rounds is None else max(1, min(all_rounds, rounds))
    try:
        print(f"\nwhole processes, alternating, {rounds} rounds (load average before: {load()}; {cores()} cores)")
        print("wall s (cpu s: user + system of the process; for the service, of the server)")
        print(f"{'round':>5} " + " ".join(f"{heads[k]:>18}" for k in keys)
              + (f" {'upload+preview s':>17}" if svc else ""))
        for k in range(rounds):
            for key in ("plain", "all", "cli"):
                if key != "all" or k < all_rounds:
                    runs[key].append(timed(cmds[key]))
            if svc:
                runs["service"].append(svc())
                previews.append(svc.upload_preview()[0])
            cells = [f"{runs[key][k][0]:8.3f} ({runs[key][k][1]:6.3f})" if k < len(runs[key]) else "-"
                     for key in keys]
            print(f"{k + 1:>5} " + " ".join(f"{x:>18}" for x in cells)
                  + (f" {previews[-1]:17.3f}" if svc else ""))
    finally:
        if svc:
            svc.close()
    med = {k: statistics.median(w for w, _ in v) for k, v in runs.items() if v}
    cpu = {k: statistics.median(c for _, c in v) for k, v in runs.items() if v}
    print(f"median wall (cpu): plain OpenCV {med['plain']:.3f} s ({cpu['plain']:.3f}), decode + detectBoard "
          f"for the plates each image shows + solvePnP; plain, all plates {med['all']:.3f} s ({cpu['all']:.3f}"
          f"{'' if all_rounds == rounds else f', {all_rounds} round(s)'}); "
          f"chaincal run {med['cli']:.3f} s ({cpu['cli']:.3f}), the whole calibration with the joint "
          f"adjustment, {shots} shots")
    print(f"RATIO chaincal run / plain OpenCV: {med['cli'] / med['plain']:.2f} (cpu {cpu['cli'] / cpu['plain']:.2f})"
          f"   [reference: / plain, all plates: {med['cli'] / med['all']:.2f} (cpu {cpu['cli'] / cpu['all']:.2f})]")
    if svc:
        print(f"service path (upload -> result): first {runs['service'][0][0]:.3f} s, median "
              f"{med['service']:.3f} s; ratio to plain OpenCV {med['service'] / med['plain']:.2f}")
        print(f"upload + 1600 px preview of a fresh copy of the capture: median {statistics.median(previews):.3f} s "
              f"(max {max(previews):.3f} s)")
    print(f"load average after: {load()}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--scene", default="A")
    ap.add_argument("--shots", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the alternating process timing")
    ap.add_argument("--bundle", help="time this bundle folder (no simulation)")
    ap.add_argument("--all-plates-rounds", type=int, default=None, metavar="N",
                    help="time the all-plates reference in the first N rounds only (default: every round)")
    ap.add_argument("--no-service", action="store_true", help="leave out the service path")
    ap.add_argument("--stages", action="store_true", help="also the per-image stages in this process")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.bundle:
            out = Path(args.bundle)
            print(f"bundle {out} (given)")
        else:
            from chaincal.simulate import simulate_scene  # deferred: not with --bundle

            out = Path(tmp) / "bundle"
            t0 = time.perf_counter()
            simulate_scene(args.scene, args.seed, out, scale=args.scale, shots=args.shots)
            print(f"bundle: Scene {args.scene}, seed {args.seed}, scale {args.scale}, {args.shots} shots, "
                  f"simulated in {time.perf_counter() - t0:.2f} s (load average {load()})")
        print(describe(out))
        startup()
        if args.stages:
            stages(out)
        processes(out, Path(tmp), args.rounds, not args.no_service, args.all_plates_rounds)


if __name__ == "__main__":
    main()
