"""The audit trail: who changed what, and when.

:class:`AuditMiddleware` records every accepted (2xx) state-changing ``/api`` request — actor,
role, how they authenticated, the route, the path, the status, the session concerned and the
JSON body sent (up to 16 KB) — in ``audit_events``. The row is committed *before* the answer
leaves the server, so an acknowledged change always has its audit row. Failed logins are
recorded too. Account and token changes made with the CLI are recorded by :func:`record`.

``GET /api/sessions/{id}/audit`` (:func:`session_trail`) merges those rows with what workers
did (jobs queued, results stored) and the sign-off.
"""

from __future__ import annotations

import getpass
import json
import logging
import re

from fastapi.concurrency import run_in_threadpool
from sqlalchemy import or_, select

from . import audit_words
from . import models as m
from .auth import route_template
from .db import Database
from .store import load_session
from .textcheck import parsed_as_json

log = logging.getLogger("chaincal.audit")
UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}
MAX_BODY = 16 * 1024
SECRET_KEYS = {"password", "new_password", "old_password", "token", "secret"}
CREATES_SESSION = re.compile(r"^/api/(sessions|bundles|sessions/[^/]+/revisions)$")


def _redact(v):
    if isinstance(v, dict):
        return {k: ("***" if k in SECRET_KEYS else _redact(x)) for k, x in v.items()}
    if isinstance(v, list):
        return [_redact(x) for x in v[:200]]
    return v


def record(dbm: Database, *, actor: str, via: str, action: str, role: str | None = None,
           method: str | None = None, path: str | None = None, status: int | None = None,
           session_id: int | None = None, detail: dict | None = None) -> None:
    """Add one audit row in its own transaction."""
    with dbm.write() as db:
        db.add(m.AuditEvent(actor=actor[:200], role=role, via=via, action=action[:300], method=method,
                            path=path, status=status, session_id=session_id, detail=detail))


def cli_actor() -> str:
    try:
        return f"cli:{getpass.getuser()}"
    except Exception:  # noqa: BLE001
        return "cli"


