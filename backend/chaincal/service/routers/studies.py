"""Studies (the paper's Section 3): groups of calibrations, their precision and their accuracy.

A study names groups (e.g. "Scene A", "Scene B"); a group holds results, or sessions standing for
their newest result, and may name a session whose evaluation block (reference point and shots)
tests it. ``GET /api/studies/{id}`` computes the ``chaincal-study/1`` document with
:func:`chaincal.studies.compute_study` (fast; kept in a small cache keyed by the resolved result
ids and the evaluation sessions' edit times), plus ``id``, ``description``, ``members`` (calibration
name -> session and result id) and ``pending`` (sessions without a result yet).
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np
from fastapi import APIRouter, Depends
from fastapi.responses import Response

from ... import studies as st
from .. import schemas as s
from ..db import Database
from ..errors import NotFound
from ..store import create_study, delete_study, list_studies, study_inputs
from .deps import DbDep

router = APIRouter(tags=["studies"])
ERR = {404: {"model": s.ErrorBody}, 409: {"model": s.ErrorBody}, 422: {"model": s.ErrorBody}}

_CACHE: OrderedDict = OrderedDict()
_LOCK = threading.Lock()


def _cache(key, make, items: int = 32):
    with _LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    v = make()
    with _LOCK:
        _CACHE[key] = v
        while len(_CACHE) > items:
            _CACHE.popitem(last=False)
    return v


def study_document(dbm: Database, study_id: int) -> dict:
    """The computed study of the store (``chaincal-study/1`` plus service fields)."""
    return _study(dbm, study_id)[1]


def _study(dbm: Database, study_id: int) -> tuple[tuple, dict]:
    inp = study_inputs(dbm, study_id)

    def compute() -> dict:
        groups = [st.StudyGroup(g["name"], [st.StudyCalibration(mem["name"], np.asarray(
            mem["result"]["H_ccs_rcs"], float), mem["result"]) for mem in g["members"]],
            g["evaluation_set"], meta={"evaluation_session_id": g["evaluation_session_id"]})
            for g in inp["groups"]]
        ev = {k: b for k, (_, b) in inp["evaluation_sets"].items()}
        doc = st.compute_study(groups, ev, name=inp["name"])
        doc.update(id=inp["id"], description=inp["description"],
                   created_at=inp["created_at"].isoformat() + "Z",
                   members={mem["name"]: {"group": g["name"], "session_id": mem["session_id"],
                                          "result_id": mem["result_id"]}
                            for g in inp["groups"] for mem in g["members"]},
                   pending=[{**p, "group": g["name"]} for g in inp["groups"] for p in g["pending"]],
                   evaluation_sessions={k: sid for k, (sid, _) in inp["evaluation_sets"].items()})
        return doc

    return inp["key"], _cache(("doc",) + inp["key"], compute)


@router.post("/studies", response_model=s.StudyCreated, status_code=201, responses=ERR,
             summary="Create a study: named groups of results or sessions, each with an optional "
                     "evaluation session")
def post_study(body: s.StudyCreate, dbm: DbDep) -> s.StudyCreated:
    sid = create_study(dbm, body)
    return s.StudyCreated(id=sid, url=f"/api/studies/{sid}")


@router.get("/studies", response_model=list[s.StudySummary], summary="List studies")
def get_studies(dbm: DbDep) -> list[s.StudySummary]:
    return list_studies(dbm)


@router.get("/studies/{study_id}", responses=ERR,
            summary="The computed chaincal-study/1 document (precision and accuracy tables, scatters)")
def get_study(study_id: int, dbm: DbDep) -> dict:
    return study_document(dbm, study_id)


@router.delete("/studies/{study_id}", status_code=204, responses=ERR, summary="Delete a study")
def remove_study(study_id: int, dbm: DbDep) -> Response:
    delete_study(dbm, study_id)
    return Response(status_code=204)


MEDIA = {"svg": "image/svg+xml", "png": "image/png", "pdf": "application/pdf"}


@router.get("/studies/{study_id}/plots/{plot}.{fmt}", responses=ERR,
            summary="Precision (deviation scatter) or accuracy (offset scatter) plot as SVG, PNG or PDF")
def study_plot(study_id: int, plot: str, fmt: str, dbm: DbDep) -> Response:
    if plot not in ("precision", "accuracy"):
        raise NotFound(f"no plot {plot!r}; use precision or accuracy", field="plot")
    if fmt not in MEDIA:
        raise NotFound(f"no plot format {fmt!r}; use svg, png or pdf", field="format")
    key, doc = _study(dbm, study_id)

    def render() -> bytes:
        fig = (st.plot_precision if plot == "precision" else st.plot_accuracy)(doc)
        return st.figure_bytes(fig, fmt)

    data = _cache(("plot", plot, fmt) + key, render)
    return Response(data, media_type=MEDIA[fmt], headers={"Cache-Control": "private, no-cache"})


@router.get("/studies/{study_id}/report.pdf", responses=ERR, summary="PDF report of the study")
def study_report(study_id: int, dbm: DbDep) -> Response:
    from ...report import study_report as make_report  # deferred: the report (matplotlib pages) loads on the first PDF; the service starts without it
    key, doc = _study(dbm, study_id)
    pdf = _cache(("report",) + key, lambda: make_report(doc, extra={"study id": study_id}))
    slug = "".join(ch if ch.isascii() and ch.isalnum() or ch in "-_" else "_" for ch in doc.get("name") or "study")[:80]
    return Response(pdf, media_type="application/pdf",
                    headers={"Content-Disposition": f'attachment; filename="{slug}_study_report.pdf"',
                             "Cache-Control": "private, no-cache"})
