"""The 3D view of a session on the service's own origin: viser's page and websocket, proxied.

- ``GET /api/sessions/{id}/viewer/`` (and any path below it) is fetched from the session's viser
  server (:mod:`chaincal.service.viewer`) and returned unchanged. viser's client is one
  self-contained ``index.html`` that derives its websocket address from the page address
  (``ws[s]://<host>/api/sessions/{id}/viewer``), so nothing needs rewriting, and it works behind
  one port, a reverse proxy (which must pass websocket upgrades) and https.
- ``WS /api/sessions/{id}/viewer`` (also ``.../viewer/`` and ``.../viewer/ws``) relays frames
  both ways between the browser and the viser server, with viser's subprotocol
  (``viser-v<version>``).
- ``GET /api/viewers`` lists the running viewer servers.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

import httpx
from fastapi import APIRouter, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.concurrency import run_in_threadpool
from starlette.websockets import WebSocketDisconnect

from .. import schemas as s
from ..errors import NotFound, ServiceError
from ..viewer import VIEWER_KEY, VIEWER_KEY_HEADER, pool_of

log = logging.getLogger("chaincal.viewer")
router = APIRouter(tags=["3D view"])
ERR = {404: {"model": s.ErrorBody}, 503: {"model": s.ErrorBody}}


class BadGateway(ServiceError):
    status_code = 502


PASS_HEADERS = ("content-type", "content-encoding", "content-length")


@router.get("/viewers", summary="Running 3D-view servers (one per session being viewed)")
def viewers(request: Request) -> list[dict]:
    return pool_of(request.app).status()


@router.get("/sessions/{session_id}/viewer", include_in_schema=False)
async def viewer_redirect(session_id: int, request: Request) -> Response:
    q = request.url.query
    return RedirectResponse("viewer/" + (f"?{q}" if q else ""), status_code=307)


@router.get("/sessions/{session_id}/viewer/{path:path}", responses=ERR,
            summary="The session's 3D view (viser's page, proxied; embed it in an iframe)")
async def viewer_page(session_id: int, path: str, request: Request) -> Response:
    if any(ord(ch) < 32 or ch in "\\?#" for ch in path) or ".." in path.split("/"):
        raise NotFound(f"the 3D view has no file {path!r}", field="path")
    pool = pool_of(request.app)
    entry = await run_in_threadpool(pool.acquire, session_id)
    headers = {"accept-encoding": request.headers.get("accept-encoding", "identity"),
               VIEWER_KEY_HEADER: VIEWER_KEY}
    try:
        async with httpx.AsyncClient(timeout=30, trust_env=False) as c:
            async with c.stream("GET", f"http://127.0.0.1:{entry.port}/{path}",
                                params=dict(request.query_params), headers=headers) as r:
                body = b"".join([chunk async for chunk in r.aiter_raw()])
                out = {k: v for k, v in r.headers.items() if k.lower() in PASS_HEADERS}
                status = r.status_code
    except (httpx.HTTPError, httpx.InvalidURL) as e:
        raise BadGateway(f"the 3D view of session {session_id} did not answer ({e})",
                           field="session_id") from None
    finally:
        entry.touch()
    if status == 404:
        raise NotFound(f"the 3D view has no file {path!r}", field="path")
    out["cache-control"] = "no-cache"
    out.pop("content-length", None)
    return Response(body, status_code=status, headers=out)


async def _relay(websocket: WebSocket, session_id: int) -> None:
    import websockets  # deferred: websockets only for the 3D viewer's relay

    pool = pool_of(websocket.app)
    try:
        entry = await run_in_threadpool(pool.acquire, session_id)
    except ServiceError as e:
        await websocket.close(code=1008 if e.status_code == 404 else 1013, reason=e.message[:120])
        return
    protocols = list(websocket.scope.get("subprotocols") or [])
    try:
        upstream = await websockets.connect(f"ws://127.0.0.1:{entry.port}", subprotocols=protocols or None,
                                            max_size=None, compression=None, open_timeout=10,
                                            ping_interval=None, proxy=None,
                                            additional_headers={VIEWER_KEY_HEADER: VIEWER_KEY})
    except Exception as e:  # noqa: BLE001 - any failure to reach viser
        log.warning("viewer: session %s: cannot reach the viser server: %s", session_id, e)
        await websocket.close(code=1011, reason="3D view unavailable")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    pool.connected(entry, +1)

    async def to_viser() -> None:
        while True:
            msg = await websocket.receive()
            if msg["type"] == "websocket.disconnect":
                return
            if msg.get("bytes") is not None:
                await upstream.send(msg["bytes"])
            elif msg.get("text") is not None:
                await upstream.send(msg["text"])

    async def to_browser() -> None:
        async for data in upstream:
            if isinstance(data, bytes):
                await websocket.send_bytes(data)
            else:
                await websocket.send_text(data)
            entry.touch()

    tasks = [asyncio.create_task(to_viser()), asyncio.create_task(to_browser())]
    try:
        done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for t in pending:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, Exception):
                await t
    finally:
        pool.connected(entry, -1)
        with contextlib.suppress(Exception):
            await upstream.close()
        with contextlib.suppress(Exception):
            await websocket.close()


@router.websocket("/sessions/{session_id}/viewer")
async def viewer_ws(websocket: WebSocket, session_id: int) -> None:
    await _relay(websocket, session_id)


@router.websocket("/sessions/{session_id}/viewer/")
async def viewer_ws_slash(websocket: WebSocket, session_id: int) -> None:
    await _relay(websocket, session_id)


@router.websocket("/sessions/{session_id}/viewer/ws")
async def viewer_ws_named(websocket: WebSocket, session_id: int) -> None:
    await _relay(websocket, session_id)
