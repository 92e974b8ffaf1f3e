"""Loop latency, in one process and across nodes, and recorder throughput.

Latency, ms, p50 and p99, from a frame's capture time to its LightCommand
leaving the controller (``to_command``) and to the backend applying it
(``to_backend``), 1920x1080 frames of the twin with 100 robots:

- ``in_process``: one loop (tracker -> baseline -> SafeLight -> backend),
  frames handed out back to back and stamped as they are handed out;
  ``in_process_recording``: the same with the MCAP recorder in its default
  mode (frames born raw are JPEG-encoded by the writer thread, see
  :mod:`deploy.recorder`); ``tracker_ms``: the tracker's share, measured in
  the same run.
- ``nodes``: ``kbarena node camera`` and ``kbarena node controller`` as
  processes, the light node in this process (same ``LightNode`` as
  ``kbarena node light``, twin backend), zenoh on loopback; the camera node
  plays an MJPEG video of the frames at ``--fps`` and publishes states and
  the frames as the file holds them (no encoding, see :mod:`deploy.frames`);
  a frame is stamped when it is handed out, after its JPEG was decoded (a
  camera's decode is not counted). ``to_command`` is when the
  command reaches a subscriber here (an upper bound of its leaving), and
  ``to_backend`` when the light node's ``SafeLight`` has handed it to the
  backend.
- ``recorder`` (JPEG frames), ``recorder_raw`` (raw pixels) and
  ``recorder_jpeg_async`` (JPEG encoded by the recorder's two encoder
  threads; ``recorder_jpeg_async_1_encoder`` with one) and
  ``recorder_mjpeg_camera`` (frames that come with their JPEG, as an MJPEG
  camera's do: written as they came, nothing encoded): 1920x1080
  frames and states fed at 30 fps for ``--recorder-seconds``: frames
  dropped, the writer's largest backlog, the per-frame cost in the loop's
  thread (JPEG encode + decode, or nothing for raw), how long the writer
  took to drain after the last frame (``drain_s``), whether it kept up
  (nothing dropped, fed in real time, drained within a second), and the CPU
  its threads used per frame (``cpu_ms_per_frame``: writer, encoders).
"""
from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np


def add_arguments(parser):
    parser.add_argument("--frames", type=int, default=150, help="frames timed per case")
    parser.add_argument("--robots", type=int, default=100, help="Kilobots in the scene")
    parser.add_argument("--fps", type=float, default=15.0, help="frame rate of the camera node's video")
    parser.add_argument("--recorder-seconds", type=float, default=5.0, help="seconds of 30 fps frames recorded")
    parser.add_argument("--no-nodes", action="store_true", help="skip the node processes")
    parser.add_argument("--cases", default="in_process,nodes,recorder",
                        help="comma-separated cases to run: in_process, nodes, recorder")
    parser.add_argument("--seed", type=int, default=0, help="twin and renderer seed")


def _say(msg):
    print(f"bench loop: {msg}", file=sys.stderr, flush=True)


def _stats(ms) -> dict:
    a = np.asarray(ms, float)
    if not len(a):
        return {"p50": None, "p99": None, "n": 0}
    return {"p50": round(float(np.percentile(a, 50)), 2), "p99": round(float(np.percentile(a, 99)), 2),
            "n": int(len(a))}


