"""The figures a list shows of a stored result, computed from its ``chaincal-result/1`` document.

They are computed once, when the result is written, and stored with it (``results.figures``),
so the sessions list, studies and a robot's history read them without parsing documents. This
module imports no database code: the migration that fills the figures of existing results uses
it as the service does.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..conventions import pose_convention
from ..exports import solution_info

#: version of the stored figures; a stored row of another version is computed again when read
FIGURES_VERSION = 1


def figures_of(doc: Any) -> dict | None:
    """The list figures of a result document, or None when it has no usable ``H_ccs_rcs``.

    Parameters
    ----------
    doc : the ``chaincal-result/1`` dict.

    Returns
    -------
    dict
        ``solution``, ``translation_mm`` (3,) and ``rotation_angle_deg`` / ``euler_zyx_deg`` (3,)
        of ``H_ccs_rcs`` (4, 4) [mm, deg]; ``sigma_translation_mm`` / ``sigma_rotation_deg`` (3,)
        1-sigma per CCS axis (None when unknown); ``e_perp_mean_mm`` (None when not evaluated);
        ``n_checks_failed``, ``n_checks_warned`` and ``worst_check`` (the first failing check,
        else the first warning, else None); ``version`` (:data:`FIGURES_VERSION`).
    """

    try:
        H = np.asarray(doc["H_ccs_rcs"], float)
        conv = pose_convention(H)
        ev = ((doc.get("evaluation") or {}).get("summary") or {}).get("e_perp_mm") or {}
        checks = [c for c in doc.get("checks") or [] if isinstance(c, dict)]
        fails = [c for c in checks if c.get("status") == "fail"]
        warns = [c for c in checks if c.get("status") == "warn"]
        worst = (fails or warns or [None])[0]
        sigma = solution_info(doc)["solution_sigma"]
        return {
            "version": FIGURES_VERSION,
            "solution": doc.get("solution") or "sequential",
            "translation_mm": [float(v) for v in conv["translation_mm"]],
            "rotation_angle_deg": float(conv["rotation_angle_deg"]),
            "euler_zyx_deg": [float(v) for v in conv["euler_zyx_deg"]],
            "sigma_translation_mm": sigma["translation_mm"] if sigma else None,
            "sigma_rotation_deg": sigma["rotation_deg"] if sigma else None,
            "e_perp_mean_mm": ev.get("mean") if isinstance(ev.get("mean"), (int, float)) else None,
            "n_checks_failed": len(fails), "n_checks_warned": len(warns),
            "worst_check": {"id": str(worst.get("id")), "status": worst["status"],
                            "message": str(worst.get("message") or ""), "field": worst.get("field")}
            if worst else None,
        }
    except (ValueError, KeyError, TypeError, AttributeError):
        return None


def stored_figures(doc: Any) -> dict:
    """What ``results.figures`` keeps of a document: :func:`figures_of`, or ``{"version", "none":
    true}`` when the document has no figures (so that is not computed again)."""
    return figures_of(doc) or {"version": FIGURES_VERSION, "none": True}


def current(stored: Any) -> bool:
    """Whether stored figures are of the current version (else compute them from the document)."""
    return isinstance(stored, dict) and stored.get("version") == FIGURES_VERSION


def listed(stored: dict) -> dict | None:
    """The stored figures as the fields of a list's ``ResultFigures`` (None: the result has none)."""
    if stored.get("none"):
        return None
    return {k: v for k, v in stored.items() if k != "version"}
