"""How deeply a text document nests, measured before it is parsed.

Recursive parsers (``json``, PyYAML, OpenCV's FileStorage) need stack for every level: a small
file nested 200 000 levels deep makes ``json.loads`` raise RecursionError and OpenCV a
SystemError. The readers of chaincal measure the depth first with these functions, which do not
recurse, and refuse a document deeper than :data:`MAX_DEPTH` with a message.
"""

from __future__ import annotations

import re

import numpy as np

#: deepest nesting accepted in a session.json or a camera file (real ones nest 3-6 levels)
MAX_DEPTH = 64

_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.S)
_QUOTED = re.compile(r'"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'')
_COMMENT = re.compile(r"(?m)(^|\s)#.*$")
_XML_TAG = re.compile(r"<(/?)[A-Za-z_][^<>]*?(/?)>")
_SEQ_MARKS = re.compile(r"(?:-[ \t]+)+")
_OPEN, _CLOSE = (ord("["), ord("{")), (ord("]"), ord("}"))


def _bracket_depth(data: bytes, limit: int) -> int:
    """Deepest ``[``/``{`` nesting of ``data`` (strings already removed), counted in 1 MB
    steps without recursion; stops early once past ``limit``."""
    a = np.frombuffer(data, np.uint8)
    depth, best = 0, 0
    for i in range(0, len(a), 1 << 20):
        part = a[i:i + (1 << 20)]
        step = ((part == _OPEN[0]) | (part == _OPEN[1])).astype(np.int32)
        step -= ((part == _CLOSE[0]) | (part == _CLOSE[1]))
        if not step.any():
            continue
        run = np.cumsum(step) + depth
        best = max(best, int(run.max()))
        depth = int(run[-1])
        if best > limit:
            break
    return best


def json_depth(raw: bytes | str, limit: int = MAX_DEPTH) -> int:
    """Deepest array/object nesting of a JSON text (an upper bound once past ``limit``)."""
    data = raw.encode("utf-8", "surrogatepass") if isinstance(raw, str) else raw
    return _bracket_depth(_JSON_STRING.sub(b'""', data), limit)


def text_depth(text: str, limit: int = MAX_DEPTH) -> int:
    """Deepest nesting of a YAML, JSON or XML text: flow brackets ``[ {`` outside quotes, block
    indentation levels (each ``- `` sequence mark counting as one) and XML elements."""
    plain = _COMMENT.sub(" ", _QUOTED.sub('""', text))
    best = _bracket_depth(plain.encode("utf-8", "surrogatepass"), limit)
    indents: list[int] = []
    for line in plain.splitlines():
        body = line.lstrip(" \t")
        if not body:
            continue
        indent = len(line) - len(body)
        while indents and indents[-1] >= indent:
            indents.pop()
        indents.append(indent)
        marks = _SEQ_MARKS.match(body)
        best = max(best, len(indents) + (marks.group(0).count("-") if marks else 0))
        if best > limit:
            return best
    depth = 0
    for m in _XML_TAG.finditer(plain):
        if m.group(2) or m.group(0).startswith(("<?", "<!")):
            continue
        depth += -1 if m.group(1) else 1
        best = max(best, depth)
        if best > limit:
            break
    return best
