"""``SafeLight``: safety filter + dead-man watchdog + e-stop latch in front of one backend.

This is the light's step function. The owning loop (the light node, or a test)
feeds it commands and e-stops and calls ``tick`` at a steady rate; it decides
each tick whether the backend shows the filtered target or the safe state, and
reports a ``LightStatus``. Time comes in as an argument (or from the injected
clock), so tests drive it with a fake clock.
"""
from __future__ import annotations

import collections
import logging
import math
import numbers
import threading
import time
from typing import Callable

from arena.light_config import CommandsConfig, SafetyConfig, WatchdogConfig
from arena.messages import EStop, LightCommand, LightStatus

from .base import LINK_UP, LightDriver, LightOutput
from .safety import SafetyFilter, UnsafeCommand
from .watchdog import FRESH, JUMP, OLD, Watchdog

log = logging.getLogger("kbarena.light")

ARMED, SAFE, FAULT, ESTOP = "armed", "safe", "fault", "estop"
REJECTED = "rejected"


MAX_SOURCES = 32
UNKNOWN_SOURCE, STALE_STAMP, BUSY, CONFLICT = "unknown-source", "stale-stamp", "busy", "conflict"
ACCEPTED, REFUSED = "accepted", "refused"


class SafeLight:
    """The light's step function: commands and e-stops in, a safe output and a status out.

    Parameters
    ----------
    driver : LightDriver
        The backend; told only what the filter has made safe.
    safety, watchdog : SafetyConfig, WatchdogConfig
        Limits and the dead-man timeout.
    commands : CommandsConfig, optional
        Freshness window, sequence jump bound, allowed sources and operators,
        conflict limit and the stale-state timeout.
    clock : callable
        Monotonic seconds for the dead-man and the filter.
    stamp_clock : callable, optional
        The clock command stamps are judged by (the sender's and the receiver's
        wall clock; the twin's time in the demo). Defaults to ``clock``.
    """

    def __init__(self, driver: LightDriver, safety: SafetyConfig, watchdog: WatchdogConfig,
                 clock: Callable[[], float] = time.monotonic, stamp_clock: Callable[[], float] | None = None,
                 commands: CommandsConfig | None = None):
        self.driver = driver
        self.filter = SafetyFilter(safety)
        self.cfg_watchdog = watchdog
        self.cfg = commands or CommandsConfig()
        self.clock = clock
        self.stamp_clock = stamp_clock or clock
        self._lock = threading.RLock()
        self._streams: dict[str, Watchdog] = {}
        self._owner: str | None = None
        self.watchdog = self._stream("")
        self._estop_source: str | None = None
        self._estop_seq: dict[str, int] = {}
        self._status_seq = 0
        self._last_verdict = ""
        self._rejected = 0
        self._last_reject = ""
        self.counts: dict[str, int] = {}
        self._odd: collections.deque = collections.deque()
        self._conflict_until: float | None = None
        self._conflict_source = ""
        self._stale_since: float | None = None
        self._armed = False
        self._closed = False
        self.state = SAFE

    # -- command streams ------------------------------------------------------

    def _stream(self, source: str) -> Watchdog:
        w = self._streams.get(source)
        if w is None:
            if len(self._streams) >= MAX_SOURCES:
                # forget the source heard from longest ago (never the owner)
                victims = [k for k in self._streams if k != self._owner]
                oldest = min(victims, key=lambda k: self._streams[k].last_fresh or -math.inf)
                del self._streams[oldest]
            w = Watchdog(self.cfg_watchdog.timeout_ms / 1000.0, self.cfg_watchdog.restart_confirm,
                         self.cfg.max_seq_jump, confirm_first=self._owner is not None)
            self._streams[source] = w
        return w

    def _count(self, verdict: str) -> str:
        self.counts[verdict] = self.counts.get(verdict, 0) + 1
        self._last_verdict = verdict
        return verdict

    def _refuse(self, verdict: str, why: str) -> str:
        self._rejected += 1
        self._last_reject = why
        return self._count(verdict)

    def stamp_ok(self, stamp: float) -> str | None:
        """Why ``stamp`` is outside the freshness window of the receiver's clock, or None."""
        t = float(self.stamp_clock())
        age = t - stamp
        if age > self.cfg.max_age_ms / 1000.0:
            return f"stamp {age:.3g} s old (window {self.cfg.max_age_ms:g} ms)"
        if -age > self.cfg.max_lead_ms / 1000.0:
            return f"stamp {-age:.3g} s ahead of this clock (allowed {self.cfg.max_lead_ms:g} ms)"
        return None

    def _note_odd(self, source: str, now: float) -> None:
        """Older or leaping numbers from the source that holds the light: two publishers under one name."""
        q = self._odd
        q.append(now)
        while q and now - q[0] > 1.0:
            q.popleft()
        if len(q) >= self.cfg.conflict_limit:
            q.clear()
            self._conflict_until = now + self.cfg_watchdog.timeout_ms / 1000.0
            self._conflict_source = source
            log.warning("conflicting command streams under the name %r: light dark", source)

    # -- inputs ---------------------------------------------------------------

    def command(self, cmd: LightCommand, now: float | None = None) -> str:
        """Offer one command.

        Returns
        -------
        str
            The verdict: fresh, repeat, old, jump, restart-pending, busy (another
            source holds the light), conflict, rejected (bad values),
            stale-stamp or unknown-source.
        """
        with self._lock:
            now = self.clock() if now is None else now
            vals = (cmd.x, cmd.y, cmd.intensity, cmd.radius)
            source = getattr(cmd, "source", "") or ""
            try:
                if not isinstance(cmd.seq, numbers.Integral) or isinstance(cmd.seq, bool) or cmd.seq < 0:
                    raise UnsafeCommand(f"sequence number must be a whole number >= 0, got {cmd.seq!r}")
                # validated before the watchdog sees the number, so a bad command cannot feed it
                _check_finite(vals + (cmd.stamp,))
            except UnsafeCommand as e:
                return self._refuse(REJECTED, str(e))
            if self.cfg.sources and source not in self.cfg.sources:
                return self._refuse(UNKNOWN_SOURCE, f"source {source[:40]!r} may not command the light")
            why = self.stamp_ok(float(cmd.stamp))
            if why is not None:
                return self._refuse(STALE_STAMP, why)
            owner = self._owner
            if owner is not None and owner != source and self._streams[owner].holds(now):
                return self._refuse(BUSY, f"source {source[:40]!r} while {owner!r} holds the light")
            stream = self._stream(source)
            verdict = stream.offer(cmd.seq, now)
            if verdict in (OLD, JUMP):
                self._note_odd(source, now)
            if self._conflict(now):
                return self._count(CONFLICT)
            self._count(verdict)
            if verdict == FRESH:
                self._owner = source
                self.watchdog = stream
                stale = bool(getattr(cmd, "stale", False))
                if not stale:
                    self._stale_since = None
                elif self._stale_since is None:
                    self._stale_since = now
                if self._estop_source is None:
                    # a command decided on a stale state never lights
                    self.filter.set_target(cmd.x, cmd.y, 0.0 if stale else cmd.intensity, cmd.radius)
                self._step(now)
            return verdict

    def estop(self, engaged: bool, source: str = "", now: float | None = None) -> None:
        """Engage latches the light safe; only an explicit reset (engaged=False) unlatches it,
        and then a fresh command is still needed before the light comes back.

        This is the in-process call (trusted code); messages go through ``on_estop``."""
        with self._lock:
            now = self.clock() if now is None else now
            if engaged:
                if self._estop_source is None:
                    log.warning("e-stop engaged by %s", source or "unknown")
                self._estop_source = source or "unknown"
            elif self._estop_source is not None:
                log.warning("e-stop reset by %s (engaged by %s)", source or "unknown", self._estop_source)
                self._estop_source = None
                for w in self._streams.values():
                    w.expire()
            self._step(now)

    def on_estop(self, msg: EStop, now: float | None = None) -> str:
        """An e-stop message. Engaging is always taken (it only makes the light
        safer); a reset only with a fresh stamp, an operator's name (one of
        ``commands.operators`` when set) and a sequence number above that
        operator's last. Every reset, taken or not, is logged.

        Returns
        -------
        str
            ``accepted`` or ``refused``.
        """
        with self._lock:
            source = msg.source or ""
            last = self._estop_seq.get(source)
            if msg.engaged:
                if last is None or msg.seq > last:
                    self._estop_seq[source] = msg.seq
                self.estop(True, source, now)
                return ACCEPTED
            why = None
            if not source:
                why = "no operator named"
            elif self.cfg.operators and source not in self.cfg.operators:
                why = f"{source[:40]!r} is not an operator"
            elif not (isinstance(msg.stamp, numbers.Real) and math.isfinite(msg.stamp)):
                why = "stamp not finite"
            else:
                why = self.stamp_ok(float(msg.stamp))
                if why is None and last is not None and msg.seq <= last:
                    why = f"seq {msg.seq} not above {last} (a replay)"
            if why is not None:
                log.warning("e-stop reset from %r refused: %s", source[:40], why)
                self._count("reset-refused")
                return REFUSED
            self._estop_seq[source] = msg.seq
            self.estop(False, source, now)
            return ACCEPTED

    # -- the step ---------------------------------------------------------------

    def tick(self, now: float | None = None) -> str:
        with self._lock:
            now = self.clock() if now is None else now
            self._step(now)
            self.driver.poll(now)
            return self.state

    def _stale_too_long(self, now: float) -> bool:
        return self._stale_since is not None and now - self._stale_since >= self.cfg.stale_timeout_ms / 1000.0

    def _conflict(self, now: float) -> bool:
        if self._conflict_until is not None and now >= self._conflict_until:
            self._conflict_until = None
        return self._conflict_until is not None

    def _live(self, now: float) -> bool:
        return self.watchdog.holds(now) and not self._stale_too_long(now)

    def _step(self, now: float) -> None:
        if self._closed:
            return
        fresh = self._live(now)
        out = None
        if self._estop_source is None and fresh and not self._conflict(now):
            out = self.filter.step(now)
        if out is None:
            self.filter.dark(now)
            self._armed = False
            self.driver.go_safe(now)
        else:
            self._armed = True
            self.driver.apply(LightOutput(out.x, out.y, out.intensity, out.radius), now)
        self.state = self._state(fresh, now)

    def _state(self, fresh: bool, now: float | None = None) -> str:
        if self._estop_source is not None:
            return ESTOP
        if self.driver.link != LINK_UP or self.driver.fault or (now is not None and self._conflict(now)):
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
                state=self._state(self._live(now), now),
                target_x=None if t is None else float(t[0]),
                target_y=None if t is None else float(t[1]),
                clamped=bool(self.filter.clamped),
                command_age=None if age is None else float(age),
                link=self.driver.link,
                backend=self.driver.name,
                detail=self._detail(now)[:4000],
            )

    def _detail(self, now: float) -> str:
        parts = []
        if self._estop_source is not None:
            parts.append(f"e-stop engaged by {self._estop_source}; needs an explicit reset")
        elif self._conflict(now):
            parts.append(f"conflicting command streams under the name {self._conflict_source!r}: dark")
        elif self._stale_too_long(now):
            parts.append(f"commands on a stale state for {now - self._stale_since:.3f} s: safe")
        elif not self.watchdog.holds(now):
            age = self.watchdog.age(now)
            parts.append("waiting for a first command" if age is None and self.watchdog.last_seq is None
                         else "no fresh command" + ("" if age is None else f" for {age:.3f} s"))
        elif self._stale_since is not None:
            parts.append("state stale: dark")
        if self.driver.fault:
            parts.append(f"lamp fault: {self.driver.fault}")
        if self.driver.detail:
            parts.append(self.driver.detail)
        if self._last_verdict and self._last_verdict not in (FRESH,):
            parts.append(f"last command {self._last_verdict}")
        if self._rejected:
            parts.append(f"{self._rejected} refused (last: {self._last_reject})")
        return "; ".join(parts)

    @property
    def owner(self) -> str | None:
        """The source whose commands drive the light now (None before the first)."""
        return self._owner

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
