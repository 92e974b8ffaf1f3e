"""The loop as nodes over zenoh: thin shells around the same steps.

=====================  =========================================  ==========================================
node                   step                                       publishes
=====================  =========================================  ==========================================
``camera``             frame source -> tracker                    ``state``, ``camera/image``
                       (:class:`deploy.loop.TrackerPerception`)
``controller``         :class:`deploy.loop.Loop` with the state   ``light/cmd``
                       from zenoh and the light across zenoh
``light``              ``SafeLight`` -> backend                   ``light/status``
                       (:mod:`deploy.light_node`)
``recorder``           every topic -> :class:`RunRecorder`        (writes run.mcap)
=====================  =========================================  ==========================================

Topics, under ``kbarena/<arena name>/`` (:class:`arena.topics.Topics`):

- ``state`` -- ArenaState (JSON, :mod:`arena.codec`), one per frame;
- ``camera/image`` -- the frame the tracker saw, a serialized
  ``foxglove.CompressedImage`` (JPEG; the tracker is handed the decoded JPEG,
  so a recording replays exactly);
- ``light/cmd`` -- LightCommand; ``light/status`` -- LightStatus;
- ``estop`` -- EStop (engage latches the light safe; only a reset unlatches);
- ``heartbeat/<node>`` -- Heartbeat, ``heartbeat_hz`` per second from every node;
- ``events`` -- JSON ``{"stamp", "node", "kind", "text"}``: start, stop,
  lost input, input back, errors, the controller's phase changes;
- ``timing/<node>`` -- JSON ``{"node", "seq", "stamp", "wall"}``: each
  step's stage marks (wall clock, s), only from a node run with ``--timings``;
- ``controller/status`` -- JSON ``{"stamp", "seq", "state_seq", "controller",
  "mode", "phase", "choices"}`` from the controller node, on every change and
  twice a second (:class:`ControllerStatus`), so the console shows the phase;
- ``console/control`` -- JSON ``{"action", "who", "args", "wall"}``: the
  console node's start, pause, stop, jog and select to the controller node
  (:mod:`deploy.console.remote`). With ``[zenoh.access]`` only the
  ``consoles`` identities may publish it (:mod:`deploy.zenoh`).

A node that loses its input says so on ``events`` (and in its log): the camera
when frames stop, the controller when states stop -- and then the controller
sends no more commands, so the light node's dead-man takes the light safe
within ``light_driver.watchdog.timeout_ms``. Nothing upstream is trusted to
stop the light.
"""
from __future__ import annotations

import concurrent.futures
import json
import logging
import threading
import time
from dataclasses import replace

import zenoh

from arena.codec import decode, encode
from arena.errors import MessageError
from arena.messages import ArenaState, EStop, Heartbeat, LightCommand, LightStatus
from arena.topics import Topics

from . import foxglove_msgs as fm
from .frames import jpeg_of
from .loop import Loop, NoPlant, Observer, Sensed

log = logging.getLogger("kbarena.nodes")

NODE_KINDS = ("camera", "controller", "light", "recorder")


def camera_image_topic(topics: Topics) -> str:
    return topics.camera_image


def events_topic(topics: Topics) -> str:
    return topics.events


def timing_topic(topics: Topics, node: str) -> str:
    """``timing/<node>``: one JSON object a step with the step's stage times
    (``{"node", "seq", "stamp", "wall": {mark: time.time()}}``), published only
    by a node started with ``--timings`` (``kbarena bench loop`` reads them)."""
    return f"{topics.root}/timing/{node}"


