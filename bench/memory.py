"""Memory benchmark (not a test): the server's peak resident memory while hostile inputs that
pass every limit arrive eight at a time.

Run: ``.venv/bin/python bench/memory.py`` (a few minutes on 2 cores). It starts ``chaincal serve``
on a free loopback port with a temporary SQLite data directory (open single-user mode) and sends,
each case eight times at once, then all cases mixed eight at once:

* ``bmp-bundle``: a 1.9 MB bundle zip with ten 8000 x 8000 BMP members (192 MB each, under the
  200 MB member limit), its cameras 8000 x 8000 so that the import is accepted (201);
* ``trns-png``: a 373 KB 16-bit RGB PNG with a ``tRNS`` chunk (4 channels, 800 MB decoded: 413);
* ``rgba-png``: a 389 KB 10 000 x 10 000 8-bit RGBA PNG (400 MB decoded, at the limit: 201);
* ``progressive-jpeg``: a 517-byte progressive JPEG claiming 10 000 x 10 000 (413);
* ``board``: a printable board of 150 MP (A0-sized at 300 dpi);
* ``json-422``: a 60 MB JSON body that fails validation (its echo is bounded).

Prints per case the status codes and seconds, and after each phase the server's peak resident
memory (VmHWM) — the figure to hold is under 1 GB. Exits 1 when a request got a 5xx.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import struct
import sys
import tempfile
import time
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from support.bombs import png_chunk, zero_png  # noqa: E402
from support.service import Server, simulated  # noqa: E402

GB = 1024**3


def peak_rss(srv: Server) -> int:
    for line in open(f"/proc/{srv.proc.pid}/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return 0


def bmp_member(w: int, h: int) -> tuple[bytes, int, int]:
    """A black 24-bit BMP of w x h, raw-deflated in 1 MB steps: (deflated, CRC-32, size)."""
    row = w * 3
    assert row % 4 == 0
    size = 54 + row * h
    head = (b"BM" + struct.pack("<IHHI", size, 0, 0, 54)
            + struct.pack("<IiiHHIIiiII", 40, w, h, 1, 24, 0, row * h, 2835, 2835, 0, 0))
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    out, crc = [c.compress(head)], zlib.crc32(head)
    block = b"\x00" * (row * 40)
    for _ in range(h // 40):
        out.append(c.compress(block))
        crc = zlib.crc32(block, crc)
    out.append(c.flush())
    return b"".join(out), crc & 0xFFFFFFFF, size


def zip_of(members: dict[str, tuple[bytes, int, int]]) -> bytes:
    """A zip of already deflated members ``{name: (deflated, crc, size)}``."""
    out, central = bytearray(), bytearray()
    for name, (data, crc, size) in members.items():
        fn = name.encode()
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0, crc, len(data), size,
                               len(fn), 0, 0, 0, 0, 0, len(out)) + fn
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0, crc, len(data), size, len(fn), 0) + fn + data
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), len(out), 0)
    return bytes(out + central + end)


def bmp_bundle(n: int = 10, side: int = 8000) -> bytes:
    """The simulated session with its images replaced by ``n`` black ``side`` x ``side`` BMPs."""
    doc = json.loads((simulated() / "session.json").read_text())
    for cam in doc["cameras"].values():
        cam["width"] = cam["height"] = side
    while len(doc["chain"]) + len(doc["captures"]) < n:  # more captures (the import does not detect)
        doc["captures"].append(dict(doc["captures"][len(doc["captures"]) % 3]))
    names = []
    for part in ("chain", "captures"):
        for k, item in enumerate(doc[part]):
            item["image"] = f"{part}/{k:02d}.bmp"
            names.append(item["image"])
    member = bmp_member(side, side)
    members = {"session.json": _deflated(json.dumps(doc).encode())}
    for name in names:
        members[name] = member
    return zip_of(members)


def _deflated(data: bytes) -> tuple[bytes, int, int]:
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    return c.compress(data) + c.flush(), zlib.crc32(data) & 0xFFFFFFFF, len(data)


def trns_png(w: int, h: int) -> bytes:
    plain = zero_png(w, h, depth=16, colour=2)
    i = plain.index(b"IDAT") - 4
    return plain[:i] + png_chunk(b"tRNS", b"\x00\x01" * 3) + plain[i:]


def progressive_jpeg(w: int, h: int) -> bytes:
    import cv2
    import numpy as np

    d = bytearray(cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1])
    i = d.find(b"\xff\xc2")
    d[i + 5:i + 9] = struct.pack(">HH", h, w)
    return bytes(d)


def cases() -> dict[str, callable]:
    bundle = bmp_bundle()
    trns, rgba, jpeg = trns_png(10000, 10000), zero_png(10000, 10000, colour=6), progressive_jpeg(10000, 10000)
    junk = json.dumps({"name": "r", "reflector_rcs": list(range(6_000_000))}).encode()
    print(f"inputs: bmp-bundle {len(bundle) / 1e6:.2f} MB zip, trns-png {len(trns) / 1e3:.0f} KB, "
          f"rgba-png {len(rgba) / 1e3:.0f} KB, progressive-jpeg {len(jpeg)} bytes, json-422 "
          f"{len(junk) / 1e6:.0f} MB", flush=True)

    def upload(name, data):
        return lambda c: c.post("/api/images", files={"file": (name, data)})

    return {
        "bmp-bundle": lambda c: c.post("/api/bundles", files={"file": ("bmp.zip", bundle, "application/zip")}),
        "trns-png": upload("trns.png", trns),
        "rgba-png": upload("rgba.png", rgba),
        "progressive-jpeg": upload("prog.jpg", jpeg),
        "board": lambda c: c.get("/api/boards.png", params={
            "squares_x": 28, "squares_y": 40, "square_mm": 29.5, "marker_mm": 22, "dictionary": "DICT_5X5_1000",
            "dpi": 300, "margin_mm": 0}),
        "json-422": lambda c: c.post("/api/robots", content=junk, headers={"Content-Type": "application/json"}),
    }


def run(srv: Server, label: str, jobs: list[tuple[str, callable]]) -> bool:
    t0 = time.monotonic()

    def one(job):
        name, fn = job
        s = time.monotonic()
        with httpx.Client(base_url=srv.url, timeout=900) as c:
            r = fn(c)
        return name, r.status_code, time.monotonic() - s, r.text[:200] if r.status_code >= 500 else ""

    with ThreadPoolExecutor(8) as ex:
        results = list(ex.map(one, jobs))
    by: dict[str, list] = {}
    for name, code, secs, text in results:
        by.setdefault(name, []).append((code, secs, text))
    for name, rs in by.items():
        codes = sorted({c for c, _, _ in rs})
        print(f"  {label:8s} {name:17s} x{len(rs)}: status {codes}, {max(s for _, s, _ in rs):6.1f} s"
              + "".join(f"\n    {t}" for _, _, t in rs if t), flush=True)
    print(f"  {label:8s} took {time.monotonic() - t0:.1f} s; server peak so far {peak_rss(srv) / GB:.2f} GB",
          flush=True)
    return all(c < 500 for _, c, _, _ in results)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="cases to run (default all)")
    ap.add_argument("--keep", action="store_true", help="keep the data directory")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="chaincal-memory-"))
    all_cases = cases()
    chosen = {k: v for k, v in all_cases.items() if not args.only or k in args.only}
    srv = Server(tmp / "data").start()
    ok = True
    try:
        print(f"server up: peak {peak_rss(srv) / GB:.2f} GB before any request", flush=True)
        for name, fn in chosen.items():
            ok &= run(srv, "8x", [(name, fn)] * 8)
        mix = [(n, chosen[n]) for n in (list(chosen) * 8)[:8]]
        ok &= run(srv, "mixed", mix)
        peak = peak_rss(srv)
    finally:
        srv.stop()
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"memory: server peak {peak / GB:.2f} GB ({peak / 1e6:.0f} MB) over all phases "
          f"({'under' if peak < GB else 'OVER'} 1 GB); 5xx: {'none' if ok else 'some'}")
    return 0 if ok and peak < GB else 1


if __name__ == "__main__":
    sys.exit(main())
