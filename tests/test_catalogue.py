"""Bad input never crashes: each numeric input of a bundle in the wrong unit (x1000,
/1000), NaN, with swapped axes, and each list empty, through ``chaincal run`` and through the API.

Each case ends with a failing check naming the input, or an exit-2 / 4xx message naming it; never
a traceback or a 500. The few cases that are valid input or that no measurement can reveal are
listed in ``VALID`` with the reason, and must give a result.

The CLI runs in-process (``chaincal.cli.main``) on one small rendered bundle made once; plate
detection is memoised per image and plate set (it does not depend on the numbers changed).
"""

from __future__ import annotations

import copy
import io
import json
import shutil
import zipfile
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from chaincal.markers import BoardGeometry  # the memo's key: chaincal run also searches raw geometries
from support.service import server_fixture, simulated, wait_job

pytestmark = pytest.mark.timeout(600)


def _scale(f):
    def go(v):
        if isinstance(v, list):
            return [x * f for x in v]
        if isinstance(v, int) and not isinstance(v, bool):
            return max(1, int(round(v * f)))
        return v * f
    return go


def _nan(v):
    return [float("nan")] + list(v[1:]) if isinstance(v, list) else float("nan")


def _swap(v):
    v = list(v)
    v[0], v[1] = v[1], v[0]
    return v


# input path in session.json, the name an answer must give (field path prefix or substring)
INPUTS = [
    (("cameras", "robot", "K", 0), "cameras.robot"),
    (("cameras", "robot", "width"), ("cameras.robot.width", "camera 'robot' is")),
    (("cameras", "aux", "dist"), ("cameras.aux", "chain[")),
    (("plates", "P2", "square_mm"), "plates.P2"),
    (("plates", "P0", "marker_mm"), "plates.P0"),
    (("nests_in_reference_plate", "g"), ("nests_in_reference_plate", "tracker.nests")),
    (("tracker", "nests", "g"), "tracker.nests"),
    (("robot", "reflector_rcs"), "robot.reflector_rcs"),
    (("captures", 0, "robot_pose", "reflector_tcs"), "captures[0].robot_pose.reflector_tcs"),
    (("captures", 1, "robot_pose", "yaw_deg"), "captures[1].robot_pose"),
    (("evaluation", "reference_point_tcs"), "evaluation.reference_point_tcs"),
    (("evaluation", "shots", 0, "point_px"), "evaluation.shots[0].point_px"),
    (("evaluation", "shots", 1, "robot_pose", "reflector_tcs"), "evaluation.shots[1].robot_pose"),
    (("evaluation", "shots", 0, "robot_pose", "yaw_deg"), "evaluation.shots[0].robot_pose"),
]
LISTS = [(("captures",), "captures"), (("chain",), "chain"), (("cameras", "robot", "K"), "cameras.robot.K"),
         (("evaluation", "shots"), None), (("cameras", "robot", "dist"), None)]
#: valid input, or a slip no measurement reveals: the run must still give a result (exit 0)
VALID = {
    ("evaluation.shots", "empty"): "no evaluation shots is a valid bundle (no evaluation block)",
    ("cameras.robot.dist", "empty"): "no distortion coefficients is a valid pinhole camera",
    ("robot.reflector_rcs", "swap"): "the lever arm defines the RCS origin: a wrong one shifts the RCS rigidly, "
                                     "consistently in every capture and shot",
}


def _cases():
    out = []
    for path, name in INPUTS:
        for kind, f in (("x1000", _scale(1000.0)), ("/1000", _scale(0.001)), ("nan", _nan), ("swap", _swap)):
            if kind == "swap" and path[-1] in ("width", "square_mm", "marker_mm", "yaw_deg"):
                continue
            out.append((path, kind, f, name))
    out += [(path, "empty", lambda v: [], name) for path, name in LISTS]
    return out


CASES = _cases()


def _id(c):
    return ".".join(map(str, c[0])) + ":" + c[1]


def _get(d, path):
    for p in path:
        d = d[p]
    return d


def _set(d, path, v):
    for p in path[:-1]:
        d = d[p]
    d[path[-1]] = v


def _key(path) -> str:
    return ".".join(map(str, path))


@pytest.fixture(scope="module")
def base() -> Path:
    return simulated("A", 2, 0.25, 2, 2)


@pytest.fixture(scope="module", autouse=True)
def memo_detections():
    from chaincal import concurrent_detect, pipeline

    orig = pipeline.detect_plates
    memo = {}

    def cached(image, plates):
        key = (hash(image.tobytes()), tuple(sorted((k, BoardGeometry.of(v)) for k, v in plates.items())))
        if key not in memo:
            memo[key] = orig(image, plates)
        return copy.deepcopy(memo[key])

    mp = pytest.MonkeyPatch()
    mp.setattr(pipeline, "detect_plates", cached)
    mp.setattr(concurrent_detect, "detect_plates", cached)
    yield
    mp.undo()


