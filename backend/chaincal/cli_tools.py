"""Set-up commands of the ``chaincal`` command line: ``board`` (a printable ChArUco board at true
scale), ``calibrate-camera`` (intrinsics from images of one plate) and ``init`` (a session.json
template to fill in by hand or from tracker exports).

Registered lazily by :mod:`chaincal.cli` (see ``EXTERNAL_COMMANDS``): this module imports
OpenCV, which ``chaincal --help`` must not.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .errors import ChaincalError


def _plate_spec(text: str | None, args) -> "PlateSpec":  # noqa: F821 - imported on use
    """The plate of ``--plate``: JSON text, a JSON file, or ``SESSION.json:NAME`` (a plate of a
    bundle's session.json); else the ``--squares`` ... options."""
    from pydantic import ValidationError  # deferred: chaincal board/init --help load no pydantic

    from .targets import PlateSpec  # deferred: chaincal board/init --help load no OpenCV (targets)

    doc = None
    if text:
        path, _, name = text.rpartition(":") if not text.lstrip().startswith("{") else ("", "", "")
        if path and Path(path).is_file():
            session = _read_json(Path(path))
            plates = session.get("plates") or {}
            if name not in plates:
                raise ChaincalError(f"no plate {name!r} in {path} (plates: {', '.join(plates) or 'none'})",
                                    field="--plate")
            doc = plates[name]
        elif Path(text).is_file():
            doc = _read_json(Path(text))
        else:
            try:
                doc = json.loads(text)
            except json.JSONDecodeError:
                raise ChaincalError(f"{text!r} is neither a plate JSON, a JSON file nor SESSION.json:PLATE",
                                    field="--plate") from None
    else:
        if not (args.squares and args.square_mm and args.marker_mm and args.dictionary):
            raise ChaincalError("give --plate, or --squares NXxNY --square-mm --marker-mm --dictionary",
                                field="--plate")
        try:
            nx, ny = (int(v) for v in args.squares.lower().split("x"))
        except ValueError:
            raise ChaincalError(f"{args.squares!r}: use columns x rows, e.g. 12x9", field="--squares") from None
        doc = {"squares": [nx, ny], "square_mm": args.square_mm, "marker_mm": args.marker_mm,
               "dictionary": args.dictionary, "first_marker_id": args.first_id}
    try:
        return PlateSpec(**doc)
    except (ValidationError, TypeError) as e:
        msg = e.errors()[0]["msg"] if isinstance(e, ValidationError) else str(e)
        raise ChaincalError(f"not a plate: {msg}", field="--plate") from None


def _read_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ChaincalError(f"not a readable JSON file ({e})", file=str(path)) from None
    if not isinstance(doc, dict):
        raise ChaincalError("not a JSON object", file=str(path))
    return doc


def _add_plate_options(p) -> None:
    p.add_argument("--plate", metavar="JSON|FILE|SESSION.json:NAME",
                   help='the plate: JSON text, a JSON file, or a plate of a session.json, e.g. session.json:P0')
    p.add_argument("--squares", metavar="NXxNY", help="instead of --plate: squares, columns x rows, e.g. 12x9")
    p.add_argument("--square-mm", type=float, help="square side [mm]")
    p.add_argument("--marker-mm", type=float, help="marker side [mm]")
    p.add_argument("--dictionary", help="OpenCV ArUco dictionary, e.g. DICT_5X5_1000")
    p.add_argument("--first-id", type=int, default=0, help="id of the board's first marker")


def cmd_board(args) -> int:
    from . import boards  # deferred: chaincal calibrate-camera/init load no board drawing

    spec = _plate_spec(args.plate, args)
    out = Path(args.out)
    kind = out.suffix.lower().lstrip(".")
    if kind not in ("png", "pdf"):
        raise ChaincalError(f"{out.name}: the board is written as .png or .pdf", field="--out")
    if not (50 <= args.dpi <= 2400):
        raise ChaincalError(f"{args.dpi} dpi out of range; use 50 .. 2400", field="--dpi")
    try:
        data = (boards.board_png(spec, args.dpi, args.margin_mm) if kind == "png"
                else boards.board_pdf(spec, args.margin_mm, args.name))
    except ChaincalError as e:
        raise ChaincalError(e.message, field=e.field or "--plate") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    w, h = spec.size_mm
    px = boards.board_pixels(spec, args.dpi / boards.MM_PER_INCH, args.margin_mm)
    how = (f"{args.dpi:g} dpi, {px[0]} x {px[1]} px" if kind == "png" else "page {:g} x {:g} mm".format(*boards.pdf_page_mm(spec, args.margin_mm)))
    print(f"chaincal: board {w:g} x {h:g} mm ({boards.id_range_text(spec)}; {how}) -> {out}; print at 100 % "
          "(no fit-to-page), then measure it (docs/wizard.md, print scale)")
    return 0


def cmd_calibrate_camera(args) -> int:
    import cv2  # deferred: the subcommands' --help load no OpenCV

    from .calibrate import calibrate_camera  # deferred: the subcommands' --help load no OpenCV (calibrate)

    spec = _plate_spec(args.plate, args)
    images = []
    for name in args.images:
        p = Path(name)
        if not p.is_file():
            raise ChaincalError("no such image file", file=name)
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ChaincalError("not a readable image (PNG, JPEG, TIFF or BMP)", file=name)
        images.append((name, img))
    res = calibrate_camera(images, spec, fix_k3=args.fix_k3, zero_tangent=args.zero_tangent,
                           fix_aspect=args.fix_aspect)
    cam = dict(res.camera)
    cam["source"] = f"{args.name}: {cam['source']}"
    print(f"chaincal: camera {args.name}: {cam['width']} x {cam['height']} px, RMS {res.rms_px:.3f} px from "
          f"{sum(v.used for v in res.views)} of {len(res.views)} images, corners cover {res.coverage:.0%} of the sensor")
    for v in res.views:
        print(f"  {v.image}: " + (f"RMS {v.rms_px:.3f} px, {v.n_corners} corners" if v.used else f"left out: {v.reason}"))
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(cam, indent=2) + "\n")
        print(f"chaincal: camera written to {args.out}")
    if args.session:
        path = Path(args.session)
        session = _read_json(path)
        session.setdefault("cameras", {})[args.name] = cam
        path.write_text(json.dumps(session, indent=2) + "\n")
        print(f"chaincal: {path}: cameras.{args.name} set")
    if not (args.out or args.session):
        print(json.dumps(cam, indent=2))
    return 0


