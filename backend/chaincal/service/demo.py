"""``serve --demo``: fill an empty store with computed Scene A and Scene B sessions (two of each,
one robot: ``robot_seed``) and a study "Scene A vs Scene B" tested against the evaluation shots
of the first Scene A session."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

from sqlalchemy import func, select

from ..bundle import load_bundle
from ..errors import ChaincalError
from ..pipeline import run_pipeline
from ..simulate import simulate_scene
from . import models as m
from . import schemas as s
from .db import Database
from .jobs import WorkerPool, enqueue_run
from .store import create_study, import_bundle

log = logging.getLogger("chaincal.demo")

DEMO_SCENES = (("A", 1), ("A", 5), ("B", 2), ("B", 4))  # each passes every check at scale 0.25
DEMO_ROBOT_SEED = 7
#: the demo's one robot (every demo bundle is the same robot: DEMO_ROBOT_SEED)
DEMO_ROBOT_NAME = "AMR demo"


def _unfit(folder: Path) -> tuple[bool, str | None]:
    """Whether a simulated bundle computes, and why it is no demo (None when it is one).

    Small demo images (scale 0.25) with the renderer's sensor noise can hide a plate, or leave it
    a few corners, for some seeds: the demo takes a seed whose result passes every check, so
    the first sessions an operator opens show a clean calibration.
    """

    try:
        lb = load_bundle(folder)
        result = run_pipeline(lb.bundle, lb.images)
    except ChaincalError as e:
        return False, f"cannot be computed ({e})"
    bad = [c for c in result["checks"] if c["status"] != "pass"]
    return True, (f"check {bad[0]['id']} {bad[0]['status']}s: {bad[0]['message']}" if bad else None)


def _pick_bundle(root: Path, scene: str, first_seed: int, used: set, echo, sim: dict) -> tuple[int, Path]:
    """The first of 8 seeds from ``first_seed`` whose bundle passes every check (see ``_unfit``);
    failing that, the first one that computes, with its warnings."""

    spare = None
    for seed in range(first_seed, first_seed + 8):
        if (scene, seed) in used:
            continue
        out = root / f"scene-{scene.lower()}-seed{seed}"
        if not (out / "session.json").is_file():
            echo(f"demo: simulating Scene {scene} (seed {seed}, scale {sim['scale']}) into {out}")
            simulate_scene(scene, seed, out, **sim)
        computes, why = _unfit(out)
        if why is None:
            if spare is not None:
                shutil.rmtree(spare[1], ignore_errors=True)
            return seed, out
        echo(f"demo: Scene {scene} seed {seed} at scale {sim['scale']}: {why}; next seed")
        if computes and spare is None:
            spare = (seed, out)
        else:
            shutil.rmtree(out, ignore_errors=True)
    if spare is None:
        raise ChaincalError(f"demo: no seed from {first_seed} to {first_seed + 7} of Scene {scene} "
                            f"computes at scale {sim['scale']}")
    return spare


def fill_demo(dbm: Database, scale: float = 0.25, captures: int = 3, shots: int = 10,
              echo=print) -> list[int]:
    """Simulate Scene A and B into ``<data>/demo/``, import them and compute them.

    Does nothing when the store already holds a session. Returns the new session ids.
    """
    with dbm.read() as db:
        if db.scalar(select(func.count()).select_from(m.CalibrationSession)):
            return []
    root = dbm.settings.ensure_data_dir() / "demo"
    ids, scenes, used = [], [], set()
    for scene, first_seed in DEMO_SCENES:
        seed, out = _pick_bundle(root, scene, first_seed, used, echo,
                                 dict(scale=scale, captures=captures, shots=shots, robot_seed=DEMO_ROBOT_SEED))
        used.add((scene, seed))
        imported = import_bundle(dbm, load_bundle(out), robot_name=DEMO_ROBOT_NAME)
        scenes.append(scene)
        job, _ = enqueue_run(dbm, imported.session_id)
        echo(f"demo: Scene {scene} imported as session {imported.session_id}; job {job.id} queued")
        ids.append(imported.session_id)
    echo("demo: computing ...")
    WorkerPool(dbm, 0, name="demo").run_until_idle()
    with dbm.read() as db:
        for j in db.scalars(select(m.Job).where(m.Job.session_id.in_(ids))):
            echo(f"demo: job {j.id} (session {j.session_id}) {j.state}"
                 + (f": {j.error.get('message')}" if j.error else ""))
    try:
        _demo_study(dbm, ids, scenes, echo)
    except Exception as e:  # noqa: BLE001 - the demo sessions stay usable without the study
        echo(f"demo: study not created: {e}")
    return ids


def _demo_study(dbm: Database, ids: list[int], scenes: list[str], echo) -> None:
    groups = [s.StudyGroupIn(name=f"Scene {sc}", evaluation_session_id=ids[0] if shots_ok else None,
                             members=[s.StudyMemberIn(session_id=i) for i, x in zip(ids, scenes) if x == sc])
              for sc in ("A", "B") for shots_ok in [_has_shots(dbm, ids[0])]
              if any(x == sc for x in scenes)]
    sid = create_study(dbm, s.StudyCreate(name="Scene A vs Scene B", groups=groups))
    echo(f"demo: study {sid} 'Scene A vs Scene B' ({', '.join(f'{g.name}: {len(g.members)}' for g in groups)})")


def _has_shots(dbm: Database, session_id: int) -> bool:
    with dbm.read() as db:
        return bool(db.scalar(select(func.count()).select_from(m.ShotRow).join(
            m.EvaluationSet, m.ShotRow.evaluation_id == m.EvaluationSet.id).where(
            m.EvaluationSet.session_id == session_id)))
