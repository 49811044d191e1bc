"""Planner: Scene B worse than Scene A; more captures / images per link help; CLI."""
import argparse
import json

import numpy as np

from chaincal.planner import add_plan_command, evaluate_design, plan


def _sig_t(r):
    return float(np.linalg.norm(r["predicted"]["sigmas"]["translation_mm"]))


def test_scene_b_is_worse_than_scene_a():
    a = [_sig_t(evaluate_design({"scene": "A", "scale": 0.5, "seed": s})) for s in range(3)]
    b = [_sig_t(evaluate_design({"scene": "B", "scale": 0.5, "seed": s})) for s in range(3)]
    print(f"\npredicted sigma_t: Scene A {np.round(a, 3)}, Scene B {np.round(b, 3)}")
    assert np.mean(b) > 1.1 * np.mean(a)


def test_more_captures_and_images_help():
    out = plan({"scene": "B", "scale": 0.5, "captures": 3, "images_per_link": 2})
    print("\n" + out["table"] + "\n" + out["recommendation"])
    s = [c["sigma_translation_mm"] for c in out["candidates"]]
    assert s[1] < s[0] and s[2] < s[0] and s[3] < min(s[1], s[2])
    assert "Best predicted" in out["recommendation"]


def test_plan_cli_with_monte_carlo(tmp_path, capsys):
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command")
    add_plan_command(sub)
    out = tmp_path / "plan.json"
    args = ap.parse_args(["plan", "--scene", "A", "B", "--monte-carlo", "3", "--scale", "0.5", "--out", str(out)])
    assert args.func(args) == 0
    doc = json.loads(out.read_text())
    assert [c["name"] for c in doc["candidates"]] == ["Scene A", "Scene B"]
    assert doc["candidates"][0]["monte_carlo"]["n"] == 3
    assert "MC adj t" in capsys.readouterr().out


def test_bad_design_names_the_field():
    import pytest
    from chaincal.errors import ChaincalError
    with pytest.raises(ChaincalError, match="scene"):
        plan({"scene": "C"})
    with pytest.raises(ChaincalError, match=r"candidates\[0\].captures"):
        plan({"candidates": [{"captures": 0}]})


def test_recommendation_never_compares_a_candidate_with_itself():
    """The best candidate is compared with the first one, or with the next best when it is the
    first (no "0 % below" itself); a lone candidate is called that."""
    from chaincal.planner import comparison_text

    a, b, c = ({"name": n, "sigma_translation_mm": v} for n, v in (("A", 0.5), ("B", 1.0), ("C", 0.8)))
    assert comparison_text(a, [a, b, c]) == "38 % below the next best, 'C'"
    assert comparison_text(c, [b, c, a][:2]) == "20 % below 'B'"
    assert comparison_text(a, [a]) == "the only candidate"
