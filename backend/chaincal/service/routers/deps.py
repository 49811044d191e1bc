"""Shared dependencies of the routers."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request, UploadFile

from ..db import Database
from ..errors import Invalid, PayloadTooLarge
from ..settings import Settings


def get_dbm(request: Request) -> Database:
    """The application's database."""
    return request.app.state.dbm


DbDep = Annotated[Database, Depends(get_dbm)]
"""A route's database parameter: ``dbm: DbDep`` (the application's :class:`Database`)."""


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def notify_workers(request: Request) -> None:
    pool = getattr(request.app.state, "pool", None)
    if pool is not None:
        pool.notify()


async def read_upload(file: UploadFile, settings: Settings, field: str = "file") -> bytes:
    """The bytes of an uploaded file, refusing empty files (422) and files over the limit (413)."""
    limit = settings.max_upload_bytes
    if file.size is not None and file.size > limit:
        raise PayloadTooLarge(f"the file is {file.size} bytes, over the limit of {limit} bytes "
                              "(CHAINCAL_MAX_UPLOAD_BYTES)", field=field, limit=limit)
    chunks, total = [], 0
    while True:
        chunk = await file.read(8 * 1024 * 1024)
        if not chunk:
            break
        total += len(chunk)
        if total > limit:
            raise PayloadTooLarge(f"the file is over the limit of {limit} bytes "
                                  "(CHAINCAL_MAX_UPLOAD_BYTES)", field=field, limit=limit)
        chunks.append(chunk)
    if total == 0:
        raise Invalid("the uploaded file is empty", field=field)
    return b"".join(chunks)
