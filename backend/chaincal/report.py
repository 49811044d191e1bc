"""PDF reports of a calibration and of a study, auditable on their own.

A calibration report (:mod:`chaincal.report_calibration`) gives on page 1 the result, which
solution it is (adjusted or sequential) with its uncertainty (sigma per axis) and the checks with
their status; then the inputs with their SHA-256, the set-up, every chain link with its image,
detected corners (plates coloured as in the paper) and reprojection residuals, the tracker
registration per nest, the robot captures, the evaluation (mm) with e_perp against distance, the
joint adjustment and the software version.

A study report lists the precision and accuracy tables and plots of :mod:`chaincal.studies` plus
the calibrations of each group (with their input hashes when the results are attached).

Pages are A4 portrait, drawn with matplotlib's PDF backend (TrueType fonts, so the text can be
searched and extracted, e.g. with ``pdftotext``). Pure: returns ``bytes``.
"""

from __future__ import annotations

import datetime as _dt
from typing import Any, Mapping

import numpy as np

from . import __version__
from .report_calibration import calibration_report
from .report_writer import ReportWriter
from .report_writer import fmt_num as _f
from .studies import plot_accuracy, plot_precision

__all__ = ["calibration_report", "study_report", "ReportWriter"]


# --------------------------------------------------------------------------------------------
# study report
# --------------------------------------------------------------------------------------------
def study_report(study: Mapping[str, Any], extra: Mapping[str, Any] | None = None) -> bytes:
    """PDF report of a study (:func:`chaincal.studies.compute_study` output)."""

    name = study.get("name") or "study"
    w = ReportWriter(f"chaincal study report - {name}")
    w.heading(f"Study report: {name}", 0)
    w.kv([("generated", _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")),
          ("software", f"chaincal {__version__}"), ("format", study.get("format")),
          *((str(k), str(v)) for k, v in (extra or {}).items())])
    w.heading("1. Precision")
    w.para("RMS of the translations (mm) and rotations (deg) of H_ccs_rcs with respect to the group's mean "
           "translation and chordal L2 mean rotation; maximum differences between pairs of calibrations.")
    w.table(["Group", "N", "RMS mm", "RMS deg", "max pair mm", "max pair deg"],
            [[r["group"], r["n"], _f(r["rms_translation_mm"]), _f(r["rms_rotation_deg"], 4),
              _f(r["max_pair_translation_mm"]), _f(r["max_pair_rotation_deg"], 4)] for r in study["precision_table"]])
    if study["precision_table"]:
        w.figure(plot_precision(study))
    w.heading("2. Accuracy")
    w.para("Every calibration of a group against every shot of its evaluation set: e_perp is the distance of the "
           "tracker-measured reference point from the line of sight of its image point, e_px the distance between "
           "the measured and the reprojected image point.")
    rows = []
    for r in study["accuracy_table"]:
        rows.append([r["group"], "e_perp (mm)", *(_f(r["e_perp_cm"][k] * 10.0, 3) for k in ("mean", "rms", "max", "median")),
                     r["n"], f"{_f(r['within_1cm_percent'], 1)} %"])
        rows.append([r["group"], "e_px (px)", *(_f(r["e_px"][k], 3) for k in ("mean", "rms", "max", "median")),
                     r["n"], ""])
    w.table(["Group", "Metric", "Mean", "RMS", "Max", "Median", "N", "within 10 mm"], rows, align="llrrrrrr")
    if study["accuracy_table"]:
        w.figure(plot_accuracy(study, width_in=5.0), height_in=5.2)
    w.heading("3. Calibrations")
    for g in study["groups"]:
        w.heading(f"{g['name']} (evaluation set: {g.get('evaluation_set') or '-'})", 2)
        rows = []
        devs = {p["calibration"]: p for p in g["deviation_scatter"]}
        for cn in g["calibrations"]:
            H = np.asarray(g["H_ccs_rcs"][cn], float)
            d = devs.get(cn)
            rows.append([cn, "  ".join(_f(v, 2) for v in H[:3, 3]),
                         "  ".join(_f(d[k], 3) for k in ("x_mm", "y_mm", "z_mm")) if d else "-",
                         _f(d["rotation_deg"], 4) if d else "-"])
        w.table(["calibration", "t of H_ccs_rcs (mm)", "deviation x y z (mm)", "rot dev deg"], rows, align="llll")
        inputs = g.get("inputs") or {}
        if any(inputs.values()):
            w.table(["calibration", "session.json sha256", "images"],
                    [[cn, (inputs.get(cn) or {}).get("session_json_sha256") or "-",
                      len((inputs.get(cn) or {}).get("images") or {})] for cn in g["calibrations"]], align="llr")
    return w.close()
