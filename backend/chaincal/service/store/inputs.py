"""Step-by-step inputs: validate (read), slow work outside transactions, write in one short one."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from pydantic import ValidationError
from sqlalchemy.orm import Session

from ... import __version__
from ...bundle import (PoseReading)
from .. import models as m
from .. import schemas as s
from ..db import Database
from ..errors import Conflict, Invalid, NotFound
from ..images import EXTENSIONS, decode_cost, decoded_cache, inspect_image, memory_budget
from .common import (add_reading, check_filename, ensure_editable, get_or_404, load_session,
                     load_session_for_write, object_plates, session_cameras, store_image, stored_item, to_mm)



# ------------------------------------------------------------------------------------------
# Step-by-step inputs
# ------------------------------------------------------------------------------------------
def _pose_doc(p: s.PoseIn, field: str) -> dict:
    """A bundle ``robot_pose`` (mm) from an API pose with units."""
    d: dict[str, Any] = {}
    if p.H_tcs_rcs is not None:
        H = [list(r) for r in p.H_tcs_rcs]
        for i in range(3):
            H[i][3] = to_mm([H[i][3]], p.units, field=f"{field}.H_tcs_rcs[{i}][3]")[0]
        d["H_tcs_rcs"] = H
    if p.reflector_tcs is not None:
        d["reflector_tcs"] = to_mm(p.reflector_tcs, p.units, field=f"{field}.reflector_tcs")
    if p.yaw_deg is not None:
        d["yaw_deg"] = p.yaw_deg
    for key in ("imu_yaw_deg", "imu_roll_deg", "imu_pitch_deg"):
        if getattr(p, key) is not None:
            d[key] = getattr(p, key)
    try:
        return PoseReading.model_validate(d).model_dump(exclude_none=True, mode="json")
    except ValidationError as e:
        msg = e.errors()[0]["msg"].removeprefix("Value error, ")
        raise Invalid(msg, field=field) from None


def _image_for(db: Session, image_id: int, field: str) -> m.Image:
    return get_or_404(db, m.Image, image_id, field, "image")


def _camera_for(sess: m.CalibrationSession, key: str, field: str) -> m.Camera:
    cams = session_cameras(sess)
    if key not in cams:
        raise Invalid(f"camera {key!r} is not defined; the session has {sorted(cams) or 'no cameras'} "
                      "(add one with PUT /api/sessions/{id}/cameras/{name})", field=field)
    return cams[key]


def _plate_keys(sess: m.CalibrationSession, keys: Iterable[str], field: str) -> None:
    plates = object_plates(sess.object)
    for k in keys:
        if k not in plates:
            raise Invalid(f"plate {k!r} is not a plate of the calibration object; use one of "
                          f"{sorted(plates)}", field=field)


def _check_dims(img: m.Image, cam: m.Camera, key: str, field: str) -> None:
    w, h = cam.spec["width"], cam.spec["height"]
    if (img.width, img.height) != (w, h):
        raise Invalid(f"image {img.id} is {img.width}x{img.height} px but camera {key!r} is {w}x{h} px",
                      field=field)


def _filename(given: str | None, role: str, img: m.Image, field: str) -> str:
    if given:
        return check_filename(given, field)
    return f"{role}/{img.sha256[:16]}.{EXTENSIONS[img.format]}"


def _ensure_object_camera(db: Session, sess: m.CalibrationSession, key: str) -> None:
    if any(c.key == key for c in sess.object.cameras):
        return
    cam = session_cameras(sess)[key]
    db.add(m.ObjectCamera(object_id=sess.object_id, key=key, camera_id=cam.id))


def prepare_chain_link(dbm: Database, session_id: int, body: s.ChainLinkIn):
    """Validate a chain link; returns what detection needs (image, camera, plates)."""
    with dbm.read() as db:
        sess = load_session(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        if body.plates[0] == body.plates[1]:
            raise Invalid("a chain image must link two different plates", field="plates")
        _plate_keys(sess, body.plates, "plates")
        cam = _camera_for(sess, body.camera, "camera")
        for oc in sess.object.cameras:
            if oc.key == body.camera and oc.camera_id != cam.id:  # pragma: no cover - by construction
                raise Conflict("camera differs from the object's", field="camera")
        img = _image_for(db, body.image_id, "image_id")
        _check_dims(img, cam, body.camera, "image_id")
        return img, cam, object_plates(sess.object)


def add_chain_link(dbm: Database, session_id: int, body: s.ChainLinkIn) -> int:
    """Add a chain image to the session's calibration object; returns its stable id.

    With ``body.replaces`` (the id of a stored chain image) the new image takes the old one's
    place and the old one is removed in the same transaction: a refused replacement leaves the
    stored image as it was (409 when the replaced image is no longer stored).
    """
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        img = _image_for(db, body.image_id, "image_id")
        _ensure_object_camera(db, sess, body.camera)
        rows = list(sess.object.chain)
        old = replaced_link(rows, body.replaces)
        pos = old.position if old is not None else len(rows)
        if old is not None:
            sess.object.chain.remove(old)
            db.flush()
        row = m.ChainLink(object_id=sess.object_id, position=pos, image_id=img.id,
                          filename=_filename(body.filename, "chain", img, "filename"),
                          camera_key=body.camera, plate_from=body.plates[0], plate_to=body.plates[1])
        db.add(row)
        db.flush()
        return row.id


def replaced_link(rows: list, replaces: int | None):
    """The stored chain image ``replaces`` names (None without one; 409 when it is gone)."""
    if replaces is None:
        return None
    old = next((r for r in rows if r.id == replaces), None)
    if old is None:
        raise Conflict(f"the chain image to replace (id {replaces}) is no longer stored: it was removed or "
                       "replaced by another change. Reload the session; nothing was changed",
                       field="replaces")
    return old


def _delete_positioned(rows: list, index: int, field: str, what: str, owner,
                       expected_id: int | None = None) -> None:
    gone = stored_item(rows, index, expected_id, what)
    owner.remove(gone)
    for k, r in enumerate(x for x in rows if x is not gone):
        r.position = k


def delete_chain_link(dbm: Database, session_id: int, index: int, expected_id: int | None = None) -> None:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        rows = list(sess.object.chain)
        _delete_positioned(rows, index, "index", "chain image", sess.object.chain, expected_id)


def set_nests(dbm: Database, session_id: int, body: s.NestsIn) -> None:
    """Set the nest centres in the reference plate (replaces any nest stereo)."""
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        obj = sess.object
        obj.nests.clear()
        obj.stereo_images.clear()
        obj.stereo_camera = None
        obj.nest_source = "plate"
        db.flush()
        for name, v in body.nests.items():
            mm = to_mm(v, body.units, field=f"nests.{name}")
            obj.nests.append(m.Nest(name=name, x_mm=mm[0], y_mm=mm[1], z_mm=mm[2]))


def set_nest_stereo(dbm: Database, session_id: int, body: s.NestStereoIn) -> None:
    """Measure the nests by stereo with this camera and reflector offset (keeps stereo images)."""
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        _camera_for(sess, body.camera, "camera")
        obj = sess.object
        obj.nests.clear()
        obj.nest_source = "stereo"
        obj.stereo_camera = body.camera
        obj.stereo_offset_mm = body.reflector_offset_mm
        _ensure_object_camera(db, sess, body.camera)


def prepare_stereo_image(dbm: Database, session_id: int, body: s.StereoImageIn):
    with dbm.read() as db:
        sess = load_session(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        if sess.object.nest_source != "stereo":
            raise Conflict("the nests are not measured by stereo; PUT /api/sessions/{id}/nest-stereo "
                           "first", field="session_id")
        key = body.camera or sess.object.stereo_camera
        cam = _camera_for(sess, key, "camera")
        img = _image_for(db, body.image_id, "image_id")
        _check_dims(img, cam, key, "image_id")
        return img, cam, object_plates(sess.object), key


def add_stereo_image(dbm: Database, session_id: int, body: s.StereoImageIn) -> int:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        img = _image_for(db, body.image_id, "image_id")
        if body.camera:
            _ensure_object_camera(db, sess, body.camera)
        pos = len(sess.object.stereo_images)
        row = m.StereoImage(object_id=sess.object_id, position=pos, image_id=img.id,
                            filename=_filename(body.filename, "nests", img, "filename"),
                            camera_key=body.camera, nests_px={k: list(v) for k, v in body.nests_px.items()})
        db.add(row)
        db.flush()
        return row.id


def delete_stereo_image(dbm: Database, session_id: int, index: int, expected_id: int | None = None) -> None:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        rows = list(sess.object.stereo_images)
        _delete_positioned(rows, index, "index", "stereo image", sess.object.stereo_images, expected_id)


def add_tracker_nests(dbm: Database, session_id: int, body: s.TrackerNestsIn) -> list[int]:
    """Store tracker readings of nests (the newest reading per nest name counts)."""
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        return [add_reading(db, role="nest", point_name=r.point_name, value=r.value, units=r.units,
                            measured_at=r.measured_at, object_id=sess.object_id).id
                for r in body.readings]


def delete_tracker_nest(dbm: Database, session_id: int, name: str, expected_id: int | None = None) -> int:
    """Remove every tracker reading of one nest from the session's object (404 when it has none);
    a new reading is added with POST .../tracker/nests. Returns how many rows were removed.

    ``expected_id``: the id of the nest's newest reading as the client saw it; 409 (nothing
    removed) when the nest has been entered again since, or its readings are already gone."""
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess, object_edit=True)
        nests = [r for r in sess.object.readings if r.role == "nest"]
        rows = [r for r in nests if r.point_name == name]
        if expected_id is not None and (not rows or rows[-1].id != expected_id):
            raise Conflict(f"the tracker reading of nest {name!r} you saw is no longer the stored one: "
                           + ("it was removed by another change" if not rows else "it was entered again since")
                           + ". Reload the session and check the readings", field="expected_id",
                           current=rows[-1].id if rows else None)
        if not rows:
            raise NotFound(f"no tracker reading of nest {name!r}; the object has readings of "
                           f"{sorted({r.point_name for r in nests}) or 'no nest'}", field="name")
        for r in rows:
            sess.object.readings.remove(r)
            db.delete(r)
        return len(rows)


def prepare_capture(dbm: Database, session_id: int, body: s.CaptureIn):
    with dbm.read() as db:
        sess = load_session(db, session_id)
        ensure_editable(db, sess)
        _plate_keys(sess, [body.plate], "plate")
        cam = _camera_for(sess, body.camera, "camera")
        img = _image_for(db, body.image_id, "image_id")
        _check_dims(img, cam, body.camera, "image_id")
        _pose_doc(body.robot_pose, "robot_pose")
        return img, cam, object_plates(sess.object)


def add_capture(dbm: Database, session_id: int, body: s.CaptureIn) -> int:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        img = _image_for(db, body.image_id, "image_id")
        pose = _pose_doc(body.robot_pose, "robot_pose")
        pos = len(sess.captures)
        rid = _pose_reading(db, sess, body.robot_pose, "capture", f"capture {pos + 1} reflector")
        row = m.CaptureRow(session_id=sess.id, position=pos, image_id=img.id,
                           filename=_filename(body.filename, "robot", img, "filename"),
                           camera_key=body.camera, plate_key=body.plate, robot_pose=pose, reading_id=rid)
        db.add(row)
        db.flush()
        return row.id


def delete_capture(dbm: Database, session_id: int, index: int, expected_id: int | None = None) -> None:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        rows = list(sess.captures)
        _delete_positioned(rows, index, "index", "capture", sess.captures, expected_id)


def _pose_reading(db: Session, sess: m.CalibrationSession, p: s.PoseIn, role: str, name: str) -> int | None:
    if p.reflector_tcs is None:
        return None
    return add_reading(db, role=role, point_name=p.point_name or name, value=p.reflector_tcs, units=p.units,
                       measured_at=p.measured_at, session_id=sess.id).id


def patch_capture(dbm: Database, session_id: int, index: int, body: s.CapturePatch,
                  expected_id: int | None = None) -> None:
    """Correct a stored capture's robot pose (a new tracker reading row; the old one stays)."""
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        row = stored_item(list(sess.captures), index, expected_id, "capture")
        row.robot_pose = _pose_doc(body.robot_pose, "robot_pose")
        row.reading_id = _pose_reading(db, sess, body.robot_pose, "capture", f"capture {index + 1} reflector")


