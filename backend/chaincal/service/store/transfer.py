"""Bundle import (one transaction after every check) and export as a zip."""

from __future__ import annotations

import io
import json
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from sqlalchemy import select

from ...bundle import (Bundle, LoadedBundle, load_bundle_zip)
from ...errors import ChaincalError, ImageError
from .. import models as m
from .. import schemas as s
from ..db import Database
from ..errors import Invalid, PayloadTooLarge, UnsupportedMedia, from_core
from ..images import ImageInfo, decode_cost, decoded_cache, inspect_image, memory_budget
from ..settings import Settings
from ..textcheck import surrogate_path
from .assemble import assemble_bundle
from .common import add_reading, camera_row, load_session, plate_row, robot_row, store_image_file



# ------------------------------------------------------------------------------------------
# Bundle import / export
# ------------------------------------------------------------------------------------------
def check_zip(data: bytes, settings: Settings) -> None:
    """Refuse zips that are not zips (415), escape their folder (422) or inflate too far (413).

    Declared sizes: the sum over ``CHAINCAL_MAX_INFLATED_BYTES``, a ``session.json`` over
    ``CHAINCAL_MAX_SESSION_JSON_BYTES``, or any other member over ``CHAINCAL_MAX_UPLOAD_BYTES``
    (an image that could not be uploaded alone) is refused with 413. Members are then read with a
    running count (:func:`chaincal.bundle.load_bundle_zip`), so a header that lies gets 422.
    """
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        infos = zf.infolist()
    except zipfile.BadZipFile:
        raise UnsupportedMedia("not a zip file; send a zip of a chaincal-bundle/1 folder "
                               "(session.json and its images)", field="file",
                               accepted=["application/zip"]) from None
    total = 0
    for info in infos:
        name = info.filename.replace("\\", "/")
        p = PurePosixPath(name)
        if p.is_absolute() or ".." in p.parts or (p.parts and ":" in p.parts[0]):
            raise Invalid(f"zip member {info.filename!r} escapes the bundle folder; all paths must be "
                          "relative and stay inside it", field="file", file=info.filename)
        if info.flag_bits & 0x1:
            raise Invalid("encrypted zip members are not accepted", field="file", file=info.filename)
        total += info.file_size
        if p.name == "session.json" and info.file_size > settings.max_session_json_bytes:
            raise PayloadTooLarge(f"{info.filename} inflates to {info.file_size} bytes, over the limit of "
                                  f"{settings.max_session_json_bytes} bytes (CHAINCAL_MAX_SESSION_JSON_BYTES)",
                                  field="file", file=info.filename, limit=settings.max_session_json_bytes)
        if p.name != "session.json" and info.file_size > settings.max_upload_bytes:
            raise PayloadTooLarge(f"zip member {info.filename!r} inflates to {info.file_size} bytes, over the "
                                  f"limit of {settings.max_upload_bytes} bytes for one file "
                                  "(CHAINCAL_MAX_UPLOAD_BYTES)", field="file", file=info.filename,
                                  limit=settings.max_upload_bytes)
        if total > settings.max_inflated_bytes:
            raise PayloadTooLarge(f"the zip inflates past the limit of {settings.max_inflated_bytes} "
                                  "bytes (CHAINCAL_MAX_INFLATED_BYTES)", field="file",
                                  limit=settings.max_inflated_bytes)


def read_bundle_zip(data: bytes, settings: Settings) -> LoadedBundle:
    """Check and open an uploaded bundle zip; core errors become 4xx refusals."""
    check_zip(data, settings)
    try:
        lb = load_bundle_zip(data, name="upload.zip", max_bytes=settings.max_inflated_bytes,
                             max_session_bytes=settings.max_session_json_bytes)
    except ChaincalError as e:
        raise from_core(e) from None
    bad = surrogate_path(json.loads(lb.session_bytes))
    if bad is not None:
        raise Invalid(f"session.json: {bad}: the text holds a lone UTF-16 surrogate (\\ud800-\\udfff), "
                      "which is not a character; fix the text and zip the bundle again",
                      field=bad, file="session.json")
    return lb


def _image_fields(b: Bundle) -> dict[str, str]:
    """First bundle field naming each image (for refusals)."""
    out: dict[str, str] = {}
    for k, c in enumerate(b.chain):
        out.setdefault(c.image, f"chain[{k}].image")
    for k, c in enumerate(b.captures):
        out.setdefault(c.image, f"captures[{k}].image")
    if b.nest_stereo:
        for k, im in enumerate(b.nest_stereo.images):
            out.setdefault(im.image, f"nest_stereo.images[{k}].image")
    if b.evaluation:
        for k, sh in enumerate(b.evaluation.shots):
            if sh.image:
                out.setdefault(sh.image, f"evaluation.shots[{k}].image")
    return out


def _text_or_none(raw: bytes) -> str | None:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return None


