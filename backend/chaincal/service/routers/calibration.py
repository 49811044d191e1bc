"""Camera calibration from images of a plate, and printable boards (PNG / PDF at true scale).

``POST /api/cameras/calibrate`` takes four or more images of one ChArUco plate (ten or more are
recommended) and answers the intrinsics (:mod:`chaincal.calibrate`): RMS, per-image error and
corner count, the corners of every image for a map of the sensor, warnings; with ``store=true``
the camera also goes into the catalogue (``GET /api/cameras``) under ``name``.

``GET /api/boards.png`` / ``GET /api/boards.pdf`` take the plate as query parameters
(``squares_x``, ``squares_y``, ``square_mm``, ``marker_mm``, ``dictionary``, ``first_marker_id``,
``legacy_pattern``); ``POST /api/boards/png`` / ``POST /api/boards/pdf`` take a PlateSpec body.
Both render :func:`chaincal.boards.render_board` at true scale (:mod:`chaincal.boards`).
"""

from __future__ import annotations

import json
from typing import Any, Literal

from fastapi import APIRouter, Body, Depends, File, Form, Query, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from pydantic import Field, ValidationError

from ... import boards
from ...bundle import CameraSpec
from ...calibrate import calibrate_camera
from ...targets import PlateSpec
from .. import schemas as s
from .. import presenters, store
from ..errors import Invalid
from ..images import inspect_image, memory_budget
from ..settings import Settings
from .deps import DbDep, get_settings, read_upload

router = APIRouter(tags=["calibration"])
ERR = {413: {"model": s.ErrorBody}, 415: {"model": s.ErrorBody}, 422: {"model": s.ErrorBody}}
MAX_CALIBRATION_IMAGES = 200


class CalibrationImage(s.Out):
    image: str = Field(description="File name of the upload")
    used: bool = Field(description="False: the image was left out (reason says why)")
    n_corners: int
    n_markers: int
    rms_px: float | None = Field(description="Reprojection RMS of this image's corners [px]")
    max_px: float | None = Field(description="Largest reprojection error in this image [px]")
    tilt_deg: float | None = Field(description="Angle between the plate normal and the optical axis [deg]")
    distance_mm: float | None = Field(description="Camera to plate origin [mm]")
    reason: str | None = None
    ids: list[int] = Field(description="ChArUco corner ids found")
    corners_px: list[tuple[float, float]] = Field(description="Corners found [px, OpenCV convention]")


class IntrinsicsStd(s.Out):
    fx: float
    fy: float
    cx: float
    cy: float
    dist: list[float]


class CameraCalibrated(s.Out):
    camera: CameraSpec = Field(description="Camera spec usable in POST /api/sessions `cameras`")
    name: str
    rms_px: float = Field(description="Overall reprojection RMS [px]")
    n_images: int
    n_used: int
    n_corners: int
    images: list[CalibrationImage]
    intrinsics_std: IntrinsicsStd = Field(description="1-sigma standard deviations (fx, fy, cx, cy in px)")
    coverage: float = Field(description="Fraction of an 8 x 6 grid of sensor cells that hold a corner")
    warnings: list[str]
    plate: PlateSpec
    flags: list[str]
    recommended_images: int
    min_images: int
    stored: s.CameraOut | None = Field(None, description="The catalogue row, when store=true")


def _plate_from_form(text: str) -> PlateSpec:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise Invalid(f"plate must be a PlateSpec as JSON ({e.msg} at character {e.pos})", field="plate") from None
    try:
        return PlateSpec.model_validate(doc)
    except ValidationError as e:
        first = e.errors()[0]
        loc = ".".join(str(x) for x in first.get("loc", ()))
        raise Invalid(f"{first.get('msg')}", field=f"plate.{loc}" if loc else "plate") from None


@router.post("/cameras/calibrate", response_model=CameraCalibrated, responses=ERR,
             summary="Calibrate a camera from 4 or more images of one ChArUco plate (10 or more recommended)")
async def calibrate(dbm: DbDep, 
    files: list[UploadFile] = File(..., description="Images of the plate (PNG, JPEG, TIFF or BMP), one camera, one resolution"),
    plate: str = Form(..., description='PlateSpec as JSON, e.g. {"squares": [5, 7], "square_mm": 40, '
                                       '"marker_mm": 20, "dictionary": "DICT_6X6_250"}'),
    name: str = Form("camera", min_length=1, max_length=200, description="Camera name (in the source text and the catalogue)"),
    store_camera: bool = Form(False, alias="store", description="Also store the camera in the catalogue"),
    fix_k3: bool = Form(False, description="CALIB_FIX_K3: k3 = 0"),
    zero_tangent: bool = Form(False, description="CALIB_ZERO_TANGENT_DIST: p1 = p2 = 0"),
    fix_aspect: bool = Form(False, description="CALIB_FIX_ASPECT_RATIO: fx = fy"),
    skip_unusable: bool = Form(True, description="Leave out images without the plate (with a warning) "
                                                 "instead of refusing"), settings: Settings = Depends(get_settings),
) -> CameraCalibrated:
    spec = _plate_from_form(plate)
    if len(files) > MAX_CALIBRATION_IMAGES:
        raise Invalid(f"{len(files)} images sent; at most {MAX_CALIBRATION_IMAGES} are accepted", field="files")
    images = []
    for i, f in enumerate(files):
        fname = f.filename or f"image {i + 1}"
        data = await read_upload(f, settings, field=f"files[{i}]")
        info = inspect_image(data, field=f"files[{i}]", name=fname, max_pixels=settings.max_image_pixels,
                             max_bytes=settings.max_image_bytes)
        images.append((fname, info.pixels))
    result = await run_in_threadpool(calibrate_camera, images, spec, skip_unusable=skip_unusable,
                                     fix_k3=fix_k3, zero_tangent=zero_tangent, fix_aspect=fix_aspect)
    doc: dict[str, Any] = result.to_dict()
    doc["camera"]["source"] = f"{name}: {doc['camera']['source']}"
    out = CameraCalibrated(name=name, **doc)
    if store_camera:
        with dbm.write() as db:
            out.stored = presenters.camera_out(store.camera_row(db, name, out.camera))
    return out


