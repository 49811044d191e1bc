"""Downloads of a result (transforms, intrinsics, metrics, PDF report, 3D scene) and imports of
files from other tools (HALCON poses, HALCON / OpenCV / ROS camera parameters).

Every download is served with ``Content-Disposition: attachment; filename=...``. The formats are
those of :mod:`chaincal.exports` (see docs/results.md); the PDF is
:func:`chaincal.report.calibration_report`, the scene :func:`chaincal.scene3d.scene_html`.
Results never change, so the slow files (PDF, scene) are kept in a small in-memory cache.
"""

from __future__ import annotations

import json
import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import quote

from fastapi import APIRouter, Depends, File, Form, Query, UploadFile
from fastapi.responses import Response

from ... import exports as ex
from ...imports import read_camera_file, read_halcon_camera, read_halcon_pose
from .. import schemas as s
from ..audit import sign_off_people
from ..db import Database
from ..errors import Invalid, NotFound, UnsupportedMedia
from ..guidance import report_guidance
from ..settings import Settings
from ..store import ResultContext, result_context
from .deps import DbDep, get_settings, read_upload

router = APIRouter(tags=["downloads"])
logging.getLogger("fontTools").setLevel(logging.WARNING)  # PDF font subsetting logs every glyph at INFO
ERR = {404: {"model": s.ErrorBody}, 422: {"model": s.ErrorBody}}


# ------------------------------------------------------------------------------------------
# what can be downloaded
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Kind:
    kind: str
    name: str
    make: Callable[[ResultContext, dict], ex.Export | tuple[bytes, str, str]]
    slow: bool = False


def _cameras(ctx: ResultContext) -> dict:
    if ctx.bundle is None:
        return {}
    return dict(ctx.bundle.cameras)


def _camera(ctx: ResultContext, key: str):
    cams = _cameras(ctx)
    if key not in cams:
        raise NotFound(f"result {ctx.result_id} has no camera {key!r} (cameras: "
                       f"{', '.join(sorted(cams)) or 'none'})", field="camera")
    return cams[key]


def _evaluation(ctx: ResultContext) -> dict:
    ev = ctx.document.get("evaluation")
    if not ev or not ev.get("shots"):
        raise NotFound(f"result {ctx.result_id} has no evaluation (the session has no reference point "
                       "and shots)", field="evaluation")
    return ev


def _report(ctx: ResultContext, q: dict):
    from ...report import calibration_report  # deferred: the report (matplotlib pages) loads on the first PDF; the service starts without it
    sign_off = {"session_id": ctx.session_id, "result_id": ctx.result_id,
                **sign_off_people(q["dbm"], ctx.session_id, ctx.job_id)}
    pdf = calibration_report(ctx.document, ctx.bundle, sign_off=sign_off,
                             images=ctx.images if ctx.bundle is not None else None,
                             guidance=json.loads(q["guidance"]) if q.get("guidance") else None)
    return pdf, f"{ex.file_slug(ctx.document.get('name'))}_report.pdf", "application/pdf"


def _scene(ctx: ResultContext, q: dict):
    from ...scene3d import scene_html  # deferred: the 3D scene (scene3d) loads on the first scene page; the service starts without it
    if ctx.bundle is None:
        raise NotFound(f"the inputs of result {ctx.result_id} are no longer stored; no 3D scene",
                       field="result_id")
    html = scene_html(ctx.bundle, ctx.document, ctx.images, magnify=float(q.get("magnify") or 1.0))
    return html.encode(), f"{ex.file_slug(ctx.document.get('name'))}_scene.html", "text/html; charset=utf-8"


