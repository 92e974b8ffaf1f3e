"""What every emulated pan-tilt lamp shares, whatever wire it listens on: the
head's state, pan/tilt slewing at capped rates, the spot it throws on the
table through a LampModel, and waiting for a state in tests."""
from __future__ import annotations

import copy
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from arena.models import LampModel


@dataclass
class HeadState:
    pan: float
    tilt: float
    dimmer: float
    shutter_open: bool
    target_pan: float
    target_tilt: float
    faults: set = field(default_factory=set)

    @property
    def lit(self) -> bool:
        return self.dimmer > 0.0 and self.shutter_open


class MovingHead:
    """Base of the emulators. Subclasses decode their wire into ``self._st``
    (under ``self._lock``), call ``_advance`` on their own clock, notify
    ``self._changed`` and run their thread until ``self._stop`` is set."""

    def __init__(self, lamp: LampModel, pan_rate_deg_s: float, tilt_rate_deg_s: float, beam_half_angle_deg: float,
                 sink=None):
        self.lamp = lamp
        self.pan_rate = pan_rate_deg_s
        self.tilt_rate = tilt_rate_deg_s
        self.beam_half_angle = np.radians(beam_half_angle_deg)
        self.sink = sink
        mid_pan, mid_tilt = lamp.pan_range_deg / 2, lamp.tilt_offset_deg
        self._st = HeadState(mid_pan, mid_tilt, 0.0, False, mid_pan, mid_tilt)
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._t = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # perf_counter of the moment the head went on / off (for the light bench)
        self.lit_at: float | None = None
        self.dark_at: float | None = None
        self._was_lit = False

    def _advance(self, now: float) -> None:
        dt = max(0.0, now - self._t)
        self._t = now
        st = self._st
        st.pan += float(np.clip(st.target_pan - st.pan, -self.pan_rate * dt, self.pan_rate * dt))
        st.tilt += float(np.clip(st.target_tilt - st.tilt, -self.tilt_rate * dt, self.tilt_rate * dt))

    def state(self) -> HeadState:
        with self._lock:
            self._advance(time.monotonic())
            return copy.deepcopy(self._st)

    def spot(self) -> tuple[float, float, float, float]:
        """(x, y, intensity, radius) of the light on the table; intensity 0 when dark."""
        s = self.state()
        xy = np.asarray(self.lamp.spot(s.pan, s.tilt), float).reshape(2)
        dist = float(np.linalg.norm(np.append(xy, 0.0) - self.lamp.position)) if np.all(np.isfinite(xy)) else 0.0
        return float(xy[0]), float(xy[1]), (s.dimmer if s.lit else 0.0), dist * float(np.tan(self.beam_half_angle))

    def _tell_sink(self) -> None:
        if self.sink is None:
            return
        x, y, i, r = self.spot()
        if np.isfinite(x) and np.isfinite(y):
            self.sink.set_light_target(x, y, i, r)

    def wait_for(self, predicate, timeout: float = 2.0) -> bool:
        """Block until ``predicate(state)`` holds after a decoded frame, or time out."""
        end = time.monotonic() + timeout
        with self._lock:
            while True:
                if predicate(self._st):
                    return True
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
