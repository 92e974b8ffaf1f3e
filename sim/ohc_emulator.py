"""An emulated Kilobot overhead controller (OHC) behind a pseudo-terminal.

The driver under test opens the pty's slave path with pyserial exactly as it
would open the OHC's USB serial port; this side reads the master end and
decodes KiloGUI's packets as the OHC does (132 bytes: 0x55, type, 129 payload
bytes, XOR checksum; a packet is taken where the header and a zero checksum
line up, so the decoder resynchronises after garbage). What a packet makes
the OHC do is recorded: which Kilobot message it is broadcasting (until the
next packet), its LED, the bootloader pages. An optional ``sink`` — the
twin's ``FirmwareModel.ohc`` — hears every message the OHC starts to
broadcast, ``sink(msg_type, data)``, and every page as
``sink(BOOTPGM_PAGE, bytes([page]) + page_bytes)``.

``link_path`` makes a stable symlink to the slave: ``vanish()`` closes the pty
and removes the link (the OHC was unplugged), ``restore()`` opens a new pty and
points the link at it (it is plugged back in).

The decoder here is written from the protocol description on purpose, not
shared with the driver, so the two check each other.
"""
from __future__ import annotations

import os
import select
import threading
import time
import tty
from dataclasses import dataclass

HEADER = 0x55
SIZE = 132
PAGE = 128
STOP, LEDTOGGLE, FORWARDMSG, FORWARDRAWMSG, BOOTPAGE = range(5)
BOOTPGM_PAGE, BOOTPGM_SIZE = 0x81, 0x82


@dataclass(frozen=True)
class Decoded:
    """One packet the OHC accepted."""
    time: float                 # time.monotonic() of its last byte
    ptype: int
    payload: bytes              # 129 bytes
    msg_type: int | None        # FORWARDMSG: the Kilobot message type
    data: bytes                 # FORWARDMSG: its 9 data bytes; BOOTPAGE: the 128 page bytes
    page: int | None            # BOOTPAGE: the page number


class OhcEmulator:
    def __init__(self, *, link_path: str | None = None, sink=None):
        self.link_path = link_path
        self.sink = sink
        self.packets: list[Decoded] = []
        self.bad_bytes = 0
        self.broadcasting: tuple[int, bytes] | None = None   # (type, data) being sent over IR
        self.led = False
        self.pages: dict[int, bytes] = {}
        self.page_total: int | None = None
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._buf = bytearray()
        self._master = self._slave = None
        self.slave_path: str | None = None
        self._open_pty()
        self._thread = threading.Thread(target=self._run, name="ohc-emulator", daemon=True)
        self._thread.start()

    # -- the port ---------------------------------------------------------------

    @property
    def path(self) -> str:
        return self.link_path or self.slave_path

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.slave_path = os.ttyname(slave)
        self._buf.clear()
        if self.link_path:
            tmp = f"{self.link_path}.tmp{os.getpid()}"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.slave_path, tmp)
            os.replace(tmp, self.link_path)

    def vanish(self) -> None:
        """The OHC is unplugged: pty closed, link removed; the driver's writes fail."""
        with self._lock:
            m, s = self._master, self._slave
            self._master = self._slave = None
            if self.link_path and os.path.lexists(self.link_path):
                os.unlink(self.link_path)
        for fd in (m, s):
            if fd is not None:
                os.close(fd)

    def restore(self) -> None:
        """Plugged back in on the same path (a new pty behind the same link)."""
        with self._lock:
            self._open_pty()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.vanish()

    # -- what the OHC did ---------------------------------------------------------

    def wait_for(self, count: int, timeout: float = 5.0) -> bool:
        """Until ``count`` packets have been decoded (True) or ``timeout`` s pass."""
        end = time.monotonic() + timeout
        with self._changed:
            while len(self.packets) < count:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
        return True

    def messages(self) -> list[int]:
        """The Kilobot message types of every FORWARDMSG, in order."""
        with self._lock:
            return [p.msg_type for p in self.packets if p.msg_type is not None]

    def image(self) -> bytes | None:
        """The program the pages make up, once the page count and every page have arrived."""
        with self._lock:
            if not self.page_total or any(p not in self.pages for p in range(self.page_total)):
                return None
            return b"".join(self.pages[p] for p in range(self.page_total))

    # -- decoding -------------------------------------------------------------------

    def _accept(self, raw: bytes, now: float) -> Decoded:
        ptype, payload = raw[1], bytes(raw[2:SIZE - 1])
        msg_type, data, page = None, b"", None
        if ptype == FORWARDMSG:
            msg_type, data = payload[9], payload[:9]
            self.broadcasting = (msg_type, data)
            if msg_type == BOOTPGM_SIZE:
                self.page_total = data[0]
        elif ptype == FORWARDRAWMSG:
            msg_type, data = payload[9], payload[:9]
            self.broadcasting = (msg_type, data)
        elif ptype == BOOTPAGE:
            page, data = payload[0], payload[1:1 + PAGE]
            self.pages[page] = data
            self.broadcasting = None        # a page goes out once
        elif ptype == LEDTOGGLE:
            self.led = not self.led
            self.broadcasting = None
        else:                               # STOP and anything else end a broadcast
            self.broadcasting = None
        return Decoded(now, ptype, payload, msg_type, data, page)

    def _decode(self, now: float) -> list[Decoded]:
        out = []
        b = self._buf
        while True:
            i = b.find(HEADER)
            if i < 0:
                self.bad_bytes += len(b)
                b.clear()
                return out
            if i:
                self.bad_bytes += i
                del b[:i]
            if len(b) < SIZE:
                return out
            c = 0
            for x in b[:SIZE]:
                c ^= x
            if c:
                del b[:1]
                self.bad_bytes += 1
                continue
            out.append(self._accept(bytes(b[:SIZE]), now))
            del b[:SIZE]

    def _tell(self, got: list[Decoded]) -> None:
        if self.sink is None:
            return
        for d in got:
            if d.ptype in (FORWARDMSG, FORWARDRAWMSG):
                self.sink(d.msg_type, d.data)
            elif d.ptype == BOOTPAGE:
                self.sink(BOOTPGM_PAGE, bytes((d.page,)) + d.data)

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                m = self._master
            if m is None:
                time.sleep(0.002)
                continue
            try:
                r, _, _ = select.select([m], [], [], 0.02)
            except (OSError, ValueError):
                continue
            if not r:
                continue
            try:
                data = os.read(m, 65536)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                time.sleep(0.002)
                continue
            now = time.monotonic()
            with self._changed:
                if m != self._master:
                    continue
                self._buf.extend(data)
                got = self._decode(now)
                self.packets.extend(got)
                if got:
                    self._changed.notify_all()
            self._tell(got)
