"""Twin backend: moves the digital twin's light.

The twin lives in sim/, which this package may not import; composition code
hands in any object with ``set_light_target(x, y, intensity, radius)``.
"""
from __future__ import annotations

from .base import LightDriver, LightOutput, register_backend


class TwinDriver(LightDriver):
    name = "twin"

    def __init__(self, sink):
        if not callable(getattr(sink, "set_light_target", None)):
            raise TypeError(f"the twin backend needs an object with set_light_target(x, y, intensity, radius), got {type(sink).__name__}")
        self.sink = sink
        self._last: LightOutput | None = None
        self._shown: tuple | None = None

    def _show(self, x, y, intensity, radius):
        key = (x, y, intensity, radius)
        if key != self._shown:
            self.sink.set_light_target(x, y, intensity, radius)
            self._shown = key

    def apply(self, out: LightOutput, now: float) -> None:
        self._last = out
        self._show(out.x, out.y, out.intensity, out.radius)

    def go_safe(self, now: float) -> None:
        try:
            if self._last is not None:
                self._show(self._last.x, self._last.y, 0.0, self._last.radius)
            elif self._shown is None:
                self._show(0.0, 0.0, 0.0, 0.0)
        except Exception:
            # go_safe must never raise; a broken sink is reported by the next apply
            pass


@register_backend("twin")
def _make(cfg, *, sink=None, **_):
    if sink is None:
        raise TypeError("backend 'twin' needs a sink with set_light_target(...) passed in by the composing code")
    return TwinDriver(sink)
