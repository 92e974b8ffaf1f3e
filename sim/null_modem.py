"""Two pseudo-terminals wired back to back, like a null-modem cable.

Each end has a device path a program opens with pyserial; bytes written to
one end are read from the other. The light bench runs a CAN lamp emulator and
a light node in different processes over python-can's ``serial`` interface
this way, with no CAN hardware and no network.
"""
from __future__ import annotations

import os
import select
import threading
import tty


class NullModem:
    def __init__(self):
        self._fds = []
        self.paths = []
        for _ in range(2):
            m, s = os.openpty()
            tty.setraw(m)
            tty.setraw(s)
            os.set_blocking(m, False)
            self._fds.append((m, s))
            self.paths.append(os.ttyname(s))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="null-modem", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        (a, _), (b, _) = self._fds
        peer = {a: b, b: a}
        while not self._stop.is_set():
            try:
                r, _, _ = select.select([a, b], [], [], 0.05)
            except (OSError, ValueError):
                return
            for fd in r:
                try:
                    data = os.read(fd, 65536)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:  # the far end is not open (yet): nothing to carry
                    continue
                if data:
                    try:
                        os.write(peer[fd], data)
                    except OSError:
                        pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        for m, s in self._fds:
            for fd in (m, s):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
