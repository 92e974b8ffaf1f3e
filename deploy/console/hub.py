"""Where the running loop and the console's viewers meet.

The loop calls :meth:`ConsoleHub.publish` once per step and
:meth:`ConsoleHub.take_controls` when it is ready to act on the operator. Both
are O(1) and never wait on a viewer: ``publish`` keeps a reference to the newest
snapshot only (older ones are dropped, never queued), and all encoding,
projection and sending happens on the console's own thread.

E-stops do not queue behind the loop: the hub calls the e-stop handler (the
running ``SafeLight``'s ``estop``) straight from the console thread, so the light
goes safe even while the loop is busy or stuck.
"""
from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from arena.messages import ArenaState, LightCommand, LightStatus

log = logging.getLogger("kbarena.console")

#: Control actions the page may send, and what each needs.
ACTIONS = ("start", "pause", "stop", "jog", "select", "estop", "reset")


@dataclass(frozen=True)
class Snapshot:
    """What the loop knew at one step. Table-frame data only; the console
    projects it to pixels on its own thread.

    Parameters
    ----------
    frame : ndarray, callable or None
        The camera image (BGR, H×W×3, uint8) the state was tracked from (the
        loop must not write into it afterwards), or a callable that makes it
        (the twin's render of a scene taken at this step): called on the
        console's thread, and only when a viewer is ready for a frame.
    capture_wall : float
        Wall-clock time (``time.time()``, s) the frame was captured; the page
        shows its delay against this.
    t : float
        Arena time of the frame, s.
    state, command, status
        The tracked state, the light command the controller sent for it, and
        the light's status.
    info : dict
        Everything else a viewer shows, JSON-able: ``phase``, ``controller``,
        ``goals`` (``[{"part", "x", "y", "theta"}]``, table metres and radians),
        ``path`` (``[[x, y], ...]`` metres), ``errors``
        (``{part_id: {"mm", "deg"}}``), ``heartbeats`` (``{node: age_s}``),
        ``recording`` (``{"on", "file"}``), ``choices`` (controllers or plans
        the operator may select).
    jpeg : bytes or None
        The JPEG ``frame`` was decoded from, when the camera delivered one: the
        console scales it down while decoding instead of resizing the pixels.
    frame_scale : float
        Pixels of ``frame`` per camera pixel (below 1 for a frame already
        scaled down on its way to the console).
    state_wall : float or None
        Wall-clock capture time (s) of the frame ``state`` was tracked from,
        when that is an earlier frame than ``frame`` (a frame shown the
        moment it was read, before the tracker is done with it); None when
        state and frame belong together.
    """
    frame: np.ndarray | None
    capture_wall: float
    t: float
    seq: int
    state: ArenaState | None
    command: LightCommand | None = None
    status: LightStatus | None = None
    info: dict = field(default_factory=dict)
    jpeg: bytes | None = None
    frame_scale: float = 1.0
    state_wall: float | None = None


@dataclass(frozen=True)
class Control:
    action: str
    who: str
    wall: float
    args: dict = field(default_factory=dict)


class ConsoleHub:
    #: Whether the server may wait for ``publish`` to wake it (a hub fed off
    #: the loop's thread); the loop's own hub is polled instead.
    wakes = False
    #: The width (px) the console's server will send the next frame at; set by
    #: the server before it asks for one (the console process's hub passes it on).
    image_width: int | None = None

    def __init__(self, estop_handler: Callable[[bool, str], Any] | None = None, events: int = 200):
        self._lock = threading.Lock()
        self._snap: Snapshot | None = None
        self._version = 0
        self._controls: collections.deque[Control] = collections.deque(maxlen=256)
        self.events: collections.deque[dict] = collections.deque(maxlen=events)
        self.estop_handler = estop_handler
        self._listeners: list[Callable[[], None]] = []

    # -- the loop's side -------------------------------------------------------

    def publish(self, snap: Snapshot) -> None:
        """Offer the newest snapshot; replaces whatever viewers have not taken yet."""
        with self._lock:
            self._snap = snap
            self._version += 1
            listeners = tuple(self._listeners)
        for wake in listeners:
            wake()

    def refresh(self, snap: Snapshot) -> None:
        """The newest snapshot's state, command, status and info, now known for
        the frame already offered (the same ``frame``): viewers that have not
        taken that frame yet get it with these; no new frame is announced.
        A snapshot of another frame is published as usual."""
        with self._lock:
            if self._snap is not None and self._snap.frame is snap.frame:
                self._snap = snap
                return
        self.publish(snap)

    def newest(self) -> Snapshot | None:
        with self._lock:
            return self._snap

    def take_controls(self) -> list[Control]:
        """The operator's actions since the last call (start, pause, stop, jog, select), oldest first."""
        out = []
        with self._lock:
            while self._controls:
                out.append(self._controls.popleft())
        return out

    def event(self, text: str, who: str = "arena") -> None:
        """Something an operator should see in the console's log (and the run's record)."""
        self.events.append({"wall": time.time(), "who": who, "text": text})

    # -- the console's side ------------------------------------------------------

    def latest(self) -> tuple[int, Snapshot | None]:
        with self._lock:
            return self._version, self._snap

    def add_listener(self, wake: Callable[[], None]) -> None:
        with self._lock:
            self._listeners.append(wake)

    def remove_listener(self, wake: Callable[[], None]) -> None:
        with self._lock:
            if wake in self._listeners:
                self._listeners.remove(wake)

    def control(self, action: str, who: str, **args) -> str:
        """An operator's action, logged with who sent it. E-stop and reset act at
        once; the rest wait for the loop. Returns a short answer for the page."""
        if action not in ACTIONS:
            raise ValueError(f"unknown control action {action!r}; allowed: {', '.join(ACTIONS)}")
        log.warning("console: %s by %s%s", action, who, f" {args}" if args else "")
        self.event(f"{action}{' ' + _fmt(args) if args else ''}", who)
        if action in ("estop", "reset"):
            if action == "reset" and args.get("confirm") != "reset":
                return "reset needs confirmation"
            if self.estop_handler is None:
                return "no light to stop"
            self.estop_handler(action == "estop", f"console:{who}")
            return "e-stop engaged" if action == "estop" else "e-stop reset; the light waits for a fresh command"
        with self._lock:
            self._controls.append(Control(action, who, time.time(), dict(args)))
        return f"{action} sent"


def _fmt(args: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in args.items() if k != "confirm")
