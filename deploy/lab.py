"""``kbarena run``: the loop on the table, in one process or as one process
per node.

In one process (:func:`run_in_process`): the configured camera (or a
stand-in) -> tracker -> controller -> ``SafeLight`` -> the configured backend,
on the monotonic clock, the light ticked at ``light_driver.node.tick_hz`` by a
thread between frames, recorded into ``runs/<timestamp>/run.mcap``.

As nodes (:func:`run_nodes`): ``kbarena node light``, ``camera``,
``controller`` and ``recorder`` as child processes on this machine, on
loopback zenoh endpoints; the light node comes up first and is checked (it
answers, the dead-man holds, an e-stop round trip) before the others start.
On several machines start each node by hand with ``--connect`` / ``--listen``.

Both run the pre-flight checks first and refuse to start when one fails.
"""
from __future__ import annotations

import logging
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from arena.errors import ArenaError

log = logging.getLogger("kbarena.lab")


class PreflightFailed(ArenaError):
    """A pre-flight check failed; the loop did not start."""


def _report(checks, out=sys.stderr) -> None:
    for c in checks:
        print(c.line(), file=out, flush=True)
    bad = [c for c in checks if not c.ok]
    if bad:
        raise PreflightFailed(f"{len(bad)} pre-flight check(s) failed, first: {bad[0].name}: {bad[0].detail}")


