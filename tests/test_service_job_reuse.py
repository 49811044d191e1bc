"""The service's job path reuses what the uploads did: pixels decoded at upload, stored detections.

In-process against a real SQLite store (import, enqueue, claim and run as a worker does); the
result must equal the one computed without any reuse.
"""
from __future__ import annotations

import numpy as np
import pytest

import chaincal.bundle as core_bundle
import chaincal.concurrent_detect as cd
import chaincal.service.detect as sdetect
from chaincal.bundle import load_bundle
from support.service import core_result, simulated

pytestmark = pytest.mark.timeout(300)


@pytest.fixture
def dbm(tmp_path):
    from chaincal.service.db import Database, migrate
    from chaincal.service.settings import Settings

    settings = Settings(data_dir=tmp_path / "store")
    migrate(settings)
    d = Database(settings)
    yield d
    d.dispose()


def _run(dbm, sid):
    from chaincal.service import models as m
    from chaincal.service.jobs import claim, enqueue_run, run_job

    job_id = enqueue_run(dbm, sid)[0].id
    claimed = claim(dbm, "test-worker")
    assert claimed and claimed[0] == job_id
    run_job(dbm, job_id, "test-worker", claimed[1])
    with dbm.read() as db:
        job = db.get(m.Job, job_id)
        assert job.state == "succeeded", job.error
        import json
        return json.loads(db.get(m.Result, job.result_id).document)


def test_job_reuses_upload_pixels_then_stored_detections(dbm, monkeypatch):
    from chaincal.service.images import decoded_cache
    from chaincal.service.store.transfer import import_bundle

    folder = simulated("A", 1, 0.25, 2, 0)
    expected = core_result(folder)  # the CLI's computation: decodes and detects everything
    decoded_cache.clear()
    sid = import_bundle(dbm, load_bundle(folder)).session_id  # decodes each image once (checks)

    calls = {"detect": 0, "core_decode": 0, "cache_hit": 0, "cache_miss": 0}
    real_detect, real_core_decode, real_cached = cd.detect_plates, core_bundle.decode_image, sdetect.cached_pixels

    def detect(img, plates):
        calls["detect"] += 1
        return real_detect(img, plates)

    def core_decode(data, name):
        calls["core_decode"] += 1
        return real_core_decode(data, name)

    def cached(key, load, name):
        calls["cache_hit" if decoded_cache.get(key) is not None else "cache_miss"] += 1
        return real_cached(key, load, name)

    monkeypatch.setattr(cd, "detect_plates", detect)
    monkeypatch.setattr(core_bundle, "decode_image", core_decode)
    monkeypatch.setattr(sdetect, "decode_image", core_decode)  # the service's own binding of it
    monkeypatch.setattr(sdetect, "cached_pixels", cached)

    n_images = len(load_bundle(folder).bundle.image_names())
    first = _run(dbm, sid)  # pixels from the upload, detections made (and stored) by this run
    assert calls == {"detect": n_images, "core_decode": 0, "cache_hit": n_images, "cache_miss": 0}

    calls.update(dict.fromkeys(calls, 0))
    decoded_cache.clear()
    second = _run(dbm, sid)  # every detection stored: nothing decoded, nothing searched
    assert calls == {"detect": 0, "core_decode": 0, "cache_hit": 0, "cache_miss": 0}

    calls.update(dict.fromkeys(calls, 0))
    with dbm.write() as db:  # no stored detections, no cached pixels: decoded once each, cached
        from chaincal.service import models as m
        db.query(m.Detection).delete()
    third = _run(dbm, sid)
    assert calls == {"detect": n_images, "core_decode": n_images, "cache_hit": 0, "cache_miss": n_images}

    for doc in (first, second, third):
        np.testing.assert_allclose(doc["H_ccs_rcs"], expected["H_ccs_rcs"], rtol=0, atol=1e-9)
        assert doc["inputs"]["images"] == expected["inputs"]["images"]
        assert doc["calibration_object"]["links"][0]["detections"] == \
            expected["calibration_object"]["links"][0]["detections"]


def test_changed_plate_spec_is_not_reused(dbm):
    from chaincal.service.detect import stored_detections
    from chaincal.service.jobs import enqueue_run
    from chaincal.service.store.transfer import import_bundle

    folder = simulated("A", 1, 0.25, 2, 0)
    lb = load_bundle(folder)
    sid = import_bundle(dbm, lb).session_id
    _run(dbm, sid)
    with dbm.read() as db:
        from chaincal.service import models as m
        image_map = dict(db.get(m.Job, enqueue_run(dbm, sid)[0].id).image_map)
    assert len(stored_detections(dbm, sid, lb.bundle, image_map)) == len(lb.bundle.image_names())
    doc = lb.bundle.model_dump(mode="json", exclude_none=True)
    first = next(iter(doc["plates"]))
    doc["plates"][first]["square_mm"] *= 1.01
    other = core_bundle.Bundle.model_validate(doc)
    assert stored_detections(dbm, sid, other, image_map) == {}
