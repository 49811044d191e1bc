"""Load benchmark (not a test): eight clients at once, each uploading full-resolution (25 MB)
images and following job events, for a set duration; no failed request, no lost upload.

Run: ``.venv/bin/python bench/load.py`` (5 minutes) or ``--seconds 20`` for CI. It starts
``chaincal serve`` on a free loopback port with a temporary data directory (loopback only), on a
SQLite store or, with ``--store postgres``, on a fresh database of the PostgreSQL server at
``--pg-url`` (default: the test cluster of ``scripts/pg.sh``, which must be running), and each
client, in a loop bounded by the duration:

* uploads a new 25 MB PNG (``POST /api/images``; each upload has distinct bytes), reads its
  metadata and a tablet preview;
* every third round queues a run of its own (small, simulated) session and follows
  ``GET /api/jobs/{id}/events`` until ``done``.

At the end every acknowledged upload is fetched again and its SHA-256 compared. Prints requests
per second and p50/p95/p99 latency per call type, the server's peak resident memory, and exits 1
if any request failed or any upload was lost.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import struct
import sys
import tempfile
import threading
import time
import zlib
from collections import defaultdict
from pathlib import Path

import httpx
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

import support.service as support  # noqa: E402
from support.service import Server, simulated, zip_folder  # noqa: E402


def unique_png(base: bytes, n: int) -> bytes:
    """``base`` with a tEXt chunk before IEND: distinct bytes (and SHA-256), same pixels."""
    text = b"chaincal-load\x00" + str(n).encode()
    chunk = struct.pack(">I", len(text)) + b"tEXt" + text + struct.pack(">I", zlib.crc32(b"tEXt" + text) & 0xFFFFFFFF)
    return base[:-12] + chunk + base[-12:]


def pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=300.0, help="duration (default 300)")
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--mb", type=float, default=25.0, help="size of each uploaded PNG [MB]")
    ap.add_argument("--keep", action="store_true", help="keep the temporary data directory")
    ap.add_argument("--store", choices=["sqlite", "postgres"], default="sqlite",
                    help="the store the server uses (default sqlite)")
    ap.add_argument("--pg-url", default=support.PG_ADMIN_URL,
                    help="PostgreSQL URL with the right to create databases (--store postgres)")
    args = ap.parse_args()
    support.STORE = args.store  # the server gets a fresh database of its own (dropped at exit)
    support.PG_ADMIN_URL = args.pg_url

    from service import noise_png  # bench/service.py: grey noise at the robot camera's width

    tmp = Path(tempfile.mkdtemp(prefix="chaincal-bench-load-"))
    base = noise_png(args.mb)
    zipped = zip_folder(simulated("A", 1, 0.25, 1, 3))
    srv = Server(tmp / "data").start()
    proc = psutil.Process(srv.proc.pid)
    lat: dict[str, list[float]] = defaultdict(list)
    failures: list[str] = []
    acks: list[tuple[int, str]] = []
    lock = threading.Lock()
    counter = iter(range(10**9))
    peak = {"rss": 0}
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            try:
                rss = proc.memory_info().rss + sum(c.memory_info().rss for c in proc.children(recursive=True))
                peak["rss"] = max(peak["rss"], rss)
            except psutil.Error:
                pass
            time.sleep(0.2)

    def timed(kind: str, fn, ok=(200, 201, 202)):
        t0 = time.perf_counter()
        try:
            r = fn()
        except httpx.HTTPError as e:
            with lock:
                failures.append(f"{kind}: {type(e).__name__}: {e}")
            return None
        dt = time.perf_counter() - t0
        with lock:
            lat[kind].append(dt)
            if r.status_code not in ok:
                failures.append(f"{kind}: HTTP {r.status_code} {r.text[:200]}")
                return None
        return r

    deadline = time.monotonic() + args.seconds

    def client(k: int):
        with httpx.Client(base_url=srv.url, timeout=300) as c:
            r = timed("POST /api/bundles", lambda: c.post("/api/bundles", files={"file": ("b.zip", zipped)}))
            sid = r.json()["session_id"] if r is not None else None
            rounds = 0
            while time.monotonic() < deadline:
                with lock:
                    n = next(counter)
                data = unique_png(base, n)
                sha = hashlib.sha256(data).hexdigest()
                r = timed("POST /api/images", lambda: c.post("/api/images", files={"file": (f"{n}.png", data)}))
                del data
                if r is not None:
                    iid = r.json()["id"]
                    if r.json()["sha256"] != sha:
                        failures.append(f"upload {n}: answered sha256 differs")
                    with lock:
                        acks.append((iid, sha))
                    timed("GET /api/images/{id}", lambda: c.get(f"/api/images/{iid}"))
                    timed("GET /api/images/{id}/preview", lambda: c.get(f"/api/images/{iid}/preview",
                                                                      params={"max": 1024}))
                rounds += 1
                if sid is not None and rounds % 3 == 1 and time.monotonic() < deadline:
                    r = timed("POST /api/sessions/{id}/run", lambda: c.post(f"/api/sessions/{sid}/run"))
                    if r is not None:
                        job = r.json()["job_id"]
                        t0 = time.perf_counter()
                        done = False
                        try:
                            with c.stream("GET", f"/api/jobs/{job}/events") as ev:
                                for line in ev.iter_lines():
                                    if line.startswith("event: done"):
                                        done = True
                                        break
                        except httpx.HTTPError as e:
                            failures.append(f"events of job {job}: {e}")
                        with lock:
                            lat["GET /api/jobs/{id}/events (to done)"].append(time.perf_counter() - t0)
                        if not done:
                            failures.append(f"events of job {job}: stream ended without done")

    threading.Thread(target=sample, daemon=True).start()
    t_start = time.monotonic()
    threads = [threading.Thread(target=client, args=(k,)) for k in range(args.clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - t_start
    lost = 0
    with httpx.Client(base_url=srv.url, timeout=120) as c:
        for iid, sha in acks:
            r = timed("GET /api/images/{id} (verify)", lambda: c.get(f"/api/images/{iid}"))
            if r is None or r.json().get("sha256") != sha:
                lost += 1
        jobs = c.get("/api/jobs", params={"limit": 1000}).json()
    stop.set()
    srv.stop()

    total = sum(len(v) for k, v in lat.items() if "verify" not in k)
    print(f"load: {args.clients} clients, {elapsed:.0f} s, {args.mb:.0f} MB PNG uploads, loopback, "
          f"store {args.store}")
    print(f"{'call':42s} {'n':>6s} {'req/s':>7s} {'p50 ms':>8s} {'p95 ms':>8s} {'p99 ms':>8s}")
    for kind in sorted(lat):
        xs = lat[kind]
        print(f"{kind:42s} {len(xs):6d} {len(xs) / elapsed:7.2f} {1000 * pct(xs, 50):8.0f} "
              f"{1000 * pct(xs, 95):8.0f} {1000 * pct(xs, 99):8.0f}")
    mb_up = len(acks) * len(base) / 1e6
    print(f"all calls: {total} requests, {total / elapsed:.2f} req/s; uploads {len(acks)} "
          f"({mb_up / elapsed:.1f} MB/s); jobs {sum(j['state'] == 'succeeded' for j in jobs)} succeeded, "
          f"{sum(j['state'] == 'failed' for j in jobs)} failed")
    print(f"server peak memory: {peak['rss'] / 1e6:.0f} MB resident"
          + (" (chaincal only; PostgreSQL's processes not counted)" if args.store == "postgres" else ""))
    print(f"failed requests: {len(failures)}; lost uploads: {lost}")
    for f in failures[:20]:
        print("  " + f)
    if args.keep:
        print(f"data kept in {tmp}")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return 1 if failures or lost or any(j["state"] == "failed" for j in jobs) else 0


if __name__ == "__main__":
    sys.exit(main())
