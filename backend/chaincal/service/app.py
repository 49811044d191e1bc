"""The FastAPI application: routers under ``/api``, refusals as JSON, the front end at ``/``.

:func:`create_app` builds the app for a :class:`~chaincal.service.settings.Settings`. On start
it runs the migrations, re-queues jobs whose worker died, and starts the worker pool; on stop it
hands unfinished jobs back to the queue.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from pathlib import Path

from fastapi import Depends, FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from sqlalchemy.exc import DataError
from starlette.exceptions import HTTPException as StarletteHTTPException

from .. import __version__
from ..errors import ChaincalError
from . import auth, security
from .audit import AuditMiddleware
from .db import Database, migrate
from .errors import ServiceError, from_core
from .jobs import WorkerPool
from .routers import (bundles, calibration, catalog, downloads, guidance, images, jobs, planner, results,
                      sessions, studies, users, viewer)
from .settings import Settings
from .textcheck import refuse_lone_surrogates

log = logging.getLogger("chaincal.service")
STATIC_DIR = Path(__file__).resolve().parents[1] / "static"

FALLBACK_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>chaincal</title>
<style>body{font-family:system-ui,sans-serif;max-width:46rem;margin:3rem auto;padding:0 1rem;
line-height:1.5}code{background:#eee;padding:0 .25em}</style></head><body>
<h1>chaincal service</h1>
<p>The API is running (version %(version)s). The browser front end is not built into this
installation (<code>backend/chaincal/static/</code> is missing); build it from the
repository root with <code>npm ci &amp;&amp; npm run build</code> (or <code>bash scripts/install.sh</code>)
to get the wizard here.</p>
<ul>
<li><a href="/docs">Interactive API documentation</a> (OpenAPI: <a href="/openapi.json">/openapi.json</a>)</li>
<li><a href="/api/sessions">Sessions</a>, <a href="/api/jobs">jobs</a>, <a href="/api/results">results</a></li>
</ul></body></html>
"""


class BodyLimitMiddleware:
    """Refuse request bodies over ``limit`` bytes with 413 before they are buffered, and bodies
    that stop coming for ``timeout`` seconds with 408.

    A declared ``Content-Length`` over the limit is refused at once (the body is drained so the
    client can read the answer); a streamed body is counted and cut off when it passes the limit.
    While more of the body is expected, each part must arrive within ``timeout`` seconds
    (``CHAINCAL_REQUEST_TIMEOUT_SECONDS``): a client that announces a body and sends it slowly or
    not at all does not hold a connection and a worker for ever.
    """

    def __init__(self, app, limit: int, timeout: float = 30.0):
        self.app = app
        self.limit = limit
        self.timeout = timeout

    async def _refuse(self, send) -> None:
        await self._answer(send, 413, {
            "message": f"the request body is larger than the limit of {self.limit} bytes "
                       "(CHAINCAL_MAX_UPLOAD_BYTES); send a smaller file",
            "field": "file", "limit": self.limit})

    @staticmethod
    async def _answer(send, status: int, detail: dict) -> None:
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await self._drain(receive, more=True)
            return await self._refuse(send)
        state = {"total": 0, "exceeded": False, "late": False, "started": False, "more": True}

        async def limited_receive():
            if state["exceeded"] or state["late"]:
                return {"type": "http.disconnect"}
            if state["more"]:
                try:
                    msg = await asyncio.wait_for(receive(), self.timeout)
                except asyncio.TimeoutError:
                    state["late"] = True
                    return {"type": "http.disconnect"}
            else:  # the body is complete: waiting for a disconnect (streamed answers) is fine
                msg = await receive()
            if msg["type"] == "http.request":
                state["more"] = bool(msg.get("more_body"))
                state["total"] += len(msg.get("body", b""))
                if state["total"] > self.limit:
                    state["exceeded"] = True
                    return {"type": "http.disconnect"}
            return msg

        async def guarded_send(msg):
            if state["exceeded"] or state["late"]:
                return
            if msg["type"] == "http.response.start":
                state["started"] = True
            await send(msg)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except Exception:
            if not (state["exceeded"] or state["late"]):
                raise
        if state["late"] and not state["started"]:
            await self._answer(send, 408, {
                "message": f"the request body stopped arriving for {self.timeout:g} s "
                           "(CHAINCAL_REQUEST_TIMEOUT_SECONDS); send it again", "field": "body"})
        elif state["exceeded"] and not state["started"]:
            await self._drain(receive, more=state["more"])
            await self._refuse(send)

    async def _drain(self, receive, more: bool) -> None:
        """Read and drop the rest of the body (bounded) so the client gets to read the answer."""
        drained = 0
        while more and drained < 4 * self.limit + 2**20:
            msg = await receive()
            if msg["type"] != "http.request":
                break
            drained += len(msg.get("body", b""))
            more = bool(msg.get("more_body"))


ECHO_CHARS = 2000  # a validation error echoes about this many characters of the input at most