def _scene(robots: int, seed: int, n: int):
    from arena.config import config_from_dict
    from sim.camera import SyntheticCamera
    from sim.world import Twin

    cfg = config_from_dict({"name": "benchloop", "table": {"width": 1.2, "height": 0.9},
                            "robots": {"count": robots, "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 0.35},
                            "light": {"radius": 0.2, "x": -0.3, "y": 0.1, "motion": "target", "max_speed": 0.05},
                            "parts": [{"id": 0, "shape": "square", "size": 0.15, "x": 0.35, "y": 0.25,
                                       "marker": 1}],
                            "goal": {"part": 0, "x": 0.4, "y": 0.2},
                            "camera": {"width": 1920, "height": 1080, "height_m": 1.5},
                            "sim": {"action_period": 0.2, "seed": seed},
                            "light_driver": {"safety": {"max_speed": 5.0}, "watchdog": {"timeout_ms": 2000}}},
                           "bench loop")
    twin = Twin(cfg, seed=seed)
    cam = SyntheticCamera.from_config(cfg, seed=seed)
    twin.set_light_target(-0.3, 0.1, 0.0)
    twin.step(1)
    reference = cam.render(twin.scene())[0]
    twin.set_light_target(0.3, -0.2, 1.0)
    frames = []
    for k in range(n):
        twin.advance(0.2)
        frames.append(cam.render(twin.scene())[0])
        if k % 5 == 4:
            _say(f"rendered {k + 1}/{n} frames")
    return cfg, cam.model, reference, frames


class _TimedSink:
    """The backend end: when each output reached it (time.time())."""

    def __init__(self):
        self.applied = []

    def set_light_target(self, x, y, intensity=None, radius=None):
        self.applied.append(time.time())


def _in_process(cfg, camera, reference, frames, n, record: bool):
    from arena.light_config import light_driver_config
    from light_driver import open_light
    from vision import Pipeline
    from vision.sources import CallableSource, Frame

    from ..controllers import make_controller
    from ..loop import Loop, NoPlant, Observer, TrackerPerception

    pipe = Pipeline(cfg, camera)
    k = [0]

    def grab():
        if k[0] >= n:
            return None
        img = frames[k[0] % len(frames)]
        k[0] += 1
        return img, time.time()

    source = CallableSource(grab, fps=30.0, name="bench")
    sink = _TimedSink()
    light = open_light(light_driver_config(cfg), "twin", sink=sink)
    observers = []
    tmp = None
    rec = None
    if record:
        from ..recorder import RunRecorder

        tmp = tempfile.TemporaryDirectory(prefix="kbarena-bench-")
        rec = RunRecorder(Path(tmp.name) / "run.mcap", cfg, camera=camera)
        reference = rec.reference(reference, time.time())
        source = rec.wrap(source)
        observers.append(rec)
    pipe.learn_background([reference])
    # The first frame outside the clock: the whole-image marker search.
    pipe.process(Frame(frames[0], time.time(), 0))
    to_cmd, to_backend, track = [], [], []

    class _Time(Observer):
        def on_tick(self, tick):
            stamp = tick.frame.stamp
            to_cmd.append((tick.wall["decided"] - stamp) * 1000)
            # SafeLight hands a fresh command to the backend before command() returns.
            if tick.verdict == "fresh":
                to_backend.append((tick.wall["commanded"] - stamp) * 1000)
            track.append((tick.wall["sensed"] - stamp) * 1000)

    loop = Loop(TrackerPerception(source, pipe), make_controller("baseline", cfg), light, plant=NoPlant(),
                clock=time.monotonic, observers=[_Time(), *observers], strict=True)
    loop.run()
    out = {"to_command": _stats(to_cmd), "to_backend": _stats(to_backend), "robots_seen_last":
           int(pipe.last_state.n_robots) if pipe.last_state is not None else 0}
    if rec is not None:
        out["recorder_dropped_frames"] = rec.dropped
        tmp.cleanup()
    return out, _stats(track)


def _nodes(cfg, camera, reference, frames, n, fps):
    import os
    import signal
    import subprocess

    import cv2

    from arena.codec import decode
    from arena.light_config import ZenohConfig, light_driver_config
    from arena.messages import LightCommand
    from arena.topics import Topics
    from light_driver import SafeLight, open_driver

    from ..lab import free_port
    from ..light_node import LightNode, open_session

    tmp = tempfile.TemporaryDirectory(prefix="kbarena-bench-nodes-")
    folder = Path(tmp.name)
    video = folder / "table.avi"
    h, w = frames[0].shape[:2]
    wr = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    for img in frames:
        wr.write(img)
    wr.release()
    cv2.imwrite(str(folder / "reference.png"), reference)
    conf = folder / "arena.toml"
    conf.write_text(_toml(cfg.raw))
    ld = light_driver_config(cfg)
    applied = []

    class TimedLight(SafeLight):
        def command(self, cmd, now=None):
            verdict = super().command(cmd, now)
            if verdict == "fresh":
                applied.append((cmd.stamp, time.time()))
            return verdict

    sink = _TimedSink()
    # Stamps are capture times on the wall clock (as the light node judges them).
    light = TimedLight(open_driver(ld, "twin", sink=sink), ld.safety, ld.watchdog, stamp_clock=time.time)
    light_ep, cam_ep = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    session = open_session(ZenohConfig(mode="peer", listen=(light_ep,)))
    node = LightNode(ld, light, session, Topics(cfg.name))
    stop = threading.Event()
    th = threading.Thread(target=node.run, args=(stop,), daemon=True)
    th.start()
    arrived = []
    session.declare_subscriber(Topics(cfg.name).light_cmd,
                               lambda s: arrived.append((decode(s.payload.to_bytes(), LightCommand).stamp,
                                                         time.time())))
    base = [sys.executable, "-m", "deploy.cli", "node"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = []
    try:
        for argv in (["camera", "--config", str(conf), "--camera", str(video), "--repeat", "--fps", str(fps),
                      "--background", str(folder / "reference.png"), "--listen", cam_ep, "--connect", light_ep,
                      "--log-level", "warning"],
                     ["controller", "--config", str(conf), "--connect", light_ep, "--connect", cam_ep,
                      "--log-level", "warning"]):
            procs.append(subprocess.Popen(base + argv, stderr=subprocess.PIPE, text=True, env=env))
            line = procs[-1].stderr.readline()
            if "up" not in line:
                raise RuntimeError(f"node did not start: {line}")
        _say("nodes up; waiting for commands")
        deadline = time.monotonic() + 120 + 2 * n / fps
        # The first few commands include start-up (the tracker's first whole-image search).
        while len(arrived) < n + 10 and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        stop.set()
        th.join(timeout=5)
        node.close()
        session.close()
        tmp.cleanup()
    arrived, applied_ = arrived[10:], applied[10:]
    return {"to_command": _stats([(t - s) * 1000 for s, t in arrived]),
            "to_backend": _stats([(t - s) * 1000 for s, t in applied_]), "fps": fps}


def _toml(d, prefix="") -> str:
    """A small TOML writer for the bench's own config (dicts, lists, numbers, strings)."""
    import json

    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {json.dumps(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}{k}"
        if isinstance(v, list):
            for item in v:
                out += f"\n[[{name}]]\n" + _toml(item, name + ".")
        else:
            out += f"\n[{name}]\n" + _toml(v, name + ".")
    return out


def _thread_cpu_s(prefix: str) -> dict:
    """CPU seconds so far of this process's threads whose name starts with ``prefix``, by name (Linux /proc)."""
    import os

    tick = os.sysconf("SC_CLK_TCK")
    out: dict = {}
    for th in threading.enumerate():
        if th.name.startswith(prefix) and th.native_id is not None:
            try:
                with open(f"/proc/self/task/{th.native_id}/stat") as fh:
                    f = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            name = th.name.split("_")[0]
            out[name] = out.get(name, 0.0) + (int(f[11]) + int(f[12])) / tick
    return out


def _recorder(cfg, camera, frames, seconds: float, mode: str = "jpeg", encoders: int = 2, mjpeg: bool = False):
    from arena.messages import ArenaState

    from ..recorder import RunRecorder

    from .. import foxglove_msgs as fm

    n = int(round(30 * seconds))
    # An MJPEG camera's frames come with their JPEG (encoded here, before the clock starts).
    jpegs = [fm.encode_jpeg(f, 90) for f in frames] if mjpeg else [None] * len(frames)
    tmp = tempfile.TemporaryDirectory(prefix="kbarena-bench-rec-")
    rec = RunRecorder(Path(tmp.name) / "run.mcap", cfg, camera=camera, frames=mode, encoders=encoders)
    cpu = {}

    class _Watch(threading.Thread):
        """Samples the recorder's threads' CPU until they end (the encoders end at close)."""

        def run(self):
            while rec._thread.is_alive():
                cpu.update(_thread_cpu_s("mcap"))
                time.sleep(0.05)
    watch = _Watch(daemon=True)
    watch.start()
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.5, 0.5, (100, 2))
    cost, late = [], 0
    t0 = time.monotonic()
    for k in range(n):
        due = t0 + k / 30.0
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        c0 = time.perf_counter()
        t = time.time()
        rec.frame(frames[k % len(frames)], int(t * 1e9), jpeg=jpegs[k % len(frames)])
        rec.state(ArenaState(t, k, np.arange(100), xy, np.zeros(100)))
        dt = time.perf_counter() - c0
        cost.append(dt * 1000)
        late += dt > 1 / 30.0
    t_fed = time.monotonic() - t0
    c0 = time.monotonic()
    cpu.update(_thread_cpu_s("mcap"))
    rec.close()
    drain = time.monotonic() - c0
    watch.join()
    size = (Path(tmp.name) / "run.mcap").stat().st_size
    tmp.cleanup()
    return {"mode": mode + (" (frames with their camera JPEG)" if mjpeg else ""), "fps": 30, "frames": n,
            "dropped": rec.dropped, "max_backlog": rec.max_backlog,
            "encoders": encoders if mode == "jpeg_async" else None,
            "cpu_ms_per_frame": {k: round(1000 * v / n, 2) for k, v in cpu.items()},
            "frame_cost_ms": _stats(cost), "frames_over_33ms": int(late),
            "drain_s": round(drain, 2),
            "kept_up": rec.dropped == 0 and t_fed <= seconds + 0.5 and drain <= 1.0,
            "mb_per_s": round(size / 1e6 / seconds, 1)}


def run(args) -> dict:
    # OpenCV keeps its default threads in every case, as the nodes do.
    n = int(args.frames)
    cases = {c.strip() for c in args.cases.split(",") if c.strip()}
    unknown = cases - {"in_process", "nodes", "recorder"}
    if unknown:
        from arena.errors import ArenaError
        raise ArenaError(f"--cases: unknown case(s) {', '.join(sorted(unknown))}; choose in_process, nodes, recorder")
    _say(f"rendering {min(n, 30)} frames, 1920x1080, {args.robots} robots")
    cfg, camera, reference, frames = _scene(args.robots, args.seed, min(n, 30))
    out = {"robots": args.robots, "resolution": "1920x1080"}
    if "in_process" in cases:
        _say("in-process loop")
        inproc, track = _in_process(cfg, camera, reference, frames, n, record=False)
        _say("in-process loop with the recorder")
        inproc_rec, _ = _in_process(cfg, camera, reference, frames, n, record=True)
        out.update({"in_process": {**inproc["to_command"], "to_command": inproc["to_command"],
                                   "to_backend": inproc["to_backend"]},
                    "in_process_recording": {"to_command": inproc_rec["to_command"],
                                             "to_backend": inproc_rec["to_backend"],
                                             "dropped_frames": inproc_rec.get("recorder_dropped_frames")},
                    "tracker_ms": track, "robots_seen": inproc["robots_seen_last"]})
    if "nodes" in cases and not args.no_nodes:
        _say("nodes over zenoh on loopback")
        nodes = _nodes(cfg, camera, reference, frames, n, args.fps)
        out["nodes"] = {**nodes["to_command"], "to_command": nodes["to_command"], "to_backend": nodes["to_backend"],
                        "fps": nodes["fps"]}
    if "recorder" in cases:
        _say(f"recorder: {args.recorder_seconds:g} s of 30 fps frames")
        out["recorder"] = _recorder(cfg, camera, frames, args.recorder_seconds, "jpeg")
        _say(f"recorder, raw frames: {args.recorder_seconds:g} s of 30 fps frames")
        out["recorder_raw"] = _recorder(cfg, camera, frames, args.recorder_seconds, "raw")
        _say(f"recorder, JPEG in the recorder's encoder threads: {args.recorder_seconds:g} s of 30 fps frames")
        out["recorder_jpeg_async"] = _recorder(cfg, camera, frames, args.recorder_seconds, "jpeg_async")
        _say(f"recorder, an MJPEG camera's frames: {args.recorder_seconds:g} s of 30 fps frames")
        out["recorder_mjpeg_camera"] = _recorder(cfg, camera, frames, args.recorder_seconds, "jpeg_async",
                                                 mjpeg=True)
        _say(f"recorder, JPEG in one encoder thread: {args.recorder_seconds:g} s of 30 fps frames")
        out["recorder_jpeg_async_1_encoder"] = _recorder(cfg, camera, frames, args.recorder_seconds, "jpeg_async",
                                                         encoders=1)
    out["goals"] = {"in_process_p99_ms": 20, "nodes_p99_ms": 30}
    out["machine"] = "shared: 2 cores, other jobs running"
    return out
