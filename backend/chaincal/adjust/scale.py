"""Plate print scales in the adjustment's report: the ``plate_scale`` block and its check.

``adjusted.plate_scale.<plate>`` = ``{estimate, sigma, observable, held, prior, prior_sigma,
source, sigma_if_estimated, field}``: the factor printed / nominal size and its sigma (posterior when
estimated; the sigma it is held with otherwise), whether the data make it observable, and the
value it was held at or weighed against (``source`` "nominal" or "measured"); ``held`` why a
plate is not estimated ("setting", "not observable", "not significant"; None when estimated). The check
``plates.print_scale`` (result ``checks`` format, :mod:`chaincal.checks`) warns when an estimated
plate is off its nominal size by more than ``3 sigma`` and more than ``0.05 %`` and names the
size the operator should measure.
"""

from __future__ import annotations

import math

import numpy as np

from ..targets import PlateSpec
from .model import Problem

CHECK_ID = "plates.print_scale"
WARN_SIGMAS = 3.0
WARN_RELATIVE = 5e-4  # 0.05 %


def scale_block(prob: Problem, x: np.ndarray, Ninv: np.ndarray, s) -> dict:
    """``{plate: {...}}`` of every plate (see the module docstring); factors, not percent."""
    out = {}
    for p, sc in prob.scales.items():
        sl = prob.slices.get(f"scale:{p}")
        if sl is not None:
            sigma = math.sqrt(max(float(Ninv[sl, sl][0, 0]), 0.0))
        else:
            sigma = sc.held_sigma(s) or None
        held = None if sl is not None else (
            "not significant" if sc.insignificant else
            "setting" if s.plate_scale == "nominal" else "not observable")
        out[p] = {"estimate": prob.scale_factor(x, p), "sigma": sigma, "observable": sl is not None,
                  "held": held,
                  "prior": sc.prior, "prior_sigma": sc.prior_sigma,
                  "source": "measured" if sc.measured else "nominal",
                  "sigma_if_estimated": sc.sigma_if_estimated,
                  "field": f"plate_scale.{p}"}
    return out


def _measure_hint(p: str, spec: PlateSpec | None, f: float) -> str:
    if spec is None:
        return f"measure plate {p}"
    nx, ny = spec.squares
    w = nx * spec.square_mm
    return (f"measure plate {p} across its {nx} squares (nominal {w:.2f} mm, expected {w * f:.2f} mm) "
            f"and enter the factor as plate_scale.{p}")


def scale_checks(block: dict, plates: dict[str, PlateSpec] | None = None, mode: str = "estimate",
                 observable_hint: float | None = None, reason: str | None = None,
                 test: dict | None = None) -> list[dict]:
    """``plates.print_scale`` checks: a warning per estimated plate that is off, else one pass.

    ``mode`` is the adjustment's (resolved) ``plate_scale`` setting; ``observable_hint`` its
    ``plate_scale_observable_ppm`` as a factor (names the held plates that could be estimated);
    ``reason`` why "auto" chose the mode (said when plates were held); ``test`` the
    significance test of the estimated scales (:func:`.solve.scale_significance`).
    """
    hint = observable_hint or 7.5e-4
    out = []
    tested = []
    for p, b in block.items():
        if not b["observable"] or not b["sigma"]:
            continue
        off = b["estimate"] - 1.0
        z = abs(b["estimate"] - b["prior"]) / b["sigma"]
        tested.append(p)
        if z > WARN_SIGMAS and abs(off) > WARN_RELATIVE:
            out.append({"id": CHECK_ID, "status": "warn",
                        "message": (f"plate {p} is printed {100 * abs(off):.2f} % "
                                    f"{'large' if off > 0 else 'small'} ({100 * off:+.2f} % +- "
                                    f"{100 * b['sigma']:.2f} %, {z:.1f} sigma); the calibration estimated "
                                    f"it, but {_measure_hint(p, (plates or {}).get(p), b['estimate'])}"),
                        "field": f"plate_scale.{p}", "value": 100 * off, "limit": 100 * WARN_RELATIVE,
                        "unit": "%"})
    if not out:
        msg = _pass_message(block, tested, mode, hint, reason, test)
        out.append({"id": CHECK_ID, "status": "pass", "message": msg, "field": None,
                    "value": None, "limit": 100 * WARN_RELATIVE, "unit": "%"})
    return out


def _pass_message(block: dict, tested: list[str], mode: str, hint: float, reason: str | None,
                  test: dict | None) -> str:
    """The passing check's message: which plates agree with their nominal size, which are held
    and why."""
    held = [p for p, b in block.items() if not b["observable"]]
    if test and not test["significant"]:
        ins = test["plates"]
        msg = (f"the print scale{'s' if len(ins) > 1 else ''} of {', '.join(ins)} "
               f"agree{'' if len(ins) > 1 else 's'} with the nominal size (largest deviation "
               f"{test['max_z']:.1f} sigma, below {test['limit']:g}): held there, with the sigma in the budget")
        held = [p for p in held if p not in ins]
        return msg + (f"; {', '.join(held)} held (not observable)" if held else "")
    msg = (f"the print scale of {', '.join(tested)} agrees with the nominal size" if tested
           else "no plate's print scale was estimated")
    if not held:
        return msg
    if mode == "nominal" and reason:
        why = reason
    elif mode == "nominal":
        could = [p for p in held if (block[p]["sigma_if_estimated"] or 1.0) <= hint]
        why = "settings.plate_scale is nominal" + (
            f"; {', '.join(could)} would be observable with settings.plate_scale = estimate" if could else "")
    else:
        why = "not observable: captures from robot positions farther apart would make it so"
    size = "/".join(sorted({block[p]["source"] for p in held}))
    return msg + f"; {', '.join(held)} held at the {size} size ({why})"
