"""Small helpers, the catalogue (images, cameras, plates, robots) and loading a session."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from datetime import UTC
from pathlib import Path, PurePosixPath
from typing import Any

from sqlalchemy import func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, selectinload, undefer

from ...bundle import IMAGE_SUFFIXES, CameraSpec
from ...targets import PlateSpec
from .. import models as m
from .. import schemas as s
from ..errors import Conflict, Invalid, NotFound
from ..images import ImageInfo



# ------------------------------------------------------------------------------------------
# Small helpers
# ------------------------------------------------------------------------------------------
def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces) for fingerprints."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def fingerprint(obj: Any) -> str:
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()


#: Largest length accepted anywhere [mm] (10 km): beyond it a value is a typo or a unit slip, and
#: 1e308 in inches would overflow to infinity on conversion.
MAX_LENGTH_MM = 1e7


def to_mm(value: Iterable[float], units: str, field: str = "value") -> list[float]:
    """Convert a length vector from ``units`` (mm, m, in) to millimetres.

    Raises
    ------
    Invalid
        A converted value beyond :data:`MAX_LENGTH_MM` (or not finite), naming ``field``.
    """
    f = s.UNIT_MM[units]
    out = [float(v) * f for v in value]
    for v, mm in zip(value, out):
        if not abs(mm) <= MAX_LENGTH_MM:
            raise Invalid(f"{field}: {v} {units} is {mm:.6g} mm, beyond {MAX_LENGTH_MM:.0f} mm (10 km); "
                          "check the value and its units", field=field, value=float(v), units=units)
    return out


def naive_utc(dt):
    """A datetime as the store keeps it (naive UTC); None stays None."""
    if dt is None:
        return None
    return dt.astimezone(UTC).replace(tzinfo=None) if dt.tzinfo else dt


def check_filename(name: str, field: str) -> str:
    """A safe relative image path inside a bundle, or a 422 naming ``field``."""
    p = PurePosixPath(name.replace("\\", "/"))
    if not name or p.is_absolute() or ".." in p.parts or (p.parts and ":" in p.parts[0]) \
            or name.strip() != name or p.name == "session.json":
        raise Invalid(f"file name {name!r} must be a relative path inside the bundle, "
                      "without '..', e.g. chain/01.png", field=field)
    if not name.lower().endswith(IMAGE_SUFFIXES):
        raise Invalid(f"file name {name!r} must end in one of {', '.join(IMAGE_SUFFIXES)}", field=field)
    return str(p)


# ------------------------------------------------------------------------------------------
# Catalogue: images, cameras, plates, robots
# ------------------------------------------------------------------------------------------
def store_image(db: Session, info: ImageInfo, data: bytes) -> tuple[m.Image, bool]:
    """The image row for ``data``, inserting it unless identical bytes are stored (dedup)."""
    row = db.scalar(select(m.Image).where(m.Image.sha256 == info.sha256))
    if row is not None:
        return row, False
    row = m.Image(sha256=info.sha256, format=info.format, byte_size=info.byte_size, width=info.width,
                  height=info.height, channels=info.channels, bit_depth=info.bit_depth, data=data)
    try:
        with db.begin_nested():
            db.add(row)
            db.flush()
    except IntegrityError:  # a concurrent upload of the same bytes won (PostgreSQL)
        row = db.scalar(select(m.Image).where(m.Image.sha256 == info.sha256))
        return row, False
    return row, True


def store_image_file(db: Session, info: ImageInfo, path) -> tuple[int, bool]:
    """Like :func:`store_image` for bytes in the file ``path``: the image row's id and whether it
    was inserted. On SQLite the bytes are streamed into the row 1 MB at a time (incremental blob
    I/O), so a 192 MB image costs no 192 MB of memory (a plain insert holds three copies: the
    bytes, the bound parameter, the record); other stores get the bytes in one piece."""

    if db.get_bind().dialect.name != "sqlite":
        row, created = store_image(db, info, Path(path).read_bytes())
        return row.id, created
    found = db.scalar(select(m.Image.id).where(m.Image.sha256 == info.sha256))
    if found is not None:
        return found, False
    image_id = db.execute(insert(m.Image).values(
        sha256=info.sha256, format=info.format, byte_size=info.byte_size, width=info.width,
        height=info.height, channels=info.channels, bit_depth=info.bit_depth,
        data=func.zeroblob(info.byte_size), created_at=m.utcnow())).inserted_primary_key[0]
    raw = db.connection().connection.driver_connection  # the transaction's sqlite3 connection
    with raw.blobopen("images", "data", image_id) as blob, open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            blob.write(chunk)
    return image_id, True


def same_camera(a: dict, b: dict) -> bool:
    """Two stored camera specifications describe the same camera: model, size, K and distortion
    (missing trailing distortion coefficients count as 0); where the intrinsics came from
    (``source``) does not matter."""
    def key(c: dict):
        dist = [float(x) for x in c.get("dist") or []]
        while dist and dist[-1] == 0.0:
            dist.pop()
        return (c.get("model", "opencv"), int(c["width"]), int(c["height"]),
                [[float(x) for x in row] for row in c["K"]], dist)
    return key(a) == key(b)


def camera_row(db: Session, name: str, spec: CameraSpec) -> m.Camera:
    """The camera row with this name and intrinsics (created if new)."""
    doc = spec.model_dump(mode="json")
    fp = fingerprint({"name": name, "spec": doc})
    row = db.scalar(select(m.Camera).where(m.Camera.fingerprint == fp))
    if row is None:
        row = m.Camera(name=name, spec=doc, source=spec.source, fingerprint=fp)
        db.add(row)
        db.flush()
    return row


def plate_row(db: Session, name: str, spec: PlateSpec) -> m.Plate:
    """The plate row with this name and specification (created if new)."""
    doc = spec.model_dump(mode="json")
    fp = fingerprint({"name": name, "spec": doc})
    row = db.scalar(select(m.Plate).where(m.Plate.fingerprint == fp))
    if row is None:
        row = m.Plate(name=name, spec=doc, fingerprint=fp)
        db.add(row)
        db.flush()
    return row


def robot_row(db: Session, name: str | None, reflector_rcs: list[float],
              floor_tilt_sigma_deg: float | None = None, imu_tilt_sigma_deg: float | None = None) -> m.Robot:
    """A robot with this name, lever arm [mm] and tilt sigmas [deg]: the existing one or a new row."""
    if name is not None:
        for r in db.scalars(select(m.Robot).where(m.Robot.name == name)):
            if (list(r.reflector_rcs) == list(reflector_rcs) and r.floor_tilt_sigma_deg == floor_tilt_sigma_deg
                    and r.imu_tilt_sigma_deg == imu_tilt_sigma_deg):
                return r
    row = m.Robot(name=name, reflector_rcs=list(reflector_rcs), floor_tilt_sigma_deg=floor_tilt_sigma_deg,
                  imu_tilt_sigma_deg=imu_tilt_sigma_deg)
    db.add(row)
    db.flush()
    return row


def get_or_404(db: Session, model, id_: int, field: str, what: str):
    row = db.get(model, id_)
    if row is None:
        raise NotFound(f"no {what} with id {id_}", field=field)
    return row


def add_reading(db: Session, *, role: str, point_name: str, value, units: str,
                object_id: int | None = None, session_id: int | None = None,
                imu_yaw_deg: float | None = None, measured_at=None) -> m.TrackerReading:
    """Store one tracker reading as entered, with its millimetre value."""
    mm = to_mm(value, units, field=point_name)
    row = m.TrackerReading(object_id=object_id, session_id=session_id, role=role,
                           point_name=point_name, value=[float(v) for v in value], units=units,
                           x_mm=mm[0], y_mm=mm[1], z_mm=mm[2], imu_yaw_deg=imu_yaw_deg,
                           measured_at=naive_utc(measured_at))
    db.add(row)
    db.flush()
    return row


# ------------------------------------------------------------------------------------------
# Loading a session
# ------------------------------------------------------------------------------------------
def _session_loads():
    """Loader options of a session with everything the bundle needs."""
    return (
        selectinload(m.CalibrationSession.robot),
        selectinload(m.CalibrationSession.cameras).selectinload(m.SessionCamera.camera),
        selectinload(m.CalibrationSession.captures),
        selectinload(m.CalibrationSession.readings),
        selectinload(m.CalibrationSession.evaluation).selectinload(m.EvaluationSet.shots),
        selectinload(m.CalibrationSession.object).selectinload(m.CalibrationObject.plates)
        .selectinload(m.ObjectPlate.plate),
        selectinload(m.CalibrationSession.object).selectinload(m.CalibrationObject.cameras)
        .selectinload(m.ObjectCamera.camera),
        selectinload(m.CalibrationSession.object).selectinload(m.CalibrationObject.chain),
        selectinload(m.CalibrationSession.object).selectinload(m.CalibrationObject.nests),
        selectinload(m.CalibrationSession.object).selectinload(m.CalibrationObject.stereo_images),
        selectinload(m.CalibrationSession.object).selectinload(m.CalibrationObject.readings),
    )


def load_session(db: Session, session_id: int) -> m.CalibrationSession:
    """A session with everything the bundle needs, or 404."""
    q = select(m.CalibrationSession).where(m.CalibrationSession.id == session_id).options(*_session_loads())
    row = db.scalar(q)
    if row is None:
        raise NotFound(f"no session with id {session_id}", field="session_id")
    return row


def load_session_for_write(db: Session, session_id: int) -> m.CalibrationSession:
    """:func:`load_session` inside a write transaction, with the session's and its calibration
    object's rows locked first (``SELECT ... FOR UPDATE`` on PostgreSQL; SQLite's ``BEGIN
    IMMEDIATE`` already serialises writers). Two concurrent edits of one session (or of one
    object shared by sessions) then run one after the other, each seeing what the other wrote,
    so a delete or an edit addressed by a stable id is applied once and the other answers 409
    on both stores."""
    obj_id = db.scalar(select(m.CalibrationSession.object_id)
                       .where(m.CalibrationSession.id == session_id).with_for_update())
    if obj_id is None:
        raise NotFound(f"no session with id {session_id}", field="session_id")
    db.execute(select(m.CalibrationObject.id).where(m.CalibrationObject.id == obj_id).with_for_update())
    return load_session(db, session_id)


def stored_item(rows: list, index: int, expected_id: int | None, what: str):
    """The item at ``index`` of a positioned list (chain images, captures, shots, stereo images).

    Parameters
    ----------
    rows : the list in its stored order.
    index : 0-based position the client addressed.
    expected_id : the item's stable id as the client saw it; when given and the item at
        ``index`` is another one (the list changed since the client read it), the request is
        refused with 409 and the item is not touched.
    what : the item's name in messages ("capture").

    Raises
    ------
    NotFound
        No item at ``index`` (without ``expected_id``).
    Conflict
        ``expected_id`` is no longer stored, or is now at another position.
    """
    if expected_id is not None:
        pos = next((k for k, r in enumerate(rows) if r.id == expected_id), None)
        now = [{"index": k, "id": r.id, "filename": getattr(r, "filename", None)} for k, r in enumerate(rows)]
        if pos is None:
            raise Conflict(f"the {what} you chose (number {index + 1}) is no longer stored: it was removed "
                           f"or replaced by another change since you loaded the list. Reload the session and "
                           f"check the {what}s before trying again", field="expected_id", current=now)
        if pos != index:
            raise Conflict(f"the {what} you chose as number {index + 1} is now number {pos + 1}: the list "
                           f"changed since you loaded it. Reload the session and try again",
                           field="expected_id", current=now)
    if not 0 <= index < len(rows):
        raise NotFound(f"no {what} with index {index}; there are {len(rows)}", field="index")
    return rows[index]
def load_sessions(db: Session, session_ids: Iterable[int], *, fresh: bool = False) -> list[m.CalibrationSession]:
    """Several sessions loaded as :func:`load_session` does, in a dozen queries whatever their
    number (ordered by id; unknown ids are left out). ``fresh``: read the rows again even when
    the session holds them already (after a flush)."""
    ids = sorted(set(session_ids))
    if not ids:
        return []
    q = (select(m.CalibrationSession).where(m.CalibrationSession.id.in_(ids))
         .order_by(m.CalibrationSession.id)
         .options(undefer(m.CalibrationSession.imported_session_json), *_session_loads()))
    if fresh:
        q = q.execution_options(populate_existing=True)
    return list(db.scalars(q))


def is_finalised(db: Session, session_id: int) -> bool:
    return db.get(m.Finalisation, session_id) is not None


def object_frozen(db: Session, object_id: int) -> bool:
    """An object is frozen once any session using it is finalised."""
    q = (select(func.count()).select_from(m.Finalisation)
         .join(m.CalibrationSession, m.CalibrationSession.id == m.Finalisation.session_id)
         .where(m.CalibrationSession.object_id == object_id))
    return bool(db.scalar(q))


def ensure_editable(db: Session, sess: m.CalibrationSession, *, object_edit: bool = False) -> None:
    """Refuse (409) edits of a finalised session or of a frozen calibration object."""
    if is_finalised(db, sess.id):
        raise Conflict(f"session {sess.id} is finalised and cannot change; create a new revision "
                       f"with POST /api/sessions/{sess.id}/revisions", field="session_id")
    if object_edit and object_frozen(db, sess.object_id):
        raise Conflict(f"calibration object {sess.object_id} is used by a finalised session and cannot "
                       f"change; create a new revision with POST /api/sessions/{sess.id}/revisions "
                       "(it copies the object)", field="object_id")


def session_cameras(sess: m.CalibrationSession) -> dict[str, m.Camera]:
    """Cameras of a session by name: the object's, then the session's own."""
    out = {c.key: c.camera for c in sess.object.cameras}
    for c in sess.cameras:
        out.setdefault(c.key, c.camera)
    return out


def object_plates(obj: m.CalibrationObject) -> dict[str, m.Plate]:
    return {p.key: p.plate for p in obj.plates}


def latest_by_name(readings: Iterable[m.TrackerReading], role: str) -> dict[str, list[float]]:
    """Newest reading per point name (in order of first appearance), in mm."""
    out: dict[str, list[float]] = {}
    for r in readings:
        if r.role == role:
            out[r.point_name] = r.mm
    return out
