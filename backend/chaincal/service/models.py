"""SQLAlchemy 2 models of the store.

The schema follows the calibration set-up:

* catalogue rows shared by everything: :class:`Image` (BLOB, deduplicated by SHA-256),
  :class:`Camera`, :class:`Plate`, :class:`Robot`;
* :class:`CalibrationObject` — the plate chain as it stands on the floor: plates, chain images,
  nests in the reference plate (given or by stereo) and the tracker readings of the nests. One
  object serves many robots while the set-up stands;
* :class:`CalibrationSession` — one robot calibrated against one object: robot, captures,
  evaluation set, heading-alignment readings;
* :class:`TrackerReading` — every tracker value exactly as entered (value, units, time, point
  name) beside its value in millimetres;
* :class:`Detection` — detected ChArUco corners per image, plate and camera;
* :class:`Job` and :class:`Result` — pipeline runs; results are only ever added;
* :class:`Finalisation` — marks a session immutable (edits go to a new revision).

Times are naive UTC.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (JSON, Boolean, CheckConstraint, DateTime, Float, ForeignKey, Integer, LargeBinary,
                        String, Text, UniqueConstraint, event)
from sqlalchemy import inspect as sa_inspect
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, deferred, mapped_column, relationship

from .errors import Invalid


def utcnow() -> datetime:
    """Current time, naive UTC (what the store keeps)."""
    return datetime.now(UTC).replace(tzinfo=None)


class Base(DeclarativeBase):
    """Declarative base of all tables."""

    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON}


# ------------------------------------------------------------------------------------------
# Catalogue
# ------------------------------------------------------------------------------------------
class Image(Base):
    """An uploaded image, stored once per distinct content (SHA-256)."""

    __tablename__ = "images"

    id: Mapped[int] = mapped_column(primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    format: Mapped[str] = mapped_column(String(8))  # png, jpeg, tiff, bmp
    byte_size: Mapped[int] = mapped_column(Integer)
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    channels: Mapped[int] = mapped_column(Integer)
    bit_depth: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = deferred(mapped_column(LargeBinary, nullable=False))
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class Camera(Base):
    """Camera intrinsics (OpenCV model) and where they came from."""

    __tablename__ = "cameras"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)  # bundle CameraSpec
    source: Mapped[str | None] = mapped_column(Text, nullable=True)
    fingerprint: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class Plate(Base):
    """A ChArUco plate specification."""

    __tablename__ = "plates"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)  # targets.PlateSpec
    fingerprint: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class Robot(Base):
    """A robot and the lever arm of its reflector in RCS [mm]."""

    __tablename__ = "robots"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str | None] = mapped_column(String(200), nullable=True)
    reflector_rcs: Mapped[list[Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    # precision target of the next-best-view guidance for this robot's sessions (None: default)
    target_translation_mm: Mapped[float | None] = mapped_column(Float, nullable=True)
    target_rotation_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    # what the cell knows of its tilts (None: the adjustment's defaults, docs/adjustment.md)
    floor_tilt_sigma_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    imu_tilt_sigma_deg: Mapped[float | None] = mapped_column(Float, nullable=True)


# ------------------------------------------------------------------------------------------
# Calibration object
# ------------------------------------------------------------------------------------------
class CalibrationObject(Base):
    """The plate chain with its nests and the tracker readings of the nests."""

    __tablename__ = "calibration_objects"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str | None] = mapped_column(String(200), nullable=True)
    reference_plate: Mapped[str] = mapped_column(String(100))
    nest_source: Mapped[str | None] = mapped_column(String(10), nullable=True)  # plate | stereo
    stereo_camera: Mapped[str | None] = mapped_column(String(100), nullable=True)
    stereo_offset_mm: Mapped[float] = mapped_column(Float, default=0.0)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("calibration_objects.id"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow, onupdate=utcnow)

    plates: Mapped[list[ObjectPlate]] = relationship(cascade="all, delete-orphan",
                                                     order_by="ObjectPlate.id")
    cameras: Mapped[list[ObjectCamera]] = relationship(cascade="all, delete-orphan",
                                                       order_by="ObjectCamera.id")
    chain: Mapped[list[ChainLink]] = relationship(cascade="all, delete-orphan",
                                                  order_by="ChainLink.position")
    nests: Mapped[list[Nest]] = relationship(cascade="all, delete-orphan", order_by="Nest.id")
    stereo_images: Mapped[list[StereoImage]] = relationship(cascade="all, delete-orphan",
                                                            order_by="StereoImage.position")
    readings: Mapped[list[TrackerReading]] = relationship(
        cascade="all, delete-orphan", order_by="TrackerReading.id",
        primaryjoin="TrackerReading.object_id == CalibrationObject.id")
    sessions: Mapped[list[CalibrationSession]] = relationship(back_populates="object")


class ObjectPlate(Base):
    """A plate of a calibration object, under the name the session uses (``P0``...)."""

    __tablename__ = "object_plates"
    __table_args__ = (UniqueConstraint("object_id", "key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    object_id: Mapped[int] = mapped_column(ForeignKey("calibration_objects.id", ondelete="CASCADE"))
    key: Mapped[str] = mapped_column(String(100))
    plate_id: Mapped[int] = mapped_column(ForeignKey("plates.id"))
    plate: Mapped[Plate] = relationship()


class ObjectCamera(Base):
    """A camera used by the object's chain or stereo images, under its session name."""

    __tablename__ = "object_cameras"
    __table_args__ = (UniqueConstraint("object_id", "key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    object_id: Mapped[int] = mapped_column(ForeignKey("calibration_objects.id", ondelete="CASCADE"))
    key: Mapped[str] = mapped_column(String(100))
    camera_id: Mapped[int] = mapped_column(ForeignKey("cameras.id"))
    camera: Mapped[Camera] = relationship()


class ChainLink(Base):
    """A chain image linking plates ``plate_from`` (P_{i-1}) and ``plate_to`` (P_i)."""

    __tablename__ = "chain_links"

    id: Mapped[int] = mapped_column(primary_key=True)
    object_id: Mapped[int] = mapped_column(ForeignKey("calibration_objects.id", ondelete="CASCADE"),
                                           index=True)
    position: Mapped[int] = mapped_column(Integer)
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id"))
    filename: Mapped[str] = mapped_column(String(500))
    camera_key: Mapped[str] = mapped_column(String(100))
    plate_from: Mapped[str] = mapped_column(String(100))
    plate_to: Mapped[str] = mapped_column(String(100))
    image: Mapped[Image] = relationship()


class Nest(Base):
    """A nest (reflector centre) given in the reference plate's frame [mm]."""

    __tablename__ = "nests"
    __table_args__ = (UniqueConstraint("object_id", "name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    object_id: Mapped[int] = mapped_column(ForeignKey("calibration_objects.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(100))
    x_mm: Mapped[float] = mapped_column(Float)
    y_mm: Mapped[float] = mapped_column(Float)
    z_mm: Mapped[float] = mapped_column(Float)


class StereoImage(Base):
    """An image of the reference plate and nests, with each nest's pixel centre."""

    __tablename__ = "stereo_images"

    id: Mapped[int] = mapped_column(primary_key=True)
    object_id: Mapped[int] = mapped_column(ForeignKey("calibration_objects.id", ondelete="CASCADE"))
    position: Mapped[int] = mapped_column(Integer)
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id"))
    filename: Mapped[str] = mapped_column(String(500))
    camera_key: Mapped[str | None] = mapped_column(String(100), nullable=True)
    nests_px: Mapped[dict[str, Any]] = mapped_column(JSON)
    image: Mapped[Image] = relationship()


class TrackerReading(Base):
    """A laser-tracker reading exactly as entered, with its value converted to mm.

    ``role`` is ``nest`` (object), ``capture``/``shot`` (robot reflector for a pose),
    ``reference_point`` (evaluation) or ``heading`` (heading alignment, with ``imu_yaw_deg``).
    """

    __tablename__ = "tracker_readings"
    __table_args__ = (CheckConstraint("units IN ('mm', 'm', 'in')", name="ck_reading_units"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    object_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration_objects.id", ondelete="CASCADE"), nullable=True, index=True)
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration_sessions.id", ondelete="CASCADE"), nullable=True, index=True)
    role: Mapped[str] = mapped_column(String(20))
    point_name: Mapped[str] = mapped_column(String(200))
    value: Mapped[list[Any]] = mapped_column(JSON)  # as entered
    units: Mapped[str] = mapped_column(String(4))
    x_mm: Mapped[float] = mapped_column(Float)
    y_mm: Mapped[float] = mapped_column(Float)
    z_mm: Mapped[float] = mapped_column(Float)
    imu_yaw_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    measured_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)

    @property
    def mm(self) -> list[float]:
        return [self.x_mm, self.y_mm, self.z_mm]


# ------------------------------------------------------------------------------------------
# Calibration session
# ------------------------------------------------------------------------------------------
class CalibrationSession(Base):
    """One robot calibrated against one calibration object."""

    __tablename__ = "calibration_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str | None] = mapped_column(String(200), nullable=True)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robots.id"), index=True)
    object_id: Mapped[int] = mapped_column(ForeignKey("calibration_objects.id"), index=True)
    revision: Mapped[int] = mapped_column(Integer, default=1)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("calibration_sessions.id"), nullable=True)
    imported_session_json: Mapped[str | None] = deferred(mapped_column(Text, nullable=True))
    # precision target of the next-best-view guidance (None: the robot's, else the default)
    target_translation_mm: Mapped[float | None] = mapped_column(Float, nullable=True)
    target_rotation_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    #: the inputs are complete (a session without run is "ready", else "draft"); kept by the
    #: store's write transactions (store.summaries), None until known (revision 0007)
    inputs_complete: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow, index=True)
    updated_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow, onupdate=utcnow)

    robot: Mapped[Robot] = relationship()
    object: Mapped[CalibrationObject] = relationship(back_populates="sessions")
    cameras: Mapped[list[SessionCamera]] = relationship(cascade="all, delete-orphan",
                                                        order_by="SessionCamera.id")
    captures: Mapped[list[CaptureRow]] = relationship(cascade="all, delete-orphan",
                                                      order_by="CaptureRow.position")
    evaluation: Mapped[EvaluationSet | None] = relationship(cascade="all, delete-orphan",
                                                            uselist=False)
    readings: Mapped[list[TrackerReading]] = relationship(
        cascade="all, delete-orphan", order_by="TrackerReading.id",
        primaryjoin="TrackerReading.session_id == CalibrationSession.id")