def patch_shot(dbm: Database, session_id: int, index: int, body: s.ShotPatch,
               expected_id: int | None = None) -> None:
    """Correct a stored shot's reference-point pixel and/or robot pose."""
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        row = stored_item(list(sess.evaluation.shots) if sess.evaluation else [], index, expected_id, "shot")
        if body.point_px is not None:
            row.point_px = list(body.point_px)
        if body.robot_pose is not None:
            row.robot_pose = _pose_doc(body.robot_pose, "robot_pose")
            row.reading_id = _pose_reading(db, sess, body.robot_pose, "shot", f"shot {index + 1} reflector")


def set_reference_point(dbm: Database, session_id: int, body: s.ReferencePointIn) -> None:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        r = add_reading(db, role="reference_point", point_name=body.point_name, value=body.value,
                        units=body.units, measured_at=body.measured_at, session_id=sess.id)
        if sess.evaluation is None:
            sess.evaluation = m.EvaluationSet(session_id=sess.id)
        sess.evaluation.reference_point_tcs = r.mm
        sess.evaluation.reading_id = r.id


def add_shot(dbm: Database, session_id: int, body: s.ShotIn) -> int:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        pose = _pose_doc(body.robot_pose, "robot_pose")
        img = fname = None
        if body.camera is not None:
            _camera_for(sess, body.camera, "camera")
        if body.image_id is not None:
            img = _image_for(db, body.image_id, "image_id")
            key = body.camera or (sess.captures[0].camera_key if sess.captures else None)
            if key is not None:
                _check_dims(img, _camera_for(sess, key, "camera"), key, "image_id")
            fname = _filename(body.filename, "eval", img, "filename")
        if sess.evaluation is None:
            sess.evaluation = m.EvaluationSet(session_id=sess.id)
            db.flush()
        ev = sess.evaluation
        pos = len(ev.shots)
        rid = _pose_reading(db, sess, body.robot_pose, "shot", f"shot {pos + 1} reflector")
        row = m.ShotRow(position=pos, point_px=list(body.point_px), robot_pose=pose,
                        image_id=img.id if img else None, filename=fname, camera_key=body.camera, reading_id=rid)
        ev.shots.append(row)
        db.flush()
        return row.id


