"""The plain-OpenCV baseline process of ``bench/pipeline.py`` (not a test).

What a hand-written script would do with a bundle, in one process importing only OpenCV and
numpy: decode every image, run ``CharucoDetector(board).detectBoard`` for each plate the image
is meant to show (the two plates of a chain image, the captured plate of a robot capture; each
call detects the image's markers itself) and ``solvePnP`` for it. No registration, no chain, no
result.

``--all-plates``: the earlier, dearer variant that runs ``detectBoard`` for every plate of the
bundle on every image (kept for reference: ``bench/pipeline.py`` prints the ratio to both).

    .venv/bin/python bench/plain_opencv.py BUNDLE_DIR [--all-plates]
"""
import json
import sys
from pathlib import Path

import cv2
import numpy as np


def board(spec: dict) -> cv2.aruco.CharucoBoard:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec["dictionary"]))
    nx, ny = spec["squares"]
    first = spec.get("first_marker_id", 0)
    ids = np.arange(first, first + (nx * ny) // 2, dtype=np.int32)
    b = cv2.aruco.CharucoBoard((nx, ny), float(spec["square_mm"]), float(spec["marker_mm"]), d, ids)
    b.setLegacyPattern(bool(spec.get("legacy_pattern", False)))
    return b


def gray8(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3:
        img = cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2GRAY)
    return (img >> 8).astype(np.uint8) if img.dtype == np.uint16 else img


def main(root: Path, all_plates: bool = False) -> int:
    doc = json.loads((root / "session.json").read_text())
    boards = {k: board(v) for k, v in doc["plates"].items()}
    items = [(c["image"], c["camera"], c["plates"]) for c in doc["chain"]] + \
            [(c["image"], c["camera"], [c["plate"]]) for c in doc["captures"]]
    poses = searched = 0
    for name, cam, wanted in items:
        img = gray8(cv2.imdecode(np.fromfile(str(root / name), np.uint8), cv2.IMREAD_UNCHANGED))
        K = np.array(doc["cameras"][cam]["K"], float)
        dist = np.array(doc["cameras"][cam]["dist"], float)
        for p in (boards if all_plates else wanted):
            b = boards[p]
            ch, ids, _, _ = cv2.aruco.CharucoDetector(b).detectBoard(img)
            searched += 1
            if p in wanted and ids is not None and len(ids) >= 6:
                obj, pts = b.matchImagePoints(ch, ids)
                ok, _, _ = cv2.solvePnP(obj, pts, K, dist)
                poses += int(ok)
    print(f"{poses} plate poses in {len(items)} images ({searched} detectBoard calls)")
    return 0


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--all-plates"]
    if len(args) != 1:
        sys.exit("usage: plain_opencv.py BUNDLE_DIR [--all-plates]")
    sys.exit(main(Path(args[0]), "--all-plates" in sys.argv[1:]))
