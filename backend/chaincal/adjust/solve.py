"""The solve of the joint adjustment: robust rounds, sigma estimation, outlier rejection.

Each round: a robust solve (sparse ``least_squares`` in the first round, then Gauss-Newton on the
normal equations with the loss's IRLS weights), corner and capture outlier rejection, and the
variance-component estimate of the corner sigmas; a final linear-loss solve without the outliers.
The Jacobian is the model's analytic one (:meth:`.model.Problem.jacobian`) or, with
``AdjustSettings.jacobian = "finite-difference"``, central/forward differences (the reference).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import OptimizeResult, least_squares

from .model import Problem
from .observations import Observations
from .settings import AdjustSettings


def jacobian(prob: Problem, x: np.ndarray, fd_method: str = "3-point") -> np.ndarray:
    """Dense Jacobian (m, n) of the whitened residuals, as ``prob.s.jacobian`` says."""
    if prob.s.jacobian == "finite-difference":
        return prob.fd_jacobian(x, fd_method)
    return prob.jacobian(x, sparse=False)


def _rho(r, loss, f):
    z = (r / f) ** 2
    if loss == "huber":
        return f**2 * np.where(z <= 1, z, 2 * np.sqrt(z) - 1)
    if loss == "soft_l1":
        return f**2 * 2 * (np.sqrt(1 + z) - 1)
    return r**2


def _irls_weights(r, loss, f):
    a = np.abs(r) / f
    if loss == "huber":
        return np.where(a <= 1, 1.0, 1.0 / np.maximum(a, 1e-300))
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1 + a**2)
    return np.ones_like(r)


def solve(prob: Problem, x0: np.ndarray, loss: str, f_scale: float, max_nfev: int = 12):
    """Robust sparse ``least_squares`` (TRF, LSMR), then Gauss-Newton polish.

    The TRF/LSMR iterations bring the (robust) solution close; a few Gauss-Newton steps on the
    dense normal equations (n x n, n is a few hundred at most) with the same IRLS weights of the
    loss converge it to machine precision cheaply. ``nfev`` of the result counts residual
    evaluations.
    """
    fd = prob.s.jacobian == "finite-difference"
    if max_nfev > 0:
        jac = {"jac_sparsity": prob.sparsity()} if fd else {"jac": prob.jacobian}
        res = least_squares(prob.residuals, x0, loss=loss, f_scale=f_scale, method="trf", x_scale="jac",
                            xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=max_nfev, tr_solver="lsmr",
                            tr_options={"regularize": False}, **jac)
    else:
        res = OptimizeResult(x=x0, nfev=0, status=1)
    x = res.x
    nfev = res.nfev
    for _ in range(15):
        if fd:
            r, J = prob.residuals(x), jacobian(prob, x)
        else:
            r, J = prob.residuals_and_jacobian(x)
        w = _irls_weights(r, loss, f_scale)
        c = float(np.sum(_rho(r, loss, f_scale)))
        Jw = J * np.sqrt(w)[:, None]
        N = Jw.T @ Jw
        g = Jw.T @ (np.sqrt(w) * r)
        dx = -np.linalg.solve(N + 1e-12 * np.diag(np.diag(N)), g)
        if float(-(g @ dx)) < 1e-9 * max(c, 1.0):
            # the model's decrease is at the cost's rounding level, where a line search cannot
            # judge the step: take the (tiny, exact for a linear loss) Gauss-Newton step and stop
            x = x + dx
            break
        step = 1.0
        for _ in range(10):  # backtracking on the robust cost
            xn = x + step * dx
            cn = float(np.sum(_rho(prob.residuals(xn), loss, f_scale)))
            nfev += 1
            if cn <= c:
                break
            step *= 0.5
        else:
            break
        x = xn
        # a Gauss-Newton step is the distance to the optimum: stop on the step, not on the cost
        # (a cost change of 1e-10 still leaves ~1e-5 sigma); the cost test only catches stalls
        if np.max(np.abs(step * dx)) < 1e-10 or c - cn < 1e-15 * max(c, 1.0):
            break
    res.x, res.nfev = x, nfev
    return res


def transfer(old: Problem, x: np.ndarray, new: Problem) -> np.ndarray:
    """Parameter vector of ``new`` from the blocks ``old`` has in common with it."""
    out = np.zeros(new.n)
    for name, sl in new.slices.items():
        if name in old.slices:
            out[sl] = x[old.slices[name]]
    return out


def estimate_sigmas(prob: Problem, x: np.ndarray, s: AdjustSettings) -> bool:
    """Variance-component estimate of the corner sigmas (per observation or per camera).

    sigma_g^2 = sum of squared residuals of group g / sum of its redundancy numbers
    ``1 - diag(J N^-1 J^T)``. Returns True when a sigma changed by more than 2 %.
    """
    J = jacobian(prob, x)
    Ninv = np.linalg.pinv(J.T @ J)
    red = 1.0 - np.sum((J @ Ninv) * J, axis=1)
    ru = prob.residuals(x, unweighted=True)
    groups: dict = {}
    for kind, obj, sl in prob.rows:
        if kind == "corners":
            key = id(obj) if s.corner_sigma == "per_observation" else id(obj.cam)
            g = groups.setdefault(key, [[], 0.0, 0.0])
            g[0].append(obj)
            g[1] += float(np.sum(ru[sl] ** 2))
            g[2] += float(np.sum(red[sl]))
    changed = False
    for objs, ss, rr in groups.values():
        sig = max(math.sqrt(ss / max(rr, 1.0)), s.corner_sigma_floor_px)
        for o in objs:
            changed |= abs(sig / o.sigma - 1) > 0.02
            o.sigma = sig
    return changed


def _reject(prob: Problem, x: np.ndarray, obs: Observations, s: AdjustSettings) -> bool:
    """Corner outliers (the worst half above ``outlier_sigma`` per block: a bad start spreads)
    and the capture whose readings disagree most with the images; True when anything changed."""
    changed = False
    r = prob.residuals(x)
    for kind, obj, sl in prob.rows:
        if kind != "corners":
            continue
        z = np.linalg.norm(r[sl].reshape(-1, 2), axis=1)
        idx = np.where(obj.keep)[0]
        nbad = int(np.sum(z > s.outlier_sigma))
        if nbad:
            order = np.argsort(-z)[: nbad // 2 + 1]
            obj.keep[idx[order]] = False
            changed = True
    if len(prob.captures) > 1:
        worst_c, wz = None, 0.0
        for kind, obj, sl in prob.rows:
            if kind in ("reflector", "yaw"):
                z = float(np.linalg.norm(r[sl])) / (math.sqrt(3) if kind == "reflector" else 1.0)
                if z > 2 * s.outlier_sigma and z > wz:
                    worst_c, wz = obj, z
        if worst_c is not None:
            worst_c.active = False
            obs.corners = [b for b in obs.corners if not (b.kind == "capture" and b.index == worst_c.index)]
            obs.flags.append({"kind": "capture", "capture": worst_c.index, "image": worst_c.image,
                              "normalized": wz,
                              "message": f"capture {worst_c.image}: the robot pose reading disagrees with the "
                                         f"images ({wz:.1f} sigma); capture left out"})
            changed = True
    return changed


def build_problem(obs: Observations, s: AdjustSettings) -> Problem:
    return Problem(obs.ref, obs.plates, obs.images, obs.corners, obs.nests, obs.captures, obs.refl_rcs, s,
                   obs.starts, obs.all_consider(s), obs.scales)


def scale_covariance(prob: Problem, x: np.ndarray, plates: list[str]) -> np.ndarray:
    """Posterior covariance (k, k) of the estimated print-scale factors of ``plates`` (in that
    order) from the normal matrix of ``prob`` (with its priors) at ``x``."""
    J = jacobian(prob, x)
    Ninv = np.linalg.pinv(J.T @ J)
    idx = np.array([prob.slices[f"scale:{p}"].start for p in plates], int)
    return Ninv[np.ix_(idx, idx)]


def scale_sigmas(prob: Problem, x: np.ndarray, plates: list[str]) -> dict[str, float]:
    """Posterior sigma of each estimated plate's print-scale factor (``plates``, in that order)."""
    C = scale_covariance(prob, x, plates)
    return {p: math.sqrt(max(float(C[i, i]), 0.0)) for i, p in enumerate(plates)}


