"""Pydantic request and response models of the HTTP API (published in the OpenAPI schema).

Lengths entered by people or robots carry their ``units`` (``mm``, ``m`` or ``in``) and are
converted to millimetres explicitly; the raw value is kept in the tracker-reading table. Angles
are degrees. Pixel coordinates follow OpenCV (x = column, y = row, (0, 0) the centre of the
top-left pixel).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_serializer, model_validator

from ..bundle import MAX_IMU_TILT_DEG, MAX_TILT_SIGMA_DEG, CameraSpec, PoseReading
from ..targets import PlateSpec

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
Vec2 = tuple[Finite, Finite]
Matrix4 = tuple[tuple[Finite, Finite, Finite, Finite], tuple[Finite, Finite, Finite, Finite],
                tuple[Finite, Finite, Finite, Finite], tuple[Finite, Finite, Finite, Finite]]
LengthUnits = Literal["mm", "m", "in"]
Name = Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.\-]+$")]
UNIT_MM = {"mm": 1.0, "m": 1000.0, "in": 25.4}


def _utc(d: datetime | None) -> datetime | None:
    if d is None:
        return None
    return d.replace(tzinfo=UTC) if d.tzinfo is None else d.astimezone(UTC)


UTCDateTime = Annotated[datetime, AfterValidator(_utc)]
SessionState = Literal["draft", "ready", "queued", "running", "computed", "failed", "finalised"]
JobState = Literal["queued", "running", "succeeded", "failed"]


class In(BaseModel):
    """Base of request bodies: unknown fields are refused."""

    model_config = ConfigDict(extra="forbid")


class Out(BaseModel):
    """Base of responses. Times are stored naive UTC and answered as RFC 3339 with ``Z``."""

    model_config = ConfigDict(from_attributes=True)

    @field_serializer("*", mode="wrap")
    def _utc_times(self, v, handler):
        if isinstance(v, datetime) and v.tzinfo is None:
            v = v.replace(tzinfo=UTC)
        return handler(v)


# ------------------------------------------------------------------------------------------
# Refusals (documented in OpenAPI)
# ------------------------------------------------------------------------------------------
class MissingItem(Out):
    field: str = Field(description="What is missing or inconsistent (bundle field path)")
    message: str


class ErrorDetail(Out):
    model_config = ConfigDict(extra="allow")
    message: str
    field: str | None = None
    file: str | None = None


class ErrorBody(Out):
    detail: ErrorDetail


class CheckOut(Out):
    """A named plausibility check of a result (docs/formats.md, ``checks``)."""

    id: str = Field(description="Dotted name, e.g. robot.lever_arm")
    status: Literal["pass", "warn", "fail"]
    message: str = Field(description="What is wrong and what to do (or what was found)")
    field: str | None = Field(None, description="Bundle field path of the input it names")
    value: float | None = None
    limit: float | None = None
    unit: str | None = None


class FinaliseRefusedDetail(Out):
    message: str
    field: Literal["override_reason"] = "override_reason"
    result_id: int
    checks: list[CheckOut] = Field(description="The failing checks of the result")


class FinaliseRefused(Out):
    """409 of POST /api/sessions/{id}/finalise: the result has failing checks, no override_reason."""

    detail: FinaliseRefusedDetail


# ------------------------------------------------------------------------------------------
# Catalogue
# ------------------------------------------------------------------------------------------
class ImageOut(Out):
    id: int
    sha256: str
    format: str = Field(description="png, jpeg, tiff or bmp")
    byte_size: int
    width: int
    height: int
    channels: int
    bit_depth: int
    created_at: UTCDateTime
    deduplicated: bool = Field(False, description="An identical image was already stored")


class CameraIn(In):
    name: str = Field(min_length=1, max_length=200)
    spec: CameraSpec


class CameraOut(Out):
    id: int
    name: str
    spec: CameraSpec
    source: str | None
    created_at: UTCDateTime


class PlateIn(In):
    name: str = Field(min_length=1, max_length=200)
    spec: PlateSpec


class PlateOut(Out):
    id: int
    name: str
    spec: PlateSpec
    created_at: UTCDateTime


def _tilt_sigma(v: float | None) -> float | None:
    if v is not None and not 0 <= v <= MAX_TILT_SIGMA_DEG:
        raise ValueError(f"a tilt sigma in degrees between 0 and {MAX_TILT_SIGMA_DEG:g} (e.g. 0.05; got {v}: "
                         "mrad, arcmin or a percentage?)")
    return v


def _imu_tilt(v: float | None) -> float | None:
    if v is not None and abs(v) > MAX_IMU_TILT_DEG:
        raise ValueError(f"a floor robot tilts a few degrees at most (|value| <= {MAX_IMU_TILT_DEG:g} deg; "
                         f"got {v}: radians?)")
    return v


TiltSigmaDeg = Annotated[Finite | None, AfterValidator(_tilt_sigma)]
ImuTiltDeg = Annotated[Finite | None, AfterValidator(_imu_tilt)]


class RobotIn(In):
    name: str | None = Field(None, max_length=200)
    reflector_rcs: Vec3 = Field(description="Reflector centre in RCS (lever arm)")
    units: LengthUnits = "mm"
    floor_tilt_sigma_deg: TiltSigmaDeg = Field(None, description=(
        "1-sigma of the floor's tilt of the robot at its poses, per horizontal axis [deg] (0-2); "
        "default 0.05 (a good factory floor), 0 for a floor known flat"))
    imu_tilt_sigma_deg: TiltSigmaDeg = Field(None, description=(
        "1-sigma of the robot IMU's roll and pitch readings (robot_pose.imu_roll_deg / imu_pitch_deg) "
        "[deg] (0-2); default 0.02"))


class RobotOut(Out):
    id: int
    name: str | None
    reflector_rcs: Vec3 = Field(description="[mm]")
    floor_tilt_sigma_deg: float | None = Field(None, description="[deg] (None: the default, 0.05)")
    imu_tilt_sigma_deg: float | None = Field(None, description="[deg] (None: the default, 0.02)")
    created_at: UTCDateTime


class CameraRef(In):
    camera_id: int = Field(description="An existing camera (GET /api/cameras)")


# ------------------------------------------------------------------------------------------
# Session creation and step-by-step inputs
# ------------------------------------------------------------------------------------------
class SessionCreate(In):
    """A new calibration session: robot, cameras and either new plates or an existing object."""

    name: str | None = Field(None, max_length=200)
    robot_id: int | None = Field(None, description="An existing robot")
    robot: RobotIn | None = Field(None, description="A new robot (name and reflector lever arm)")
    cameras: dict[Name, CameraSpec | CameraRef] = Field(
        default_factory=dict, description="Cameras by the name the session uses (e.g. aux, robot)")
    object_id: int | None = Field(None, description="Reuse a calibration object that still stands")
    object_name: str | None = Field(None, max_length=200)
    plates: dict[Name, PlateSpec] | None = Field(None, description="Plates of a new object")
    reference_plate: Name | None = Field(None, description="Plate carrying the nests (new object)")

    @model_validator(mode="after")
    def _choices(self):
        if (self.robot_id is None) == (self.robot is None):
            raise ValueError("give exactly one of robot_id or robot")
        if self.object_id is None:
            if not self.plates:
                raise ValueError("a new calibration object needs plates (or give object_id)")
            if self.reference_plate is None:
                raise ValueError("a new calibration object needs reference_plate")
            if self.reference_plate not in self.plates:
                raise ValueError(f"reference_plate {self.reference_plate!r} is not one of the plates")
        elif self.plates is not None or self.reference_plate is not None:
            raise ValueError("plates and reference_plate belong to the object; omit them with object_id")
        return self


class SessionPatch(In):
    name: str | None = Field(None, max_length=200)
    robot_id: int | None = None


class TrackerPoint(In):
    """One laser-tracker reading as entered."""

    point_name: str = Field(min_length=1, max_length=200, description="Nest or point name")
    value: Vec3 = Field(description="x, y, z in TCS, in `units`")
    units: LengthUnits = "mm"
    measured_at: UTCDateTime | None = None


class TrackerNestsIn(In):
    readings: list[TrackerPoint] = Field(min_length=1)


class NestsIn(In):
    nests: dict[Name, Vec3] = Field(min_length=1, description="Nest centres in the reference plate")
    units: LengthUnits = "mm"


class NestStereoIn(In):
    camera: Name
    reflector_offset_mm: Finite = Field(
        0.0, description="Reflector centre = triangulated point - offset * z_P0 (z into the board)")


class StereoImageIn(In):
    image_id: int
    nests_px: dict[Name, Vec2] = Field(min_length=1, description="Pixel centre of each visible nest")
    camera: Name | None = None
    filename: str | None = Field(None, max_length=400)


class ChainLinkIn(In):
    image_id: int
    camera: Name
    plates: tuple[Name, Name] = Field(description="[P_{i-1}, P_i]: the two plates the image links")
    filename: str | None = Field(None, max_length=400, description="Name inside exported bundles")
    replaces: int | None = Field(None, description=(
        "Stable id of a stored chain image this one replaces (it takes its place, in one "
        "transaction: a refused image leaves the old one stored; 409 when it is no longer stored)"))


class PoseIn(In):
    """A robot pose: the tracker reading of the robot reflector plus a heading, or H_tcs_rcs."""

    reflector_tcs: Vec3 | None = None
    units: LengthUnits = Field("mm", description="Units of reflector_tcs / of H_tcs_rcs' translation")
    point_name: str | None = Field(None, max_length=200)
    measured_at: UTCDateTime | None = None
    yaw_deg: Finite | None = Field(None, description="Yaw of the RCS x axis about the TCS z axis")
    imu_yaw_deg: Finite | None = Field(None, description="IMU heading (needs heading readings)")
    imu_roll_deg: ImuTiltDeg = Field(None, description=(
        "Roll (about the robot's x axis) read by its IMU [deg]; with imu_pitch_deg the pose uses them "
        "instead of zero (sigma: the robot's imu_tilt_sigma_deg)"))
    imu_pitch_deg: ImuTiltDeg = Field(None, description="Pitch (about the robot's y axis) read by its IMU [deg]")
    H_tcs_rcs: Matrix4 | None = None

    @model_validator(mode="after")
    def _imu_tilt_pair(self):
        if (self.imu_roll_deg is None) != (self.imu_pitch_deg is None):
            raise ValueError("give both imu_roll_deg and imu_pitch_deg [deg] (or neither)")
        return self


class CaptureIn(In):
    image_id: int
    camera: Name
    plate: Name = Field(description="The observed plate P_n")
    robot_pose: PoseIn
    filename: str | None = Field(None, max_length=400)


class ReferencePointIn(In):
    point_name: str = Field("reference point", min_length=1, max_length=200)
    value: Vec3
    units: LengthUnits = "mm"
    measured_at: UTCDateTime | None = None


class ShotIn(In):
    point_px: Vec2 = Field(description="Pixel of the reference point in the robot image")
    robot_pose: PoseIn
    image_id: int | None = None
    camera: Name | None = None
    filename: str | None = Field(None, max_length=400)


class CapturePatch(In):
    """A correction of a stored capture: its robot pose (the image stays; replace it by removing the
    capture and adding a new one)."""

    robot_pose: PoseIn


class ShotPatch(In):
    """A correction of a stored evaluation shot: the reference point's pixel and/or the robot pose."""

    point_px: Vec2 | None = Field(None, description="Pixel of the reference point in the robot image")
    robot_pose: PoseIn | None = None


