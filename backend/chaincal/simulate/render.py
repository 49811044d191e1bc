"""Physically based ray caster of the plates seen by a camera.

:func:`render_view`: for every output pixel the undistorted normalised image coordinates are
interpolated from a coarse grid computed with :meth:`CameraModel.normalize`; the ray is
intersected with each plate plane (a homography per plate), mapped into a pre-filtered texture of
the board made with :func:`targets.render_plate` at about twice the image's sampling, sampled at
2 x 2 points per pixel and averaged (the sensor integrates over the pixel's area), composited by
depth over a textured grey background, then blurred (sigma 0.6 px) and corrupted with Gaussian
noise (sigma 8 grey levels).

The noise is set so that the rendered corners scatter about a fitted pose nearly as much as the
real reference photographs' corners do (0.09-0.12 px RMS per plate and image at scale 0.5,
against 0.14-0.23 px for the photographs in tests/data; ``bench/corner_scatter.py``,
docs/decisions.md). With 2 grey levels and point sampling the corners were off by 0.03-0.14 px,
but by an aliasing pattern shared by neighbouring corners instead of noise, which no real sensor
(it integrates over each pixel's area) shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..geometry import CameraModel, inv_H, transform_points
from ..targets import PlateSpec, render_plate
from .cameras import scaled_spec

IMAGE_NOISE_SIGMA = 8.0
IMAGE_BLUR_SIGMA = 0.6
PIXEL_SAMPLES = 2  # per pixel and axis: the print is integrated over the pixel's area


@dataclass
class ScenePlate:
    """A plate placed in the scene.

    Attributes
    ----------
    name : plate name.
    spec : plate specification.
    H_w_p : (4, 4) pose in the scene frame.
    margin_mm : white border around the chessboard [mm].
    nests_mm : (k, 2) nest surface centres drawn on the plate (plate x, y) [mm].
    brightness : reflectance factor of the white print.
    print_scale : the chessboard is printed this many times its nominal size (``spec``), about
        the plate origin; the nests and margins are physical and do not scale.
    """

    name: str
    spec: PlateSpec
    H_w_p: np.ndarray
    margin_mm: float = 20.0
    nests_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    brightness: float = 1.0
    print_scale: float = 1.0

    @property
    def printed(self) -> PlateSpec:
        """The plate as printed (``spec`` scaled by ``print_scale``)."""
        return scaled_spec(self.spec, self.print_scale)

    def extent(self) -> tuple[float, float, float, float]:
        sx, sy = self.spec.size_mm
        m = self.margin_mm
        return (-m, -m, sx + m, sy + m)


#: Plate textures by (plate, print, texel count, margin, nests). A texture is blurred for the
#: sampling of the view that first asked for it and reused by later views with the same texel
#: count, so what a view looks like depends on the views rendered before it: a scene clears the
#: cache when it starts (:func:`new_scene`), so it renders the same in any process and after any
#: other scene.
_TEXTURES: dict = {}
_NORM_GRIDS: dict = {}


def new_scene() -> None:
    """Forget the textures of earlier scenes (call before rendering a scene's first view)."""
    _TEXTURES.clear()


def _texture(plate: ScenePlate, px_per_mm_img: float):
    """Pre-filtered 2-channel texture (intensity 0..1, coverage alpha) and its mapping.

    Returns (tex (h, w, 2) float32, ppm, offset) with texel coordinate = (X + offset) * ppm - 0.5
    for plate coordinate X [mm].
    """
    spec = plate.printed
    k_over = 1.5
    n = int(np.clip(math.ceil(spec.square_mm * px_per_mm_img * k_over), 16, 400))
    key = (plate.name, spec, n, plate.margin_mm, plate.nests_mm.tobytes())
    if key in _TEXTURES:
        return _TEXTURES[key]
    ppm = n / spec.square_mm
    m_px = int(round(plate.margin_mm * ppm))
    img = render_plate(spec, ppm, m_px / ppm).astype(np.float32) / 255.0
    margin_mm = m_px / ppm
    # reflector nests: dark ring with a lighter seat, drawn at sub-texel precision
    shift = 4
    for X, Y in plate.nests_mm:
        c = (int(round(((X + margin_mm) * ppm - 0.5) * (1 << shift))),
             int(round(((Y + margin_mm) * ppm - 0.5) * (1 << shift))))
        cv2.circle(img, c, int(round(11.0 * ppm * (1 << shift))), 0.22, -1, cv2.LINE_AA, shift)
        cv2.circle(img, c, int(round(6.0 * ppm * (1 << shift))), 0.55, -1, cv2.LINE_AA, shift)
        cv2.circle(img, c, int(round(1.5 * ppm * (1 << shift))), 0.15, -1, cv2.LINE_AA, shift)
    pad = 4
    tex = np.zeros((img.shape[0] + 2 * pad, img.shape[1] + 2 * pad, 2), np.float32)
    tex[..., 0] = 1.0
    tex[pad:-pad, pad:-pad, 0] = img
    tex[pad:-pad, pad:-pad, 1] = 1.0
    # anti-aliasing prefilter: about a box filter of one image pixel
    sigma = 0.35 * k_over * n / (spec.square_mm * px_per_mm_img * k_over)
    tex = cv2.GaussianBlur(tex, (0, 0), sigmaX=max(sigma, 0.3))
    out = (tex, ppm, margin_mm + pad / ppm)
    if len(_TEXTURES) > 24:
        _TEXTURES.clear()
    _TEXTURES[key] = out
    return out


_GRID_PAD = 3  # coarse cells beyond the image border on each side


def _norm_grid(cam: CameraModel):
    """Coarse grid (ny, nx) of undistorted normalised coordinates and its pixel step.

    Coarse node ``k`` sits at pixel ``(k - _GRID_PAD + 0.5) * step - 0.5`` so that an integer
    ``cv2.resize`` by ``step`` puts output sample ``i`` exactly on pixel ``i - _GRID_PAD * step``.
    """
    key = (cam.K.tobytes(), cam.dist.tobytes(), cam.width, cam.height)
    if key in _NORM_GRIDS:
        return _NORM_GRIDS[key]
    step = max(4, int(round(16 * max(cam.width, cam.height) / 5328)))
    nx = int(math.ceil(cam.width / step)) + 2 * _GRID_PAD
    ny = int(math.ceil(cam.height / step)) + 2 * _GRID_PAD
    us = (np.arange(nx) - _GRID_PAD + 0.5) * step - 0.5
    vs = (np.arange(ny) - _GRID_PAD + 0.5) * step - 0.5
    U, V = np.meshgrid(us, vs)
    xy = cam.normalize(np.column_stack([U.ravel(), V.ravel()]).astype(float))
    gx = xy[:, 0].reshape(ny, nx).astype(np.float32)
    gy = xy[:, 1].reshape(ny, nx).astype(np.float32)
    out = (gx, gy, step)
    if len(_NORM_GRIDS) > 8:
        _NORM_GRIDS.clear()
    _NORM_GRIDS[key] = out
    return out


def _norm_coords(grid, r0: int, r1: int, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates (r1-r0, c1-c0) float32 of the pixel block rows r0:r1, cols c0:c1.

    Bilinear interpolation (float weights, ``cv2.resize`` by an integer factor) of the coarse grid;
    accurate to ~1e-3 px even for the wide-angle lens.
    """
    gx, gy, step = grid
    P = _GRID_PAD * step
    ny, nx = gx.shape
    ka = max(0, (c0 + P) // step - 3)
    kb = min(nx, -(-(c1 + P) // step) + 3)
    la = max(0, (r0 + P) // step - 3)
    lb = min(ny, -(-(r1 + P) // step) + 3)
    size = ((kb - ka) * step, (lb - la) * step)
    out = []
    for g in (gx, gy):
        big = cv2.resize(np.ascontiguousarray(g[la:lb, ka:kb]), size, interpolation=cv2.INTER_LINEAR)
        out.append(big[r0 + P - la * step:r1 + P - la * step, c0 + P - ka * step:c1 + P - ka * step])
    return out[0], out[1]


def _plate_homography(H_cam_p: np.ndarray) -> np.ndarray:
    """G (3, 3) mapping normalised image coordinates onto the plate plane.

    For the ray through normalised coordinates (x, y) the plate point (X, Y, 0) it hits and its
    camera depth z satisfy ``G @ (x, y, 1) = (X, Y, 1) / z``.
    """
    A = np.column_stack([H_cam_p[:3, 0], H_cam_p[:3, 1], H_cam_p[:3, 3]])
    return np.linalg.inv(A)


def _max_px_per_mm(cam: CameraModel, H_cam_p: np.ndarray, plate: ScenePlate) -> float:
    x0, y0, x1, y1 = plate.extent()
    X, Y = np.meshgrid(np.linspace(x0, x1, 9), np.linspace(y0, y1, 9))
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    d = 2.0
    pc = transform_points(H_cam_p, P)
    ok = pc[:, 2] > 1.0
    if not np.any(ok):
        return 1.0
    P = P[ok]
    best = 0.0
    base = cam.project_H(H_cam_p, P)
    for off in ([d, 0, 0], [0, d, 0]):
        uv = cam.project_H(H_cam_p, P + off)
        best = max(best, float(np.max(np.linalg.norm(uv - base, axis=1))) / d)
    # local scale also from the pinhole approximation (robust against projections far outside)
    f = cam.K[0, 0]
    best_pin = f / float(np.min(pc[ok, 2]))
    return float(min(best, 2.0 * best_pin)) if best > 0 else best_pin


def _background(cam: CameraModel, rng: np.random.Generator) -> np.ndarray:
    W, H = cam.width, cam.height
    coarse = rng.normal(0.0, 1.0, (12, 16)).astype(np.float32)
    mid = rng.normal(0.0, 1.0, (90, 120)).astype(np.float32)
    bg = 118.0 + 14.0 * cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
    bg += 4.0 * cv2.resize(mid, (W, H), interpolation=cv2.INTER_LINEAR)
    gy = np.linspace(-1, 1, H, dtype=np.float32)[:, None]
    bg += 10.0 * gy  # floor darker/brighter towards the bottom
    return bg


def render_view(cam: CameraModel, H_cam_w: np.ndarray, plates: list[ScenePlate],
                rng: np.random.Generator, noise: bool = True,
                marks: list[tuple[np.ndarray, float]] | None = None) -> np.ndarray:
    """Render an 8-bit grey image of the plates seen by a camera.

    Parameters
    ----------
    cam : camera model (intrinsics and image size).
    H_cam_w : (4, 4) scene frame -> camera frame.
    plates : plates in the scene frame.
    rng : random generator for background texture and image noise.
    noise : add Gaussian image noise (sigma ``IMAGE_NOISE_SIGMA`` grey levels).
    marks : optional list of (point (3,) in the scene frame, radius mm): dark discs facing the
        camera (evaluation reference marks).

    Returns
    -------
    (height, width) uint8 image.
    """
    img = _background(cam, rng)
    zbuf = np.full((cam.height, cam.width), np.inf, np.float32)
    grid = _norm_grid(cam)
    for plate in plates:
        _composite_plate(img, zbuf, cam, grid, H_cam_w, plate)
    if marks:
        for p_w, radius in marks:
            _draw_mark(img, cam, H_cam_w, p_w, radius)
    del zbuf
    return _finish(img, rng, noise)


def _composite_plate(img: np.ndarray, zbuf: np.ndarray, cam: CameraModel, grid,
                     H_cam_w: np.ndarray, plate: ScenePlate) -> None:
    """Ray-cast one plate into ``img`` (height, width) float32, in place, by depth ``zbuf``.

    ``grid`` is :func:`_norm_grid` of ``cam``; ``H_cam_w`` (4, 4) maps the scene frame into the
    camera frame. The printed face is textured, the back side plain grey; ``zbuf`` (height,
    width) float32 keeps the camera depth z [mm] of the nearest opaque plate point per pixel.
    """
    W, H = cam.width, cam.height
    gx, gy, step = grid
    H_cam_p = H_cam_w @ plate.H_w_p
    cam_in_p = inv_H(H_cam_p)[:3, 3]
    front = cam_in_p[2] < 0
    G = [[float(v) for v in row] for row in _plate_homography(H_cam_p)]
    x0, y0, x1, y1 = plate.extent()
    # coarse footprint -> bounding box in pixels
    w = G[2][0] * gx + G[2][1] * gy + G[2][2]
    with np.errstate(divide="ignore", invalid="ignore"):
        Xc = (G[0][0] * gx + G[0][1] * gy + G[0][2]) / w
        Yc = (G[1][0] * gx + G[1][1] * gy + G[1][2]) / w
    mg = 0.25 * (x1 - x0)
    inside = (w > 0) & (Xc > x0 - mg) & (Xc < x1 + mg) & (Yc > y0 - mg) & (Yc < y1 + mg)
    if not np.any(inside):
        return
    rows = np.where(inside.any(axis=1))[0] - _GRID_PAD
    cols = np.where(inside.any(axis=0))[0] - _GRID_PAD
    r0 = max(0, (rows[0] - 1) * step)
    r1 = min(H, (rows[-1] + 2) * step)
    c0 = max(0, (cols[0] - 1) * step)
    c1 = min(W, (cols[-1] + 2) * step)
    if r1 <= r0 or c1 <= c0:
        return
    if front:  # the texture is made for the sub-pixel samples' spacing
        tex, ppm, off = _texture(plate, PIXEL_SAMPLES * _max_px_per_mm(cam, H_cam_p, plate))
    white = 212.0 * plate.brightness
    black = 28.0
    chunk = max(2, int(1_000_000 // max(1, c1 - c0)))
    for ra in range(r0, r1, chunk):
        rb = min(r1, ra + chunk)
        xn, yn = _norm_coords(grid, ra, rb, c0, c1)
        w = G[2][0] * xn + G[2][1] * yn + G[2][2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_w = 1.0 / w
            X = (G[0][0] * xn + G[0][1] * yn + G[0][2]) * inv_w
            Y = (G[1][0] * xn + G[1][1] * yn + G[1][2]) * inv_w
        depth = inv_w
        sub_img = img[ra:rb, c0:c1]
        sub_z = zbuf[ra:rb, c0:c1]
        if front:
            val, alpha = _sample_print(tex, ppm, off, G, xn, yn, black, white)
        else:  # back side of the plate: plain grey
            inside_f = ((X > x0) & (X < x1) & (Y > y0) & (Y < y1)).astype(np.float32)
            val = np.full(X.shape, 85.0, np.float32)
            alpha = inside_f
        sel = (w > 0) & (alpha > 0) & (depth < sub_z)
        if not np.any(sel):
            continue
        a = alpha[sel]
        sub_img[sel] = a * val[sel] + (1 - a) * sub_img[sel]
        hard = sel & (alpha > 0.5)
        sub_z[hard] = depth[hard]


def _sample_print(tex, ppm: float, off: float, G, xn: np.ndarray, yn: np.ndarray,
                  black: float, white: float) -> tuple[np.ndarray, np.ndarray]:
    """Intensity and coverage of the print over each pixel of a block (h, w) float32.

    The sensor integrates light over a pixel's area: the texture is sampled at
    ``PIXEL_SAMPLES`` x ``PIXEL_SAMPLES`` points spread evenly over each pixel (their normalised
    coordinates from the local derivative of ``xn``, ``yn``, which vary smoothly) and averaged,
    premultiplied by coverage. One sample per pixel (point sampling a texture pre-filtered for
    the nearest part of the plate) biased the corners by up to ~0.1 px where the plate is seen
    at an angle or small (docs/adjustment.md). Returns ``(value, alpha)``: the average of
    ``alpha * intensity`` divided by the average ``alpha`` (0 where nothing is covered), and
    the average coverage.
    """
    k = PIXEL_SAMPLES
    offs = (np.arange(k) + 0.5) / k - 0.5
    if k > 1 and xn.shape[0] > 1 and xn.shape[1] > 1:
        xu, xv = np.gradient(xn, axis=1), np.gradient(xn, axis=0)
        yu, yv = np.gradient(yn, axis=1), np.gradient(yn, axis=0)
    else:
        offs = np.zeros(1)
        xu = xv = yu = yv = 0.0
    acc = np.zeros(xn.shape, np.float32)
    cov = np.zeros(xn.shape, np.float32)
    for dv in offs:
        for du in offs:
            xs = xn + du * xu + dv * xv
            ys = yn + du * yu + dv * yv
            with np.errstate(divide="ignore", invalid="ignore"):
                inv_w = 1.0 / (G[2][0] * xs + G[2][1] * ys + G[2][2])
                tu = ((G[0][0] * xs + G[0][1] * ys + G[0][2]) * inv_w + off) * ppm - 0.5
                tv = ((G[1][0] * xs + G[1][1] * ys + G[1][2]) * inv_w + off) * ppm - 0.5
            smp = cv2.remap(tex, tu.astype(np.float32), tv.astype(np.float32), cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=(1.0, 0.0, 0.0, 0.0))
            acc += smp[..., 1] * smp[..., 0]
            cov += smp[..., 1]
    n = float(len(offs) ** 2)
    alpha = cov / n
    with np.errstate(divide="ignore", invalid="ignore"):
        inten = np.where(cov > 0, acc / np.maximum(cov, 1e-12), 1.0)
    return black + (white - black) * inten, alpha


def _draw_mark(img: np.ndarray, cam: CameraModel, H_cam_w: np.ndarray, p_w: np.ndarray,
               radius: float) -> None:
    """Draw a reference mark into ``img`` (height, width) float32, in place.

    A dark disc of ``radius`` [mm] at ``p_w`` (3,) [mm, scene frame] facing the camera, in a
    white ring; nothing when the point is behind the camera or its disc outside the image.
    """
    W, H = cam.width, cam.height
    p_c = transform_points(H_cam_w, p_w)[0]
    if p_c[2] <= 0:
        return
    uv = cam.project(p_c[None])[0]
    r_px = max(2.0, cam.K[0, 0] * radius / p_c[2])
    R = int(math.ceil(3 * r_px + 4))
    u0, v0 = int(round(uv[0])), int(round(uv[1]))
    ra, rb = max(0, v0 - R), min(H, v0 + R + 1)
    ca, cb = max(0, u0 - R), min(W, u0 + R + 1)
    if rb <= ra or cb <= ca:
        return
    vv, uu = np.mgrid[ra:rb, ca:cb].astype(np.float32)
    d = np.hypot(uu - uv[0], vv - uv[1])
    ring = np.clip(2.2 * r_px - d + 0.5, 0, 1)  # white ring around the dark disc
    disc = np.clip(r_px - d + 0.5, 0, 1)
    sub = img[ra:rb, ca:cb]
    sub[:] = sub * (1 - ring) + 220.0 * ring
    sub[:] = sub * (1 - disc) + 25.0 * disc


def _finish(img: np.ndarray, rng: np.random.Generator, noise: bool) -> np.ndarray:
    """Vignetting, blur and (with ``noise``) Gaussian noise of ``img`` (height, width) float32.

    ``img`` is changed in place by the vignetting. Returns the (height, width) uint8 image.
    """
    H, W = img.shape
    # mild vignetting
    yy = (np.arange(H, dtype=np.float32) - (H - 1) / 2) / (H / 2)
    xx = (np.arange(W, dtype=np.float32) - (W - 1) / 2) / (W / 2)
    vig = 1.0 - 0.06 * (yy[:, None] ** 2 + xx[None, :] ** 2)
    img *= vig
    del vig
    img = cv2.GaussianBlur(img, (0, 0), sigmaX=IMAGE_BLUR_SIGMA)
    if noise:
        img += rng.standard_normal(img.shape, dtype=np.float32) * IMAGE_NOISE_SIGMA
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)
