"""Response models built from store rows (sessions, objects, results, readings)."""

from __future__ import annotations

import json

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from ..targets import PlateSpec
from . import models as m
from . import schemas as s
from .detect import detection_out
from .figures import figures_of, listed
from .jobs import job_out
from .listing import session_summaries
from .store import assemble_bundle, completeness, naive_utc, object_frozen, session_cameras
from .store.staleness import result_changes


def reading_out(r: m.TrackerReading) -> s.ReadingOut:
    return s.ReadingOut(id=r.id, role=r.role, point_name=r.point_name, value=list(r.value), units=r.units,
                        value_mm=tuple(r.mm), imu_yaw_deg=r.imu_yaw_deg, measured_at=r.measured_at,
                        created_at=r.created_at)


def camera_out(c: m.Camera) -> s.CameraOut:
    return s.CameraOut.model_validate(c)


def plate_out(p: m.Plate) -> s.PlateOut:
    return s.PlateOut.model_validate(p)


def robot_out(r: m.Robot) -> s.RobotOut:
    return s.RobotOut.model_validate(r)


def stored_detections(db: Session, image_id: int, camera: m.Camera | None, camera_key: str,
                      plates: dict[str, m.Plate], expected: list[str]) -> s.ImageDetections | None:
    """Stored detections of an image (None until the image has been searched)."""
    if camera is None:
        return None
    rows = {d.plate_id: d for d in db.scalars(select(m.Detection).where(
        m.Detection.image_id == image_id, m.Detection.camera_id == camera.id))}
    if any(p.id not in rows for p in plates.values()):
        return None

    dets = [detection_out(rows[p.id], k, PlateSpec.model_validate(p.spec)) for k, p in plates.items()
            if rows[p.id].n_corners > 0]
    ok = {d.plate for d in dets if d.pose_ok}
    return s.ImageDetections(image_id=image_id, camera=camera_key, expected=expected,
                             found=[k for k in expected if k in ok],
                             missing=[k for k in expected if k not in ok], detections=dets)


def object_out(db: Session, obj: m.CalibrationObject, cams: dict[str, m.Camera] | None = None) -> s.ObjectOut:
    plates = {p.key: p.plate for p in obj.plates}
    cams_all = {c.key: c.camera for c in obj.cameras}
    cams_all.update({k: v for k, v in (cams or {}).items() if k not in cams_all})
    chain = [s.ChainLinkOut(id=c.id, index=c.position, image_id=c.image_id, filename=c.filename, camera=c.camera_key,
                            plates=(c.plate_from, c.plate_to),
                            detection=stored_detections(db, c.image_id, cams_all.get(c.camera_key),
                                                        c.camera_key, plates, [c.plate_from, c.plate_to]))
             for c in obj.chain]
    stereo = None
    if obj.nest_source == "stereo":
        stereo = s.NestStereoOut(camera=obj.stereo_camera, reflector_offset_mm=obj.stereo_offset_mm,
                                 images=[s.StereoImageOut(id=i.id, index=i.position, image_id=i.image_id,
                                                          filename=i.filename, camera=i.camera_key,
                                                          nests_px={k: tuple(v) for k, v in i.nests_px.items()})
                                         for i in obj.stereo_images])
    sessions = list(db.scalars(select(m.CalibrationSession.id).where(
        m.CalibrationSession.object_id == obj.id).order_by(m.CalibrationSession.id)))
    return s.ObjectOut(
        id=obj.id, name=obj.name, reference_plate=obj.reference_plate,
        plates={k: plate_out(p) for k, p in plates.items()},
        cameras={c.key: camera_out(c.camera) for c in obj.cameras}, chain=chain,
        nest_source=obj.nest_source,
        nests_in_reference_plate=({n.name: (n.x_mm, n.y_mm, n.z_mm) for n in obj.nests}
                                  if obj.nest_source != "stereo" else None),
        nest_stereo=stereo,
        tracker_nests=[reading_out(r) for r in obj.readings if r.role == "nest"],
        frozen=object_frozen(db, obj.id), session_ids=sessions, created_at=obj.created_at)


def object_summary(db: Session, obj: m.CalibrationObject) -> s.ObjectSummary:
    sessions = list(db.scalars(select(m.CalibrationSession.id).where(
        m.CalibrationSession.object_id == obj.id).order_by(m.CalibrationSession.id)))
    return s.ObjectSummary(id=obj.id, name=obj.name, reference_plate=obj.reference_plate,
                           plates=[p.key for p in obj.plates], n_chain=len(obj.chain),
                           cameras={c.key: camera_out(c.camera) for c in obj.cameras},
                           frozen=object_frozen(db, obj.id), session_ids=sessions, created_at=obj.created_at)


def result_summary(r: m.Result, finalised_ids: set[int]) -> s.ResultSummary:
    return s.ResultSummary(id=r.id, session_id=r.session_id, job_id=r.job_id, created_at=r.created_at,
                           software_name=r.software_name, software_version=r.software_version,
                           session_sha256=r.session_sha256, H_ccs_rcs=r.H_ccs_rcs,
                           finalised=r.id in finalised_ids)


_FIGURES: dict[int, s.ResultFigures | None] = {}  # results are never changed: cache by id


