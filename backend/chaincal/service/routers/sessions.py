"""Sessions and the step-by-step calibration API.

The order a wizard or a robot follows: create the session (robot, cameras, plates), add chain
images (each answered with the plates found), set the nests (in the reference plate, or by
stereo images), enter the tracker readings of the nests, add robot captures with their poses,
optionally an evaluation reference point and shots, then ``POST /api/sessions/{id}/run``.
"""

from __future__ import annotations

from datetime import datetime

from fastapi import APIRouter, Body, Query, Response

from .. import models as m
from .. import schemas as s
from .. import presenters, steps, store
from ..db import Database
from .deps import DbDep

router = APIRouter(tags=["sessions"])
EXPECTED = ("The item's stable id as last seen (its `id`); when the item at this index is another one "
            "(the list changed since), the request is refused with 409 and nothing changes")
ERR = {404: {"model": s.ErrorBody}, 409: {"model": s.ErrorBody}, 422: {"model": s.ErrorBody}}


def _detail(dbm: Database, session_id: int) -> s.SessionDetail:
    with dbm.read() as db:
        return presenters.session_detail(db, store.load_session(db, session_id))


@router.get("/sessions", response_model=list[s.SessionSummary], summary="List sessions, newest first",
            description="One page of session summaries. Page on with `before_id` set to the last id "
                        "of a page (keyset: stable while sessions are added), or with `offset`. The "
                        "`X-Next-Before-Id` header gives the `before_id` of the next page when there is one.")
def list_sessions(dbm: DbDep, response: Response,
                  robot_id: int | None = Query(None, description="Only this robot"),
                  robot: str | None = Query(None, description="Robot name contains this text"),
                  state: s.SessionState | None = Query(None),
                  created_after: datetime | None = Query(None, description="ISO 8601"),
                  created_before: datetime | None = Query(None, description="ISO 8601"),
                  before_id: int | None = Query(None, ge=1, le=2**63 - 1, description="Only sessions with a smaller id "
                                                "(the last id of the previous page)"),
                  limit: int = Query(200, ge=1, le=1000), offset: int = Query(0, ge=0)) -> list[s.SessionSummary]:
    with dbm.read() as db:
        rows = presenters.list_sessions(db, robot_id=robot_id, robot=robot, state=state,
                                   created_after=created_after, created_before=created_before,
                                   before_id=before_id, limit=limit + 1, offset=offset)
    if len(rows) > limit:
        rows = rows[:limit]
        response.headers["X-Next-Before-Id"] = str(rows[-1].id)
    return rows


@router.post("/sessions", status_code=201, response_model=s.SessionDetail, responses=ERR,
             summary="Create a session: robot, cameras, and new plates or an existing object")
def create_session(body: s.SessionCreate, dbm: DbDep) -> s.SessionDetail:
    return _detail(dbm, store.create_session(dbm, body))


@router.get("/sessions/{session_id}", response_model=s.SessionDetail, responses=ERR,
            summary="Everything about a session, with what is complete and what is missing")
def get_session(session_id: int, dbm: DbDep) -> s.SessionDetail:
    return _detail(dbm, session_id)


@router.patch("/sessions/{session_id}", response_model=s.SessionDetail, responses=ERR)
def patch_session(session_id: int, body: s.SessionPatch, dbm: DbDep) -> s.SessionDetail:
    store.update_session(dbm, session_id, body)
    return _detail(dbm, session_id)


@router.get("/sessions/{session_id}/completeness", response_model=s.Completeness, responses=ERR,
            summary="What the session still needs before it can run")
def get_completeness(session_id: int, dbm: DbDep) -> s.Completeness:
    with dbm.read() as db:
        return store.completeness(store.load_session(db, session_id))


@router.put("/sessions/{session_id}/cameras/{key}", response_model=s.SessionDetail, responses=ERR,
            summary="Add or replace a camera of the session")
def put_camera(dbm: DbDep, session_id: int, key: s.Name,
               body: s.CameraSpec | s.CameraRef = Body(...)) -> s.SessionDetail:
    store.add_camera(dbm, session_id, key, body)
    return _detail(dbm, session_id)


