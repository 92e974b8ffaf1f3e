"""Light drivers: one ``LightDriver`` interface, four backends (projector, DMX,
CAN, twin) selected by name from ``[light_driver]`` and imported only when
named, and ``SafeLight`` -- the
safety filter, dead-man watchdog and e-stop latch in front of every one.

    cfg = light_driver_config(load_config("arena.toml"))
    light = open_light(cfg)            # SafeLight around the configured backend
    light.command(LightCommand(...))   # verdict: fresh / repeat / old / ...
    light.tick()                       # call at a steady rate
    light.status()                     # LightStatus
    light.shutdown()                   # safe first, then release
"""
from __future__ import annotations

import time

from arena.light_config import LightDriverConfig

from .base import LightDriver, LightOutput, backend_factory, backend_names, register_backend
from .guard import SafeLight
from .safety import SafetyFilter, UnsafeCommand
from .watchdog import Watchdog

__all__ = ["LightDriver", "LightOutput", "SafeLight", "SafetyFilter", "UnsafeCommand", "Watchdog",
           "backend_names", "open_driver", "open_light", "register_backend"]


def open_driver(cfg: LightDriverConfig, backend: str | None = None, **kw) -> LightDriver:
    """The backend named in the config (or ``backend``). Keyword arguments hand
    in what composition code owns: ``sink`` (twin), ``lamp`` (LampModel),
    ``projector_map``, ``opener`` (serial), ``bus_factory`` (CAN), ``headless``."""
    name = backend or cfg.backend
    return backend_factory(name, cfg.file)(cfg, **kw)


def open_light(cfg: LightDriverConfig, backend: str | None = None, *, clock=time.monotonic,
               stamp_clock=time.time, **kw) -> SafeLight:
    return SafeLight(open_driver(cfg, backend, **kw), cfg.safety, cfg.watchdog, clock=clock, stamp_clock=stamp_clock,
                     commands=cfg.commands)
