"""``kbarena track VIDEO``: run the tracker over a recording.

Works on any overhead Kilobot recording with no config: the robot radius in
pixels is estimated from the first frames and printed (``--robot-radius-px``
sets it). Writes one CSV row per robot, part and light per frame:
``frame, time, kind, id, u_px, v_px, x, y, heading, radius``. ``u_px, v_px``
are image pixels (pixel centres at integers); ``x, y`` (metres, table frame)
and ``radius`` of the light are written only with ``--config`` (its
calibration or nominal camera); ``heading`` (radians) is empty when unknown.
The light is looked for only with a lamp-off reference (``--background``) or
a ``[light]`` section in the config, never on a plain video. An overlay video
shows what the tracker saw. Progress goes to stderr.

If no robot is seen in the first seconds the command says so, with the
radius it looked for, and exits with status 3.
"""
from __future__ import annotations

import csv
import io
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from arena.config import config_from_dict, load_config
from arena.errors import ConfigError

NO_ROBOTS = 3       # exit status: no robot seen in the first seconds
ROBOT_RADIUS_M = 0.0165


def register(subparsers):
    p = subparsers.add_parser("track", help="track Kilobots, parts and the light in a video file",
                              description=__doc__, formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("video", help="video file, image folder or numbered pattern (frames/%%05d.png)")
    p.add_argument("--config", default=None,
                   help="arena config (TOML): table, robots, parts, camera, [vision]; gives table coordinates")
    p.add_argument("--robot-radius-px", type=float, default=None,
                   help="robot radius in image pixels (default: estimated from the first frames)")
    p.add_argument("--csv", default=None, help="tracks CSV to write (default: VIDEO stem + _tracks.csv)")
    p.add_argument("--overlay", default=None, help="overlay video to write (default: VIDEO stem + _overlay.mp4)")
    p.add_argument("--no-overlay", action="store_true", help="write the CSV only")
    p.add_argument("--overlay-width", type=int, default=960, help="overlay video width in pixels (default 960)")
    p.add_argument("--background", action="append", default=[], metavar="IMAGE",
                   help="reference image of the table with the lamp off (repeatable; turns light detection on; "
                        "default: learn the board from the first frame)")
    p.add_argument("--check-seconds", type=float, default=2.0,
                   help="fail if no robot is seen in this many seconds from the start (default 2)")
    p.add_argument("--fps", type=float, default=None, help="frame rate to assume when the file carries none")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def _plain_config(w: int, h: int, radius_px: float, fps: float | None):
    """A config for a video with none: a table the size of the image at the
    scale the robot radius gives, seen straight from above."""
    px_per_m = radius_px / ROBOT_RADIUS_M
    return config_from_dict({
        "table": {"width": w / px_per_m, "height": h / px_per_m},
        "robots": {"radius": ROBOT_RADIUS_M},
        "camera": {"width": w, "height": h, "px_per_mm": px_per_m / 1000.0, "height_m": 2.0,
                   **({"fps": fps} if fps else {})},
    }, "(no config)")


def video_pipeline(cfg, w: int, h: int, radius_px: float, fps: float | None = None, light: bool = False):
    """The tracker ``kbarena track`` runs on a video: with ``cfg`` None, a
    plain one (no calibration, table = image, robots found in the brightest
    channel). Returns (config, Pipeline)."""
    from vision.config import vision_config
    from vision.pipeline import Pipeline

    plain = cfg is None
    if plain:
        cfg = _plain_config(w, h, radius_px, fps)
    vcfg = vision_config(cfg)
    rob = replace(vcfg.robots, radius_px=radius_px)
    if plain:
        # Footage of unknown provenance often carries drawn marks or
        # captions in colour: find robots where only black is dark.
        rob = replace(rob, channel="max")
    lc = replace(vcfg.light, enabled=True) if light else vcfg.light
    vcfg = replace(vcfg, robots=rob, light=lc)
    return cfg, Pipeline(cfg, vcfg=vcfg)


def _draw_ids(img, cam, state, scale):
    if not state.n_robots:
        return
    px = cam.project(np.c_[state.robot_xy, np.full(state.n_robots, 0.034)]) * scale
    for (u, v), i, h, xy in zip(px, state.robot_ids, state.robot_heading, state.robot_xy):
        org = (int(u) + 4, int(v) - 4)
        cv2.putText(img, str(int(i)), org, cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 2, cv2.LINE_AA)
        cv2.putText(img, str(int(i)), org, cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
        if np.isfinite(h):
            tip = cam.project([[xy[0] + 0.02 * math.cos(h), xy[1] + 0.02 * math.sin(h), 0.034]])[0] * scale
            cv2.line(img, (int(u), int(v)), (int(tip[0]), int(tip[1])), (0, 215, 255), 1, cv2.LINE_AA)


def _f(v, k=2):
    return "" if v is None or not np.isfinite(v) else f"{v:.{k}f}"


def _rows(frame, state, cam, z_robot, z_part, table: bool):
    """CSV rows of one frame's state."""
    t = f"{frame.stamp:.4f}"
    out = []
    if state.n_robots:
        px = cam.project(np.c_[state.robot_xy, np.full(state.n_robots, z_robot)])
        for i, (x, y), hd, (u, v) in zip(state.robot_ids, state.robot_xy, state.robot_heading, px):
            out.append([frame.seq, t, "robot", int(i), _f(u), _f(v), _f(x, 5) if table else "",
                        _f(y, 5) if table else "", _f(hd, 4), ""])
    for p in state.parts:
        u, v = cam.project([[p.x, p.y, z_part]])[0]
        out.append([frame.seq, t, "part", p.id, _f(u), _f(v), _f(p.x, 5) if table else "",
                    _f(p.y, 5) if table else "", _f(p.theta, 4), ""])
    if state.light is not None:
        L = state.light
        u, v = cam.project([[L.x, L.y, 0.0]])[0]
        out.append([frame.seq, t, "light", "", _f(u), _f(v), _f(L.x, 5) if table else "",
                    _f(L.y, 5) if table else "", "", _f(L.radius, 4) if table else ""])
    return out


class _HeadFirst:
    """The frames read to size the robots first, then the rest of the source."""

    def __init__(self, head, source):
        self.head = list(head)
        self.source = source

    @property
    def ended(self) -> bool:
        return not self.head and self.source.ended

    @property
    def stats(self):
        return self.source.stats

    def read(self, timeout=None):
        return self.head.pop(0) if self.head else self.source.read(timeout)

    def close(self) -> None:
        self.source.close()


def _say(args, msg):
    if not args.quiet:
        sys.stderr.write(msg + "\n")
        sys.stderr.flush()


def run(args) -> int:
    from vision.config import vision_config
    from vision.pipeline import Pipeline
    from vision.robots import estimate_radius
    from vision.sources import SourceError, source_from_config

    from ..overlay import draw_overlay

    src_path = Path(args.video)
    if args.robot_radius_px is not None and not (0.5 <= args.robot_radius_px <= 2000):
        raise ConfigError(None, "--robot-radius-px", f"must be between 0.5 and 2000 pixels, got {args.robot_radius_px}")
    cfg = load_config(args.config) if args.config else config_from_dict({}, "(no config)")
    try:
        source = source_from_config(cfg, str(src_path), fps=args.fps)
    except SourceError as e:
        raise ConfigError(str(src_path), None, str(e)) from None
    first = source.read()
    if first is None:
        raise ConfigError(str(src_path), None, "holds no readable frame")
    h, w = first.image.shape[:2]
    # The first frames, kept to be tracked after the radius is known.
    head = [first]
    radius_px = args.robot_radius_px
    if radius_px is None:
        while len(head) < 3:
            f = source.read()
            if f is None:
                break
            head.append(f)
        est = estimate_radius([f.image for f in head])
        if not np.isfinite(est.radius_px):
            sys.stderr.write(f"track: no Kilobot found in the first {len(head)} frames of {src_path}: looked for "
                             f"round dark robots of radius {est.searched[0]:.0f}-{est.searched[1]:.0f} px; "
                             f"give --robot-radius-px if they are smaller or larger\n")
            source.close()
            return NO_ROBOTS
        radius_px = est.radius_px
        _say(args, f"track: robot radius {radius_px:.1f} px (estimated from {len(head)} frames; "
                   f"--robot-radius-px overrides)")
    else:
        _say(args, f"track: robot radius {radius_px:.1f} px (--robot-radius-px)")
    table = args.config is not None
    cfg, pipe = video_pipeline(cfg if table else None, w, h, radius_px, getattr(source, "fps", None),
                               light=bool(args.background))
    vcfg = pipe.vcfg
    if (w, h) != (pipe.camera.width, pipe.camera.height):
        raise ConfigError(cfg.file, "camera.width",
                          f"the video is {w}x{h} but the camera model is {pipe.camera.width}x{pipe.camera.height}")
    refs = []
    for ref in args.background:
        img = cv2.imread(str(ref), cv2.IMREAD_COLOR)
        if img is None:
            raise ConfigError(str(ref), None, "is not a readable image (--background)")
        if img.shape[:2] != (h, w):
            raise ConfigError(str(ref), None, f"is {img.shape[1]}x{img.shape[0]}, the video is {w}x{h} (--background)")
        refs.append(img)
    if refs:
        pipe.learn_background(refs)
    stem = src_path.with_suffix("") if src_path.suffix else src_path
    csv_path = Path(args.csv) if args.csv else Path(f"{stem}_tracks.csv")
    ov_path = None if args.no_overlay else Path(args.overlay) if args.overlay else Path(f"{stem}_overlay.mp4")
    writer = None
    ow = min(args.overlay_width, w)
    oh = int(round(h * ow / w))
    if ov_path is not None:
        fps = getattr(source, "fps", None) or 15.0
        writer = cv2.VideoWriter(str(ov_path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (ow, oh))
        if not writer.isOpened():
            raise ConfigError(str(ov_path), None, "cannot open the overlay video for writing")
    total = getattr(source, "frame_count", 0) or len(getattr(source, "files", [])) or None
    z_robot, z_part = vcfg.robots.z, vcfg.parts.z
    from ..loop import Loop, Observer, TrackerPerception

    t0 = time.perf_counter()
    counts = {"rows": 0}
    seen = [False]
    last = [first]
    from arena.atomic import atomic_open
    with atomic_open(csv_path) as raw:
        fh = io.TextIOWrapper(raw, encoding="utf-8", newline="")
        out = csv.writer(fh)
        out.writerow(["frame", "time", "kind", "id", "u_px", "v_px", "x", "y", "heading", "radius"])

        class _Write(Observer):
            """The CSV rows, the overlay frame and the progress line of each tracked frame."""

            def on_tick(self, tick):
                frame, state = tick.frame, tick.state
                last[0] = frame
                seen[0] = seen[0] or bool(pipe.last_detections is not None and len(pipe.last_detections))
                if not seen[0] and frame.stamp - first.stamp >= args.check_seconds:
                    return
                for r in _rows(frame, state, pipe.camera, z_robot, z_part, table):
                    out.writerow(r)
                    counts["rows"] += 1
                if writer is not None:
                    small = cv2.resize(frame.image, (ow, oh), interpolation=cv2.INTER_AREA)
                    if small.ndim == 2:
                        small = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)
                    lines = [f"frame {frame.seq}  t = {frame.stamp:7.2f} s  robots {state.n_robots}"
                             + ("  STALE" if state.stale else "")]
                    img = draw_overlay(small, pipe.camera, cfg, state, text=lines)
                    _draw_ids(img, pipe.camera, state, ow / w)
                    writer.write(img)
                n = tick.index + 1
                if not args.quiet and (n % 10 == 0):
                    rate = n / max(time.perf_counter() - t0, 1e-9)
                    of = f"/{total}" if total else ""
                    sys.stderr.write(f"\rtrack: frame {n}{of}  {rate:5.1f} fps  robots {state.n_robots}   ")
                    sys.stderr.flush()

        # Tracking only, on the one loop: no controller, no light.
        loop = Loop(TrackerPerception(_HeadFirst(head, source), pipe), None, None,
                    clock=lambda: last[0].stamp, observers=[_Write()], strict=True)
        result = loop.run(until=lambda tick: not seen[0] and tick.frame.stamp - first.stamp >= args.check_seconds,
                          max_steps=args.max_frames)
        n = result.steps - (1 if result.reason == "until" else 0)
        rows = counts["rows"]
        frame = last[0] if result.reason == "until" else None
        seen = seen[0]
        fh.flush()
        fh.detach()
    source.close()
    if writer is not None:
        writer.release()
    if not seen:
        secs = min(args.check_seconds, frame.stamp - first.stamp if frame is not None else args.check_seconds)
        sys.stderr.write(f"\ntrack: no Kilobot seen in the first {max(secs, 0):.1f} s ({n} frames) of {src_path}: "
                         f"looked for round dark robots of radius {radius_px:.1f} px"
                         + ("" if args.robot_radius_px else " (estimated)") +
                         "; check --robot-radius-px, the focus and the exposure\n")
        return NO_ROBOTS
    if not args.quiet:
        st = source.stats
        sys.stderr.write(f"\rtrack: {n} frames, {rows} rows -> {csv_path}"
                         + (f", overlay -> {ov_path}" if ov_path else "")
                         + (f"; {st.corrupt} corrupt, {st.frozen} frozen, {st.gaps} gaps" if
                            st.corrupt or st.frozen or st.gaps else "") + "\n")
        for wmsg in st.warnings[:5]:
            sys.stderr.write(f"track: warning: {wmsg}\n")
    return 0
