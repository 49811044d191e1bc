"""Joint adjustment of a whole calibration, its covariance and an error budget.

One sparse nonlinear least-squares problem (``scipy.optimize.least_squares`` with the model's
analytic sparse Jacobian and a robust loss) over every observation of a calibration:

* the corners of every plate in every chain image (several images per link allowed),
* the corners of the observed plate in every robot capture (several robot poses allowed),
* the tracker readings of the reflector nests against the nest centres in P0,
* the robot's reflector readings and headings (and, optionally, a soft zero roll/pitch prior).

Unknowns (all start from the sequential solution of :func:`chaincal.pipeline.run_pipeline`):

* ``H_pi_p0`` for every plate but the reference plate P0,
* ``H_acs_p0`` for every chain image (the auxiliary camera pose),
* ``H_p0_tcs`` (tracker registration),
* ``H_tcs_rcs`` for every capture (yaw and position; roll and pitch too when
  ``robot_tilt_sigma_deg > 0``),
* ``H_ccs_rcs``, the calibration.

Pose parameterisation (every pose block): ``H = [Exp(w) R0 | t0 + v]`` with ``w`` (3,) a rotation
vector [rad] of a *left* perturbation (axes of the frame the pose maps into) and ``v`` (3,) [mm].
The reported covariance of ``H_ccs_rcs`` uses exactly this convention: order
``[rx, ry, rz, tx, ty, tz]``, rotation in degrees about the CCS axes (``R = Exp(r) R_hat``),
translation in mm along the CCS axes (``t = t_hat + dt``, ``t`` = translation column of
``H_ccs_rcs``). The same is given for ``H_rcs_ccs`` (axes of the RCS; its translation is the camera
centre in the RCS).

Weights: corner sigma in px per (image, plate) observation, estimated from the residuals by
variance-component estimation (Foerstner: sum of squared residuals over the sum of redundancy
numbers); tracker sigma per coordinate from the instrument specification (Leica AT901:
U_xyz = 15 um + 6 um/m, taken as a 2-sigma value); heading sigma from the settings.

Covariance: ``(J^T W J)^-1`` of the final, outlier-free, linear-loss solution; no a-posteriori
variance factor is applied (the corner sigmas are already estimated from the residuals; the
factor is reported). The budget splits this covariance exactly into the contributions
``N^-1 J_g^T J_g N^-1`` of the observation groups g (each chain link, the robot captures, the
tracker registration, the robot pose readings); systematic terms (common robot roll/pitch, plate
print scale, tracker levelling, heading offset of an IMU alignment) are propagated linearly as
"consider parameters" and added.

Parts: :mod:`.settings` (settings, tracker specification), :mod:`.lie` (pose blocks),
:mod:`.model` (parameter blocks, residuals, analytic Jacobian), :mod:`.observations` (start
values and observation blocks from the sequential result), :mod:`.solve` (robust rounds, sigma
estimation, outliers), :mod:`.report` (covariance, budget, the ``adjusted`` block).

This package is pure (numpy, scipy, OpenCV).
"""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np

from ..bundle import Bundle
from .model import Problem
from .observations import Observations, observations
from .report import report
from .settings import AXES, AXIS_UNITS, AdjustSettings, tracker_sigma_mm
from .solve import adjust_rounds
from .systematic import resolve_tilt, uncertainty_inputs

__all__ = ["AdjustSettings", "AdjustedProblem", "adjust_result", "adjusted_problem", "one_blas_thread", "tracker_sigma_mm", "AXES", "AXIS_UNITS"]

_BLAS = None


def one_blas_thread():
    """Context with BLAS limited to one thread (threadpoolctl; a no-op without it).

    The adjustment's matrices are small (n <= a few hundred): OpenBLAS's threads only wait for
    each other, and on a loaded 2-core machine that made the adjustment 4x slower (0.55 s instead
    of 0.12 s for Scene A, docs/benchmarks.md).
    """
    global _BLAS
    try:
        from threadpoolctl import ThreadpoolController  # deferred: threadpoolctl scans the loaded BLAS libraries; only a solve that limits threads needs it
    except ImportError:
        return contextlib.nullcontext()
    if _BLAS is None:
        _BLAS = ThreadpoolController()
    return _BLAS.limit(limits=1, user_api="blas")


AUTO_STEREO = ("settings.plate_scale is auto: the nests come from nest stereo, so the tracker's "
               "inter-nest distances fix P0's scale")
AUTO_CERTIFICATE = ("settings.plate_scale is auto: with certificate nests the chain's common scale "
                    "rests on the robot captures' displacements alone, which rendered tests show too "
                    "weak to estimate it (docs/adjustment.md); nest stereo or measured plates "
                    "(plate_scale) make the print scales estimable")


