"""Catalogue: cameras, plates, robots, calibration objects; health."""

from __future__ import annotations

from fastapi import APIRouter, Request
from sqlalchemy import select

from ... import __version__
from .. import history, presenters, store
from .. import models as m
from .. import schemas as s
from ..db import current_revision
from ..errors import NotFound
from .deps import DbDep

router = APIRouter(tags=["catalogue"])
ERR = {404: {"model": s.ErrorBody}}


def _get(db, model, id_, field, what):
    row = db.get(model, id_)
    if row is None:
        raise NotFound(f"no {what} with id {id_}", field=field)
    return row


@router.get("/health", response_model=s.Health, summary="Liveness, version and database revision")
def health(request: Request, dbm: DbDep) -> s.Health:
    pool = getattr(request.app.state, "pool", None)
    return s.Health(status="ok", version=__version__, database=dbm.engine.url.get_backend_name(),
                    revision=current_revision(dbm.settings), workers=pool.n if pool else 0)


@router.get("/cameras", response_model=list[s.CameraOut])
def list_cameras(dbm: DbDep) -> list[s.CameraOut]:
    with dbm.read() as db:
        return [presenters.camera_out(c) for c in db.scalars(select(m.Camera).order_by(m.Camera.id))]


@router.post("/cameras", status_code=201, response_model=s.CameraOut,
             summary="Register camera intrinsics (identical name and intrinsics give the same row)")
def create_camera(body: s.CameraIn, dbm: DbDep) -> s.CameraOut:
    with dbm.write() as db:
        return presenters.camera_out(store.camera_row(db, body.name, body.spec))


@router.get("/cameras/{camera_id}", response_model=s.CameraOut, responses=ERR)
def get_camera(camera_id: int, dbm: DbDep) -> s.CameraOut:
    with dbm.read() as db:
        return presenters.camera_out(_get(db, m.Camera, camera_id, "camera_id", "camera"))


@router.get("/plates", response_model=list[s.PlateOut])
def list_plates(dbm: DbDep) -> list[s.PlateOut]:
    with dbm.read() as db:
        return [presenters.plate_out(p) for p in db.scalars(select(m.Plate).order_by(m.Plate.id))]


@router.post("/plates", status_code=201, response_model=s.PlateOut)
def create_plate(body: s.PlateIn, dbm: DbDep) -> s.PlateOut:
    with dbm.write() as db:
        return presenters.plate_out(store.plate_row(db, body.name, body.spec))


@router.get("/plates/{plate_id}", response_model=s.PlateOut, responses=ERR)
def get_plate(plate_id: int, dbm: DbDep) -> s.PlateOut:
    with dbm.read() as db:
        return presenters.plate_out(_get(db, m.Plate, plate_id, "plate_id", "plate"))


@router.get("/robots", response_model=list[s.RobotOut])
def list_robots(dbm: DbDep) -> list[s.RobotOut]:
    with dbm.read() as db:
        return [presenters.robot_out(r) for r in db.scalars(select(m.Robot).order_by(m.Robot.id))]


@router.post("/robots", status_code=201, response_model=s.RobotOut)
def create_robot(body: s.RobotIn, dbm: DbDep) -> s.RobotOut:
    with dbm.write() as db:
        return presenters.robot_out(store.robot_row(db, body.name, store.to_mm(body.reflector_rcs, body.units, field="reflector_rcs"),
                                               body.floor_tilt_sigma_deg, body.imu_tilt_sigma_deg))


@router.get("/robots/{robot_id}/history", response_model=s.RobotHistory, responses=ERR,
            summary="The robot's calibrations over time: H_ccs_rcs, its sigma, the drift against "
                    "the first (robot rows of the same name are one robot)")
def get_robot_history(robot_id: int, dbm: DbDep) -> s.RobotHistory:
    with dbm.read() as db:
        return history.robot_history(db, robot_id)


@router.get("/robots/{robot_id}", response_model=s.RobotOut, responses=ERR)
def get_robot(robot_id: int, dbm: DbDep) -> s.RobotOut:
    with dbm.read() as db:
        return presenters.robot_out(_get(db, m.Robot, robot_id, "robot_id", "robot"))


@router.get("/objects", response_model=list[s.ObjectSummary],
            summary="Calibration objects (reuse one for another robot with POST /api/sessions object_id)")
def list_objects(dbm: DbDep) -> list[s.ObjectSummary]:
    with dbm.read() as db:
        return [presenters.object_summary(db, o) for o in db.scalars(
            select(m.CalibrationObject).order_by(m.CalibrationObject.id.desc()))]


@router.get("/objects/{object_id}", response_model=s.ObjectOut, responses=ERR)
def get_object(object_id: int, dbm: DbDep) -> s.ObjectOut:
    with dbm.read() as db:
        return presenters.object_out(db, _get(db, m.CalibrationObject, object_id, "object_id", "calibration object"))