def session_template(scene: str = "A") -> dict:
    """A ``chaincal-bundle/1`` session.json to fill in: the paper's plates of ``scene``, nominal
    cameras, one chain image per link, certificate nests with tracker readings of matching
    distances, one robot capture. Every value marked ``REPLACE`` is an example."""
    from .simulate import aux_camera, plate_specs, robot_camera  # deferred: chaincal init's --help loads no simulator

    plates = {k: v.model_dump(mode="json") for k, v in plate_specs(scene).items()}
    names = list(plates)

    def cam(model, what):
        d = model.to_dict()
        d["source"] = f"REPLACE: {what} (chaincal calibrate-camera IMAGES --plate ...)"
        return d

    nests = {"r": [-16.0, -16.0, -10.0], "g": [176.0, -16.0, -10.0], "b": [-16.0, 128.0, -10.0]}
    at = [2400.0, 1300.0, 900.0]  # P0 seen from the tracker: the same distances between the nests
    return {
        "format": "chaincal-bundle/1", "name": "REPLACE: robot AMR-7, cell 3",
        "units": {"length": "mm", "angle": "deg"},
        "cameras": {"aux": cam(aux_camera(), "the auxiliary camera's intrinsics, at the focus and zoom "
                                            "of the chain images"),
                    "robot": cam(robot_camera(), "the robot camera's intrinsics")},
        "plates": plates, "reference_plate": names[0],
        "nests_in_reference_plate": nests,
        "chain": [{"image": f"chain/{i + 1:02d}.png", "camera": "aux", "plates": [a, b]}
                  for i, (a, b) in enumerate(zip(names, names[1:]))],
        "tracker": {"nests": {k: [at[0] + v[1], at[1] - v[0], at[2] - v[2]] for k, v in nests.items()}},
        "robot": {"name": "REPLACE: AMR-7", "reflector_rcs": [200.0, 0.0, 650.0]},
        "captures": [{"image": "robot/01.png", "camera": "robot", "plate": names[-1],
                      "robot_pose": {"reflector_tcs": [4100.0, 1500.0, 650.0], "yaw_deg": 180.0}}],
    }


def cmd_init(args) -> int:
    out = Path(args.dir)
    target = out / "session.json"
    if target.exists() and not args.force:
        raise ChaincalError("exists already; give another folder or --force", file=str(target))
    if args.scene not in ("A", "B"):
        raise ChaincalError(f"unknown scene {args.scene!r}; use A or B", field="--scene")
    doc = session_template(args.scene)
    for sub in ("chain", "robot"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(doc, indent=2) + "\n")
    images = [c["image"] for c in doc["chain"]] + [c["image"] for c in doc["captures"]]
    print(f"chaincal: {target} written (Scene {args.scene} layout): replace every REPLACE value and the "
          f"example numbers, put the images {', '.join(images)} beside it, then chaincal run {out}")
    return 0


def add_commands(subparsers) -> None:
    """Register ``board``, ``calibrate-camera`` and ``init`` on an argparse sub-parsers object."""
    p = subparsers.add_parser("board", help="a printable ChArUco board at true scale (PNG or PDF)")
    _add_plate_options(p)
    p.add_argument("--out", required=True, help="board.pdf (at physical size, with a 100 mm scale bar) or board.png")
    p.add_argument("--dpi", type=float, default=300.0, help="PNG resolution (recorded in the file)")
    p.add_argument("--margin-mm", type=float, default=10.0, help="white margin around the board [mm]")
    p.add_argument("--name", help="caption name on the PDF, e.g. P0")
    p.set_defaults(func=cmd_board)

    p = subparsers.add_parser("calibrate-camera", help="intrinsics of a camera from images of one ChArUco plate")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="4 or more images (10+ recommended), one resolution")
    _add_plate_options(p)
    p.add_argument("--name", default="aux", help="camera name (the key in session.json cameras)")
    p.add_argument("--out", help="write the camera JSON (a session.json cameras entry) here")
    p.add_argument("--session", metavar="SESSION.json", help="set cameras.NAME of this session.json")
    p.add_argument("--fix-k3", action="store_true", help="CALIB_FIX_K3: k3 = 0")
    p.add_argument("--zero-tangent", action="store_true", help="CALIB_ZERO_TANGENT_DIST: p1 = p2 = 0")
    p.add_argument("--fix-aspect", action="store_true", help="CALIB_FIX_ASPECT_RATIO: fx = fy")
    p.set_defaults(func=cmd_calibrate_camera)

    p = subparsers.add_parser("init", help="write a session.json template to fill in (a new bundle folder)")
    p.add_argument("dir", metavar="DIR", help="the bundle folder (created)")
    p.add_argument("--scene", default="A", help="plate layout of the template: A (P0-P1-P2) or B (P0-P1-P2-P3)")
    p.add_argument("--force", action="store_true", help="overwrite an existing session.json")
    p.set_defaults(func=cmd_init)
