"""A stored session as a ``chaincal-bundle/1`` document, and its completeness."""

from __future__ import annotations

import json
from typing import Any


from ...bundle import (FORMAT, Bundle, parse_session)
from ...errors import BundleError
from .. import models as m
from .. import schemas as s
from ..errors import Conflict
from .common import latest_by_name, same_camera



# ------------------------------------------------------------------------------------------
# Session -> bundle document
# ------------------------------------------------------------------------------------------
def assemble_bundle(sess: m.CalibrationSession) -> tuple[dict, dict[str, int], list[s.MissingItem]]:
    """Build the ``chaincal-bundle/1`` document of a session.

    Returns
    -------
    doc : the session.json document (not yet validated).
    image_map : bundle file name -> image id.
    problems : what is missing or inconsistent (empty when the session can run).
    """
    obj = sess.object
    problems: list[s.MissingItem] = []

    def miss(field: str, message: str):
        problems.append(s.MissingItem(field=field, message=message))

    cams: dict[str, dict] = {}
    for c in obj.cameras:
        cams[c.key] = dict(c.camera.spec)
    for c in sess.cameras:
        spec = dict(c.camera.spec)
        if c.key in cams and not same_camera(cams[c.key], spec):
            miss(f"cameras.{c.key}", f"camera {c.key!r} of the session differs from the calibration "
                                     "object's camera of that name; rename one of them")
        cams.setdefault(c.key, spec)
    image_map: dict[str, int] = {}

    def use_image(name: str, image_id: int, field: str):
        if name in image_map and image_map[name] != image_id:
            miss(field, f"file name {name!r} is used for two different images")
        image_map[name] = image_id

    doc: dict[str, Any] = {"format": FORMAT}
    if sess.name is not None:
        doc["name"] = sess.name
    doc["units"] = {"length": "mm", "angle": "deg"}
    doc["cameras"] = cams
    doc["plates"] = {p.key: dict(p.plate.spec) for p in obj.plates}
    doc["reference_plate"] = obj.reference_plate
    if obj.nest_source == "stereo":
        doc["nest_stereo"] = {
            "camera": obj.stereo_camera, "reflector_offset_mm": obj.stereo_offset_mm,
            "images": [{"image": si.filename, "nests_px": dict(si.nests_px),
                        **({"camera": si.camera_key} if si.camera_key else {})}
                       for si in obj.stereo_images]}
        for k, si in enumerate(obj.stereo_images):
            use_image(si.filename, si.image_id, f"nest_stereo.images[{k}].image")
    else:
        doc["nests_in_reference_plate"] = {n.name: [n.x_mm, n.y_mm, n.z_mm] for n in obj.nests}
    doc["chain"] = [{"image": c.filename, "camera": c.camera_key, "plates": [c.plate_from, c.plate_to]}
                    for c in obj.chain]
    for k, c in enumerate(obj.chain):
        use_image(c.filename, c.image_id, f"chain[{k}].image")
    doc["tracker"] = {"nests": latest_by_name(obj.readings, "nest")}
    robot: dict[str, Any] = {"reflector_rcs": list(sess.robot.reflector_rcs)}
    if sess.robot.name is not None:
        robot["name"] = sess.robot.name
    for key in ("floor_tilt_sigma_deg", "imu_tilt_sigma_deg"):
        if getattr(sess.robot, key) is not None:
            robot[key] = getattr(sess.robot, key)
    doc["robot"] = robot
    doc["captures"] = [{"image": c.filename, "camera": c.camera_key, "plate": c.plate_key,
                        "robot_pose": dict(c.robot_pose)} for c in sess.captures]
    for k, c in enumerate(sess.captures):
        use_image(c.filename, c.image_id, f"captures[{k}].image")
    ev = sess.evaluation
    if ev is not None:
        shots = []
        for k, sh in enumerate(ev.shots):
            d: dict[str, Any] = {"point_px": list(sh.point_px), "robot_pose": dict(sh.robot_pose)}
            if sh.image_id is not None:
                d["image"] = sh.filename
                use_image(sh.filename, sh.image_id, f"evaluation.shots[{k}].image")
            if sh.camera_key is not None:
                d["camera"] = sh.camera_key
            shots.append(d)
        if ev.reference_point_tcs is None:
            if shots:
                miss("evaluation.reference_point_tcs", "evaluation shots need the tracker reading of "
                     "the reference point (PUT /api/sessions/{id}/evaluation)")
        else:
            doc["evaluation"] = {"reference_point_tcs": list(ev.reference_point_tcs), "shots": shots}
    heading = [{"reflector_tcs": r.mm, "imu_yaw_deg": r.imu_yaw_deg}
               for r in sess.readings if r.role == "heading"]
    if heading:
        doc["heading_alignment"] = {"readings": heading}
    settings = imported_settings(sess)
    if settings is not None:
        doc["settings"] = settings
    measured = imported_settings(sess, "plate_scale")  # measured print scales (docs/adjustment.md)
    if measured is not None:
        doc["plate_scale"] = measured
    _completeness(doc, obj, problems)
    return doc, image_map, problems


