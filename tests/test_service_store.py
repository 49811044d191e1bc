"""Values one store holds and the other cannot: answered 4xx naming the problem on both stores
(PostgreSQL's integer columns are 32-bit, its text cannot hold NUL; SQLite takes both), never a
500, and nothing is stored. Real server, store chosen by ``CHAINCAL_TEST_STORE``."""

from __future__ import annotations

import pytest
from support.service import server_fixture, simulated, store_count

pytestmark = pytest.mark.timeout(120)


server = server_fixture("svc-store")


@pytest.mark.parametrize("path,field", [("/api/sessions/3000000000", "session_id"),
                                        ("/api/jobs/3000000000", "job_id"),
                                        ("/api/images/3000000000", "image_id")])
def test_id_beyond_32_bits_is_an_unknown_id(client, path, field):
    r = client.get(path)
    assert r.status_code == 404, r.text
    assert r.json()["detail"]["field"] == field


def test_nul_in_a_name_is_refused_or_kept_never_500(client, server):
    import json

    doc = json.loads((simulated() / "session.json").read_text())
    before = store_count(server.data, "calibration_sessions")
    r = client.post("/api/sessions", json={"name": "cell\x00 3", "robot": {"reflector_rcs": [0, 0, 500]},
                                           "cameras": doc["cameras"], "plates": doc["plates"],
                                           "reference_plate": doc["reference_plate"]})
    assert r.status_code in (201, 422), r.text
    if r.status_code == 422:  # PostgreSQL
        assert "cannot store" in r.json()["detail"]["message"] and "NUL" in r.json()["detail"]["message"], r.text
        assert store_count(server.data, "calibration_sessions") == before
    else:  # SQLite keeps it as it was sent
        assert client.get(f"/api/sessions/{r.json()['id']}").json()["name"] == "cell\x00 3"
