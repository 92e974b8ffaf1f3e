"""Calibration accuracy against the twin: intrinsics, table, projector and lamp recovered vs truth.

Runs the four steps in a row on the twin, each on what the previous one
recovered (as on the real table), and compares with the twin's truth. The
``_mm`` figures are RMS over a grid of table points; ``dist_err_px`` is the
largest difference over the image between the recovered and the true lens
correction. Goals: rms <= 0.3 px, focal within 0.5 %, distortion <= 0.5 px,
table <= 0.5 mm, projector <= 1 mm, lamp <= 3 mm.

``fisheye`` repeats the camera and table steps on a wide-angle fisheye twin
camera (about 110 degrees across the diagonal, 0.7 m over the table) with the
lens chosen automatically: which lens won, its held-out error against the
others, focal error and rms (goals: focal <= 0.5 %, rms <= 0.3 px), and how
straight the board's rows are after undistortion.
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
    p.add_argument("--skip-fisheye", action="store_true", help="leave out the fisheye scenario")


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
        fish = None if args.skip_fisheye else _fisheye(args, cfg, ccfg, w, h, out / "fisheye", prog)
    finally:
        if tmp:
            tmp.cleanup()
    result = {
        "intrinsics": {"rms_px": round(cam.rms_px, 4),
                       "focal_err_pct": round(metrics.focal_error_pct(truth.camera, cam.camera), 4),
                       "dist_err_px": round(metrics.distortion_error_px(truth.camera, cam.camera), 4)},
        "table_mm": round(metrics.camera_table_error_mm(truth.camera, table.camera, pts), 4),
        "table_robot_height_mm": round(metrics.camera_table_error_mm(truth.camera, table.camera, pts,
                                                                     ccfg.robot_height), 4),
        "projector_mm": round(metrics.projector_error_mm(truth.projector, proj.projector, pts), 4),
        "lamp_mm": round(metrics.lamp_error_mm(truth.lamp, lamp.lamp, pts), 4),
        "camera_px": [w, h], "views_used": sum(v.used for v in cam.views),
        "lens_chosen": cam.camera.lens,
    }
    if fish is not None:
        result["fisheye"] = fish
    result["seconds"] = round(time.perf_counter() - t0, 1)
    return result


def _fisheye(args, cfg, ccfg, w, h, out, prog) -> dict:
    """Intrinsics (lens chosen by held-out error) and table pose on the twin's fisheye camera."""
    from calibration import metrics
    from calibration.config import default_table_markers
    from calibration.pipeline import camera_step, table_step
    from calibration.targets import Board
    from calibration.twin import lay_markers, make_twin, twin_truth

    truth = twin_truth(cfg, ccfg, width=w, height=h, seed=args.seed, lens="fisheye")
    twin = make_twin(truth, cfg, seed=args.seed)
    tw, th = cfg.table.width, cfg.table.height
    prog(f"fisheye: {args.views} views at {w}x{h}")
    tex, origin, texel = Board(ccfg.board).texture()
    imgs, _ = twin.board_views(tex, origin, texel, args.views)
    cam = camera_step([(f"view {i}", im) for i, im in enumerate(imgs)], ccfg, out, prog).result
    prog("fisheye: table")
    markers = ccfg.table.markers or default_table_markers(tw, th)
    lay_markers(twin, markers, ccfg)
    table = table_step(cam.camera, [twin.grab() for _ in range(ccfg.table.frames)], markers, ccfg, out, tw, th).result
    pts = metrics.table_grid(tw, th)
    st = cam.straightness
    return {"lens_chosen": cam.camera.lens,
            "held_out_rms_px": {k: (None if v is None else round(v, 4)) for k, v in cam.lens_scores.items()},
            "rms_px": round(cam.rms_px, 4),
            "focal_err_pct": round(metrics.focal_error_pct(truth.camera, cam.camera), 4),
            "dist_err_px": round(metrics.distortion_error_px(truth.camera, cam.camera), 4),
            "straight_lines_px": {"raw_max": round(st.get("raw_max_px", float("nan")), 3),
                                  "undistorted_max": round(st.get("undistorted_max_px", float("nan")), 3),
                                  "undistorted_rms": round(st.get("undistorted_rms_px", float("nan")), 3)},
            "table_mm": round(metrics.camera_table_error_mm(truth.camera, table.camera, pts), 4),
            "views_used": sum(v.used for v in cam.views)}
