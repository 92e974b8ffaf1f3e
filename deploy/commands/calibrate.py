"""``kbarena calibrate camera|table|projector|lamp``: measure, report the error, write the file.

Run the steps in order: camera (intrinsics), table (camera pose), then
projector and/or lamp, which need the posed camera. ``--twin`` runs each step
against the twin (known truth, no hardware) and adds the error against that
truth to the summary.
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


def _common(p: argparse.ArgumentParser, *, live: bool = True):
    p.add_argument("--config", type=Path, default=None, help="arena config (TOML); built-in defaults if omitted")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for calibration files and reports (default: calibration.output_dir, "
                        "relative to the config's folder)")
    p.add_argument("--twin", action="store_true", help="calibrate the twin (known truth, no hardware)")
    p.add_argument("--twin-size", default=None, metavar="WxH",
                   help="twin camera resolution (default: [camera] width x height)")
    p.add_argument("--seed", type=int, default=0, help="twin truth and noise seed (use the same for every step)")
    if live:
        p.add_argument("--device", default=None, help="live camera (OpenCV index or URL)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def register(sub):
    p = sub.add_parser("calibrate", help="calibrate camera, table, projector or lamp; writes files and a PNG report",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    s = p.add_subparsers(dest="step", metavar="STEP")
    s.required = True

    c = s.add_parser("camera", help="intrinsics and lens distortion from chessboard / ChArUco views",
                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(c)
    c.add_argument("--images", type=Path, default=None, help="folder of board photographs")
    c.add_argument("--views", type=int, default=15, help="views to collect (twin, live camera)")
    c.set_defaults(func=run_camera)

    t = s.add_parser("table", help="camera pose over the table from ArUco markers at measured positions",
                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(t)
    t.add_argument("--image", type=Path, action="append", default=None,
                   help="photo(s) of the markers on the table (repeat to average)")
    t.add_argument("--intrinsics", type=Path, default=None, help="intrinsics file (default OUT/camera_intrinsics.json)")
    t.set_defaults(func=run_table)

    pr = s.add_parser("projector", help="projector <-> table from projected ArUco markers",
                      formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(pr)
    pr.add_argument("--camera", type=Path, default=None, help="posed camera file (default OUT/camera.json)")
    pr.set_defaults(func=run_projector)

    la = s.add_parser("lamp", help="pan-tilt lamp geometry from a sweep of the spot",
                      formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _common(la)
    la.add_argument("--camera", type=Path, default=None, help="posed camera file (default OUT/camera.json)")
    la.set_defaults(func=run_lamp)


# --------------------------------------------------------------------------- shared set-up

def _setup(args):
    from calibration.config import calibration_config

    cfg: ArenaConfig = load_config(args.config) if args.config else config_from_dict({})
    ccfg = calibration_config(cfg)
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
    truth = twin_truth(cfg, ccfg, width=w, height=h, seed=args.seed)
    return truth, make_twin(truth, cfg, seed=args.seed)


def _no_source(step: str, options: str):
    raise ConfigError(None, None, f"calibrate {step}: give {options} (or --twin to try it on the twin)")


def _finish(out, args) -> int:
    print(out.summary)
    if not args.quiet:
        print(f"  wrote {out.file} and {out.report}", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- steps

def run_camera(args) -> int:
    from calibration import metrics
    from calibration.pipeline import camera_step
    from calibration.sources import LiveCamera, image_folder, live_board_views
    from calibration.targets import Board

    cfg, ccfg, out = _setup(args)
    prog = _progress(args.quiet)
    truth = None
    if args.twin:
        truth, twin = _twin(args, cfg, ccfg)
        tex, origin, texel = Board(ccfg.board).texture()
        prog(f"rendering {args.views} board views on the twin ({truth.camera.width}x{truth.camera.height})")
        imgs, _ = twin.board_views(tex, origin, texel, args.views)
        images = [(f"twin {i:03d}", im) for i, im in enumerate(imgs)]
    elif args.images is not None:
        images = image_folder(args.images)
    elif args.device is not None:
        cam = LiveCamera(_device(args.device), cfg.camera.width, cfg.camera.height)
        try:
            images = live_board_views(cam, Board(ccfg.board).detect, args.views, progress=prog)
        finally:
            cam.close()
    else:
        _no_source("camera", "--images DIR or --device N")
    res = camera_step(images, ccfg, out, prog)
    if truth is not None:
        res.summary += (f"; vs twin truth: focal {metrics.focal_error_pct(truth.camera, res.result.camera):.3f} %, "
                        f"distortion {metrics.distortion_error_px(truth.camera, res.result.camera):.3f} px")
    return _finish(res, args)


def _device(v):
    return int(v) if str(v).isdigit() else v


def run_table(args) -> int:
    from calibration import files, metrics
    from calibration.config import default_table_markers
    from calibration.pipeline import table_step
    from calibration.sources import LiveCamera, read_image
    from calibration.twin import lay_markers

    cfg, ccfg, out = _setup(args)
    prog = _progress(args.quiet)
    intr = files.load_intrinsics(args.intrinsics or out / files.INTRINSICS)
    markers = ccfg.table.markers
    truth = None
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
                              "markers = [{id = 0, x = -0.5, y = -0.35}, ...]")
        if args.image:
            frames = [read_image(p) for p in args.image]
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
    res = table_step(intr, frames, markers, ccfg, out, cfg.table.width, cfg.table.height, prog)
    if truth is not None:
        pts = metrics.table_grid(cfg.table.width, cfg.table.height)
        cam = res.result.camera
        res.summary += (f"; vs twin truth: {metrics.camera_table_error_mm(truth.camera, cam, pts):.2f} mm at the table, "
                        f"{metrics.camera_table_error_mm(truth.camera, cam, pts, ccfg.robot_height):.2f} mm at robot tops")
    return _finish(res, args)


def run_projector(args) -> int:
    from calibration import files, metrics
    from calibration.hardware import ProjectorWindow
    from calibration.pipeline import projector_step
    from calibration.sources import LiveCamera

    cfg, ccfg, out = _setup(args)
    prog = _progress(args.quiet)
    cam = files.load_posed_camera(args.camera or out / files.CAMERA)
    truth = None
    if args.twin:
        truth, twin = _twin(args, cfg, ccfg)
        res = projector_step(cam, twin.show, twin.grab, ccfg, out, cfg.table.width, cfg.table.height, progress=prog)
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
        _no_source("projector", "--device N (the camera; the projector is [light_driver.projector])")
    if truth is not None:
        pts = metrics.table_grid(cfg.table.width, cfg.table.height)
        res.summary += f"; vs twin truth: {metrics.projector_error_mm(truth.projector, res.result.projector, pts):.2f} mm"
    return _finish(res, args)


def run_lamp(args) -> int:
    from arena.models import LampModel
    from calibration import files, metrics
    from calibration.hardware import RawLamp
    from calibration.pipeline import lamp_step
    from calibration.sources import LiveCamera

    cfg, ccfg, out = _setup(args)
    prog = _progress(args.quiet)
    cam = files.load_posed_camera(args.camera or out / files.CAMERA)
    nominal = LampModel(position=[0.0, 0.0, ccfg.lamp.height_guess])
    truth = None
    if args.twin:
        truth, twin = _twin(args, cfg, ccfg)
        res = lamp_step(cam, twin.set_lamp, twin.grab, ccfg, out, cfg.table.width, cfg.table.height,
                        nominal=nominal, progress=prog)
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
        _no_source("lamp", "--device N (the camera; the lamp is the [light_driver] dmx/can backend)")
    if truth is not None:
        pts = metrics.table_grid(cfg.table.width, cfg.table.height)
        res.summary += f"; vs twin truth: {metrics.lamp_error_mm(truth.lamp, res.result.lamp, pts):.2f} mm"
    return _finish(res, args)
