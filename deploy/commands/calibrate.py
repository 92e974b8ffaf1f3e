"""``kbarena calibrate target|camera|table|projector|lamp``: measure, report the error, write the file.

Print the targets first (``target board``, ``target markers``), then run the
steps in order: camera (intrinsics), table (camera pose), then projector
and/or lamp, which need the posed camera. Every step runs on a live camera
(``--device``) or on saved photos; ``--twin`` runs it against the twin (known
truth, no hardware) and adds the error against that truth to the summary.
``--update-config arena.toml`` writes where the new file is into the config.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from arena.config import ArenaConfig, config_from_dict, load_config
from arena.errors import ConfigError


def _progress(quiet: bool):
    if quiet:
        return lambda s: None
    return lambda s: print(f"  {s}", file=sys.stderr, flush=True)


def _warn(s: str) -> None:
    """Warnings show even with --quiet: they say the result may be wrong."""
    print(f"kbarena: {s}", file=sys.stderr, flush=True)


def _common(p: argparse.ArgumentParser, *, live: bool = True):
    p.add_argument("--config", type=Path, default=None, help="arena config (TOML); built-in defaults if omitted")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for calibration files and reports (default: calibration.output_dir, "
                        "relative to the config's folder)")
    p.add_argument("--twin", action="store_true", help="calibrate the twin (known truth, no hardware)")
    p.add_argument("--twin-size", default=None, metavar="WxH",
                   help="twin camera resolution (default: [camera] width x height)")
    p.add_argument("--seed", type=int, default=0, help="twin truth and noise seed (use the same for every step)")
    p.add_argument("--twin-lens", choices=("pinhole", "fisheye"), default="pinhole",
                   help="the twin camera's lens (fisheye: a 110-degree wide-angle lens 0.7 m over the table)")
    if live:
        p.add_argument("--device", default=None, help="live camera (OpenCV index or URL)")
    p.add_argument("--update-config", type=Path, default=None, metavar="ARENA_TOML",
                   help="write the new file's path into this arena config (comments kept; the old config is "
                        "kept under previous/)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr (warnings still show)")


def register(sub):
    p = sub.add_parser("calibrate", help="calibrate camera, table, projector or lamp; writes files and a PNG report",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    s = p.add_subparsers(dest="step", metavar="STEP")
    s.required = True

    tg = s.add_parser("target", help="printable targets (PDF + PNG at exact scale) and the config lines for them",
                      description="Write a printable board (chessboard or ChArUco) or the ArUco marker sheets "
                                  "for the table, at exact physical scale with a 100 mm ruler, and print the "
                                  "config lines that describe them.",
                      formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    tg.add_argument("what", choices=("board", "markers"), nargs="?", default="board",
                    help="board: the intrinsics target; markers: the table's ArUco markers and where they go")
    tg.add_argument("--config", type=Path, default=None, help="arena config (TOML); built-in defaults if omitted")
    tg.add_argument("--board", default=None, metavar="SPEC", help=_BOARD_HELP)
    tg.add_argument("--paper", default="A4", help="A4, A3, A2, letter, tabloid, or fit (a page just big enough)")
    tg.add_argument("--dpi", type=int, default=300, help="resolution of the PNG (the PDF is vector)")
    tg.add_argument("--out", type=Path, default=None, help="folder (default: calibration.output_dir)")
    tg.add_argument("--update-config", type=Path, default=None, metavar="ARENA_TOML",
                    help="write the board into [calibration.board] of this config")
    tg.add_argument("--quiet", action="store_true", help="no progress on stderr")
    tg.set_defaults(func=run_target)

    c = s.add_parser("camera", help="intrinsics and lens distortion from chessboard / ChArUco views",
                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(c)
    c.add_argument("--images", type=Path, default=None, help="folder of board photographs")
    c.add_argument("--views", type=int, default=15, help="views to collect (twin, live camera)")
    c.add_argument("--board", default=None, metavar="SPEC", help=_BOARD_HELP + " (default: [calibration.board])")
    c.add_argument("--lens", choices=("pinhole", "rational", "fisheye", "auto"), default=None,
                   help="lens model; auto compares them on held-out views (default: calibration.intrinsics.lens)")
    c.set_defaults(func=run_camera)

    t = s.add_parser("table", help="camera pose over the table from ArUco markers at measured positions",
                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(t)
    t.add_argument("--image", type=Path, action="append", default=None,
                   help="photo(s) of the markers on the table (repeat to average)")
    t.add_argument("--intrinsics", type=Path, default=None, help="intrinsics file (default OUT/camera_intrinsics.json)")
    t.set_defaults(func=run_table)

    pr = s.add_parser("projector", help="projector <-> table from projected ArUco markers",
                      description="Live: --device N shows the pattern on [light_driver.projector] and grabs it. "
                                  "From photos: --write-pattern writes the pattern image; show it full screen "
                                  "on the projector, photograph the table with the calibrated camera, then "
                                  "run with --image PHOTO (repeat to average).",
                      formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(pr)
    pr.add_argument("--camera", type=Path, default=None, help="posed camera file (default OUT/camera.json)")
    pr.add_argument("--write-pattern", type=Path, default=None, nargs="?", const=True, metavar="PNG",
                    help="write the pattern to show (default OUT/projector_pattern.png) and stop")
    pr.add_argument("--image", type=Path, action="append", default=None,
                    help="photo(s) of the projected pattern on the table")
    pr.add_argument("--pattern", type=Path, default=None,
                    help="the pattern image that was shown (default OUT/projector_pattern.png when it exists)")
    pr.set_defaults(func=run_projector)

    la = s.add_parser("lamp", help="pan-tilt lamp geometry from a sweep of the spot",
                      description="Live: --device N drives the [light_driver] dmx/can lamp through the sweep. "
                                  "From photos: --write-sweep lists the settings and the photo names; take "
                                  "dark.jpg with the lamp off and one photo per setting, named by pan and "
                                  "tilt (pan120.0_tilt140.0.jpg), then run with --images DIR.",
                      formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(la)
    la.add_argument("--camera", type=Path, default=None, help="posed camera file (default OUT/camera.json)")
    la.add_argument("--images", type=Path, default=None, help="folder of lamp photos named by pan/tilt, and dark.jpg")
    la.add_argument("--write-sweep", type=Path, default=None, nargs="?", const=True, metavar="CSV",
                    help="write the sweep's settings and photo names (default OUT/lamp_sweep.csv) and stop")
    la.set_defaults(func=run_lamp)


_BOARD_HELP = ("the board, e.g. chessboard:9x6:25mm (inner corners) or charuco:5x7:40mm:20mm:DICT_6X6_250 "
               "(squares; add :legacy for OpenCV's pre-4.6 layout)")


# --------------------------------------------------------------------------- shared set-up

def _setup(args):
    from calibration.config import calibration_config

    from dataclasses import replace

    from calibration.boardspec import parse_board

    cfg: ArenaConfig = load_config(args.config) if args.config else config_from_dict({})
    ccfg = calibration_config(cfg)
    if getattr(args, "board", None):
        ccfg = replace(ccfg, board=parse_board(args.board, ccfg.board))
    if getattr(args, "lens", None):
        ccfg = replace(ccfg, intrinsics=replace(ccfg.intrinsics, lens=args.lens))
    if args.out is not None:
        out = args.out
    else:
        base = Path(cfg.file).resolve().parent if cfg.file else Path.cwd()
        out = base / ccfg.output_dir
    return cfg, ccfg, out


def _twin(args, cfg, ccfg):
    from calibration.twin import make_twin, twin_truth

    w = h = None
    if args.twin_size:
        try:
            w, h = (int(v) for v in args.twin_size.lower().split("x"))
            if w < 64 or h < 48:
                raise ValueError
        except ValueError:
            raise ConfigError(None, "--twin-size", f"must be WIDTHxHEIGHT, at least 64x48; got {args.twin_size!r}") from None
    truth = twin_truth(cfg, ccfg, width=w, height=h, seed=args.seed, lens=args.twin_lens)
    return truth, make_twin(truth, cfg, seed=args.seed)


def _no_source(step: str, options: str):
    raise ConfigError(None, None, f"calibrate {step}: give {options} (or --twin to try it on the twin)")


def _finish(out, args, wire=None) -> int:
    """Print the summary; with --update-config, ``wire(config)`` writes the file into it."""
    print(out.summary)
    if not args.quiet:
        print(f"  wrote {out.file} and {out.report}", file=sys.stderr)
    if args.update_config is not None and wire is not None:
        line = wire(args.update_config)
        if not args.quiet:
            print(f"  {args.update_config}: {line}", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- steps

def run_target(args) -> int:
    from calibration import wiring
    from calibration.boardspec import format_board, toml_lines
    from calibration.config import default_table_markers
    from calibration.printing import board_target, marker_sheets, table_markers_toml

    args.twin = False
    cfg, ccfg, out = _setup(args)
    if args.dpi < 72 or args.dpi > 1200:
        raise ConfigError(None, "--dpi", f"must be from 72 to 1200, got {args.dpi}")
    if args.what == "board":
        b = ccfg.board
        stem = out / ("target_" + format_board(b).replace(":", "_").replace(".", "p"))
        written, page = board_target(b, stem, paper=args.paper, dpi=args.dpi)
        print(toml_lines(b), end="")
        if args.update_config is not None:
            line = wiring.set_board(args.update_config, b)
            if not args.quiet:
                print(f"  {args.update_config}: {line}", file=sys.stderr)
    else:
        if args.update_config is not None:
            raise ConfigError(None, "--update-config", "the marker positions must be measured on the table "
                                                       "first; paste the printed lines and correct them")
        markers = ccfg.table.markers or default_table_markers(cfg.table.width, cfg.table.height)
        written = marker_sheets(ccfg.table, markers, cfg.table.width, cfg.table.height, out / "table_markers",
                                paper=args.paper, dpi=args.dpi)
        print(table_markers_toml(ccfg.table, markers), end="")
    if not args.quiet:
        print("  wrote " + ", ".join(str(w) for w in written), file=sys.stderr)
        print("  print at 100 % (actual size) and check the 100 mm ruler before use", file=sys.stderr)
    return 0


def run_camera(args) -> int:
    from calibration import metrics, wiring
    from calibration.pipeline import camera_step
    from calibration.sources import LiveCamera, image_folder, live_board_views
    from calibration.targets import Board

    cfg, ccfg, out = _setup(args)
    prog = _progress(args.quiet)
    truth = None
    folder = None
    if args.twin:
        truth, twin = _twin(args, cfg, ccfg)
        tex, origin, texel = Board(ccfg.board).texture()
        prog(f"rendering {args.views} board views on the twin ({truth.camera.width}x{truth.camera.height}, "
             f"{truth.camera.lens} lens)")
        imgs, _ = twin.board_views(tex, origin, texel, args.views)
        images = [(f"twin {i:03d}", im) for i, im in enumerate(imgs)]
    elif args.images is not None:
        images = image_folder(args.images, quiet=args.quiet)
        folder = args.images.resolve()
    elif args.device is not None:
        cam = LiveCamera(_device(args.device), cfg.camera.width, cfg.camera.height)
        try:
            images = live_board_views(cam, Board(ccfg.board).detect, args.views, progress=prog)
        finally:
            cam.close()
    else:
        _no_source("camera", "--images DIR or --device N")
    res = camera_step(images, ccfg, out, prog, warn=_warn, folder=folder)
    if truth is not None:
        res.summary += (f"; vs twin truth: focal {metrics.focal_error_pct(truth.camera, res.result.camera):.3f} %, "
                        f"distortion {metrics.distortion_error_px(truth.camera, res.result.camera):.3f} px")
    return _finish(res, args, (lambda c: wiring.set_board(c, ccfg.board)) if args.board else None)


def _device(v):
    return int(v) if str(v).isdigit() else v


def run_table(args) -> int:
    from calibration import files, metrics, wiring
    from calibration.config import default_table_markers
    from calibration.pipeline import table_step
    from calibration.sources import LiveCamera, read_image
    from calibration.twin import lay_markers

    cfg, ccfg, out = _setup(args)
    prog = _progress(args.quiet)
    intr = files.load_intrinsics(args.intrinsics or out / files.INTRINSICS)
    markers = ccfg.table.markers
    truth = None
    names = None
    if args.twin:
        truth, twin = _twin(args, cfg, ccfg)
        if not markers:
            markers = default_table_markers(cfg.table.width, cfg.table.height)
            prog("no [calibration.table] markers in the config: the twin lays the default eight")
        lay_markers(twin, markers, ccfg)
        frames = [twin.grab() for _ in range(ccfg.table.frames)]
    else:
        if not markers:
            raise ConfigError(cfg.file, "calibration.table.markers",
                              "list the markers' ids and measured table positions, e.g. "
                              "markers = [{id = 0, x = -0.5, y = -0.35}, ...] "
                              "(`kbarena calibrate target markers` prints them with the sheets)")
        if args.image:
            frames = [read_image(p, quiet=args.quiet) for p in args.image]
            names = [str(p.resolve()) for p in args.image]
        elif args.device is not None:
            cam = LiveCamera(_device(args.device), intr.width, intr.height)
            try:
                frames = [cam.grab() for _ in range(ccfg.table.frames)]
            finally:
                cam.close()
        else:
            _no_source("table", "--image FILE or --device N")
    for f in frames:
        if f.shape[:2] != (intr.height, intr.width):
            raise ConfigError(None, "--image", f"frame is {f.shape[1]}x{f.shape[0]}, the intrinsics are for "
                                               f"{intr.width}x{intr.height}")
    res = table_step(intr, frames, markers, ccfg, out, cfg.table.width, cfg.table.height, prog, images=names)
    if truth is not None:
        pts = metrics.table_grid(cfg.table.width, cfg.table.height)
        cam = res.result.camera
        res.summary += (f"; vs twin truth: {metrics.camera_table_error_mm(truth.camera, cam, pts):.2f} mm at the table, "
                        f"{metrics.camera_table_error_mm(truth.camera, cam, pts, ccfg.robot_height):.2f} mm at robot tops")
    return _finish(res, args, lambda c: wiring.set_file(c, "camera", "calibration", res.file))


def _photo_source(photos):
    """``grab`` over saved photos, one after the other."""
    it = iter(photos)
    return lambda: next(it)


def _projector_pattern_check(path: Path, pattern, ccfg):
    from calibration.sources import read_image

    shown = read_image(path)
    pc = ccfg.projector
    if shown.shape != pattern.image.shape or not (shown == pattern.image).all():
        raise ConfigError(str(path), None, f"is not the pattern [calibration.projector] describes "
                                           f"({pc.width}x{pc.height}, {pc.markers_x}x{pc.markers_y} markers of "
                                           f"{pc.dictionary}); write it again with --write-pattern, or use the "
                                           "config it was written with")


def run_projector(args) -> int:
    from arena.atomic import atomic_write
    from calibration import files, metrics, wiring
    from calibration.hardware import ProjectorWindow
    from calibration.pipeline import projector_step
    from calibration.projector import marker_pattern
    from calibration.sources import LiveCamera, read_image

    cfg, ccfg, out = _setup(args)
    prog = _progress(args.quiet)
    default_pattern = out / "projector_pattern.png"
    if args.write_pattern is not None:
        import cv2

        dest = default_pattern if args.write_pattern is True else args.write_pattern
        ok, png = cv2.imencode(".png", marker_pattern(ccfg.projector).image)
        atomic_write(dest, png.tobytes())
        pc = ccfg.projector
        print(f"projector: wrote the pattern {dest} ({pc.width}x{pc.height}); show it full screen on the projector "
              f"(pixel for pixel, no scaling), photograph the table with the calibrated camera, then run "
              f"`kbarena calibrate projector --image PHOTO`")
        return 0
    cam = files.load_posed_camera(args.camera or out / files.CAMERA)
    truth = None
    if args.twin:
        truth, twin = _twin(args, cfg, ccfg)
        res = projector_step(cam, twin.show, twin.grab, ccfg, out, cfg.table.width, cfg.table.height, progress=prog)
    elif args.image:
        pattern = marker_pattern(ccfg.projector)
        pat = args.pattern or (default_pattern if default_pattern.exists() else None)
        if pat is not None:
            _projector_pattern_check(pat, pattern, ccfg)
        photos = [read_image(p, quiet=args.quiet) for p in args.image]
        for p, ph in zip(args.image, photos):
            if ph.shape[:2] != (cam.height, cam.width):
                raise ConfigError(str(p), None, f"is {ph.shape[1]}x{ph.shape[0]}, the camera calibration is for "
                                                f"{cam.width}x{cam.height}")
        res = projector_step(cam, lambda img: None, _photo_source(photos), ccfg, out, cfg.table.width,
                             cfg.table.height, progress=prog, frames=len(photos),
                             images=[str(p.resolve()) for p in args.image])
    elif args.device is not None:
        live = LiveCamera(_device(args.device), cam.width, cam.height)
        win = ProjectorWindow(cfg, ccfg.projector.width, ccfg.projector.height)
        try:
            res = projector_step(cam, win.show, live.grab, ccfg, out, cfg.table.width, cfg.table.height,
                                 wait=lambda: win.wait(0.5), progress=prog)
        finally:
            win.close()
            live.close()
    else:
        _no_source("projector", "--image PHOTO (after --write-pattern) or --device N (the camera; the projector "
                                "is [light_driver.projector])")
    if truth is not None:
        pts = metrics.table_grid(cfg.table.width, cfg.table.height)
        res.summary += f"; vs twin truth: {metrics.projector_error_mm(truth.projector, res.result.projector, pts):.2f} mm"
    return _finish(res, args, lambda c: wiring.set_file(c, "light_driver.projector", "map", res.file))


def _lamp_from_photos(args, cam, prog):
    from calibration.lamp import detect_spot
    from calibration.sources import lamp_photos, read_image

    dark_path, shots = lamp_photos(args.images)
    dark = read_image(dark_path, quiet=args.quiet)
    obs = []
    for pan, tilt, f in shots:
        o = detect_spot(read_image(f, quiet=args.quiet), dark, cam)
        o.pan, o.tilt = pan, tilt
        prog(f"{f.name}: " + (f"spot at ({o.xy[0]:+.3f}, {o.xy[1]:+.3f}) m" if o.xy is not None else o.reason))
        obs.append(o)
    return obs, [str(dark_path.resolve())] + [str(f.resolve()) for _, _, f in shots]


def _write_sweep(args, ccfg, out) -> int:
    from arena.atomic import atomic_write
    from calibration.sources import sweep_file_name

    dest = out / "lamp_sweep.csv" if args.write_sweep is True else args.write_sweep
    rows = ["pan_deg,tilt_deg,photo", f"{ccfg.lamp.pan[0]:.1f},{ccfg.lamp.tilt[0]:.1f},dark.jpg (lamp off)"]
    for j, t in enumerate(ccfg.lamp.tilt):
        for pan in (ccfg.lamp.pan if j % 2 == 0 else list(reversed(ccfg.lamp.pan))):
            rows.append(f"{pan:.1f},{t:.1f},{sweep_file_name(pan, t)}")
    atomic_write(dest, "\n".join(rows) + "\n")
    print(f"lamp: wrote {dest}: {len(rows) - 2} settings; photograph each (after the lamp settles) under the name "
          "given, and dark.jpg with the lamp off, then run `kbarena calibrate lamp --images DIR`")
    return 0


def run_lamp(args) -> int:
    from arena.models import LampModel
    from calibration import files, metrics, wiring
    from calibration.hardware import RawLamp
    from calibration.pipeline import lamp_step
    from calibration.sources import LiveCamera

    cfg, ccfg, out = _setup(args)
    if args.write_sweep is not None:
        return _write_sweep(args, ccfg, out)
    prog = _progress(args.quiet)
    cam = files.load_posed_camera(args.camera or out / files.CAMERA)
    nominal = LampModel(position=[0.0, 0.0, ccfg.lamp.height_guess])
    truth = None
    if args.twin:
        truth, twin = _twin(args, cfg, ccfg)
        res = lamp_step(cam, twin.set_lamp, twin.grab, ccfg, out, cfg.table.width, cfg.table.height,
                        nominal=nominal, progress=prog)
    elif args.images is not None:
        obs, names = _lamp_from_photos(args, cam, prog)
        res = lamp_step(cam, None, None, ccfg, out, cfg.table.width, cfg.table.height, nominal=nominal,
                        progress=prog, observations=obs, images=names)
    elif args.device is not None:
        live = LiveCamera(_device(args.device), cam.width, cam.height)
        lamp = RawLamp(cfg, nominal)
        try:
            res = lamp_step(cam, lamp.set, live.grab, ccfg, out, cfg.table.width, cfg.table.height, nominal=nominal,
                            wait=lambda: lamp.wait(ccfg.lamp.settle_s), progress=prog)
        finally:
            lamp.close()
            live.close()
    else:
        _no_source("lamp", "--images DIR (photos named by pan/tilt) or --device N (the camera; the lamp is the "
                           "[light_driver] dmx/can backend)")
    if truth is not None:
        pts = metrics.table_grid(cfg.table.width, cfg.table.height)
        res.summary += f"; vs twin truth: {metrics.lamp_error_mm(truth.lamp, res.result.lamp, pts):.2f} mm"
    return _finish(res, args, lambda c: wiring.set_file(c, wiring.lamp_section(c), "lamp", res.file))
