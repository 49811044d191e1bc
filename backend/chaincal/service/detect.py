"""Plate detection for the step-by-step API, stored per image, plate and camera.

An uploaded chain image, stereo image or robot capture is searched for every plate of the
calibration object at once (:func:`chaincal.targets.detect_plates`); each plate seen gets its
pose and reprojection RMS with the image's camera (:func:`chaincal.targets.estimate_pose`).
Results are kept in the ``detections`` table, so asking again costs one query.
"""

from __future__ import annotations

import numpy as np
from sqlalchemy import select

from ..bundle import CameraSpec, decode_image
from ..errors import ChaincalError
from ..targets import PlateDetection, PlateSpec, detect_plates, estimate_pose
from . import models as m
from . import schemas as s
from .db import Database
from .images import decode, decoded_cache
from .store import load_session, object_plates, session_cameras


def _load_blob(dbm: Database, image_id: int):
    def load() -> bytes:
        with dbm.read() as db:
            return db.scalar(select(m.Image.data).where(m.Image.id == image_id))
    return load


def detection_out(d: m.Detection, plate_key: str, spec: PlateSpec) -> s.DetectionOut:
    return s.DetectionOut(plate=plate_key, n_corners=d.n_corners, n_corners_total=spec.n_corners,
                          marker_ids=d.marker_ids, corner_ids=d.corner_ids,
                          corners_px=[tuple(c) for c in d.corners_px], rms_px=d.rms_px,
                          pose_ok=d.H_cam_plate is not None, pose_error=d.pose_error,
                          H_cam_plate=d.H_cam_plate)


def _row(image_id: int, plate_id: int, camera_id: int, det, model, image_label: str) -> m.Detection:
    """A detections row for one plate of one image (``det`` None: the plate was not seen)."""
    row = m.Detection(image_id=image_id, plate_id=plate_id, camera_id=camera_id, n_corners=0,
                      corner_ids=[], corners_px=[], marker_ids=[])
    if det is not None:
        row.n_corners = det.n
        row.corner_ids = [int(i) for i in det.ids]
        row.corners_px = np.asarray(det.corners_px, float).tolist()
        row.marker_ids = [int(i) for i in det.marker_ids]
        try:
            pose = estimate_pose(det, model, image=image_label)
            row.rms_px = float(pose.rms_px)
            row.H_cam_plate = pose.H_cam_plate.tolist()
        except ChaincalError as e:
            row.pose_error = e.message
    return row


def stored_detections(dbm: Database, session_id: int, bundle, image_map: dict[str, int]) -> dict:
    """Detections the store already has for the images of a run (made at upload by the
    step-by-step API or by an earlier run), so the run neither decodes nor searches them again.

    An image is taken only when every plate of ``bundle`` has a row for it with the image's camera
    and the stored plate spec equals the bundle's (a row with 0 corners: the plate is not seen).

    Returns
    -------
    dict image name -> {plate name -> PlateDetection} (the run's detection cache).
    """

    cam_of = bundle.image_cameras()
    with dbm.read() as db:
        sess = load_session(db, session_id)
        cams = session_cameras(sess)
        plates = object_plates(sess.object)
        if set(plates) != set(bundle.plates) or any(
                PlateSpec.model_validate(plates[k].spec) != bundle.plates[k] for k in plates):
            return {}
        wanted = {image_map[n]: (n, cams[cam_of[n]].id) for n in image_map
                  if cam_of.get(n) in cams}
        rows = db.scalars(select(m.Detection).where(
            m.Detection.image_id.in_(list(wanted)),
            m.Detection.plate_id.in_([p.id for p in plates.values()]))).all()
        key_of = {p.id: k for k, p in plates.items()}
        found: dict[str, dict] = {}
        for r in rows:
            name, cam_id = wanted[r.image_id]
            if r.camera_id == cam_id:
                found.setdefault(name, {})[key_of[r.plate_id]] = r
    out = {}
    for name, by_plate in found.items():
        if len(by_plate) != len(plates):
            continue  # some plate was never searched in this image
        out[name] = {}
        for k, r in by_plate.items():
            if r.n_corners > 0:
                ids = np.asarray(r.corner_ids, int)
                out[name][k] = PlateDetection(k, ids, np.asarray(r.corners_px, float).reshape(-1, 2),
                                              bundle.plates[k].corners_mm()[ids],
                                              [int(i) for i in r.marker_ids])
    return out


