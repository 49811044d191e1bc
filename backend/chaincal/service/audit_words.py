"""The audit trail in words: what happened ("capture 2 added", "job 5 failed: <message>") and who
(a user's name, a token's name, the worker), from the rows :mod:`.audit` records.

Numbers of list items are 1-based as the wizard shows them (capture 1 is index 0).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

S = "/api/sessions/{session_id}"


def _n(d: dict, key: str = "index") -> str:
    """The 1-based item number from the path parameter or the answer, or '' when unknown."""
    v = (d.get("params") or {}).get(key)
    if v is None:
        v = (d.get("answer") or {}).get(key)
    try:
        return f" {int(v) + 1}"
    except (TypeError, ValueError):
        return ""


def _body(d: dict) -> dict:
    b = d.get("body")
    return b if isinstance(b, dict) else {}


def _readings(d: dict) -> str:
    rs = [r for r in _body(d).get("readings") or [] if isinstance(r, dict)]
    names = ", ".join(str(r.get("point_name")) for r in rs)
    units = sorted({str(r.get("units") or "mm") for r in rs})
    return f"tracker readings of nest{'s' if len(rs) != 1 else ''} {names} stored ({', '.join(units)})" if rs \
        else "tracker readings stored"


def _run(d: dict) -> str:
    a = d.get("answer") or {}
    if a.get("created") is False:
        return f"run requested again: job {a.get('job_id')} was still {a.get('state')}, no new job"
    return f"run requested (job {a['job_id']})" if a.get("job_id") is not None else "run requested"


def _finalise(d: dict) -> str:
    b = _body(d)
    out = "finalised"
    if b.get("override_reason"):
        out += f" despite failing checks: {b['override_reason']}"
    if b.get("note"):
        out += f" (note: {b['note']})"
    return out


def _chain(d: dict) -> str:
    b = _body(d)
    plates = b.get("plates")
    what = f"chain image{_n(d)} added"
    if isinstance(plates, list) and len(plates) == 2:
        what += f" ({plates[0]}–{plates[1]}"
        what += f", {b['filename']})" if b.get("filename") else ")"
    return what


def _target(whose: str, d: dict) -> str:
    b = _body(d)
    return (f"guidance target of the {whose} set to {b.get('translation_mm')} mm / "
            f"{b.get('rotation_deg')}°")


def _camera(d: dict) -> str:
    return f"camera {(d.get('params') or {}).get('key', '')} set".replace("  ", " ")


WORDS: dict[tuple[str, str], Callable[[dict], str]] = {
    ("POST", "/api/sessions"): lambda d: "session created",
    ("PATCH", S): lambda d: "session details changed",
    ("PUT", S + "/cameras/{key}"): _camera,
    ("POST", S + "/chain"): _chain,
    ("DELETE", S + "/chain/{index}"): lambda d: f"chain image{_n(d)} removed",
    ("PUT", S + "/nests"): lambda d: "nest positions in the reference plate set",
    ("PUT", S + "/nest-stereo"): lambda d: "stereo nest measurement set",
    ("POST", S + "/nest-stereo/images"): lambda d: f"stereo image{_n(d)} added",
    ("DELETE", S + "/nest-stereo/images/{index}"): lambda d: f"stereo image{_n(d)} removed",
    ("POST", S + "/tracker/nests"): _readings,
    ("DELETE", S + "/tracker/nests/{name}"):
        lambda d: f"tracker reading of nest {(d.get('params') or {}).get('name', '?')} removed",
    ("POST", S + "/captures"): lambda d: f"capture{_n(d)} added",
    ("PATCH", S + "/captures/{index}"): lambda d: f"robot pose of capture{_n(d)} changed",
    ("DELETE", S + "/captures/{index}"): lambda d: f"capture{_n(d)} removed",
    ("POST", S + "/heading-readings"): lambda d: "heading-alignment reading added",
    ("PUT", S + "/evaluation"): lambda d: "evaluation reference point set",
    ("POST", S + "/evaluation/shots"): lambda d: f"evaluation shot{_n(d)} added",
    ("PATCH", S + "/evaluation/shots/{index}"): lambda d: f"evaluation shot{_n(d)} changed",
    ("DELETE", S + "/evaluation/shots/{index}"): lambda d: f"evaluation shot{_n(d)} removed",
    ("POST", S + "/run"): _run,
    ("POST", S + "/finalise"): _finalise,
    ("POST", S + "/revisions"): lambda d: f"revision created (session {(d.get('answer') or {}).get('id', '?')})",
    ("POST", "/api/bundles"): lambda d: "bundle imported",
    ("PUT", S + "/target"): lambda d: _target("session", d),
    ("DELETE", S + "/target"): lambda d: "guidance target of the session cleared",
    ("PUT", "/api/robots/{robot_id}/target"): lambda d: _target("robot", d),
    ("DELETE", "/api/robots/{robot_id}/target"): lambda d: "guidance target of the robot cleared",
}


def who(row: dict[str, Any]) -> str:
    """A person's or token's name, or what acted (the worker, the store)."""
    if row.get("source") in ("job", "result"):
        return "chaincal worker"
    if row.get("source") == "finalisation":
        return "the store"
    actor = row.get("actor") or "?"
    if actor.startswith("token:"):
        return f"token “{actor[6:]}”"
    if row.get("via") == "local":
        return "local user (no accounts set up)"
    return actor


def what(row: dict[str, Any]) -> str:
    """One sentence: what the row records."""
    d = row.get("detail") or {}
    src = row.get("source")
    if src == "job":
        err = d.get("error")
        msg = err.get("message") if isinstance(err, dict) else err
        state = row.get("job_state") or row["action"].rsplit(" ", 1)[-1]
        if state == "failed":
            return f"job {d.get('job_id')} failed: {msg or 'no message'}"
        if d.get("result_id") is not None:
            return f"job {d.get('job_id')} {state}: result {d['result_id']}"
        return f"job {d.get('job_id')} {state}"
    if src == "result":
        return f"result {d.get('result_id')} stored (job {d.get('job_id')}, {d.get('software')})"
    if src == "finalisation":
        out = row["action"]  # names an override reason already
        if d.get("note"):
            out += f"; note: {d['note']}"
        return out
    if row.get("action") == "login":
        return "logged in"
    if row.get("action") == "login refused":
        return "login refused"
    route = row["action"].split(" ", 1)[-1]
    f = WORDS.get((row.get("method") or "", route))
    try:
        return f(d) if f else row["action"]
    except Exception:  # noqa: BLE001 - an odd stored body must not break the trail
        return row["action"]
