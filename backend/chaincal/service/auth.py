"""Accounts, browser logins, API tokens and the role check of every request.

Who is asking
-------------
1. ``Authorization: Bearer cct_...`` — an API token (robots, scripts) issued by an admin
   (``chaincal token issue`` or ``POST /api/tokens``); only its SHA-256 is stored. A revoked or
   unknown token is refused (401), whatever else the request carries.
2. The ``chaincal_session`` cookie of a browser login (``POST /api/auth/login``): http-only,
   ``SameSite=Strict``, ``Secure`` when the request came over https. A state-changing request
   with the cookie must echo the login's CSRF token in the ``X-CSRF-Token`` header (the token is
   in the login answer, in ``GET /api/auth/me`` and in the readable ``chaincal_csrf`` cookie);
   otherwise 403.
3. Nothing: allowed only in *open single-user mode* — no account exists, and the request comes
   from the loopback interface, addressed to a loopback host name (no DNS rebinding), without
   proxy headers. It then acts as the implicit local admin ``local``. ``chaincal serve`` refuses
   to listen on another address than loopback until an admin account exists.

What they may do
----------------
Reading (GET) needs any role. State-changing requests need: ``admin`` for ``/api/users`` and
``/api/tokens`` (and reading them, and the site-wide audit); ``reviewer`` or ``admin`` to sign
off (``POST /api/sessions/{id}/finalise``); ``operator`` or ``admin`` for everything else.
Passwords are hashed with argon2id (argon2-cffi).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json
import re
import secrets
import threading
import time
from dataclasses import dataclass
from datetime import timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError
from fastapi import HTTPException, WebSocketException
from sqlalchemy import func, select, update
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection

from . import models as m
from .db import Database
from .errors import Conflict, Invalid, NotFound, ServiceError

ROLES = ("operator", "reviewer", "admin")
SESSION_COOKIE = "chaincal_session"
CSRF_COOKIE = "chaincal_csrf"
CSRF_HEADER = "X-CSRF-Token"
TOKEN_PREFIX = "cct_"
MIN_PASSWORD = 8
UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}
PUBLIC = {"/api/health", "/api/auth/login", "/api/auth/me", "/api/auth/logout"}
ADMIN_PREFIXES = ("/api/users", "/api/tokens", "/api/audit")
SIGN_OFF = re.compile(r"^/api/sessions/[^/]+/finalise/?$")
ANY_ROLE_CHANGES = {"/api/auth/password"}

# OWASP's argon2id recommendation (19 MiB, t=2, p=1): ~30 ms a hash, bounded memory per login.
hasher = PasswordHasher(time_cost=2, memory_cost=19456, parallelism=1)


class Unauthorized(ServiceError):
    """No valid credentials (401)."""

    status_code = 401


class Forbidden(ServiceError):
    """Credentials valid but the role (or the CSRF token) does not allow this request (403)."""

    status_code = 403


class TooManyAttempts(ServiceError):
    status_code = 429


@dataclass
class Principal:
    """Who a request acts as."""

    name: str
    role: str
    via: str  # session, token, local, cli
    user_id: int | None = None
    token_id: int | None = None
    csrf_token: str | None = None

    @property
    def actor(self) -> str:
        return f"token:{self.name}" if self.via == "token" else self.name


# ------------------------------------------------------------------------------------------
# Passwords, users, tokens (used by the CLI and the users router)
# ------------------------------------------------------------------------------------------
def sha256_hex(s: str) -> str:
    return hashlib.sha256(s.encode()).hexdigest()


def check_role(role: str, field: str = "role") -> str:
    if role not in ROLES:
        raise Invalid(f"role {role!r} is not one of {', '.join(ROLES)}", field=field)
    return role


def check_password(password: str, field: str = "password") -> str:
    if len(password) < MIN_PASSWORD:
        raise Invalid(f"the password must have at least {MIN_PASSWORD} characters", field=field)
    if len(password) > 1024:
        raise Invalid("the password must have at most 1024 characters", field=field)
    return password


def check_name(name: str, field: str = "name") -> str:
    if not name or len(name) > 100 or name != name.strip() or any(c in name for c in ":\n\r\t"):
        raise Invalid(f"name {name!r}: 1-100 characters, no leading/trailing blanks, no ':'", field=field)
    return name


def hash_password(password: str) -> str:
    return hasher.hash(password)


def create_user(dbm: Database, name: str, role: str, password: str) -> m.User:
    check_name(name)
    check_role(role)
    check_password(password)
    h = hash_password(password)
    with dbm.write() as db:
        if db.scalar(select(m.User).where(m.User.name == name)) is not None:
            raise Conflict(f"a user named {name!r} exists already", field="name")
        u = m.User(name=name, role=role, password_hash=h, disabled=False)
        db.add(u)
        db.flush()
    _users_cache.clear()
    return u


def get_user(db, user_id: int | None = None, name: str | None = None) -> m.User:
    u = db.get(m.User, user_id) if user_id is not None else db.scalar(select(m.User).where(m.User.name == name))
    if u is None:
        raise NotFound(f"no user {name!r}" if name is not None else f"no user with id {user_id}",
                       field="name" if name is not None else "user_id")
    return u


def _last_admin(db, u: m.User) -> bool:
    n = db.scalar(select(func.count()).select_from(m.User).where(
        m.User.role == "admin", m.User.disabled.is_(False), m.User.id != u.id))
    return u.role == "admin" and not u.disabled and n == 0


def update_user(dbm: Database, *, user_id: int | None = None, name: str | None = None,
                role: str | None = None, password: str | None = None,
                disabled: bool | None = None) -> m.User:
    """Change a user's role, password or disabled flag. Disabling or demoting the last admin is
    refused (409); a password change or disabling ends the user's browser logins."""
    h = hash_password(check_password(password)) if password is not None else None
    if role is not None:
        check_role(role)
    with dbm.write() as db:
        u = get_user(db, user_id, name)
        if (role is not None and role != "admin" or disabled) and _last_admin(db, u):
            raise Conflict(f"{u.name} is the last admin; add another admin first", field="role")
        if role is not None:
            u.role = role
        if disabled is not None:
            u.disabled = disabled
        if h is not None:
            u.password_hash = h
            u.password_changed_at = m.utcnow()
        if h is not None or disabled:
            db.execute(m.WebSession.__table__.delete().where(m.WebSession.user_id == u.id))
        if disabled or (role is not None and role != "admin"):
            _revoke_tokens_of(db, u)  # only admins issue tokens: theirs end with the admin
        db.flush()
    _users_cache.clear()
    return u