def decide_scales(obs: Observations, s: AdjustSettings, prob: Problem | None = None,
                  x: np.ndarray | None = None) -> bool:
    """Which plates' print scales are estimated (observable); True when that changed.

    Every plate is a candidate (with ``plate_scale = "estimate"``); the posterior sigma of each
    candidate's factor comes from the normal matrix (with the priors) at ``x`` of ``prob``'s
    blocks (the start values when None). The candidate with the largest sigma above
    ``plate_scale_observable_ppm`` (or above half its prior sigma: the data must add to what was
    known) is held, and the others are re-evaluated without it, until all remaining are
    observable. ``sigma_if_estimated`` keeps each plate's sigma when it was decided. With
    ``plate_scale = "nominal"`` every plate is held; the sigmas are computed all the same.
    """
    before = {p: sc.estimate for p, sc in obs.scales.items()}
    cand = set(obs.scales)
    while cand:
        for p, sc in obs.scales.items():
            sc.estimate = p in cand
        new = build_problem(obs, s)
        xn = transfer(prob, x, new) if prob is not None else np.zeros(new.n)
        worst, wp = -1.0, None
        for p, sig in scale_sigmas(new, xn, sorted(cand)).items():
            sc = obs.scales[p]
            sc.sigma_if_estimated = sig
            lim = min(s.plate_scale_observable_ppm * 1e-6, 0.5 * sc.prior_sigma if sc.prior_sigma > 0 else math.inf)
            if sig > lim and sig / lim > worst:
                worst, wp = sig / lim, p
        if wp is None:
            break
        cand.discard(wp)
    for p, sc in obs.scales.items():  # "nominal": the sigmas are only reported
        sc.estimate = p in cand and s.plate_scale == "estimate"
    return any(before[p] != sc.estimate for p, sc in obs.scales.items())