class SessionCamera(Base):
    """A camera of a session (robot camera; also any camera of the object), by name."""

    __tablename__ = "session_cameras"
    __table_args__ = (UniqueConstraint("session_id", "key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("calibration_sessions.id", ondelete="CASCADE"))
    key: Mapped[str] = mapped_column(String(100))
    camera_id: Mapped[int] = mapped_column(ForeignKey("cameras.id"))
    camera: Mapped[Camera] = relationship()


class CaptureRow(Base):
    """A robot capture: an image of the observed plate and the robot pose (mm, deg)."""

    __tablename__ = "captures"

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("calibration_sessions.id", ondelete="CASCADE"),
                                            index=True)
    position: Mapped[int] = mapped_column(Integer)
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id"))
    filename: Mapped[str] = mapped_column(String(500))
    camera_key: Mapped[str] = mapped_column(String(100))
    plate_key: Mapped[str] = mapped_column(String(100))
    robot_pose: Mapped[dict[str, Any]] = mapped_column(JSON)  # bundle PoseReading, mm
    reading_id: Mapped[int | None] = mapped_column(
        ForeignKey("tracker_readings.id", ondelete="SET NULL"), nullable=True)
    image: Mapped[Image] = relationship()


class EvaluationSet(Base):
    """The evaluation of a session: the tracker reference point and shots of it."""

    __tablename__ = "evaluation_sets"

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(
        ForeignKey("calibration_sessions.id", ondelete="CASCADE"), unique=True)
    reference_point_tcs: Mapped[list[Any] | None] = mapped_column(JSON, nullable=True)
    reading_id: Mapped[int | None] = mapped_column(
        ForeignKey("tracker_readings.id", ondelete="SET NULL"), nullable=True)
    shots: Mapped[list[ShotRow]] = relationship(cascade="all, delete-orphan",
                                                order_by="ShotRow.position")


class ShotRow(Base):
    """An evaluation shot: the reference point's pixel and the robot pose."""

    __tablename__ = "shots"

    id: Mapped[int] = mapped_column(primary_key=True)
    evaluation_id: Mapped[int] = mapped_column(ForeignKey("evaluation_sets.id", ondelete="CASCADE"),
                                               index=True)
    position: Mapped[int] = mapped_column(Integer)
    point_px: Mapped[list[Any]] = mapped_column(JSON)
    robot_pose: Mapped[dict[str, Any]] = mapped_column(JSON)
    image_id: Mapped[int | None] = mapped_column(ForeignKey("images.id"), nullable=True)
    filename: Mapped[str | None] = mapped_column(String(500), nullable=True)
    camera_key: Mapped[str | None] = mapped_column(String(100), nullable=True)
    reading_id: Mapped[int | None] = mapped_column(
        ForeignKey("tracker_readings.id", ondelete="SET NULL"), nullable=True)


class Detection(Base):
    """ChArUco corners of one plate found in one image (and the plate pose with that camera)."""

    __tablename__ = "detections"
    __table_args__ = (UniqueConstraint("image_id", "plate_id", "camera_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id", ondelete="CASCADE"), index=True)
    plate_id: Mapped[int] = mapped_column(ForeignKey("plates.id"))
    camera_id: Mapped[int] = mapped_column(ForeignKey("cameras.id"))
    n_corners: Mapped[int] = mapped_column(Integer)
    corner_ids: Mapped[list[Any]] = mapped_column(JSON)
    corners_px: Mapped[list[Any]] = mapped_column(JSON)
    marker_ids: Mapped[list[Any]] = mapped_column(JSON)
    rms_px: Mapped[float | None] = mapped_column(Float, nullable=True)
    H_cam_plate: Mapped[list[Any] | None] = mapped_column(JSON, nullable=True)
    pose_error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


# ------------------------------------------------------------------------------------------
# Jobs and results (revision 0002)
# ------------------------------------------------------------------------------------------
class Job(Base):
    """A pipeline run of a session snapshot, claimed and executed by a worker."""

    __tablename__ = "jobs"
    __table_args__ = (CheckConstraint("state IN ('queued', 'running', 'succeeded', 'failed')",
                                      name="ck_job_state"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("calibration_sessions.id", ondelete="CASCADE"),
                                            index=True)
    kind: Mapped[str] = mapped_column(String(20), default="run")
    state: Mapped[str] = mapped_column(String(10), default="queued", index=True)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(Text, default="queued")
    error: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    session_json: Mapped[str] = deferred(mapped_column(Text, nullable=False))
    image_map: Mapped[dict[str, Any]] = deferred(mapped_column(JSON, nullable=False))
    worker_id: Mapped[str | None] = mapped_column(String(200), nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    result_id: Mapped[int | None] = mapped_column(Integer, nullable=True)


class Result(Base):
    """A computed ``chaincal-result/1`` document; rows are only ever inserted."""

    __tablename__ = "results"

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("calibration_sessions.id", ondelete="CASCADE"),
                                            index=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"),
                                               unique=True, nullable=True)
    session_sha256: Mapped[str] = mapped_column(String(64))
    #: digest of the inputs (validated session and image bytes) the result was computed from,
    #: see :func:`chaincal.service.store.staleness.inputs_digest`; None for results stored before it
    inputs_digest: Mapped[str | None] = mapped_column(String(64), nullable=True)
    inputs: Mapped[dict[str, Any]] = mapped_column(JSON)
    software_name: Mapped[str] = mapped_column(String(100))
    software_version: Mapped[str] = mapped_column(String(50))
    H_ccs_rcs: Mapped[list[Any]] = mapped_column(JSON)
    document: Mapped[str] = deferred(mapped_column(Text, nullable=False))
    #: what lists show of the result (chaincal.service.figures), written with it (revision 0007)
    figures: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class Finalisation(Base):
    """Marks a session (and its calibration object) immutable, with the accepted result."""

    __tablename__ = "finalisations"

    session_id: Mapped[int] = mapped_column(
        ForeignKey("calibration_sessions.id", ondelete="CASCADE"), primary_key=True)
    result_id: Mapped[int] = mapped_column(ForeignKey("results.id"))
    note: Mapped[str | None] = mapped_column(Text, nullable=True)
    override_reason: Mapped[str | None] = mapped_column(Text, nullable=True)  # revision 0005
    finalised_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


# ------------------------------------------------------------------------------------------
# Studies (revision 0003_studies)
# ------------------------------------------------------------------------------------------
class Study(Base):
    """A study: groups of calibrations compared for precision and accuracy (docs/results.md)."""

    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    description: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow, onupdate=utcnow)
    groups: Mapped[list["StudyGroupRow"]] = relationship(
        back_populates="study", cascade="all, delete-orphan", order_by="StudyGroupRow.position")


class StudyGroupRow(Base):
    """A named group of a study and the session whose evaluation block tests it (if any)."""

    __tablename__ = "study_groups"
    __table_args__ = (UniqueConstraint("study_id", "name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    name: Mapped[str] = mapped_column(String(200))
    evaluation_session_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration_sessions.id", ondelete="SET NULL"), nullable=True)
    study: Mapped[Study] = relationship(back_populates="groups")
    members: Mapped[list["StudyMember"]] = relationship(
        back_populates="group", cascade="all, delete-orphan", order_by="StudyMember.position")


class StudyMember(Base):
    """One calibration of a group: a fixed result, or a session (its latest result)."""

    __tablename__ = "study_members"
    __table_args__ = (CheckConstraint("(session_id IS NULL) <> (result_id IS NULL)",
                                      name="ck_study_member_ref"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    group_id: Mapped[int] = mapped_column(ForeignKey("study_groups.id", ondelete="CASCADE"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    name: Mapped[str | None] = mapped_column(String(200), nullable=True)
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration_sessions.id", ondelete="CASCADE"), nullable=True)
    result_id: Mapped[int | None] = mapped_column(ForeignKey("results.id", ondelete="CASCADE"), nullable=True)
    group: Mapped[StudyGroupRow] = relationship(back_populates="members")


# ------------------------------------------------------------------------------------------
# Accounts, API tokens, browser logins, audit trail (revision 0004)
# ------------------------------------------------------------------------------------------
class User(Base):
    """An account: operator (runs calibrations), reviewer (reads, signs off) or admin."""

    __tablename__ = "users"
    __table_args__ = (CheckConstraint("role IN ('operator', 'reviewer', 'admin')", name="ck_user_role"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    role: Mapped[str] = mapped_column(String(20))
    password_hash: Mapped[str] = mapped_column(Text)  # argon2id, PHC string
    disabled: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    password_changed_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class ApiToken(Base):
    """A bearer token for a robot or a script, issued and revoked by an admin (hash only)."""

    __tablename__ = "api_tokens"
    __table_args__ = (CheckConstraint("role IN ('operator', 'reviewer', 'admin')", name="ck_token_role"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100))
    role: Mapped[str] = mapped_column(String(20))
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    prefix: Mapped[str] = mapped_column(String(16))
    created_by: Mapped[str | None] = mapped_column(String(200), nullable=True)
    #: the account at the root of the issuing chain (None: issued by the site, with the CLI)
    issuer_user_id: Mapped[int | None] = mapped_column(nullable=True, index=True)  # revision 0008
    #: the token whose request issued this one (None: issued by a login or the CLI)
    issuer_token_id: Mapped[int | None] = mapped_column(nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    last_used_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)


class WebSession(Base):
    """A browser login: the cookie's hash and the CSRF token the page must echo."""

    __tablename__ = "web_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(DateTime)


class AuditEvent(Base):
    """Who changed what and when (every accepted state-changing request, CLI account changes)."""

    __tablename__ = "audit_events"

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(DateTime, default=utcnow, index=True)
    actor: Mapped[str] = mapped_column(String(200))
    role: Mapped[str | None] = mapped_column(String(20), nullable=True)
    via: Mapped[str] = mapped_column(String(10))  # session, token, local, cli
    action: Mapped[str] = mapped_column(String(300))
    method: Mapped[str | None] = mapped_column(String(10), nullable=True)
    path: Mapped[str | None] = mapped_column(Text, nullable=True)
    status: Mapped[int | None] = mapped_column(Integer, nullable=True)
    session_id: Mapped[int | None] = mapped_column(Integer, nullable=True, index=True)
    detail: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


# ------------------------------------------------------------------------------------------
# One length limit for every store
# ------------------------------------------------------------------------------------------
@event.listens_for(Session, "before_flush")
def _refuse_long_text(session, flush_context, instances) -> None:
    """Refuse (422) a text longer than its column before anything is written.

    PostgreSQL refuses a ``varchar(200)`` value of 201 characters; SQLite would keep it. Checking
    the declared lengths here gives one rule for both stores, whichever way the text came in (a
    request body, an imported session.json, the CLI).
    """

    for obj in list(session.new) + list(session.dirty):
        mapper = sa_inspect(obj).mapper
        for attr in mapper.column_attrs:
            col = attr.columns[0]
            limit = getattr(col.type, "length", None)
            value = obj.__dict__.get(attr.key)
            if limit and isinstance(col.type, String) and isinstance(value, str) and len(value) > limit:
                what = mapper.class_.__tablename__.replace("_", " ").rstrip("s")
                raise Invalid(f"{attr.key} of the {what} has {len(value)} characters; at most {limit} "
                              "are kept, shorten it", field=attr.key, limit=limit)