def delete_user(dbm: Database, *, user_id: int | None = None, name: str | None = None) -> str:
    with dbm.write() as db:
        u = get_user(db, user_id, name)
        if _last_admin(db, u):
            raise Conflict(f"{u.name} is the last admin and cannot be removed; add another admin first",
                           field="user_id")
        db.execute(m.WebSession.__table__.delete().where(m.WebSession.user_id == u.id))
        _revoke_tokens_of(db, u)
        db.delete(u)
        uname = u.name
    _users_cache.clear()
    return uname


def _revoke_tokens_of(db, user: m.User) -> None:
    """Revoke every live token issued with the user's account: those issued by their logins,
    and every token issued with one of those, through any chain of tokens (each token records
    the account at the root of its chain, ``issuer_user_id``, and the token that issued it). An
    admin's tokens do not outlive the admin's account or role."""
    _revoke_chain(db, set(db.scalars(select(m.ApiToken.id).where(m.ApiToken.issuer_user_id == user.id))))


def _revoke_chain(db, ids: set[int]) -> None:
    """Revoke the tokens ``ids`` and every token issued with one of them (at any depth)."""
    frontier = set(ids)
    while frontier:
        frontier = set(db.scalars(select(m.ApiToken.id).where(m.ApiToken.issuer_token_id.in_(frontier)))) - ids
        ids |= frontier
    if ids:
        db.execute(update(m.ApiToken).where(m.ApiToken.id.in_(ids), m.ApiToken.revoked_at.is_(None))
                   .values(revoked_at=m.utcnow()))


