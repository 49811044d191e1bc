"""Security plumbing that needs no accounts: response headers, same-origin checks for
state-changing requests, and clear 503 answers for a full disk or a read-only data directory.

:func:`install` adds all of it to an app. Image limits read from the file header are in
:mod:`chaincal.service.imageheader`.
"""

from __future__ import annotations

import errno
import json
import logging
import re

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError


log = logging.getLogger("chaincal.security")

# ------------------------------------------------------------------------------------------
# Response headers
# ------------------------------------------------------------------------------------------
#: The policy of the wizard (a built Vite SPA: module scripts and CSS files from /assets,
#: images from the API as blob: or data: URLs, server-sent events and fetch to the same origin).
CSP_APP = ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
           "img-src 'self' data: blob:; font-src 'self' data:; connect-src 'self'; "
           "media-src 'self' blob:; worker-src 'self' blob:; object-src 'none'; base-uri 'self'; "
           "form-action 'self'; frame-ancestors 'self'")
#: The 3D viewer (viser's client: inline boot script, eval in its bundles, WebAssembly, blob:
#: workers, a websocket to the same host). Only under /api/sessions/{id}/viewer/.
CSP_VIEWER = ("default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' "
              "'wasm-unsafe-eval' blob:; style-src 'self' 'unsafe-inline'; "
              "img-src 'self' data: blob:; font-src 'self' data:; "
              "connect-src 'self' ws: wss: blob: data:; worker-src 'self' blob:; "
              "object-src 'none'; base-uri 'self'; frame-ancestors 'self'")
#: FastAPI's /docs and /redoc pages load Swagger UI / ReDoc from a CDN with an inline script.
CSP_DOCS = ("default-src 'self'; script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
            "style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net https://fonts.googleapis.com; "
            "img-src 'self' data: https://fastapi.tiangolo.com https://cdn.redoc.ly; "
            "font-src 'self' https://fonts.gstatic.com; worker-src 'self' blob:; "
            "connect-src 'self'; object-src 'none'; base-uri 'self'; frame-ancestors 'self'")

VIEWER_PATH = re.compile(r"^/api/sessions/[^/]+/viewer(/|$)")
DOCS_PATHS = ("/docs", "/redoc")

COMMON_HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"SAMEORIGIN"),
    (b"referrer-policy", b"same-origin"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"cross-origin-resource-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(self), microphone=(), geolocation=(), payment=(), usb=()"),
    (b"x-permitted-cross-domain-policies", b"none"),
]
UNSAFE_METHODS = {"POST", "PUT", "PATCH", "DELETE"}


def csp_for(path: str) -> str:
    if VIEWER_PATH.match(path):
        return CSP_VIEWER
    if path in DOCS_PATHS or path.startswith("/docs/"):
        return CSP_DOCS
    return CSP_APP


def _json_response(status: int, detail: dict) -> tuple[dict, dict]:
    body = json.dumps({"detail": detail}).encode()
    start = {"type": "http.response.start", "status": status,
             "headers": [(b"content-type", b"application/json"),
                         (b"content-length", str(len(body)).encode())]}
    return start, {"type": "http.response.body", "body": body}