def echo_input(v, left: list[int] | None = None):
    """What a validation error echoes of the input: JSON, and about :data:`ECHO_CHARS`
    characters at most (a 150 MB body is not copied into the answer). Texts, lists and objects
    are cut where the budget ``left`` (a one-element list, decreased) runs out, saying how much
    more there was; NaN and infinity become strings."""
    left = [ECHO_CHARS] if left is None else left
    if isinstance(v, float) and not math.isfinite(v):
        v = str(v)
    if v is None or isinstance(v, (bool, int, float)):
        left[0] -= 8
        return v
    if isinstance(v, (str, bytes)):
        text = v if isinstance(v, str) else v[:4 * ECHO_CHARS].decode("utf-8", "replace")
        keep = max(0, min(len(text), left[0], 200))
        left[0] -= keep + 2
        return text[:keep] + (f"... ({len(v)} in all)" if len(v) > keep else "")
    if isinstance(v, dict):
        out: dict = {}
        for k, x in v.items():
            if left[0] <= 0:
                out["..."] = f"{len(v) - len(out)} more fields"
                break
            left[0] -= len(str(k)) + 4
            out[str(k)[:200]] = echo_input(x, left)
        return out
    if isinstance(v, (list, tuple)):
        items: list = []
        for x in v:
            if left[0] <= 0:
                items.append(f"... {len(v) - len(items)} more items")
                break
            items.append(echo_input(x, left))
        return items
    return echo_input(str(v), left)


def validation_errors(errors) -> list[dict]:
    """FastAPI's validation errors with the echoed input (``input``, ``ctx``) bounded."""
    out = []
    for e in list(errors)[:50]:
        d = {k: (echo_input(v) if k in ("input", "ctx") else v) for k, v in e.items()}
        out.append(jsonable_encoder(d))
    return out


# -- error handlers: every refusal is a 4xx JSON body {"detail": {"message", "field", ...}} -------

async def _service_error(request: Request, exc: ServiceError):
    return JSONResponse(status_code=exc.status_code, content={"detail": exc.detail()})


async def _validation_error(request: Request, exc: RequestValidationError):
    return JSONResponse(status_code=422, content={"detail": validation_errors(exc.errors())})


async def _http_error(request: Request, exc: StarletteHTTPException):
    # Starlette's own refusals (a malformed multipart body: 400) say a string; every answer
    # of the API is the documented object {"message", "field"}
    if exc.status_code in (204, 304) or exc.status_code < 200:
        return Response(status_code=exc.status_code, headers=getattr(exc, "headers", None))
    detail = exc.detail
    if not isinstance(detail, dict):
        detail = {"message": str(detail), "field": "body" if exc.status_code == 400 else None}
    return JSONResponse(status_code=exc.status_code, content={"detail": detail},
                        headers=getattr(exc, "headers", None))


def _id_out_of_range(request: Request, limit: int) -> JSONResponse | None:
    # an integer id beyond the store's range cannot exist: answer like an unknown id
    big = [k for k, v in request.path_params.items()
           if str(v).lstrip("-").isdigit() and abs(int(v)) > limit]
    if not big:
        return None
    return JSONResponse(status_code=404, content={"detail": {
        "message": f"no such {big[0]}: {request.path_params.get(big[0], '')} is out of range",
        "field": big[0]}})


async def _overflow(request: Request, exc: OverflowError):
    # SQLite: beyond 64 bits
    return _id_out_of_range(request, 2**63 - 1) or JSONResponse(status_code=404, content={
        "detail": {"message": "no such id: out of range", "field": None}})


async def _data_error(request: Request, exc: DataError):
    # PostgreSQL: an id beyond its 32-bit integer columns, or a value it cannot hold
    return _id_out_of_range(request, 2**31 - 1) or JSONResponse(status_code=422, content={
        "detail": {"message": "a value the database cannot store "
                              f"({str(exc.orig).splitlines()[0][:200]}); correct it and retry",
                   "field": None}})


async def _unencodable_text(request: Request, exc: UnicodeEncodeError):
    # a lone surrogate that reached storage or an answer by a way textcheck does not watch,
    # or a text that a header (Latin-1) cannot carry
    bad = exc.object[exc.start:exc.end] if isinstance(exc.object, str) else ""
    if bad and all("\ud800" <= c <= "\udfff" for c in bad):
        message = ("a text holds a character that cannot be stored (a lone UTF-16 surrogate such "
                   "as \\ud800); send valid Unicode text")
    else:
        message = (f"the text {bad!r} cannot be written as {exc.encoding} (where it was to go, e.g. "
                   "a header of the answer); use other characters")
    return JSONResponse(status_code=422, content={"detail": {"message": message, "field": "body"}})


async def _core_error(request: Request, exc: ChaincalError):
    e = from_core(exc)
    return JSONResponse(status_code=e.status_code, content={"detail": e.detail()})


