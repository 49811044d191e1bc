"""The calibration report's guidance section: the sigma of H_ccs_rcs after each added
observation, against the precision target of the next-best-view guidance (docs/adjustment.md).

Self-contained: :func:`sigma_history` turns the session's results (oldest first) into rows and
:func:`guidance_section` writes them into a :class:`chaincal.report_writer.ReportWriter`.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from .report_writer import fmt_num as _f


def sigma_history(results: Sequence[tuple[int, Mapping[str, Any]]]) -> list[dict]:
    """Rows ``{result_id, chain_images, captures, translation_mm, rotation_deg}`` of the results
    ``(id, chaincal-result/1 document)``, oldest first; the sigmas are the root sums of squares of
    the joint adjustment's per-axis sigmas of H_ccs_rcs (None without an adjustment)."""
    rows = []
    for rid, doc in results:
        sg = ((doc.get("adjusted") or {}).get("sigmas") or {}).get("H_ccs_rcs") or {}
        t, r = sg.get("translation_mm"), sg.get("rotation_deg")
        rss = (lambda v: math.sqrt(sum(float(x) ** 2 for x in v)) if v else None)  # noqa: E731
        rows.append({"result_id": int(rid),
                     "chain_images": len((doc.get("calibration_object") or {}).get("links") or []),
                     "captures": len(doc.get("captures") or []),
                     "translation_mm": rss(t), "rotation_deg": rss(r)})
    return rows


def guidance_section(w, history: Sequence[Mapping[str, Any]], target: Mapping[str, Any]) -> None:
    """Write the section: one row per result (what was added since the previous one, the sigmas,
    whether the target was met) and a sentence saying when the target was reached."""
    w.heading("Precision target: the sigma after each added observation")
    tt, tr = float(target["translation_mm"]), float(target["rotation_deg"])
    w.para(f"Target of the next-best-view guidance: sigma_t {tt:g} mm and sigma_r {tr:g} deg (root sums of "
           f"squares of the per-axis sigmas of H_ccs_rcs; {target.get('source', 'default')} target). One row per "
           "computed result of the session, oldest first.")
    rows, prev, first = [], None, None
    for h in history:
        added = "start" if prev is None else ", ".join(
            f"+{n} {what}" for n, what in ((h["chain_images"] - prev["chain_images"], "chain image(s)"),
                                           (h["captures"] - prev["captures"], "capture(s)")) if n) or "re-run"
        t, r = h["translation_mm"], h["rotation_deg"]
        met = t is not None and r is not None and t <= tt and r <= tr
        if met and first is None:
            first = h
        rows.append([str(h["result_id"]), added, f"{h['chain_images']} / {h['captures']}",
                     _f(t, 3), _f(r, 4), "yes" if met else "no"])
        prev = h
    w.table(["result", "added", "chain images / captures", "sigma_t mm", "sigma_r deg", "target met"],
            rows, align="llrrrl")
    if first is None:
        w.para("The target is not reached by these results.")
    else:
        w.para(f"The target was first met by result {first['result_id']} with {first['chain_images']} chain "
               f"image(s) and {first['captures']} capture(s).")
