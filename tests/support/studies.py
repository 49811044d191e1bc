"""The simulated Scene A and Scene B study inputs (4 seeds each, one robot), cached per session."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from chaincal import simulate
from chaincal.bundle import load_bundle
from chaincal.pipeline import run_pipeline
from chaincal.studies import StudyGroup, calibration_from_result, compute_study


SCALE = 0.5


SEEDS = (0, 1, 2, 3)


N_SHOTS = 30


_CACHE: dict = {}


def simulated_study_inputs() -> dict:
    """Render 4 seeds of Scene A and B with one shared robot mount (cached for the test session).

    Returns ``{"results": {group: [result, ...]}, "eval_bundle": Bundle, "eval_dir": Path,
    "truth": truth of the evaluation bundle}``.
    """
    if _CACHE:
        return _CACHE
    root = Path(tempfile.mkdtemp(prefix="chaincal-study-"))
    results: dict[str, list[dict]] = {"Scene A": [], "Scene B": []}
    first = None
    for scene in ("A", "B"):
        for seed in SEEDS:
            out = root / f"{scene}{seed}"
            shots = N_SHOTS if (scene, seed) == ("A", 0) else 0
            truth = simulate.simulate_scene(scene, seed, out, scale=SCALE, captures=1, shots=shots,
                                            robot_seed=20240611)
            first = truth["H_rcs_ccs"] if first is None else first
            np.testing.assert_allclose(truth["H_rcs_ccs"], first, atol=1e-9)
            lb = load_bundle(out)
            r = run_pipeline(lb.bundle, lb.images, session_bytes=lb.session_bytes)
            r["name"] = f"{scene}{seed + 1}"
            results[f"Scene {scene}"].append(r)
            if shots:
                _CACHE.update(eval_bundle=lb.bundle, eval_dir=out, truth=truth, eval_images=lb.images)
    _CACHE["results"] = results
    return _CACHE


def make_study() -> dict:
    d = simulated_study_inputs()
    if "study" not in d:
        groups = [StudyGroup(g, [calibration_from_result(r) for r in rs], "eval")
                  for g, rs in d["results"].items()]
        d["study"] = compute_study(groups, {"eval": d["eval_bundle"]}, name="Scene A vs B")
    return d["study"]