def issue_token(dbm: Database, name: str, role: str, created_by: str | None, *,
                issuer: Principal | None = None) -> tuple[m.ApiToken, str]:
    """A new API token; the secret is returned once and only its SHA-256 is kept.

    Parameters
    ----------
    created_by : who issued it, in words (``ada``, ``token:robot 1``, ``cli:ops``).
    issuer : the principal of the issuing request: the token records the account at the root of
        the chain (the login's user, or the issuing token's own account) and the issuing token,
        so that it is revoked with that account. None: issued by the site (CLI), kept.
    """
    check_name(name)
    check_role(role)
    secret = TOKEN_PREFIX + secrets.token_urlsafe(32)
    with dbm.write() as db:
        account, parent = None, None
        if issuer is not None and issuer.token_id is not None:
            parent = issuer.token_id
            account = db.scalar(select(m.ApiToken.issuer_user_id).where(m.ApiToken.id == parent))
        elif issuer is not None:
            account = issuer.user_id
        t = m.ApiToken(name=name, role=role, token_sha256=sha256_hex(secret), prefix=secret[:10],
                       created_by=created_by, issuer_user_id=account, issuer_token_id=parent)
        db.add(t)
        db.flush()
    return t, secret


def revoke_token(dbm: Database, *, token_id: int | None = None, name: str | None = None) -> list[m.ApiToken]:
    """Revoke a token by id, or every live token of that name, with every token issued with it
    (at any depth). Takes effect at once."""
    with dbm.write() as db:
        if token_id is not None:
            rows = [db.get(m.ApiToken, token_id)]
            if rows[0] is None:
                raise NotFound(f"no token with id {token_id}", field="token_id")
        else:
            rows = list(db.scalars(select(m.ApiToken).where(m.ApiToken.name == name,
                                                            m.ApiToken.revoked_at.is_(None))))
            if not rows:
                raise NotFound(f"no live token named {name!r}", field="name")
        now = m.utcnow()
        for t in rows:
            if t.revoked_at is None:
                t.revoked_at = now
        db.flush()
        _revoke_chain(db, {t.id for t in rows})
    return rows


# ------------------------------------------------------------------------------------------
# Browser logins
# ------------------------------------------------------------------------------------------
class _Throttle:
    """At most ``limit`` failed password checks within ``window`` seconds per key.

    :func:`login` (and a password change) counts every attempt under the account's name and
    under the client's address *before* the password is verified (:meth:`reserve`), so parallel
    guesses cannot all pass the check while the ~30 ms verification runs; a correct password
    takes its attempt back (:meth:`release`). A successful login clears only its own account's
    count: logging in to one's own account does not reset the guesses made against another, nor
    those made from the same address.
    """

    def __init__(self, limit: int = 10, window: float = 300.0):
        self.limit, self.window = limit, window
        self._fails: dict[str, list[float]] = {}
        self._lock = threading.Lock()

    def reserve(self, *keys: str, what: str = "failed logins") -> float:
        """Count one attempt under every key, or raise TooManyAttempts (429) when a key is at
        its limit already (nothing counted then). Returns the attempt's stamp for :meth:`release`."""
        now = time.monotonic()
        with self._lock:
            for key in keys:
                fails = [t for t in self._fails.get(key, []) if now - t < self.window]
                self._fails[key] = fails
                if len(fails) >= self.limit:
                    wait = int(self.window - (now - fails[0])) + 1
                    where = "for this account" if key.startswith("account:") else "from this address"
                    raise TooManyAttempts(f"too many {what} {where}; try again in {wait} s",
                                          field="password", retry_after=wait)
            for key in keys:
                self._fails[key].append(now)
            while len(self._fails) > 10000:  # bounded memory
                self._fails.pop(next(iter(self._fails)))
        return now

    def release(self, stamp: float, *keys: str) -> None:
        """Take back an attempt that turned out to be correct."""
        with self._lock:
            for key in keys:
                fails = self._fails.get(key)
                if fails and stamp in fails:
                    fails.remove(stamp)

    def ok(self, key: str) -> None:
        with self._lock:
            self._fails.pop(key, None)


