"""The operator's hand on a controller: start, pause, stop, jog, select.

``SteeredController`` wraps whatever controller the loop runs and is itself a
controller (``decide(state) -> LightCommand``), so the loop needs no console
code beyond publishing snapshots. The operator's actions come from the
``ConsoleHub`` and take effect at the next decision; e-stops bypass all this
and go straight to the light.

Modes:

- ``waiting``: before start; the light is commanded dark.
- ``running``: the wrapped controller decides.
- ``paused``: the light holds where it was, lit, so the swarm stays put.
- ``jog``: the light goes to the point the operator clicked (through the
  light's safety filter like any command, so bounds and slew limits hold).
- ``stopped``: the run ends; the light is commanded dark.
"""
from __future__ import annotations

import logging
from typing import Callable

from arena.messages import ArenaState, LightCommand

from .hub import ConsoleHub

log = logging.getLogger("kbarena.console")

MODES = ("waiting", "running", "paused", "jog", "stopped")


class SteeredController:
    """
    Parameters
    ----------
    hub : ConsoleHub
        Where the operator's controls come from.
    choices : dict
        Controllers the operator may select, by name: each a callable that makes
        a fresh controller.
    initial : str
        The name of the controller to start with.
    wait_for_start : bool
        Start in ``waiting`` (light dark) until the operator presses start.
    radius, intensity : float
        The light's radius (m) and intensity (0-1) for hold and jog commands.
    robots : callable(command: str) or None
        Told ``"run"`` on start and ``"pause"`` on pause and stop: the robots'
        overhead controller (``light_driver.ohc_agent.OhcAgent.submit``).
    """

    def __init__(self, hub: ConsoleHub, choices: dict[str, Callable[[], object]], initial: str, *,
                 wait_for_start: bool = False, radius: float = 0.2, intensity: float = 1.0,
                 robots: Callable[[str], object] | None = None):
        if initial not in choices:
            raise ValueError(f"unknown controller {initial!r}; choices: {', '.join(choices)}")
        self.hub = hub
        self.choices = dict(choices)
        self.name = initial
        self.inner = self.choices[initial]()
        self.mode = "waiting" if wait_for_start else "running"
        self.radius = radius
        self.intensity = intensity
        self.seq = 0
        self._last: LightCommand | None = None
        self._jog: tuple[float, float] | None = None
        self.robots = robots

    @property
    def phase(self) -> str:
        if self.mode != "running":
            return self.mode
        return str(getattr(self.inner, "phase", "running"))

    @property
    def stopped(self) -> bool:
        return self.mode == "stopped"

    def _apply(self) -> None:
        for c in self.hub.take_controls():
            if self.robots is not None and c.action in ("start", "pause", "stop"):
                self.robots("run" if c.action == "start" else "pause")
            if c.action == "start":
                self.mode = "running"
            elif c.action == "pause" and self.mode in ("running", "jog"):
                self.mode = "paused"
            elif c.action == "stop":
                self.mode = "stopped"
            elif c.action == "jog" and self.mode != "stopped":
                self.mode = "jog"
                self._jog = (float(c.args["x"]), float(c.args["y"]))
            elif c.action == "select":
                choice = c.args.get("choice")
                if choice in self.choices and choice != self.name:
                    self.name = choice
                    self.inner = self.choices[choice]()
                    self.hub.event(f"controller is now {choice}", "arena")
                elif choice not in self.choices:
                    self.hub.event(f"no controller called {choice!r}", "arena")

    def _cmd(self, state: ArenaState, x: float, y: float, intensity: float, radius: float,
             source: str = "", stale: bool = False) -> LightCommand:
        # A stale state marks every command, hold and jog included: the light never lights on one.
        self.seq += 1
        return LightCommand(stamp=float(state.stamp), seq=self.seq, x=float(x), y=float(y),
                            intensity=float(intensity), radius=float(radius), source=source,
                            stale=bool(stale or state.stale))

    def decide(self, state: ArenaState) -> LightCommand:
        self._apply()
        last = self._last
        if self.mode == "running":
            inner = self.inner.decide(state)
            cmd = self._cmd(state, inner.x, inner.y, inner.intensity, inner.radius, inner.source, inner.stale)
        elif self.mode == "jog" and self._jog is not None:
            cmd = self._cmd(state, *self._jog, self.intensity, self.radius)
        elif self.mode == "paused" and last is not None:
            cmd = self._cmd(state, last.x, last.y, last.intensity, last.radius)
        else:
            x, y = (last.x, last.y) if last is not None else (
                (state.light.x, state.light.y) if state.light is not None else (0.0, 0.0))
            cmd = self._cmd(state, x, y, 0.0, self.radius)
        self._last = cmd
        return cmd
