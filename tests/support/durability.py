"""Durability helpers: noise images, threads hammering a server, a small tmpfs."""

from __future__ import annotations

import contextlib
import subprocess
import threading
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

from support.service import Server


def noise_png(seed: int, w: int = 480, h: int = 360) -> bytes:
    rng = np.random.default_rng(seed)
    return cv2.imencode(".png", rng.integers(0, 256, (h, w), np.uint8), [cv2.IMWRITE_PNG_COMPRESSION, 1])[1].tobytes()


def hammer(srv: Server, n_threads: int, make_request, acks: list, stop: threading.Event) -> list[threading.Thread]:
    """Threads sending requests until ``stop`` or the server dies; ``make_request(c, k)`` returns
    an acknowledgement to keep (or None)."""
    lock = threading.Lock()
    counter = iter(range(10**9))

    def run():
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            while not stop.is_set():
                with lock:
                    k = next(counter)
                try:
                    ack = make_request(c, k)
                except httpx.HTTPError:
                    return  # the server was killed
                if ack is not None:
                    with lock:
                        acks.append(ack)

    threads = [threading.Thread(target=run, daemon=True) for _ in range(n_threads)]
    for t in threads:
        t.start()
    return threads


@contextlib.contextmanager
def tmpfs(path: Path, size_mb: int):
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()})")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)
