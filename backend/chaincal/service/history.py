"""The history of one robot: its calibrations over time and the drift of ``H_ccs_rcs``.

A robot is identified by the name (or serial) the operator gives it: robot rows of the same
name are one robot (a row is a name with one lever arm; the lever arm may be measured again).
An unnamed robot row is a robot of its own.

Each session of the robot contributes one calibration: its finalised result, else its newest.
The drift of each calibration is taken against the first one (the reference), in the robot
camera's frame CCS: the translation difference ``t_i - t_ref`` [mm] of ``H_ccs_rcs`` (the RCS
origin seen from CCS) and the rotation vector of ``R_ref^T R_i`` [deg]. The sigma band of an
entry is its own 1-sigma per axis (``solution_sigma``); an entry ``moved`` when a translation
axis differs from the reference by more than 3 sigma of the difference
(``sqrt(sigma_i^2 + sigma_ref^2)``).
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict

import numpy as np
from scipy.spatial.transform import Rotation
from sqlalchemy import select
from sqlalchemy.orm import Session

from . import figures
from . import models as m
from . import schemas as s
from .store import get_or_404

#: sigma per result id of results stored without current figures ((translation_mm,
#: rotation_deg) or None): results are only ever inserted, so an entry never goes stale
_SIGMA: OrderedDict[int, tuple[list[float], list[float]] | None] = OrderedDict()
_SIGMA_LOCK = threading.Lock()
_SIGMA_ITEMS = 4096
MOVED_SIGMAS = 3.0


def same_robot_ids(db: Session, robot: m.Robot) -> list[int]:
    """Ids of the robot rows that are the same robot as ``robot`` (the same name)."""
    if not robot.name:
        return [robot.id]
    return list(db.scalars(select(m.Robot.id).where(m.Robot.name == robot.name).order_by(m.Robot.id)))


def _sigma(db: Session, res: m.Result) -> tuple[list[float], list[float]] | None:
    """``solution_sigma`` of a result (translation mm, rotation deg per CCS axis), or None: from
    the figures stored with it (``results.figures``), else read once from its document."""
    if figures.current(res.figures):
        got = figures.listed(res.figures) or {}
        t, r = got.get("sigma_translation_mm"), got.get("sigma_rotation_deg")
        return ([float(v) for v in t], [float(v) for v in r]) if t is not None and r is not None else None
    with _SIGMA_LOCK:
        if res.id in _SIGMA:
            return _SIGMA[res.id]
    doc_text = db.scalar(select(m.Result.document).where(m.Result.id == res.id))
    try:
        got = figures.figures_of(json.loads(doc_text)) or {}
    except (TypeError, ValueError):
        got = {}
    t, r = got.get("sigma_translation_mm"), got.get("sigma_rotation_deg")
    out = ([float(v) for v in t], [float(v) for v in r]) if t is not None and r is not None else None
    with _SIGMA_LOCK:
        _SIGMA[res.id] = out
        while len(_SIGMA) > _SIGMA_ITEMS:
            _SIGMA.popitem(last=False)
    return out


def _chosen_results(db: Session, session_ids: list[int]) -> dict[int, tuple[m.Result, bool]]:
    """session id -> (its finalised result, True) or (its newest result, False)."""
    if not session_ids:
        return {}
    fin = dict(db.execute(select(m.Finalisation.session_id, m.Finalisation.result_id)
                          .where(m.Finalisation.session_id.in_(session_ids))).all())
    out: dict[int, tuple[m.Result, bool]] = {}
    for r in db.scalars(select(m.Result).where(m.Result.session_id.in_(session_ids))
                        .order_by(m.Result.id)):
        if fin.get(r.session_id) == r.id:
            out[r.session_id] = (r, True)
        elif not (r.session_id in out and out[r.session_id][1]):
            out[r.session_id] = (r, False)  # newer replaces older, never the finalised one
    return out


def robot_history(db: Session, robot_id: int) -> s.RobotHistory:
    """The calibrations of the robot of ``robot_id`` over time, with their drift (module doc)."""

    robot = get_or_404(db, m.Robot, robot_id, "robot_id", "robot")
    ids = same_robot_ids(db, robot)
    sessions = list(db.execute(
        select(m.CalibrationSession.id, m.CalibrationSession.name, m.CalibrationSession.created_at)
        .where(m.CalibrationSession.robot_id.in_(ids)).order_by(m.CalibrationSession.created_at,
                                                                 m.CalibrationSession.id)).all())
    chosen = _chosen_results(db, [sid for sid, _, _ in sessions])
    entries: list[s.RobotHistoryEntry] = []
    ref = None
    for sid, name, created in sessions:
        if sid not in chosen:
            continue
        res, finalised = chosen[sid]
        H = np.asarray(res.H_ccs_rcs, float)
        sig = _sigma(db, res)
        if ref is None:
            ref = (H, sig)
        H0, sig0 = ref
        dt = H[:3, 3] - H0[:3, 3]
        dr = Rotation.from_matrix(H0[:3, :3].T @ H[:3, :3]).as_rotvec(degrees=True)
        moved = None
        if entries and sig is not None and sig0 is not None:  # not the reference itself
            comb = np.sqrt(np.square(sig[0]) + np.square(sig0[0]))
            moved = bool(np.any(np.abs(dt) > MOVED_SIGMAS * np.maximum(comb, 1e-12)))
        entries.append(s.RobotHistoryEntry(
            session_id=sid, session_name=name, session_created_at=created, result_id=res.id,
            computed_at=res.created_at, finalised=finalised,
            translation_mm=tuple(H[:3, 3]),
            rotation_vector_deg=tuple(Rotation.from_matrix(H[:3, :3]).as_rotvec(degrees=True)),
            sigma_translation_mm=tuple(sig[0]) if sig else None,
            sigma_rotation_deg=tuple(sig[1]) if sig else None,
            drift_translation_mm=tuple(dt), drift_mm=float(np.linalg.norm(dt)),
            drift_rotation_deg=tuple(dr), drift_angle_deg=float(np.linalg.norm(dr)), moved=moved))
    return s.RobotHistory(robot=s.RobotRef(id=robot.id, name=robot.name), robot_ids=ids,
                          n_sessions=len(sessions),
                          reference_session_id=entries[0].session_id if entries else None,
                          entries=entries)

