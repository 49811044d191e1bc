"""The sessions list from the store's summaries: the same rows and figures as a load of every
session, filters and paging in SQL, and a number of SQL statements per page that does not grow
with the number of sessions (SQLite, or PostgreSQL with ``CHAINCAL_TEST_STORE=postgres``).

The store holds computed sessions (one run twice), a finalised one with a computed revision and
a ready revision of that, ready, draft, queued, running and failed sessions of two robots.
"""

from __future__ import annotations

import contextlib
import json
import time

import pytest
from sqlalchemy import event
from support.service import simulated, store_settings, zip_folder

from chaincal.service import jobs, presenters, store
from chaincal.service import schemas as s
from chaincal.service.db import Database, migrate

pytestmark = pytest.mark.timeout(600)


def reference_list(db, *, robot_id=None, robot=None, state=None, created_after=None,
                   created_before=None, limit=200, offset=0) -> list[dict]:
    """The list as it was computed before the summaries: every session loaded and summarised
    one by one, ``state`` and ``offset`` applied in Python."""
    from sqlalchemy import select

    from chaincal.service import models as m
    from chaincal.service.store import load_session

    q = select(m.CalibrationSession.id).order_by(m.CalibrationSession.id.desc())
    if robot_id is not None:
        q = q.where(m.CalibrationSession.robot_id == robot_id)
    if robot:
        q = q.join(m.Robot).where(m.Robot.name.contains(robot, autoescape=True))
    if created_after:
        q = q.where(m.CalibrationSession.created_at >= created_after)
    if created_before:
        q = q.where(m.CalibrationSession.created_at <= created_before)
    out, skipped = [], 0
    for sid in db.scalars(q).all():
        summary = presenters.session_summary(db, load_session(db, sid))
        if state is not None and summary.state != state:
            continue
        if skipped < offset:
            skipped += 1
            continue
        out.append(summary.model_dump())
        if len(out) >= limit:
            break
    return out


class Fleet:
    """A store with sessions in every state (built once per module)."""

    def __init__(self, data):
        self.settings = store_settings(data, sqlite_synchronous="OFF")
        migrate(self.settings)
        self.dbm = Database(self.settings)
        self.folder = simulated("A", 1, 0.25, 3, 4)
        self.zipped = zip_folder(self.folder)
        self.pool = jobs.WorkerPool(self.dbm, 0, name="listing")
        self.ids: dict[str, int] = {}

    def imported(self) -> int:
        return store.import_bundle(self.dbm, store.read_bundle_zip(self.zipped, self.settings)).session_id

    def run(self, sid: int) -> None:
        jobs.enqueue_run(self.dbm, sid)
        self.pool.run_until_idle()

    def build(self) -> "Fleet":
        ids = self.ids
        ids["computed"] = self.imported()
        self.run(ids["computed"])
        ids["twice"] = self.imported()
        self.run(ids["twice"])
        self.run(ids["twice"])
        ids["finalised"] = self.imported()
        self.run(ids["finalised"])
        store.finalise_session(self.dbm, ids["finalised"], s.FinaliseIn(note="accepted"))
        ids["revised"] = store.revise_session(self.dbm, ids["finalised"])
        self.run(ids["revised"])
        ids["revised_ready"] = store.revise_session(self.dbm, ids["revised"])
        ids["ready"] = self.imported()
        doc = json.loads((self.folder / "session.json").read_text())
        ids["draft"] = store.create_session(self.dbm, s.SessionCreate.model_validate({
            "name": "draft of another robot", "robot": {"name": "other robot", "reflector_rcs": [0, 0, 90]},
            "cameras": doc["cameras"], "plates": doc["plates"], "reference_plate": doc["reference_plate"]}))
        # a job that stopped its worker: claimable again after its lease, then given up
        quick = Database(store_settings(self.settings.data_dir, job_lease_seconds=0.05, job_max_attempts=1))
        try:
            ids["failed"] = self.imported()
            jobs.enqueue_run(self.dbm, ids["failed"])
            assert jobs.claim(quick, "gone:1:x:0") is not None
            time.sleep(0.2)
            assert jobs.claim(quick, "gone:1:x:0") is None
        finally:
            quick.dispose()
        ids["running"] = self.imported()
        jobs.enqueue_run(self.dbm, ids["running"])
        assert jobs.claim(self.dbm, "elsewhere:1:x:0") is not None
        ids["queued"] = self.imported()
        jobs.enqueue_run(self.dbm, ids["queued"])
        return self


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    f = Fleet(tmp_path_factory.mktemp("listing") / "data").build()
    yield f
    f.dbm.dispose()


def listed(dbm, **kw) -> list[dict]:
    with dbm.read() as db:
        return [r.model_dump() for r in presenters.list_sessions(db, **kw)]