ERROR_HANDLERS = {
    ServiceError: _service_error,
    RequestValidationError: _validation_error,
    StarletteHTTPException: _http_error,
    OverflowError: _overflow,
    DataError: _data_error,
    UnicodeEncodeError: _unencodable_text,
    ChaincalError: _core_error,  # the core's bad input, mapped by errors.from_core
}

ROUTERS = (
    bundles.router, sessions.router, images.router, jobs.router, results.router, catalog.router,
    downloads.router, studies.router, viewer.router, planner.router, guidance.router,
    users.router,  # accounts, tokens, login, audit trail
    calibration.router,  # camera calibration from plate images, printable boards
)
"""Every router, mounted under ``/api`` in this order (the order routes are matched in)."""


def create_app(settings: Settings | None = None, *, workers: int | None = None,
               run_migrations: bool = True, static_dir: Path | None = None) -> FastAPI:
    """Build the service.

    Parameters
    ----------
    settings : defaults to :class:`Settings` from the environment.
    workers : worker threads (default ``settings.workers``); 0 leaves jobs to ``chaincal worker``.
    run_migrations : upgrade the database to head on start-up.
    static_dir : built front end served at ``/`` (default ``chaincal/static``).
    """
    settings = settings or Settings()
    n_workers = settings.workers if workers is None else workers

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        if run_migrations:
            migrate(settings)
        dbm = Database(settings)
        pool = WorkerPool(dbm, n_workers, name="server")
        pool.start()
        app.state.dbm = dbm
        app.state.pool = pool
        log.info("chaincal service: data %s, %d worker thread(s)", settings.data_dir, n_workers)
        try:
            yield
        finally:
            viewers = getattr(app.state, "viewers", None)
            if viewers is not None:  # the viser 3D views
                viewers.close()
            pool.shutdown()
            dbm.dispose()

    app = FastAPI(
        title="chaincal",
        version=__version__,
        summary="Laser-tracker-assisted camera-to-robot calibration through a chain of ChArUco plates",
        description=("Every step of a calibration is an API call: create a session, upload chain "
                     "images and see the plates found, enter tracker readings, upload robot captures "
                     "with their poses, add evaluation shots, run, fetch results. Refusals are 4xx "
                     "JSON bodies `{\"detail\": {\"message\", \"field\", ...}}`. See docs/service.md."),
        lifespan=lifespan,
        docs_url=None,  # /docs below: Swagger UI from the build, no CDN
        # who is asking, CSRF, role (service/auth.py); text that cannot be stored (textcheck.py)
        dependencies=[Depends(auth.guard), Depends(refuse_lone_surrogates)],
        exception_handlers=ERROR_HANDLERS,
    )
    app.state.settings = settings

    for r in ROUTERS:
        app.include_router(r, prefix="/api")

    @app.api_route("/api/{path:path}", methods=["GET", "POST", "PUT", "PATCH", "DELETE"],
                   include_in_schema=False)
    async def _api_unknown(path: str):
        return JSONResponse(status_code=404, content={"detail": {
            "message": f"no API endpoint /api/{path}; see /docs for the endpoints", "field": "path"}})

    _mount_front_end(app, static_dir or STATIC_DIR)
    app.add_middleware(AuditMiddleware)
    app.add_middleware(BodyLimitMiddleware, limit=settings.max_upload_bytes,
                       timeout=settings.request_timeout_seconds)
    app.add_middleware(auth.AuthGate)  # credentials before any body is read

    security.install(app, tuple(o.strip() for o in settings.allowed_origins.split(",") if o.strip()))
    return app


SWAGGER_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>chaincal API</title>
<link rel="stylesheet" href="/swagger/swagger-ui.css"></head>
<body><div id="swagger-ui"></div>
<script src="/swagger/swagger-ui-bundle.js"></script>
<script src="/swagger/init.js"></script></body></html>
"""


def _mount_front_end(app: FastAPI, static: Path) -> None:
    """Serve the built single-page front end: files as they are, any other path -> index.html;
    ``/docs``: Swagger UI from the build's ``swagger/`` (FastAPI's CDN page without a build)."""
    index = static / "index.html"

    @app.get("/docs", include_in_schema=False)
    async def _swagger_ui():
        if (static / "swagger" / "swagger-ui-bundle.js").is_file():
            return HTMLResponse(SWAGGER_PAGE, headers={"Cache-Control": "no-cache"})

        return get_swagger_ui_html(openapi_url="/openapi.json", title="chaincal API")

    @app.get("/{path:path}", include_in_schema=False)
    async def _front_end(path: str):
        if static.is_dir() and index.is_file():
            if path:
                f = (static / path).resolve()
                if static.resolve() in f.parents and f.is_file():
                    hashed = path.startswith("assets/")  # Vite's content-hashed build output
                    return FileResponse(f, headers={"Cache-Control": "public, max-age=31536000, immutable"
                                                    if hashed else "no-cache"})
            return FileResponse(index, headers={"Cache-Control": "no-cache"})
        return HTMLResponse(FALLBACK_PAGE % {"version": __version__})