def _variant(base: Path, path, f) -> dict:
    doc = json.loads((base / "session.json").read_text())
    _set(doc, path, f(copy.deepcopy(_get(doc, path))))
    if path[-1] == "dist" and _get(doc, path) == [] and "std_deviations" in _get(doc, path[:-1]):
        # a pinhole camera's calibration has no distortion terms to give sigmas of
        cam = _get(doc, path[:-1])
        cam["std_deviations"] = cam["std_deviations"][:4]
    return doc


def _names(answer: str, name) -> bool:
    names = name if isinstance(name, tuple) else (name,)
    return any(n in answer for n in names)


@pytest.mark.parametrize("case", CASES, ids=[_id(c) for c in CASES])
def test_cli_catalogue(case, base, tmp_path):
    from chaincal.cli import main

    path, kind, f, name = case
    folder = tmp_path / "b"
    folder.mkdir()
    for sub in ("chain", "robot"):
        shutil.copytree(base / sub, folder / sub)
    (folder / "session.json").write_text(json.dumps(_variant(base, path, f)))
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(["run", str(folder), "--out", str(tmp_path / "r.json"), "--quiet"])
    lines = err.getvalue().strip().splitlines()
    assert "Traceback" not in err.getvalue()
    valid = VALID.get((_key(path), kind))
    if valid:
        assert rc == 0, (valid, lines)
        assert not [c for c in json.loads((tmp_path / "r.json").read_text())["checks"] if c["status"] == "fail"]
        return
    if rc == 2:
        assert len(lines) == 1 and lines[0].startswith("chaincal: error: "), lines
        assert _names(lines[0], name), lines[0]
        return
    assert rc == 0, lines
    doc = json.loads((tmp_path / "r.json").read_text())
    fails = [c for c in doc["checks"] if c["status"] == "fail"]
    assert any(_names(c["field"] or "", name) for c in fails), (name, [(c["id"], c["field"]) for c in fails])
    # the failing checks are printed, one line each, and --strict exits 3
    assert all(ln.startswith("chaincal: check failed: ") for ln in lines) and len(lines) == len(fails)
    if kind == "x1000" and path[0] == "captures":
        with redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()):
            assert main(["run", str(folder), "--out", str(tmp_path / "s.json"), "--quiet", "--strict"]) == 3
        assert (tmp_path / "s.json").is_file()


# --------------------------------------------------------------------------------------------
# Through the API: the bundle import refuses what the format refuses (4xx naming the field); the
# plausible-but-wrong ones run and end with a failing check (or a failed job naming the field)
# --------------------------------------------------------------------------------------------
API_RUN = {("captures.0.robot_pose.reflector_tcs", "/1000"), ("captures.1.robot_pose.yaw_deg", "x1000"),
           ("evaluation.reference_point_tcs", "x1000"), ("evaluation.shots.0.point_px", "/1000"),
           ("robot.reflector_rcs", "x1000"), ("cameras.robot.width", "x1000"), ("tracker.nests.g", "/1000")}


server = server_fixture("svc-catalogue")


def _zip(base: Path, doc: dict) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("session.json", json.dumps(doc))
        for p in sorted(base.rglob("*.png")):
            zf.write(p, p.relative_to(base).as_posix())
    return buf.getvalue()


API_CASES = [c for c in CASES if c[1] in ("nan", "empty") or (_key(c[0]), c[1]) in API_RUN]


@pytest.mark.parametrize("case", API_CASES, ids=[_id(c) for c in API_CASES])
def test_api_catalogue(case, base, client):
    path, kind, f, name = case
    r = client.post("/api/bundles", files={"file": ("b.zip", _zip(base, _variant(base, path, f)), "application/zip")})
    assert r.status_code < 500, r.text
    valid = VALID.get((_key(path), kind))
    if r.status_code >= 400:
        assert not valid, r.text
        d = r.json()["detail"]
        assert _names(f"{d.get('field')} {d.get('message')}", name), d
        return
    sid = r.json()["session_id"]
    r = client.post(f"/api/sessions/{sid}/run")
    assert r.status_code < 500, r.text
    if r.status_code >= 400:
        d = r.json()["detail"]
        assert not valid and _names(json.dumps(d), name), d
        return
    job = wait_job(client, r.json()["job_id"])
    if job["state"] == "failed":
        assert not valid and _names(json.dumps(job.get("error")), name), job
        return
    doc = client.get(f"/api/sessions/{sid}/result").json()
    fails = [c for c in doc["checks"] if c["status"] == "fail"]
    if valid:
        assert not fails
        return
    assert any(_names(c["field"] or "", name) for c in fails), [(c["id"], c["field"]) for c in fails]
    r = client.post(f"/api/sessions/{sid}/finalise", json={})
    assert r.status_code == 409 and r.json()["detail"]["checks"], r.text