KINDS: dict[str, Kind] = {k.kind: k for k in (
    Kind("result", "chaincal-result/1 document (JSON)", lambda c, q: ex.result_json(c.document)),
    Kind("transforms-opencv", "H_ccs_rcs and H_rcs_ccs, OpenCV FileStorage YAML (mm)",
         lambda c, q: ex.transforms_opencv_yaml(c.document)),
    Kind("ros2-static-tf", "ROS 2 static_transform_publisher command (parent robot base_link, "
         "child camera optical frame; m)",
         lambda c, q: ex.ros2_static_transform_command(c.document, q["parent_frame"], q["child_frame"])),
    Kind("urdf", "URDF robot with both links and the fixed camera joint (parent robot base_link, child "
         "camera optical frame; m, rad)",
         lambda c, q: ex.urdf_robot(c.document, q["parent_frame"], q["child_frame"])),
    Kind("urdf-joint", "URDF joint snippet for pasting into an existing robot description (m, rad)",
         lambda c, q: ex.urdf_joint(c.document, q["parent_frame"], q["child_frame"])),
    Kind("halcon-base-in-cam", "HALCON pose file of H_ccs_rcs (BaseInCamPose; write_pose layout, m, deg)",
         lambda c, q: ex.halcon_pose(c.document, "H_ccs_rcs")),
    Kind("halcon-cam-in-base", "HALCON pose file of H_rcs_ccs (CamInBasePose; write_pose layout, m, deg)",
         lambda c, q: ex.halcon_pose(c.document, "H_rcs_ccs")),
    Kind("metrics", "Evaluation metrics per shot (CSV)",
         lambda c, q: (_evaluation(c), ex.metrics_csv(c.document))[1]),
    Kind("metrics-summary", "Evaluation summary (CSV)",
         lambda c, q: ex.metrics_summary_csv(_evaluation(c)["summary"],
                                             f"{ex.file_slug(c.document.get('name'))}_summary.csv")),
    Kind("report", "Calibration report (PDF)", _report, slow=True),
    Kind("scene", "3D scene, self-contained HTML (viser)", _scene, slow=True),
)}
CAMERA_KINDS = {
    "camera-opencv": ("intrinsics of camera {key}, OpenCV FileStorage YAML",
                      lambda cam, key: ex.camera_opencv_yaml(cam, key)),
    "camera-info": ("intrinsics of camera {key}, ROS camera_info YAML",
                    lambda cam, key: ex.camera_info_yaml(cam, key)),
}

_CACHE: OrderedDict = OrderedDict()
_CACHE_LOCK = threading.Lock()
_CACHE_ITEMS = 16


def _cached(key, make):
    with _CACHE_LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    value = make()
    with _CACHE_LOCK:
        _CACHE[key] = value
        while len(_CACHE) > _CACHE_ITEMS:
            _CACHE.popitem(last=False)
    return value


def _attachment(content: bytes, filename: str, media_type: str) -> Response:
    if len(filename.encode("utf-8")) > 255:  # a Linux file name: keep the suffix, cut the stem
        stem, dot, suffix = filename.rpartition(".")
        filename = ex.cap_bytes(stem, 250 - len(suffix.encode("utf-8"))) + dot + suffix if dot else \
            ex.cap_bytes(filename, 255)
    ascii_name = filename.encode("ascii", "replace").decode().replace('"', "_").replace("?", "_")
    disp = f'attachment; filename="{ascii_name}"'
    if ascii_name != filename:
        disp += f"; filename*=UTF-8''{quote(filename)}"
    return Response(content, media_type=media_type, headers={"Content-Disposition": disp,
                                                             "Cache-Control": "private, no-cache"})


def _guidance(dbm: Database, ctx: ResultContext, kind: str) -> dict:
    """For the report: the sigma after each result of the session and the guidance target, as
    JSON text (hashable: it is part of the report's cache key)."""
    if kind != "report":
        return {}

    return {"guidance": json.dumps(report_guidance(dbm, ctx.session_id, ctx.result_id))}