def _robot_name(in_bundle: str | None, given: str | None, required: bool) -> str | None:
    """The robot's name for an import: the bundle's, else the one given (refusals: module doc)."""
    given = (given or "").strip() or None
    in_bundle = (in_bundle or "").strip() or None
    if in_bundle and given and given != in_bundle:
        raise Invalid(f"the bundle names its robot {in_bundle!r}, not {given!r}; leave robot_name "
                      "empty or change robot.name in session.json", field="robot_name")
    if not (in_bundle or given) and required:
        raise Invalid("the bundle names no robot (robot.name); give the robot's name or serial, "
                      "so that its calibrations are kept together", field="robot_name")
    return in_bundle or given


def import_bundle(dbm: Database, lb: LoadedBundle, *, robot_name: str | None = None,
                  require_robot_name: bool = False) -> s.BundleImported:
    """Store a loaded bundle as a new session (all or nothing).

    ``robot_name`` names the robot when the bundle's ``robot.name`` is empty (a different name
    there is refused); with ``require_robot_name`` a bundle naming no robot is refused when no
    ``robot_name`` is given (field ``robot_name``), so the caller can ask for it.

    Every image is checked (type, completeness, size against its camera) before the single
    write transaction starts. Memory stays bounded whatever the number of members: each member
    is inflated to a temporary file in 1 MB steps, then checked alone while it holds the decode
    budget (:func:`chaincal.service.images.memory_budget`), and its bytes are read back one
    member at a time into the transaction.
    """
    name = _robot_name(lb.bundle.robot.name, robot_name, require_robot_name)  # before any image work
    with tempfile.TemporaryDirectory(prefix="chaincal-import-") as tmp:
        infos = _check_members(lb, Path(tmp))
        return _store_bundle(dbm, lb, infos, name)


def _check_members(lb: LoadedBundle, tmp: Path) -> dict[str, tuple[ImageInfo, Path]]:
    """Each image of the bundle spooled to ``tmp`` and checked, one at a time."""
    b = lb.bundle
    fields = _image_fields(b)
    cam_of = b.image_cameras()
    infos: dict[str, tuple[ImageInfo, Path]] = {}
    for k, name in enumerate(b.image_names()):
        path = tmp / f"{k:05d}.img"
        try:
            with open(path, "wb") as f:
                lb.extract(name, f)
        except ImageError as e:  # not in the zip
            raise Invalid(f"{e.message}; add it to the zip or fix the file name", field=fields.get(name),
                          file=name) from None
        except ChaincalError as e:  # inflates past a limit, or corrupt
            raise from_core(e) from None
        with open(path, "rb") as f:
            head = f.read(1 << 20)
        with memory_budget().hold(path.stat().st_size - len(head) + decode_cost(head)):
            raw = path.read_bytes()
            info = inspect_image(raw, field=fields.get(name, "file"), name=name)
            del raw
            cam = b.cameras.get(cam_of.get(name, ""))
            if cam is not None and (info.width, info.height) != (cam.width, cam.height):
                raise Invalid(f"image is {info.width}x{info.height} px but camera {cam_of[name]!r} is "
                              f"{cam.width}x{cam.height} px; use the camera's full-resolution images",
                              field=fields.get(name), file=name)
            decoded_cache.put(info.sha256, info.pixels)
            info.pixels = None  # type: ignore[assignment]
        infos[name] = (info, path)
    return infos


