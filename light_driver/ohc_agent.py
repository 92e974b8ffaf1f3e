"""OHC commands from a thread of their own, for a loop that must not wait on
a broadcast (an OHC command holds the infrared broadcast for ``hold_s``).

    agent = OhcAgent(OverheadController.from_config(cfg), report=print)
    agent.submit("pause")         # returns at once; the newest command wins
    agent.close()

A command that fails (the OHC unplugged) is reported through ``report`` as
one line and dropped; the next command opens the port again. The arena keeps
running either way.
"""
from __future__ import annotations

import threading
from typing import Callable

from .ohc import COMMANDS, OhcError, OverheadController


class OhcAgent:
    def __init__(self, ohc: OverheadController, report: Callable[[str], None] | None = None):
        self.ohc = ohc
        self.report = report or (lambda line: None)
        self.sent: list[str] = []
        self.errors: list[str] = []
        self._pending: str | None = None
        self._cond = threading.Condition()
        self._closing = False
        self._busy = False
        self._thread = threading.Thread(target=self._run, name="ohc-agent", daemon=True)
        self._thread.start()

    def submit(self, name: str) -> None:
        """Queue an OHC command by name (``COMMANDS``); a newer one replaces a
        command not yet started."""
        if name not in COMMANDS:
            raise ValueError(f"unknown OHC command {name!r}; one of {', '.join(COMMANDS)}")
        with self._cond:
            self._pending = name
            self._cond.notify_all()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Until no command is queued or being sent (True), or ``timeout`` s."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending is None and not self._busy, timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closing)
                if self._pending is None:
                    return
                name, self._pending, self._busy = self._pending, None, True
            try:
                self.ohc.command(name)
                self.sent.append(name)
                self.report(f"robots: {name} sent through the OHC")
            except OhcError as e:
                self.errors.append(str(e))
                self.report(f"robots: {name} not sent: {e}")
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._thread.join(timeout=self.ohc.cfg.wake_hold_s + 5.0)
        self.ohc.close()
