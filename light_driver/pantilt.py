"""Table target -> lamp angles for the moving-head backends, on a consistent
branch and within the lamp's angular speed limit.

A 540-degree pan reaches most table points on two or three pan angles (and a
second tilt branch through the zenith side); picking the candidate nearest the
current angles keeps the lamp from swinging a full turn when the target
crosses the pan seam.
"""
from __future__ import annotations

import numpy as np

from arena.models import LampModel

from .safety import AxisLimiter


class PanTiltAim:
    def __init__(self, lamp: LampModel, rate_deg_s: float, park: tuple[float, float] | None = None):
        self.lamp = lamp
        self.limiter = AxisLimiter(rate_deg_s)
        self.park = park

    def candidates(self, x: float, y: float) -> np.ndarray:
        pan, tilt = self.lamp.aim(np.array([[x, y]]))
        pan, tilt = float(pan[0]), float(tilt[0])
        # other side: pan by half a turn (in fixture degrees) and tilt mirrored about the offset
        half = 180.0 / self.lamp.pan_scale
        tilt_m = 2 * self.lamp.tilt_offset_deg - tilt
        c = []
        for k in (-2, -1, 0, 1, 2):
            c.append((pan + k * 2 * half, tilt))
            c.append((pan + half + k * 2 * half, tilt_m))
        c = np.array(c)
        ok = np.asarray(self.lamp.in_range(c[:, 0], c[:, 1]))
        return c[ok] if ok.any() else c[:1]

    def choose(self, x: float, y: float) -> tuple[float, float]:
        c = self.candidates(x, y)
        if self.limiter.pan is None:
            # from rest: prefer the tilt branch aim() returns, nearest the pan centre
            mid = self.lamp.pan_range_deg / 2
            return tuple(c[np.argmin(np.abs(c[:, 0] - mid) + 1e6 * (c[:, 1] < self.lamp.tilt_offset_deg))])
        cost = np.maximum(np.abs(c[:, 0] - self.limiter.pan), np.abs(c[:, 1] - self.limiter.tilt))
        return tuple(c[int(np.argmin(cost))])

    def step(self, x: float, y: float, now: float) -> tuple[float, float]:
        pan, tilt = self.choose(x, y)
        return self.limiter.step(pan, tilt, now)

    def step_park(self, now: float) -> tuple[float, float] | None:
        """Angles while safe: towards the park position if there is one, else held."""
        if self.park is not None:
            return self.limiter.step(self.park[0], self.park[1], now)
        if self.limiter.pan is None:
            return None
        return self.limiter.pan, self.limiter.tilt
