"""What the operator console costs the loop, and how late the page shows a frame.

The in-process loop (tracker -> baseline -> SafeLight -> backend) on the twin's
1920x1080 frames with 100 robots, fed at the camera's rate (``--fps``), run
alternately without and with the console, a real headless Chromium (Debian's
chromium + chromedriver) watching it:

- ``off`` / ``on``: capture -> command latency, ms, p50 and p99;
  ``p99_growth_ms`` = on - off (goal <= 2 ms);
- ``page``: capture -> frame drawn in the page, ms, p50 and p99 (goal <= 150 ms
  on loopback), and the frames the page drew out of those the loop made;
- ``loop_thread_ms``: what the console's observer itself takes in the loop's
  thread per step (publishing the snapshot), p50 and p99 -- the console's
  direct share of the latency, which the machine's load does not blur;
- ``console_cpu_ms_per_frame``: CPU time of the console's own threads (server
  and image encoder) per frame sent to the page.
"""
from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path


def add_arguments(parser):
    parser.add_argument("--frames", type=int, default=150, help="frames per run (each case runs twice)")
    parser.add_argument("--robots", type=int, default=100, help="Kilobots in the scene")
    parser.add_argument("--fps", type=float, default=15.0, help="camera frame rate the loop is fed at")
    parser.add_argument("--seed", type=int, default=0, help="twin and renderer seed")


def _say(msg):
    print(f"bench console: {msg}", file=sys.stderr, flush=True)


def _browser():
    chromium, driver = shutil.which("chromium") or "/usr/bin/chromium", shutil.which("chromedriver") or "/usr/bin/chromedriver"
    if not (Path(chromium).exists() and Path(driver).exists()):
        return None
    from selenium import webdriver

    o = webdriver.ChromeOptions()
    o.binary_location = chromium
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,900"):
        o.add_argument(a)
    return webdriver.Chrome(options=o, service=webdriver.ChromeService(executable_path=driver))


def _run(cfg, camera, reference, frames, n, fps, session=None):
    from arena.light_config import light_driver_config
    from light_driver import open_light
    from vision import Pipeline
    from vision.sources import CallableSource, Frame

    from ..console.observer import ConsoleObserver
    from ..controllers import make_controller
    from ..loop import Loop, NoPlant, Observer, TrackerPerception
    from .loop import _TimedSink

    pipe = Pipeline(cfg, camera)
    pipe.learn_background([reference])
    pipe.process(Frame(frames[0], time.time(), 0))
    k = [0]
    t0 = [None]

    def grab():
        if k[0] >= n:
            return None
        if t0[0] is None:
            t0[0] = time.monotonic()
        due = t0[0] + k[0] / fps
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        img = frames[k[0] % len(frames)]
        k[0] += 1
        return img, time.time()

    light = open_light(light_driver_config(cfg), "twin", sink=_TimedSink())
    base = make_controller("baseline", cfg)
    ctrl, observers = base, []
    publish = []
    if session is not None:
        session.attach_light(light)
        ctrl = session.steer({"baseline": lambda: base}, "baseline")

        class _TimedConsole(ConsoleObserver):
            def on_tick(self, tick):
                c0 = time.perf_counter()
                super().on_tick(tick)
                publish.append((time.perf_counter() - c0) * 1000)
        observers.append(_TimedConsole(session))
    to_cmd = []

    class _Time(Observer):
        def on_tick(self, tick):
            to_cmd.append((tick.wall["decided"] - tick.frame.stamp) * 1000)

    # Timing first: the console's publish is part of what it costs.
    loop = Loop(TrackerPerception(CallableSource(grab, fps=fps, name="bench"), pipe), ctrl, light, plant=NoPlant(),
                clock=time.monotonic, observers=observers + [_Time()], strict=True)
    loop.run()
    return to_cmd, publish


def _console_cpu_s() -> float:
    """CPU seconds used so far by the console's threads (Linux /proc)."""
    import os
    import threading

    total = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    for th in threading.enumerate():
        if not th.name.startswith("console") or th.native_id is None:
            continue
        try:
            with open(f"/proc/self/task/{th.native_id}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            pass
    return total


def run(args) -> dict:
    import cv2
    import numpy as np

    from ..console import ConsoleConfig
    from ..console.session import ConsoleSession
    from .loop import _scene, _stats

    cv2.setNumThreads(1)
    n = int(args.frames)
    _say(f"rendering 30 frames, 1920x1080, {args.robots} robots")
    cfg, camera, reference, frames = _scene(args.robots, args.seed, 30)
    session = ConsoleSession(cfg, camera, None, ConsoleConfig(port=0, fps=args.fps), speed=float("inf"))
    url = session.start()
    driver = _browser()
    page = None
    if driver is None:
        _say("no chromium/chromedriver: measuring the loop with the console but no viewer")
    else:
        driver.get(url)
    off, on, pub = [], [], []
    cpu = 0.0
    try:
        for rnd in range(2):
            _say(f"round {rnd + 1}/2: console off")
            off += _run(cfg, camera, reference, frames, n, args.fps)[0]
            _say(f"round {rnd + 1}/2: console on")
            if driver is not None:
                driver.execute_script("window.kbarena.delaysMs = []; window.kbarena.frames = 0;")
            c0 = _console_cpu_s()
            got, p = _run(cfg, camera, reference, frames, n, args.fps, session)
            if driver is not None:
                time.sleep(0.5)
            cpu += _console_cpu_s() - c0
            on += got
            pub += p
            if driver is not None:
                d = driver.execute_script("return window.kbarena.delaysMs")
                drawn = driver.execute_script("return window.kbarena.frames")
                page = page or {"delays": [], "drawn": 0}
                page["delays"] += d
                page["drawn"] += drawn
    finally:
        if driver is not None:
            driver.quit()
        session.close()
    s_off, s_on = _stats(off), _stats(on)
    out = {"off": s_off, "on": s_on,
           "p99_growth_ms": round(s_on["p99"] - s_off["p99"], 2),
           "p50_growth_ms": round(s_on["p50"] - s_off["p50"], 2),
           "page": None if page is None else {**_stats(page["delays"]), "frames_drawn": page["drawn"],
                                              "frames_made": 2 * n},
           "loop_thread_ms": _stats(pub),
           "console_cpu_ms_per_frame": (round(1000 * cpu / page["drawn"], 2) if page and page["drawn"] else None),
           "fps": args.fps, "robots": args.robots, "resolution": "1920x1080",
           "viewer": "headless chromium" if driver is not None else None,
           "goals": {"p99_growth_ms": 2, "page_ms": 150}, "machine": "shared: 2 cores, other jobs running"}
    if page is not None and page["delays"]:
        out["page"]["max"] = round(float(np.max(page["delays"])), 1)
    return out
