"""A console attached to one run: the hub, the server, the operator's steering, and pacing.

A loop that wants a console makes a ``ConsoleSession``, runs its controller
through ``session.steer(...)``, calls ``session.publish(...)`` once per step and
``session.pace(t)`` before the next, and stops when ``session.stopped``.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from typing import Callable

from arena.config import ArenaConfig
from arena.models import CameraModel

from .hub import ConsoleHub, Snapshot
from .server import ConsoleConfig, ConsoleServer
from .steer import SteeredController

log = logging.getLogger("kbarena.console")


class ConsoleSession:
    """
    Parameters
    ----------
    estop : callable(engaged: bool, source: str)
        What the e-stop button calls: the running ``SafeLight.estop``, or a
        publisher of ``EStop`` messages to a light node.
    speed : float
        Arena seconds per wall second when the arena is the twin (1 = real
        time, so an operator can watch); ``inf`` runs as fast as it can.
    hub : ConsoleHub, optional
        Where the page's controls go (default: a hub the loop in this process
        reads; the console node's forwards them over zenoh).
    """

    def __init__(self, cfg: ArenaConfig, camera: CameraModel, estop: Callable[[bool, str], object] | None,
                 conf: ConsoleConfig | None = None, speed: float = 1.0, hub: ConsoleHub | None = None):
        self.cfg = cfg
        self.hub = hub or ConsoleHub(estop_handler=estop)
        self.conf = conf or ConsoleConfig.from_config(cfg)
        if self.conf.process:
            from .process import ServerProcess

            self.server = ServerProcess(self.hub, cfg, camera, self.conf)
        else:
            self.server = ConsoleServer(self.hub, cfg, camera, self.conf)
        self.speed = speed
        self.wait_for_start = False
        self.light = None
        self.controller: SteeredController | None = None
        self._wall0: float | None = None
        self._t0 = 0.0
        self._paused_at: float | None = None
        self.robots = _ohc_agent(cfg, self.hub)

    def use_config(self, cfg: ArenaConfig) -> None:
        """The arena the run really uses (an assembly plan brings its own parts)."""
        self.cfg = cfg
        self.server.cfg = cfg

    def attach_light(self, light) -> None:
        """The running ``SafeLight``: the e-stop button calls its ``estop`` directly."""
        self.light = light
        self.hub.estop_handler = light.estop

    def start(self) -> str:
        url = self.server.start()
        self.hub.event(f"console at {url}")
        return url

    def steer(self, choices: dict[str, Callable[[], object]], initial: str, *, wait_for_start: bool | None = None,
              radius: float = 0.2, intensity: float = 1.0) -> SteeredController:
        wait = self.wait_for_start if wait_for_start is None else wait_for_start
        self.controller = SteeredController(self.hub, choices, initial, wait_for_start=wait,
                                            radius=radius, intensity=intensity,
                                            robots=self.robots.submit if self.robots else None)
        return self.controller

    @property
    def stopped(self) -> bool:
        return self.controller is not None and self.controller.stopped

    def publish(self, frame, capture_wall: float, t: float, seq: int, state, command=None, status=None,
                info: dict | None = None, jpeg: bytes | None = None, *, shown: bool = False) -> None:
        """The step's snapshot. ``shown``: its frame was already offered by
        :meth:`publish_frame`, so this only completes it with its state."""
        snap = Snapshot(frame, capture_wall, t, seq, state, command, status, self._info(info), jpeg)
        if shown:
            self.hub.refresh(snap)
        else:
            self.hub.publish(snap)

    def publish_frame(self, frame, capture_wall: float, jpeg: bytes | None = None) -> None:
        """A camera frame the moment it is read, before the tracker is done
        with it: offered to viewers at once with the newest state known (the
        previous frame's), so the page's delay is not the tracker's. O(1)."""
        last = self.hub.newest()
        if last is None:
            self.hub.publish(Snapshot(frame, capture_wall, 0.0, 0, None, info=self._info(None), jpeg=jpeg))
            return
        self.hub.publish(dataclasses.replace(last, frame=frame, capture_wall=capture_wall, jpeg=jpeg,
                                             frame_scale=1.0, state_wall=last.state_wall or last.capture_wall))

    def _info(self, info: dict | None) -> dict:
        info = dict(info or {})
        if self.controller is not None:
            info.setdefault("controller", self.controller.name)
            info.setdefault("phase", self.controller.phase)
            info.setdefault("mode", self.controller.mode)
            info.setdefault("choices", list(self.controller.choices))
        return info

    def pace(self, t: float) -> None:
        """Hold the twin to ``speed`` x real time from the first call on."""
        if not math.isfinite(self.speed):
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0, self._t0 = now, t
            return
        due = self._wall0 + (t - self._t0) / self.speed
        if due > now:
            time.sleep(min(due - now, 1.0))
        elif now - due > 1.0:  # fell behind (a slow machine): carry on from here rather than race
            self._wall0, self._t0 = now, t

    def close(self) -> None:
        self.server.stop()
        if self.robots is not None:
            self.robots.close()


def _ohc_agent(cfg: ArenaConfig, hub: ConsoleHub):
    """With an ``[ohc]`` section, start and pause also reach the robots
    through the overhead controller; its failures show as console events."""
    from light_driver.ohc import OverheadController, ohc_config
    from light_driver.ohc_agent import OhcAgent

    conf = ohc_config(cfg)
    if conf is None:
        return None
    return OhcAgent(OverheadController.from_config(conf), report=lambda line: hub.event(line, "arena"))