def run_in_process(cfg, *, camera: str | None = None, controller: str | None = None, out_dir: Path | None = None,
                   record: bool | None = None, duration: float | None = None, backend: str | None = None,
                   background=(), stop: threading.Event | None = None, observers=(), live=None,
                   console=None) -> dict:
    """The whole loop in this process; returns a summary.

    Parameters
    ----------
    camera : str, optional
        A stand-in for the configured camera (video, images, .mcap, device).
    duration : float, optional
        Seconds to run (default: until the source ends, SIGINT or ``stop``).
    background : sequence of images
        Lamp-off reference frames of the board.
    live : LiveView, optional
        A Foxglove WebSocket view of the loop (:mod:`deploy.live`).
    console : deploy.console.session.ConsoleSession, optional
        The operator console: it steers the controller (start, pause, stop,
        jog, choose) and its e-stop goes straight to this loop's ``SafeLight``.
    """
    from arena.light_config import light_driver_config
    from light_driver import open_light
    from vision import Pipeline
    from vision.config import camera_model

    from .camera import PacedSource, is_live, open_camera
    from .controllers import controller_names, make_controller
    from .demo import default_out_dir
    from .lab_config import lab_config
    from .loop import Loop, RealTime, TrackerPerception
    from .preflight import preflight

    lab = lab_config(cfg)
    ld = light_driver_config(cfg)
    name = controller or lab.controller
    ctrl = make_controller(name, cfg)
    light = open_light(ld, backend)
    try:
        _report(preflight(cfg, camera=camera, light=light))
    except BaseException:
        light.shutdown()
        raise
    source = (open_camera(cfg, camera) if is_live(camera, cfg)
              else PacedSource(lambda: open_camera(cfg, camera), repeat=False))
    cam = camera_model(cfg)
    pipeline = Pipeline(cfg, cam)
    obs = list(observers)
    recorder = None
    record = lab.record if record is None else record
    if record:
        from .recorder import RunRecorder

        out_dir = Path(out_dir) if out_dir else default_out_dir(Path(lab.runs))
        recorder = RunRecorder(out_dir / "run.mcap", cfg, camera=cam, frames=lab.frames,
                               meta={"controller": name, "state": "tracker", "source": source.name})
        refs = [recorder.reference(img, time.time()) for img in background]
        source = recorder.wrap(source)
        obs.append(recorder)
    else:
        refs = list(background)
    if refs:
        pipeline.learn_background(refs)
    if live is not None:
        obs.append(live)
    if console is not None:
        from .console.observer import ConsoleObserver

        console.attach_light(light)
        first = [ctrl]  # the one already made is used first; a later choice makes a fresh one
        ctrl = console.steer({n: (lambda n=n: first.pop() if first and n == name else make_controller(n, cfg))
                              for n in controller_names()}, name, radius=cfg.light.radius,
                             intensity=cfg.light.intensity)
        rec_info = {"on": recorder is not None, "file": str(recorder.path) if recorder else None}
        obs.append(ConsoleObserver(console, info=lambda tick: {"recording": rec_info}))
    loop = Loop(TrackerPerception(source, pipeline, timeout=0.5), ctrl, light,
                plant=RealTime(light, ld.node.tick_hz), clock=time.monotonic, observers=obs, strict=False)
    stop = stop or threading.Event()
    threading.Thread(target=lambda: (stop.wait(), loop.stop()), daemon=True).start()
    if console is not None:
        def watch_console():
            while not stop.wait(0.1):
                if console.stopped:
                    stop.set()
        threading.Thread(target=watch_console, daemon=True).start()
    old = {}
    if threading.current_thread() is threading.main_thread():
        old = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        result = loop.run(time_limit=None if duration is None else time.monotonic() + duration)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        stop.set()
    return {"steps": result.steps, "reason": result.reason, "errors": result.errors,
            "light": result.light.state if result.light else None,
            "recording": str(recorder.path) if recorder else None,
            "recording_dropped_frames": recorder.dropped if recorder else None}


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def run_nodes(config_path: Path, cfg, *, camera: str | None = None, controller: str | None = None,
              out_dir: Path | None = None, record: bool | None = None, duration: float | None = None,
              extra_camera_args=(), stop: threading.Event | None = None, log_level: str = "info",
              console_args: list | None = None, wait_for_start: bool = False) -> dict:
    """Every node as a child process on loopback; returns when ``duration``
    passes, a node exits, SIGINT/SIGTERM, or ``stop``. Nodes stop in the
    order console, controller, camera, recorder, light (the light node goes
    safe). With ``console_args`` (a list, maybe empty: ``--host``, ``--port``,
    ``--token``) the console runs as a node of its own
    (:mod:`deploy.console.remote`); if it dies the others run on. With
    ``wait_for_start`` the controller node commands the light dark until the
    console's start."""
    from arena.light_config import ZenohConfig
    from arena.topics import Topics

    from .demo import default_out_dir
    from .lab_config import lab_config
    from .light_node import open_session
    from .preflight import preflight

    lab = lab_config(cfg)
    record = lab.record if record is None else record
    eps = {k: f"tcp/127.0.0.1:{free_port()}" for k in ("light", "camera")}
    base = [sys.executable, "-m", "deploy.cli", "node"]
    common = ["--config", str(config_path), "--log-level", log_level]
    procs: dict[str, subprocess.Popen] = {}

    def start(kind, *args):
        p = subprocess.Popen(base + [kind] + common + list(args), stderr=subprocess.PIPE, text=True)
        procs[kind] = p
        line = p.stderr.readline()
        if "up" not in line and "light node" not in line:
            raise PreflightFailed(f"the {kind} node did not start: {line.strip() or p.wait()}")
        threading.Thread(target=_drain, args=(kind, p.stderr), daemon=True).start()
        return p

    stop = stop or threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        old = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGTERM, signal.SIGINT)}
    out = {}
    try:
        start("light", "--listen", eps["light"])
        sess = open_session(ZenohConfig(mode="peer", connect=(eps["light"],)), cfg.file)
        try:
            _report(preflight(cfg, camera=camera, session=sess, topics=Topics(cfg.name)))
        finally:
            sess.close()
        if record:
            out_dir = Path(out_dir) if out_dir else default_out_dir(Path(lab.runs))
            out["recording"] = str(out_dir / "run.mcap")
            start("recorder", "--out", out["recording"], "--connect", eps["light"], "--connect", eps["camera"])
        # The controller first, so it listens before the first state is published.
        start("controller", "--connect", eps["light"], "--connect", eps["camera"],
              *(["--controller", controller] if controller else []),
              *(["--wait-for-start"] if wait_for_start else []))
        if console_args is not None:  # before the camera, so the page has the first frames too
            start("console", "--connect", eps["light"], "--connect", eps["camera"], *console_args)
        cam_args = ["--listen", eps["camera"], "--connect", eps["light"], *extra_camera_args]
        if camera is not None:
            cam_args += ["--camera", str(camera)]
        start("camera", *cam_args)
        end = None if duration is None else time.monotonic() + duration
        while not stop.wait(0.1):
            if end is not None and time.monotonic() >= end:
                out["reason"] = "duration"
                break
            # The loop does not need its console: one that dies is only reported.
            dead = [k for k, p in procs.items() if p.poll() is not None and k != "console"]
            if dead:
                out["reason"] = f"the {dead[0]} node exited ({procs[dead[0]].returncode})"
                break
        else:
            out["reason"] = "stopped"
    finally:
        for kind in ("console", "controller", "camera", "recorder", "light"):
            p = procs.get(kind)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        for sig, h in old.items():
            signal.signal(sig, h)
    out["exit_codes"] = {k: p.returncode for k, p in procs.items()}
    return out


def _drain(kind, stream) -> None:
    for line in stream:
        sys.stderr.write(f"[{kind}] {line}")
