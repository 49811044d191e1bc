"""Next-best-view guidance over HTTP: ``GET /api/sessions/{id}/next-best`` and the precision
target of a session (``PUT``/``DELETE /api/sessions/{id}/target``) or of a robot
(``PUT``/``DELETE /api/robots/{id}/target``). Every change is in the audit trail.

The answer ranks the next observations (another chain image of a link, another robot capture,
another nest stereo image of the reference plate when its nests come from stereo images, another
evaluation shot at a range not yet covered) by the predicted sigma of H_ccs_rcs after adding each
(docs/adjustment.md, "Next-best-view guidance"); it is computed from the session's newest result.
Evaluation shots do not enter the adjustment: their predicted sigma is the current one, they rank
after every candidate that gains, and ``buys`` says what they are for.
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Query
from pydantic import BaseModel, Field

from .. import guidance as svc
from .. import schemas as s
from .deps import DbDep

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


class NestSigmaOut(BaseModel):
    stereo_now_mm: float = Field(description="the nest's stereo sigma now (what enters its row) [mm]")
    stereo_predicted_mm: float = Field(description="predicted with the suggested image [mm]")
    row_now_mm: float = Field(description="sigma of the nest's row now (tracker, certificate, stereo) [mm]")
    row_predicted_mm: float = Field(description="predicted with the suggested image [mm]")


class ShotEvaluationOut(BaseModel):
    range_mm: float = Field(description="distance of the reference point from the camera at the suggested pose [mm]")
    ranges_covered_mm: list[float] = Field(description="the same distance of the shots so far [mm]")
    range_gap_mm: float = Field(description="distance of range_mm from the nearest covered range [mm]")
    predicted_e_perp_mm: float = Field(
        description="e_perp the delivered covariance predicts for that shot (RMS, pick, heading and tilt included) [mm]")
    n_shots_after: int
    point_px: list[float] = Field(description="where the reference point should appear in the image [px]")


class CandidateOut(BaseModel):
    kind: Literal["chain_image", "capture", "nest_stereo", "shot"] = Field(
        description="chain_image: another image of a link; capture: another robot capture; nest_stereo: another "
                    "stereo image of the reference plate's nests (only when they come from stereo images); shot: "
                    "another evaluation shot (does not change the sigma, see buys)")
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
        None, description="chain and nest stereo images: the suggested camera pose in the frame of `plate` (4x4, mm)")
    robot_pose: RobotPoseOut | None = Field(None, description="captures and shots")
    offset: dict[str, float] | None = Field(None, description="captures: from the first capture")
    nest_sigma_mm: dict[str, NestSigmaOut] | None = Field(None, description="nest stereo images: per nest")
    buys: str | None = Field(None, description="shots: what the shot is for (the evaluation at a new range), in words")
    evaluation: ShotEvaluationOut | None = Field(None, description="shots: the range it tests")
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
            summary="The next chain image, robot capture, nest stereo image or evaluation shot, ranked "
                    "by how much it cuts the uncertainty, and whether the precision target is reached")
def get_next_best(dbm: DbDep, session_id: int, limit: int = Query(10, ge=1, le=50)) -> dict:
    return svc.next_best(dbm, session_id, limit)


@router.put("/sessions/{session_id}/target", response_model=TargetOut, responses=ERR,
            summary="Set the session's precision target of the guidance")
def put_session_target(session_id: int, body: TargetIn, dbm: DbDep) -> dict:
    return svc.set_session_target(dbm, session_id, body.model_dump())


@router.delete("/sessions/{session_id}/target", response_model=TargetOut, responses=ERR,
               summary="Clear the session's target (the robot's or the default applies)")
def delete_session_target(session_id: int, dbm: DbDep) -> dict:
    return svc.set_session_target(dbm, session_id, None)


@router.put("/robots/{robot_id}/target", response_model=TargetOut, responses=ERR,
            summary="Set the robot's precision target (for its sessions without their own)")
def put_robot_target(robot_id: int, body: TargetIn, dbm: DbDep) -> dict:
    return svc.set_robot_target(dbm, robot_id, body.model_dump())


@router.delete("/robots/{robot_id}/target", response_model=TargetOut, responses=ERR,
               summary="Clear the robot's target (the default applies)")
def delete_robot_target(robot_id: int, dbm: DbDep) -> dict:
    return svc.set_robot_target(dbm, robot_id, None)
