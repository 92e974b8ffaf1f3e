"""The console as a node of its own: ``kbarena node console`` (and ``kbarena
run --nodes --console``) watches the arena over zenoh instead of sitting in the
loop's process, so neither its CPU nor its death can touch the loop.

It subscribes to ``state``, ``camera/image``, ``light/cmd``, ``light/status``,
``controller/status``, ``heartbeat/*`` and ``events`` (:mod:`deploy.nodes`) and hands each new state
to the console as a snapshot whose image is the camera node's JPEG, decoded
only when a viewer is ready for a frame. The e-stop and its reset go to the
light node as ``EStop`` messages (the light node latches them); start, pause,
stop, jog and select go to the controller node on ``console/control``
(:func:`control_topic`), which runs its controller through a
:class:`deploy.console.steer.SteeredController`.
"""
from __future__ import annotations

import json
import logging
import threading
import time

from arena.codec import decode, encode
from arena.errors import MessageError
from arena.messages import ArenaState, EStop, Heartbeat, LightCommand, LightStatus
from arena.topics import Topics

from .hub import ACTIONS, ConsoleHub

log = logging.getLogger("kbarena.console")

STEERING = tuple(a for a in ACTIONS if a not in ("estop", "reset"))
MAX_CONTROL_BYTES = 1024


def control_topic(topics: Topics) -> str:
    return topics.console_control


class ForwardingHub(ConsoleHub):
    """A hub whose steering actions leave for the controller node (zenoh)."""

    def __init__(self, publish, estop_handler=None):
        super().__init__(estop_handler=estop_handler)
        self._publish = publish

    def control(self, action: str, who: str, **args) -> str:
        if action in ("estop", "reset"):
            return super().control(action, who, **args)
        if action not in ACTIONS:
            raise ValueError(f"unknown control action {action!r}; allowed: {', '.join(ACTIONS)}")
        log.warning("console: %s by %s%s", action, who, f" {args}" if args else "")
        self.event(f"{action}{' ' + ' '.join(f'{k}={v}' for k, v in args.items()) if args else ''}", who)
        self._publish(json.dumps({"action": action, "who": who, "args": args, "wall": time.time()}))
        return f"{action} sent to the controller node"


def steering_from_zenoh(session, topics: Topics, hub: ConsoleHub):
    """In the controller node: ``console/control`` messages into ``hub``, as
    the in-process console would put them (bad ones logged and dropped)."""

    def on(sample):
        try:
            data = sample.payload.to_bytes()
            if len(data) > MAX_CONTROL_BYTES:
                raise ValueError(f"{len(data)} bytes, over {MAX_CONTROL_BYTES}")
            m = json.loads(data)
            action, who, args = m["action"], str(m.get("who", "console"))[:80], m.get("args") or {}
            if action not in STEERING or not isinstance(args, dict):
                raise ValueError(f"not a steering action: {action!r}")
            if action == "jog":
                args = {"x": float(args["x"]), "y": float(args["y"])}
            elif action == "select":
                args = {"choice": str(args["choice"])[:80]}
            else:
                args = {}
            hub.control(action, who, **args)
        except (ValueError, KeyError, TypeError) as e:
            log.warning("ignored a console control: %s", e)
    return session.declare_subscriber(control_topic(topics), on)