throttle = _Throttle()
_DUMMY_HASH = hasher.hash("not a password of anyone")


def login(dbm: Database, name: str, password: str, hours: float, client: str) -> tuple[m.User, str, str, object]:
    """Check name and password; a new browser login (cookie secret, CSRF token, expiry).

    ``client`` is the address the request came from (a proxy's forwarded address only when the
    proxy is listed in ``CHAINCAL_TRUSTED_PROXIES``). Throttled per account and per client.
    """
    keys = (f"account:{name[:200]}", f"client:{client}")
    stamp = throttle.reserve(*keys)
    with dbm.read() as db:
        u = db.scalar(select(m.User).where(m.User.name == name))
    try:
        hasher.verify(u.password_hash if u is not None else _DUMMY_HASH, password)
        good = u is not None and not u.disabled
    except (VerifyMismatchError, VerificationError, InvalidHashError):
        good = False
    if not good:  # the reserved attempt stays counted
        raise Unauthorized("wrong user name or password (or the account is disabled)", field="password")
    throttle.release(stamp, *keys)
    throttle.ok(keys[0])
    secret = secrets.token_urlsafe(32)
    csrf = secrets.token_urlsafe(32)
    expires = m.utcnow() + timedelta(hours=hours)
    with dbm.write() as db:
        if hasher.check_needs_rehash(u.password_hash):
            db.execute(update(m.User).where(m.User.id == u.id).values(password_hash=hasher.hash(password)))
        db.execute(m.WebSession.__table__.delete().where(m.WebSession.expires_at < m.utcnow()))
        db.add(m.WebSession(user_id=u.id, token_sha256=sha256_hex(secret), csrf_token=csrf,
                            expires_at=expires))
    return u, secret, csrf, expires


def change_password(dbm: Database, user_id: int, old_password: str, new_password: str, client: str) -> None:
    """Change one's own password after checking the old one; the check is throttled like a
    login (per account and per client, counted before verifying). A wrong old password is 403."""
    with dbm.read() as db:
        u = get_user(db, user_id)
    keys = (f"account:{u.name[:200]}", f"client:{client}")
    stamp = throttle.reserve(*keys, what="wrong passwords")
    try:
        hasher.verify(u.password_hash, old_password)
    except (VerifyMismatchError, VerificationError, InvalidHashError):
        raise Forbidden("the old password is wrong", field="old_password") from None
    throttle.release(stamp, *keys)
    update_user(dbm, user_id=u.id, password=new_password)


def logout(dbm: Database, secret: str | None) -> None:
    if secret:
        with dbm.write() as db:
            db.execute(m.WebSession.__table__.delete().where(m.WebSession.token_sha256 == sha256_hex(secret)))


# ------------------------------------------------------------------------------------------
# Resolving and authorising a request
# ------------------------------------------------------------------------------------------
class _UsersCache:
    """Whether any account exists, re-read at most every second (open mode ends quickly)."""

    def __init__(self):
        self._at = 0.0
        self._value = False

    def any_users(self, dbm: Database) -> bool:
        now = time.monotonic()
        if now - self._at > 1.0:
            with dbm.read() as db:
                self._value = db.scalar(select(m.User.id).limit(1)) is not None
            self._at = now
        return self._value

    def clear(self) -> None:
        self._at = 0.0


_users_cache = _UsersCache()
_token_used: dict[int, float] = {}