def reference(dbm, **kw) -> list[dict]:
    with dbm.read() as db:
        return reference_list(db, **kw)


def test_every_state_is_in_the_store(fleet):
    rows = {r["id"]: r for r in listed(fleet.dbm)}
    want = {"computed": "computed", "twice": "computed", "finalised": "finalised", "revised": "computed",
            "revised_ready": "ready", "ready": "ready", "draft": "draft", "failed": "failed",
            "running": "running", "queued": "queued"}
    assert {k: rows[sid]["state"] for k, sid in fleet.ids.items()} == want
    assert rows[fleet.ids["revised"]]["revision"] == 2 and rows[fleet.ids["revised_ready"]]["revision"] == 3
    assert rows[fleet.ids["twice"]]["figures"]["result_id"] == rows[fleet.ids["twice"]]["latest_result_id"]


def filter_cases(fleet) -> list[dict]:
    rows = reference(fleet.dbm)
    robot_id = next(r for r in rows if r["id"] == fleet.ids["draft"])["robot"]["id"]
    times = sorted(r["created_at"] for r in rows)
    cases: list[dict] = [{}, {"robot_id": robot_id}, {"robot": "other"}, {"robot": "%"},
                         {"created_after": times[3]}, {"created_before": times[4]},
                         {"created_after": times[2], "created_before": times[6], "state": "computed"}]
    cases += [{"state": st} for st in ("draft", "ready", "queued", "running", "computed", "failed",
                                       "finalised")]
    cases += [{"limit": lim, "offset": off} for lim in (1, 3) for off in (0, 2, 5, 9, 30)]
    cases += [{"state": "computed", "limit": 1, "offset": 1}, {"state": "ready", "offset": 1}]
    return cases


def test_list_is_the_same_as_loading_every_session(fleet):
    for kw in filter_cases(fleet):
        assert listed(fleet.dbm, **kw) == reference(fleet.dbm, **kw), kw


def test_keyset_pages_are_the_offset_pages(fleet):
    robot_id = next(r for r in listed(fleet.dbm) if r["id"] == fleet.ids["finalised"])["robot"]["id"]
    for kw in ({}, {"state": "computed"}, {"robot_id": robot_id}):
        everything = listed(fleet.dbm, **kw)
        pages, before = [], None
        while True:
            page = listed(fleet.dbm, limit=3, before_id=before, **kw)
            if not page:
                break
            pages += page
            before = page[-1]["id"]
        assert pages == everything and len(everything) >= 3, kw
        assert listed(fleet.dbm, limit=3, offset=1, before_id=everything[1]["id"], **kw) == everything[3:6]


def test_edits_keep_the_state(fleet):
    sid = fleet.imported()
    assert listed(fleet.dbm, limit=1)[0]["state"] == "ready"
    for _ in range(3):
        store.delete_capture(fleet.dbm, sid, 0)
    assert listed(fleet.dbm, limit=1) == reference(fleet.dbm, limit=1)
    assert listed(fleet.dbm, limit=1)[0]["state"] == "draft"
    # an edit of the calibration object through one session reaches every session using it
    ready = next(r for r in listed(fleet.dbm) if r["id"] == fleet.ids["ready"])
    assert ready["state"] == "ready"
    other = store.create_session(fleet.dbm, s.SessionCreate(name="same object", robot_id=ready["robot"]["id"],
                                                            object_id=ready["object_id"]))
    store.delete_chain_link(fleet.dbm, other, 0)
    assert listed(fleet.dbm) == reference(fleet.dbm)
    assert {r["id"]: r["state"] for r in listed(fleet.dbm, robot_id=ready["robot"]["id"])} == {
        fleet.ids["ready"]: "draft", other: "draft"}


def test_an_upgraded_store_fills_its_summaries(fleet):
    """Down to the revision before the summaries and up again: the list is the same."""
    from chaincal.service.db import downgrade

    before = listed(fleet.dbm)
    fleet.dbm.dispose()
    downgrade(fleet.settings, "0006_guidance_target")
    migrate(fleet.settings)
    with fleet.dbm.read() as db:
        from sqlalchemy import text

        assert db.execute(text("SELECT COUNT(*) FROM results WHERE figures IS NULL")).scalar() == 0
        assert db.execute(text("SELECT COUNT(*) FROM calibration_sessions WHERE inputs_complete IS NULL")
                          ).scalar() == 0
    assert listed(fleet.dbm) == before == reference(fleet.dbm)


@contextlib.contextmanager
def statements(dbm):
    """The SQL statements the engine of ``dbm`` executes inside the block."""
    seen: list[str] = []

    def on(_conn, _cursor, statement, *_args):
        seen.append(statement)

    event.listen(dbm.engine, "before_cursor_execute", on)
    try:
        yield seen
    finally:
        event.remove(dbm.engine, "before_cursor_execute", on)


