"""The front end at ``/`` (built SPA with fallback to index.html, or the plain page), and the
``--demo`` start-up."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from support.service import Server

pytestmark = pytest.mark.timeout(180)


def test_spa_is_served_with_fallback(tmp_path):
    from chaincal.service.app import create_app
    from chaincal.service.settings import Settings

    static = tmp_path / "static"
    (static / "assets").mkdir(parents=True)
    (static / "index.html").write_text("<html>wizard</html>")
    (static / "assets" / "app.js").write_text("console.log(1)")
    app = create_app(Settings(data_dir=tmp_path / "data"), workers=0, static_dir=static)
    with TestClient(app) as c:
        assert c.get("/").text == "<html>wizard</html>"
        assert c.get("/sessions/12/chain").text == "<html>wizard</html>"  # client-side route
        r = c.get("/assets/app.js")
        assert r.text == "console.log(1)" and "javascript" in r.headers["content-type"]
        assert c.get("/../../etc/passwd").text == "<html>wizard</html>"
        r = c.get("/api/not-an-endpoint")
        assert r.status_code == 404 and r.json()["detail"]["field"] == "path"
        assert c.get("/api/health").json()["status"] == "ok"


def test_api_docs_are_served_from_the_build_without_a_cdn(tmp_path):
    """/docs loads Swagger UI from the build (the swagger-ui-dist package, copied by the Vite
    build into swagger/), so it works offline; without a build it falls back to FastAPI's page."""
    import re

    from chaincal.service.app import STATIC_DIR, create_app
    from chaincal.service.settings import Settings

    if not (STATIC_DIR / "swagger" / "swagger-ui-bundle.js").is_file():
        pytest.fail("the front end is not built (npm run build): backend/chaincal/static/swagger/ is missing")
    app = create_app(Settings(data_dir=tmp_path / "data"), workers=0)
    with TestClient(app) as c:
        page = c.get("/docs")
        assert page.status_code == 200
        srcs = re.findall(r'(?:src|href)="([^"]+)"', page.text)
        assert srcs and all(u.startswith("/swagger/") for u in srcs), srcs
        assert "<script>" not in page.text  # no inline script: the CSP's script-src 'self' holds
        for u in srcs:
            r = c.get(u)
            assert r.status_code == 200 and len(r.content) > 100, u
        assert "SwaggerUIBundle" in c.get("/swagger/swagger-ui-bundle.js").text
        assert "/openapi.json" in c.get("/swagger/init.js").text
        assert c.get("/openapi.json").json()["info"]["title"] == "chaincal"
    app = create_app(Settings(data_dir=tmp_path / "data2"), workers=0, static_dir=tmp_path / "none")
    with TestClient(app) as c:
        assert "swagger-ui" in c.get("/docs").text  # FastAPI's own page (CDN) without a build


def test_plain_page_without_front_end(tmp_path):
    from chaincal.service.app import create_app
    from chaincal.service.settings import Settings

    app = create_app(Settings(data_dir=tmp_path / "data"), workers=0, static_dir=tmp_path / "none")
    with TestClient(app) as c:
        r = c.get("/anything")
        assert r.status_code == 200 and "/docs" in r.text and "chaincal" in r.text


def test_demo_fills_an_empty_store_with_computed_sessions(tmp_path):
    srv = Server(tmp_path / "data", args=["--demo"]).start(timeout=150)
    try:
        with srv.client() as c:
            sessions = c.get("/api/sessions").json()
            assert sorted(s["name"].split(" seed")[0] for s in sessions) == ["Scene A"] * 2 + ["Scene B"] * 2
            assert {s["state"] for s in sessions} == {"computed"}
            assert {s["robot"]["name"] for s in sessions} == {"AMR demo"}  # one robot, by its name
            # the demo takes seeds whose results pass every check (small images can cost corners)
            assert [(s["figures"]["n_checks_failed"], s["figures"]["n_checks_warned"]) for s in sessions] == [(0, 0)] * 4
            for s in sessions:
                doc = c.get(f"/api/sessions/{s['id']}/result").json()
                assert doc["format"] == "chaincal-result/1"
                assert len(doc["evaluation"]["shots"]) == 10  # evaluation shots were simulated too
            studies = c.get("/api/studies").json()  # the demo's study: one study of the demo sessions
            assert [s["name"] for s in studies] == ["Scene A vs Scene B"]
            doc = c.get(f"/api/studies/{studies[0]['id']}").json()
            assert [r["group"] for r in doc["accuracy_table"]] == ["Scene A", "Scene B"]
            assert [r["n"] for r in doc["precision_table"]] == [2, 2]
        srv.stop()
        srv.start(timeout=60)  # not empty any more: nothing is added
        with srv.client() as c:
            assert len(c.get("/api/sessions").json()) == 4
    finally:
        srv.stop()


def test_demo_skips_a_seed_whose_result_warns(tmp_path):
    """Scene A seed 4 at the demo's scale 0.25 leaves P0 only 4 corners in chain/01.png (a
    plates.corners warning): the demo takes seed 5 instead and removes seed 4's folder."""
    from chaincal.service.demo import DEMO_ROBOT_SEED, _pick_bundle

    said = []
    seed, out = _pick_bundle(tmp_path, "A", 4, set(), said.append,
                             dict(scale=0.25, captures=3, shots=10, robot_seed=DEMO_ROBOT_SEED))
    assert (seed, out.name) == (5, "scene-a-seed5") and (out / "session.json").is_file()
    assert not (tmp_path / "scene-a-seed4").exists()
    assert any("seed 4 at scale 0.25: check plates.corners warns" in s and "P0 has only 4 corners" in s for s in said)
