"""Benchmark (not a test): the next-best-view guidance on rendered scenes.

``--timing``: on a computed Scene B session with 10 images (2 images per link, 4 captures, and
3 evaluation shots so that shot candidates are generated too): the wall time of ``GET
/api/sessions/{id}/next-best`` through a real service (``python -m chaincal.service serve``; the
bundle imported and run there; each request with another ``limit`` so that none is answered from
the service's cache; with the CPU seconds the service process spent on it), and the seconds of :func:`chaincal.guidance.next_best` (the core) in this
process, first call and median of ``--repeat`` more, with the load average.

    .venv/bin/python bench/guidance.py --timing [--scale 0.4] [--repeat 3]

``--follow`` (default): from 1 image per link and 1 capture, render (``chaincal simulate --into
--add``'s :func:`chaincal.simulate.addview.add_view`) and compute again, until every one of
``--targets`` (default 1.0 mm / 0.05 deg, 4.0 mm / 0.12 deg, 3.0 mm / 0.1 deg) is reached or
``--max-steps`` images are added:
* guided: each time the top suggestion;
* fixed protocol: another image per link from the other side (the guidance's 45 deg view to the
  right, else left, else 25 deg), then more captures 200 mm left, right, forward, back of the
  first and turned 10 deg.
It prints the sigma after each step and, per target, the images each needed.

    .venv/bin/python bench/guidance.py [--scenes A B] [--scale 0.4] [--max-steps 8] [--targets 1.0/0.05 3.0/0.1]

``--detect-all``: every candidate offered at the start is rendered (without adding it) and its
plates detected as the pipeline detects them; prints per kind the number offered and the
smallest fraction of a plate's corners found.

    .venv/bin/python bench/guidance.py --detect-all [--scenes A B] [--scale 0.4]
"""
from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from chaincal.bundle import load_bundle
from chaincal.guidance import DEFAULT_TARGET, next_best
from chaincal.pipeline import run_pipeline
from chaincal.simulate import simulate_scene
from chaincal.simulate.addview import add_view, render_suggested
from chaincal.targets import detect_plates

SEEDS = {"A": 1, "B": 2}
FIXED_CAPTURES = [(-200.0, 0.0, 0.0), (200.0, 0.0, 0.0), (0.0, 200.0, 0.0), (0.0, -200.0, 0.0),
                  (-200.0, 0.0, 10.0), (200.0, 0.0, -10.0), (-400.0, 0.0, 0.0), (400.0, 0.0, 0.0)]


def _compute(folder: Path):
    lb = load_bundle(folder)
    res = run_pipeline(lb.bundle, lb.images)
    sg = res["adjusted"]["sigmas"]["H_ccs_rcs"]
    return lb.bundle, res, float(np.linalg.norm(sg["translation_mm"])), float(np.linalg.norm(sg["rotation_deg"]))


def _reached(t, r, target=(DEFAULT_TARGET["translation_mm"], DEFAULT_TARGET["rotation_deg"])) -> bool:
    return t <= target[0] and r <= target[1]


def _fixed_pick(nb: dict, step: int, links: list[str]) -> dict | None:
    """The fixed protocol's view number ``step`` from the offered candidates (all of them)."""
    cands = nb["all"]
    if step < len(links):
        link = links[step]
        for view, turn in (("right", "45°"), ("left", "45°"), ("right", "25°"), ("left", "25°")):
            for c in cands:
                if c["kind"] == "chain_image" and c["link"] == link and c["view"] == view and turn in c["instruction"]:
                    return c
        return next((c for c in cands if c["kind"] == "chain_image" and c["link"] == link), None)
    for off in FIXED_CAPTURES[step - len(links):]:
        for c in cands:
            if c["kind"] == "capture" and (c["offset"]["sideways_mm"], c["offset"]["forward_mm"],
                                           c["offset"]["turn_deg"]) == off:
                return c
    return None


