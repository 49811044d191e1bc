"""Step-by-step inputs that answer with detections: chain images, stereo images, captures.

Each validates in a read transaction, detects outside any transaction (slow for
full-resolution images), then writes in one short transaction.
"""

from __future__ import annotations

from . import models as m
from . import schemas as s
from . import store
from .db import Database
from .detect import detect_image


def add_chain_link(dbm: Database, session_id: int, body: s.ChainLinkIn) -> s.ChainLinkOut:
    """Add a chain image to the session's object (or replace one, see ``ChainLinkIn.replaces``);
    the answer lists the plates found."""
    img, cam, plates = store.prepare_chain_link(dbm, session_id, body)
    det = detect_image(dbm, img, cam, body.camera, plates, list(body.plates))
    row_id = store.add_chain_link(dbm, session_id, body)
    with dbm.read() as db:
        link = db.get(m.ChainLink, row_id)
        return s.ChainLinkOut(id=link.id, index=link.position, image_id=link.image_id, filename=link.filename, camera=link.camera_key,
                              plates=(link.plate_from, link.plate_to), detection=det)


def add_stereo_image(dbm: Database, session_id: int, body: s.StereoImageIn) -> s.StereoImageOut:
    """Append a nest-stereo image; the answer shows whether the reference plate was found."""
    img, cam, plates, key = store.prepare_stereo_image(dbm, session_id, body)
    with dbm.read() as db:
        ref = store.load_session(db, session_id).object.reference_plate
    det = detect_image(dbm, img, cam, key, plates, [ref])
    row_id = store.add_stereo_image(dbm, session_id, body)
    with dbm.read() as db:
        si = db.get(m.StereoImage, row_id)
        return s.StereoImageOut(id=si.id, index=si.position, image_id=si.image_id, filename=si.filename, camera=si.camera_key,
                                nests_px={k: tuple(v) for k, v in si.nests_px.items()}, detection=det)


def add_capture(dbm: Database, session_id: int, body: s.CaptureIn) -> s.CaptureOut:
    """Append a robot capture with its pose; the answer shows whether the plate was found."""
    img, cam, plates = store.prepare_capture(dbm, session_id, body)
    det = detect_image(dbm, img, cam, body.camera, plates, [body.plate])
    row_id = store.add_capture(dbm, session_id, body)
    with dbm.read() as db:
        c = db.get(m.CaptureRow, row_id)
        return s.CaptureOut(id=c.id, index=c.position, image_id=c.image_id, filename=c.filename, camera=c.camera_key,
                            plate=c.plate_key, robot_pose=c.robot_pose, detection=det)