def delete_shot(dbm: Database, session_id: int, index: int, expected_id: int | None = None) -> None:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        rows = list(sess.evaluation.shots) if sess.evaluation else []
        _delete_positioned(rows, index, "index", "shot", sess.evaluation.shots if sess.evaluation else [],
                           expected_id)


def add_heading_reading(dbm: Database, session_id: int, body: s.HeadingReadingIn) -> int:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        return add_reading(db, role="heading", point_name=body.point_name, value=body.reflector_tcs,
                           units=body.units, imu_yaw_deg=body.imu_yaw_deg, measured_at=body.measured_at,
                           session_id=sess.id).id


def upload_image(dbm: Database, data: bytes) -> s.ImageOut:
    """Check and store an uploaded image (identical bytes are stored once).

    The decode holds the memory budget (:func:`chaincal.service.images.memory_budget`) until its
    pixels are in the bounded cache; the row is written after that."""
    with memory_budget().hold(decode_cost(data)):
        info = inspect_image(data, field="file")
        decoded_cache.put(info.sha256, info.pixels)
        info.pixels = None  # type: ignore[assignment]
    with dbm.write() as db:
        row, created = store_image(db, info, data)
        out = s.ImageOut(id=row.id, sha256=row.sha256, format=row.format, byte_size=row.byte_size,
                         width=row.width, height=row.height, channels=row.channels,
                         bit_depth=row.bit_depth, created_at=row.created_at, deduplicated=not created)
    return out


def software() -> dict:
    return {"name": "chaincal", "version": __version__}