def follow(scene: str, scale: float, max_steps: int, tmp: Path, mode: str, targets: list) -> list:
    """The steps ``(n, sigma_t, sigma_r, what)`` until every target is reached or ``max_steps``."""
    folder = tmp / f"{scene}-{mode}"
    shutil.copytree(tmp / f"{scene}-start", folder)
    bundle, res, t, r = _compute(folder)
    links = [f"{l['from']}-{l['to']}" for l in res["calibration_object"]["links"]]
    steps = [(0, t, r, "start")]
    n = 0
    while not all(any(_reached(s[1], s[2], g) for s in steps) for g in targets) and n < max_steps:
        nb = next_best(bundle, res, limit=1000)
        nb["all"] = nb["candidates"]
        pick = nb["candidates"][0] if mode == "guided" else _fixed_pick(nb, n, links)
        if pick is None:
            steps.append((n, t, r, "no candidate left"))
            break
        add_view(folder, pick, seed=100 + n)
        n += 1
        bundle, res, t, r = _compute(folder)
        steps.append((n, t, r, f"{pick['kind']}: {pick['instruction']} (predicted "
                               f"{pick['predicted_sigma']['translation_mm']:.3f} mm, "
                               f"{pick['predicted_sigma']['rotation_deg']:.4f} deg)"))
    return steps


def _zip(folder: Path) -> bytes:
    """The bundle folder zipped: session.json and the images it names."""
    buf = io.BytesIO()
    names = ["session.json", *load_bundle(folder).bundle.image_names()]
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for n in names:
            zf.write(folder / n, n)
    return buf.getvalue()


