"""Settings of the joint adjustment and the tracker's specification (mm, deg, px)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

AXES = ["rx", "ry", "rz", "tx", "ty", "tz"]
AXIS_UNITS = ["deg", "deg", "deg", "mm", "mm", "mm"]


@dataclass
class AdjustSettings:
    """Settings of the joint adjustment (lengths mm, angles deg, pixels px).

    Attributes
    ----------
    corner_sigma : ``"per_observation"`` (a sigma per image and plate, estimated from the
        residuals), ``"per_camera"`` (one per camera) or a number [px] (fixed, not estimated).
    corner_sigma_floor_px : lower bound of an estimated corner sigma.
    tracker_u_const_mm, tracker_u_ppm_um_per_m, tracker_coverage_k : tracker specification
        ``U = const + ppm * distance`` [mm], taken as ``k`` sigma (Leica AT901: 0.015 mm + 6 um/m,
        k = 2). Applies per coordinate to nests and robot reflector readings.
    nest_certificate_sigma_mm : sigma of the nest centres in P0 (certificate), added in quadrature.
    heading_sigma_deg : sigma of a robot heading reading.
    robot_tilt_sigma_deg : roll/pitch of each robot pose, estimated per capture with this prior
        sigma [deg]. None (default): the floor's per-pose part ``floor_tilt_sigma_deg / sqrt 2``
        (or the IMU's sigma for poses with IMU roll/pitch). 0: held at their reading (0, or the
        IMU's), that sigma then a consider parameter per capture; holding them is accurate on a
        flat floor but amplifies a real per-pose tilt about 10 times into the calibration's
        rotation (docs/decisions.md).
    robot_tilt_systematic_deg : roll/pitch common to every capture [deg] (a consider parameter:
        it cannot be told from the calibration's rotation). None: the floor's common part,
        ``floor_tilt_sigma_deg / sqrt 2``.
    floor_tilt_sigma_deg : the floor's tilt at the robot poses [deg] per horizontal axis; None:
        the bundle's ``robot.floor_tilt_sigma_deg``, else ``DEFAULT_FLOOR_TILT_DEG``. Poses with
        IMU roll/pitch (``robot_pose.imu_roll_deg``) use those with the IMU's sigma instead.
    intrinsics : ``"consider"`` (every camera's intrinsics carry their standard deviations,
        ``cameras.<name>.std_deviations`` or the default of :func:`default_std_deviations`, as
        consider parameters common to all images of that camera) or ``"exact"``.
    plate_scale_ppm, tracker_levelling_deg,
    heading_offset_sigma_deg : systematic terms (common to all captures / plates), propagated
        linearly and added to the covariance; 0 leaves them out. ``heading_offset_sigma_deg``
        ``None`` takes it from the heading alignment when the bundle has one.
    loss, f_scale : robust loss of ``least_squares`` and its scale in sigma units.
    outlier_sigma : a corner (2D), nest (3D) or reading is an outlier above this many sigma.
    max_rounds : rounds of (solve, re-estimate sigma, reject outliers).
    lsq_max_nfev : iterations of the sparse robust ``least_squares`` stage of the first round
        (then Gauss-Newton on the normal equations, with the loss's IRLS weights, converges it);
        0 skips it (start values close, e.g. Monte Carlo).
    link_consistency_deg : images of one link whose relative pose disagrees with the consensus
        by more than this are re-initialised from their other IPPE solution (flagged).
    plate_scale : ``"estimate"`` (a print-scale factor per plate, estimated where the data make
        it observable, docs/adjustment.md), ``"nominal"`` (every plate held at its nominal or
        measured size), ``"auto"`` (estimate with nest stereo, nominal with certificate nests) or
        None: the bundle's ``settings.plate_scale`` (default ``"estimate"``). The adjustment's
        ``settings`` report the resolved mode, ``plate_scale_reason`` why.
    plate_scale_reason : set by :func:`chaincal.adjust.adjust_result` when ``"auto"`` resolved.
    plate_scale_significance : test the estimated factors against their priors (held when no
        plate is more than 4 sigma off: the data do not show a print error; the planner's
        observability analysis turns it off).
    plate_scale_prior_ppm : sigma of an unmeasured plate's print scale before the adjustment
        [ppm]: the prior of an estimated scale (typical prints are 0.1-0.5 % off).
    plate_scale_observable_ppm : a scale is estimated (``observable``) when its posterior sigma is
        at most this [ppm] and at most half its prior sigma; otherwise it is held at the nominal
        (or measured) value, and its uncertainty enters the budget as a systematic term (the
        measured sigma; for an unmeasured plate ``plate_scale_ppm``, and at least
        ``plate_scale_prior_ppm`` when the scales are estimated).
    jacobian : ``"analytic"`` (the model's own derivatives, :meth:`Problem.jacobian`) or
        ``"finite-difference"`` (central differences grouped by the sparsity; slower, kept as the
        reference the analytic one is tested against).
    """

    corner_sigma: str | float = "per_observation"
    corner_sigma_floor_px: float = 0.02
    tracker_u_const_mm: float = 0.015
    tracker_u_ppm_um_per_m: float = 6.0
    tracker_coverage_k: float = 2.0
    nest_certificate_sigma_mm: float = 0.0
    heading_sigma_deg: float = 0.01
    robot_tilt_sigma_deg: float | None = None
    robot_tilt_systematic_deg: float | None = None
    floor_tilt_sigma_deg: float | None = None
    intrinsics: str = "consider"
    plate_scale_ppm: float = 0.0
    tracker_levelling_deg: float = 0.0
    heading_offset_sigma_deg: float | None = None
    loss: str = "huber"
    f_scale: float = 3.0
    outlier_sigma: float = 5.0
    max_rounds: int = 4
    lsq_max_nfev: int = 12
    link_consistency_deg: float = 0.5
    plate_scale: str | None = None
    plate_scale_reason: str | None = None
    plate_scale_significance: bool = True
    plate_scale_prior_ppm: float = 3000.0
    plate_scale_observable_ppm: float = 1500.0
    jacobian: str = "analytic"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def random_only(cls, **kw) -> "AdjustSettings":
        """Settings of an ideal cell: no floor tilt (hard zero roll/pitch), exact intrinsics, no
        systematic terms (the planner's Monte Carlo and the tests of the random part)."""
        base = dict(floor_tilt_sigma_deg=0.0, robot_tilt_systematic_deg=0.0, intrinsics="exact",
                    plate_scale="nominal")
        return cls(**{**base, **kw})


DEFAULT_FLOOR_TILT_DEG = 0.05  # a good factory floor (docs/adjustment.md)
DEFAULT_IMU_TILT_SIGMA_DEG = 0.02  # roll/pitch of an industrial MEMS IMU at rest


def default_std_deviations(K: np.ndarray, n_dist: int, width: int, height: int) -> list[float]:
    """The intrinsics' standard deviations assumed for a camera whose ``std_deviations`` are not
    given (OpenCV's stdDeviationsIntrinsics order, 4 + ``n_dist`` values): fx, fy 0.05 % of the
    focal length, cx, cy 0.02 % of the image diagonal (1.4 px for 5328 x 4608), k1 4e-4, k2 1e-3,
    p1, p2 4e-5, k3 1e-3, the rational and prism terms 1e-3 -- about twice what the simulated
    cameras state (``chaincal.simulate.cameras.stated_std_deviations``, of the order
    calibrateCameraExtended reports for 20-30 tilted views of a good board; docs/adjustment.md)."""
    diag = math.hypot(width, height)
    dist = [4e-4, 1e-3, 4e-5, 4e-5, 1e-3] + [1e-3] * 13
    return [5e-4 * float(K[0][0]), 5e-4 * float(K[1][1]), 2e-4 * diag, 2e-4 * diag] + dist[:n_dist]


def tracker_sigma_mm(p_tcs: np.ndarray, s: AdjustSettings) -> float:
    """Per-coordinate sigma [mm] of a tracker point at ``p_tcs`` (3,) (distance from the tracker)."""
    d_m = float(np.linalg.norm(p_tcs)) / 1000.0
    return (s.tracker_u_const_mm + s.tracker_u_ppm_um_per_m * 1e-3 * d_m) / s.tracker_coverage_k
