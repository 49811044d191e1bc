"""What cuts the uncertainty: the budget's dominant term and the operator's action per term.

Each budget group's share of the variance of ``H_ccs_rcs`` is known exactly (:mod:`.report`); the
figure an action buys is the sigma without that group's share (``sqrt(total - share)`` per axis,
the translation and rotation given as the norm over the three axes). For a consider term that is
what the sigma would be with the term known exactly; for a group of observations it is the limit
of adding more of them.
"""

from __future__ import annotations

import numpy as np

from .. import budget_groups as bg

MIN_SHARE = 0.05  # terms below 5 % of the variance get no advice


def action(group: str, inputs: dict) -> str:
    """The operator's action that cuts ``group`` (a budget group name)."""
    if group == bg.PRINT_SCALE:
        return ("measure the plates across their squares and enter plate_scale.<plate> (factor and sigma), "
                "or take the captures from robot positions further apart (or use nest stereo) so that the "
                "calibration estimates the print scales")
    if bg.is_floor_tilt(group):
        return "give the robot's IMU roll and pitch with each pose (robot_pose.imu_roll_deg / imu_pitch_deg)"
    cam = bg.intrinsics_camera(group)
    if cam is not None:
        src = ((inputs.get("cameras") or {}).get(cam) or {}).get("source")
        if src == "default":
            return (f"enter the {cam} camera's std_deviations from its calibration (the default was used), "
                    "or recalibrate it with more, tilted views")
        return f"recalibrate the {cam} camera with more, tilted views covering the whole image"
    if group == bg.HEADING_OFFSET:
        return "turn the robot through more headings in the heading alignment"
    if group == bg.TRACKER_LEVELLING:
        return "level the tracker (or measure its tilt)"
    if group == bg.ROBOT_CAPTURES:
        return "take more robot captures, from robot positions further apart"
    if group.startswith(bg.CHAIN_LINK):
        return f"take more images of {group} from different viewpoints"
    if group == bg.TRACKER_REGISTRATION:
        return "register the tracker with more nests, further apart"
    if group == bg.ROBOT_POSE_READINGS:
        return "read the robot poses more precisely (heading, reflector)"
    return "reduce this term"


def _norms(var: np.ndarray) -> tuple[float, float]:
    v = np.maximum(var, 0.0)
    return float(np.sqrt(v[3:].sum())), float(np.sqrt(v[:3].sum()))


def advice(budget: list[tuple[str, str, np.ndarray]], C_tot: np.ndarray, inputs: dict) -> dict:
    """``{dominant, terms[]}`` for the budget entries ``(group, kind, C (6, 6))``.

    ``terms``: per group with at least ``MIN_SHARE`` of the translation or rotation variance,
    largest first: ``group``, ``kind``, ``share_translation``, ``share_rotation``, ``action``,
    ``sigma_t_mm`` / ``sigma_r_deg`` now (norm over the axes) and ``sigma_t_without_mm`` /
    ``sigma_r_without_deg`` without the group; ``dominant`` the first of them (or None) and
    ``text`` one sentence naming it.
    """
    var = np.diag(C_tot)
    st, sr = _norms(var)
    vt, vr = max(var[3:].sum(), 1e-300), max(var[:3].sum(), 1e-300)
    terms = []
    for name, kind, C in budget:
        d = np.diag(C)
        sh_t, sh_r = float(d[3:].sum() / vt), float(d[:3].sum() / vr)
        if max(sh_t, sh_r) < MIN_SHARE:
            continue
        wt, wr = _norms(var - d)
        terms.append({"group": name, "kind": kind, "share_translation": sh_t, "share_rotation": sh_r,
                      "action": action(name, inputs), "sigma_t_mm": st, "sigma_r_deg": sr,
                      "sigma_t_without_mm": wt, "sigma_r_without_deg": wr})
    terms.sort(key=lambda t: -max(t["share_translation"], t["share_rotation"]))
    dom = terms[0] if terms else None
    text = None
    if dom:
        text = (f"the largest term is {dom['group']} ({100 * dom['share_translation']:.0f} % of the translation "
                f"variance, {100 * dom['share_rotation']:.0f} % of the rotation's): {dom['action']}; without it "
                f"sigma_t {st:.2f} -> {dom['sigma_t_without_mm']:.2f} mm, sigma_r {sr:.3f} -> "
                f"{dom['sigma_r_without_deg']:.3f} deg")
    return {"dominant": dom, "terms": terms, "text": text}
