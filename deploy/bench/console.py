"""What the operator console costs the loop, and how late the page shows a frame.

The in-process loop (tracker -> baseline -> SafeLight -> backend) on the twin's
1920x1080 frames with 100 robots, fed at the camera's rate (``--fps``), run
in turn without the console, with the console served from a thread of the
loop's process (``[console] process = false``, the default) and with it served from a
child process (``process = true``; :mod:`deploy.console.process`),
a real headless Chromium (Debian's chromium + chromedriver) watching it:

- ``off`` / ``thread`` / ``process``: capture -> command latency, ms, p50 and
  p99, and ``loop_cpu_ms`` the loop thread's own CPU time per step;
  ``p99_growth_ms`` = with - without, per way of serving (goal <= 2 ms);
- ``page``: capture -> frame drawn in the page, ms, p50 and p99 (goal <= 150 ms
  on loopback), and the frames the page drew out of those the loop made;
- ``loop_thread_ms``: what the console's observer itself takes in the loop's
  thread per step (offering the frame as it is read, completing the
  snapshot after the step), p50 and p99;
- ``console_cpu_ms_per_frame``: CPU time of the console (its threads in the
  loop's process, and the child process) per frame drawn in the page, and
  ``cpu_ms_per_frame_by_thread`` where it went: ``console`` (the web server's
  asyncio thread: Python, holding the interpreter lock the tracker needs),
  ``console-encode`` (scaling and JPEG, in OpenCV, without the lock),
  ``console-relay`` (the process case's feeder, asleep in its pipe) and
  ``child process``; ``browser_cpu_ms_per_frame``: the headless Chromium's
  processes, per frame drawn (on a lab PC the browser may be elsewhere).

Every case runs ``--rounds`` times, interleaved, so a change in the machine's
load falls on all of them alike. ``--browser-nice N`` runs the browser's
threads N nicer than the bench, as batch tasks: a viewer on the loop's own
machine started at low priority); ``--console-nice N`` does the same for the
console's child process (``[console] nice``).
"""
from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path


def add_arguments(parser):
    parser.add_argument("--frames", type=int, default=150, help="frames per run")
    parser.add_argument("--rounds", type=int, default=2, help="runs of each case, interleaved")
    parser.add_argument("--robots", type=int, default=100, help="Kilobots in the scene")
    parser.add_argument("--fps", type=float, default=15.0, help="camera frame rate the loop is fed at")
    parser.add_argument("--console-fps", type=float, default=None,
                        help="most frames a second sent to the page (default: [console] fps's default)")
    parser.add_argument("--seed", type=int, default=0, help="twin and renderer seed")
    parser.add_argument("--console-nice", type=int, default=None,
                        help="[console] nice for the child process (default: the config's default, 0)")
    parser.add_argument("--browser-nice", type=int, default=0,
                        help="niceness added to the headless browser's threads (a viewer on the loop's own "
                             "machine started with `nice`); 0 = as started")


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
            # The loop thread's share: offering the frame when read, completing it after the step.
            def on_frame(self, frame):
                c0 = time.perf_counter()
                super().on_frame(frame)
                self._frame_ms = (time.perf_counter() - c0) * 1000

            def on_tick(self, tick):
                c0 = time.perf_counter()
                super().on_tick(tick)
                publish.append((time.perf_counter() - c0) * 1000 + getattr(self, "_frame_ms", 0.0))
        observers.append(_TimedConsole(session))
    to_cmd, cpu = [], []
    last_cpu = [None]

    class _Time(Observer):
        def on_tick(self, tick):
            to_cmd.append((tick.wall["decided"] - tick.frame.stamp) * 1000)
            now = time.thread_time()  # the loop's thread: its own CPU, whatever else runs
            if last_cpu[0] is not None:
                cpu.append((now - last_cpu[0]) * 1000)
            last_cpu[0] = now

    # Timing first: the console's publish is part of what it costs.
    loop = Loop(TrackerPerception(CallableSource(grab, fps=fps, name="bench"), pipe), ctrl, light, plant=NoPlant(),
                clock=time.monotonic, observers=observers + [_Time()], strict=True)
    loop.run()
    return to_cmd, publish, cpu


def _console_cpu_s(session=None) -> dict:
    """CPU seconds used so far by the console, by where: each of its threads in
    this process (by name) and its child process (Linux /proc)."""
    import os
    import threading

    tick = os.sysconf("SC_CLK_TCK")

    def stat(path):
        try:
            with open(path) as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            return 0.0
    out: dict = {}
    for th in threading.enumerate():
        if th.name.startswith("console") and th.native_id is not None:
            name = th.name.split("_")[0]  # the encoder pool's threads: console-encode_0 ...
            out[name] = out.get(name, 0.0) + stat(f"/proc/self/task/{th.native_id}/stat")
    proc = getattr(getattr(session, "server", None), "_proc", None)
    if proc is not None and proc.pid is not None:
        out["child process"] = stat(f"/proc/{proc.pid}/stat")
    return out


