"""Benchmark (not a test): how far detected corners scatter about a fitted plate pose, in real
photographs and in rendered images.

Prints the post-fit reprojection RMS [px] of every plate in OpenCV's four ChArUco tutorial
photographs (tests/data, with their published intrinsics) and in every chain image of a rendered
scene, so the renderer's image noise (``chaincal.simulate.render.IMAGE_NOISE_SIGMA``) can be set,
and checked, against real images (docs/decisions.md, "The renderer integrates the print over each
pixel").

    .venv/bin/python bench/corner_scatter.py [--scene A] [--seed 2] [--scale 0.5] [--noise 8]

``--noise`` renders with another image noise sigma [grey levels] than the renderer's.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2

import chaincal.simulate.render as render
from chaincal.bundle import load_bundle
from chaincal.simulate import simulate_scene
from chaincal.targets import detect_plates, estimate_pose

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from test_targets import BOARD, DATA, tutorial_camera  # noqa: E402  (the tests' own loaders)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="A")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--noise", type=float, default=render.IMAGE_NOISE_SIGMA)
    a = ap.parse_args()
    render.IMAGE_NOISE_SIGMA = a.noise
    cam = tutorial_camera()
    print("real photographs (tests/data/opencv-charuco-tutorial), post-fit RMS [px]:")
    for name in ("img_00", "img_01", "img_02", "img_03"):
        det = detect_plates(cv2.imread(str(DATA / f"{name}.jpg")), {"B": BOARD})["B"]
        pose = estimate_pose(det, cam, name)
        print(f"  {name}: {det.n} corners, RMS {pose.rms_px:.3f}")
    with tempfile.TemporaryDirectory() as tmp:
        simulate_scene(a.scene, a.seed, Path(tmp), scale=a.scale)
        lb = load_bundle(tmp)
        b = lb.bundle
        print(f"rendered Scene {a.scene} seed {a.seed} at scale {a.scale}, image noise {a.noise:g} grey levels, "
              "chain and capture images, post-fit RMS [px]:")
        views = [(v.image, v.camera, v.plates) for v in b.chain] + [(c.image, c.camera, (c.plate,)) for c in b.captures]
        for image, camera, names in views:
            dets = detect_plates(lb.images.decode(image), {p: b.plates[p] for p in names})
            cam_i = b.cameras[camera].model_obj()
            fits = [f"{p} {dets[p].n} corners RMS {estimate_pose(dets[p], cam_i, image).rms_px:.3f}"
                    for p in names if p in dets]
            print(f"  {image}: " + ", ".join(fits))


if __name__ == "__main__":
    main()
