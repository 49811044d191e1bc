"""The session bundle ``chaincal-bundle/1``: a folder (or zip) with ``session.json`` and images.

The pydantic models below are the single definition of the format; ``docs/formats.md`` documents
it for people. :func:`load_bundle` reads a folder or a zip and returns the validated model and an
:class:`ImageSource` that decodes each image once.
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import (BaseModel, ConfigDict, Field, ValidationError, field_validator,
                      model_validator)

from .errors import BundleError, ImageError
from .geometry import CameraModel, is_rigid
# image files (no pydantic there); decode_image and sha256 stay importable from here
from .imagefiles import decode_image, folder_fetch, safe_member, sha256  # noqa: F401
from .nesting import MAX_DEPTH, json_depth
from .targets import PlateSpec

FORMAT = "chaincal-bundle/1"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
Vec2 = tuple[Finite, Finite]
Matrix4 = tuple[tuple[Finite, Finite, Finite, Finite], ...]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Units(_Model):
    length: Literal["mm"] = Field("mm", description="Only millimetres are accepted")
    angle: Literal["deg"] = Field("deg", description="Only degrees are accepted")


class CameraSpec(_Model):
    model: Literal["opencv"] = "opencv"
    width: int = Field(gt=0, description="Image width [px]")
    height: int = Field(gt=0, description="Image height [px]")
    K: tuple[tuple[Finite, Finite, Finite], tuple[Finite, Finite, Finite], tuple[Finite, Finite, Finite]]
    dist: list[Finite] = Field(default_factory=list,
                               description="OpenCV distortion coefficients: 0, 4, 5, 8, 12 or 14")
    source: str | None = Field(None, description="Where the intrinsics came from")
    std_deviations: list[Finite] | None = Field(None, description=(
        "1-sigma standard deviations of the intrinsics in OpenCV's stdDeviationsIntrinsics order "
        "(fx, fy, cx, cy [px], k1, k2, p1, p2, k3, k4, k5, k6, s1-s4, tau_x, tau_y): 4 plus as "
        "many as dist has (up to the 18 calibrateCameraExtended returns); without it a default "
        "per camera applies (docs/adjustment.md)"))

    @field_validator("dist")
    @classmethod
    def _dist(cls, v):
        if len(v) not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f"{len(v)} distortion coefficients given; OpenCV accepts 0, 4, 5, 8, 12 or 14")
        return v

    @field_validator("K")
    @classmethod
    def _K(cls, v):
        if v[0][0] <= 0 or v[1][1] <= 0:
            raise ValueError("fx and fy must be positive")
        if v[2] != (0.0, 0.0, 1.0):
            raise ValueError("the last row of K must be [0, 0, 1]")
        if v[0][1] != 0 or v[1][0] != 0:
            raise ValueError("K must have zero skew: [[fx,0,cx],[0,fy,cy],[0,0,1]]")
        return v

    def model_obj(self):
        return CameraModel(np.array(self.K), np.array(self.dist), self.width, self.height)


class ChainImage(_Model):
    image: str
    camera: str
    plates: tuple[str, str] = Field(description="[P_{i-1}, P_i]: the two plates the image links")


class TrackerBlock(_Model):
    nests: dict[str, Vec3] = Field(description="Tracker readings of the reflector centres in TCS [mm]")


class RobotBlock(_Model):
    reflector_rcs: Vec3 = Field(description="Robot reflector centre in RCS [mm] (lever arm)")
    name: str | None = None
    floor_tilt_sigma_deg: Finite | None = Field(None, description=(
        "1-sigma tilt of the floor at the robot poses about each horizontal axis [deg] (half of "
        "its variance common to all poses, half per pose); default 0.05 deg, a good factory "
        "floor (docs/adjustment.md)"))
    imu_tilt_sigma_deg: Finite | None = Field(None, description=(
        "1-sigma of the IMU's roll and pitch readings (robot_pose.imu_roll_deg / imu_pitch_deg) "
        "[deg]; default 0.02 deg"))


class PoseReading(_Model):
    """A robot pose: tracker reflector position plus heading, or the full transform."""

    reflector_tcs: Vec3 | None = None
    yaw_deg: Finite | None = None
    imu_yaw_deg: Finite | None = None
    imu_roll_deg: Finite | None = Field(None, description=(
        "roll of the robot (about its x axis, after yaw and pitch) read by its IMU [deg]; with "
        "imu_pitch_deg the pose uses them instead of zero"))
    imu_pitch_deg: Finite | None = Field(None, description="pitch (about the robot's y axis) read by its IMU [deg]")
    H_tcs_rcs: Matrix4 | None = None

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.imu_roll_deg is None) != (self.imu_pitch_deg is None):
            raise ValueError("give both imu_roll_deg and imu_pitch_deg (or neither)")
        if self.H_tcs_rcs is not None:
            if self.reflector_tcs is not None or self.yaw_deg is not None or self.imu_yaw_deg is not None:
                raise ValueError("give either H_tcs_rcs or reflector_tcs with a heading, not both")
            if self.imu_roll_deg is not None:
                raise ValueError("H_tcs_rcs already holds roll and pitch; give imu_roll_deg/imu_pitch_deg "
                                 "with reflector_tcs and a heading instead")
            H = np.array(self.H_tcs_rcs, dtype=float)
            if H.shape != (4, 4) or not is_rigid(H, 1e-6):
                raise ValueError("H_tcs_rcs must be a 4x4 rigid transform (orthonormal rotation, last row 0 0 0 1)")
            return self
        if self.reflector_tcs is None:
            raise ValueError("give reflector_tcs with yaw_deg (or imu_yaw_deg), or H_tcs_rcs")
        if (self.yaw_deg is None) == (self.imu_yaw_deg is None):
            raise ValueError("give exactly one heading: yaw_deg (in TCS) or imu_yaw_deg (needs heading_alignment)")
        return self


class Capture(_Model):
    image: str
    camera: str
    plate: str
    robot_pose: PoseReading


class Shot(_Model):
    point_px: Vec2 = Field(description="Image point of the reference point [px, OpenCV convention]")
    robot_pose: PoseReading
    image: str | None = None
    camera: str | None = None


class EvaluationBlock(_Model):
    reference_point_tcs: Vec3
    shots: list[Shot] = Field(default_factory=list)


class NestStereoImage(_Model):
    image: str
    nests_px: dict[str, Vec2] = Field(description="Pixel centre of each nest in this image")
    camera: str | None = None


class NestStereo(_Model):
    """Nest centres measured by stereo: >= 2 images of P0 with the nests' pixel centres.

    Each nest is triangulated in P0 from the rays of all images (using each image's P0 pose), then
    moved by ``reflector_offset_mm`` along the plate normal: reflector centre = triangulated
    point - offset * z_P0. The plate's z axis points into the board, so a positive offset puts the
    reflector centre in front of the board, on the side of the camera.
    """

    camera: str
    reflector_offset_mm: Finite = 0.0
    pick_sigma_px: Finite = Field(0.3, gt=0, le=20, description=(
        "Standard deviation of a nest's pixel centre in an image [px] (how precisely the centres "
        "are picked); with the rays' geometry it gives each triangulated nest's sigma"))
    images: list[NestStereoImage] = Field(min_length=2)


class HeadingReading(_Model):
    reflector_tcs: Vec3
    imu_yaw_deg: Finite


class HeadingAlignment(_Model):
    """Reflector readings with IMU headings while the robot turns on the spot (>= 3 headings)."""

    readings: list[HeadingReading] = Field(min_length=3)


class RunSettings(_Model):
    """Settings of a run that belong to the set-up (``settings`` block; all optional)."""

    robot_size_mm: Finite = Field(2500.0, gt=0, le=1e5, description=(
        "Largest distance between two points of the robot (camera centre, reflector) [mm]; the "
        "robot.lever_arm check fails beyond it"))
    min_plate_corners: int = Field(4, ge=4, le=10000, description=(
        "Fewest corners a plate pose is computed from (at least 4, non-collinear; a board with "
        "fewer corners than this needs all of them); fewer than 6 warns"))
    solution: Literal["adjusted", "sequential"] = Field("adjusted", description=(
        "Which solution the top-level H_ccs_rcs carries: the joint adjustment (when it converged "
        "and its checks pass) or the paper's sequential chain"))
    plate_scale: Literal["nominal", "estimate", "auto"] = Field("estimate", description=(
        "Print scale of the plates in the joint adjustment: held at the nominal (or plate_scale "
        "measured) size, estimated where the data make it observable and significant, or auto: "
        "estimated when the nests come from nest_stereo (the tracker then fixes P0's scale), "
        "held with certificate nests (docs/adjustment.md)"))


class PlateScaleMeasurement(_Model):
    """A plate's print scale measured by the operator (e.g. a ruler over the whole board)."""

    factor: Finite = Field(description="printed size / nominal size, e.g. 0.9963 for 0.37 % small")
    sigma: Finite = Field(ge=0, description="standard deviation of the factor, e.g. 0.0003")


class Bundle(_Model):
    format: Literal["chaincal-bundle/1"]
    name: str | None = None
    units: Units = Field(default_factory=Units)
    cameras: dict[str, CameraSpec]
    plates: dict[str, PlateSpec]
    reference_plate: str
    nests_in_reference_plate: dict[str, Vec3] | None = None
    nest_stereo: NestStereo | None = None
    chain: list[ChainImage] = Field(default_factory=list)
    tracker: TrackerBlock
    robot: RobotBlock
    captures: list[Capture] = Field(min_length=1)
    evaluation: EvaluationBlock | None = None
    heading_alignment: HeadingAlignment | None = None
    settings: RunSettings | None = None
    plate_scale: dict[str, PlateScaleMeasurement] | None = Field(
        None, description="measured print scale of some plates; the adjustment holds or weighs them")

    @model_validator(mode="after")
    def _references(self):
        errors: list[tuple[str, str]] = list(_uncertainty_errors(self))
        for p, m in (self.plate_scale or {}).items():
            if p not in self.plates:
                errors.append((f"plate_scale.{p}", f"plate {p!r} is not defined in plates"))
            elif not 0.95 <= m.factor <= 1.05:
                errors.append((f"plate_scale.{p}.factor",
                               f"a print scale is printed/nominal size near 1, e.g. 0.9963 for 0.37 % small "
                               f"(got {m.factor}; a percentage or a size in mm?)"))
            elif m.sigma > 0.02:
                errors.append((f"plate_scale.{p}.sigma",
                               f"the sigma of a print scale is a fraction, e.g. 0.0003 (got {m.sigma})"))
        if self.reference_plate not in self.plates:
            errors.append(("reference_plate", f"plate {self.reference_plate!r} is not defined in plates"))
        for i, c in enumerate(self.chain):
            if c.camera not in self.cameras:
                errors.append((f"chain[{i}].camera", f"camera {c.camera!r} is not defined in cameras"))
            for j, p in enumerate(c.plates):
                if p not in self.plates:
                    errors.append((f"chain[{i}].plates[{j}]", f"plate {p!r} is not defined in plates"))
            if c.plates[0] == c.plates[1]:
                errors.append((f"chain[{i}].plates", "a chain image must link two different plates"))
        for i, c in enumerate(self.captures):
            if c.camera not in self.cameras:
                errors.append((f"captures[{i}].camera", f"camera {c.camera!r} is not defined in cameras"))
            if c.plate not in self.plates:
                errors.append((f"captures[{i}].plate", f"plate {c.plate!r} is not defined in plates"))
        if (self.nests_in_reference_plate is None) == (self.nest_stereo is None):
            errors.append(("nests_in_reference_plate",
                           "give exactly one of nests_in_reference_plate or nest_stereo"))
        if self.nest_stereo is not None and self.nest_stereo.camera not in self.cameras:
            errors.append(("nest_stereo.camera", f"camera {self.nest_stereo.camera!r} is not defined"))
        poses = [(f"captures[{i}].robot_pose", c.robot_pose) for i, c in enumerate(self.captures)]
        if self.evaluation:
            poses += [(f"evaluation.shots[{i}].robot_pose", s.robot_pose)
                      for i, s in enumerate(self.evaluation.shots)]
        for path, p in poses:
            if p.imu_yaw_deg is not None and self.heading_alignment is None:
                errors.append((f"{path}.imu_yaw_deg",
                               "imu_yaw_deg needs a heading_alignment block (or give yaw_deg in TCS)"))
        if errors:
            field, msg = errors[0]
            raise BundleError(msg, field=field, file="session.json")
        return self

    def image_names(self) -> list[str]:
        names = [c.image for c in self.chain] + [c.image for c in self.captures]
        if self.nest_stereo:
            names += [i.image for i in self.nest_stereo.images]
        if self.evaluation:
            names += [s.image for s in self.evaluation.shots if s.image]
        return list(dict.fromkeys(names))

    def image_cameras(self) -> dict[str, str]:
        """Camera name of every image of the bundle (the first use of an image decides)."""
        cam_of: dict[str, str] = {}
        for c in self.chain:
            cam_of.setdefault(c.image, c.camera)
        for c in self.captures:
            cam_of.setdefault(c.image, c.camera)
        if self.nest_stereo:
            for im in self.nest_stereo.images:
                cam_of.setdefault(im.image, im.camera or self.nest_stereo.camera)
        if self.evaluation:
            for sh in self.evaluation.shots:
                if sh.image:
                    cam_of.setdefault(sh.image, self.shot_camera(sh))
        return cam_of

    def shot_camera(self, shot: Shot) -> str:
        return shot.camera or self.captures[0].camera


MAX_TILT_SIGMA_DEG = 2.0  # a floor or IMU tilt sigma above this is a unit slip (mrad, arcmin, %)
MAX_IMU_TILT_DEG = 15.0  # a floor robot tilts a few degrees at most


def _camera_std_errors(name: str, cam: CameraSpec) -> list[tuple[str, str]]:
    """Errors of ``cameras.<name>.std_deviations`` (count, sign, unit slips)."""
    sd = cam.std_deviations
    if sd is None:
        return []
    field = f"cameras.{name}.std_deviations"
    n_max = 4 + max(len(cam.dist), 0)
    if not 4 <= len(sd) <= 18:
        return [(field, f"{len(sd)} values given; give fx, fy, cx, cy and the distortion terms' "
                        f"standard deviations (4 to 18 values, OpenCV's stdDeviationsIntrinsics order)")]
    if len(sd) > n_max and any(v != 0 for v in sd[n_max:]):
        return [(f"{field}[{n_max}]", f"the camera has {len(cam.dist)} distortion coefficients, so at most "
                                      f"{n_max} standard deviations can be non-zero (got {sd[n_max]})")]
    for i, v in enumerate(sd):
        if v < 0:
            return [(f"{field}[{i}]", f"a standard deviation cannot be negative (got {v})")]
    f = (cam.K[0][0], cam.K[1][1])
    for i in (0, 1):
        if sd[i] > 0.05 * f[i]:
            return [(f"{field}[{i}]", f"the sigma of {'fx' if i == 0 else 'fy'} is in px like fx ({f[i]:g} px); "
                                      f"{sd[i]:g} px is {100 * sd[i] / f[i]:.1f} % of it: a calibration that "
                                      "uncertain is unusable (a value in another unit?)")]
    # a principal point outside the image is a wrong size (or K), which the camera's own check
    # names; the sigma is then not compared with that size
    inside = 0 < cam.K[0][2] < cam.width and 0 < cam.K[1][2] < cam.height
    for i, size in ((2, cam.width), (3, cam.height)):
        if inside and sd[i] > 0.05 * size:
            return [(f"{field}[{i}]", f"the sigma of {'cx' if i == 2 else 'cy'} is in px; {sd[i]:g} px is more "
                                      f"than 5 % of the image ({size} px): a value in another unit?")]
    for i, v in enumerate(sd[4:], start=4):
        if v > 1.0:
            return [(f"{field}[{i}]", f"distortion coefficients are unitless and their sigma is far below 1 "
                                      f"(got {v}; a percentage?)")]
    return []


def _tilt_errors(b: "Bundle") -> list[tuple[str, str]]:
    """Errors of the floor-tilt and IMU roll/pitch fields (degrees; unit slips)."""
    out = []
    for key in ("floor_tilt_sigma_deg", "imu_tilt_sigma_deg"):
        v = getattr(b.robot, key)
        if v is not None and not 0 <= v <= MAX_TILT_SIGMA_DEG:
            out.append((f"robot.{key}", f"a tilt sigma in degrees between 0 and {MAX_TILT_SIGMA_DEG:g} "
                                        f"(e.g. 0.05; got {v}: mrad, arcmin or a percentage?)"))
    poses = [(f"captures[{i}].robot_pose", c.robot_pose) for i, c in enumerate(b.captures)]
    if b.evaluation:
        poses += [(f"evaluation.shots[{i}].robot_pose", s.robot_pose) for i, s in enumerate(b.evaluation.shots)]
    for path, p in poses:
        for key in ("imu_roll_deg", "imu_pitch_deg"):
            v = getattr(p, key)
            if v is not None and abs(v) > MAX_IMU_TILT_DEG:
                out.append((f"{path}.{key}", f"a floor robot's {key[4:-4]} is a few degrees at most "
                                             f"(|value| <= {MAX_IMU_TILT_DEG:g} deg; got {v}: radians?)"))
    return out


def _uncertainty_errors(b: "Bundle") -> list[tuple[str, str]]:
    out = []
    for name, cam in b.cameras.items():
        out += _camera_std_errors(name, cam)
    return out + _tilt_errors(b)


def _loc_to_path(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def parse_session(data: dict | str | bytes, file: str = "session.json") -> Bundle:
    """Validate a session document; raise :class:`BundleError` naming the first bad field."""
    if isinstance(data, (str, bytes)):
        depth = json_depth(data)
        if depth > MAX_DEPTH:
            raise BundleError(f"the document nests more than {MAX_DEPTH} levels of arrays and objects "
                              f"(at least {depth}); a chaincal session nests 6 at most, see docs/bundle.md",
                              file=file)
        try:
            data = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise BundleError(f"not valid JSON ({e})", file=file) from None
    if not isinstance(data, dict):
        raise BundleError("the document must be a JSON object", file=file)
    fmt = data.get("format")
    if fmt != FORMAT:
        raise BundleError(f"format is {fmt!r}; expected {FORMAT!r}", field="format", file=file)
    units = data.get("units") or {}
    if isinstance(units, dict):
        for key, want in (("length", "mm"), ("angle", "deg")):
            if key in units and units[key] != want:
                raise BundleError(f"unknown unit {units[key]!r}; chaincal bundles use {want!r} "
                                  f"(convert the values and say {want!r})", field=f"units.{key}", file=file)
    try:
        return Bundle.model_validate(data)
    except BundleError as e:
        e.file = e.file or file
        raise
    except ValidationError as e:
        err = e.errors()[0]
        path = _loc_to_path(tuple(p for p in err["loc"] if p not in ("function-after",)))
        msg = err["msg"]
        if err.get("type") == "finite_number":
            msg = "must be a finite number (NaN and infinity are refused)"
        elif msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        elif err.get("type") == "extra_forbidden":
            msg = "unknown field; see docs/formats.md for the format"
        elif err.get("type") == "missing":
            msg = "required field is missing"
        inp = err.get("input")
        if err.get("type") not in ("missing", "extra_forbidden") and not isinstance(inp, (dict, list)):
            msg += f" (got {inp!r})"
        raise BundleError(msg, field=path, file=file) from None


# --------------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------------
class ImageSource:
    """Image bytes by bundle path, decoded at most once.

    Parameters
    ----------
    fetch : callable name -> bytes, raising KeyError/FileNotFoundError when missing.
    decoder : optional callable ``(name, load) -> pixels`` (``load()`` gives the bytes), e.g. one
        that reuses pixels decoded at upload; default :func:`decode_image`.
    """

    def __init__(self, fetch, decoder=None):
        self._fetch = fetch
        self._decoder = decoder
        self._bytes: dict[str, bytes] = {}
        self._sha: dict[str, str] = {}
        self._decoded: dict[str, np.ndarray] = {}

    def decode(self, name: str) -> np.ndarray:
        """The pixels of ``name``, not kept by this source (see :meth:`get` for kept ones)."""
        if name in self._decoded:
            return self._decoded[name]
        if self._decoder is not None:
            return self._decoder(name, lambda: self.raw(name))
        return decode_image(self.raw(name), name)

    def raw(self, name: str) -> bytes:
        if name not in self._bytes:
            try:
                self._bytes[name] = self._fetch(name)
            except (KeyError, FileNotFoundError, IsADirectoryError):
                raise ImageError("image is missing from the bundle", file=name) from None
        return self._bytes[name]

    def get(self, name: str) -> np.ndarray:
        if name not in self._decoded:
            self._decoded[name] = self.decode(name)
        return self._decoded[name]

    def sha256(self, name: str) -> str:
        """SHA-256 (hex) of the bytes of ``name`` (computed once)."""
        if name not in self._sha:
            self._sha[name] = sha256(self.raw(name))
        return self._sha[name]

    def keep(self, name: str, data: bytes, digest: str | None = None) -> None:
        """Hold the bytes of ``name`` read elsewhere (and their SHA-256), so they are not read again."""
        self._bytes[name] = data
        if digest is not None:
            self._sha[name] = digest

    @classmethod
    def from_dict(cls, blobs: dict[str, bytes]) -> "ImageSource":
        return cls(lambda n: blobs[n])


class LoadedBundle:
    """A validated session document and its images.

    Parameters
    ----------
    extract : optional callable ``(name, write)`` copying an image's bytes into ``write`` in
        steps (a zip member inflated 1 MB at a time); default: its whole bytes at once.
    """

    def __init__(self, bundle: Bundle, images: ImageSource, session_bytes: bytes, root: str,
                 extract=None):
        self.bundle = bundle
        self.images = images
        self.session_bytes = session_bytes
        self.root = root
        self._extract = extract

    def extract(self, name: str, out) -> int:
        """Copy the bytes of image ``name`` into the binary file ``out`` without holding them
        all in memory (zip members are inflated 1 MB at a time); returns the byte count."""
        start = out.tell()
        if self._extract is None:
            out.write(self.images.raw(name))
        else:
            try:
                self._extract(name, out.write)
            except KeyError:
                raise ImageError("image is missing from the bundle", file=name) from None
        return out.tell() - start


def load_bundle(path: str | Path) -> LoadedBundle:
    """Read a bundle folder or zip; validate session.json; images are read lazily."""
    path = Path(path)
    if not path.exists():
        raise BundleError("no such bundle folder or zip", file=str(path))
    if path.is_dir():
        sj = path / "session.json"
        if not sj.is_file():
            raise BundleError("session.json is missing from the bundle folder", file=str(sj))
        raw = sj.read_bytes()
        bundle = parse_session(raw, file=str(sj))
        src = ImageSource(folder_fetch(path))
        _check_image_names(bundle)
        return LoadedBundle(bundle, src, raw, str(path))
    if zipfile.is_zipfile(path):
        return load_bundle_zip(path.read_bytes(), name=str(path))
    raise BundleError("not a bundle folder nor a zip file", file=str(path))


def _inflate(zf: zipfile.ZipFile, info: zipfile.ZipInfo, limit: int, budget: list[int], name: str,
             write) -> None:
    """Inflate one zip member in 1 MB steps into ``write``, counting as it goes.

    Refuses a member past ``limit`` bytes or past what is left of the whole zip's ``budget``
    (a one-element list, decreased), whatever its header declares, and a member that does not
    inflate to what its header says (bad CRC-32, truncated stream) with a BundleError.
    """
    n = 0
    try:
        with zf.open(info) as f:
            while chunk := f.read(1 << 20):
                n += len(chunk)
                budget[0] -= len(chunk)
                if n > limit:
                    raise BundleError(f"zip member inflates past its limit of {limit} bytes", file=info.filename)
                if budget[0] < 0:
                    raise BundleError("zip inflates past its limit", file=name)
                write(chunk)
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as e:
        raise BundleError(f"zip member is corrupt ({e}); its data does not match its header, "
                          "zip the bundle again", file=info.filename) from None


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, limit: int, budget: list[int],
                 name: str) -> bytes:
    """One zip member's bytes, inflated with the checks of :func:`_inflate`."""
    chunks: list[bytes] = []
    _inflate(zf, info, limit, budget, name, chunks.append)
    return b"".join(chunks)


def load_bundle_zip(data: bytes, name: str = "bundle.zip", max_bytes: int = 2 * 1024**3,
                    max_session_bytes: int = 20 * 1000**2) -> LoadedBundle:
    """Read a zipped bundle (session.json at the top or in a single top folder).

    Parameters
    ----------
    data : the zip's bytes; name : named in errors.
    max_bytes : largest total inflated size (declared sizes summed, and counted while reading).
    max_session_bytes : largest session.json.
    """
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        infos = zf.infolist()
    except zipfile.BadZipFile:
        raise BundleError("not a valid zip file", file=name) from None
    total = 0
    for info in infos:
        safe_member(info.filename)
        total += info.file_size
        if total > max_bytes:
            raise BundleError(f"zip inflates past the limit of {max_bytes / 1e6:.0f} MB", file=name)
    names = {i.filename for i in infos if not i.is_dir()}
    prefix = ""
    if "session.json" not in names:
        tops = [n for n in names if n.endswith("/session.json") and n.count("/") == 1]
        if len(tops) != 1:
            raise BundleError("zip has no session.json at its top (or in one top folder)", file=name)
        prefix = tops[0][: -len("session.json")]
    budget = [max_bytes]
    info = zf.getinfo(prefix + "session.json")
    if info.file_size > max_session_bytes:
        raise BundleError(f"session.json is {info.file_size} bytes, over the limit of {max_session_bytes} "
                          "bytes", file="session.json")
    raw = _read_member(zf, info, max_session_bytes, budget, name)
    bundle = parse_session(raw, file="session.json")
    _check_image_names(bundle)

    def fetch(n: str) -> bytes:
        rel = safe_member(n)
        return _read_member(zf, zf.getinfo(prefix + rel), max_bytes, budget, name)

    def extract(n: str, write) -> None:
        _inflate(zf, zf.getinfo(prefix + safe_member(n)), max_bytes, budget, name, write)

    return LoadedBundle(bundle, ImageSource(fetch), raw, name, extract)


def _check_image_names(bundle: Bundle) -> None:
    for n in bundle.image_names():
        safe_member(n)
        if not n.lower().endswith(IMAGE_SUFFIXES):
            raise ImageError(f"unsupported image type; use one of {', '.join(IMAGE_SUFFIXES)}", file=n)
