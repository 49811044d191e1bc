"""``POST /api/plan`` (the chain-design planner) against a real uvicorn process: Scene B's longer chain is
predicted worse than Scene A's through the API (as by :func:`chaincal.planner.plan` itself), and
bad designs are refused with 422 naming the field."""

from __future__ import annotations

import pytest
from chaincal.planner import plan
from support.service import server_fixture

pytestmark = pytest.mark.timeout(240)

AB = {"scale": 0.5, "candidates": [{"scene": "A", "name": "Scene A"}, {"scene": "B", "name": "Scene B"}]}


server = server_fixture("planner", env={"CHAINCAL_WORKERS": "0"})


def _field(body) -> str:
    d = body["detail"]
    if isinstance(d, list):  # FastAPI validation: loc
        return ".".join(str(x) for x in d[0]["loc"] if x != "body")
    return d["field"]


def test_scene_b_predicted_worse_than_scene_a(server):
    with server.client() as c:
        r = c.post("/api/plan", json=AB)
    assert r.status_code == 200, r.text
    out = r.json()
    a, b = out["candidates"]
    assert (a["name"], b["name"]) == ("Scene A", "Scene B")
    assert b["n_links"] > a["n_links"]
    assert b["sigma_translation_mm"] > a["sigma_translation_mm"]
    for cand in (a, b):
        sg = cand["predicted"]["sigmas"]
        assert len(sg["translation_mm"]) == 3 and len(sg["rotation_deg"]) == 3
        assert all(x > 0 for x in sg["translation_mm"] + sg["rotation_deg"])
        groups = cand["predicted"]["budget"]["groups"]
        assert any(g["group"].startswith("chain link") for g in groups)
        # the variance shares of the budget add up to the total per axis
        for i in range(6):
            assert sum(g["H_ccs_rcs"]["variance_fraction"][i] for g in groups) == pytest.approx(1, abs=1e-6)
        assert cand["monte_carlo"] is None
    assert "Scene A" in out["recommendation"]
    # the same numbers as the planner in-process
    ref = plan(AB)
    for got, want in zip(out["candidates"], ref["candidates"]):
        assert got["sigma_translation_mm"] == pytest.approx(want["sigma_translation_mm"], rel=1e-6)
        assert got["predicted"]["sigmas"]["rotation_deg"] == pytest.approx(want["predicted"]["sigmas"]["rotation_deg"], rel=1e-6)


def test_monte_carlo_small_and_bounded(server):
    with server.client() as c:
        r = c.post("/api/plan", json={"scale": 0.5, "monte_carlo": 2, "candidates": [{"scene": "A"}]})
        assert r.status_code == 200, r.text
        mc = r.json()["candidates"][0]["monte_carlo"]
        assert mc["n"] == 2 and len(mc["adjusted"]["std"]) == 6
        assert not any(k.startswith("errors_") for k in mc)
        r = c.post("/api/plan", json={"candidates": [{"scene": "A", "monte_carlo": 51}]})
        assert r.status_code == 422
        assert _field(r.json()) == "candidates.0.monte_carlo"
        r = c.post("/api/plan", json={"monte_carlo": 30})  # four default candidates: 120 runs
        assert r.status_code == 422
        assert _field(r.json()) == "monte_carlo" and "100" in r.json()["detail"]["message"]


@pytest.mark.parametrize("design,field", [
    ({"scene": "C"}, "scene"),
    ({"candidates": [{"scene": "A"}, {"scene": "B", "captures": 0}]}, "candidates.1.captures"),
    ({"images_per_link": "two"}, "images_per_link"),
    ({"candidates": [{"scene": "A", "lens": 3}]}, "candidates.0.lens"),
    ({"candidates": [{}, {}, {}, {}, {}]}, "candidates"),
    ({"candidates": [{"n_intermediate": 4, "span_mm": 200}]}, "span_mm"),  # plates cannot be placed
])
def test_bad_design_is_refused_naming_the_field(server, design, field):
    with server.client() as c:
        r = c.post("/api/plan", json=design)
    assert r.status_code == 422, r.text
    assert _field(r.json()) == field
