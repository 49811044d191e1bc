"""Settings of the joint adjustment and the tracker's specification (mm, deg, px)."""

from __future__ import annotations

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
    robot_tilt_sigma_deg : random roll/pitch of each robot pose (0: hard zero roll/pitch).
    robot_tilt_systematic_deg, plate_scale_ppm, tracker_levelling_deg,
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
        None: the bundle's ``settings.plate_scale`` (default ``"nominal"``). The adjustment's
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
    robot_tilt_sigma_deg: float = 0.0
    robot_tilt_systematic_deg: float = 0.0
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


def tracker_sigma_mm(p_tcs: np.ndarray, s: AdjustSettings) -> float:
    """Per-coordinate sigma [mm] of a tracker point at ``p_tcs`` (3,) (distance from the tracker)."""
    d_m = float(np.linalg.norm(p_tcs)) / 1000.0
    return (s.tracker_u_const_mm + s.tracker_u_ppm_um_per_m * 1e-3 * d_m) / s.tracker_coverage_k