class SecurityMiddleware:
    """Headers on every response, and a same-origin check of state-changing requests.

    A POST/PUT/PATCH/DELETE from a browser carries ``Origin`` (and ``Sec-Fetch-Site``); when it
    names another site than the one addressed (``Host``) the request is refused with 403 before
    it reaches the app. Scripts and robots send neither header and are not affected.

    Parameters
    ----------
    allowed_origins : further origins accepted (e.g. a reverse proxy's public name).
    """

    def __init__(self, app, allowed_origins: tuple[str, ...] = ()):
        self.app = app
        self.allowed = {o.rstrip("/").lower() for o in allowed_origins}

    def _cross_site(self, scope, headers: dict[bytes, bytes]) -> str | None:
        if scope.get("method", "GET").upper() not in UNSAFE_METHODS:
            return None
        site = headers.get(b"sec-fetch-site", b"").decode("latin-1").lower()
        origin = headers.get(b"origin", b"").decode("latin-1").rstrip("/").lower()
        host = headers.get(b"host", b"").decode("latin-1").lower()
        if origin and origin != "null":
            own = {f"{scope.get('scheme', 'http')}://{host}", f"http://{host}", f"https://{host}"}
            if origin not in own and origin not in self.allowed:
                return f"the request comes from {origin}, another site than {host}"
        elif origin == "null":
            return "the request comes from an opaque origin (Origin: null)"
        if site == "cross-site" and not (origin and origin in self.allowed):
            return "the browser marks the request as cross-site (Sec-Fetch-Site)"
        return None

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        path = scope.get("path", "")
        headers = dict(scope.get("headers") or [])
        https = scope.get("scheme") == "https"
        extra = list(COMMON_HEADERS) + [(b"content-security-policy", csp_for(path).encode())]
        if https:
            extra.append((b"strict-transport-security", b"max-age=31536000"))

        started = [False]

        async def send_with_headers(msg):
            if msg["type"] == "http.response.start":
                started[0] = True
                have = {k.lower() for k, _ in msg.get("headers", [])}
                msg = dict(msg)
                msg["headers"] = list(msg.get("headers", [])) + [(k, v) for k, v in extra if k not in have]
                if path.startswith("/api/") and b"cache-control" not in have:
                    msg["headers"].append((b"cache-control", b"no-store"))
            await send(msg)

        why = self._cross_site(scope, headers)
        if why is not None:
            start, body = _json_response(403, {
                "message": f"cross-site request refused: {why}; open the wizard from this server "
                           "or call the API without a browser", "field": "origin"})
            await send_with_headers(start)
            await send_with_headers(body)
            return
        try:
            await self.app(scope, receive, send_with_headers)
        except Exception:  # a bug: still a JSON answer with the headers above, never plain text
            log.exception("unhandled error on %s %s", scope.get("method"), path)
            if started[0]:
                raise
            start, body = _json_response(500, {
                "message": "internal error of the service (logged); the request was not completed",
                "field": None})
            await send_with_headers(start)
            await send_with_headers(body)


# ------------------------------------------------------------------------------------------
# Storage failures -> 503 with a message
# ------------------------------------------------------------------------------------------
def storage_problem(exc: BaseException) -> str | None:
    """A sentence for a full disk / read-only / unreachable store, or None for other errors.

    The chain of causes is searched too: SQLite rolls a transaction back by itself on a full
    disk, so what surfaces may be a later "no such savepoint" whose context is the real cause.
    """
    seen = 0
    while exc is not None and seen < 6:
        msg = _storage_problem(exc)
        if msg is not None:
            return msg
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return None


def _storage_problem(exc: BaseException) -> str | None:
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "the disk of the data directory is full; free space (or move CHAINCAL_DATA_DIR) and retry"
    if isinstance(exc, OSError) and exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
        return f"the data directory cannot be written ({exc.strerror}); make it writable and retry"
    text = str(getattr(exc, "orig", None) or exc).lower()
    if "database or disk is full" in text or "disk is full" in text:
        return "the disk of the data directory is full; free space (or move CHAINCAL_DATA_DIR) and retry"
    if "readonly database" in text or "read-only" in text:
        return "the database is read-only (data directory or file not writable); make it writable and retry"
    if "unable to open database file" in text or "disk i/o error" in text:
        return "the database file cannot be opened or written (disk or permissions); check the data directory"
    if "database is locked" in text:
        return "the database is busy (locked by another writer for too long); retry in a moment"
    return None


def install(app: FastAPI, allowed_origins: tuple[str, ...] = ()) -> None:
    """Add the security middleware (outermost) and the 503 handlers for storage failures."""

    async def _storage_error(request: Request, exc: Exception):
        msg = storage_problem(exc)
        if msg is None:
            raise exc
        log.error("storage failure on %s %s: %s", request.method, request.url.path, exc)
        return JSONResponse(status_code=503, headers={"Retry-After": "30"},
                            content={"detail": {"message": msg, "field": "storage"}})

    _document_refusals(app)
    app.add_exception_handler(OperationalError, _storage_error)
    app.add_exception_handler(OSError, _storage_error)
    app.add_middleware(SecurityMiddleware, allowed_origins=tuple(allowed_origins))