# --- calibration object: chain, nests, tracker ------------------------------------------
@router.post("/sessions/{session_id}/chain", status_code=201, response_model=s.ChainLinkOut, responses=ERR,
             summary="Add a chain image (uploaded with POST /api/images); answers with the plates found")
def add_chain_link(session_id: int, body: s.ChainLinkIn, dbm: DbDep) -> s.ChainLinkOut:
    return steps.add_chain_link(dbm, session_id, body)


@router.delete("/sessions/{session_id}/chain/{index}", status_code=204, responses=ERR)
def delete_chain_link(dbm: DbDep, session_id: int, index: int, expected_id: int | None = Query(None,
                      description=EXPECTED)) -> Response:
    store.delete_chain_link(dbm, session_id, index, expected_id)
    return Response(status_code=204)


@router.put("/sessions/{session_id}/nests", response_model=s.ObjectOut, responses=ERR,
            summary="Set the nest centres in the reference plate (units converted to mm)")
def put_nests(session_id: int, body: s.NestsIn, dbm: DbDep) -> s.ObjectOut:
    store.set_nests(dbm, session_id, body)
    return _detail(dbm, session_id).object


@router.put("/sessions/{session_id}/nest-stereo", response_model=s.ObjectOut, responses=ERR,
            summary="Measure the nests by stereo images of the reference plate")
def put_nest_stereo(session_id: int, body: s.NestStereoIn, dbm: DbDep) -> s.ObjectOut:
    store.set_nest_stereo(dbm, session_id, body)
    return _detail(dbm, session_id).object


@router.post("/sessions/{session_id}/nest-stereo/images", status_code=201, response_model=s.StereoImageOut,
             responses=ERR, summary="Add a stereo image with the nests' pixel centres")
def add_stereo_image(session_id: int, body: s.StereoImageIn,
                     dbm: DbDep) -> s.StereoImageOut:
    return steps.add_stereo_image(dbm, session_id, body)


@router.delete("/sessions/{session_id}/nest-stereo/images/{index}", status_code=204, responses=ERR)
def delete_stereo_image(dbm: DbDep, session_id: int, index: int, expected_id: int | None = Query(None,
                        description=EXPECTED)) -> Response:
    store.delete_stereo_image(dbm, session_id, index, expected_id)
    return Response(status_code=204)


@router.post("/sessions/{session_id}/tracker/nests", status_code=201, response_model=list[s.ReadingOut],
             responses=ERR, summary="Enter tracker readings of the nests (value, units, time, name)")
def add_tracker_nests(session_id: int, body: s.TrackerNestsIn,
                      dbm: DbDep) -> list[s.ReadingOut]:
    ids = store.add_tracker_nests(dbm, session_id, body)
    with dbm.read() as db:
        return [presenters.reading_out(db.get(m.TrackerReading, i)) for i in ids]


@router.delete("/sessions/{session_id}/tracker/nests/{name}", status_code=204, responses=ERR,
               summary="Remove the tracker readings of one nest (add a new one with POST .../tracker/nests)")
def delete_tracker_nest(dbm: DbDep, session_id: int, name: s.Name, expected_id: int | None = Query(None, description=(
        "The id of the nest's newest reading as last seen; 409 when it was entered again or removed since"))
                        ) -> Response:
    store.delete_tracker_nest(dbm, session_id, name, expected_id)
    return Response(status_code=204)


@router.get("/sessions/{session_id}/tracker/readings", response_model=list[s.ReadingOut], responses=ERR,
            summary="Every tracker reading of the session and its object, as entered")
def list_readings(session_id: int, dbm: DbDep) -> list[s.ReadingOut]:
    with dbm.read() as db:
        sess = store.load_session(db, session_id)
        rows = sorted(list(sess.object.readings) + list(sess.readings), key=lambda r: r.id)
        return [presenters.reading_out(r) for r in rows]


# --- robot --------------------------------------------------------------------------------
@router.post("/sessions/{session_id}/captures", status_code=201, response_model=s.CaptureOut, responses=ERR,
             summary="Add a robot capture with its robot pose; answers with the plates found")
