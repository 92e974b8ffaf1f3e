"""Teardown on a deadline, for node processes.

Once a node has done what stopping must do (the light node: the light is
safe), what is left -- undeclaring zenoh entities, closing the session,
waiting for helper processes and threads -- can block on a loaded machine or
a wedged peer: a zenoh session close waits on its runtime, and every zenoh
subscriber with a Python callback owns a non-daemon thread that the
interpreter joins, without a timeout, on its way out. A node told to stop must
be gone within a known time, so each step runs in its own daemon thread
against one deadline, and what has not finished by then is logged and left
behind: the process exits without it.
"""
from __future__ import annotations

import faulthandler
import logging
import os
import sys
import threading
import time

log = logging.getLogger("kbarena.shutdown")

# From the stop that matters (the light safe) to the process gone.
SHUTDOWN_BUDGET_S = 2.5
# What the interpreter itself may take after every step and thread is done
# (atexit handlers, module teardown) before the fallback ends the process.
EXIT_GRACE_S = 2.0


class BoundedShutdown:
    """Teardown steps run concurrently against one deadline.

    Parameters
    ----------
    budget_s : float
        Seconds from :meth:`begin` within which every step, the leftover
        threads and the process exit (:meth:`exit`) must finish.
    clock : callable
        Monotonic seconds.
    """

    def __init__(self, budget_s: float = SHUTDOWN_BUDGET_S, clock=time.monotonic):
        self.budget_s = float(budget_s)
        self.clock = clock
        self.deadline: float | None = None
        self.abandoned: list[str] = []
        self.failed: list[str] = []
        self._running: list[tuple[str, threading.Thread]] = []

    def begin(self) -> None:
        """Start the clock (once; later calls keep the first deadline)."""
        if self.deadline is None:
            self.deadline = self.clock() + self.budget_s

    def remaining(self) -> float:
        """Seconds left before the deadline (0 once passed)."""
        self.begin()
        return max(0.0, self.deadline - self.clock())

    def start(self, name: str, fn, *args) -> None:
        """Run ``fn(*args)`` in a daemon thread; an exception is logged, never raised."""
        self.begin()

        def run():
            try:
                fn(*args)
            except Exception:
                self.failed.append(name)
                log.exception("shutdown step %r failed", name)
        t = threading.Thread(target=run, name=f"shutdown: {name}", daemon=True)
        t.start()
        self._running.append((name, t))

    def wait(self) -> list[str]:
        """Join the started steps until the deadline.

        Returns
        -------
        list of str
            The steps still running at the deadline (also kept in ``abandoned``).
        """
        left = []
        for name, t in self._running:
            t.join(self.remaining())
            if t.is_alive():
                left.append(name)
        self._running.clear()
        if left:
            log.warning("shutdown: abandoned after %g s: %s", self.budget_s, ", ".join(left))
            self.abandoned.extend(left)
        return left

    def run(self, name: str, fn, *args) -> bool:
        """One step on its own: start it and wait for it; True when it finished in time."""
        self.start(name, fn, *args)
        return not self.wait()

    def leftover_threads(self) -> list[str]:
        """Join this process's other non-daemon threads (zenoh callback threads
        among them) until the deadline; returns the names of those still alive."""
        me = threading.current_thread()
        left = []
        for t in threading.enumerate():
            if t is me or t.daemon or t is threading.main_thread():
                continue
            t.join(self.remaining())
            if t.is_alive():
                left.append(t.name)
        if left:
            log.warning("shutdown: %d thread(s) still running at the deadline, left behind: %s", len(left),
                        ", ".join(left))
            self.abandoned.extend(f"thread {n}" for n in left)
        return left

    def main(self, fn) -> int:
        """Run a node process's ``fn`` and end the process within the budget
        whichever way it ends: a node that fails still holds zenoh's
        callback threads, which the interpreter would wait for.

        Parameters
        ----------
        fn : callable
            The node's body, returning its exit status.

        Returns
        -------
        int
            ``fn``'s status; 2 after an ``ArenaError`` (printed as the CLI
            prints it), 1 after any other error (logged); see :meth:`exit`.
        """
        from arena.errors import ArenaError
        try:
            rc = int(fn() or 0)
        except ArenaError as e:
            print(f"kbarena: {e}", file=sys.stderr, flush=True)
            rc = 2
        except Exception:
            log.exception("node failed")
            rc = 1
        return self.exit(rc)

    def exit(self, rc: int) -> int:
        """End a node process within the budget.

        Joins the leftover threads until the deadline. When anything was
        abandoned the interpreter's own exit would wait for it, so the process
        ends at once with ``rc`` (logs and stdio flushed first). Otherwise it
        returns ``rc`` for a normal exit, with a fallback armed that ends the
        process ``EXIT_GRACE_S`` later should the interpreter's exit hang.

        Parameters
        ----------
        rc : int
            The process's exit status.

        Returns
        -------
        int
            ``rc``, when the normal exit may proceed.
        """
        self.leftover_threads()
        if self.abandoned:
            log.warning("shutdown: exiting without waiting for %s", ", ".join(self.abandoned))
            logging.shutdown()
            for f in (sys.stdout, sys.stderr):
                try:
                    f.flush()
                except Exception:
                    pass
            os._exit(rc)
        faulthandler.dump_traceback_later(self.remaining() + EXIT_GRACE_S, exit=True)
        return rc