def _document_refusals(app: FastAPI) -> None:
    """Declare in the OpenAPI schema what every API operation may answer besides its own
    responses: 401/403 (credentials, role, CSRF, cross-site), 422 (validation), 503 (storage), and
    the two ways to authenticate (bearer token, session cookie + X-CSRF-Token)."""
    build = app.openapi

    def openapi():
        if app.openapi_schema:
            return app.openapi_schema
        spec = build()
        ref = {"$ref": "#/components/schemas/ErrorBody"}
        extra = {"401": "No valid credentials (log in, or send a bearer token)",
                 "403": "Role not allowed, CSRF token missing or wrong, or a cross-site request",
                 "503": "The store cannot be written (disk full, read-only)"}
        for path, ops in spec.get("paths", {}).items():
            if not path.startswith("/api/"):
                continue
            for method, op in ops.items():
                if not isinstance(op, dict) or "responses" not in op:
                    continue
                for code, text in extra.items():
                    if code == "401" and path in ("/api/health", "/api/auth/login", "/api/auth/me"):
                        continue
                    op["responses"].setdefault(code, {"description": text,
                                                      "content": {"application/json": {"schema": ref}}})
                r422 = op["responses"].setdefault("422", {"description": "Validation Error", "content": {
                    "application/json": {"schema": {"$ref": "#/components/schemas/HTTPValidationError"}}}})
                js = r422.setdefault("content", {}).setdefault("application/json", {})
                if "anyOf" not in js.get("schema", {}):
                    # request validation answers FastAPI's list; refusals of the app an ErrorBody
                    js["schema"] = {"anyOf": [ref, {"$ref": "#/components/schemas/HTTPValidationError"}]}
                if method in ("post", "put", "patch"):
                    op["responses"].setdefault("400", {"description": "Malformed request body",
                                                       "content": {"application/json": {"schema": {}}}})
                    op["responses"].setdefault("413", {"description": "Request body over the limit",
                                                       "content": {"application/json": {"schema": ref}}})
        _tuple_items(spec)
        comps = spec.setdefault("components", {})
        schemas = comps.setdefault("schemas", {})
        schemas.setdefault("HTTPValidationError", {
            "title": "HTTPValidationError", "type": "object",
            "properties": {"detail": {"title": "Detail", "type": "array", "items": {"type": "object"}}}})
        comps.setdefault("securitySchemes", {}).update({
            "bearer": {"type": "http", "scheme": "bearer",
                       "description": "API token issued by an admin (chaincal token issue)"},
            "session": {"type": "apiKey", "in": "cookie", "name": "chaincal_session",
                        "description": "browser login (POST /api/auth/login); changes need X-CSRF-Token"}})
        spec["security"] = [{"bearer": []}, {"session": []}, {}]
        app.openapi_schema = spec
        return spec

    app.openapi = openapi


def _tuple_items(node) -> None:
    """OpenAPI 3.1 (JSON Schema 2020-12) spells fixed-length arrays ``prefixItems``; some
    generated schemas say ``items: [...]``, which validators refuse. Rewrite them in place."""
    if isinstance(node, dict):
        items = node.get("items")
        if "prefixItems" in node and isinstance(node["prefixItems"], list) and not isinstance(items, list):
            items = node.pop("prefixItems")
        if isinstance(items, list):
            node.pop("items", None)
            if items and all(x == items[0] for x in items):
                node["items"] = items[0]  # [x, y, z] of one type: the widest-understood spelling
            else:
                node["prefixItems"] = items
            node.setdefault("minItems", len(items))
            node.setdefault("maxItems", len(items))
        for v in node.values():
            _tuple_items(v)
    elif isinstance(node, list):
        for v in node:
            _tuple_items(v)
