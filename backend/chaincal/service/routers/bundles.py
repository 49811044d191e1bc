"""Bundle import (``POST /api/bundles``) and export (``GET /api/sessions/{id}/bundle``)."""

from __future__ import annotations

import tempfile

from fastapi import APIRouter, Depends, File, Form, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from .. import schemas as s
from .. import store
from ..settings import Settings
from .deps import DbDep, get_settings, read_upload

router = APIRouter(tags=["bundles"])
ERRORS = {413: {"model": s.ErrorBody}, 415: {"model": s.ErrorBody}, 422: {"model": s.ErrorBody}}


@router.post("/bundles", status_code=201, response_model=s.BundleImported, responses=ERRORS,
             summary="Import a chaincal-bundle/1 zip as a new session (all or nothing)")
async def import_bundle(dbm: DbDep, file: UploadFile = File(..., description="zip of a bundle folder"),
                        robot_name: str | None = Form(
                            None, max_length=200,
                            description="name or serial of the robot, when the bundle names none "
                                        "(robot.name); the robot's sessions are merged by it"),
                        require_robot_name: bool = Form(
                            False, description="refuse (422, field robot_name) a bundle that names no "
                                               "robot when robot_name is not given (the wizard asks then)"),
                        settings: Settings = Depends(get_settings)) -> s.BundleImported:
    data = await read_upload(file, settings)

    def work():
        lb = store.read_bundle_zip(data, settings)
        return store.import_bundle(dbm, lb, robot_name=robot_name,
                                   require_robot_name=require_robot_name)

    return await run_in_threadpool(work)


@router.get("/sessions/{session_id}/bundle", response_class=StreamingResponse,
            responses={200: {"content": {"application/zip": {}}}, 404: {"model": s.ErrorBody}},
            summary="The session as a bundle zip (re-imports to the same result)")
def export_bundle(session_id: int, dbm: DbDep):
    tmp = tempfile.SpooledTemporaryFile(max_size=64 * 1024**2)
    name = store.export_bundle(dbm, session_id, tmp)
    size = tmp.tell()
    tmp.seek(0)

    def chunks():
        try:
            while True:
                b = tmp.read(1024 * 1024)
                if not b:
                    break
                yield b
        finally:
            tmp.close()

    return StreamingResponse(chunks(), media_type="application/zip",
                             headers={"Content-Disposition": f'attachment; filename="{name}"',
                                      "Content-Length": str(size)})
