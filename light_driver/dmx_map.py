"""A moving head's channels in a DMX universe: angles, dimmer and shutter to slot bytes.

Pan and tilt are always written as 16-bit values, coarse (MSB) and fine (LSB)
together: an 8-bit pan step is about 2 degrees, several centimetres on the table.
"""
from __future__ import annotations

import numpy as np

from arena.errors import ConfigError
from arena.light_config import FIXTURE_ROLES, FixtureConfig


class ChannelMap:
    def __init__(self, fixture: FixtureConfig, slots: int, pan_range_deg: float = 540.0,
                 tilt_range_deg: float = 270.0, file: str | None = None):
        for role in fixture.channels:
            if role not in FIXTURE_ROLES:
                raise ConfigError(file, f"light_driver.dmx.fixture.{role}",
                                  f"unknown channel role; known roles: {', '.join(FIXTURE_ROLES)}")
        for role in ("pan", "tilt", "dimmer"):
            if role not in fixture.channels:
                raise ConfigError(file, f"light_driver.dmx.fixture.{role}", "a pan-tilt fixture needs this channel")
        self.fixture = fixture
        self.slots = int(slots)
        self.pan_range = float(pan_range_deg)
        self.tilt_range = float(tilt_range_deg)
        # 0-based slot index of each role, None where the fixture lacks it
        self.slot = {r: (fixture.address + c - 2 if c else None) for r, c in fixture.channels.items()}
        for r, s in self.slot.items():
            if s is not None and not 0 <= s < self.slots:
                raise ConfigError(file, f"light_driver.dmx.fixture.{r}",
                                  f"lands on slot {s + 1}, outside the {self.slots}-slot universe")
        self._base = np.zeros(self.slots, dtype=np.uint8)
        for ch, v in fixture.fixed.items():
            self._base[fixture.address + ch - 2] = v
        if "speed" in self.slot:
            self._base[self.slot["speed"]] = fixture.speed_value

    def word(self, deg: float, full_range: float, invert: bool) -> int:
        f = min(max(float(deg) / full_range, 0.0), 1.0)
        if invert:
            f = 1.0 - f
        return int(round(f * 65535))

    def universe(self, pan_deg: float, tilt_deg: float, dimmer: float, shutter_open: bool) -> np.ndarray:
        u = self._base.copy()
        for role, deg, rng, inv in (("pan", pan_deg, self.pan_range, self.fixture.pan_invert),
                                    ("tilt", tilt_deg, self.tilt_range, self.fixture.tilt_invert)):
            w = self.word(deg, rng, inv)
            u[self.slot[role]] = w >> 8
            fine = self.slot.get(f"{role}_fine")
            if fine is not None:
                u[fine] = w & 0xFF
        u[self.slot["dimmer"]] = int(round(min(max(dimmer, 0.0), 1.0) * 255))
        if "shutter" in self.slot:
            u[self.slot["shutter"]] = self.fixture.shutter_open if shutter_open else self.fixture.shutter_closed
        return u

    def darken(self, u: np.ndarray) -> np.ndarray:
        """The same universe with the dimmer at 0 and the shutter closed: dark, the head where it is."""
        d = np.array(u, dtype=np.uint8, copy=True)
        d[self.slot["dimmer"]] = 0
        if "shutter" in self.slot:
            d[self.slot["shutter"]] = self.fixture.shutter_closed
        return d

    def decode(self, u) -> dict:
        """Slot bytes -> pan/tilt degrees, dimmer and shutter: what a fixture would read."""
        u = np.frombuffer(u, np.uint8) if isinstance(u, (bytes, bytearray)) else np.asarray(u, np.uint8)
        out = {}
        for role, rng, inv in (("pan", self.pan_range, self.fixture.pan_invert),
                               ("tilt", self.tilt_range, self.fixture.tilt_invert)):
            w = int(u[self.slot[role]]) << 8
            fine = self.slot.get(f"{role}_fine")
            if fine is not None:
                w |= int(u[fine])
            f = w / 65535.0
            out[role] = (1.0 - f if inv else f) * rng
        out["dimmer"] = int(u[self.slot["dimmer"]]) / 255.0
        out["shutter_open"] = ("shutter" not in self.slot
                               or int(u[self.slot["shutter"]]) != self.fixture.shutter_closed)
        return out