def _resolve_plate_scale(s: AdjustSettings, bundle: Bundle) -> AdjustSettings:
    """``s`` with ``plate_scale`` "estimate" or "nominal": None takes the bundle's setting,
    "auto" estimates with nest stereo and holds with certificate nests (``plate_scale_reason``)."""
    mode = s.plate_scale or (bundle.settings.plate_scale if bundle.settings else "estimate")
    if mode not in ("auto", "estimate", "nominal"):
        raise ValueError(f"AdjustSettings.plate_scale is {mode!r}; use 'auto', 'estimate' or 'nominal'")
    reason = s.plate_scale_reason
    if mode == "auto":
        mode, reason = ("estimate", AUTO_STEREO) if bundle.nest_stereo is not None else ("nominal", AUTO_CERTIFICATE)
    return dataclasses.replace(s, plate_scale=mode, plate_scale_reason=reason)


def adjust_result(bundle: Bundle, result: dict, settings: AdjustSettings | None = None) -> dict:
    """Jointly adjust every observation of a calibration; covariance, sigmas, budget, outliers.

    Parameters
    ----------
    bundle : the validated session (cameras, plates, nests, tracker readings, robot lever arm).
    result : the sequential ``chaincal-result/1`` document of :func:`pipeline.run_pipeline` for
        the same bundle (detections of every link and capture, start values).
    settings : :class:`AdjustSettings` (defaults if None).

    Returns
    -------
    dict
        The ``adjusted`` block: ``H_ccs_rcs``, ``H_rcs_ccs`` (4x4), ``H_pn_p0``, ``H_p0_tcs``,
        ``plates`` (``H_<p>_<ref>`` of every plate), ``captures`` (adjusted ``H_tcs_rcs``),
        ``covariance`` (6x6 for ``H_ccs_rcs`` in CCS axes and for ``H_rcs_ccs`` in RCS axes,
        order ``[rx, ry, rz, tx, ty, tz]`` deg/mm, left perturbation, see the module docstring;
        ``total`` includes systematic terms, ``random`` excludes them), ``sigmas`` (per axis),
        ``budget`` (per group: sigma contribution per axis and variance fraction), ``outliers``
        (by name), ``residuals`` (per observation group), ``sequential`` (its H_ccs_rcs and the
        difference), ``variance_factor``, ``iterations``, ``settings``.
    """
    with one_blas_thread():
        a = adjusted_problem(bundle, result, settings)
        return report(a.problem, a.x, a.lsq, result, a.observations.flags, a.settings, a.n_iter,
                      dict(bundle.plates), a.observations.scale_test, a.inputs)


@dataclasses.dataclass
class AdjustedProblem:
    """A solved joint adjustment before its report: what :func:`adjust_result` reports on.

    Attributes
    ----------
    problem : the final :class:`.model.Problem` (outliers left out, corner sigmas estimated,
        print scales decided).
    x : (problem.n,) its solution (increments of the pose blocks from their start values).
    observations : the :class:`.observations.Observations` it was built from (flags, scales).
    settings : the resolved :class:`AdjustSettings`.
    lsq : the final least-squares result; ``n_iter`` the residual evaluations in all.
    inputs : where the systematic terms' sigmas came from (:func:`.systematic.uncertainty_inputs`).
    """

    problem: Problem
    x: np.ndarray
    observations: Observations
    settings: AdjustSettings
    lsq: object
    n_iter: int
    inputs: dict | None = None


def adjusted_problem(bundle: Bundle, result: dict, settings: AdjustSettings | None = None) -> AdjustedProblem:
    """Solve the joint adjustment of ``result`` (sequential document) for ``bundle``; no report.

    The problem, its solution and the resolved settings: the next-best-view guidance
    (:mod:`chaincal.guidance`) adds synthetic rows to this problem's normal matrix. Call it
    inside :func:`one_blas_thread` for speed, as :func:`adjust_result` does.
    """
    s = settings or AdjustSettings()
    if s.jacobian not in ("analytic", "finite-difference"):
        raise ValueError(f"AdjustSettings.jacobian is {s.jacobian!r}; use 'analytic' or 'finite-difference'")
    if s.intrinsics not in ("consider", "exact"):
        raise ValueError(f"AdjustSettings.intrinsics is {s.intrinsics!r}; use 'consider' or 'exact'")
    s = _resolve_plate_scale(s, bundle)
    inputs = uncertainty_inputs(bundle, s)
    s = resolve_tilt(s, inputs)
    obs = observations(bundle, result, s, inputs)
    prob, x, res, n_iter = adjust_rounds(obs, s)
    return AdjustedProblem(prob, x, obs, s, res, n_iter, inputs)
