"""Concurrent decode + detection: same detections as one image after the other, bounded memory,
errors in bundle order."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import chaincal.concurrent_detect as cd
from chaincal.bundle import ImageSource, decode_image, load_bundle
from chaincal.errors import ImageError
from chaincal.targets import detect_plates


@pytest.fixture(scope="module")
def loaded(scene_a_small):
    lb = load_bundle(scene_a_small)
    return lb, lb.bundle.image_names(), dict(lb.bundle.plates)


def assert_same_as_sequential(found: dict, lb, names, plates, every_field: bool = False) -> None:
    """``found`` (image -> plate -> detection) equals a plain one-image-at-a-time detection."""
    for n in names:
        seq = detect_plates(decode_image(lb.images.raw(n), n), plates)
        assert set(found[n]) == set(seq) and seq, n
        for p in seq:
            np.testing.assert_array_equal(found[n][p].ids, seq[p].ids)
            np.testing.assert_array_equal(found[n][p].corners_px, seq[p].corners_px)
            if every_field:
                np.testing.assert_array_equal(found[n][p].object_mm, seq[p].object_mm)
                assert found[n][p].marker_ids == seq[p].marker_ids


def test_same_detections_as_sequential(loaded):
    lb, names, plates = loaded
    par = cd.detect_images(lb.images, plates, names, workers=2)
    assert list(par) == list(dict.fromkeys(names))
    assert_same_as_sequential(par, lb, names, plates)
    assert lb.images._decoded == {}  # no decoded image kept


@pytest.mark.parametrize("max_decoded", [1, 2])
def test_at_most_max_decoded_images_alive(loaded, monkeypatch, max_decoded):
    lb, names, plates = loaded
    alive, peak, lock = [0], [0], threading.Lock()
    real_detect = cd.detect_plates

    def counting_decode(name, load):
        img = decode_image(load(), name)
        with lock:
            alive[0] += 1
            peak[0] = max(peak[0], alive[0])
        return img

    def counting_detect(img, pl):
        try:
            time.sleep(0.05)  # hold the image long enough for the threads to overlap
            return real_detect(img, pl)
        finally:
            with lock:
                alive[0] -= 1

    monkeypatch.setattr(cd, "detect_plates", counting_detect)
    many = names * 3  # distinct keys needed: the same image under three names
    blobs = {f"{k}/{n}": lb.images.raw(n) for k in range(3) for n in names}
    src = ImageSource(lambda n: blobs[n], decoder=counting_decode)
    out = cd.detect_images(src, plates, list(blobs), workers=4,
                           max_decoded=max_decoded)
    assert len(out) == len(many) and alive[0] == 0
    assert peak[0] == max_decoded  # reached (the threads overlap) and never exceeded


def test_first_bad_image_in_bundle_order_is_raised(loaded):
    lb, names, plates = loaded
    blobs = {n: lb.images.raw(n) for n in names}
    blobs[names[1]] = b"not an image"
    del blobs[names[2]]
    with pytest.raises(ImageError) as e:
        cd.detect_images(ImageSource.from_dict(blobs), plates, names, workers=2)
    assert e.value.file == names[1] and "not a readable" in str(e.value)


def test_default_workers_bounded_by_cores_and_memory():
    w = cd.default_workers()
    assert 1 <= w <= cd.MAX_DECODED


def test_sizes_and_digests_come_from_the_detection_threads(loaded):
    from chaincal.bundle import sha256

    lb, names, plates = loaded
    src = ImageSource(lambda n: lb.images.raw(n))
    sizes: dict = {}
    cd.detect_images(src, plates, names, workers=2, sizes=sizes)
    for n in names:
        h, w = decode_image(lb.images.raw(n), n).shape[:2]
        assert sizes[n] == (w, h)
        assert src._sha[n] == sha256(lb.images.raw(n))  # taken in the thread, not again at the end


def test_early_detection_equals_the_detection_after_validation(scene_a_small):
    """The early detection (raw session.json, before validation) gives the very detections, sizes
    and image bytes of the validated path, and hands the bytes to the bundle's image source."""
    early = cd.EarlyDetection.start(scene_a_small, workers=2)
    assert early is not None
    lb = load_bundle(scene_a_small)
    names, plates = lb.bundle.image_names(), dict(lb.bundle.plates)
    assert early.names == names
    found, sizes = early.take(plates, lb.images)
    assert set(found) == set(names) and set(sizes) == set(names)
    assert_same_as_sequential(found, lb, names, plates, every_field=True)
    for n in names:
        h, w = decode_image(lb.images.raw(n), n).shape[:2]
        assert sizes[n] == (w, h)
        assert n in lb.images._bytes and n in lb.images._sha  # not read again
    assert lb.images._decoded == {}


def test_early_detection_is_not_used_for_other_plates(bundle_copy):
    """Plates that validate to another board than the raw document's (here the validated bundle
    of a different copy) give no detections: the run detects again."""
    from chaincal.targets import PlateSpec

    early = cd.EarlyDetection.start(bundle_copy, workers=2)
    lb = load_bundle(bundle_copy)
    plates = dict(lb.bundle.plates)
    first = sorted(plates)[0]
    plates[first] = PlateSpec(**{**plates[first].model_dump(), "square_mm": plates[first].square_mm * 1.01})
    found, sizes = early.take(plates, lb.images)
    assert found == {} and sizes == {}


def test_early_detection_leaves_bad_images_to_the_run(bundle_copy, tmp_path):
    """An unreadable or missing image is left out by the early detection; chaincal run then names
    it exactly as without it (one line, the file named)."""
    import json as _json

    from chaincal.cli import main

    doc = _json.loads((bundle_copy / "session.json").read_text())
    bad = doc["chain"][0]["image"]
    (bundle_copy / bad).write_bytes(b"not an image")
    early = cd.EarlyDetection.start(bundle_copy, workers=2)
    lb = load_bundle(bundle_copy)
    found, _ = early.take(dict(lb.bundle.plates), lb.images)
    assert bad not in found and len(found) == len(lb.bundle.image_names()) - 1
    assert main(["run", str(bundle_copy), "--out", str(tmp_path / "r.json"), "--quiet"]) == 2
    assert not (tmp_path / "r.json").exists()


def test_early_detection_needs_a_folder_with_a_readable_document(tmp_path, scene_a_small):
    assert cd.EarlyDetection.start(tmp_path / "missing") is None
    (tmp_path / "session.json").write_text('{"plates": {"P0": {"squares": "ten"}}, "chain": []}')
    assert cd.EarlyDetection.start(tmp_path) is None
    assert cd.EarlyDetection.start(scene_a_small / "session.json") is None  # a file, not a folder


def test_early_detection_reads_nothing_outside_the_folder(tmp_path):
    """The raw document is not validated yet: a path leaving the folder is not read."""
    import json as _json

    secret = tmp_path / "secret.png"
    secret.write_bytes(b"\x89PNG")
    folder = tmp_path / "b"
    folder.mkdir()
    plate = {"squares": [5, 4], "square_mm": 10, "marker_mm": 7, "dictionary": "DICT_4X4_50"}
    (folder / "session.json").write_text(_json.dumps(
        {"plates": {"P0": plate}, "chain": [{"image": "../secret.png"}], "captures": []}))
    early = cd.EarlyDetection.start(folder, workers=1)
    src = ImageSource(lambda n: b"")
    found, _ = early.take({"P0": cd.BoardGeometry.from_json(plate)}, src)
    assert found == {} and src._bytes == {}
