"""Loop latency, in one process and across nodes, where it goes, and recorder throughput.

Latency, ms, p50 and p99, from a frame's capture time to its LightCommand
leaving the controller (``to_command``) and to the backend applying it
(``to_backend``), 1920x1080 frames of the twin with 100 robots, and the
latency budget stage by stage (``stages_ms``, from the loop's own marks,
:meth:`deploy.loop.Tick.stages_ms`) with ``non_tracker_ms``: each frame's
capture -> backend minus its tracker time, i.e. everything but the tracker:

- ``in_process``: one loop (tracker -> baseline -> SafeLight -> backend),
  raw frames handed out back to back and stamped as they are handed out;
  stages ``grab`` (handed out -> in the loop: the frame source's checks),
  ``track``, ``controller``, ``light`` (``safelight``: to the backend's
  call; ``backend_return``), ``observers``; ``loop_thread_cpu_ms``: the loop
  thread's own CPU a step, in all, in the frame source (``grab``), in the
  tracker and in everything else (``non_tracker``).
  ``in_process_mjpeg_recording``: frames as an MJPEG camera hands them over
  (stamped when taken, then decoded in the loop: ``grab`` is the decode) and
  recorded as they came; ``in_process_recording``: raw frames with the MCAP
  recorder in its default mode (JPEG-encoded by the recorder's encoder
  threads, see :mod:`deploy.recorder`); ``tracker_ms``: the tracker's share
  (its stage in ``in_process``); ``codec``: a 100-robot ArenaState and a
  LightCommand encoded and decoded (:mod:`arena.codec`).
- ``nodes``: ``kbarena node camera`` and ``kbarena node controller`` as
  processes (with ``--timings``: each step's marks on ``timing/<node>``),
  the light node in this process (same ``LightNode`` as ``kbarena node
  light``, twin backend), zenoh on loopback; the camera node plays an MJPEG
  video of the frames at ``--fps`` and publishes states and the frames as
  the file holds them (no encoding, see :mod:`deploy.frames`); a frame is
  stamped when it is handed out, after its JPEG was decoded (a camera's
  decode is not counted here: see ``in_process_mjpeg_recording``).
  ``to_command`` is when the command reaches a subscriber here (an upper
  bound of its leaving), and ``to_backend`` when the light node's
  ``SafeLight`` has handed it to the backend; stages: camera node (``grab``,
  ``wire_jpeg``, ``track``, ``state_encode``, ``state_publish``), the hop,
  controller node (``controller_wake``, ``state_decode``, ``controller``,
  ``command_publish``), the hop to the light node, ``safelight_backend``.
- ``recorder`` (JPEG frames), ``recorder_raw`` (raw pixels) and
  ``recorder_jpeg_async`` (JPEG encoded by the recorder's two encoder
  threads; ``recorder_jpeg_async_1_encoder`` with one) and
  ``recorder_mjpeg_camera`` (frames that come with their JPEG, as an MJPEG
  camera's do: written as they came, nothing encoded): 1920x1080
  frames and states fed at 30 fps for ``--recorder-seconds``: frames
  dropped, the writer's largest backlog, the per-frame cost in the loop's
  thread (JPEG encode + decode, or nothing for raw), how long the writer
  took to drain after the last frame (``drain_s``), whether it kept up
  (nothing dropped, fed in real time, drained within a second), the CPU
  its threads used per frame (``cpu_ms_per_frame``: writer, encoders) and
  what that makes at 30 fps (``cores_at_30fps``: the share of a core the
  recorder needs to keep up, whatever else the machine runs).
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
    # Played forward then back (the robots turn round), never from the last
    # frame straight to the first: that jump would lose every track once a
    # cycle and time the search for them, which a real camera never shows.
    frames += frames[-2:0:-1]
    return cfg, cam.model, reference, frames


class _TimedSink:
    """The backend end: when each output reached it (time.time())."""

    def __init__(self):
        self.applied = []

    def set_light_target(self, x, y, intensity=None, radius=None):
        self.applied.append(time.time())


def _stage_stats(rows: list[dict]) -> dict:
    """p50/p99 per stage over the ticks' ``stages_ms`` dicts."""
    names = []
    for r in rows:
        names += [k for k in r if k not in names]
    return {k: _stats([r[k] for r in rows if k in r]) for k in names}


