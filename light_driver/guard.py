"""``SafeLight``: safety filter + dead-man watchdog + e-stop latch in front of one backend.

This is the light's step function. The owning loop (the light node, or a test)
feeds it commands and e-stops and calls ``tick`` at a steady rate; it decides
each tick whether the backend shows the filtered target or the safe state, and
reports a ``LightStatus``. Time comes in as an argument (or from the injected
clock), so tests drive it with a fake clock.
"""
from __future__ import annotations

import math
import numbers
import threading
import time
from typing import Callable

from arena.light_config import SafetyConfig, WatchdogConfig
from arena.messages import EStop, LightCommand, LightStatus

from .base import LINK_UP, LightDriver, LightOutput
from .safety import SafetyFilter, UnsafeCommand
from .watchdog import FRESH, Watchdog

ARMED, SAFE, FAULT, ESTOP = "armed", "safe", "fault", "estop"
REJECTED = "rejected"


class SafeLight:
    def __init__(self, driver: LightDriver, safety: SafetyConfig, watchdog: WatchdogConfig,
                 clock: Callable[[], float] = time.monotonic, stamp_clock: Callable[[], float] | None = None):
        self.driver = driver
        self.filter = SafetyFilter(safety)
        self.watchdog = Watchdog(watchdog.timeout_ms / 1000.0, watchdog.restart_confirm)
        self.clock = clock
        self.stamp_clock = stamp_clock or clock
        self._lock = threading.RLock()
        self._estop_source: str | None = None
        self._status_seq = 0
        self._last_verdict = ""
        self._rejected = 0
        self._last_reject = ""
        self._armed = False
        self._closed = False
        self.state = SAFE

    # -- inputs ---------------------------------------------------------------

    def command(self, cmd: LightCommand, now: float | None = None) -> str:
        """Offer one command; returns the verdict (fresh, repeat, old, restart-pending, rejected)."""
        with self._lock:
            now = self.clock() if now is None else now
            vals = (cmd.x, cmd.y, cmd.intensity, cmd.radius)
            try:
                if not isinstance(cmd.seq, numbers.Integral) or isinstance(cmd.seq, bool) or cmd.seq < 0:
                    raise UnsafeCommand(f"sequence number must be a whole number >= 0, got {cmd.seq!r}")
                # validated before the watchdog sees the number, so a bad command cannot feed it
                _check_finite(vals)
            except UnsafeCommand as e:
                self._rejected += 1
                self._last_reject = str(e)
                self._last_verdict = REJECTED
                return REJECTED
            verdict = self.watchdog.offer(cmd.seq, now)
            self._last_verdict = verdict
            if verdict == FRESH and self._estop_source is None:
                self.filter.set_target(*vals)
            if verdict == FRESH:
                self._step(now)
            return verdict

    def estop(self, engaged: bool, source: str = "", now: float | None = None) -> None:
        """Engage latches the light safe; only an explicit reset (engaged=False) unlatches it,
        and then a fresh command is still needed before the light comes back."""
        with self._lock:
            now = self.clock() if now is None else now
            if engaged:
                self._estop_source = source or "unknown"
            elif self._estop_source is not None:
                self._estop_source = None
                self.watchdog.expire()
            self._step(now)

    def on_estop(self, msg: EStop, now: float | None = None) -> None:
        self.estop(msg.engaged, msg.source, now)

    # -- the step ---------------------------------------------------------------

    def tick(self, now: float | None = None) -> str:
        with self._lock:
            now = self.clock() if now is None else now
            self._step(now)
            self.driver.poll(now)
            return self.state

    def _step(self, now: float) -> None:
        if self._closed:
            return
        fresh = self.watchdog.holds(now)
        out = None
        if self._estop_source is None and fresh:
            out = self.filter.step(now)
        if out is None:
            self.filter.dark(now)
            self._armed = False
            self.driver.go_safe(now)
        else:
            self._armed = True
            self.driver.apply(LightOutput(out.x, out.y, out.intensity, out.radius), now)
        self.state = self._state(fresh)

    def _state(self, fresh: bool) -> str:
        if self._estop_source is not None:
            return ESTOP
        if self.driver.link != LINK_UP or self.driver.fault:
            return FAULT
        return ARMED if self._armed and fresh and not self._closed else SAFE

    # -- outputs ----------------------------------------------------------------

    def status(self, now: float | None = None) -> LightStatus:
        with self._lock:
            now = self.clock() if now is None else now
            self._status_seq += 1
            t = self.filter.target
            age = self.watchdog.age(now)
            return LightStatus(
                stamp=float(self.stamp_clock()),
                seq=self._status_seq,
                state=self._state(self.watchdog.holds(now)),
                target_x=None if t is None else float(t[0]),
                target_y=None if t is None else float(t[1]),
                clamped=bool(self.filter.clamped),
                command_age=None if age is None else float(age),
                link=self.driver.link,
                backend=self.driver.name,
                detail=self._detail(now),
            )

    def _detail(self, now: float) -> str:
        parts = []
        if self._estop_source is not None:
            parts.append(f"e-stop engaged by {self._estop_source}; needs an explicit reset")
        elif not self.watchdog.holds(now):
            age = self.watchdog.age(now)
            parts.append("waiting for a first command" if age is None and self.watchdog.last_seq is None
                         else "no fresh command" + ("" if age is None else f" for {age:.3f} s"))
        if self.driver.fault:
            parts.append(f"lamp fault: {self.driver.fault}")
        if self.driver.detail:
            parts.append(self.driver.detail)
        if self._last_verdict and self._last_verdict not in (FRESH,):
            parts.append(f"last command {self._last_verdict}")
        if self._rejected:
            parts.append(f"{self._rejected} rejected ({self._last_reject})")
        return "; ".join(parts)

    @property
    def output(self) -> LightOutput | None:
        f = self.filter
        if f.pos is None:
            return None
        return LightOutput(float(f.pos[0]), float(f.pos[1]), float(f.intensity), float(f.radius))

    def shutdown(self) -> None:
        """Safe first, then release the hardware. Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            try:
                self.filter.dark(self.clock())
                self.driver.go_safe(self.clock())
            finally:
                self._closed = True
                self._armed = False
                self.state = self._state(False)
                self.driver.close()


def _check_finite(vals) -> None:
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise UnsafeCommand(f"non-finite or non-numeric value {v!r} in command")