def imported_settings(sess: m.CalibrationSession, key: str = "settings") -> dict | None:
    """The ``settings`` block (robot size, minimum plate corners, solution, plate_scale) of an
    imported session.json (or its block ``key``, e.g. the measured ``plate_scale``), kept through
    edits and revisions; None without one."""

    raw = sess.imported_session_json
    if not raw:
        return None
    try:
        st = json.loads(raw).get(key)
    except (ValueError, AttributeError):
        return None
    return st if isinstance(st, dict) else None


def _completeness(doc: dict, obj: m.CalibrationObject, problems: list[s.MissingItem]) -> None:
    def miss(field: str, message: str):
        problems.append(s.MissingItem(field=field, message=message))

    ref = doc["reference_plate"]
    cams = doc["cameras"]
    if obj.nest_source == "stereo":
        st = doc["nest_stereo"]
        if len(st["images"]) < 2:
            miss("nest_stereo.images", f"nest stereo needs at least 2 images of {ref} with the nests' "
                                       f"pixel centres; {len(st['images'])} given")
        if st["camera"] not in cams:
            miss("nest_stereo.camera", f"camera {st['camera']!r} is not defined")
        nest_names = list(dict.fromkeys(n for im in st["images"] for n in im["nests_px"]))
    else:
        nests = doc["nests_in_reference_plate"]
        if not nests:
            miss("nests_in_reference_plate", f"give the nest centres in {ref} (PUT "
                 "/api/sessions/{id}/nests) or measure them by stereo (PUT /api/sessions/{id}/nest-stereo)")
        elif len(nests) < 3:
            miss("nests_in_reference_plate", f"at least 3 nests are needed; {len(nests)} given")
        nest_names = list(nests)
    tracker = doc["tracker"]["nests"]
    for n in nest_names:
        if n not in tracker:
            miss(f"tracker.nests.{n}", f"no tracker reading of nest {n!r} (POST "
                 "/api/sessions/{id}/tracker/nests)")
    if not nest_names and len(tracker) < 3:
        miss("tracker.nests", f"at least 3 nest readings are needed; {len(tracker)} given")
    for k, c in enumerate(doc["chain"]):
        if c["camera"] not in cams:
            miss(f"chain[{k}].camera", f"camera {c['camera']!r} is not defined")
    if not doc["captures"]:
        miss("captures", "no robot capture yet (POST /api/sessions/{id}/captures)")
    # the chain must connect the reference plate to each captured plate
    graph: dict[str, set[str]] = {}
    for c in doc["chain"]:
        a, b = c["plates"]
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set()).add(a)
    reach, todo = {ref}, [ref]
    while todo:
        for nb in graph.get(todo.pop(), ()):
            if nb not in reach:
                reach.add(nb)
                todo.append(nb)
    for k, c in enumerate(doc["captures"]):
        if c["camera"] not in cams:
            miss(f"captures[{k}].camera", f"camera {c['camera']!r} is not defined")
        if c["plate"] not in reach:
            miss("chain", f"no chain of images connects {ref} to the captured plate {c['plate']} "
                          "(POST /api/sessions/{id}/chain)")
            break
    poses = [p["robot_pose"] for p in doc["captures"]]
    poses += [sh["robot_pose"] for sh in (doc.get("evaluation") or {}).get("shots", [])]
    if any("imu_yaw_deg" in p for p in poses):
        n = len((doc.get("heading_alignment") or {}).get("readings", []))
        if n < 3:
            miss("heading_alignment.readings", f"poses with imu_yaw_deg need at least 3 heading "
                 f"readings taken while the robot turns on the spot; {n} given")


def bundle_of(sess: m.CalibrationSession) -> tuple[Bundle, bytes, dict[str, int]]:
    """The validated bundle of a complete session, its session.json bytes and image map.

    Raises
    ------
    Conflict
        The session is incomplete (409); ``missing`` lists what is needed.
    """
    doc, image_map, problems = assemble_bundle(sess)
    if not problems:
        try:
            bundle = parse_session(doc)
        except BundleError as e:
            problems.append(s.MissingItem(field=e.field or "session", message=e.message))
    if problems:
        raise Conflict(f"session {sess.id} is not complete: " + "; ".join(
            f"{p.field}: {p.message}" for p in problems[:3]) + ("; ..." if len(problems) > 3 else ""),
            field="session_id", missing=[p.model_dump() for p in problems])
    raw = (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode()
    return bundle, raw, image_map


def completeness(sess: m.CalibrationSession) -> s.Completeness:
    doc, _, problems = assemble_bundle(sess)
    if not problems:
        try:
            parse_session(doc)
        except BundleError as e:
            problems.append(s.MissingItem(field=e.field or "session", message=e.message))
    return s.Completeness(complete=not problems, missing=problems)