class AuditMiddleware:
    """Record accepted state-changing API requests before their answer is sent."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope.get("method") not in UNSAFE \
                or not scope.get("path", "").startswith("/api/"):
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        json_body = parsed_as_json(headers.get(b"content-type"))
        captured = bytearray()

        async def recv():
            msg = await receive()
            if json_body and msg["type"] == "http.request" and len(captured) <= MAX_BODY:
                captured.extend(msg.get("body", b"")[:MAX_BODY + 1 - len(captured)])
            return msg

        path = scope["path"]
        # Hold the answer of creations too: its index / job id names the item in the trail.
        want_body = bool(CREATES_SESSION.match(path)) or (scope["method"] == "POST" and path.startswith("/api/sessions/"))
        held: list[dict] = []
        state = {"status": None, "done": False}

        async def flush_audit():
            status = state["status"]
            principal = (scope.get("state") or {}).get("principal")
            login = path == "/api/auth/login"
            if status is None or (not (200 <= status < 300) and not (login and status == 401)):
                return
            if principal is None and not login:
                return
            try:
                await run_in_threadpool(self._write, scope, principal, status, bytes(captured), held)
            except Exception:  # noqa: BLE001 - the change is committed; say so loudly, answer anyway
                log.exception("audit row of %s %s not written", scope.get("method"), path)

        async def send_wrapper(msg):
            if state["done"]:
                return await send(msg)
            if msg["type"] == "http.response.start":
                state["status"] = msg["status"]
                held.append(msg)
                if not want_body:
                    await flush_audit()
                    state["done"] = True
                    for h in held:
                        await send(h)
                    held.clear()
                return
            if msg["type"] == "http.response.body":
                held.append(msg)
                if not msg.get("more_body") or sum(len(h.get("body", b"")) for h in held) > 2**20:
                    await flush_audit()
                    state["done"] = True
                    for h in held:
                        await send(h)
                    held.clear()
                return
            await send(msg)

        await self.app(scope, recv, send_wrapper)

    @staticmethod
    def _write(scope, principal, status: int, body: bytes, held: list[dict]) -> None:
        dbm: Database = scope["app"].state.dbm

        route = route_template(scope)
        params = scope.get("path_params") or {}
        detail: dict = {}
        if body:
            try:
                detail["body"] = _redact(json.loads(body)) if len(body) <= MAX_BODY else "(over 16 KB)"
            except ValueError:
                pass
        if scope.get("query_string"):
            detail["query"] = scope["query_string"].decode("latin-1")[:1000]
        if params:
            detail["params"] = {k: str(v) for k, v in params.items()}
        session_id = params.get("session_id")
        if held:
            raw = b"".join(h.get("body", b"") for h in held if h["type"] == "http.response.body")
            try:
                out = json.loads(raw) if raw else None
                if isinstance(out, dict):
                    answer = {k: out[k] for k in ("index", "job_id", "state", "created", "id") if k in out}
                    if answer:
                        detail["answer"] = answer
                    if session_id is None:
                        session_id = out.get("session_id", out.get("id"))
            except ValueError:
                pass
        try:
            session_id = int(session_id) if session_id is not None else None
        except (TypeError, ValueError):
            session_id = None
        method = scope["method"]
        if route == "/api/auth/login" and not 200 <= status < 300:
            principal = None  # a refused login is the attempted name's, not the cookie's holder's
        if principal is None:  # failed login
            name = detail.get("body", {}).get("name") if isinstance(detail.get("body"), dict) else None
            record(dbm, actor=str(name or "?"), via="session", action="login refused", method=method,
                   path=scope["path"], status=status, detail={"client": (scope.get("client") or ["?"])[0]})
            return
        action = f"{method} {route}"
        if route == "/api/auth/login":
            action = "login"
        record(dbm, actor=principal.actor, role=principal.role, via=principal.via, action=action,
               method=method, path=scope["path"], status=status, session_id=session_id,
               detail=detail or None)


def session_trail(dbm: Database, session_id: int) -> list[dict]:
    """Every recorded change of a session, oldest first, with jobs, results and the sign-off."""

    out: list[dict] = []
    with dbm.read() as db:
        sess = load_session(db, session_id)
        object_sessions = list(db.scalars(select(m.CalibrationSession.id)
                                          .where(m.CalibrationSession.object_id == sess.object_id)))
        rows = db.scalars(select(m.AuditEvent).where(or_(
            m.AuditEvent.session_id == session_id,
            m.AuditEvent.session_id.in_(object_sessions) & m.AuditEvent.path.contains("/chain")))
            .order_by(m.AuditEvent.id))
        for e in rows:
            out.append({"at": e.at, "actor": e.actor, "role": e.role, "via": e.via, "action": e.action,
                        "method": e.method, "path": e.path, "status": e.status, "session_id": e.session_id,
                        "detail": e.detail, "source": "request"})
        for j in db.scalars(select(m.Job).where(m.Job.session_id == session_id)):
            if j.finished_at is not None:
                out.append({"at": j.finished_at, "actor": j.worker_id or "worker", "role": None,
                            "via": "worker", "action": f"job {j.id} {j.state}", "method": None,
                            "path": None, "status": None, "session_id": session_id,
                            "detail": {"job_id": j.id, "result_id": j.result_id, "attempts": j.attempts,
                                       "error": j.error}, "source": "job"})
        for r in db.scalars(select(m.Result).where(m.Result.session_id == session_id)):
            out.append({"at": r.created_at, "actor": "worker", "role": None, "via": "worker",
                        "action": f"result {r.id} stored", "method": None, "path": None, "status": None,
                        "session_id": session_id,
                        "detail": {"result_id": r.id, "job_id": r.job_id, "session_sha256": r.session_sha256,
                                   "software": f"{r.software_name} {r.software_version}"},
                        "source": "result"})
        f = db.get(m.Finalisation, session_id)
        if f is not None:
            action = f"signed off with result {f.result_id}"
            if f.override_reason:
                action += f", failing checks overridden: {f.override_reason}"
            out.append({"at": f.finalised_at, "actor": None, "role": None, "via": "store",
                        "action": action, "method": None, "path": None, "status": None,
                        "session_id": session_id,
                        "detail": {"note": f.note, "override_reason": f.override_reason},
                        "source": "finalisation"})
    out.sort(key=lambda e: (e["at"], e["source"] != "request"))
    for e in out:
        e["what"] = audit_words.what(e)
        e["who"] = audit_words.who(e)
    return out


def sign_off_people(dbm: Database, session_id: int, job_id: int | None) -> dict:
    """Who ran a result's calibration and who signed its session off, from the audit trail.

    Returns
    -------
    dict
        ``operator``: who made the accepted ``POST /api/sessions/{id}/run`` that queued ``job_id``
        (the latest accepted run of the session when no answer names the job); ``reviewer``: who
        made the latest accepted ``POST /api/sessions/{id}/finalise``. None for what the trail
        does not record (sessions computed before the trail, or by ``chaincal demo``).
    """
    runs, fins = [], []
    with dbm.read() as db:
        for e in db.scalars(select(m.AuditEvent).where(m.AuditEvent.session_id == session_id,
                                                       m.AuditEvent.method == "POST")
                            .order_by(m.AuditEvent.id)):
            if not (e.status is None or 200 <= e.status < 300):
                continue
            row = {"actor": e.actor, "via": e.via, "detail": e.detail or {}}
            if e.action.endswith("/run"):
                runs.append(row)
            elif e.action.endswith("/finalise"):
                fins.append(row)
    mine = [r for r in runs if (r["detail"].get("answer") or {}).get("job_id") == job_id and job_id is not None]
    op = (mine or runs or [None])[0 if mine else -1]
    return {"operator": audit_words.who(op) if op else None,
            "reviewer": audit_words.who(fins[-1]) if fins else None}