class HeadingReadingIn(In):
    point_name: str = Field("heading", min_length=1, max_length=200)
    reflector_tcs: Vec3
    units: LengthUnits = "mm"
    imu_yaw_deg: Finite
    measured_at: UTCDateTime | None = None


class FinaliseIn(In):
    result_id: int | None = Field(None, description="Accepted result (default: the latest)")
    note: str | None = Field(None, max_length=2000)
    override_reason: str | None = Field(None, max_length=2000, description=(
        "Why the result is accepted although it has failing checks; required (non-empty) then, "
        "else the finalisation answers 409 with the failing checks"))


# ------------------------------------------------------------------------------------------
# Responses
# ------------------------------------------------------------------------------------------
class ReadingOut(Out):
    id: int
    role: str
    point_name: str
    value: list[float] = Field(description="As entered")
    units: str
    value_mm: Vec3
    imu_yaw_deg: float | None
    measured_at: UTCDateTime | None
    created_at: UTCDateTime


class DetectionOut(Out):
    plate: str
    n_corners: int
    n_corners_total: int = Field(description="Corners of the plate")
    marker_ids: list[int]
    corner_ids: list[int]
    corners_px: list[Vec2]
    rms_px: float | None = Field(description="Reprojection RMS of the plate pose [px]")
    pose_ok: bool
    pose_error: str | None
    H_cam_plate: list[list[float]] | None