class NodeShell:
    """What every node does besides its step: heartbeats and events."""

    def __init__(self, name: str, session, topics: Topics, heartbeat_hz: float = 5.0):
        self.name = name
        self.session = session
        self.topics = topics
        self._hb = session.declare_publisher(topics.heartbeat(name))
        self._ev = session.declare_publisher(events_topic(topics))
        self._hb_every = 1.0 / heartbeat_hz
        self._hb_next = 0.0
        self._hb_seq = 0

    def heartbeat(self) -> None:
        now = time.monotonic()
        if now >= self._hb_next:
            self._hb_next = now + self._hb_every
            self._hb_seq += 1
            self._hb.put(encode(Heartbeat(time.time(), self._hb_seq, self.name)))

    def event(self, kind: str, text: str = "", level: int = logging.INFO) -> None:
        log.log(level, "%s: %s %s", self.name, kind, text)
        self._ev.put(json.dumps({"stamp": time.time(), "node": self.name, "kind": kind, "text": text}))

    def close(self) -> None:
        for ent in (self._hb, self._ev):
            try:
                ent.undeclare()
            except Exception:
                pass


# ------------------------------------------------------------------ camera
class CameraNode(NodeShell):
    """Frame source -> tracker -> ``state`` (and the frame on ``camera/image``).

    Parameters
    ----------
    source : FrameSource
        A live camera, or a stand-in (video file, images, recorded run),
        paced like a camera by :class:`deploy.camera.PacedSource`.
    pipeline : tracker with ``process(frame) -> ArenaState``
    lost_after : float
        Seconds without a frame before the node says it lost its input.
    frames : {"jpeg", "jpeg_async", "raw"}
        ``lab.frames``, for frames born raw (a frame that came as JPEG goes on
        the wire as it came, in every mode): ``"jpeg_async"`` tracks the raw
        pixels, publishes the state and then has a thread of its own encode
        the wire's JPEG (off the frame's latency; a recording of the wire
        replays close, not exact; a frame whose encoder is still busy with
        two others is not sent, and counted in ``images_skipped``);
        ``"jpeg"`` and ``"raw"`` encode first and hand the tracker the
        decoded JPEG (exact, an encode and a decode inside the latency).
    """

    def __init__(self, source, pipeline, session, topics: Topics, *, lost_after: float = 1.0,
                 jpeg_quality: int = 90, publish_frames: bool = True, timings: bool = False,
                 frames: str = "jpeg"):
        super().__init__("camera", session, topics)
        if frames not in ("jpeg", "jpeg_async", "raw"):
            raise ValueError(f"frames must be jpeg, jpeg_async or raw, got {frames!r}")
        self._timing = session.declare_publisher(timing_topic(topics, "camera")) if timings else None
        self.frames_mode = frames
        self.images_skipped = 0
        self._pending = 0
        self._pending_lock = threading.Lock()
        self._encoder = (concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="camera-jpeg")
                         if frames == "jpeg_async" and publish_frames else None)
        self.source = source
        self.pipeline = pipeline
        self.lost_after = lost_after
        self.jpeg_quality = jpeg_quality
        self.publish_frames = publish_frames
        self.frames = 0
        self._state = session.declare_publisher(topics.state)
        self._image = session.declare_publisher(camera_image_topic(topics))

    def run(self, stop: threading.Event) -> None:
        self.event("start", getattr(self.source, "name", ""))
        last_frame = time.monotonic()
        lost = False
        try:
            while not stop.is_set():
                self.heartbeat()
                frame = self.source.read(0.2)
                if frame is None:
                    if self.source.ended:
                        self.event("end", "the frame source ended", logging.WARNING)
                        break
                    if not lost and time.monotonic() - last_frame > self.lost_after:
                        lost = True
                        self.event("lost_input", f"no frame for {self.lost_after:g} s", logging.WARNING)
                    continue
                read = time.time()
                last_frame = time.monotonic()
                if lost:
                    lost = False
                    self.event("input_back", "frames again")
                self.step(frame, read)
        finally:
            self.event("stop")

    def step(self, frame, read: float | None = None) -> ArenaState:
        """One frame: track, publish the state, then the image (the controller
        waits on the state, nobody on the image). A frame that came as JPEG
        (an MJPEG file or camera, a recorded run) goes on the wire as it came,
        with nothing encoded; a frame born raw is encoded for the wire as
        ``frames`` says (see the class). Without frames on the wire the
        tracker gets the frame itself.

        Parameters
        ----------
        read : float, optional
            ``time.time()`` (s) the source handed the frame over (timings).
        """
        wall = {"read": time.time() if read is None else read}
        msg = None
        later = None
        if self.publish_frames:
            ns = int(round(frame.stamp * 1e9))
            jpeg = jpeg_of(frame)
            if jpeg is not None:
                msg = fm.compressed_image(jpeg, fm.stamp_ns(ns))
                frame = replace(frame, stamp=ns / 1e9)
            elif self._encoder is not None:
                frame = replace(frame, stamp=ns / 1e9)
                later = (frame.image, ns)
            else:
                msg = fm.compressed_image(fm.encode_jpeg(frame.image, self.jpeg_quality), fm.stamp_ns(ns))
                frame = replace(frame, image=fm.decode_image(msg), stamp=ns / 1e9)
            wall["wire_jpeg"] = time.time()
        state = self.pipeline.process(frame)
        wall["tracked"] = time.time()
        data = encode(state)
        wall["encoded"] = time.time()
        self._state.put(data)
        wall["published"] = time.time()
        if msg is not None:
            self._image.put(msg.SerializeToString())
            wall["image_published"] = time.time()
        elif later is not None:
            self._encode_later(*later)
        self.frames += 1
        if self._timing is not None:
            self._timing.put(json.dumps({"node": "camera", "seq": int(state.seq), "stamp": float(frame.stamp),
                                         "wall": wall}))
        return state

    def _encode_later(self, image, ns: int) -> None:
        with self._pending_lock:
            if self._pending >= 2:
                self.images_skipped += 1
                return
            self._pending += 1

        def encode_and_send():
            try:
                msg = fm.compressed_image(fm.encode_jpeg(image, self.jpeg_quality), fm.stamp_ns(ns))
                self._image.put(msg.SerializeToString())
            except Exception:  # the state went out already; a lost image is logged, not fatal
                log.exception("camera: encoding a frame for the wire failed")
            finally:
                with self._pending_lock:
                    self._pending -= 1
        self._encoder.submit(encode_and_send)

    def close(self) -> None:
        if self._encoder is not None:
            self._encoder.shutdown(wait=True)
        for ent in (self._state, self._image, self._timing):
            if ent is None:
                continue
            try:
                ent.undeclare()
            except Exception:
                pass
        super().close()


