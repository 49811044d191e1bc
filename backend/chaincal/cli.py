"""The ``chaincal`` command line.

Exit codes: 0 success, 2 bad input (one line naming the file and field, never a traceback),
3 ``run --strict`` with a failing check (the result is written all the same).

Start-up stays light: this module imports neither numpy, OpenCV nor scipy at module level, and
the commands of other modules (``plan``; ``serve``, ``worker``... of the service) are registered
from :data:`EXTERNAL_COMMANDS` and imported only when one of them is run (its ``--help`` too).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import threading
from pathlib import Path

from . import __version__
from .errors import ChaincalError, CommandError

#: Commands registered by another module: name -> (module, registering function, help line).
#: The module is imported only when the command is run; ``tests/test_cli_startup.py`` checks that
#: the help lines equal the ones the modules register.
EXTERNAL_COMMANDS: dict[str, tuple[str, str, str]] = {
    "plan": ("chaincal.planner", "add_plan_command", "predict the uncertainty of candidate chain designs"),
    "board": ("chaincal.cli_tools", "add_commands", "a printable ChArUco board at true scale (PNG or PDF)"),
    "calibrate-camera": ("chaincal.cli_tools", "add_commands",
                         "intrinsics of a camera from images of one ChArUco plate"),
    "init": ("chaincal.cli_tools", "add_commands",
             "write a session.json template to fill in (a new bundle folder)"),
    "serve": ("chaincal.service.cli", "add_commands", "start the web service (API, wizard, worker threads)"),
    "worker": ("chaincal.service.cli", "add_commands", "run pipeline jobs from the store (add workers to a site)"),
    "migrate": ("chaincal.service.cli", "add_commands", "upgrade the store's schema (runs on start-up as well)"),
    "user": ("chaincal.service.cli", "add_commands", "accounts: add, list, passwd, role, disable, enable, remove"),
    "token": ("chaincal.service.cli", "add_commands", "API tokens for robots and scripts: issue, revoke, list"),
    "backup": ("chaincal.service.cli", "add_commands", "online backup of the store (works while serving)"),
    "restore": ("chaincal.service.cli", "add_commands", "replace the store by a backup (server stopped)"),
    "check": ("chaincal.service.cli", "add_commands",
              "integrity and consistency check of the store (exit 1 on problems)"),
    "jobs": ("chaincal.service.cli", "add_commands", "the newest pipeline jobs, and why failed ones failed"),
    "export-all": ("chaincal.service.cli", "add_commands", "every session as a bundle zip with its results"),
    "delete-session": ("chaincal.service.cli", "add_commands",
                       "delete sessions that are not finalised, with the images only they used"),
    "prune-images": ("chaincal.service.cli", "add_commands",
                     "delete images that nothing refers to (replaced or never used)"),
}


class CliError(ChaincalError):
    pass


def _write_json(doc: dict, out: str | None) -> None:
    text = json.dumps(doc, indent=2, allow_nan=False)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text + "\n")
    else:
        print(text)


def _read_result(path: str) -> dict:
    import numpy as np  # deferred: chaincal --help loads no numpy

    p = Path(path)
    if not p.is_file():
        raise CliError("no such result file", file=path)
    try:
        doc = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CliError(f"not valid JSON ({e})", file=path) from None
    if not isinstance(doc, dict) or doc.get("format") != "chaincal-result/1":
        raise CliError("not a chaincal-result/1 document (format field)", file=path, field="format")
    H = np.array(doc.get("H_ccs_rcs", []), dtype=float)
    if H.shape != (4, 4) or not np.all(np.isfinite(H)):
        raise CliError("H_ccs_rcs must be a finite 4x4 matrix", file=path, field="H_ccs_rcs")
    return doc


#: Modules a run needs only after its images are detected (scipy: registration, conventions, the
#: joint adjustment): ``chaincal run`` imports them while OpenCV decodes and detects (in its
#: main thread when the detection started early, see :class:`chaincal.concurrent_detect.EarlyDetection`,
#: else in a thread).
AFTER_DETECTION = ("scipy.spatial.transform", "scipy.optimize", "chaincal.adjust", "chaincal.solution")


def _preload(modules) -> None:
    """Import ``modules`` in a background thread (OpenCV releases the GIL while it decodes and
    detects, so the imports use the core it leaves idle). An import error is left for the code
    that needs the module to raise."""

    def run():
        for name in modules:
            try:
                importlib.import_module(name)
            except ImportError:
                pass

    threading.Thread(target=run, name="chaincal-preload", daemon=True).start()


def cmd_run(args) -> int:
    from .concurrent_detect import EarlyDetection  # deferred: OpenCV and numpy only when a run starts

    def progress(f, msg):
        if not args.quiet:
            print(f"[{f * 100:5.1f} %] {msg}", file=sys.stderr)

    # a bundle folder: its images are decoded and detected (from the raw session.json) while the
    # bundle's pydantic models are built and the document validated
    early = EarlyDetection.start(args.bundle)
    try:
        from .bundle import load_bundle  # deferred: pydantic builds its models while OpenCV detects

        lb = load_bundle(args.bundle)
        if early is None:
            _preload(AFTER_DETECTION)  # while run_pipeline decodes and detects
        from .pipeline import DetectionCache, PipelineSettings, run_pipeline  # deferred: as load_bundle
        dets = DetectionCache(lb.bundle, lb.images)
        if early is not None:
            progress(0.0, f"decoding and detecting {len(early.names)} images")
            for name in AFTER_DETECTION:  # imported here while the early threads decode and detect
                try:
                    importlib.import_module(name)
                except ImportError:
                    pass  # left for the code that needs the module to raise
            found, sizes = early.take(lb.bundle.plates, lb.images)
            dets.cache.update(found)
            dets.sizes.update(sizes)
    except BaseException:  # an invalid bundle: the threads stop after the step they are in
        if early is not None:
            early.cancel()
        raise
    import numpy as np  # deferred: chaincal --help imports no numpy

    from .checks import failing  # deferred: chaincal --help imports no numpy

    try:
        result = run_pipeline(lb.bundle, lb.images, progress=progress, session_bytes=lb.session_bytes,
                              settings=PipelineSettings(adjust=not args.no_adjust), detections=dets)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as e:
        # a numerical breakdown on odd input: one line, never a traceback
        raise CliError(f"the calibration could not be computed ({type(e).__name__}: {e}); "
                       "check the units and values of the bundle's inputs", file=str(args.bundle)) from None
    _write_json(result, args.out)
    bad = failing(result.get("checks") or [])
    if args.out and not args.quiet:
        t = result["conventions"]["H_ccs_rcs"]
        print(f"H_ccs_rcs ({result.get('solution')} solution): translation "
              f"{np.round(t['translation_mm'], 3).tolist()} mm, "
              f"rotation vector {np.round(t['rotation_vector_deg'], 4).tolist()} deg -> {args.out}")
        for w in result["warnings"]:
            if not w.startswith("check "):
                print(f"warning: {w}")
    for c in bad:
        where = f"session.json: {c['field']}" if c.get("field") else "-"
        print(f"chaincal: check failed: {c['id']}: {where}: {c['message']}", file=sys.stderr)
    if bad and args.strict:
        print(f"chaincal: {len(bad)} failing check(s) and --strict: exit 3 (the result was written)",
              file=sys.stderr)
        return 3
    return 0


def cmd_precision(args) -> int:
    import numpy as np  # deferred: chaincal --help loads no numpy

    from .pipeline import precision  # deferred: chaincal --help loads no pipeline

    docs = [_read_result(p) for p in args.results]
    if len(docs) < 2:
        raise CliError("precision needs at least two result files", field="RESULT.json")
    stems = [Path(p).stem for p in args.results]
    names = stems if len(set(stems)) == len(stems) else list(args.results)
    prec = precision(np.array([d["H_ccs_rcs"] for d in docs]), names)
    print(f"{'N':>3} {'RMS mm':>9} {'RMS deg':>9} {'max pair mm':>12} {'max pair deg':>13}")
    print(f"{prec['n']:>3} {prec['rms_translation_mm']:9.3f} {prec['rms_rotation_deg']:9.4f} "
          f"{prec['max_pair_translation_mm']:12.3f} {prec['max_pair_rotation_deg']:13.4f}")
    for nm, dv in prec["deviations_mm"].items():
        print(f"  {nm}: deviation x {dv[0]:+.3f} y {dv[1]:+.3f} z {dv[2]:+.3f} mm")
    if args.out:
        _write_json(prec, args.out)
    return 0


def cmd_evaluate(args) -> int:
    import numpy as np  # deferred: chaincal --help loads no numpy

    from .bundle import load_bundle  # deferred: chaincal --help loads no OpenCV/pydantic (bundle)
    from .pipeline import accuracy  # deferred: chaincal --help loads no pipeline

    lb = load_bundle(args.shots)
    docs = [_read_result(p) for p in args.results]
    names = [str(p) for p in args.results]
    acc = accuracy([(n, np.array(d["H_ccs_rcs"])) for n, d in zip(names, docs)], lb.bundle)
    s = acc["summary"]
    print(f"{'metric':<10} {'mean':>9} {'RMS':>9} {'max':>9} {'median':>9}")
    for key, label in (("e_perp_mm", "e_perp mm"), ("e_px", "e_px px")):
        v = s[key]
        print(f"{label:<10} " + " ".join("        -" if v[k] is None else f"{v[k]:9.3f}"
                                         for k in ("mean", "rms", "max", "median")))
    pct = s["percent_within_10mm"]
    print(f"n = {s['n']}, within 10 mm: {s['n_within_10mm']} ({'-' if pct is None else f'{pct:.1f}'} %)")
    out = {"pairs": [{k: p[k] for k in ("calibration", "shot", "e_perp_mm", "e_px", "delta_px",
                                        "projected_px", "point_px")} for p in acc["pairs"]],
           "summary": {"e_perp_mm": {k: s["e_perp_mm"][k] for k in ("mean", "rms", "max", "median")},
                       "e_px": {k: s["e_px"][k] for k in ("mean", "rms", "max", "median")},
                       "n": s["n"], "n_within_10mm": s["n_within_10mm"],
                       "percent_within_10mm": s["percent_within_10mm"]}}
    if args.out:
        _write_json(out, args.out)
    return 0


def _print_scale_arg(text: str | None, scene: str, seed: int, spread: float) -> dict[str, float]:
    """``P0=0.9963,P2=1.002`` -> {"P0": 0.9963, "P2": 1.002}, checked against the scene."""
    from .simulate import print_scales  # deferred: chaincal --help loads no simulator

    out: dict[str, float] = {}
    for item in filter(None, (text or "").split(",")):
        name, sep, val = item.partition("=")
        try:
            out[name.strip()] = float(val)
        except ValueError:
            sep = ""
        if not sep:
            raise CliError(f"{item!r}: use PLATE=FACTOR pairs, e.g. P0=0.9963,P2=1.002",
                           field="--print-scale")
    try:
        print_scales(scene, seed, out, spread)
    except ValueError as e:
        raise CliError(str(e), field="--print-scale-spread" if "spread" in str(e) else "--print-scale") from None
    return out


def _add_view(args) -> int:
    """``chaincal simulate --into BUNDLE_DIR --add VIEW.json``: render one suggested view."""
    from .simulate.addview import add_view  # deferred: chaincal --help loads no simulator

    folder = Path(args.into)
    if not (folder / "session.json").is_file() or not (folder / "truth.json").is_file():
        raise CliError(f"{args.into}: not a simulated bundle folder (session.json and truth.json)",
                       field="--into")
    try:
        view = json.loads(Path(args.add).read_text())
    except (OSError, ValueError) as e:
        raise CliError(f"{args.add}: cannot read the view as JSON ({e})", field="--add") from None
    if isinstance(view, dict) and isinstance(view.get("candidates"), list) and view["candidates"]:
        view = view["candidates"][0]  # a whole next-best answer: its top suggestion
    if not isinstance(view, dict):
        raise CliError("--add: give one candidate (kind chain_image or nest_stereo with H_plate_camera, "
                       "capture or shot with robot_pose) or a next-best answer", field="--add")
    try:
        entry = add_view(folder, view, seed=args.seed)
    except ValueError as e:
        raise CliError(str(e), field="--add") from None
    print(f"added {entry['image']} to {args.into}")
    return 0


def cmd_simulate(args) -> int:
    from .simulate import simulate_scene  # deferred: chaincal --help loads no simulator

    if args.into or args.add:
        if not (args.into and args.add):
            raise CliError("give both --into BUNDLE_DIR and --add VIEW.json", field="--add" if args.into else "--into")
        return _add_view(args)
    if args.scene is None or args.out is None:
        raise CliError("give --scene A|B and --out DIR (or --into DIR --add VIEW.json)",
                       field="--scene" if args.scene is None else "--out")
    if args.scene not in ("A", "B"):
        raise CliError(f"unknown scene {args.scene!r}; use A or B", field="--scene")
    if not (0.05 <= args.scale <= 1.0):
        raise CliError(f"scale {args.scale} out of range; use 0.05 .. 1.0", field="--scale")
    if args.captures < 1:
        raise CliError("at least one capture is needed", field="--captures")
    if args.shots < 0:
        raise CliError("shots must be >= 0", field="--shots")
    if args.shot_images and args.shots < 1:
        raise CliError("--shot-images renders the evaluation shots; give their number with --shots N (N >= 1)",
                       field="--shot-images")
    if not (0.0 <= args.capture_spread <= 600.0):
        raise CliError(f"capture spread {args.capture_spread} mm out of range; use 0 .. 600",
                       field="--capture-spread")
    if not (0.0 <= args.floor_tilt <= 2.0):
        raise CliError(f"floor tilt {args.floor_tilt} deg out of range; use 0 .. 2 (degrees, e.g. 0.05)",
                       field="--floor-tilt")
    print_scale = _print_scale_arg(args.print_scale, args.scene, args.seed, args.print_scale_spread)
    truth = simulate_scene(args.scene, args.seed, Path(args.out), scale=args.scale,
                           captures=args.captures, shots=args.shots,
                           images_per_link=args.images_per_link, nest_stereo=args.nest_stereo,
                           imu=args.imu, print_scale=print_scale,
                           print_scale_spread=args.print_scale_spread, shot_images=args.shot_images,
                           capture_spread_mm=args.capture_spread, robot_seed=args.robot_seed,
                           floor_tilt_deg=args.floor_tilt, intrinsics_error=args.intrinsics_error)
    robot = "" if args.robot_seed is None else f", robot seed {args.robot_seed}"
    print(f"Scene {args.scene}, seed {args.seed}{robot}: bundle written to {args.out} "
          f"(truth.json beside session.json)")
    del truth
    return 0


def cmd_export(args) -> int:
    from .exports import all_exports  # deferred: chaincal --help loads no exports

    from .bundle import load_bundle  # deferred: chaincal --help loads no OpenCV/pydantic (bundle)

    doc = _read_result(args.result)
    lb = load_bundle(args.bundle) if args.bundle else None
    bundle = lb.bundle if lb else None
    cameras = {k: v.model_dump() for k, v in bundle.cameras.items()} if bundle else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    skipped: list[str] = []
    for e in all_exports(doc, cameras, parent_frame=args.parent_frame, child_frame=args.child_frame,
                         skipped=skipped):
        (out / e.filename).write_bytes(e.to_bytes())
        print(out / e.filename)
    if lb is not None and not args.no_scene:
        from .exports import scene_page  # deferred: chaincal --help loads no exports

        e = scene_page(lb.bundle, doc, lb.images)
        (out / e.filename).write_bytes(e.to_bytes())
        print(out / e.filename)
    if bundle is None:
        skipped.append("no camera intrinsics files (OpenCV YAML, camera_info) and no 3D scene page "
                       "(<name>_scene.html): the result holds no cameras; give the bundle with --bundle DIR for them")
    for why in skipped:
        print(f"chaincal: note: {why}", file=sys.stderr)
    return 0


def cmd_report(args) -> int:
    from .report import calibration_report  # deferred: chaincal --help loads no report (matplotlib)

    from .bundle import load_bundle  # deferred: chaincal --help loads no OpenCV/pydantic (bundle)

    doc = _read_result(args.result)
    lb = load_bundle(args.bundle) if args.bundle else None
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_bytes(calibration_report(doc, lb and lb.bundle, images=lb and lb.images))
    print(args.out)
    return 0


class CommandParser(argparse.ArgumentParser):
    """The parser of one sub-command: ``--help`` states each option's default when it has one
    worth showing (not None, not a flag's False) and its help text does not state it already."""

    def add_argument(self, *args, **kw):
        d = kw.get("default")
        text = kw.get("help") or ""
        optional = bool(args) and str(args[0]).startswith("-")
        if optional and d is not None and d is not False and d is not argparse.SUPPRESS \
                and "default" not in text and text is not argparse.SUPPRESS:
            kw["help"] = f"{text} (default: %(default)s)".strip()
        return super().add_argument(*args, **kw)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``chaincal`` parser; the module of ``command`` (see :data:`EXTERNAL_COMMANDS`) is
    imported to register its arguments, the other external commands get their help line only."""

    ap = argparse.ArgumentParser(prog="chaincal", description=__doc__.splitlines()[0])
    ap.add_argument("--version", action="version", version=f"chaincal {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=CommandParser)

    p = sub.add_parser("run", help="compute the calibration of a bundle folder or zip")
    p.add_argument("bundle", help="bundle folder (with session.json) or zip")
    p.add_argument("--out", help="result JSON (chaincal-result/1); default: stdout")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--no-adjust", action="store_true",
                   help="only the paper's sequential pipeline (no joint adjustment / uncertainty)")
    p.add_argument("--strict", action="store_true",
                   help="exit 3 when a check fails (the result is written all the same)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("precision", help="precision of repeated calibrations")
    p.add_argument("results", nargs="+", metavar="RESULT.json")
    p.add_argument("--out")
    p.set_defaults(func=cmd_precision)

    p = sub.add_parser("evaluate", help="accuracy of calibrations against evaluation shots")
    p.add_argument("--shots", required=True, metavar="BUNDLE_DIR",
                   help="bundle with an evaluation block (reference point and shots)")
    p.add_argument("results", nargs="+", metavar="RESULT.json")
    p.add_argument("--out")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("simulate", help="render a simulated bundle of the paper's set-up")
    p.add_argument("--scene", help="A (one intermediate plate) or B (two, longer)")
    p.add_argument("--seed", type=int, default=0, help="the set-up: plates, cameras, noise")
    p.add_argument("--robot-seed", type=int, default=None, metavar="R",
                   help="the robot (camera mount, reflector lever arm) from this seed alone, so "
                   "bundles of different --seed calibrate the same robot (default: from --seed)")
    p.add_argument("--out")
    p.add_argument("--into", metavar="BUNDLE_DIR",
                   help="with --add: render one more view into this simulated bundle folder")
    p.add_argument("--add", metavar="VIEW.json",
                   help="a next-best candidate (chain_image or nest_stereo with H_plate_camera, capture "
                        "or shot with robot_pose) or a whole next-best answer (its top one)")
    p.add_argument("--scale", type=float, default=1.0, help="image scale (1 = full resolution)")
    p.add_argument("--captures", type=int, default=1)
    p.add_argument("--shots", type=int, default=0)
    p.add_argument("--images-per-link", type=int, default=1)
    p.add_argument("--nest-stereo", action="store_true", help="nests measured by stereo images")
    p.add_argument("--imu", action="store_true", help="IMU headings with a heading alignment block")
    p.add_argument("--print-scale", metavar="P0=0.9963,P2=1.002",
                   help="plates printed at these factors of their nominal size (the bundle states the nominal)")
    p.add_argument("--print-scale-spread", type=float, default=0.0, metavar="S",
                   help="the other plates printed 1 +- S (uniform, from the seed), e.g. 0.003")
    p.add_argument("--shot-images", action="store_true",
                   help="also render one robot image per evaluation shot (eval/NN.png) with the reference mark")
    p.add_argument("--capture-spread", type=float, default=100.0, metavar="MM",
                   help="robot positions of the captures vary by +- MM (default 100)")
    p.add_argument("--floor-tilt", type=float, default=0.0, metavar="DEG",
                   help="the floor tilts each robot pose by DEG (1 sigma per axis; half common to all poses, "
                        "half per pose); the bundle states robot.floor_tilt_sigma_deg")
    p.add_argument("--intrinsics-error", action="store_true",
                   help="the bundle's intrinsics are off by a draw of the std_deviations it states")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("export", help="write every download of a result (OpenCV, ROS 2, URDF, HALCON, CSV)")
    p.add_argument("result", metavar="RESULT.json")
    p.add_argument("--bundle", help="the bundle, for the camera intrinsics files and the 3D scene page")
    p.add_argument("--out", required=True, help="folder for the files")
    p.add_argument("--no-scene", action="store_true", help="leave out the 3D scene page (<name>_scene.html)")
    p.add_argument("--parent-frame", default="base_link", help="ROS/URDF parent frame (the robot, RCS)")
    p.add_argument("--child-frame", default="camera_optical_frame", help="ROS/URDF child frame (CCS)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("report", help="PDF report of one calibration")
    p.add_argument("result", metavar="RESULT.json")
    p.add_argument("--bundle", help="the bundle, for the set-up section")
    p.add_argument("--out", required=True, help="PDF file")
    p.set_defaults(func=cmd_report)

    _add_external_commands(sub, command)
    return ap


def _command_word(argv: list[str]) -> str | None:
    """The sub-command named in ``argv`` (top-level options take no values), or None."""
    return next((a for a in argv if not a.startswith("-")), None)


def _add_external_commands(sub, command: str | None) -> None:
    """Register the commands of :data:`EXTERNAL_COMMANDS`: the module of ``command`` for real,
    every other one as a light entry (its help line only) that is never run."""
    done: set[str] = set()
    wanted = EXTERNAL_COMMANDS.get(command or "")
    if wanted:
        module, func, _ = wanted
        try:
            register = getattr(importlib.import_module(module), func)
        except ImportError as e:  # an optional dependency of the service is missing
            raise CliError(f"the {command!r} command is not available ({e})", field=command) from None
        before = set(sub.choices)
        register(sub)
        done = set(sub.choices) - before
    for name, (_, _, help_line) in EXTERNAL_COMMANDS.items():
        if name not in done and name not in sub.choices:
            sub.add_parser(name, help=help_line, add_help=False)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        ap = build_parser(_command_word(argv))
    except (ChaincalError, CommandError) as e:
        print(f"chaincal: error: {e}", file=sys.stderr)
        return 2
    args = ap.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ChaincalError, CommandError) as e:
        print(f"chaincal: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"chaincal: error: {e.filename or ''}: {e.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
