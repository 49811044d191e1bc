"""Session creation, revisions and finalisation."""

from __future__ import annotations

import json
import unicodedata

from sqlalchemy import select
from sqlalchemy.orm import Session

from ...checks import failing
from .. import models as m
from .. import schemas as s
from ..db import Database
from ..errors import Conflict, Invalid
from .common import camera_row, ensure_editable, get_or_404, is_finalised, load_session, load_session_for_write, plate_row, robot_row, same_camera, to_mm
from .staleness import result_changes



# ------------------------------------------------------------------------------------------
# Session creation, revisions, finalisation
# ------------------------------------------------------------------------------------------
def create_session(dbm: Database, body: s.SessionCreate) -> int:
    """Create a session (and its robot and calibration object unless existing ones are named)."""
    with dbm.write() as db:
        if body.robot_id is not None:
            robot = get_or_404(db, m.Robot, body.robot_id, "robot_id", "robot")
        else:
            robot = robot_row(db, body.robot.name, to_mm(body.robot.reflector_rcs, body.robot.units, field="robot.reflector_rcs"),
                              body.robot.floor_tilt_sigma_deg, body.robot.imu_tilt_sigma_deg)
        if body.object_id is not None:
            obj = get_or_404(db, m.CalibrationObject, body.object_id, "object_id", "calibration object")
        else:
            obj = m.CalibrationObject(name=body.object_name or body.name,
                                      reference_plate=body.reference_plate)
            db.add(obj)
            db.flush()
            for k, spec in body.plates.items():
                db.add(m.ObjectPlate(object_id=obj.id, key=k, plate_id=plate_row(db, k, spec).id))
        sess = m.CalibrationSession(name=body.name, robot_id=robot.id, object_id=obj.id)
        db.add(sess)
        db.flush()
        for k, c in body.cameras.items():
            if isinstance(c, s.CameraRef):
                cam = get_or_404(db, m.Camera, c.camera_id, f"cameras.{k}.camera_id", "camera")
            else:
                cam = camera_row(db, k, c)
            db.add(m.SessionCamera(session_id=sess.id, key=k, camera_id=cam.id))
        return sess.id


def update_session(dbm: Database, session_id: int, body: s.SessionPatch) -> None:
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        if "name" in body.model_fields_set:
            sess.name = body.name
        if body.robot_id is not None:
            sess.robot_id = get_or_404(db, m.Robot, body.robot_id, "robot_id", "robot").id


def add_camera(dbm: Database, session_id: int, key: str, spec: s.CameraSpec | s.CameraRef) -> None:
    """Add or replace a camera of the session (not one the calibration object already uses)."""
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        ensure_editable(db, sess)
        cam = (get_or_404(db, m.Camera, spec.camera_id, "camera_id", "camera")
               if isinstance(spec, s.CameraRef) else camera_row(db, key, spec))
        for oc in sess.object.cameras:
            if oc.key == key and oc.camera_id != cam.id and not same_camera(oc.camera.spec, cam.spec):
                raise Conflict(f"camera {key!r} is used by the calibration object with other "
                               "intrinsics; give the new camera another name", field="key")
        for sc in sess.cameras:
            if sc.key == key:
                sc.camera_id = cam.id
                break
        else:
            db.add(m.SessionCamera(session_id=sess.id, key=key, camera_id=cam.id))


def _clone_object(db: Session, obj: m.CalibrationObject) -> m.CalibrationObject:
    new = m.CalibrationObject(name=obj.name, reference_plate=obj.reference_plate,
                              nest_source=obj.nest_source, stereo_camera=obj.stereo_camera,
                              stereo_offset_mm=obj.stereo_offset_mm, parent_id=obj.id)
    db.add(new)
    db.flush()
    for p in obj.plates:
        db.add(m.ObjectPlate(object_id=new.id, key=p.key, plate_id=p.plate_id))
    for c in obj.cameras:
        db.add(m.ObjectCamera(object_id=new.id, key=c.key, camera_id=c.camera_id))
    for c in obj.chain:
        db.add(m.ChainLink(object_id=new.id, position=c.position, image_id=c.image_id, filename=c.filename,
                           camera_key=c.camera_key, plate_from=c.plate_from, plate_to=c.plate_to))
    for n in obj.nests:
        db.add(m.Nest(object_id=new.id, name=n.name, x_mm=n.x_mm, y_mm=n.y_mm, z_mm=n.z_mm))
    for si in obj.stereo_images:
        db.add(m.StereoImage(object_id=new.id, position=si.position, image_id=si.image_id,
                             filename=si.filename, camera_key=si.camera_key, nests_px=dict(si.nests_px)))
    for r in obj.readings:
        db.add(_copy_reading(r, object_id=new.id))
    return new