class RemoteFeed:
    """The arena's topics into a :class:`deploy.console.session.ConsoleSession`.

    Parameters
    ----------
    console : ConsoleSession
        Made with a :class:`ForwardingHub`.
    session : zenoh.Session
    topics : Topics
    lost_after : float
        A node whose heartbeat is older than this (s) shows as lost.
    """

    def __init__(self, console, session, topics: Topics, *, lost_after: float = 1.0):
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

        self.console = console
        self.topics = topics
        self.lost_after = lost_after
        self._Image = CompressedImage
        self._lock = threading.Lock()
        self._image = None          # (stamp ns, jpeg bytes) of the newest frame
        self._waiting: ArenaState | None = None  # a state whose frame has not arrived yet
        self._command: LightCommand | None = None
        self._status: LightStatus | None = None
        self._controller: dict = {}   # the controller node's name, mode, phase, choices
        self._beats: dict[str, float] = {}
        self.bad = 0
        self.states = 0
        on = [(topics.state, self._on_state), (f"{topics.root}/camera/image", self._on_image),
              (topics.light_cmd, self._keep("_command", LightCommand)),
              (topics.light_status, self._keep("_status", LightStatus)),
              (topics.controller_status, self._on_controller),
              (f"{topics.root}/heartbeat/*", self._on_beat), (topics.events, self._on_event)]
        self._subs = [session.declare_subscriber(key, fn) for key, fn in on]

    def _keep(self, name, cls):
        def on(sample):
            try:
                msg = decode(sample.payload.to_bytes(), expect=cls)
            except MessageError as e:
                self.bad += 1
                log.warning("console ignored a %s: %s", cls.__name__, e)
                return
            setattr(self, name, msg)
        return on

    def _on_image(self, sample) -> None:
        try:
            msg = self._Image.FromString(sample.payload.to_bytes())
        except Exception as e:
            self.bad += 1
            log.warning("console ignored a camera image: %s", e)
            return
        stamp = msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos
        data = bytes(msg.data)
        with self._lock:
            self._image = (stamp, data)
            state = self._waiting
            if state is not None and _same_stamp(stamp, state):
                self._waiting = None
            else:
                state = None
        if state is not None:
            self._publish(state, data)

    def _on_controller(self, sample) -> None:
        try:
            m = json.loads(sample.payload.to_bytes())
            info = {k: m[k] for k in ("controller", "mode", "phase")}
            if not all(isinstance(v, str) and len(v) <= 80 for v in info.values()):
                raise ValueError("controller, mode and phase are short strings")
            choices = m.get("choices", [])
            if not isinstance(choices, list) or len(choices) > 64 or not all(isinstance(c, str) for c in choices):
                raise ValueError("choices is a list of names")
        except (ValueError, KeyError, TypeError) as e:
            self.bad += 1
            log.warning("console ignored a controller status: %s", e)
            return
        self._controller = {**info, "choices": [c[:80] for c in choices]}

    def _on_beat(self, sample) -> None:
        try:
            hb = decode(sample.payload.to_bytes(), expect=Heartbeat)
        except MessageError:
            self.bad += 1
            return
        self._beats[hb.node] = time.monotonic()

    def _on_event(self, sample) -> None:
        try:
            ev = json.loads(sample.payload.to_bytes())
            self.console.hub.event(f"{ev['kind']}: {ev.get('text', '')}".rstrip(": "), str(ev["node"]))
        except Exception:
            self.bad += 1

    def _on_state(self, sample) -> None:
        try:
            state = decode(sample.payload.to_bytes(), expect=ArenaState)
        except MessageError as e:
            self.bad += 1
            log.warning("console ignored a state: %s", e)
            return
        with self._lock:
            image = self._image
            # The camera node sends its state first and the frame (same stamp) just
            # after: a state without its frame yet waits for it, and is shown now
            # without one only if it has no frame coming (the camera's --no-frames).
            matched = image is not None and _same_stamp(image[0], state)
            self._waiting = None if matched else state
        if matched:
            self._publish(state, image[1])
        elif image is None:
            self._publish(state, None)

    def _publish(self, state: ArenaState, jpeg: bytes | None) -> None:
        now = time.monotonic()
        beats = {node: round(now - t, 2) for node, t in self._beats.items()}
        self.states += 1
        self.console.publish(None if jpeg is None else _Decode(jpeg), state.stamp, state.stamp, state.seq, state,
                             self._command, self._status,
                             {**self._controller, "heartbeats": beats,
                              "recording": {"on": "recorder" in beats and beats["recorder"] < self.lost_after,
                                            "file": None}},
                             jpeg=jpeg)

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass


def _same_stamp(ns: int, state: ArenaState) -> bool:
    """A frame's stamp (integer ns) and a state's (float s) name the same capture (within a microsecond)."""
    return abs(ns - state.stamp * 1e9) < 1e3


class _Decode:
    """A camera JPEG decoded when (and only if) the console draws it."""

    def __init__(self, jpeg: bytes):
        self.jpeg = jpeg

    def __call__(self):
        from deploy.frames import decode_jpeg

        return decode_jpeg(self.jpeg)


def zenoh_estop(session, topics: Topics):
    """The e-stop button's handler in the console node: ``EStop`` to the light node."""
    pub = session.declare_publisher(topics.estop)
    seq = [int(time.time() * 1000)]  # above whatever this console sent before a restart

    def estop(engaged: bool, source: str) -> None:
        seq[0] += 1
        pub.put(encode(EStop(time.time(), seq[0], bool(engaged), source)))
    return estop