class ImageDetections(Out):
    image_id: int
    camera: str
    expected: list[str] = Field(description="Plates this image must show")
    found: list[str] = Field(description="Plates with a usable pose")
    missing: list[str] = Field(description="Expected plates without a usable pose")
    detections: list[DetectionOut] = Field(description="Every plate of the object that was seen")


class ChainLinkOut(Out):
    id: int = Field(description="Stable id (send it as expected_id when editing or removing the item)")
    index: int
    image_id: int
    filename: str
    camera: str
    plates: tuple[str, str]
    detection: ImageDetections | None = None


class StereoImageOut(Out):
    id: int = Field(description="Stable id (send it as expected_id when editing or removing the item)")
    index: int
    image_id: int
    filename: str
    camera: str | None
    nests_px: dict[str, Vec2]
    detection: ImageDetections | None = None


class CaptureOut(Out):
    id: int = Field(description="Stable id (send it as expected_id when editing or removing the item)")
    index: int
    image_id: int
    filename: str
    camera: str
    plate: str
    robot_pose: PoseReading
    detection: ImageDetections | None = None


class ShotOut(Out):
    id: int = Field(description="Stable id (send it as expected_id when editing or removing the item)")
    index: int
    point_px: Vec2
    robot_pose: PoseReading
    image_id: int | None
    filename: str | None
    camera: str | None


