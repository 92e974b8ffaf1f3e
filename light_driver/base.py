"""The one interface every light backend implements, and the registry that
selects a backend by the name in the config (python-can's ``BusABC`` and
``can.Bus(interface=...)`` are the model).

A backend is told *what* to show (a spot at a table position, intensity,
radius) after the safety filter has made it safe; it is never told to do
anything riskier than that. ``go_safe`` must work in any state and never raise.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Callable, ClassVar

from arena.errors import ConfigError

LINK_UP, LINK_DOWN, LINK_RECONNECTING = "up", "down", "reconnecting"


@dataclass(frozen=True)
class LightOutput:
    x: float
    y: float
    intensity: float
    radius: float


class LightDriver(abc.ABC):
    name: ClassVar[str] = "?"

    @abc.abstractmethod
    def apply(self, out: LightOutput, now: float) -> None:
        """Show the (already safe) output."""

    @abc.abstractmethod
    def go_safe(self, now: float) -> None:
        """Dark (dimmer 0, shutter closed, black frame) or parked. Never raises."""

    @property
    def link(self) -> str:
        return LINK_UP

    @property
    def fault(self) -> str | None:
        """A hardware fault the lamp reports, or None."""
        return None

    @property
    def detail(self) -> str:
        return ""

    def poll(self, now: float) -> None:
        """Called every tick from the owning loop (window events, housekeeping)."""

    def guard_spec(self) -> dict | None:
        """How a separate guard process can black this output out when the owning
        process is killed or frozen (see ``outguard``), or None when the
        hardware has a dead-man of its own (a CAN lamp's command timeout)."""
        return None

    def guard_safe(self) -> bytes | None:
        """The guard's fallback output if it changed since the last call, else None."""
        return None

    def close(self) -> None:
        """Go safe, make sure the safe state reached the hardware, release it."""
        self.go_safe(0.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


_BACKENDS: dict[str, Callable[..., LightDriver]] = {}

# Backend name -> the module that registers it, imported only when the name is
# asked for: a lamp node on CAN never imports pygame, a projector node never cantools.
BACKEND_MODULES = {
    "projector": "light_driver.projector",
    "dmx": "light_driver.dmx",
    "can": "light_driver.can_lamp",
    "twin": "light_driver.twin",
}


def register_backend(name: str):
    def deco(factory):
        _BACKENDS[name] = factory
        return factory
    return deco


def backend_names() -> tuple[str, ...]:
    return tuple(sorted(set(_BACKENDS) | set(BACKEND_MODULES)))


def backend_factory(name: str, file: str | None = None) -> Callable[..., LightDriver]:
    if name not in _BACKENDS and name in BACKEND_MODULES:
        import importlib
        importlib.import_module(BACKEND_MODULES[name])
    try:
        return _BACKENDS[name]
    except KeyError:
        raise ConfigError(file, "light_driver.backend",
                          f"unknown light backend {name!r}; known backends: {', '.join(backend_names())}") from None
