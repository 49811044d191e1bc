"""Login, accounts, API tokens and the audit trail.

``POST /api/auth/login`` / ``logout``, ``GET /api/auth/me``, ``PUT /api/auth/password``;
``/api/users`` and ``/api/tokens`` (admin); ``GET /api/sessions/{id}/audit`` (any role) and
``GET /api/audit`` (admin, the whole site).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select

from .. import audit, auth
from .. import models as m
from .. import schemas as s
from ..settings import Settings
from .deps import DbDep, get_settings

router = APIRouter(tags=["accounts"])
ERR = {401: {"model": s.ErrorBody}, 403: {"model": s.ErrorBody}, 404: {"model": s.ErrorBody},
       409: {"model": s.ErrorBody}, 422: {"model": s.ErrorBody}}
Role = Literal["operator", "reviewer", "admin"]


class LoginIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., min_length=1, max_length=100)
    password: str = Field(..., min_length=1, max_length=1024)


class Me(s.Out):
    authenticated: bool
    name: str | None = None
    role: Role | None = None
    via: Literal["session", "token", "local"] | None = None
    open_mode: bool = Field(False, description="no accounts exist and the request is local: no login needed")
    csrf_token: str | None = Field(None, description="send as X-CSRF-Token with every change (browser login)")
    csrf_header: str = auth.CSRF_HEADER
    expires_at: datetime | None = None


class PasswordIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    old_password: str = Field(..., max_length=1024)
    new_password: str = Field(..., min_length=auth.MIN_PASSWORD, max_length=1024)


class UserIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., min_length=1, max_length=100, pattern=r"^[^:\s][^:\r\n\t]*$")
    role: Role
    password: str = Field(..., min_length=auth.MIN_PASSWORD, max_length=1024)


class UserPatch(BaseModel):
    model_config = ConfigDict(extra="forbid")
    role: Role | None = None
    password: str | None = Field(None, min_length=auth.MIN_PASSWORD, max_length=1024)
    disabled: bool | None = None


class UserOut(s.Out):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    role: Role
    disabled: bool
    created_at: datetime
    password_changed_at: datetime


class TokenIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., min_length=1, max_length=100, pattern=r"^[^:\s][^:\r\n\t]*$",
                      description="what uses it, e.g. robot AMR-7")
    role: Role = "operator"


class TokenOut(s.Out):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    role: Role
    prefix: str
    created_by: str | None
    issuer_user_id: int | None = Field(None, description="the account at the root of the chain that issued "
                                       "the token (it is revoked with that account); none: the site (CLI)")
    issuer_token_id: int | None = Field(None, description="the token that issued this one (revoked with it)")
    created_at: datetime
    revoked_at: datetime | None
    last_used_at: datetime | None


class TokenIssued(TokenOut):
    token: str = Field(..., description="the secret, shown once: send as 'Authorization: Bearer <token>'")


class AuditOut(s.Out):
    at: datetime
    actor: str | None
    role: str | None
    via: str
    action: str
    method: str | None
    path: str | None
    status: int | None
    session_id: int | None
    detail: dict[str, Any] | None
    source: Literal["request", "job", "result", "finalisation", "cli"] = "request"
    what: str = Field("", description="what happened, in words (\"capture 2 added\", \"job 5 failed: ...\")")
    who: str = Field("", description="who: the user's or token's name, or the worker")


def _client(request: Request) -> str:
    return request.client.host if request.client else "?"


def _secure(request: Request) -> bool:
    return request.url.scheme == "https"


# --- login --------------------------------------------------------------------------------
@router.post("/auth/login", response_model=Me, responses={401: {"model": s.ErrorBody}, 429: {"model": s.ErrorBody}},
             summary="Log in a browser: sets the http-only session cookie; answers with the CSRF token")
def do_login(body: LoginIn, request: Request, response: Response, dbm: DbDep,
             settings: Settings = Depends(get_settings)) -> Me:
    u, secret, csrf, expires = auth.login(dbm, body.name, body.password, settings.session_hours,
                                          _client(request))
    request.state.principal = auth.Principal(name=u.name, role=u.role, via="session", user_id=u.id)
    age = int(settings.session_hours * 3600)
    secure = _secure(request)
    response.set_cookie(auth.SESSION_COOKIE, secret, max_age=age, path="/", secure=secure,
                        httponly=True, samesite="strict")
    response.set_cookie(auth.CSRF_COOKIE, csrf, max_age=age, path="/", secure=secure,
                        httponly=False, samesite="strict")
    return Me(authenticated=True, name=u.name, role=u.role, via="session", csrf_token=csrf,
              expires_at=expires)


@router.post("/auth/logout", status_code=204, summary="End the browser login (clears the cookies)")
def do_logout(request: Request, dbm: DbDep) -> Response:
    auth.logout(dbm, request.cookies.get(auth.SESSION_COOKIE))
    r = Response(status_code=204)
    r.delete_cookie(auth.SESSION_COOKIE, path="/", secure=_secure(request), httponly=True, samesite="strict")
    r.delete_cookie(auth.CSRF_COOKIE, path="/", secure=_secure(request), samesite="strict")
    return r


@router.get("/auth/me", response_model=Me, summary="Who the request acts as; whether a login is needed")
def me(request: Request) -> Me:
    p = auth.principal_of(request)
    if p is None:
        return Me(authenticated=False)
    return Me(authenticated=True, name=p.name, role=p.role, via=p.via, open_mode=p.via == "local",
              csrf_token=p.csrf_token)


@router.put("/auth/password", status_code=204, responses={**ERR, 429: {"model": s.ErrorBody}},
            summary="Change one's own password (browser login); ends one's other logins")
def change_password(body: PasswordIn, request: Request, dbm: DbDep) -> Response:
    p = auth.principal_of(request)
    if p is None or p.user_id is None:
        raise auth.Forbidden("only a logged-in user can change a password; tokens and the local "
                             "single-user mode have none", field="password")
    auth.change_password(dbm, p.user_id, body.old_password, body.new_password, _client(request))
    return Response(status_code=204)


# --- users (admin) ------------------------------------------------------------------------
@router.get("/users", response_model=list[UserOut], responses=ERR, summary="Accounts (admin)")
def list_users(dbm: DbDep) -> list[UserOut]:
    with dbm.read() as db:
        return [UserOut.model_validate(u) for u in db.scalars(select(m.User).order_by(m.User.id))]


@router.post("/users", status_code=201, response_model=UserOut, responses=ERR, summary="Add an account (admin)")
async def add_user(body: UserIn, dbm: DbDep) -> UserOut:
    u = await run_in_threadpool(auth.create_user, dbm, body.name, body.role, body.password)
    return UserOut.model_validate(u)


@router.patch("/users/{user_id}", response_model=UserOut, responses=ERR,
              summary="Change role, password or disabled (admin); the last admin stays")
async def patch_user(user_id: int, body: UserPatch, dbm: DbDep) -> UserOut:
    u = await run_in_threadpool(lambda: auth.update_user(dbm, user_id=user_id, role=body.role,
                                                         password=body.password, disabled=body.disabled))
    return UserOut.model_validate(u)


@router.delete("/users/{user_id}", status_code=204, responses=ERR, summary="Remove an account (admin)")
def remove_user(user_id: int, dbm: DbDep) -> Response:
    auth.delete_user(dbm, user_id=user_id)
    return Response(status_code=204)


# --- tokens (admin) -----------------------------------------------------------------------
@router.get("/tokens", response_model=list[TokenOut], responses=ERR, summary="API tokens (admin; no secrets)")
def list_tokens(dbm: DbDep) -> list[TokenOut]:
    with dbm.read() as db:
        return [TokenOut.model_validate(t) for t in db.scalars(select(m.ApiToken).order_by(m.ApiToken.id))]


@router.post("/tokens", status_code=201, response_model=TokenIssued, responses=ERR,
             summary="Issue an API token for a robot or script (admin); the secret is shown once")
def new_token(body: TokenIn, request: Request, dbm: DbDep) -> TokenIssued:
    p = auth.principal_of(request)
    t, secret = auth.issue_token(dbm, body.name, body.role, p.actor if p else None, issuer=p)
    return TokenIssued(**TokenOut.model_validate(t).model_dump(), token=secret)


@router.delete("/tokens/{token_id}", status_code=204, responses=ERR,
               summary="Revoke an API token (admin); refused from the next request on")
def delete_token(token_id: int, dbm: DbDep) -> Response:
    auth.revoke_token(dbm, token_id=token_id)
    return Response(status_code=204)


# --- audit --------------------------------------------------------------------------------
@router.get("/sessions/{session_id}/audit", response_model=list[AuditOut], responses=ERR,
            summary="Who changed the session (and its calibration object), what and when; jobs, "
                    "results and the sign-off")
def session_audit(session_id: int, dbm: DbDep) -> list[AuditOut]:
    return [AuditOut(**e) for e in audit.session_trail(dbm, session_id)]


@router.get("/audit", response_model=list[AuditOut], responses=ERR,
            summary="The site's audit trail, newest first (admin)")
def site_audit(dbm: DbDep, actor: str | None = Query(None), session_id: int | None = Query(None),
               limit: int = Query(200, ge=1, le=5000)) -> list[AuditOut]:
    with dbm.read() as db:
        q = select(m.AuditEvent).order_by(m.AuditEvent.id.desc()).limit(limit)
        if actor is not None:
            q = q.where(m.AuditEvent.actor == actor)
        if session_id is not None:
            q = q.where(m.AuditEvent.session_id == session_id)
        return [AuditOut(at=e.at, actor=e.actor, role=e.role, via=e.via, action=e.action, method=e.method,
                         path=e.path, status=e.status, session_id=e.session_id, detail=e.detail,
                         source="cli" if e.via == "cli" else "request") for e in db.scalars(q)]