class _CpuTimed:
    """``obj`` with its method ``name`` timed in the calling thread's CPU (ms, into ``out``)."""

    def __init__(self, obj, name, out):
        self._obj, self._out = obj, out
        fn = getattr(obj, name)

        def timed(*a, **kw):
            c0 = time.thread_time()
            try:
                return fn(*a, **kw)
            finally:
                out.append((time.thread_time() - c0) * 1000)
        setattr(self, name, timed)

    def __getattr__(self, name):
        return getattr(self._obj, name)


def _jpeg_source(jpegs, n):
    """Frames as an MJPEG camera hands them over: each one stamped when it is
    taken, then decoded (``deploy.frames.decode_jpeg``) and carrying its JPEG,
    so the decode is part of the frame's latency, as on the table."""
    from vision.sources import CallableSource

    from ..frames import decode_jpeg, with_jpeg

    class JpegSource(CallableSource):
        def __init__(self):
            super().__init__(self._grab, fps=30.0, name="bench-mjpeg")
            self._k = 0
            self._jpeg = b""

        def _grab(self):
            if self._k >= n:
                return None
            self._jpeg = jpegs[self._k % len(jpegs)]
            self._k += 1
            stamp = time.time()
            return decode_jpeg(self._jpeg), stamp

        def read(self, timeout=None):
            frame = super().read(timeout)
            return None if frame is None else with_jpeg(frame, self._jpeg)
    return JpegSource()


def _in_process(cfg, camera, reference, frames, n, record: bool, jpegs=None):
    from arena.light_config import light_driver_config
    from light_driver import open_light
    from vision import Pipeline
    from vision.sources import CallableSource, Frame

    from ..controllers import make_controller
    from ..loop import Loop, NoPlant, TrackerPerception

    pipe = Pipeline(cfg, camera)
    k = [0]

    def grab():
        if k[0] >= n:
            return None
        img = frames[k[0] % len(frames)]
        k[0] += 1
        return img, time.time()

    source = CallableSource(grab, fps=30.0, name="bench") if jpegs is None else _jpeg_source(jpegs, n)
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
    ticks = []
    # The loop thread's own CPU, by stage: what a stage costs whatever else the machine runs.
    cpu = {"grab": [], "track": []}
    timed_source, timed_pipe = _CpuTimed(source, "read", cpu["grab"]), _CpuTimed(pipe, "process", cpu["track"])
    loop = Loop(TrackerPerception(timed_source, timed_pipe), make_controller("baseline", cfg), light,
                plant=NoPlant(), clock=time.monotonic, observers=observers, strict=True)
    loop.start()
    step_cpu = []
    while True:
        c0 = time.thread_time()
        tick = loop.step()
        if tick is None:
            if loop.perception.ended:
                break
            continue
        step_cpu.append((time.thread_time() - c0) * 1000)
        n_applied = len(sink.applied)
        ticks.append((tick, sink.applied[-1] if n_applied else None, n_applied))
    loop.close()
    n_steps = len(step_cpu)
    grab_cpu, track_cpu = cpu["grab"][-n_steps:], cpu["track"][-n_steps:]
    cpu_ms = {"step": _stats(step_cpu), "grab": _stats(grab_cpu), "track": _stats(track_cpu),
              "non_tracker": _stats([a - b for a, b in zip(step_cpu, track_cpu)])}
    rows, non_tracker, prev = [], [], 0
    for tick, applied, n_applied in ticks:
        st = tick.stages_ms()
        # SafeLight hands a fresh command to the backend before command() returns.
        if tick.verdict == "fresh" and n_applied > prev:
            st["safelight"] = (applied - tick.wall["decided"]) * 1000
            st["backend_return"] = (tick.wall["commanded"] - applied) * 1000
        else:
            st.pop("to_backend", None)
        prev = n_applied
        rows.append(st)
        if "to_backend" in st:
            non_tracker.append(st["to_backend"] - st["track"])
        else:
            non_tracker.append(st["to_command"] - st["track"])
    stages = _stage_stats(rows)
    out = {"to_command": stages.pop("to_command"), "to_backend": stages.pop("to_backend"),
           "stages_ms": stages, "non_tracker_ms": _stats(non_tracker),
           "loop_thread_cpu_ms": cpu_ms,
           "robots_seen_last": int(pipe.last_state.n_robots) if pipe.last_state is not None else 0}
    if rec is not None:
        out["recorder_dropped_frames"] = rec.dropped
        tmp.cleanup()
    return out, stages["track"]