class EvaluationOut(Out):
    reference_point_tcs: Vec3 | None
    shots: list[ShotOut]


class NestStereoOut(Out):
    camera: str | None
    reflector_offset_mm: float
    images: list[StereoImageOut]


class ObjectOut(Out):
    id: int
    name: str | None
    reference_plate: str
    plates: dict[str, PlateOut]
    cameras: dict[str, CameraOut]
    chain: list[ChainLinkOut]
    nest_source: Literal["plate", "stereo"] | None
    nests_in_reference_plate: dict[str, Vec3] | None
    nest_stereo: NestStereoOut | None
    tracker_nests: list[ReadingOut] = Field(description="All nest readings, newest last (the newest "
                                                        "per nest name counts)")
    frozen: bool = Field(description="Used by a finalised session: edits are refused")
    session_ids: list[int]
    created_at: UTCDateTime


class ObjectSummary(Out):
    id: int
    name: str | None
    reference_plate: str
    plates: list[str]
    n_chain: int
    cameras: dict[str, CameraOut] = Field(default_factory=dict, description=(
        "The object's cameras by name (the chain camera): a new session reusing the object takes "
        "these by default, as a session camera of that name must agree in model, size, K and dist"))
    frozen: bool
    session_ids: list[int]
    created_at: UTCDateTime


class Completeness(Out):
    complete: bool
    missing: list[MissingItem]


class JobOut(Out):
    id: int
    job_id: int
    session_id: int
    kind: str
    state: JobState
    progress: float = Field(ge=0, le=1)
    message: str
    error: dict[str, Any] | None
    attempts: int
    result_id: int | None
    created_at: UTCDateTime
    started_at: UTCDateTime | None
    finished_at: UTCDateTime | None


class JobCreated(Out):
    job_id: int
    state: JobState
    created: bool = Field(True, description="false when the session's queued or running job was returned "
                                           "instead of queuing another")


class ResultSummary(Out):
    id: int
    session_id: int
    job_id: int | None
    created_at: UTCDateTime
    software_name: str
    software_version: str
    session_sha256: str
    H_ccs_rcs: list[list[float]]
    finalised: bool


class AxisSigma(BaseModel):
    translation_mm: list[float] = Field(description="1-sigma per axis [mm]")
    rotation_deg: list[float] = Field(description="1-sigma per axis [deg]")


