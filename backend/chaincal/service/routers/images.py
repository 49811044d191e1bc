"""Images: upload (deduplicated), metadata, original bytes, tablet previews, full-resolution crops."""

from __future__ import annotations

from fastapi import APIRouter, Depends, File, Query, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from sqlalchemy import select

from .. import models as m
from .. import schemas as s
from .. import store
from ..db import Database
from ..detect import detect_image
from ..errors import Invalid, NotFound
from ..images import MEDIA_TYPES, crop_png, decode, preview_cache, preview_jpeg
from ..settings import Settings
from .deps import DbDep, get_settings, read_upload

router = APIRouter(tags=["images"])
ERR = {404: {"model": s.ErrorBody}, 413: {"model": s.ErrorBody}, 415: {"model": s.ErrorBody},
       422: {"model": s.ErrorBody}}


def _image(dbm: Database, image_id: int) -> m.Image:
    with dbm.read() as db:
        row = db.get(m.Image, image_id)
        if row is None:
            raise NotFound(f"no image with id {image_id}", field="image_id")
        return row


def _pixels(dbm: Database, row: m.Image):
    def load():
        with dbm.read() as db:
            return db.scalar(select(m.Image.data).where(m.Image.id == row.id))
    return decode(row.sha256, load)


@router.post("/images", status_code=201, response_model=s.ImageOut, responses=ERR,
             summary="Upload an image (PNG, JPEG, TIFF, BMP; identical bytes are stored once)")
async def upload_image(dbm: DbDep, file: UploadFile = File(...),
                       settings: Settings = Depends(get_settings)) -> s.ImageOut:
    data = await read_upload(file, settings)
    return await run_in_threadpool(store.upload_image, dbm, data)


@router.get("/images/{image_id}", response_model=s.ImageOut, responses=ERR)
def get_image(image_id: int, dbm: DbDep) -> s.ImageOut:
    return s.ImageOut.model_validate(_image(dbm, image_id))


@router.get("/images/{image_id}/raw", responses={200: {"content": {"image/*": {}}}, **ERR},
            summary="The image exactly as uploaded")
def raw_image(image_id: int, dbm: DbDep) -> Response:
    row = _image(dbm, image_id)
    with dbm.read() as db:
        data = db.scalar(select(m.Image.data).where(m.Image.id == image_id))
    return Response(data, media_type=MEDIA_TYPES[row.format],
                    headers={"ETag": f'"{row.sha256}"', "Cache-Control": "private, max-age=31536000, immutable"})


@router.get("/images/{image_id}/preview", responses={200: {"content": {"image/jpeg": {}}}, **ERR},
            summary="A JPEG scaled down to at most `max` pixels on its longer side")
def preview(dbm: DbDep, image_id: int, max: int = Query(1600, ge=16, le=8192,
            description="Longer side [px]")) -> Response:
    row = _image(dbm, image_id)
    key = (row.sha256, max)
    jpg = preview_cache.get(key)
    if jpg is None:
        jpg = preview_jpeg(_pixels(dbm, row), max)
        preview_cache.put(key, jpg)
    return Response(jpg, media_type="image/jpeg",
                    headers={"ETag": f'"{row.sha256}-{max}"', "Cache-Control": "private, max-age=86400",
                             "X-Image-Width": str(row.width), "X-Image-Height": str(row.height)})


@router.get("/images/{image_id}/crop", responses={200: {"content": {"image/png": {}}}, **ERR},
            summary="A full-resolution region, enlarged by `scale` (nearest neighbour), as PNG")
def crop(dbm: DbDep, image_id: int, x: int = Query(..., description="Left column [px]"),
         y: int = Query(..., description="Top row [px]"),
         w: int = Query(..., gt=0, description="Width [px]"), h: int = Query(..., gt=0, description="Height [px]"),
         scale: float = Query(1.0, gt=0, le=32, description="Output pixels per image pixel"),
         settings: Settings = Depends(get_settings)) -> Response:
    row = _image(dbm, image_id)
    png = crop_png(_pixels(dbm, row), x, y, w, h, scale, settings.max_crop_pixels)
    return Response(png, media_type="image/png",
                    headers={"X-Crop-Origin": f"{x},{y}", "X-Crop-Scale": f"{scale}"})


@router.get("/images/{image_id}/detections", response_model=s.ImageDetections, responses=ERR,
            summary="Plates of a session's object found in an image (detected once, then stored)")
def image_detections(dbm: DbDep, image_id: int, session_id: int = Query(...),
                     camera: str = Query(...)) -> s.ImageDetections:
    row = _image(dbm, image_id)
    with dbm.read() as db:
        sess = store.load_session(db, session_id)
        cams = store.session_cameras(sess)
        if camera not in cams:
            raise Invalid(f"camera {camera!r} is not defined; use one of {sorted(cams)}", field="camera")
        plates = store.object_plates(sess.object)
        cam = cams[camera]
    return detect_image(dbm, row, cam, camera, plates, [])