# ------------------------------------------------------------------ controller
class ZenohStatePerception:
    """The loop's perception in the controller node: the newest ``state``
    from zenoh (latest wins: a slow controller never works through a backlog).

    The subscriber's callback keeps the newest sample and wakes ``sense``,
    which decodes it: a state is acted on as soon as it arrives, with no
    polling interval in between, and its arrival time is the tick's
    ``received`` mark."""

    ended = False

    def __init__(self, session, topics: Topics, shell: NodeShell, *, timeout: float = 0.1,
                 lost_after: float = 0.5):
        self.shell = shell
        self.timeout = timeout
        self.lost_after = lost_after
        self.bad_messages = 0
        self._last = time.monotonic()
        self._lost = False
        self._lock = threading.Lock()
        self._newest: tuple[bytes, float] | None = None
        self._arrived = threading.Event()
        self._sub = session.declare_subscriber(topics.state, self._on_state)

    def _on_state(self, sample) -> None:
        data = sample.payload.to_bytes()
        with self._lock:
            self._newest = (data, time.time())
        self._arrived.set()

    def _take(self) -> tuple[bytes, float] | None:
        with self._lock:
            item, self._newest = self._newest, None
            self._arrived.clear()
        return item

    def sense(self) -> Sensed | None:
        self.shell.heartbeat()
        end = time.monotonic() + self.timeout
        while True:
            item = self._take()
            if item is not None:
                taken = time.time()
                try:
                    state = decode(item[0], expect=ArenaState)
                except MessageError as e:
                    self.bad_messages += 1
                    log.warning("ignored state message: %s", e)
                    continue
                self._last = time.monotonic()
                if self._lost:
                    self._lost = False
                    self.shell.event("input_back", "states again")
                return Sensed(state, wall={"received": item[1], "taken": taken})
            now = time.monotonic()
            if not self._lost and now - self._last > self.lost_after:
                self._lost = True
                self.shell.event("lost_input", f"no state for {self.lost_after:g} s; no commands, the light goes safe",
                                 logging.WARNING)
            if now >= end:
                return None
            # Wakes as soon as a state arrives; the cap keeps the lost-input check going.
            self._arrived.wait(min(end - now, self.lost_after / 4))

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:
            pass