def is_loopback_host(host: str | None) -> bool:
    """127.0.0.0/8, ::1, localhost (and Starlette's in-process test client)."""
    if not host:
        return False
    h = host.strip("[]").lower()
    if h in ("localhost", "testclient", "testserver"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def _host_name(host_header: str) -> str:
    h = host_header.strip().lower()
    if h.startswith("["):
        return h[1:h.find("]")] if "]" in h else h
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


def open_mode_allowed(conn: HTTPConnection) -> bool:
    """Loopback client, loopback Host header, no proxy headers (not whether accounts exist)."""
    client = conn.client.host if conn.client else None
    if not is_loopback_host(client):
        return False
    if not is_loopback_host(_host_name(conn.headers.get("host", ""))):
        return False
    return not any(h in conn.headers for h in ("x-forwarded-for", "forwarded", "x-real-ip"))


def _from_token(dbm: Database, secret: str) -> Principal:
    with dbm.read() as db:
        t = db.scalar(select(m.ApiToken).where(m.ApiToken.token_sha256 == sha256_hex(secret)))
    if t is None or t.revoked_at is not None:
        raise Unauthorized("the API token is revoked or unknown; ask an admin for a new one "
                           "(chaincal token issue)", field="authorization")
    now = time.monotonic()
    if now - _token_used.get(t.id, 0.0) > 60:
        _token_used[t.id] = now
        try:
            with dbm.write() as db:
                db.execute(update(m.ApiToken).where(m.ApiToken.id == t.id).values(last_used_at=m.utcnow()))
        except Exception:  # noqa: BLE001 - best effort (read-only or full disk must not lock robots out)
            pass
    return Principal(name=t.name, role=t.role, via="token", token_id=t.id)


def _from_cookie(dbm: Database, secret: str) -> Principal | None:
    with dbm.read() as db:
        row = db.execute(select(m.WebSession, m.User).join(m.User, m.User.id == m.WebSession.user_id)
                         .where(m.WebSession.token_sha256 == sha256_hex(secret))).first()
    if row is None:
        return None
    ws, u = row
    if ws.expires_at < m.utcnow() or u.disabled:
        return None
    return Principal(name=u.name, role=u.role, via="session", user_id=u.id, csrf_token=ws.csrf_token)


def resolve(dbm: Database, conn: HTTPConnection) -> Principal | None:
    """The principal of a request, or None (raises 401 for a bad bearer token)."""
    auth = conn.headers.get("authorization", "")
    if auth:
        scheme, _, secret = auth.partition(" ")
        if scheme.lower() != "bearer" or not secret.strip():
            raise Unauthorized("the Authorization header must be 'Bearer <token>'", field="authorization")
        return _from_token(dbm, secret.strip())
    cookie = conn.cookies.get(SESSION_COOKIE)
    if cookie:
        p = _from_cookie(dbm, cookie)
        if p is not None:
            return p
    if open_mode_allowed(conn) and not _users_cache.any_users(dbm):
        return Principal(name="local", role="admin", via="local")
    return None


def required_roles(method: str, route: str) -> tuple[str, ...]:
    """Roles allowed to call ``method`` on the path ``route``."""
    if route.startswith(ADMIN_PREFIXES):
        return ("admin",)
    if method not in UNSAFE:
        return ROLES
    if SIGN_OFF.match(route):
        return ("reviewer", "admin")
    if route in ANY_ROLE_CHANGES:
        return ROLES
    return ("operator", "admin")


def route_template(scope) -> str:
    """The route template of a routed request (``/api/sessions/{session_id}/chain``)."""
    route = getattr(scope.get("route"), "path", None)
    if not route:
        return scope.get("path", "")
    return route if route.startswith("/api/") else "/api" + route


def _csrf_ok(sent: str, expected: str | None) -> bool:
    """Constant-time comparison of the sent CSRF token; any header text (non-ASCII too) is
    compared as bytes, so a strange header is a 403, never a TypeError."""
    if not sent or not expected:
        return False
    return hmac.compare_digest(sent.encode("utf-8", "surrogateescape"), expected.encode("utf-8"))


def authorize(dbm: Database, conn: HTTPConnection, method: str, websocket: bool = False) -> Principal | None:
    """Who is asking, and whether they may: the principal (None on public paths without
    credentials). Raises Unauthorized (401) or Forbidden (403: cross-site websocket, CSRF, role)."""
    route = conn.url.path.rstrip("/") or conn.url.path
    if websocket:
        origin = conn.headers.get("origin")
        if origin and origin.split("://", 1)[-1].lower() != conn.headers.get("host", "").lower():
            raise Forbidden("cross-site websocket refused", field="origin")
    p = resolve(dbm, conn)
    if route in PUBLIC:
        return p
    if p is None:
        raise Unauthorized("log in first (POST /api/auth/login), or send an API token as "
                           "'Authorization: Bearer <token>'", field="authorization",
                           login="/api/auth/login")
    if method in UNSAFE and p.via == "session" and not _csrf_ok(conn.headers.get(CSRF_HEADER.lower(), ""),
                                                                 p.csrf_token):
        raise Forbidden(f"the {CSRF_HEADER} header is missing or wrong; send the csrf_token of "
                        "the login (also in the chaincal_csrf cookie) with every change",
                        field=CSRF_HEADER)
    allowed = required_roles(method, route)
    if p.role not in allowed:
        raise Forbidden(f"{p.actor} has role {p.role}; {method} {route} needs "
                        f"{' or '.join(allowed)}", field="role", role=p.role, required=list(allowed))
    return p


_CHECKED = "chaincal_auth_checked"


def guard(conn: HTTPConnection) -> None:
    """The app-wide dependency: authenticate, check the CSRF token and the role; sets
    ``request.state.principal``. Non-API paths (the wizard's files) and the login are public.
    HTTP requests were checked already by :class:`AuthGate` (before their body was read)."""
    if not conn.url.path.startswith("/api/"):
        return
    if conn.scope.get("state", {}).get(_CHECKED):
        return
    websocket = conn.scope["type"] == "websocket"
    method = "GET" if websocket else conn.scope.get("method", "GET").upper()
    try:
        conn.state.principal = authorize(conn.app.state.dbm, conn, method, websocket)
    except ServiceError as e:
        if websocket:
            raise WebSocketException(code=1008, reason=e.message[:120]) from None
        raise HTTPException(e.status_code, detail=e.detail(),
                            headers={"WWW-Authenticate": "Bearer"} if e.status_code == 401 else None) from None


class AuthGate:
    """ASGI middleware: check credentials, CSRF token and role of an ``/api/`` request *before*
    its body is read, so an unauthenticated or unauthorised upload is refused at once (401/403,
    ``Connection: close``) instead of after buffering it. The principal is left in the request
    state for the routes and the audit; other failures (e.g. the store unreadable) are left to the
    app's own handlers through :func:`guard`."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or not scope.get("path", "").startswith("/api/"):
            return await self.app(scope, receive, send)

        conn = HTTPConnection(scope)
        try:
            p = await run_in_threadpool(authorize, scope["app"].state.dbm, conn,
                                        scope.get("method", "GET").upper())
        except ServiceError as e:
            body = json.dumps({"detail": e.detail()}).encode()
            headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
            if e.status_code == 401:
                headers.append((b"www-authenticate", b"Bearer"))
            if scope.get("method", "GET").upper() in UNSAFE:
                headers.append((b"connection", b"close"))  # the unread body is not wanted
            await send({"type": "http.response.start", "status": e.status_code, "headers": headers})
            await send({"type": "http.response.body", "body": body})
            return
        except Exception:  # noqa: BLE001 - e.g. a storage failure: the app answers it (503)
            return await self.app(scope, receive, send)
        state = scope.setdefault("state", {})
        state["principal"] = p
        state[_CHECKED] = True
        await self.app(scope, receive, send)


def principal_of(conn: HTTPConnection) -> Principal | None:
    return getattr(conn.state, "principal", None)
