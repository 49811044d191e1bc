"""The command line as a new user meets it: each documented command run as written, in a
temporary HOME and working folder, against the store it names (or the default data directory).

Nothing acts on the wrong thing silently: a maintenance command that would create a new, empty
store refuses with one line saying where it looked; backups into a folder that does not exist
create it; unreachable databases and designs that cannot be laid out are one line, not a
traceback.
"""
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


@pytest.fixture
def home(tmp_path):
    """A fresh HOME with ``chaincal`` linked onto PATH by scripts/link.sh, and a working folder."""
    h = tmp_path / "home"
    (h / "work").mkdir(parents=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CHAINCAL_", "XDG_"))}
    env.update(HOME=str(h), CHAINCAL_BIN_DIR=str(h / "bin"))
    p = subprocess.run(["bash", str(ROOT / "scripts/link.sh")], env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    env["PATH"] = f"{h / 'bin'}:/usr/bin:/bin"  # not the venv: chaincal is found through the link
    env.pop("CHAINCAL_BIN_DIR")
    return h, env


def sh(home, line, cwd=None, stdin=None, timeout=120):
    """Run one documented shell line as written (bash), from the working folder."""
    h, env = home
    p = subprocess.run(["bash", "-c", line], cwd=cwd or h / "work", env=env, input=stdin,
                       capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def one_error_line(err):
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert "Traceback" not in err, err
    errors = [ln for ln in lines if ln.startswith("chaincal: error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], err
    return errors[0]


def test_install_link_puts_chaincal_on_path(home):
    h, env = home
    assert (h / "bin" / "chaincal").resolve() == (ROOT / ".venv/bin/chaincal").resolve()
    rc, out, err = sh(home, "command -v chaincal && chaincal --help")
    assert rc == 0, err
    assert out.splitlines()[0] == str(h / "bin" / "chaincal")
    assert "serve" in out and "backup" in out


def test_maintenance_commands_refuse_a_store_that_does_not_exist(home):
    """service.md / security.md lines without --data, in a fresh HOME: exit 2 naming the place."""
    h, _ = home
    default = h / ".local/share/chaincal/chaincal.db"
    for line in ('chaincal token issue "robot AMR-7"', 'chaincal token revoke "robot AMR-7"',
                 "chaincal user list", "chaincal restore /srv/backups/chaincal-20261221-080000Z.db",
                 "chaincal backup /srv/backups", "chaincal check", "chaincal export-all /srv/export",
                 "chaincal worker --once"):
        rc, out, err = sh(home, line)
        assert rc == 2, (line, out, err)
        msg = one_error_line(err)
        assert f"no chaincal store at {default}" in msg and "--data DIR or CHAINCAL_DATA_DIR" in msg, msg
        assert "neither --data nor CHAINCAL_DATA_DIR is set" in msg
    assert not default.exists() and not (h / "work" / "data").exists()
    assert not Path("/srv/backups").exists() or not any(Path("/srv/backups").glob("chaincal-*"))
    # named explicitly, the message says so; the old ./data default is pointed at
    (h / "work" / "data").mkdir()
    (h / "work" / "data" / "chaincal.db").write_bytes(b"")
    rc, _, err = sh(home, "CHAINCAL_DATA_DIR=/nonexistent/site chaincal token list")
    assert rc == 2 and "no chaincal store at /nonexistent/site/chaincal.db (the data directory given by " \
        "CHAINCAL_DATA_DIR)" in one_error_line(err)
    rc, _, err = sh(home, "chaincal token list")
    assert rc == 2 and "there is one in ./data (the former default): add --data ./data" in one_error_line(err)



def test_a_maintenance_refusal_is_a_command_error_not_bad_input_to_the_core():
    """The service answers the core's bad-input errors 4xx; a refusal of a command is the CLI's."""
    from chaincal.errors import ChaincalError, CommandError
    from chaincal.service.locks import MaintenanceError
    assert issubclass(MaintenanceError, CommandError) and not issubclass(MaintenanceError, ChaincalError)
    assert str(MaintenanceError("needs a NAME", field="user add")) == "user add: needs a NAME"

def test_one_default_data_directory_for_serve_and_maintenance(home):
    """``user add`` creates the store in the default data directory; ``token`` from another folder
    finds it; ``serve`` serves that same directory."""
    h, _ = home
    default = h / ".local/share/chaincal"
    rc, out, err = sh(home, "echo short | chaincal user add ada --role admin --password-stdin")
    assert rc == 2 and "at least 8 characters" in one_error_line(err)
    assert not (default / "chaincal.db").exists(), "a refused command leaves no new store behind"
    rc, out, err = sh(home, 'echo "correct horse" | chaincal user add ada --role admin --password-stdin')
    assert rc == 0, err
    assert f"new store created at {default / 'chaincal.db'}" in out
    (h / "elsewhere").mkdir()
    rc, out, err = sh(home, 'chaincal token issue "robot AMR-7" --role operator', cwd=h / "elsewhere")
    assert rc == 0, err
    assert out.strip().startswith("cct_")
    rc, out, _ = sh(home, "chaincal token list", cwd=h)
    assert "robot AMR-7" in out and "live" in out
    rc, out, err = sh(home, 'chaincal token revoke "robot AMR-7"')
    assert rc == 0 and "revoked" in out, err
    rc, out, err = sh(home, "chaincal migrate")
    assert rc == 0 and f"sqlite:///{default / 'chaincal.db'}" in out, err
    # serve: the same directory (its first line names it); stopped at once
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    _, env = home
    proc = subprocess.Popen(["bash", "-c", f"exec chaincal serve --port {port}"], cwd=h / "elsewhere", env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert f"(data {default})" in line, line


def test_backup_into_folders_with_retention_and_restore_from_the_documented_path(home, tmp_path):
    h, _ = home
    assert sh(home, 'echo "correct horse" | chaincal user add ada --role admin --password-stdin')[0] == 0
    backups = tmp_path / "srv" / "backups"  # does not exist: a folder, created
    rc, out, err = sh(home, f"chaincal backup {backups}")
    assert rc == 0, err
    made = sorted(backups.glob("chaincal-*.db"))
    assert len(made) == 1 and re.fullmatch(r"chaincal-\d{8}-\d{6}Z\.db", made[0].name)
    assert str(made[0]) in out
    rc, _, err = sh(home, f"chaincal backup {tmp_path / 'slash.db'}/")  # a trailing slash: a folder
    assert rc == 0, err
    assert (tmp_path / "slash.db").is_dir() and len(list((tmp_path / "slash.db").glob("chaincal-*.db"))) == 1
    rc, _, err = sh(home, f"chaincal backup {tmp_path / 'files' / 'site.db'}")  # a .db name: that file
    assert rc == 0 and (tmp_path / "files" / "site.db").is_file(), err
    # --keep N: older time-stamped backups go, other files stay
    for stamp in ("20200101-000000Z", "20210101-000000Z", "20220101-000000Z"):
        (backups / f"chaincal-{stamp}.db").write_bytes(b"old")
    (backups / "notes.txt").write_text("mine")
    rc, out, err = sh(home, f"chaincal backup {backups} --keep 2")
    assert rc == 0, err
    left = sorted(p.name for p in backups.iterdir())
    assert len([n for n in left if n.startswith("chaincal-")]) == 2 and "notes.txt" in left
    assert "chaincal-2020" not in " ".join(left) and "deleted 3 older" in out
    assert made[0].name in left, "the newest two: the real backups"
    rc, _, err = sh(home, f"chaincal backup {tmp_path / 'x.db'} --keep 2")
    assert rc == 2 and "--keep: needs a folder as DEST" in one_error_line(err)
    rc, _, err = sh(home, f"chaincal backup {backups} --keep 0")
    assert rc == 2 and "--keep: must be 1 or more" in one_error_line(err)
    # restore from the path the docs give (chaincal-<UTC>.db in the folder)
    rc, out, err = sh(home, f"chaincal restore {made[0]}")
    assert rc == 0 and "restored from" in out, err
    assert sh(home, "chaincal user list")[1].split("\t")[1] == "ada"


def test_restore_into_a_new_store_needs_new(home, tmp_path):
    h, _ = home
    assert sh(home, 'echo "correct horse" | chaincal user add ada --role admin --password-stdin')[0] == 0
    assert sh(home, f"chaincal backup {tmp_path / 'b'}")[0] == 0
    src = next((tmp_path / "b").glob("chaincal-*.db"))
    rc, _, err = sh(home, f"chaincal restore {src} --data {tmp_path / 'new'}")
    assert rc == 2 and "to restore into a new store there, add --new" in one_error_line(err)
    rc, out, err = sh(home, f"chaincal restore {src} --data {tmp_path / 'new'} --new")
    assert rc == 0, err
    assert "ada" in sh(home, f"chaincal user list --data {tmp_path / 'new'}")[1]


def test_unreachable_postgresql_is_one_line(home):
    url = "postgresql+psycopg://chaincal:secret@127.0.0.1:1/chaincal"
    for cmd in ("migrate", "serve", "worker --once", "token list"):
        rc, out, err = sh(home, f"CHAINCAL_DATABASE_URL='{url}' chaincal {cmd}")
        assert rc == 2, (cmd, out, err)
        msg = one_error_line(err)
        assert "cannot open the database postgresql+psycopg://chaincal:***@127.0.0.1:1/chaincal" in msg, msg
        assert "secret" not in err and "CHAINCAL_DATABASE_URL" in msg


def test_plan_with_a_custom_chain_too_short_is_one_line(home):
    h, _ = home
    (h / "work" / "design.json").write_text(json.dumps({"n_intermediate": 2, "span_mm": 500, "monte_carlo": 0}))
    rc, out, err = sh(home, "chaincal plan --design design.json", timeout=300)
    assert rc == 2, (out, err)
    msg = one_error_line(err)
    assert msg.startswith("chaincal: error: design.json: span_mm: this design cannot be laid out")
    assert "default 900 mm" in msg and "300 mm per gap" in msg


def test_simulate_robot_seed_gives_the_same_robot(home, tmp_path):
    """``--robot-seed``: bundles of different --seed calibrate the same robot (the precision example)."""
    truths = {}
    for seed, robot in ((1, 7), (2, 7), (3, None)):
        extra = "" if robot is None else f" --robot-seed {robot}"
        rc, out, err = sh(home, f"chaincal simulate --scene A --seed {seed}{extra} --scale 0.1 --out {tmp_path / str(seed)}",
                          timeout=300)
        assert rc == 0, err
        truths[seed] = json.loads((tmp_path / str(seed) / "truth.json").read_text())["H_ccs_rcs"]
    assert truths[1] == truths[2]
    assert truths[1] != truths[3]


def test_help_shows_the_defaults(home):
    rc, out, _ = sh(home, "chaincal serve --help")
    assert rc == 0 and re.search(r"--port PORT\s+\(default: 8000\)", out), out
    assert "~/.local/share/chaincal" in out
    rc, out, _ = sh(home, "chaincal simulate --help")
    assert re.search(r"image scale \(1 = full resolution\) \(default:\s+1\.0\)", out), out
    assert "--robot-seed" in out and "(default: None)" not in out and "(default: False)" not in out
    rc, out, _ = sh(home, "chaincal backup --help")
    assert "--keep N" in out



DATA = ROOT / "tests" / "data" / "opencv-charuco-tutorial"
TUTORIAL_PLATE = '{"squares": [5, 7], "square_mm": 40, "marker_mm": 20, "dictionary": "DICT_6X6_250"}'


def test_init_board_and_calibrate_camera_make_a_bundle_folder(home, tmp_path):
    """``chaincal init`` writes a session.json that validates (only its images are missing),
    ``board`` prints its plates at true scale, ``calibrate-camera`` sets a camera in it."""
    import cv2

    h, _ = home
    rc, out, err = sh(home, "chaincal init cell3")
    assert rc == 0, err
    folder = h / "work" / "cell3"
    doc = json.loads((folder / "session.json").read_text())
    assert doc["format"] == "chaincal-bundle/1" and doc["reference_plate"] == "P0"
    rc, _, err = sh(home, "chaincal run cell3 --quiet")
    assert rc == 2 and one_error_line(err).endswith("chain/01.png: image is missing from the bundle")
    assert sh(home, "chaincal init cell3")[0] == 2, "an existing session.json is kept"
    # the board of P0, from the session, as a PDF page at physical size and as a PNG with its dpi
    rc, out, err = sh(home, "chaincal board --plate cell3/session.json:P0 --out p0.pdf --name P0")
    assert rc == 0, err
    assert (h / "work" / "p0.pdf").read_bytes()[:5] == b"%PDF-" and "160 x 112 mm" in out
    rc, out, err = sh(home, "chaincal board --squares 5x7 --square-mm 40 --marker-mm 20 "
                            "--dictionary DICT_6X6_250 --out board.png --dpi 100 --margin-mm 0")
    assert rc == 0, err
    img = cv2.imread(str(h / "work" / "board.png"), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (round(280 / 25.4 * 100), round(200 / 25.4 * 100))  # true scale at 100 dpi
    from chaincal.targets import PlateSpec, detect_plates
    spec = PlateSpec(**json.loads(TUTORIAL_PLATE))
    assert len(detect_plates(img, {"T": spec})["T"].corners_px) == 24, "the printed board is the plate"
    rc, _, err = sh(home, "chaincal board --plate cell3/session.json:P9 --out x.pdf")
    assert rc == 2 and "no plate 'P9'" in one_error_line(err)
    # the camera from the tutorial photographs, into the session
    imgs = " ".join(str(DATA / f"img_0{i}.jpg") for i in range(4))
    rc, out, err = sh(home, f"chaincal calibrate-camera {imgs} --plate '{TUTORIAL_PLATE}' --name aux "
                            f"--out aux.json --session cell3/session.json")
    assert rc == 0, err
    cam = json.loads((h / "work" / "aux.json").read_text())
    assert (cam["width"], cam["height"]) == (640, 480)
    rms = float(re.search(r"RMS ([0-9.]+) px from 4 of 4 images", out).group(1))
    assert 0.05 < rms < 0.5  # the tutorial's own figure is about 0.19 px
    assert json.loads((folder / "session.json").read_text())["cameras"]["aux"] == cam
    assert "10 or more are recommended" in err
    rc, _, err = sh(home, f"chaincal calibrate-camera {DATA / 'img_00.jpg'} nothing.jpg --plate '{TUTORIAL_PLATE}'")
    assert rc == 2 and "nothing.jpg: no such image file" in one_error_line(err)


def test_jobs_lists_why_a_job_failed(home):
    """``chaincal jobs --failed`` shows the failed job's field and message from the store."""
    h, _ = home
    assert sh(home, 'echo "correct horse" | chaincal user add ada --role admin --password-stdin')[0] == 0
    from chaincal.service import models as m
    from chaincal.service.db import Database
    from chaincal.service.settings import Settings

    dbm = Database(Settings(data_dir=h / ".local/share/chaincal"))
    try:
        with dbm.write() as db:
            robot = m.Robot(name="AMR-7", reflector_rcs=[1, 2, 3])
            obj = m.CalibrationObject(name="cell", reference_plate="P0", nest_source="plate")
            db.add_all([robot, obj])
            db.flush()
            sess = m.CalibrationSession(name="s", robot_id=robot.id, object_id=obj.id)
            db.add(sess)
            db.flush()
            for state, err in (("succeeded", None),
                               ("failed", {"message": "plate P1 not found", "field": "chain[0].image"})):
                db.add(m.Job(session_id=sess.id, state=state, message=state, error=err, session_json="{}",
                             image_map={}))
    finally:
        dbm.dispose()
    rc, out, err = sh(home, "chaincal jobs --failed")
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1 and "\tfailed\t" in lines[0]
    assert lines[0].endswith("chain[0].image; plate P1 not found")
    assert len(sh(home, "chaincal jobs")[1].strip().splitlines()) == 2
