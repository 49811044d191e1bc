"""The 3D view of open sessions: a pool of viser servers, one per session being viewed.

Each server is created on first use, bound to ``127.0.0.1`` on a free port (never reachable from
outside; the service proxies its page and websocket under ``/api/sessions/{id}/viewer/``, see
:mod:`chaincal.service.routers.viewer`), and filled with :func:`chaincal.scene3d.build_scene` from
the session's newest result. A monitor thread

- rebuilds the scene of a server whose session got a newer result (a job finished, in this
  process or in a separate worker: the database is polled, so it works for both); connected
  clients receive the new scene at once;
- closes servers nobody has looked at for ``idle_seconds`` (no open websocket, no request).

At most ``max_servers`` servers run; beyond that the least recently used idle one is closed, and
if every server is in use the request is refused (503). A session without a result gets a scene
with the tracker frame and a label saying so.

Only the service reaches a viser server: it listens on 127.0.0.1 and answers every HTTP request and
websocket handshake that lacks this process's secret :data:`VIEWER_KEY` (header
:data:`VIEWER_KEY_HEADER`, sent by the proxying routes) with 403, so another local program or a web
page that found the port (browsers open websockets to any origin) gets nothing
(:func:`_require_key_on_viser_servers`).

Settings (environment): ``CHAINCAL_VIEWER_IDLE_SECONDS`` (default 300),
``CHAINCAL_VIEWER_MAX_SERVERS`` (default 16), ``CHAINCAL_VIEWER_POLL_SECONDS`` (default 2).
"""

from __future__ import annotations

import hmac
import http
import logging
import math
import os
import secrets
import threading
import time
from dataclasses import dataclass, field

from sqlalchemy import func, select

from . import models as m
from .db import Database
from .errors import ServiceError
from .store import load_session, result_context

log = logging.getLogger("chaincal.viewer")


#: Secret of this process that every request to a viser server must carry (see the module doc).
VIEWER_KEY = secrets.token_urlsafe(32)
VIEWER_KEY_HEADER = "X-Chaincal-Viewer-Key"


def _require_key_on_viser_servers() -> None:
    """Make every websockets server of this process (viser's, the only ones) refuse requests
    without :data:`VIEWER_KEY` (403).

    viser offers no hook for this; it starts its server with ``websockets.asyncio.server.serve``
    and a ``process_request`` that serves its client files. That call is wrapped (once) so the key
    is checked first and viser's own ``process_request`` runs after it.
    """
    import websockets.asyncio.server as ws_server  # deferred: websockets only when a 3D viewer starts

    orig = ws_server.serve
    if getattr(orig, "_chaincal_keyed", False):
        return

    def serve(handler, *args, process_request=None, **kwargs):
        def check(connection, request):
            sent = request.headers.get(VIEWER_KEY_HEADER, "")
            if not hmac.compare_digest(sent.encode("utf-8", "surrogateescape"), VIEWER_KEY.encode()):
                return connection.respond(http.HTTPStatus.FORBIDDEN,
                                          "this 3D view is reached through the chaincal service only\n")
            return process_request(connection, request) if process_request is not None else None

        return orig(handler, *args, process_request=check, **kwargs)

    serve._chaincal_keyed = True
    ws_server.serve = serve


class ViewerBusy(ServiceError):
    """Every viewer slot is in use (503)."""

    status_code = 503


@dataclass
class ViewerEntry:
    """One viser server of a session."""

    session_id: int
    server: object
    port: int
    result_id: int | None = None
    info: dict = field(default_factory=dict)
    last_used: float = field(default_factory=time.monotonic)
    connections: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)
    error: str | None = None

    def touch(self) -> None:
        self.last_used = time.monotonic()


def _collapse_panel(server) -> None:
    """Start with viser's control panel minimised: embedded at 1024x768 it would cover a third of
    the scene (the operator can open it from its title bar)."""
    try:
        server.gui.main_panel.minimize()
    except AttributeError:  # viser without panel placement (< 1.1): keep its default
        pass


