"""Text that cannot be stored: lone UTF-16 surrogates, NUL in query parameters.

JSON may spell ``"\\ud800"`` (half of a surrogate pair), and Python's ``json`` turns it into a
``str`` that no UTF-8 encoder accepts: SQLite, the answer's JSON and every export would fail
later with a 500. :func:`refuse_lone_surrogates` (an app-wide dependency) refuses such a JSON body
with 422 naming the field before any route sees it; bundle imports check their ``session.json``
with :func:`surrogate_path`.
"""

from __future__ import annotations

import email.message
import re

from fastapi import HTTPException, Request
from starlette.requests import HTTPConnection

from ..nesting import MAX_DEPTH, json_depth

_SURROGATE = re.compile("[\ud800-\udfff]")
UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}


def parsed_as_json(content_type: bytes | None) -> bool:
    """Whether FastAPI parses a body with this ``Content-Type`` as JSON: media type
    ``application/json`` or ``application/<anything>+json``, in any spelling of case, with any
    parameters (the rule of ``fastapi.routing``, read with the same ``email`` parser)."""
    if not content_type:
        return False
    msg = email.message.Message()
    msg["content-type"] = content_type.decode("latin-1")
    sub = msg.get_content_subtype()
    return msg.get_content_maintype() == "application" and (sub == "json" or sub.endswith("+json"))


def surrogate_path(doc, path: str = "") -> str | None:
    """The first field path (``chain[0].image``; ``(key)`` for a key) whose text holds a lone
    surrogate, or None."""
    if isinstance(doc, str):
        return (path or "body") if _SURROGATE.search(doc) else None
    if isinstance(doc, dict):
        for k, v in doc.items():
            sub = f"{path}.{k}" if path else str(k)
            if isinstance(k, str) and _SURROGATE.search(k):
                return f"{path or 'body'} (a key)"
            found = surrogate_path(v, sub)
            if found:
                return found
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            found = surrogate_path(v, f"{path}[{i}]")
            if found:
                return found
    return None


def refuse_nul_in_query(request: Request) -> None:
    """422 for a query parameter holding NUL: SQLite ends a LIKE pattern at NUL (``?robot=%00``
    matched every robot) and PostgreSQL refuses the text; no parameter has a use for it."""
    for key, value in request.query_params.multi_items():
        if "\x00" in key or "\x00" in value:
            raise HTTPException(422, detail={
                "message": f"query parameter {key!r} holds a NUL character (%00); send text without it",
                "field": key.replace("\x00", "")})


async def refuse_lone_surrogates(request: HTTPConnection) -> None:
    """422 for a JSON request body nested deeper than :data:`chaincal.nesting.MAX_DEPTH` (before
    it is parsed) or whose text holds a lone surrogate (app-wide dependency; websockets pass)."""
    if isinstance(request, Request):
        refuse_nul_in_query(request)
    if not isinstance(request, Request) or request.method not in UNSAFE \
            or not parsed_as_json(request.headers.get("content-type", "").encode("latin-1")):
        return
    depth = json_depth(await request.body())
    if depth > MAX_DEPTH:
        raise HTTPException(422, detail={
            "message": f"the JSON body nests more than {MAX_DEPTH} levels of arrays and objects (at "
                       f"least {depth}); no request of this API nests that deep", "field": "body"})
    try:
        doc = await request.json()  # parsed once: Starlette keeps it for the route
    except Exception:  # noqa: BLE001 - malformed JSON is FastAPI's own 422/400
        return
    bad = surrogate_path(doc)
    if bad is not None:
        raise HTTPException(422, detail={
            "message": f"{bad}: the text holds a lone UTF-16 surrogate (\\ud800-\\udfff), which is not a "
                       "character; send valid Unicode text", "field": bad})