def add_capture(session_id: int, body: s.CaptureIn, dbm: DbDep) -> s.CaptureOut:
    return steps.add_capture(dbm, session_id, body)


@router.patch("/sessions/{session_id}/captures/{index}", response_model=s.CaptureOut, responses=ERR,
              summary="Correct the robot pose of a stored capture")
def patch_capture(dbm: DbDep, session_id: int, index: int, body: s.CapturePatch,
                  expected_id: int | None = Query(None, description=EXPECTED)) -> s.CaptureOut:
    store.patch_capture(dbm, session_id, index, body, expected_id)
    return _detail(dbm, session_id).captures[index]


@router.delete("/sessions/{session_id}/captures/{index}", status_code=204, responses=ERR)
def delete_capture(dbm: DbDep, session_id: int, index: int, expected_id: int | None = Query(None,
                   description=EXPECTED)) -> Response:
    store.delete_capture(dbm, session_id, index, expected_id)
    return Response(status_code=204)


@router.post("/sessions/{session_id}/heading-readings", status_code=201, response_model=s.ReadingOut,
             responses=ERR, summary="A reflector reading with the IMU heading (robot turning on the spot)")
def add_heading_reading(session_id: int, body: s.HeadingReadingIn,
                        dbm: DbDep) -> s.ReadingOut:
    rid = store.add_heading_reading(dbm, session_id, body)
    with dbm.read() as db:
        return presenters.reading_out(db.get(m.TrackerReading, rid))


# --- evaluation ---------------------------------------------------------------------------
@router.put("/sessions/{session_id}/evaluation", response_model=s.EvaluationOut, responses=ERR,
            summary="Set the tracker reading of the evaluation reference point")
def put_evaluation(session_id: int, body: s.ReferencePointIn,
                   dbm: DbDep) -> s.EvaluationOut:
    store.set_reference_point(dbm, session_id, body)
    return _detail(dbm, session_id).evaluation


@router.post("/sessions/{session_id}/evaluation/shots", status_code=201, response_model=s.ShotOut,
             responses=ERR, summary="Add an evaluation shot: reference point pixel and robot pose")
def add_shot(session_id: int, body: s.ShotIn, dbm: DbDep) -> s.ShotOut:
    row_id = store.add_shot(dbm, session_id, body)
    return next(x for x in _detail(dbm, session_id).evaluation.shots if x.id == row_id)


@router.patch("/sessions/{session_id}/evaluation/shots/{index}", response_model=s.ShotOut, responses=ERR,
              summary="Correct a stored shot: the reference point's pixel and/or the robot pose")
def patch_shot(dbm: DbDep, session_id: int, index: int, body: s.ShotPatch,
               expected_id: int | None = Query(None, description=EXPECTED)) -> s.ShotOut:
    store.patch_shot(dbm, session_id, index, body, expected_id)
    return _detail(dbm, session_id).evaluation.shots[index]


@router.delete("/sessions/{session_id}/evaluation/shots/{index}", status_code=204, responses=ERR)
def delete_shot(dbm: DbDep, session_id: int, index: int, expected_id: int | None = Query(None,
                description=EXPECTED)) -> Response:
    store.delete_shot(dbm, session_id, index, expected_id)
    return Response(status_code=204)


# --- revisions ----------------------------------------------------------------------------
@router.post("/sessions/{session_id}/finalise", response_model=s.SessionDetail,
             responses={**ERR, 409: {"model": s.FinaliseRefused | s.ErrorBody, "description": (
                 "already finalised, no result yet, or the result has failing checks and no "
                 "override_reason (detail.checks lists them)")}},
             summary="Accept a result; the session and its object become immutable")
def finalise(dbm: DbDep, session_id: int,
             body: s.FinaliseIn = Body(default_factory=s.FinaliseIn)) -> s.SessionDetail:
    store.finalise_session(dbm, session_id, body)
    return _detail(dbm, session_id)


@router.post("/sessions/{session_id}/revisions", status_code=201, response_model=s.SessionDetail,
             responses=ERR, summary="A new editable revision (copy) of a session and its object")
def revise(session_id: int, dbm: DbDep) -> s.SessionDetail:
    return _detail(dbm, store.revise_session(dbm, session_id))
