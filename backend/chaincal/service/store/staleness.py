"""Whether a stored result was computed from the session's current inputs, and what changed.

A result stores :func:`inputs_digest` of the session it was computed from (the validated
``chaincal-bundle/1`` document and the SHA-256 of every image by its name). The session's inputs
now give another digest after any edit that matters to the calibration (a pose, a nest reading,
a chain image, a camera, the lever arm ...); :func:`result_changes` then names the changes by
comparing the job's snapshot of the session with the session now.
"""

from __future__ import annotations

import json
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from ...bundle import parse_session
from ...errors import ChaincalError
from .. import models as m
from .assemble import assemble_bundle
from .common import fingerprint


def inputs_digest(session: dict, images: dict[str, str]) -> str:
    """SHA-256 (hex, 64) of a session document and its images.

    Parameters
    ----------
    session : the validated bundle as ``Bundle.model_dump(mode="json")`` (so an imported
        session.json and the same session assembled from the store give the same digest).
    images : SHA-256 of each image by its file name in the bundle.
    """
    return fingerprint({"session": session, "images": dict(sorted(images.items()))})


def normalised(doc: dict | str | bytes) -> dict:
    """A session document as the validated bundle's JSON dump (the document as it is when it is
    not a valid bundle, e.g. a session made incomplete by a removal)."""
    try:
        return parse_session(doc).model_dump(mode="json")
    except ChaincalError:
        return json.loads(doc) if isinstance(doc, (str, bytes)) else doc


def current_inputs(db: Session, sess: m.CalibrationSession) -> tuple[dict, dict[str, str]]:
    """(normalised session document, image SHA-256 by name) of a session now."""
    doc, image_map, _ = assemble_bundle(sess)
    shas = dict(db.execute(select(m.Image.id, m.Image.sha256).where(m.Image.id.in_(set(image_map.values())))).all()) \
        if image_map else {}
    return normalised(doc), {name: shas.get(i, "") for name, i in image_map.items()}


def _label(item: Any, k: int) -> str:
    if isinstance(item, dict) and isinstance(item.get("image"), str):
        return f"{k + 1} ({item['image']})"
    return str(k + 1)


def _list_changes(name: str, before: list, after: list) -> list[str]:
    """Changes of a list of inputs (captures, chain images, shots), by position."""
    out: list[str] = []
    if len(before) != len(after):
        out.append(f"{name}: {len(before)} then, {len(after)} now")
    for k, (a, b) in enumerate(zip(before, after)):
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            keys = sorted(x for x in set(a) | set(b) if a.get(x) != b.get(x))
            out.append(f"{name} {_label(b, k)}: {', '.join(keys)} changed")
        else:
            out.append(f"{name} {_label(b, k)} changed")
    return out


def input_changes(before: dict, after: dict, before_images: dict[str, str],
                  after_images: dict[str, str]) -> list[str]:
    """The differences of two session documents and their images, in words (empty when equal)."""
    out: list[str] = []
    for key in sorted(set(before) | set(after)):
        a, b = before.get(key), after.get(key)
        if a == b or key == "name":
            continue
        if isinstance(a, list) and isinstance(b, list):
            out += _list_changes(key, a, b)
        elif isinstance(a, dict) and isinstance(b, dict):
            if key == "evaluation" and isinstance(a.get("shots"), list) and isinstance(b.get("shots"), list):
                out += _list_changes("evaluation shots", a["shots"], b["shots"])
                if a.get("reference_point_tcs") != b.get("reference_point_tcs"):
                    out.append("evaluation reference point changed")
                continue
            subs = sorted(x for x in set(a) | set(b) if a.get(x) != b.get(x))
            out.append(f"{key}: {', '.join(f'{key}.{x}' for x in subs)} changed")
        else:
            out.append(f"{key} changed")
    for name in sorted(set(before_images) & set(after_images)):
        if before_images[name] != after_images[name]:
            out.append(f"image {name} replaced")
    return out


def result_changes(db: Session, sess: m.CalibrationSession, res: m.Result) -> list[str]:
    """What changed in the session's inputs since ``res`` was computed (empty: the same inputs).

    Results stored before digests were kept, or whose job (the snapshot of their inputs) is gone,
    compare by what is left: the digest alone, else nothing (treated as current).
    """
    now, now_images = current_inputs(db, sess)
    if res.inputs_digest is not None and res.inputs_digest == inputs_digest(now, now_images):
        return []
    job = db.get(m.Job, res.job_id) if res.job_id is not None else None
    if job is None:
        return ["the inputs changed since the run"] if res.inputs_digest is not None else []
    before = normalised(job.session_json)
    before_images = {k: v for k, v in ((res.inputs or {}).get("images") or {}).items() if isinstance(v, str)}
    changes = input_changes(before, now, before_images, now_images)
    if not changes and res.inputs_digest is not None:
        changes = ["the inputs changed since the run"]
    return changes