def _codec(cfg, camera, reference, frames, reps: int = 300) -> dict:
    """What the wire format costs at the nodes' boundaries: a 100-robot
    ArenaState and a LightCommand encoded and decoded (arena.codec), ms."""
    from arena.codec import decode, encode
    from arena.messages import ArenaState, LightCommand
    from vision import Pipeline
    from vision.sources import Frame

    pipe = Pipeline(cfg, camera)
    pipe.learn_background([reference])
    state = pipe.process(Frame(frames[0], time.time(), 0))
    cmd = LightCommand(time.time(), 1, 0.1, 0.2, 1.0, 0.2)
    out = {"state_bytes": len(encode(state)), "robots": int(state.n_robots)}
    for name, fn in (("state_encode", lambda: encode(state)), ("state_decode",
                                                                lambda d=encode(state): decode(d, ArenaState)),
                     ("command_encode", lambda: encode(cmd)),
                     ("command_decode", lambda d=encode(cmd): decode(d, LightCommand))):
        ms = []
        for _ in range(reps):
            c0 = time.perf_counter()
            fn()
            ms.append((time.perf_counter() - c0) * 1000)
        out[name] = _stats(ms)
    return out


def _nodes(cfg, camera, reference, frames, n, fps):
    import json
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
            got = time.time()
            verdict = super().command(cmd, now)
            if verdict == "fresh":
                applied.append((cmd.stamp, got, time.time()))
            return verdict

    sink = _TimedSink()
    # Stamps are capture times on the wall clock (as the light node judges them).
    light = TimedLight(open_driver(ld, "twin", sink=sink), ld.safety, ld.watchdog, stamp_clock=time.time)
    light_ep, cam_ep = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    session = open_session(ZenohConfig(mode="peer", listen=(light_ep,)))
    topics = Topics(cfg.name)
    node = LightNode(ld, light, session, topics)
    stop = threading.Event()
    th = threading.Thread(target=node.run, args=(stop,), daemon=True)
    th.start()
    arrived = []
    marks: dict = {"camera": {}, "controller": {}}
    session.declare_subscriber(topics.light_cmd,
                               lambda s: arrived.append((decode(s.payload.to_bytes(), LightCommand).stamp,
                                                         time.time())))

    def on_timing(sample):
        m = json.loads(sample.payload.to_bytes())
        marks.setdefault(m["node"], {})[m["seq"]] = m
    session.declare_subscriber(f"{topics.root}/timing/*", on_timing)
    base = [sys.executable, "-m", "deploy.cli", "node"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = []
    try:
        for argv in (["camera", "--config", str(conf), "--camera", str(video), "--repeat", "--fps", str(fps),
                      "--background", str(folder / "reference.png"), "--listen", cam_ep, "--connect", light_ep,
                      "--timings", "--log-level", "warning"],
                     ["controller", "--config", str(conf), "--connect", light_ep, "--connect", cam_ep,
                      "--timings", "--log-level", "warning"]):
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
    return {"to_command": _stats([(t - s) * 1000 for s, t, *_ in arrived]),
            "to_backend": _stats([(t - s) * 1000 for s, _, t in applied_]), "fps": fps,
            **_node_stages(marks, applied_)}


def _node_stages(marks: dict, applied: list) -> dict:
    """The nodes' latency budget from their ``timing/<node>`` marks, matched
    by state seq (camera -> controller) and capture stamp (-> light node)."""
    light_by_stamp = {s: (got, done) for s, got, done in applied}
    rows, non_tracker = [], []
    for seq, cam in marks.get("camera", {}).items():
        ctl = marks.get("controller", {}).get(seq)
        lit = light_by_stamp.get(cam["stamp"])
        if ctl is None or lit is None:
            continue
        c, k = cam["wall"], ctl["wall"]
        track0 = c.get("wire_jpeg", c["read"])
        r = {"grab": c["read"] - cam["stamp"], "wire_jpeg": track0 - c["read"], "track": c["tracked"] - track0,
             "state_encode": c["encoded"] - c["tracked"], "state_publish": c["published"] - c["encoded"],
             "hop_camera_to_controller": k["received"] - c["published"], "controller_wake": k["taken"] - k["received"],
             "state_decode": k["sensed"] - k["taken"],
             "controller": k["decided"] - k["sensed"], "command_publish": k["commanded"] - k["decided"],
             "hop_controller_to_light": lit[0] - k["commanded"], "safelight_backend": lit[1] - lit[0],
             "to_backend": lit[1] - cam["stamp"]}
        r = {key: v * 1000 for key, v in r.items()}
        rows.append(r)
        non_tracker.append(r["to_backend"] - r["track"])
    rows, non_tracker = rows[10:], non_tracker[10:]
    st = _stage_stats(rows)
    st.pop("to_backend", None)
    return {"stages_ms": st, "non_tracker_ms": _stats(non_tracker), "matched_frames": len(rows)}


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
            # What keeping up takes whatever the machine's load: the recorder's CPU a second of frames.
            "cores_at_30fps": round(30 * sum(cpu.values()) / n, 3),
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
    if "recorder" in cases and not args.recorder_seconds * 30 >= 1:
        from arena.errors import ArenaError
        raise ArenaError(f"--recorder-seconds {args.recorder_seconds:g}: record at least one 30 fps frame "
                         "(1/30 s), or leave recorder out of --cases")
    _say(f"rendering {min(n, 30)} frames, 1920x1080, {args.robots} robots")
    cfg, camera, reference, frames = _scene(args.robots, args.seed, min(n, 30))
    out = {"robots": args.robots, "resolution": "1920x1080"}
    if "in_process" in cases:
        from .. import foxglove_msgs as fm

        _say("in-process loop")
        inproc, track = _in_process(cfg, camera, reference, frames, n, record=False)
        _say("in-process loop, frames as an MJPEG camera hands them (decoded in the loop), recording")
        jpegs = [fm.encode_jpeg(f, 90) for f in frames]
        inproc_jpeg, _ = _in_process(cfg, camera, reference, frames, n, record=True, jpegs=jpegs)
        _say("in-process loop, raw frames, recording")
        inproc_rec, _ = _in_process(cfg, camera, reference, frames, n, record=True)
        out.update({"in_process": {**inproc["to_command"], **inproc},
                    "in_process_mjpeg_recording": {**inproc_jpeg,
                                                   "dropped_frames": inproc_jpeg.pop("recorder_dropped_frames")},
                    "in_process_recording": {**inproc_rec,
                                             "dropped_frames": inproc_rec.pop("recorder_dropped_frames")},
                    "tracker_ms": track, "robots_seen": inproc["robots_seen_last"],
                    "codec": _codec(cfg, camera, reference, frames)})
    if "nodes" in cases and not args.no_nodes:
        _say("nodes over zenoh on loopback")
        nodes = _nodes(cfg, camera, reference, frames, n, args.fps)
        out["nodes"] = {**nodes["to_command"], **nodes}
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
