"""A chain view that sees a plate in one small patch: a copy of a rendered bundle whose chain
image shows only a block of a plate's corners (the rest of the board painted over)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from chaincal.bundle import load_bundle
from chaincal.targets import PoseLimits, detect_plates, estimate_pose


def keep_corner_block(bundle_dir: Path, image: str, plate: str, cols: int, rows: int) -> int:
    """Paint over ``plate`` in ``image`` of the bundle folder except a block of ``cols`` x ``rows``
    chessboard corners (and the squares around them, whose markers the corners are found from);
    returns how many of the block's corners are still detected."""
    lb = load_bundle(bundle_dir)
    b = lb.bundle
    img = lb.images.get(image)
    spec = b.plates[plate]
    chain = next(c for c in b.chain if c.image == image)
    cam = b.cameras[chain.camera].model_obj()
    det = detect_plates(img, {plate: spec})[plate]
    pose = estimate_pose(det, cam, image, PoseLimits(max_rms_px=1e9, ippe_ratio=0.0, ippe_margin_px=-1e9))
    sx, sy = spec.squares
    q = spec.square_mm

    def quad(c0, r0, c1, r1):
        pts = np.array([[c0, r0, 0], [c1, r0, 0], [c1, r1, 0], [c0, r1, 0]], float) * q
        p = (pose.H_cam_plate[:3, :3] @ pts.T).T + pose.H_cam_plate[:3, 3]
        return np.round(cam.project(p)).astype(np.int32)

    # the block: corners (c, r) for c in c0+1..c0+cols, r in r0+1..r0+rows of the detected ones' middle
    ids = det.ids.reshape(-1)
    cc, rr = ids % (sx - 1), ids // (sx - 1)
    c0 = int(np.clip(np.median(cc) - cols / 2, 0, sx - 2 - cols))
    r0 = int(np.clip(np.median(rr) - rows / 2, 0, sy - 2 - rows))
    mask = np.zeros(img.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, quad(-0.3, -0.3, sx + 0.3, sy + 0.3), 255)
    cv2.fillConvexPoly(mask, quad(c0, r0, c0 + cols + 1, r0 + rows + 1), 0)
    grey = int(np.median(img[mask == 0])) if img.ndim == 2 else np.median(img[mask == 0], axis=0)
    out = img.copy()
    out[mask > 0] = grey
    cv2.imwrite(str(Path(bundle_dir) / image), out)
    after = detect_plates(out, {plate: spec}).get(plate)
    return 0 if after is None else after.n