class RemoteLight:
    """The light as the controller node sees it: commands and e-stops go out
    on zenoh, the status comes back from the light node. Safety is the light
    node's: shutting this down sends nothing (silence takes the light safe)."""

    def __init__(self, session, topics: Topics):
        self._cmd = session.declare_publisher(topics.light_cmd)
        self._estop = session.declare_publisher(topics.estop)
        self._status: LightStatus | None = None
        self._estop_seq = 0
        self._sub = session.declare_subscriber(topics.light_status, self._on_status)

    def _on_status(self, sample) -> None:
        try:
            self._status = decode(sample.payload.to_bytes(), expect=LightStatus)
        except MessageError as e:
            log.warning("ignored light status: %s", e)

    def command(self, cmd: LightCommand, now: float | None = None) -> str:
        self._cmd.put(encode(cmd))
        return "sent"

    def estop(self, engaged: bool, source: str = "", now: float | None = None) -> None:
        self._estop_seq += 1
        self._estop.put(encode(EStop(time.time(), self._estop_seq, engaged, source)))

    def tick(self, now: float | None = None) -> str:
        return self._status.state if self._status is not None else "unknown"

    def status(self, now: float | None = None) -> LightStatus | None:
        return self._status

    def shutdown(self) -> None:
        for ent in (self._cmd, self._estop, self._sub):
            try:
                ent.undeclare()
            except Exception:
                pass


class ControllerStatus(Observer):
    """The controller's name, mode and phase on ``controller/status``, at each
    change and every ``every`` seconds; a phase change is also an event.

    Parameters
    ----------
    controller : object
        Read for ``name``, ``mode``, ``phase`` and ``choices`` where it has them
        (a :class:`deploy.console.steer.SteeredController` has all four).
    every : float
        Longest gap between two status messages while states come in, s.
    """

    def __init__(self, controller, session, topics: Topics, shell: NodeShell, every: float = 0.5):
        self.controller = controller
        self.shell = shell
        self.every = every
        self.seq = 0
        self._pub = session.declare_publisher(topics.controller_status)
        self._last: tuple | None = None
        self._next = 0.0

    def current(self) -> dict:
        c = self.controller
        name = getattr(c, "name", None) or type(c).__name__
        mode = str(getattr(c, "mode", "running"))
        return {"controller": str(name), "mode": mode, "phase": str(getattr(c, "phase", mode)),
                "choices": [str(n) for n in getattr(c, "choices", ())]}

    def publish(self, state_seq: int | None = None) -> None:
        now = time.monotonic()
        cur = self.current()
        key = (cur["controller"], cur["mode"], cur["phase"])
        if key == self._last and now < self._next:
            return
        if self._last is not None and key != self._last:
            self.shell.event("phase", f"{cur['controller']}: {cur['phase']}")
        self._last, self._next = key, now + self.every
        self.seq += 1
        self._pub.put(json.dumps({"stamp": time.time(), "seq": self.seq, "state_seq": state_seq, **cur}))

    def on_start(self, loop) -> None:
        self.publish()

    def on_tick(self, tick) -> None:
        self.publish(None if tick.state is None else int(tick.state.seq))

    def on_end(self, result) -> None:
        try:
            self._pub.undeclare()
        except Exception:
            pass


class StepTimings(Observer):
    """Each tick's stage marks on ``timing/<node>`` (see :func:`timing_topic`)."""

    def __init__(self, session, topics: Topics, node: str):
        self.node = node
        self._pub = session.declare_publisher(timing_topic(topics, node))

    def on_tick(self, tick) -> None:
        if tick.state is None:
            return
        self._pub.put(json.dumps({"node": self.node, "seq": int(tick.state.seq), "stamp": float(tick.state.stamp),
                                  "wall": tick.wall}))

    def on_end(self, result) -> None:
        try:
            self._pub.undeclare()
        except Exception:
            pass