class SolutionSigma(AxisSigma):
    """The delivered uncertainty (docs/formats.md): H_ccs_rcs along the CCS axes (the fields of
    :class:`AxisSigma`), H_rcs_ccs along the RCS axes, what it includes, k = 2 expanded."""

    model_config = ConfigDict(extra="allow")
    H_rcs_ccs: AxisSigma | None = Field(None, description="the camera pose in the robot frame, RCS axes")
    includes_systematic: bool = Field(False, description="the systematic terms are included")
    terms: list[str] = Field(default_factory=list, description="the budget groups the sigma includes")
    defaults_used: list[str] = Field(default_factory=list, description="inputs taken from documented defaults")
    coverage_factor: float = Field(2.0, description="k of the expanded uncertainty U = k sigma")


class ResultDocument(BaseModel):
    """A ``chaincal-result/1`` document (see docs/formats.md for every field)."""

    model_config = ConfigDict(extra="allow")
    format: Literal["chaincal-result/1"]
    H_ccs_rcs: list[list[float]]
    H_rcs_ccs: list[list[float]]
    solution: Literal["adjusted", "sequential"] = Field(
        "sequential", description="Which solution the top-level H_ccs_rcs carries")
    solution_reason: str | None = Field(None, description="One sentence why")
    solution_sigma: SolutionSigma | None = Field(
        None, description="translation_mm (3), rotation_deg (3): 1-sigma per axis of H_ccs_rcs (CCS axes); "
                          "H_rcs_ccs (RCS axes), includes_systematic, terms, defaults_used, coverage_factor")
    sequential: dict[str, Any] | None = Field(
        None, description="The paper's sequential solution: H_ccs_rcs, H_rcs_ccs, conventions")
    checks: list[CheckOut] = Field(default_factory=list, description="Named plausibility checks")


class Finalised(Out):
    result_id: int
    note: str | None
    override_reason: str | None = Field(None, description="Why failing checks were overridden")
    finalised_at: UTCDateTime


class RobotRef(Out):
    id: int
    name: str | None


class WorstCheck(Out):
    id: str
    status: Literal["pass", "warn", "fail"]
    message: str
    field: str | None = None


class ResultFigures(Out):
    """The figures of a session's latest result, for lists."""

    result_id: int
    solution: str = Field("sequential", description="which solution H_ccs_rcs carries")
    translation_mm: Vec3 = Field(description="translation of H_ccs_rcs [mm]")
    rotation_angle_deg: float = Field(description="rotation angle of H_ccs_rcs [deg]")
    euler_zyx_deg: Vec3 | None = Field(None, description="[yaw, pitch, roll] of H_ccs_rcs [deg]")
    sigma_translation_mm: Vec3 | None = Field(None, description="1-sigma of the translation per CCS axis "
                                              "[mm], when the result gives it")
    sigma_rotation_deg: Vec3 | None = Field(None, description="1-sigma of the rotation per CCS axis [deg], "
                                            "when the result gives it")
    e_perp_mean_mm: float | None = Field(None, description="mean evaluation error e_perp [mm], if evaluated")
    n_checks_failed: int = 0
    n_checks_warned: int = 0
    worst_check: WorstCheck | None = Field(None, description="the first failing check, else the first warning")


class SessionSummary(Out):
    id: int
    name: str | None
    robot: RobotRef
    object_id: int
    revision: int
    parent_id: int | None
    state: SessionState
    n_chain: int
    n_captures: int
    n_shots: int
    latest_result_id: int | None
    latest_job: JobCreated | None
    figures: ResultFigures | None = None
    created_at: UTCDateTime
    updated_at: UTCDateTime


class SessionDetail(SessionSummary):
    robot_detail: RobotOut
    cameras: dict[str, CameraOut]
    object: ObjectOut
    captures: list[CaptureOut]
    evaluation: EvaluationOut | None
    heading_readings: list[ReadingOut]
    completeness: Completeness
    stale_inputs: list[str] = Field(default_factory=list, description=(
        "What changed in the inputs since the latest result was computed (empty: the result is "
        "of the current inputs, or there is none); finalising a stale result answers 409"))
    finalised: Finalised | None
    results: list[ResultSummary]
    jobs: list[JobOut]


