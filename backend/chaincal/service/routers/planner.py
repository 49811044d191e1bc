"""Chain-design planner over HTTP: ``POST /api/plan`` (docs/adjustment.md, planner).

The body is a design of :func:`chaincal.planner.plan` (see docs/adjustment.md, "Planner"): a base
design and up to four ``candidates`` (overrides of the base) compared side by side. The answer
is the planner's output: per candidate the predicted sigma of H_ccs_rcs (covariance propagation
of the joint adjustment; rotation deg and translation mm per CCS axis) and its budget, optionally
a Monte Carlo spread, plus the comparison table and the recommendation text.

The planner takes a few seconds per candidate; it runs in a worker thread (at most
``MAX_CONCURRENT`` plans at a time, others wait) so the event loop stays free. Monte Carlo is
bounded in the API: at most ``MAX_MC_PER_CANDIDATE`` runs per candidate and ``MAX_MC_TOTAL`` in
all; beyond, 422 names the field. The per-run error lists of the Monte Carlo are left out.
"""

from __future__ import annotations

import threading
from typing import Any, Literal

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from ... import planner as core
from .. import schemas as s
from ..errors import Invalid

router = APIRouter(tags=["planner"])
ERR = {422: {"model": s.ErrorBody}}

MAX_CANDIDATES = 4
MAX_MC_PER_CANDIDATE = 50
MAX_MC_TOTAL = 100
MAX_CONCURRENT = 2
_SLOTS = threading.BoundedSemaphore(MAX_CONCURRENT)


class PlanDesignIn(BaseModel):
    """One design (or, inside ``candidates``, the overrides of the base design). Every field is
    optional; omitted ones take the planner's defaults (Scene A, 2 images per link, 3 captures,
    scale 1, corner sigma 0.1 px, heading sigma 0.01 deg, seed 0, no Monte Carlo)."""

    model_config = ConfigDict(extra="forbid")

    name: str | None = Field(None, min_length=1, max_length=120, description="Shown in the comparison")
    scene: Literal["A", "B"] | None = Field(None, description="The paper's layout: A (short chain) or B")
    n_intermediate: int | None = Field(None, ge=0, le=4, description="Custom straight chain: intermediate plates")
    span_mm: float | None = Field(None, ge=100, le=10000, description="Custom chain: reference to observed plate [mm]")
    images_per_link: int | None = Field(None, ge=1, le=6)
    captures: int | None = Field(None, ge=1, le=12, description="Robot captures")
    capture_spread_mm: float | None = Field(None, ge=0, le=2000)
    capture_spread_deg: float | None = Field(None, ge=0, le=90)
    robot_distance_mm: float | None = Field(None, ge=300, le=5000)
    scale: float | None = Field(None, ge=0.05, le=1.0, description="Image scale of both cameras")
    corner_sigma_px: float | None = Field(None, gt=0, le=10)
    heading_sigma_deg: float | None = Field(None, gt=0, le=10)
    seed: int | None = Field(None, ge=0, le=2**31 - 1)
    monte_carlo: int | None = Field(None, ge=0, le=MAX_MC_PER_CANDIDATE,
                                    description=f"Monte Carlo runs (at most {MAX_MC_PER_CANDIDATE})")


class PlanIn(PlanDesignIn):
    """A base design and the candidates compared (without candidates: the base design, twice
    the captures, two more images per link, and both)."""

    candidates: list[PlanDesignIn] | None = Field(None, min_length=1, max_length=MAX_CANDIDATES)


class PlanSigmas(BaseModel):
    rotation_deg: list[float]
    translation_mm: list[float]


class PlanPredicted(BaseModel):
    sigmas: PlanSigmas = Field(description="sigma of H_ccs_rcs per CCS axis")
    sigmas_rcs_ccs: PlanSigmas = Field(description="sigma of H_rcs_ccs per RCS axis")
    budget: dict[str, Any] = Field(description="groups[]: group, kind, H_ccs_rcs/H_rcs_ccs sigma and variance_fraction per axis")
    covariance: dict[str, Any]


class PlanCandidateOut(BaseModel):
    name: str
    design: dict[str, Any]
    n_links: int
    predicted: PlanPredicted
    sigma_translation_mm: float = Field(description="root sum of squares of the per-axis translation sigmas")
    sigma_rotation_deg: float
    dominant_group: str | None
    monte_carlo: dict[str, Any] | None
    mc_sigma_translation_mm: float | None = None
    mc_sigma_rotation_deg: float | None = None
    mc_sequential_translation_mm: float | None = None
    seconds: float


class PlanOut(BaseModel):
    axes: list[str]
    candidates: list[PlanCandidateOut]
    table: str
    recommendation: str


def _design(body: PlanIn) -> dict:
    d = body.model_dump(exclude_none=True, exclude={"candidates"})
    if body.candidates:
        d["candidates"] = [c.model_dump(exclude_none=True) for c in body.candidates]
    base_mc = d.get("monte_carlo", 0)
    per = [c.get("monte_carlo", base_mc) for c in d["candidates"]] if body.candidates else [base_mc] * 4
    if sum(per) > MAX_MC_TOTAL:
        field = "candidates.monte_carlo" if body.candidates else "monte_carlo"
        raise Invalid(f"at most {MAX_MC_TOTAL} Monte Carlo runs in all candidates together "
                      f"(asked {sum(per)}); lower monte_carlo", field=field, limit=MAX_MC_TOTAL)
    return d


def _slim(out: dict) -> dict:
    for c in out["candidates"]:
        mc = c.get("monte_carlo")
        if mc:
            c["monte_carlo"] = {k: v for k, v in mc.items() if not k.startswith("errors_")}
    return out


def _run(design: dict) -> dict:
    with _SLOTS:
        try:
            return _slim(core.plan(design))
        except RuntimeError as e:  # the simulator cannot lay the design out (e.g. plates too close)
            msg, fld = core.layout_refusal(design, e)
            raise Invalid(msg, field=fld) from None


@router.post("/plan", response_model=PlanOut, responses=ERR,
             summary="Predict sigma of H_ccs_rcs and its budget for candidate chain designs "
                     "(covariance propagation, optional Monte Carlo) and recommend one")
async def post_plan(body: PlanIn) -> dict:
    design = _design(body)
    return await run_in_threadpool(_run, design)
