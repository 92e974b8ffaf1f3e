"""Calibration accuracy against the twin: intrinsics, table, projector and lamp recovered vs truth.

Runs the four steps in a row on the twin, each on what the previous one
recovered (as on the real table), and compares with the twin's truth. The
``_mm`` figures are RMS over a grid of table points; ``dist_err_px`` is the
largest difference over the image between the recovered and the true lens
correction. Goals: rms <= 0.3 px, focal within 0.5 %, distortion <= 0.5 px,
table <= 0.5 mm, projector <= 1 mm, lamp <= 3 mm.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


def add_arguments(p):
    p.add_argument("--config", type=Path, default=None, help="arena config (TOML); built-in defaults if omitted")
    p.add_argument("--size", default="1280x960", metavar="WxH", help="twin camera resolution")
    p.add_argument("--views", type=int, default=30, help="board views for the intrinsics")
    p.add_argument("--seed", type=int, default=0, help="twin truth and noise seed")
    p.add_argument("--out", type=Path, default=None, help="keep the files and reports here (default: a temp folder)")


def run(args) -> dict:
    from arena.config import config_from_dict, load_config
    from arena.errors import ConfigError
    from arena.models import LampModel
    from calibration import metrics
    from calibration.config import calibration_config, default_table_markers
    from calibration.pipeline import camera_step, lamp_step, projector_step, table_step
    from calibration.targets import Board
    from calibration.twin import lay_markers, make_twin, twin_truth

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ConfigError(None, "--size", f"must be WIDTHxHEIGHT, got {args.size!r}") from None
    cfg = load_config(args.config) if args.config else config_from_dict({})
    ccfg = calibration_config(cfg)
    truth = twin_truth(cfg, ccfg, width=w, height=h, seed=args.seed)
    twin = make_twin(truth, cfg, seed=args.seed)
    tw, th = cfg.table.width, cfg.table.height
    pts = metrics.table_grid(tw, th)
    prog = lambda s: print(f"  {s}", file=sys.stderr, flush=True)  # noqa: E731
    tmp = tempfile.TemporaryDirectory() if args.out is None else None
    out = Path(tmp.name) if tmp else args.out
    t0 = time.perf_counter()
    try:
        prog(f"intrinsics: {args.views} views at {w}x{h}")
        tex, origin, texel = Board(ccfg.board).texture()
        imgs, _ = twin.board_views(tex, origin, texel, args.views)
        cam = camera_step([(f"view {i}", im) for i, im in enumerate(imgs)], ccfg, out).result
        prog("table")
        markers = ccfg.table.markers or default_table_markers(tw, th)
        lay_markers(twin, markers, ccfg)
        frames = [twin.grab() for _ in range(ccfg.table.frames)]
        table = table_step(cam.camera, frames, markers, ccfg, out, tw, th).result
        twin.lay_markers((), 0.0)
        prog("projector")
        proj = projector_step(table.camera, twin.show, twin.grab, ccfg, out, tw, th).result
        prog("lamp")
        lamp = lamp_step(table.camera, twin.set_lamp, twin.grab, ccfg, out, tw, th,
                         nominal=LampModel(position=[0.0, 0.0, ccfg.lamp.height_guess])).result
    finally:
        if tmp:
            tmp.cleanup()
    return {
        "intrinsics": {"rms_px": round(cam.rms_px, 4),
                       "focal_err_pct": round(metrics.focal_error_pct(truth.camera, cam.camera), 4),
                       "dist_err_px": round(metrics.distortion_error_px(truth.camera, cam.camera), 4)},
        "table_mm": round(metrics.camera_table_error_mm(truth.camera, table.camera, pts), 4),
        "table_robot_height_mm": round(metrics.camera_table_error_mm(truth.camera, table.camera, pts,
                                                                     ccfg.robot_height), 4),
        "projector_mm": round(metrics.projector_error_mm(truth.projector, proj.projector, pts), 4),
        "lamp_mm": round(metrics.lamp_error_mm(truth.lamp, lamp.lamp, pts), 4),
        "camera_px": [w, h], "views_used": sum(v.used for v in cam.views),
        "seconds": round(time.perf_counter() - t0, 1),
    }
