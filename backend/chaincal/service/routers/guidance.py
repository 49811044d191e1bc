"""Next-best-view guidance over HTTP: ``GET /api/sessions/{id}/next-best`` and the precision
target of a session (``PUT``/``DELETE /api/sessions/{id}/target``) or of a robot
(``PUT``/``DELETE /api/robots/{id}/target``). Every change is in the audit trail.

The answer ranks the next observations (another chain image of a link, another robot capture)
by the predicted sigma of H_ccs_rcs after adding each (docs/adjustment.md, "Next-best-view
guidance"); it is computed from the session's newest result.
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Depends, Query
from pydantic import BaseModel, Field

from .. import guidance as svc
from .. import schemas as s
from ..db import Database
from .deps import get_dbm

router = APIRouter(tags=["guidance"])
ERR = {404: {"model": s.ErrorBody}, 409: {"model": s.ErrorBody}, 422: {"model": s.ErrorBody}}


class TargetIn(s.In):
    """Precision target: root sums of squares of the per-axis sigmas of H_ccs_rcs."""

    translation_mm: float = Field(gt=0, le=1000, description="Target sigma of the translation [mm]")
    rotation_deg: float = Field(gt=0, le=10, description="Target sigma of the rotation [deg]")


class TargetOut(BaseModel):
    translation_mm: float
    rotation_deg: float
    source: Literal["session", "robot", "default"] = Field(
        description="Whose target applies: the session's, else its robot's, else the default (1.0 mm, 0.05 deg)")


class Sigma(BaseModel):
    translation_mm: float = Field(description="root sum of squares of the per-axis sigmas [mm]")
    rotation_deg: float = Field(description="[deg]")
    reached: bool
    per_axis: dict[str, list[float]] = Field(description="translation_mm, rotation_deg per CCS axis")
    plate_scale: dict[str, float] = Field(description="sigma of each estimated print-scale factor")


class RobotPoseOut(BaseModel):
    reflector_tcs: list[float] = Field(description="Reflector reading to drive the robot to [mm, TCS]")
    yaw_deg: float = Field(description="Heading in the tracker frame [deg]")


class CandidateOut(BaseModel):
    kind: Literal["chain_image", "capture", "nest_stereo", "shot"]
    rank: int = Field(description="1 = best of all offered candidates")
    predicted_sigma: Sigma
    gain: float = Field(description="fraction of the score (sum of squared sigma/target ratios) removed")
    score: float
    instruction: str
    camera: str | None = None
    plate: str | None = None
    link: str | None = Field(None, description="chain images: the two plates, e.g. P1-P2")
    plates: list[str] | None = None
    view: str | None = Field(None, description="chain images: left, right, above or nearer")
    H_plate_camera: list[list[float]] | None = Field(
        None, description="chain images: the suggested camera pose in the frame of `plate` (4x4, mm)")
    robot_pose: RobotPoseOut | None = None
    offset: dict[str, float] | None = Field(None, description="captures: from the first capture")
    position_tcs: list[float] = Field(description="camera centre of the suggestion [mm, TCS]")
    look_at_tcs: list[float]


class NextBestOut(BaseModel):
    session_id: int
    result_id: int
    target: TargetOut
    current: Sigma
    candidates: list[CandidateOut] = Field(description="best first, then the best of each kind")
    n_offered: int
    lowest: CandidateOut | None
    top_view: dict[str, Any] = Field(description="plates, chain cameras and captures in the TCS plan view")
    pending: dict[str, int] = Field(description="observations stored after that result (run again)")


@router.get("/sessions/{session_id}/next-best", response_model=NextBestOut, responses=ERR,
            summary="The next chain image or robot capture that cuts the uncertainty most, ranked, "
                    "and whether the precision target is reached")
def get_next_best(session_id: int, limit: int = Query(10, ge=1, le=50),
                  dbm: Database = Depends(get_dbm)) -> dict:
    return svc.next_best(dbm, session_id, limit)


@router.put("/sessions/{session_id}/target", response_model=TargetOut, responses=ERR,
            summary="Set the session's precision target of the guidance")
def put_session_target(session_id: int, body: TargetIn, dbm: Database = Depends(get_dbm)) -> dict:
    return svc.set_session_target(dbm, session_id, body.model_dump())


@router.delete("/sessions/{session_id}/target", response_model=TargetOut, responses=ERR,
               summary="Clear the session's target (the robot's or the default applies)")
def delete_session_target(session_id: int, dbm: Database = Depends(get_dbm)) -> dict:
    return svc.set_session_target(dbm, session_id, None)


@router.put("/robots/{robot_id}/target", response_model=TargetOut, responses=ERR,
            summary="Set the robot's precision target (for its sessions without their own)")
def put_robot_target(robot_id: int, body: TargetIn, dbm: Database = Depends(get_dbm)) -> dict:
    return svc.set_robot_target(dbm, robot_id, body.model_dump())


@router.delete("/robots/{robot_id}/target", response_model=TargetOut, responses=ERR,
               summary="Clear the robot's target (the default applies)")
def delete_robot_target(robot_id: int, dbm: Database = Depends(get_dbm)) -> dict:
    return svc.set_robot_target(dbm, robot_id, None)