class RobotHistoryEntry(Out):
    """One calibration of a robot: its result's H_ccs_rcs and the drift against the first one."""

    session_id: int
    session_name: str | None
    session_created_at: UTCDateTime
    result_id: int
    computed_at: UTCDateTime
    finalised: bool = Field(description="the session's finalised result (else its newest)")
    translation_mm: Vec3 = Field(description="translation of H_ccs_rcs [mm] (RCS origin in CCS)")
    rotation_vector_deg: Vec3 = Field(description="rotation vector of H_ccs_rcs [deg]")
    sigma_translation_mm: Vec3 | None = Field(None, description="1-sigma per CCS axis [mm]; null when unknown")
    sigma_rotation_deg: Vec3 | None = Field(None, description="1-sigma per CCS axis [deg]; null when unknown")
    drift_translation_mm: Vec3 = Field(description="t - t_ref per CCS axis [mm]")
    drift_mm: float = Field(description="|t - t_ref| [mm]")
    drift_rotation_deg: Vec3 = Field(description="rotation vector of R_ref^T R [deg]")
    drift_angle_deg: float = Field(description="rotation angle of R_ref^T R [deg]")
    moved: bool | None = Field(None, description="a translation axis differs from the reference by "
                               "more than 3 sigma of the difference; null for the reference or "
                               "when a sigma is unknown")


class RobotHistory(Out):
    """The calibrations of one robot over time (robot rows of the same name are one robot)."""

    robot: RobotRef
    robot_ids: list[int] = Field(description="the robot rows merged (same name)")
    n_sessions: int = Field(description="sessions of the robot, with or without a result")
    reference_session_id: int | None = Field(None, description="the first calibration, the drift's reference")
    entries: list[RobotHistoryEntry]


class BundleImported(Out):
    session_id: int
    object_id: int
    robot_id: int
    robot_name: str | None = Field(None, description="the robot's name or serial (null: unnamed)")
    images: int = Field(description="Images in the bundle")
    new_images: int = Field(description="Images not stored before (the rest were deduplicated)")


class Health(Out):
    status: Literal["ok"]
    version: str
    database: str
    revision: str | None
    workers: int


# ------------------------------------------------------------------------------------------
# Downloads, imports and studies (docs/results.md)
# ------------------------------------------------------------------------------------------
class DownloadItem(Out):
    kind: str = Field(description="Path segment(s) after .../downloads/")
    name: str = Field(description="What the file holds")
    filename: str
    media_type: str
    url: str


class DownloadList(Out):
    session_id: int
    result_id: int
    downloads: list[DownloadItem]
    unavailable: list[dict[str, Any]] = Field(default_factory=list,
                                              description="Downloads this result cannot give, and why")


class PoseImported(Out):
    H: list[list[float]] = Field(description="The pose as a 4x4 matrix, translation in mm")
    file: str
    robot_pose: dict[str, Any] = Field(description="Ready for robot_pose of a capture or shot: "
                                                   "{H_tcs_rcs, units: mm}")


class CameraImported(Out):
    camera: dict[str, Any] = Field(description="Camera spec usable in POST /api/sessions `cameras`")
    source_format: str
    residual_rms_px: float
    residual_max_px: float
    n_samples: int
    original: dict[str, Any]
    notes: list[str]


class StudyMemberIn(In):
    """A calibration of a group: a fixed result, or a session (its newest result at compute time)."""

    session_id: int | None = None
    result_id: int | None = None
    name: str | None = Field(None, min_length=1, max_length=200,
                             description="Name shown for the calibration (unique in the study)")

    @model_validator(mode="after")
    def _one(self):
        if (self.session_id is None) == (self.result_id is None):
            raise ValueError("give exactly one of session_id and result_id")
        return self


class StudyGroupIn(In):
    name: str = Field(min_length=1, max_length=200)
    members: list[StudyMemberIn] = Field(min_length=1, max_length=500)
    evaluation_session_id: int | None = Field(
        None, description="Session whose evaluation block (reference point and shots) tests the group")


class StudyCreate(In):
    name: str = Field(min_length=1, max_length=200)
    description: str | None = Field(None, max_length=5000)
    groups: list[StudyGroupIn] = Field(min_length=1, max_length=50)


class StudyGroupSummary(Out):
    name: str
    n_members: int
    evaluation_session_id: int | None


class StudySummary(Out):
    id: int
    name: str
    description: str | None
    created_at: datetime
    groups: list[StudyGroupSummary]


class StudyCreated(Out):
    id: int
    url: str