def _produce(ctx: ResultContext, kind: str, q: dict, dbm: Database) -> tuple[bytes, str, str]:
    head, _, rest = kind.partition("/")
    if head in CAMERA_KINDS and rest:
        e = CAMERA_KINDS[head][1](_camera(ctx, rest), rest)
        return e.to_bytes(), e.filename, e.media_type
    k = KINDS.get(kind)
    if k is None:
        raise NotFound(f"no download {kind!r}; known: {', '.join(KINDS)}, camera-opencv/<camera>, "
                       "camera-info/<camera>", field="kind")
    if k.slow:
        fin = str(ctx.document.get("finalisation"))  # a sign-off changes the report
        # the store is passed for the report's sign-off (who ran, who signed), not part of the key
        return _cached((ctx.result_id, kind, tuple(sorted(q.items())), fin), lambda: k.make(ctx, {**q, "dbm": dbm}))
    e = k.make(ctx, q)
    return e.to_bytes(), e.filename, e.media_type


def _listing(ctx: ResultContext, base: str, q: dict) -> s.DownloadList:
    items, unavailable = [], []
    slug = ex.file_slug(ctx.document.get("name"))
    fixed_names = {"report": f"{slug}_report.pdf", "scene": f"{slug}_scene.html"}
    media = {"report": "application/pdf", "scene": "text/html; charset=utf-8"}
    for k in KINDS.values():
        try:
            if k.slow:
                if k.kind == "scene" and ctx.bundle is None:
                    raise NotFound("the inputs of this result are no longer stored")
                fn, mt = fixed_names[k.kind], media[k.kind]
            else:
                e = k.make(ctx, q)
                fn, mt = e.filename, e.media_type
        except (NotFound, ex.ExportError) as err:
            unavailable.append({"kind": k.kind, "message": getattr(err, "message", str(err))})
            continue
        items.append(s.DownloadItem(kind=k.kind, name=k.name, filename=fn, media_type=mt,
                                    url=f"{base}/{k.kind}"))
    for key, cam in _cameras(ctx).items():
        for head, (label, make) in CAMERA_KINDS.items():
            try:
                e = make(cam, key)
            except ex.ExportError as err:
                what = "ROS camera_info" if head == "camera-info" else "OpenCV YAML"
                unavailable.append({"kind": f"{head}/{key}", "message": f"no {what} for camera {key!r}: {err.message}"})
                continue
            items.append(s.DownloadItem(kind=f"{head}/{key}", name=label.format(key=key),
                                        filename=e.filename, media_type=e.media_type,
                                        url=f"{base}/{head}/{quote(key)}"))
    return s.DownloadList(session_id=ctx.session_id, result_id=ctx.result_id, downloads=items,
                          unavailable=unavailable)


def _frames(parent_frame: str, child_frame: str) -> dict:
    for field, v in (("parent_frame", parent_frame), ("child_frame", child_frame)):
        if not v or len(v) > 200 or any(ch.isspace() or ch in "\"'<>&;$`\\" for ch in v):
            raise Invalid(f"{field} must be a ROS frame name (no spaces or quotes), got {v!r}", field=field)
    return {"parent_frame": parent_frame, "child_frame": child_frame}


PARENT = Query("base_link", description="Parent frame / link (the robot, RCS)")
CHILD = Query("camera_optical_frame", description="Child frame / link (the camera optical frame, CCS)")


@router.get("/sessions/{session_id}/downloads", response_model=s.DownloadList, responses=ERR,
            summary="Downloads of the session's newest (or a given) result")
def session_downloads(dbm: DbDep, session_id: int, result_id: int | None = Query(None),
                      parent_frame: str = PARENT, child_frame: str = CHILD) -> s.DownloadList:
    ctx = result_context(dbm, session_id=session_id, result_id=result_id)
    return _listing(ctx, f"/api/results/{ctx.result_id}/downloads", _frames(parent_frame, child_frame))


@router.get("/sessions/{session_id}/downloads/{kind:path}", responses=ERR,
            summary="One download of the session's newest (or a given) result")
