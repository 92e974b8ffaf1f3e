"""Tracker accuracy and speed against the twin's ground truth.

Accuracy per scenario (sparse, dense cluster at the light, light sweeping over
robots, strong vignetting, blur + noise + JPEG, lens distortion): rms_mm,
recall, precision, id_switches_per_10k robot-frames, part_mm, part_deg,
light_mm. Speed: frames per second of Pipeline.process, single-threaded
(cv2.setNumThreads(1)), by the wall clock and by the thread's CPU time, for 1920x1080 with 15 robots, 2048x2048 with 100 and
with 1000 robots, over consecutive twin frames (rendered outside the clock).
"""
from __future__ import annotations

import sys
import time


def add_arguments(parser):
    parser.add_argument("--frames", type=int, default=None, help="frames per accuracy scenario (default 90)")
    parser.add_argument("--only", default=None, help="comma-separated scenario names to run")
    parser.add_argument("--no-speed", action="store_true", help="skip the speed measurements")
    parser.add_argument("--no-accuracy", action="store_true", help="skip the accuracy scenarios")
    parser.add_argument("--speed-frames", type=int, default=40, help="frames timed per speed case (default 40)")
    parser.add_argument("--seed", type=int, default=0, help="twin and renderer seed")


SPEED_CASES = (("1920x1080@15", 1920, 1080, 15, (1.2, 0.9)),
               ("2048x2048@100", 2048, 2048, 100, (1.6, 1.6)),
               ("2048x2048@1000", 2048, 2048, 1000, (2.0, 2.0)))


def _speed(label, w, h, n, table, frames, seed):
    import cv2

    from arena.config import config_from_dict
    from vision.pipeline import Pipeline
    from vision.sources import Frame

    from ..vision_scenarios import TwinFeed
    d = {"table": {"width": table[0], "height": table[1]},
         "robots": {"count": n, "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": max(table) / 2},
         "light": {"radius": 0.2, "x": 0.1, "y": 0.1},
         "parts": [{"id": 0, "shape": "square", "size": 0.15, "x": 0.3, "y": 0.3, "marker": 1}],
         "camera": {"width": w, "height": h, "height_m": 2.0}}
    cfg = config_from_dict(d, f"speed {label}")
    feed = TwinFeed(cfg, fps=15.0, seed=seed)
    first, _, _ = feed()
    pipe = Pipeline(cfg, camera=feed.camera.model)
    pipe.learn_background(feed.reference(2))
    cv2.setNumThreads(1)
    # Consecutive frames, as a camera gives them (the tracker predicts each
    # robot from its motion), each rendered outside the clock. The first
    # frames are not timed either: the whole-image marker search and grids,
    # then the compiled ray fits loading from their cache.
    pipe.process(Frame(first, 0.0, 0))
    dt = dc = 0.0
    for k in range(1, frames + 3):
        img, _, _ = feed()
        t0, c0 = time.perf_counter(), time.thread_time()
        pipe.process(Frame(img, k / 15.0, k))
        if k >= 3:
            dt += time.perf_counter() - t0
            dc += time.thread_time() - c0
    return round(frames / dt, 1), round(frames / dc, 1), pipe.last_state.n_robots


def run(args) -> dict:
    import cv2

    from ..vision_scenarios import run_scenario, scenarios
    cv2.setNumThreads(1)
    out = {"scenarios": {}, "fps": {}, "cpu_fps": {}, "robots_seen": {},
           "note": "single-threaded; fps by the wall clock, cpu_fps by the thread's CPU time (on a shared "
                   "machine the wall clock also counts other processes' turns)"}
    if not args.no_accuracy:
        only = set(args.only.split(",")) if args.only else None
        for sc in scenarios():
            if only and sc.name not in only:
                continue
            if args.frames:
                sc.frames = args.frames
            t0 = time.perf_counter()
            out["scenarios"][sc.name] = run_scenario(sc, seed=args.seed, progress=True)
            sys.stderr.write(f"\rbench tracker: {sc.name} done in {time.perf_counter() - t0:.1f} s"
                             f" {out['scenarios'][sc.name]}\n")
    if not args.no_speed:
        for label, w, h, n, table in SPEED_CASES:
            sys.stderr.write(f"bench tracker: speed {label} ...\n")
            fps, cpu_fps, seen = _speed(label, w, h, n, table, args.speed_frames, args.seed)
            out["fps"][label] = fps
            out["cpu_fps"][label] = cpu_fps
            out["robots_seen"][label] = seen
    return out
