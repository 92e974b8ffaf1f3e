"""Dead-man at the actuator end, for one command stream (one source).

A command is fresh only if its sequence number is above the last accepted one
and at most ``max_jump`` above it; a repeat (stuck counter), an older number (a
delayed or replayed packet) or a leap (a forged number meant to make every
later command look old) is not, and does not feed the watchdog. Without a
fresh command for ``timeout_s`` the light must be safe. The clock is passed
in, so the logic is testable with a fake one.

A commanding process that restarts begins counting again from a low number. A
lower (or much higher) number is never taken while the watchdog still holds;
once it has fired, ``restart_confirm`` increasing commands in a row from the
new stream, each at most ``max_jump`` above the one before, re-arm it.
"""
from __future__ import annotations

FRESH, REPEAT, OLD, JUMP, RESTART_PENDING = "fresh", "repeat", "old", "jump", "restart-pending"


class Watchdog:
    def __init__(self, timeout_s: float, restart_confirm: int = 3, max_jump: int = 2**62,
                 confirm_first: bool = False):
        if timeout_s <= 0:
            raise ValueError(f"watchdog timeout must be > 0, got {timeout_s}")
        self.timeout = float(timeout_s)
        self.restart_confirm = max(1, int(restart_confirm))
        self.max_jump = max(1, int(max_jump))
        # A stream that takes the light over from another source proves itself first.
        self.confirm_first = bool(confirm_first)
        self.last_seq: int | None = None
        self.last_fresh: float | None = None
        self._cand_seq: int | None = None
        self._cand_count = 0
        self.counts = {FRESH: 0, REPEAT: 0, OLD: 0, JUMP: 0, RESTART_PENDING: 0}

    def holds(self, now: float) -> bool:
        """True while the last fresh command is younger than the timeout."""
        return self.last_fresh is not None and (now - self.last_fresh) < self.timeout

    def age(self, now: float) -> float | None:
        return None if self.last_fresh is None else max(0.0, now - self.last_fresh)

    def expire(self) -> None:
        """Forget the last fresh command: the next one must be fresh to re-arm."""
        self.last_fresh = None

    def _candidate(self, seq: int) -> str:
        if self._cand_seq is not None and self._cand_seq < seq <= self._cand_seq + self.max_jump:
            self._cand_count += 1
        else:
            self._cand_count = 1
        self._cand_seq = seq
        return FRESH if self._cand_count >= self.restart_confirm else RESTART_PENDING

    def offer(self, seq: int, now: float) -> str:
        seq = int(seq)
        if self.last_seq is None:
            verdict = self._candidate(seq) if self.confirm_first else FRESH
        elif seq == self.last_seq:
            verdict = REPEAT
        elif self.last_seq < seq <= self.last_seq + self.max_jump:
            verdict = FRESH
        elif self.holds(now):
            verdict = OLD if seq < self.last_seq else JUMP
        else:
            verdict = self._candidate(seq)
        if verdict == FRESH:
            self.last_seq = seq
            self.last_fresh = now
            self._cand_seq = None
            self._cand_count = 0
        self.counts[verdict] += 1
        return verdict