def session_download(dbm: DbDep, session_id: int, kind: str, result_id: int | None = Query(None),
                     parent_frame: str = PARENT, child_frame: str = CHILD,
                     magnify: float = Query(1.0, gt=0, le=1e4)) -> Response:
    ctx = result_context(dbm, session_id=session_id, result_id=result_id)
    q = {**_frames(parent_frame, child_frame), "magnify": magnify, **_guidance(dbm, ctx, kind)}
    return _attachment(*_produce(ctx, kind, q, dbm))


@router.get("/results/{result_id}/downloads", response_model=s.DownloadList, responses=ERR,
            summary="Downloads of one result")
def result_downloads(dbm: DbDep, result_id: int, parent_frame: str = PARENT,
                     child_frame: str = CHILD) -> s.DownloadList:
    ctx = result_context(dbm, result_id=result_id)
    return _listing(ctx, f"/api/results/{result_id}/downloads", _frames(parent_frame, child_frame))


@router.get("/results/{result_id}/downloads/{kind:path}", responses=ERR, summary="One download of a result")
def result_download(dbm: DbDep, result_id: int, kind: str, parent_frame: str = PARENT, child_frame: str = CHILD,
                    magnify: float = Query(1.0, gt=0, le=1e4)) -> Response:
    ctx = result_context(dbm, result_id=result_id)
    q = {**_frames(parent_frame, child_frame), "magnify": magnify, **_guidance(dbm, ctx, kind)}
    return _attachment(*_produce(ctx, kind, q, dbm))


# ------------------------------------------------------------------------------------------
# imports
# ------------------------------------------------------------------------------------------
def _text(data: bytes, filename: str) -> str:
    if b"\x00" in data[:4096]:
        raise UnsupportedMedia(f"{filename} is a binary file; a text file is expected "
                               "(HALCON write_pose / write_cam_par, OpenCV YAML, ROS camera_info)",
                               field="file", file=filename)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


@router.post("/imports/halcon-pose", response_model=s.PoseImported, responses=ERR | {415: {"model": s.ErrorBody}},
             summary="Read a HALCON pose file (write_pose) as a 4x4 matrix in mm")
async def import_halcon_pose(file: UploadFile = File(...),
                             settings: Settings = Depends(get_settings)) -> s.PoseImported:
    data = await read_upload(file, settings)
    name = file.filename or "pose.dat"
    H = read_halcon_pose(_text(data, name), file=name)
    Hl = [[float(v) for v in row] for row in H]
    return s.PoseImported(H=Hl, file=name, robot_pose={"H_tcs_rcs": Hl, "units": "mm"})


@router.post("/imports/camera", response_model=s.CameraImported, responses=ERR | {415: {"model": s.ErrorBody}},
             summary="Read camera parameters: HALCON (area_scan_division / area_scan_polynomial, converted "
                     "to OpenCV with the residual), OpenCV FileStorage YAML or ROS camera_info")
async def import_camera(file: UploadFile = File(...),
                        n_dist: str = Form("auto", description="HALCON conversion: auto, 5, 8 or 12 coefficients"),
                        tolerance_px: float = Form(0.05, gt=0, le=100),
                        settings: Settings = Depends(get_settings)) -> s.CameraImported:
    data = await read_upload(file, settings)
    name = file.filename or "camera"
    if n_dist not in ("auto", "5", "8", "12"):
        raise Invalid(f"n_dist must be auto, 5, 8 or 12, got {n_dist!r}", field="n_dist")
    text = _text(data, name)
    imp = read_camera_file(text, name)
    if imp.source_format == "halcon" and (n_dist != "auto" or tolerance_px != 0.05):
        imp = read_halcon_camera(text, name, n_dist=n_dist if n_dist == "auto" else int(n_dist),
                                 tolerance_px=tolerance_px)
    return s.CameraImported(**imp.to_dict())
