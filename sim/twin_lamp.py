"""The twin's side of a light node that drives the twin over zenoh.

A light node whose backend is ``twin`` publishes ``LightOutput`` (what the
light shows after the safety filter) on ``kbarena/<arena>/light/output`` every
tick. This link applies it to the twin's light (any object with
``set_light_target(x, y, intensity, radius)``) and, like a real lamp's command
timeout, darkens the light on its own when no fresh output arrives within
``timeout_s``: a killed or frozen node leaves the twin dark too.
"""
from __future__ import annotations

import threading
import time

import zenoh

from arena.codec import decode
from arena.errors import MessageError
from arena.messages import LightOutput
from arena.topics import Topics


class TwinLampLink:
    def __init__(self, session: zenoh.Session, sink, topics: Topics | None = None, timeout_s: float = 0.25,
                 max_age_s: float = 1.0):
        self.sink = sink
        self.max_age = float(max_age_s)
        self.timeout = float(timeout_s)
        self.topics = topics or Topics()
        self._lock = threading.Lock()
        self._last_seq: int | None = None
        self._last_at: float | None = None
        self._last: LightOutput | None = None
        self.dark = True
        self.bad = 0
        self._stop = threading.Event()
        self._sub = session.declare_subscriber(self.topics.light_output, self._on_sample)
        self._thread = threading.Thread(target=self._watch, name="twin-lamp-link", daemon=True)
        self._thread.start()

    def _on_sample(self, sample) -> None:
        try:
            out = decode(sample.payload.to_bytes(), expect=LightOutput)
        except MessageError:
            self.bad += 1
            return
        if abs(time.time() - out.stamp) > self.max_age:
            self.bad += 1
            return
        with self._lock:
            if self._last_seq is not None and out.seq <= self._last_seq:
                return  # a repeat or an old packet is not fresh
            self._last_seq, self._last_at, self._last = out.seq, time.monotonic(), out
            self.dark = out.intensity <= 0.0
            self.sink.set_light_target(out.x, out.y, out.intensity, out.radius)

    def _watch(self) -> None:
        while not self._stop.wait(0.005):
            with self._lock:
                if (not self.dark and self._last_at is not None
                        and time.monotonic() - self._last_at > self.timeout):
                    o = self._last
                    self.dark = True
                    # the node may restart counting from 1
                    self._last_seq = None
                    self.sink.set_light_target(o.x, o.y, 0.0, o.radius)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        try:
            self._sub.undeclare()
        except Exception:
            pass
