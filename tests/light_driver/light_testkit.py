"""Shared helpers for the light_driver tests (imported by name: tests/ has no packages)."""
from __future__ import annotations


import numpy as np

from arena.config import config_from_dict
from arena.light_config import light_driver_config
from arena.models import LampModel

RECT = ((-0.6, -0.45), (0.6, -0.45), (0.6, 0.45), (-0.6, 0.45))


def make_config(light: dict | None = None, extra: dict | None = None, file="arena.toml"):
    data = {"table": {"width": 1.2, "height": 0.9}, "light_driver": light or {}}
    data.update(extra or {})
    return light_driver_config(config_from_dict(data, file))


def lamp_model() -> LampModel:
    # a moving head 2 m above the table centre, hanging straight down
    return LampModel(np.array([0.0, 0.0, 2.0]))


class FakeClock:
    def __init__(self, t=100.0):
        self.t = float(t)

    def __call__(self):
        return self.t

    def advance(self, dt):
        self.t += dt
        return self.t


class RecordingSink:
    """Anything with set_light_target: here a list of what the twin light was told."""

    def __init__(self):
        self.calls = []

    def set_light_target(self, x, y, intensity, radius):
        self.calls.append((x, y, intensity, radius))

    @property
    def last(self):
        return self.calls[-1] if self.calls else None