class ViewerPool:
    """viser servers by session id (thread-safe).

    Parameters
    ----------
    dbm : the service database.
    idle_seconds, max_servers, poll_seconds : see the module docstring.
    """

    def __init__(self, dbm: Database, idle_seconds: float | None = None, max_servers: int | None = None,
                 poll_seconds: float | None = None):
        env = os.environ.get
        self.dbm = dbm
        self.idle_seconds = float(idle_seconds if idle_seconds is not None
                                  else env("CHAINCAL_VIEWER_IDLE_SECONDS", "300"))
        self.max_servers = int(max_servers if max_servers is not None
                               else env("CHAINCAL_VIEWER_MAX_SERVERS", "16"))
        self.poll_seconds = float(poll_seconds if poll_seconds is not None
                                  else env("CHAINCAL_VIEWER_POLL_SECONDS", "2"))
        self._entries: dict[int, ViewerEntry] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._monitor = threading.Thread(target=self._run, name="chaincal-viewer-monitor", daemon=True)
        self._monitor.start()

    # -------------------------------------------------------------------------------------
    def acquire(self, session_id: int) -> ViewerEntry:
        """The server of a session, created and filled if needed, its scene up to date.

        Blocking (starts a server, decodes thumbnails): call it from a worker thread.

        Raises
        ------
        NotFound
            No such session.
        ViewerBusy
            ``max_servers`` servers are all in use.
        """
        with self.dbm.read() as db:
            load_session(db, session_id)
            latest = self._latest(db, [session_id]).get(session_id)
        with self._lock:
            entry = self._entries.get(session_id)
            if entry is None:
                self._make_room()
                entry = ViewerEntry(session_id, None, 0, result_id=-1)
                self._entries[session_id] = entry
            entry.touch()
        with entry.lock:
            if entry.server is None:
                import viser  # deferred: viser (~1 s) only when a 3D viewer starts

                _require_key_on_viser_servers()
                entry.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
                entry.port = entry.server.get_port()
                entry.server.scene.set_up_direction("+z")
                log.info("viewer: session %s on 127.0.0.1:%s", session_id, entry.port)
            if entry.result_id != latest:
                self._fill(entry, latest)
        return entry

    def connected(self, entry: ViewerEntry, delta: int) -> None:
        with self._lock:
            entry.connections += delta
            entry.touch()

    def status(self) -> list[dict]:
        with self._lock:
            return [{"session_id": e.session_id, "port": e.port, "result_id": e.result_id,
                     "connections": e.connections, "idle_s": round(time.monotonic() - e.last_used, 1),
                     "error": e.error} for e in self._entries.values()]

    def close(self) -> None:
        """Stop the monitor and every server."""
        self._stop.set()
        with self._lock:
            entries = list(self._entries.values())
            self._entries.clear()
        for e in entries:
            self._stop_server(e)
        self._monitor.join(timeout=5)

    # -------------------------------------------------------------------------------------
    @staticmethod
    def _latest(db, session_ids) -> dict[int, int]:
        if not session_ids:
            return {}
        rows = db.execute(select(m.Result.session_id, func.max(m.Result.id))
                          .where(m.Result.session_id.in_(list(session_ids)))
                          .group_by(m.Result.session_id)).all()
        return {sid: rid for sid, rid in rows}

    def _fill(self, entry: ViewerEntry, result_id: int | None) -> None:
        """(Re)build the scene of an entry (its lock held)."""
        from ..scene3d import build_scene  # deferred: the 3D scene (scene3d) loads on the first scene page; the service starts without it

        scene = entry.server.scene
        try:
            if result_id is None:
                scene.reset()
                scene.add_frame("/tcs", axes_length=0.3, axes_radius=0.012)
                scene.add_label("/labels/tcs", "TCS", position=(0.0, 0.0, 0.0))
                scene.add_label("/labels/no-result", f"session {entry.session_id} has no result yet: "
                                "run it and the view updates", position=(0.0, 0.0, 0.4))
                entry.info = {"frames": 1, "frustums": 0, "plates": 0, "nests": 0, "rays": 0}
            else:
                ctx = result_context(self.dbm, session_id=entry.session_id, result_id=result_id)
                if ctx.bundle is None:
                    raise RuntimeError("the inputs of the result are no longer stored")
                entry.info = build_scene(entry.server, ctx.bundle, ctx.document, ctx.images)
                self._frame_camera(entry, ctx)
            entry.error = None
            _collapse_panel(entry.server)
        except Exception as e:  # the view must not take the service down
            log.exception("viewer: session %s result %s: scene not built", entry.session_id, result_id)
            entry.error = f"{type(e).__name__}: {e}"
            scene.reset()
            scene.add_label("/labels/error", f"3D view unavailable: {entry.error}"[:300],
                            position=(0.0, 0.0, 0.0))
        entry.result_id = result_id

    @staticmethod
    def _frame_camera(entry: ViewerEntry, ctx) -> None:
        """Point the initial camera of new clients at the plates and cameras, as the exported
        page (:func:`chaincal.scene3d.scene_view`; the labels are laid out for that view)."""
        from ..scene3d import scene_view  # deferred: the 3D scene (scene3d) loads on the first scene page; the service starts without it

        try:
            view = scene_view(ctx.bundle, ctx.document)
        except Exception:  # pragma: no cover - a default view is fine
            return
        cam = entry.server.initial_camera
        cam.fov = math.radians(view["fov_deg"])
        cam.up = tuple(view["up"])
        cam.look_at = tuple(view["look_at"])
        cam.position = tuple(view["position"])

    def _make_room(self) -> None:
        """Close the least recently used idle server if the pool is full (pool lock held)."""
        if len(self._entries) < self.max_servers:
            return
        idle = [e for e in self._entries.values() if e.connections == 0]
        if not idle:
            raise ViewerBusy(f"all {self.max_servers} 3D views are in use; close one or try again later "
                             "(CHAINCAL_VIEWER_MAX_SERVERS)", field="session_id")
        victim = min(idle, key=lambda e: e.last_used)
        del self._entries[victim.session_id]
        threading.Thread(target=self._stop_server, args=(victim,), daemon=True).start()

    @staticmethod
    def _stop_server(e: ViewerEntry) -> None:
        with e.lock:
            if e.server is not None:
                try:
                    e.server.stop()
                except Exception:  # pragma: no cover
                    log.exception("viewer: stopping the server of session %s", e.session_id)
                e.server = None

    def _run(self) -> None:
        while not self._stop.wait(self.poll_seconds):
            try:
                self._tick()
            except Exception:  # pragma: no cover - keep monitoring
                log.exception("viewer: monitor")

    def _tick(self) -> None:
        now = time.monotonic()
        with self._lock:
            expired = [e for e in self._entries.values()
                       if e.connections == 0 and now - e.last_used > self.idle_seconds]
            for e in expired:
                del self._entries[e.session_id]
            live = list(self._entries.values())
        for e in expired:
            log.info("viewer: session %s idle, closing", e.session_id)
            self._stop_server(e)
        if not live:
            return
        with self.dbm.read() as db:
            latest = self._latest(db, [e.session_id for e in live])
        for e in live:
            if e.server is not None and e.result_id != latest.get(e.session_id) and e.result_id != -1:
                with e.lock:
                    if e.server is not None and e.result_id != latest.get(e.session_id):
                        log.info("viewer: session %s has result %s, rebuilding", e.session_id,
                                 latest.get(e.session_id))
                        self._fill(e, latest.get(e.session_id))


def pool_of(app) -> ViewerPool:
    """The application's viewer pool (created on first use; closed at shutdown)."""
    pool = getattr(app.state, "viewers", None)
    if pool is None:
        with _POOL_LOCK:
            pool = getattr(app.state, "viewers", None)
            if pool is None:
                pool = app.state.viewers = ViewerPool(app.state.dbm)
    return pool


_POOL_LOCK = threading.Lock()