# ------------------------------------------------------------------------------------------
# printable boards
# ------------------------------------------------------------------------------------------
def _plate_query(squares_x: int = Query(..., ge=2, le=200, description="Squares along x (columns)"),
                 squares_y: int = Query(..., ge=2, le=200, description="Squares along y (rows)"),
                 square_mm: float = Query(..., gt=0, le=5000, description="Square side [mm]"),
                 marker_mm: float = Query(..., gt=0, le=5000, description="Marker side [mm]"),
                 dictionary: str = Query(..., description="OpenCV ArUco dictionary, e.g. DICT_5X5_1000"),
                 first_marker_id: int = Query(0, ge=0, description="Id of the first marker"),
                 legacy_pattern: bool = Query(False, description="OpenCV < 4.6 layout")) -> PlateSpec:
    try:
        return PlateSpec(squares=(squares_x, squares_y), square_mm=square_mm, marker_mm=marker_mm,
                         dictionary=dictionary, first_marker_id=first_marker_id, legacy_pattern=legacy_pattern)
    except ValidationError as e:
        first = e.errors()[0]
        loc = ".".join(str(x) for x in first.get("loc", ()))
        raise Invalid(str(first.get("msg")), field=loc or "plate") from None


def _file_name(spec: PlateSpec, name: str | None, ext: str) -> str:
    # ASCII only: the name is in a header (Content-Disposition), which HTTP writes as Latin-1
    stem = "".join(ch if ch.isascii() and ch.isalnum() or ch in "-_." else "-" for ch in (name or "board"))[:60]
    return (f"{stem}-charuco-{spec.squares[0]}x{spec.squares[1]}-{spec.square_mm:g}mm-"
            f"{spec.dictionary}-ids{spec.first_marker_id}-{spec.last_marker_id}.{ext}")


def _board(spec: PlateSpec, kind: Literal["png", "pdf"], dpi: float, margin_mm: float, name: str | None,
           download: bool) -> Response:
    w, h = spec.size_mm
    headers = {"X-Board-Size-Mm": f"{w:g}x{h:g}", "X-Marker-Ids": f"{spec.first_marker_id}-{spec.last_marker_id}",
               "Content-Disposition": f"{'attachment' if download else 'inline'}; "
                                      f'filename="{_file_name(spec, name, kind)}"'}
    if kind == "png":
        px = boards.board_pixels(spec, dpi / boards.MM_PER_INCH, margin_mm)
        with memory_budget().hold(3 * px[0] * px[1]):  # the pixels, PIL's copy, the PNG
            data = boards.board_png(spec, dpi, margin_mm)
        headers.update({"X-Dpi": f"{dpi:g}", "X-Image-Size-Px": f"{px[0]}x{px[1]}"})
        return Response(data, media_type="image/png", headers=headers)
    with memory_budget().hold(8 * boards.PDF_MAX_PIXELS):  # raster, figure, PDF
        data = boards.board_pdf(spec, margin_mm, name)
    pw, ph = boards.pdf_page_mm(spec, margin_mm)
    headers["X-Page-Size-Mm"] = f"{pw:g}x{ph:g}"
    return Response(data, media_type="application/pdf", headers=headers)


PNG = {200: {"content": {"image/png": {}}, "description": "The board at the requested dpi (pHYs set)"}}
PDF = {200: {"content": {"application/pdf": {}}, "description": "The board at physical size with caption and 100 mm bar"}}
DPI = Query(300, ge=50, le=1200, description="Resolution [dots per inch]; the PNG records it (pHYs)")
MARGIN = Query(10, ge=0, le=200, description="White margin around the board [mm]")
BOARD_NAME = Query(None, max_length=100, description="Plate name for the caption and the file name")
DOWNLOAD = Query(True, description="Content-Disposition attachment (else inline)")


@router.get("/boards.png", response_class=Response, responses=PNG | ERR,
            summary="A ChArUco board as PNG at true scale (plate as query parameters)")
def board_png_get(spec: PlateSpec = Depends(_plate_query), dpi: float = DPI, margin_mm: float = MARGIN,
                  name: str | None = BOARD_NAME, download: bool = DOWNLOAD) -> Response:
    return _board(spec, "png", dpi, margin_mm, name, download)


@router.get("/boards.pdf", response_class=Response, responses=PDF | ERR,
            summary="A ChArUco board as a PDF page at physical size (plate as query parameters)")
def board_pdf_get(spec: PlateSpec = Depends(_plate_query), margin_mm: float = MARGIN,
                  name: str | None = BOARD_NAME, download: bool = DOWNLOAD) -> Response:
    return _board(spec, "pdf", 0, margin_mm, name, download)


@router.post("/boards/{kind}", response_class=Response, responses=PNG | PDF | ERR,
             summary="A ChArUco board as PNG or PDF at true scale (PlateSpec body)")
def board_post(kind: Literal["png", "pdf"], spec: PlateSpec = Body(...), dpi: float = DPI,
               margin_mm: float = MARGIN, name: str | None = BOARD_NAME, download: bool = DOWNLOAD) -> Response:
    return _board(spec, kind, dpi, margin_mm, name, download)