def image_decoder(dbm: Database, image_map: dict[str, int]):
    """``(name, load) -> pixels`` for :class:`chaincal.bundle.ImageSource` that reuses the pixels
    decoded at upload (:data:`.images.decoded_cache`, by SHA-256) instead of decoding again."""
    with dbm.read() as db:
        sha = dict(db.execute(select(m.Image.id, m.Image.sha256).where(
            m.Image.id.in_(list(image_map.values())))).all())

    def decoder(name: str, load) -> np.ndarray:
        return cached_pixels(sha.get(image_map.get(name)), load, name)

    return decoder


def cached_pixels(key: str | None, load, name: str) -> np.ndarray:
    """Pixels from the upload cache by SHA-256 ``key``, else decoded (and cached); an image that
    does not decode raises :class:`chaincal.errors.ImageError` naming ``name``."""

    pixels = decoded_cache.get(key) if key else None
    if pixels is None:
        pixels = decode_image(load(), name)
        if key:
            decoded_cache.put(key, pixels)
    return pixels


def store_run_detections(dbm: Database, session_id: int, bundle, found: dict, image_map: dict[str, int]) -> int:
    """Keep the detections a pipeline run made (every plate, every image) in the store.

    Parameters
    ----------
    session_id : the session that ran (its cameras and plates name the rows).
    bundle : the bundle that ran.
    found : image name -> {plate name -> PlateDetection} (the run's detection cache).
    image_map : image name -> image id.

    Returns
    -------
    Number of rows added.
    """

    cam_of = bundle.image_cameras()
    with dbm.read() as db:
        sess = load_session(db, session_id)
        cams = session_cameras(sess)
        plates = object_plates(sess.object)
    if set(plates) != set(bundle.plates):
        return 0
    rows = []
    for name, dets in found.items():
        key = cam_of.get(name)
        if key not in cams or name not in image_map:
            continue
        model = CameraSpec.model_validate(cams[key].spec).model_obj()
        for pk, plate in plates.items():
            rows.append(_row(image_map[name], plate.id, cams[key].id, dets.get(pk), model, name))
    added = 0
    with dbm.write() as db:
        have = set(db.execute(select(m.Detection.image_id, m.Detection.plate_id, m.Detection.camera_id).where(
            m.Detection.image_id.in_(list(image_map.values())))).all())
        for r in rows:
            if (r.image_id, r.plate_id, r.camera_id) not in have:
                db.add(r)
                have.add((r.image_id, r.plate_id, r.camera_id))
                added += 1
    return added


def detect_image(dbm: Database, img: m.Image, cam: m.Camera, camera_key: str,
                 plates: dict[str, m.Plate], expected: list[str]) -> s.ImageDetections:
    """Detections of the object's plates in one image (computed once, then read from the store).

    Parameters
    ----------
    img, cam : the image and the camera that took it.
    camera_key : the camera's name in the session.
    plates : the calibration object's plates by name.
    expected : plates the image is meant to show (reported as found or missing).
    """
    with dbm.read() as db:
        stored = {d.plate_id: d for d in db.scalars(select(m.Detection).where(
            m.Detection.image_id == img.id, m.Detection.camera_id == cam.id,
            m.Detection.plate_id.in_([p.id for p in plates.values()])))}
    specs = {k: PlateSpec.model_validate(p.spec) for k, p in plates.items()}
    todo = {k: specs[k] for k, p in plates.items() if p.id not in stored}
    if todo:
        pixels = decode(img.sha256, _load_blob(dbm, img.id))
        found = detect_plates(pixels, todo)
        model = CameraSpec.model_validate(cam.spec).model_obj()
        new_rows = [_row(img.id, plates[k].id, cam.id, found.get(k), model, f"image {img.id}")
                    for k in todo]
        with dbm.write() as db:
            have = {d.plate_id for d in db.scalars(select(m.Detection).where(
                m.Detection.image_id == img.id, m.Detection.camera_id == cam.id))}
            for row in new_rows:
                if row.plate_id not in have:
                    db.add(row)
        for row in new_rows:
            stored[row.plate_id] = row
    dets = []
    for k, p in plates.items():
        d = stored.get(p.id)
        if d is not None and d.n_corners > 0:
            dets.append(detection_out(d, k, specs[k]))
    ok = {d.plate for d in dets if d.pose_ok}
    return s.ImageDetections(image_id=img.id, camera=camera_key, expected=list(expected),
                             found=[k for k in expected if k in ok],
                             missing=[k for k in expected if k not in ok], detections=dets)
