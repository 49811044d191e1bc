"""uvicorn's HTTP protocol with a deadline for the request head.

uvicorn closes idle keep-alive connections, but a client that opens a connection and sends its
request line and headers a byte at a time (or never) keeps it open for ever: fifty such
connections stayed open after a minute. :func:`protocol_class` adds a timer, started when a
connection opens and again after each answer, that closes the connection when the request's
headers are not complete within ``CHAINCAL_REQUEST_TIMEOUT_SECONDS``. A body that stops coming
is cut off by :class:`chaincal.service.app.BodyLimitMiddleware` (408).
"""

from __future__ import annotations


def protocol_class(header_timeout: float):
    """An ``asyncio.Protocol`` class for ``uvicorn.run(http=...)`` closing a connection whose
    request head does not arrive within ``header_timeout`` seconds; None when httptools (the
    parser of ``uvicorn[standard]``) is missing, leaving uvicorn's default."""
    try:
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol  # deferred: httptools is optional in uvicorn: without it the default protocol stays
    except ImportError:  # pragma: no cover - uvicorn[standard] is a dependency
        return None

    class HeadDeadlineProtocol(HttpToolsProtocol):
        _head_timer = None

        def _arm(self) -> None:
            self._disarm()
            self._head_timer = self.loop.call_later(header_timeout, self._head_late)

        def _disarm(self) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _head_late(self) -> None:
            self._head_timer = None
            if not self.transport.is_closing():
                self.transport.close()

        def connection_made(self, transport) -> None:
            super().connection_made(transport)
            self._arm()

        def on_headers_complete(self) -> None:
            self._disarm()
            super().on_headers_complete()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm()

        def connection_lost(self, exc) -> None:
            self._disarm()
            super().connection_lost(exc)

    return HeadDeadlineProtocol
