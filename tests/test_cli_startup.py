"""Start-up of the command line: which modules ``chaincal --help`` and ``chaincal run`` import.

Checked by the modules loaded in a fresh interpreter (not by timing, which depends on the load):
``--help`` loads no numpy, OpenCV, scipy, planner or service; ``run`` loads no planner and no
service (FastAPI, SQLAlchemy, uvicorn). The light help lines of the lazily registered commands
are checked against the lines their modules register.
"""
import argparse
import json
import subprocess
import sys

from chaincal.cli import EXTERNAL_COMMANDS, build_parser

WEB = ("chaincal.service", "chaincal.planner", "fastapi", "starlette", "sqlalchemy", "uvicorn", "alembic")

PROBE = """
import json, sys
from chaincal.cli import main
try:
    rc = main(json.loads(sys.argv[1]))
except SystemExit as e:
    rc = e.code
sys.stdout.flush()
print("\\nMODULES " + json.dumps({"rc": rc, "modules": sorted(sys.modules)}))
"""


def _modules_after(argv):
    p = subprocess.run([sys.executable, "-c", PROBE, json.dumps([str(a) for a in argv])],
                       capture_output=True, text=True, timeout=300)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("MODULES ")]
    assert line, (p.stdout, p.stderr)
    doc = json.loads(line[-1][len("MODULES "):])
    return doc["rc"], set(doc["modules"]), p


def _loaded(mods, prefixes):
    return sorted(m for m in mods if any(m == p or m.startswith(p + ".") for p in prefixes))


def test_help_imports_no_numpy_opencv_scipy_planner_or_service():
    rc, mods, p = _modules_after(["--help"])
    assert rc == 0, p.stderr
    assert "serve" in p.stdout and "plan" in p.stdout and "run" in p.stdout
    assert _loaded(mods, WEB + ("numpy", "cv2", "scipy", "pydantic")) == []


def test_run_imports_no_planner_or_service(scene_a_small, tmp_path):
    out = tmp_path / "r.json"
    rc, mods, p = _modules_after(["run", scene_a_small, "--out", out, "--quiet"])
    assert rc == 0, p.stderr
    assert "adjusted" in json.loads(out.read_text())  # with the joint adjustment
    assert "chaincal.pipeline" in mods and "cv2" in mods  # the probe saw a real run
    assert _loaded(mods, WEB) == []
    # neither PIL (the size check reads decoded sizes or header bytes) nor scipy.stats (the
    # chi-square quantile comes from scipy.special): together most of a second of CPU
    assert _loaded(mods, ("PIL", "scipy.stats")) == []


def test_service_command_imports_service_and_parses_its_options():
    rc, mods, p = _modules_after(["serve", "--help"])
    assert rc == 0, p.stderr
    assert "--port" in p.stdout and "--demo" in p.stdout
    assert "chaincal.service.cli" in mods
    assert "chaincal.planner" not in mods


def test_light_help_lines_equal_the_registered_ones():
    from chaincal.cli_tools import add_commands as add_tools
    from chaincal.planner import add_plan_command
    from chaincal.service.cli import add_commands

    for register, module in ((add_plan_command, "chaincal.planner"), (add_commands, "chaincal.service.cli"),
                             (add_tools, "chaincal.cli_tools")):
        sub = argparse.ArgumentParser().add_subparsers()
        register(sub)
        real = {a.dest: a.help for a in sub._choices_actions}
        light = {k: v[2] for k, v in EXTERNAL_COMMANDS.items() if v[0] == module}
        assert real == light


def test_unknown_command_is_one_line_exit_2():
    p = subprocess.run([sys.executable, "-m", "chaincal.cli", "calibrate-all"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2
    assert "invalid choice: 'calibrate-all'" in p.stderr and "Traceback" not in p.stderr


def test_parser_for_a_light_command_registers_only_its_module():
    ap = build_parser("run")
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    assert sub.choices["serve"].add_help is False  # light entry: the service was not imported
    ap = build_parser("serve")
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    assert sub.choices["serve"].add_help is True and sub.choices["plan"].add_help is False


def test_detection_path_imports_no_scipy():
    """What ``chaincal run`` needs up to the detections imports no scipy, so the scipy imports of
    the later steps (``cli.AFTER_DETECTION``) can run in a thread while OpenCV detects."""
    code = ("import sys, chaincal.cli, chaincal.bundle, chaincal.pipeline, chaincal.concurrent_detect; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"
    from chaincal.cli import AFTER_DETECTION
    import importlib.util
    assert all(importlib.util.find_spec(m) for m in AFTER_DETECTION)


def test_early_detection_imports_no_pydantic():
    """What ``chaincal run`` starts decoding and detecting with (before the bundle's pydantic
    models are built) imports OpenCV and numpy only."""
    code = ("import sys, chaincal.cli, chaincal.concurrent_detect, chaincal.markers, chaincal.imagefiles; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('pydantic', 'scipy', 'PIL')))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"