def controller_loop(controller, session, topics: Topics, *, observers=(), lost_after: float = 0.5,
                    timings: bool = False) -> Loop:
    """The controller node's loop: state from zenoh -> controller -> light across
    zenoh, its name, mode and phase on ``controller/status`` (and, with
    ``timings``, each step's stage marks on ``timing/controller``)."""
    shell = NodeShell("controller", session, topics)
    perception = ZenohStatePerception(session, topics, shell, lost_after=lost_after)
    if timings:
        observers = (StepTimings(session, topics, "controller"), *observers)

    class _Events(Observer):
        def on_event(self, t, kind, text):
            if kind in ("start", "end", "error"):
                shell.event(kind, text, logging.ERROR if kind == "error" else logging.INFO)

    loop = Loop(perception, controller, RemoteLight(session, topics), plant=NoPlant(), clock=time.monotonic,
                observers=[_Events(), ControllerStatus(controller, session, topics, shell), *observers],
                strict=False)
    loop.shell = shell
    return loop


# ------------------------------------------------------------------ recorder
class RecorderNode(NodeShell):
    """Every topic of the arena into one :class:`deploy.recorder.RunRecorder`."""

    def __init__(self, recorder, session, topics: Topics):
        super().__init__("recorder", session, topics)
        self.recorder = recorder
        self.bad_messages = 0
        subs = [(topics.state, "/arena/state", ArenaState), (topics.light_cmd, "/light/command", LightCommand),
                (topics.light_status, "/light/status", LightStatus), (topics.estop, "/estop", EStop)]
        self._subs = [session.declare_subscriber(key, self._json(topic, cls)) for key, topic, cls in subs]
        self._subs.append(session.declare_subscriber(f"{topics.root}/heartbeat/*", self._json("/heartbeat", Heartbeat)))
        self._subs.append(session.declare_subscriber(camera_image_topic(topics), self._on_image))
        self._subs.append(session.declare_subscriber(events_topic(topics), self._on_event))

    def _json(self, topic, cls):
        def on(sample):
            data = sample.payload.to_bytes()
            try:
                msg = decode(data, expect=cls)
            except MessageError as e:
                self.bad_messages += 1
                log.warning("recorder ignored %s: %s", topic, e)
                return
            # Checked, then written as it came: nothing is encoded again.
            if topic == "/arena/state":
                self.recorder.state(msg, data)
            else:
                self.recorder.message(topic, msg.stamp, msg, data)
        return on

    def _on_image(self, sample) -> None:
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
        try:
            msg = CompressedImage.FromString(sample.payload.to_bytes())
        except Exception as e:
            self.bad_messages += 1
            log.warning("recorder ignored a camera image: %s", e)
            return
        self.recorder.image_message(msg)

    def _on_event(self, sample) -> None:
        try:
            ev = json.loads(sample.payload.to_bytes())
            self.recorder.on_event(float(ev["stamp"]), f"{ev['node']}.{ev['kind']}", str(ev.get("text", "")))
        except Exception as e:
            self.bad_messages += 1
            log.warning("recorder ignored an event: %s", e)

    def run(self, stop: threading.Event) -> None:
        self.event("start", str(self.recorder.path))
        try:
            while not stop.wait(0.05):
                self.heartbeat()
        finally:
            self.event("stop", f"{self.recorder.written} messages, {self.recorder.dropped} frames dropped")
            for s in self._subs:
                try:
                    s.undeclare()
                except Exception:
                    pass
            self.recorder.close()


def zenoh_from_args(zc, connect=None, listen=None):
    """``--connect`` / ``--listen`` over the config's ``[zenoh]``: either flag
    replaces both endpoint lists (several nodes share one config file, and
    only one of them can listen on its endpoint)."""
    from dataclasses import replace as _replace

    if connect is None and listen is None:
        return zc
    return _replace(zc, connect=tuple(connect or ()), listen=tuple(listen or ()))