def _copy_reading(r: m.TrackerReading, **where) -> m.TrackerReading:
    return m.TrackerReading(role=r.role, point_name=r.point_name, value=list(r.value), units=r.units,
                            x_mm=r.x_mm, y_mm=r.y_mm, z_mm=r.z_mm, imu_yaw_deg=r.imu_yaw_deg,
                            measured_at=r.measured_at, **where)


def revise_session(dbm: Database, session_id: int) -> int:
    """A new editable revision of a session: a copy of its inputs (and of its object)."""
    with dbm.write() as db:
        old = load_session(db, session_id)
        obj = _clone_object(db, old.object)
        new = m.CalibrationSession(name=old.name, robot_id=old.robot_id, object_id=obj.id,
                                   revision=old.revision + 1, parent_id=old.id,
                                   imported_session_json=old.imported_session_json)  # its settings
        db.add(new)
        db.flush()
        for c in old.cameras:
            db.add(m.SessionCamera(session_id=new.id, key=c.key, camera_id=c.camera_id))
        reading_ids: dict[int, int] = {}
        for r in old.readings:
            nr = _copy_reading(r, session_id=new.id)
            db.add(nr)
            db.flush()
            reading_ids[r.id] = nr.id
        for c in old.captures:
            db.add(m.CaptureRow(session_id=new.id, position=c.position, image_id=c.image_id,
                                filename=c.filename, camera_key=c.camera_key, plate_key=c.plate_key,
                                robot_pose=dict(c.robot_pose), reading_id=reading_ids.get(c.reading_id)))
        if old.evaluation is not None:
            ev = m.EvaluationSet(session_id=new.id, reference_point_tcs=old.evaluation.reference_point_tcs,
                                 reading_id=reading_ids.get(old.evaluation.reading_id))
            db.add(ev)
            db.flush()
            for sh in old.evaluation.shots:
                db.add(m.ShotRow(evaluation_id=ev.id, position=sh.position, point_px=list(sh.point_px),
                                 robot_pose=dict(sh.robot_pose), image_id=sh.image_id, filename=sh.filename,
                                 camera_key=sh.camera_key, reading_id=reading_ids.get(sh.reading_id)))
        return new.id


def finalise_session(dbm: Database, session_id: int, body: s.FinaliseIn) -> None:
    """Mark a session immutable with an accepted result (default: its latest)."""
    with dbm.write() as db:
        sess = load_session_for_write(db, session_id)
        if is_finalised(db, sess.id):
            raise Conflict(f"session {session_id} is already finalised", field="session_id")
        if body.result_id is not None:
            res = get_or_404(db, m.Result, body.result_id, "result_id", "result")
            if res.session_id != sess.id:
                raise Invalid(f"result {res.id} belongs to session {res.session_id}, not {sess.id}",
                              field="result_id")
        else:
            res = db.scalar(select(m.Result).where(m.Result.session_id == sess.id)
                            .order_by(m.Result.id.desc()).limit(1))
            if res is None:
                raise Conflict(f"session {session_id} has no result yet; run it first "
                               f"(POST /api/sessions/{session_id}/run)", field="session_id")
        changes = result_changes(db, sess, res)
        if changes:
            raise Conflict(f"result {res.id} was computed from other inputs than the session's now ("
                           + "; ".join(changes[:6]) + ("; ..." if len(changes) > 6 else "")
                           + "); run the calibration again and finalise the new result",
                           field="result_id", result_id=res.id, changes=changes)
        reason = visible_text(body.override_reason)
        bad = failing_checks(res.document)
        if bad and reason is None:
            names = ", ".join(f"{c.get('id')} ({c.get('field')})" for c in bad)
            raise Conflict(f"result {res.id} has {len(bad)} failing check(s): {names}; fix the inputs and "
                           "run again, or give override_reason saying why the result is accepted anyway (visible "
                           "text: blanks and invisible characters alone are no reason)",
                           field="override_reason", result_id=res.id, checks=bad)
        db.add(m.Finalisation(session_id=sess.id, result_id=res.id, note=body.note,
                              override_reason=reason))


#: Unicode categories that show nothing by themselves: controls, format characters, separators,
#: combining marks, private use, unassigned
_INVISIBLE = {"Cc", "Cf", "Zs", "Zl", "Zp", "Mn", "Me", "Co", "Cn"}


def visible_text(text: str | None) -> str | None:
    """``text`` without surrounding blanks, or None when nothing in it is visible: only white
    space, format characters (zero-width space U+200B, joiners, BOM) or control characters."""
    text = (text or "").strip()
    visible = any(not c.isspace() and unicodedata.category(c) not in _INVISIBLE for c in text)
    return text if visible else None


def failing_checks(document: str | dict) -> list[dict]:
    """The failing checks of a stored result document (older results have none)."""

    doc = json.loads(document) if isinstance(document, str) else document
    checks = doc.get("checks") if isinstance(doc, dict) else None
    return failing(checks if isinstance(checks, list) else [])