def _store_bundle(dbm: Database, lb: LoadedBundle, infos: dict[str, tuple[ImageInfo, Path]],
                  robot_name: str | None) -> s.BundleImported:
    b = lb.bundle
    with dbm.write() as db:
        image_ids: dict[str, int] = {}
        new = 0
        streamed = db.get_bind().dialect.name == "sqlite"
        for name, (info, path) in infos.items():
            # SQLite: streamed from the file; else the bytes and the driver's copies of them
            # (no thread holding the budget waits for the store, so this cannot deadlock)
            with memory_budget().hold(0 if streamed else 3 * info.byte_size):
                image_ids[name], created = store_image_file(db, info, path)
            new += int(created)
        cams = {k: camera_row(db, k, spec) for k, spec in b.cameras.items()}
        robot = robot_row(db, robot_name, list(b.robot.reflector_rcs), b.robot.floor_tilt_sigma_deg,
                          b.robot.imu_tilt_sigma_deg)
        obj = m.CalibrationObject(name=b.name, reference_plate=b.reference_plate,
                                  nest_source="stereo" if b.nest_stereo else "plate")
        db.add(obj)
        db.flush()
        for k, spec in b.plates.items():
            db.add(m.ObjectPlate(object_id=obj.id, key=k, plate_id=plate_row(db, k, spec).id))
        obj_cams = list(dict.fromkeys([c.camera for c in b.chain] + (
            [b.nest_stereo.camera] + [i.camera for i in b.nest_stereo.images if i.camera]
            if b.nest_stereo else [])))
        for k in obj_cams:
            db.add(m.ObjectCamera(object_id=obj.id, key=k, camera_id=cams[k].id))
        for i, c in enumerate(b.chain):
            db.add(m.ChainLink(object_id=obj.id, position=i, image_id=image_ids[c.image], filename=c.image,
                               camera_key=c.camera, plate_from=c.plates[0], plate_to=c.plates[1]))
        if b.nest_stereo:
            obj.stereo_camera = b.nest_stereo.camera
            obj.stereo_offset_mm = b.nest_stereo.reflector_offset_mm
            for i, im in enumerate(b.nest_stereo.images):
                db.add(m.StereoImage(object_id=obj.id, position=i, image_id=image_ids[im.image],
                                     filename=im.image, camera_key=im.camera,
                                     nests_px={k: list(v) for k, v in im.nests_px.items()}))
        else:
            for name, v in (b.nests_in_reference_plate or {}).items():
                db.add(m.Nest(object_id=obj.id, name=name, x_mm=v[0], y_mm=v[1], z_mm=v[2]))
        for name, v in b.tracker.nests.items():
            add_reading(db, role="nest", point_name=name, value=v, units="mm", object_id=obj.id)
        sess = m.CalibrationSession(name=b.name, robot_id=robot.id, object_id=obj.id,
                                    imported_session_json=_text_or_none(lb.session_bytes))
        db.add(sess)
        db.flush()
        for k, cam in cams.items():
            db.add(m.SessionCamera(session_id=sess.id, key=k, camera_id=cam.id))
        for i, c in enumerate(b.captures):
            pose = c.robot_pose.model_dump(exclude_none=True, mode="json")
            rid = None
            if c.robot_pose.reflector_tcs is not None:
                rid = add_reading(db, role="capture", point_name=f"capture {i + 1} reflector",
                                  value=c.robot_pose.reflector_tcs, units="mm", session_id=sess.id).id
            db.add(m.CaptureRow(session_id=sess.id, position=i, image_id=image_ids[c.image],
                                filename=c.image, camera_key=c.camera, plate_key=c.plate,
                                robot_pose=pose, reading_id=rid))
        if b.evaluation:
            ref = add_reading(db, role="reference_point", point_name="reference point",
                              value=b.evaluation.reference_point_tcs, units="mm", session_id=sess.id)
            ev = m.EvaluationSet(session_id=sess.id, reference_point_tcs=list(b.evaluation.reference_point_tcs),
                                 reading_id=ref.id)
            db.add(ev)
            db.flush()
            for i, sh in enumerate(b.evaluation.shots):
                rid = None
                if sh.robot_pose.reflector_tcs is not None:
                    rid = add_reading(db, role="shot", point_name=f"shot {i + 1} reflector",
                                      value=sh.robot_pose.reflector_tcs, units="mm", session_id=sess.id).id
                db.add(m.ShotRow(evaluation_id=ev.id, position=i, point_px=list(sh.point_px),
                                 robot_pose=sh.robot_pose.model_dump(exclude_none=True, mode="json"),
                                 image_id=image_ids[sh.image] if sh.image else None,
                                 filename=sh.image, camera_key=sh.camera, reading_id=rid))
        if b.heading_alignment:
            for i, r in enumerate(b.heading_alignment.readings):
                add_reading(db, role="heading", point_name=f"heading {i + 1}", value=r.reflector_tcs,
                            units="mm", imu_yaw_deg=r.imu_yaw_deg, session_id=sess.id)
        db.flush()
        return s.BundleImported(session_id=sess.id, object_id=obj.id, robot_id=robot.id,
                                robot_name=robot.name, images=len(infos), new_images=new)


def export_bundle(dbm: Database, session_id: int, out) -> str:
    """Write the session as a bundle zip into the binary file ``out``; returns a file name.

    The zip holds ``session.json`` (assembled from the store) and every image under its bundle
    name, stored uncompressed (PNG and JPEG are compressed already). Importing it again gives the
    same result.
    """
    with dbm.read() as db:
        sess = load_session(db, session_id)
        doc, image_map, _ = assemble_bundle(sess)
        name = f"session-{session_id}"
    write_bundle_zip(dbm, doc, image_map, out)
    return name + ".zip"


def write_bundle_zip(dbm: Database, doc: dict, image_map: dict[str, int], out) -> None:
    """Write an assembled session (:func:`assemble_bundle`) as a bundle zip into ``out``; the
    images are read from the store one at a time."""
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        zf.writestr("session.json", json.dumps(doc, indent=2, allow_nan=False) + "\n",
                    compress_type=zipfile.ZIP_DEFLATED)
        for fname, image_id in image_map.items():
            with dbm.read() as db:
                data = db.scalar(select(m.Image.data).where(m.Image.id == image_id))
            zf.writestr(fname, data)
            del data