def statement_counts(fleet) -> dict[str, int]:
    top = listed(fleet.dbm, limit=1)[0]["id"]
    cases = [{}, {"limit": 3}, {"limit": 3, "offset": 6}, {"state": "computed"}, {"state": "ready"},
             {"robot": "other"}, {"before_id": top - 2, "limit": 2}, {"robot_id": 1, "state": "finalised"}]
    out = {}
    for kw in cases:
        with statements(fleet.dbm) as seen:
            listed(fleet.dbm, **kw)
        out[json.dumps({k: "top - 2" if k == "before_id" else v for k, v in kw.items()})] = len(seen)
    return out


def grow(fleet, n: int) -> None:
    """``n`` more sessions: revisions of a computed one, every other one given its result."""
    from chaincal.service import models as m

    with fleet.dbm.read() as db:
        res = db.get(m.Result, listed(fleet.dbm, state="computed", limit=1)[0]["latest_result_id"])
        doc = json.loads(res.document)
        sha = res.session_sha256
    for k in range(n):
        sid = store.revise_session(fleet.dbm, fleet.ids["computed"])
        if k % 2:
            with fleet.dbm.write() as db:
                store.add_result(db, sid, doc, session_sha256=sha)
        if k % 6 == 1:
            store.finalise_session(fleet.dbm, sid, s.FinaliseIn())


def test_statements_per_page_do_not_grow_with_the_sessions(fleet):
    with fleet.dbm.read() as db:
        n0 = presenters.count(db, presenters.m.CalibrationSession)
    before = statement_counts(fleet)
    # one SELECT per page (and SQLite's BEGIN)
    assert set(before.values()) == {2 if fleet.dbm.is_sqlite else 1}, before
    grow(fleet, 40)
    with fleet.dbm.read() as db:
        assert presenters.count(db, presenters.m.CalibrationSession) == n0 + 40
    assert statement_counts(fleet) == before
    for kw in ({}, {"state": "computed"}, {"state": "finalised"}, {"limit": 5, "offset": 30}):
        assert listed(fleet.dbm, **kw) == reference(fleet.dbm, **kw), kw


def test_a_study_reads_its_members_in_a_fixed_number_of_statements(fleet):
    """A study of 2 or of 16 sessions with results: the same statements, and the members' H_ccs_rcs
    and inputs are their newest results'."""
    from chaincal.service.routers.studies import study_document
    from chaincal.service import models as m

    computed = [r["id"] for r in listed(fleet.dbm) if r["latest_result_id"] is not None]
    assert len(computed) >= 16
    counts, docs = [], []
    for members in (computed[:2], computed[:16]):
        sid = store.create_study(fleet.dbm, s.StudyCreate.model_validate({"name": f"{len(members)}", "groups": [
            {"name": "a", "members": [{"session_id": i} for i in members[::2]]},
            {"name": "b", "members": [{"session_id": i} for i in members[1::2]]}]}))
        with statements(fleet.dbm) as seen:
            store.study_inputs(fleet.dbm, sid)
        counts.append(len(seen))
        docs.append(study_document(fleet.dbm, sid))
    assert counts[0] == counts[1], counts
    groups = {g["name"]: g for g in docs[1]["groups"]}
    with fleet.dbm.read() as db:
        for name, mem in docs[1]["members"].items():
            assert mem["result_id"] == store.latest_result_id(db, mem["session_id"])
            full = json.loads(db.get(m.Result, mem["result_id"]).document)
            g = groups[mem["group"]]
            assert g["inputs"][name] == full["inputs"] and g["H_ccs_rcs"][name] == full["H_ccs_rcs"]


def test_export_all_reads_sessions_in_chunks(fleet, tmp_path):
    """Apart from the image blobs (read one at a time as each zip is written), export-all reads
    the rows of a chunk of sessions in a dozen statements, not a dozen per session."""
    from chaincal.service.maintenance import export_all

    with fleet.dbm.read() as db:
        n = presenters.count(db, presenters.m.CalibrationSession)
    assert n >= 10  # a load of each would be a dozen statements per session
    with statements(fleet.dbm) as seen:
        export_all(fleet.dbm, tmp_path / "all", chunk=1000)
    # each image is read in a read transaction of its own (SQLite's BEGIN)
    rows = [q for q in seen if "FROM images" not in q and q != "BEGIN"]
    assert len(rows) <= 25, "\n".join(q.split("WHERE")[0].replace("\n", " ")[:90] for q in rows)
    index = json.loads((tmp_path / "all" / "index.json").read_text())
    assert len(index["sessions"]) == n
    with fleet.dbm.read() as db:
        assert sum(e["results"] for e in index["sessions"]) == presenters.count(db, presenters.m.Result)