def _cpu_seconds(pid: int) -> float:
    """CPU seconds (user + system) the process ``pid`` has used so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def service_timing(folder: Path, repeat: int, tmp: Path) -> None:
    """Wall time of GET /next-best through a real service on the session of ``folder``."""
    import httpx  # deferred: only the --timing run talks HTTP

    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    data = tmp / "service-data"
    data.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("CHAINCAL_DATABASE_URL", "CHAINCAL_DATA_DIR")}
    env["CHAINCAL_POLL_SECONDS"] = "0.1"  # SQLite in the data directory; the in-process worker polls often
    proc = subprocess.Popen([sys.executable, "-m", "chaincal.service", "serve", "--host", "127.0.0.1", "--port",
                             str(port), "--data", str(data), "--log-level", "warning"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        base = f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=base, timeout=300) as c:
            for _ in range(600):
                try:
                    if c.get("/api/health").status_code < 500:
                        break
                except httpx.TransportError:
                    time.sleep(0.2)
            r = c.post("/api/bundles", files={"file": ("bundle.zip", _zip(folder), "application/zip")})
            r.raise_for_status()
            sid = r.json()["session_id"]
            job = c.post(f"/api/sessions/{sid}/run").json()["job_id"]
            while (j := c.get(f"/api/jobs/{job}").json())["state"] not in ("succeeded", "failed"):
                time.sleep(0.2)
            assert j["state"] == "succeeded", j
            walls, cpus = [], []
            for k in range(repeat + 1):  # another limit each time: not from the service's cache
                t0, c0 = time.perf_counter(), _cpu_seconds(proc.pid)
                r = c.get(f"/api/sessions/{sid}/next-best", params={"limit": 10 + k})
                walls.append(time.perf_counter() - t0)
                cpus.append(_cpu_seconds(proc.pid) - c0)
                r.raise_for_status()
            kinds = sorted({c["kind"] for c in r.json()["candidates"]})
            t0 = time.perf_counter()
            c.get(f"/api/sessions/{sid}/next-best", params={"limit": 10})
            cached = time.perf_counter() - t0
    finally:
        proc.terminate()
        proc.wait(30)
    print(f"GET /api/sessions/{{id}}/next-best through the service: first {walls[0]:.2f} s (service cpu "
          f"{cpus[0]:.2f} s), median of {repeat} more {statistics.median(walls[1:]):.2f} s (cpu "
          f"{statistics.median(cpus[1:]):.2f} s), cached {cached:.3f} s ({r.json()['n_offered']} candidates: "
          f"{', '.join(kinds)}; load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores)")


def timing(scale: float, repeat: int, tmp: Path) -> None:
    folder = tmp / "B-10"
    simulate_scene("B", 2, folder, scale=scale, captures=4, images_per_link=2, shots=3)
    service_timing(folder, repeat, tmp)
    bundle, res, t, r = _compute(folder)
    n_img = len(bundle.chain) + len(bundle.captures)
    t0, c0 = time.perf_counter(), time.process_time()
    nb = next_best(bundle, res)
    first, first_cpu = time.perf_counter() - t0, time.process_time() - c0
    times, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        next_best(bundle, res)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    print(f"core: Scene B, {n_img} images ({len(bundle.chain)} chain, {len(bundle.captures)} captures, "
          f"{len(bundle.evaluation.shots)} shots), scale {scale}: "
          f"{nb['n_offered']} candidates; next_best first call {first:.2f} s (cpu {first_cpu:.2f} s), median of "
          f"{repeat} {statistics.median(times):.2f} s (cpu {statistics.median(cpus):.2f} s; load average "
          f"{os.getloadavg()[0]:.2f}, {os.cpu_count()} cores)")


def detect_all(scene: str, tmp: Path) -> None:
    folder = tmp / f"{scene}-start"
    bundle, res, t, r = _compute(folder)
    nb = next_best(bundle, res, limit=1000)
    worst: dict[str, tuple[float, str]] = {}
    counts: dict[str, int] = {}
    for k, c in enumerate(nb["candidates"]):
        img, _, plates = render_suggested(folder, c, seed=k)  # raises if the simulator would not see it
        det = detect_plates(img, {p: bundle.plates[p] for p in plates})
        frac = min([(len(det[p].ids) if p in det else 0) / len(bundle.plates[p].corners_mm()) for p in plates]
                   or [1.0])  # a shot shows no plate: its reference point is in the image
        counts[c["kind"]] = counts.get(c["kind"], 0) + 1
        if frac < worst.get(c["kind"], (2.0, ""))[0]:
            worst[c["kind"]] = (frac, c["instruction"])
    for kind, n in counts.items():
        f, what = worst[kind]
        print(f"Scene {scene} seed {SEEDS[scene]}: {n} {kind} candidates rendered; smallest fraction of a plate's "
              f"corners detected {100 * f:.0f} % ({what})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["A", "B"])
    ap.add_argument("--scale", type=float, default=0.4)
    ap.add_argument("--max-steps", type=int, default=8)
    ap.add_argument("--targets", nargs="+", default=["1.0/0.05", "4.0/0.12", "3.0/0.1"],
                    help="targets MM/DEG the follow run counts the images for (it runs until all are reached)")
    ap.add_argument("--timing", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--detect-all", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if a.timing:
            timing(a.scale, a.repeat, tmp)
            return
        for scene in a.scenes:
            simulate_scene(scene, SEEDS[scene], tmp / f"{scene}-start", scale=a.scale, captures=1, images_per_link=1)
            if a.detect_all:
                detect_all(scene, tmp)
                continue
            targets = [tuple(float(v) for v in g.split("/")) for g in a.targets]
            runs = {}
            for mode in ("guided", "fixed"):
                runs[mode] = steps = follow(scene, a.scale, a.max_steps, tmp, mode, targets)
                print(f"Scene {scene} seed {SEEDS[scene]}, {mode}:")
                for k, t, r, what in steps:
                    print(f"  {k}: {t:.3f} mm {r:.4f} deg  {what}")
            fmt = lambda n: f"{n} images" if n is not None else f"not reached in {a.max_steps}"  # noqa: E731
            for g in targets:
                first = {m: next((k for k, t, r, _ in st if _reached(t, r, g)), None) for m, st in runs.items()}
                print(f"Scene {scene}: target {g[0]} mm / {g[1]} deg reached with guided {fmt(first['guided'])}, "
                      f"fixed protocol {fmt(first['fixed'])}")
                print(json.dumps({"scene": scene, "target": g, **first}))


if __name__ == "__main__":
    main()
