"""The weak-link check: a chain image that sees a plate with 16 of its 54 corners, in one patch,
with a second IPPE solution only a few times worse, warns (``chain.weak_link``); the same
rendered bundle untouched passes it. Every other check passes such a view."""

from __future__ import annotations

import re

from chaincal.bundle import load_bundle
from chaincal.pipeline import run_pipeline

from support.weak_view import keep_corner_block


def _checks(folder) -> dict:
    lb = load_bundle(folder)
    res = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes)
    return res, {c["id"]: c for c in res["checks"]}


def test_weak_link_warns_on_a_16_of_54_corner_view(bundle_copy):
    assert keep_corner_block(bundle_copy, "chain/01.png", "P0", 4, 4) == 16
    res, checks = _checks(bundle_copy)
    link = next(l for l in res["calibration_object"]["links"] if l["image"] == "chain/01.png")
    assert link["corners"]["P0"] == 16
    c = checks["chain.weak_link"]
    assert c["status"] == "warn" and c["field"] == f"chain[{link['index']}]"
    assert (c["value"], c["limit"], c["unit"]) == (16, 20, "corners")
    m = re.search(r"plate P0 is seen with only 16 of its 54 corners \(30 %\) and its second IPPE solution "
                  r"reprojects only ([0-9.]+) times worse", c["message"])
    assert m and 1.5 < float(m.group(1)) < 10.0, c["message"]
    # the checks that existed before pass this view
    for cid in ("plates.corners", "plates.ippe", "plates.rms"):
        assert checks[cid]["status"] == "pass", checks[cid]


def test_weak_link_quiet_on_the_clean_bundle(scene_a_small):
    res, checks = _checks(scene_a_small)
    assert checks["chain.weak_link"]["status"] == "pass", checks["chain.weak_link"]
    assert not [c for c in res["checks"] if c["id"] == "chain.weak_link" and c["status"] != "pass"]