SIGNIFICANCE_Z = 4.0  # a print scale is kept when some plate is this many sigma off its prior


def scale_significance(obs: Observations, prob: Problem, x: np.ndarray) -> dict | None:
    """Significance test of the estimated print scales (self-calibration practice: additional
    parameters the data do not show to differ from their priors are removed).

    ``z_p = (f_p - prior_p) / sigma_p`` per estimated plate (posterior sigma). When no plate is
    more than ``SIGNIFICANCE_Z`` sigma off (the ``plates.print_scale`` check's own 3 sigma),
    every estimated plate is held at its prior (``insignificant``; its posterior sigma stays in
    the budget as a systematic term). A joint chi-square test was tried first: the plates'
    factors are strongly correlated, and on rendered exact prints it fired on 2 of 8 runs of
    Scene A at 99.9 % through the relative scales (docs/adjustment.md).
    Returns ``{plates, z, max_z, limit, significant}`` or None when no scale is estimated.
    """
    names = [p for p, sc in obs.scales.items() if sc.estimate]
    if not names:
        return None
    C = scale_covariance(prob, x, names)
    sig = np.maximum(np.sqrt(np.maximum(np.diag(C), 0.0)), 1e-15)
    z = np.array([prob.scale_factor(x, p) - obs.scales[p].prior for p in names]) / sig
    significant = bool(np.max(np.abs(z)) > SIGNIFICANCE_Z)
    if not significant:
        for p, sg in zip(names, sig):
            sc = obs.scales[p]
            sc.estimate, sc.insignificant, sc.sigma_if_estimated = False, True, float(sg)
    return {"plates": names, "z": [float(v) for v in z], "max_z": float(np.max(np.abs(z))),
            "limit": SIGNIFICANCE_Z, "significant": significant}


def adjust_rounds(obs: Observations, s: AdjustSettings):
    """Rounds of (robust solve, outlier rejection, sigma estimate), then the final linear-loss
    solve. Returns ``(problem, x, final least-squares result, residual evaluations)``."""
    if s.plate_scale == "estimate":
        decide_scales(obs, s)
    prob = build_problem(obs, s)
    x = np.zeros(prob.n)
    n_iter = 0
    estimate = not isinstance(s.corner_sigma, (int, float))
    for rnd in range(max(1, s.max_rounds)):
        res = solve(prob, x, s.loss, s.f_scale, max_nfev=s.lsq_max_nfev if rnd == 0 else 0)
        x, n_iter = res.x, n_iter + res.nfev
        changed = _reject(prob, x, obs, s)
        new = build_problem(obs, s)
        x = transfer(prob, x, new)
        prob = new
        if estimate:
            changed |= estimate_sigmas(prob, x, s)
        if not changed:
            break
    # observability again with the estimated corner sigmas at the adjusted values, then the
    # significance of the observable ones
    changed = decide_scales(obs, s, prob, x)
    if changed:
        new = build_problem(obs, s)
        x = transfer(prob, x, new)
        prob = new
    res = solve(prob, x, "linear", 1.0, max_nfev=0)
    if s.plate_scale == "estimate" and s.plate_scale_significance:
        obs.scale_test = scale_significance(obs, prob, res.x)
        if obs.scale_test and not obs.scale_test["significant"]:  # solve again without the factors
            new = build_problem(obs, s)
            prob, x = new, transfer(prob, res.x, new)
            n_iter += res.nfev
            res = solve(prob, x, "linear", 1.0, max_nfev=0)
    return prob, res.x, res, n_iter + res.nfev