def result_figures(db: Session, res: m.Result | None) -> s.ResultFigures | None:
    """Translation / rotation of H_ccs_rcs, its sigma, e_perp mean and the worst check of a stored
    result (:func:`chaincal.service.figures.figures_of` of its document)."""
    if res is None:
        return None
    if res.id in _FIGURES:
        return _FIGURES[res.id]

    try:
        doc = json.loads(res.document)
    except ValueError:
        doc = None
    fig = figures_of(doc)
    out = s.ResultFigures(result_id=res.id, **listed(fig)) if fig is not None else None
    if len(_FIGURES) > 10000:
        _FIGURES.clear()
    _FIGURES[res.id] = out
    return out


def _state(sess_complete: bool, fin: m.Finalisation | None, job: m.Job | None,
           result: m.Result | None) -> str:
    if fin is not None:
        return "finalised"
    if job is not None and job.state in ("queued", "running"):
        return job.state
    if job is not None and job.state == "failed":  # the latest run failed
        return "failed"
    if result is not None:
        return "computed"
    return "ready" if sess_complete else "draft"


def session_summary(db: Session, sess: m.CalibrationSession, complete: bool | None = None) -> s.SessionSummary:
    fin = db.get(m.Finalisation, sess.id)
    job = db.scalar(select(m.Job).where(m.Job.session_id == sess.id).order_by(m.Job.id.desc()).limit(1))
    res = db.scalar(select(m.Result).where(m.Result.session_id == sess.id).order_by(m.Result.id.desc()).limit(1))
    if complete is None:
        complete = not assemble_bundle(sess)[2]
    n_shots = len(sess.evaluation.shots) if sess.evaluation else 0
    return s.SessionSummary(
        id=sess.id, name=sess.name, robot=s.RobotRef(id=sess.robot.id, name=sess.robot.name),
        object_id=sess.object_id, revision=sess.revision, parent_id=sess.parent_id,
        state=_state(complete, fin, job, res), n_chain=len(sess.object.chain), n_captures=len(sess.captures),
        n_shots=n_shots, latest_result_id=res.id if res else None,
        latest_job=s.JobCreated(job_id=job.id, state=job.state) if job else None,
        figures=result_figures(db, res),
        created_at=sess.created_at, updated_at=sess.updated_at)


def session_detail(db: Session, sess: m.CalibrationSession) -> s.SessionDetail:
    comp = completeness(sess)
    summary = session_summary(db, sess, comp.complete)
    cams = session_cameras(sess)
    plates = {p.key: p.plate for p in sess.object.plates}
    captures = [s.CaptureOut(id=c.id, index=c.position, image_id=c.image_id, filename=c.filename, camera=c.camera_key,
                             plate=c.plate_key, robot_pose=c.robot_pose,
                             detection=stored_detections(db, c.image_id, cams.get(c.camera_key), c.camera_key,
                                                         plates, [c.plate_key]))
                for c in sess.captures]
    ev = None
    if sess.evaluation is not None:
        ev = s.EvaluationOut(
            reference_point_tcs=tuple(sess.evaluation.reference_point_tcs)
            if sess.evaluation.reference_point_tcs else None,
            shots=[s.ShotOut(id=sh.id, index=sh.position, point_px=tuple(sh.point_px), robot_pose=sh.robot_pose,
                             image_id=sh.image_id, filename=sh.filename, camera=sh.camera_key)
                   for sh in sess.evaluation.shots])
    fin = db.get(m.Finalisation, sess.id)
    fin_ids = set(db.scalars(select(m.Finalisation.result_id)))
    results = [result_summary(r, fin_ids) for r in db.scalars(
        select(m.Result).where(m.Result.session_id == sess.id).order_by(m.Result.id))]
    jobs = [job_out(j) for j in db.scalars(select(m.Job).where(m.Job.session_id == sess.id).order_by(m.Job.id))]
    return s.SessionDetail(
        **summary.model_dump(), robot_detail=robot_out(sess.robot),
        cameras={k: camera_out(c) for k, c in cams.items()},
        object=object_out(db, sess.object, cams), captures=captures, evaluation=ev,
        heading_readings=[reading_out(r) for r in sess.readings if r.role == "heading"],
        completeness=comp,
        stale_inputs=_stale_inputs(db, sess, fin),
        finalised=s.Finalised(result_id=fin.result_id, note=fin.note, override_reason=fin.override_reason,
                              finalised_at=fin.finalised_at)
        if fin else None,
        results=results, jobs=jobs)


def _stale_inputs(db: Session, sess: m.CalibrationSession, fin: m.Finalisation | None) -> list[str]:
    """What changed since the session's latest result (nothing for a finalised session)."""
    if fin is not None:
        return []
    res = db.scalar(select(m.Result).where(m.Result.session_id == sess.id).order_by(m.Result.id.desc()).limit(1))
    return result_changes(db, sess, res) if res is not None else []


def count(db: Session, model) -> int:
    return int(db.scalar(select(func.count()).select_from(model)) or 0)


def list_sessions(db: Session, *, robot_id: int | None = None, robot: str | None = None,
                  state: str | None = None, created_after=None, created_before=None,
                  before_id: int | None = None, limit: int = 200, offset: int = 0) -> list[s.SessionSummary]:
    """Sessions newest first, filtered by robot (id or name part), creation time and state, from
    older than ``before_id`` on (keyset paging) and after ``offset`` more; one query per page
    (:mod:`chaincal.service.listing`)."""
    return session_summaries(db, robot_id=robot_id, robot=robot, state=state,
                             created_after=naive_utc(created_after), created_before=naive_utc(created_before),
                             before_id=before_id, limit=limit, offset=offset)