def _browser_cpu_s(driver) -> float | None:
    """CPU seconds so far of the browser's processes (chromedriver's descendants; Linux /proc)."""
    import os

    root = getattr(getattr(getattr(driver, "service", None), "process", None), "pid", None)
    if root is None:
        return None
    tick = os.sysconf("SC_CLK_TCK")
    parent, cpu = {}, {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                f = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(d)] = int(f[1])
        cpu[int(d)] = (int(f[11]) + int(f[12])) / tick

    def under(pid):
        while pid > 1:
            pid = parent.get(pid, 0)
            if pid == root:
                return True
        return False
    return sum(c for pid, c in cpu.items() if under(pid))


def _renice_browser(driver, step: int) -> None:
    """Every thread of the browser's processes ``step`` nicer than this process,
    as batch tasks (Linux: both are per thread, so each is set; call again
    after a page load, which may start a renderer)."""
    import os

    root = getattr(getattr(getattr(driver, "service", None), "process", None), "pid", None)
    if root is None or step <= 0:
        return
    want = min(19, os.getpriority(os.PRIO_PROCESS, 0) + step)
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    parent[int(d)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    for pid in parent:
        p = pid
        while p > 1 and p != root:
            p = parent.get(p, 0)
        if p != root:
            continue
        try:
            tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        except OSError:
            continue
        for tid in tids:
            try:
                if os.getpriority(os.PRIO_PROCESS, tid) < want:
                    os.setpriority(os.PRIO_PROCESS, tid, want)
                os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
            except OSError:
                pass


def _minus(a: dict, b: dict) -> dict:
    return {k: a[k] - b.get(k, 0.0) for k in a}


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
    driver = _browser()
    if driver is None:
        _say("no chromium/chromedriver: measuring the loop with the console but no viewer")
    console_fps = args.console_fps or ConsoleConfig.fps
    console_nice = ConsoleConfig.nice if args.console_nice is None else int(args.console_nice)
    lat = {"off": [], "thread": [], "process": []}
    cpu = {k: [] for k in lat}
    pub = {"thread": [], "process": []}
    page = {way: {"delays": [], "drawn": 0} for way in pub}
    used = {way: {} for way in pub}
    browser = {way: 0.0 for way in pub}
    try:
        for rnd in range(int(args.rounds)):
            for way in ("off", "thread", "process"):
                _say(f"round {rnd + 1}/{args.rounds}: console {way}")
                # One console at a time, so each case's threads are its own.
                session = None
                if way != "off":
                    conf = ConsoleConfig(port=0, fps=console_fps, process=way == "process", nice=console_nice)
                    session = ConsoleSession(cfg, camera, None, conf, speed=float("inf"))
                    url = session.start()
                if session is not None and driver is not None:
                    driver.get(url)
                    time.sleep(1.0)
                    _renice_browser(driver, args.browser_nice)
                    driver.execute_script("window.kbarena.delaysMs = []; window.kbarena.frames = 0;")
                c0 = _console_cpu_s(session) if session else {}
                b0 = _browser_cpu_s(driver) if session is not None and driver is not None else None
                got, p, c = _run(cfg, camera, reference, frames, n, args.fps, session)
                if b0 is not None:
                    browser[way] += _browser_cpu_s(driver) - b0
                lat[way] += got
                cpu[way] += c
                if session is None:
                    continue
                if driver is not None:
                    time.sleep(0.5)
                    page[way]["delays"] += driver.execute_script("return window.kbarena.delaysMs")
                    page[way]["drawn"] += driver.execute_script("return window.kbarena.frames")
                    driver.get("about:blank")
                for k, v in _minus(_console_cpu_s(session), c0).items():
                    used[way][k] = used[way].get(k, 0.0) + v
                pub[way] += p
                session.close()
    finally:
        if driver is not None:
            driver.quit()
    st = {k: {**_stats(v), "loop_cpu_ms": _stats(cpu[k])} for k, v in lat.items()}
    out = {**st}
    for way in ("thread", "process"):
        d = page[way]
        out[way].update({
            "p99_growth_ms": round(st[way]["p99"] - st["off"]["p99"], 2),
            "p50_growth_ms": round(st[way]["p50"] - st["off"]["p50"], 2),
            "page": None if driver is None else {**_stats(d["delays"]), "frames_drawn": d["drawn"],
                                                 "frames_made": int(args.rounds) * n,
                                                 "max": round(float(np.max(d["delays"])), 1) if d["delays"] else None},
            "loop_thread_ms": _stats(pub[way]),
            "console_cpu_ms_per_frame": round(1000 * sum(used[way].values()) / d["drawn"], 2) if d["drawn"] else None,
            # In the loop's process, the asyncio thread ("console") runs Python (holding the
            # interpreter lock); the encoder and the relay spend theirs mostly in OpenCV and the pipe.
            "cpu_ms_per_frame_by_thread": {k: round(1000 * v / d["drawn"], 2) for k, v in used[way].items()}
            if d["drawn"] else None,
            # The page's side on this machine: decoding and drawing each frame.
            "browser_cpu_ms_per_frame": round(1000 * browser[way] / d["drawn"], 2) if d["drawn"] else None})
    out.update({"fps": args.fps, "console_fps": console_fps, "robots": args.robots, "resolution": "1920x1080", "rounds": int(args.rounds),
                "viewer": "headless chromium" if driver is not None else None, "browser_nice": args.browser_nice,
                "console_nice": console_nice,
                "goals": {"p99_growth_ms": 2, "page_ms": 150}, "machine": "shared: 2 cores, other jobs running"})
    return out
