"""``kbarena track VIDEO --config arena.toml``: run the tracker over a recording.

Writes per-frame tracks as CSV (frame, time, id, x, y, heading; metres and
radians in the table frame, heading empty when unknown) and an overlay video
showing what the tracker saw. Progress goes to stderr.
"""
from __future__ import annotations

import csv
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from arena.config import load_config
from arena.errors import ConfigError


def register(subparsers):
    p = subparsers.add_parser("track", help="track Kilobots, parts and the light in a video file",
                              description=__doc__)
    p.add_argument("video", help="video file, image folder or numbered pattern (frames/%%05d.png)")
    p.add_argument("--config", required=True, help="arena config (TOML): table, robots, parts, camera, [vision]")
    p.add_argument("--csv", default=None, help="tracks CSV to write (default: VIDEO stem + _tracks.csv)")
    p.add_argument("--overlay", default=None, help="overlay video to write (default: VIDEO stem + _overlay.mp4)")
    p.add_argument("--no-overlay", action="store_true", help="write the CSV only")
    p.add_argument("--overlay-width", type=int, default=960, help="overlay video width in pixels (default 960)")
    p.add_argument("--background", action="append", default=[], metavar="IMAGE",
                   help="reference image of the table with the lamp off (repeatable; default: learn the board "
                        "from the first frame)")
    p.add_argument("--fps", type=float, default=None, help="frame rate to assume when the file carries none")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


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


def run(args) -> int:
    from vision.pipeline import Pipeline
    from vision.sources import source_from_config
    from vision.sources import SourceError

    from ..overlay import draw_overlay

    cfg = load_config(args.config)
    src_path = Path(args.video)
    try:
        source = source_from_config(cfg, str(src_path), fps=args.fps)
    except SourceError as e:
        raise ConfigError(str(src_path), None, str(e)) from None
    first = source.read()
    if first is None:
        raise ConfigError(str(src_path), None, "holds no readable frame")
    h, w = first.image.shape[:2]
    pipe = Pipeline(cfg)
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
    t0 = time.perf_counter()
    n = rows = 0
    with open(csv_path, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["frame", "time", "id", "x", "y", "heading"])
        frame = first
        while frame is not None:
            state = pipe.process(frame)
            for i, (x, y), hd in zip(state.robot_ids, state.robot_xy, state.robot_heading):
                out.writerow([frame.seq, f"{frame.stamp:.4f}", int(i), f"{x:.5f}", f"{y:.5f}",
                              "" if not np.isfinite(hd) else f"{hd:.4f}"])
                rows += 1
            if writer is not None:
                small = cv2.resize(frame.image, (ow, oh), interpolation=cv2.INTER_AREA)
                if small.ndim == 2:
                    small = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)
                lines = [f"frame {frame.seq}  t = {frame.stamp:7.2f} s  robots {state.n_robots}"
                         + ("  STALE" if state.stale else "")]
                img = draw_overlay(small, pipe.camera, cfg, state, text=lines)
                _draw_ids(img, pipe.camera, state, ow / w)
                writer.write(img)
            n += 1
            if not args.quiet and (n % 10 == 0):
                rate = n / max(time.perf_counter() - t0, 1e-9)
                of = f"/{total}" if total else ""
                sys.stderr.write(f"\rtrack: frame {n}{of}  {rate:5.1f} fps  robots {state.n_robots}   ")
                sys.stderr.flush()
            if args.max_frames and n >= args.max_frames:
                break
            frame = source.read()
    source.close()
    if writer is not None:
        writer.release()
    if not args.quiet:
        st = source.stats
        sys.stderr.write(f"\rtrack: {n} frames, {rows} track rows -> {csv_path}"
                         + (f", overlay -> {ov_path}" if ov_path else "")
                         + (f"; {st.corrupt} corrupt, {st.frozen} frozen, {st.gaps} gaps" if
                            st.corrupt or st.frozen or st.gaps else "") + "\n")
        for wmsg in st.warnings[:5]:
            sys.stderr.write(f"track: warning: {wmsg}\n")
    return 0
