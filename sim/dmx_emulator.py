"""An emulated DMX moving head behind a pseudo-terminal.

The driver under test opens the pty's slave path with pyserial exactly as it
would open an Enttec widget; this side reads the master end, decodes the real
Enttec messages (or raw Open DMX frames), and moves a modelled lamp towards
the commanded pan/tilt at its axis speed limit. ``spot()`` says where the beam
lands through a ``LampModel``; an optional ``sink`` (the twin's
``set_light_target``) is told so on every change.

``link_path`` makes a stable symlink to the slave: ``vanish()`` closes the pty
and removes the link (the adapter was unplugged), ``restore()`` opens a new pty
and points the link at it (the same path returns).

The decoder here is written from the protocol description on purpose, not
shared with the driver, so the two check each other.
"""
from __future__ import annotations

import os
import select
import threading
import time
import tty


from arena.light_config import FixtureConfig
from arena.models import LampModel

from .moving_head import HeadState, MovingHead


FixtureState = HeadState


class DmxMovingHeadEmulator(MovingHead):
    def __init__(self, lamp: LampModel, fixture: FixtureConfig | None = None, *, protocol: str = "enttec",
                 slots: int = 512, link_path: str | None = None, pan_rate_deg_s: float = 360.0,
                 tilt_rate_deg_s: float = 270.0, beam_half_angle_deg: float = 4.0, sink=None):
        super().__init__(lamp, pan_rate_deg_s, tilt_rate_deg_s, beam_half_angle_deg, sink)
        self.fixture = fixture or FixtureConfig()
        self.protocol = protocol
        self.slots = slots
        self.link_path = link_path
        self.frames = 0
        self.params: bytes | None = None  # last label-4 payload
        self.bad_bytes = 0
        self.last_frame_time: float | None = None  # perf_counter of the last whole frame
        self.slots_seen: bytes | None = None
        self._master = self._slave = None
        self.slave_path: str | None = None
        self._buf = bytearray()
        self._open_pty()
        self._thread = threading.Thread(target=self._run, name="dmx-emulator", daemon=True)
        self._thread.start()

    # -- the port -------------------------------------------------------------------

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
        self.first_frame_at = None  # perf_counter of the first whole frame on this pty
        if self.link_path:
            tmp = f"{self.link_path}.tmp{os.getpid()}"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.slave_path, tmp)
            os.replace(tmp, self.link_path)

    def vanish(self) -> None:
        """The adapter disappears: pty closed, link removed; the driver's writes fail."""
        with self._lock:
            m, s = self._master, self._slave
            self._master = self._slave = None
            if self.link_path and os.path.lexists(self.link_path):
                os.unlink(self.link_path)
        for fd in (m, s):
            if fd is not None:
                os.close(fd)

    def restore(self) -> None:
        """The adapter returns on the same path (a new pty behind the same link)."""
        with self._lock:
            self._open_pty()

    # -- decoding ---------------------------------------------------------------

    def _word(self, u: bytes, role: str) -> float | None:
        ch = self.fixture.channels.get(role)
        if not ch:
            return None
        i = self.fixture.address + ch - 2
        w = u[i] << 8
        fine = self.fixture.channels.get(f"{role}_fine")
        if fine:
            w |= u[self.fixture.address + fine - 2]
        return w / 65535.0

    def _apply_slots(self, u: bytes, now: float) -> None:
        u = u + bytes(max(0, 512 - len(u)))
        self._advance(now)
        st = self._st
        pan = self._word(u, "pan")
        tilt = self._word(u, "tilt")
        if self.fixture.pan_invert:
            pan = 1.0 - pan
        if self.fixture.tilt_invert:
            tilt = 1.0 - tilt
        st.target_pan = pan * self.lamp.pan_range_deg
        st.target_tilt = tilt * self.lamp.tilt_range_deg
        st.dimmer = u[self.fixture.address + self.fixture.channels["dimmer"] - 2] / 255.0
        sh = self.fixture.channels.get("shutter")
        st.shutter_open = True if not sh else u[self.fixture.address + sh - 2] != self.fixture.shutter_closed
        self.frames += 1
        self.slots_seen = bytes(u[:self.slots])
        self.last_frame_time = time.perf_counter()
        if self.first_frame_at is None:
            self.first_frame_at = self.last_frame_time
        if st.lit != self._was_lit:
            self._was_lit = st.lit
            if st.lit:
                self.lit_at, self.dark_at = self.last_frame_time, None
            else:
                self.dark_at = self.last_frame_time

    def _decode(self, now: float) -> bool:
        got = False
        b = self._buf
        if self.protocol == "open":
            n = self.slots + 1
            while len(b) >= n:
                if b[0] != 0:  # resync on the start code
                    del b[:1]
                    self.bad_bytes += 1
                    continue
                self._apply_slots(bytes(b[1:n]), now)
                del b[:n]
                got = True
            return got
        while True:
            i = b.find(0x7E)
            if i < 0:
                self.bad_bytes += len(b)
                b.clear()
                return got
            if i:
                self.bad_bytes += i
                del b[:i]
            if len(b) < 4:
                return got
            n = b[2] | (b[3] << 8)
            if n > 600:
                del b[:1]
                self.bad_bytes += 1
                continue
            if len(b) < n + 5:
                return got
            if b[n + 4] != 0xE7:
                del b[:1]
                self.bad_bytes += 1
                continue
            label, payload = b[1], bytes(b[4:n + 4])
            del b[:n + 5]
            if label == 6 and payload and payload[0] == 0 and 24 <= len(payload) - 1 <= 512:
                self._apply_slots(payload[1:], now)
                got = True
            elif label == 4:
                self.params = payload
            else:
                self.bad_bytes += n + 5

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
            now = time.monotonic()
            if r:
                try:
                    data = os.read(m, 65536)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:
                    data = b""
                    time.sleep(0.002)
                with self._lock:
                    if m != self._master:
                        continue
                    self._buf.extend(data)
                    if self._decode(now):
                        self._changed.notify_all()
            with self._lock:
                self._advance(now)
            self._tell_sink()

    # -- the modelled lamp ----------------------------------------------------------

    def close(self) -> None:
        super().close()
        self.vanish()
