"""An emulated pan-tilt lamp on a python-can bus, speaking the lamp DBC.

It accepts LAMP_CMD frames whose CRC-8 matches and whose rolling counter
advances by 1..7 (anything else sets a fault flag and is ignored), moves its
axes towards the command at the axis speed limit, goes dark on its own when no
acceptable command arrives within ``timeout_s`` (like a CANopen heartbeat
consumer), and answers with LAMP_STATUS at ``status_hz`` and LAMP_HEARTBEAT at
``heartbeat_hz``. ``spot()`` gives the light on the table through a
``LampModel``; an optional ``sink`` (the twin's ``set_light_target``) follows it.

The checksum and counter rules are implemented here from the DBC's comments,
independently of the driver, so the two check each other.
"""
from __future__ import annotations

import threading
import time

import can
import cantools

from arena.models import LampModel

from .moving_head import HeadState, MovingHead

HB_OPERATIONAL = 5


def _crc8(data: bytes) -> int:
    c = 0xFF
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c ^ 0xFF


def _checksum(arb_id: int, data: bytes) -> int:
    return _crc8(bytes((arb_id & 0xFF, (arb_id >> 8) & 0xFF)) + bytes(data[:7]))


LampState = HeadState


class CanLampEmulator(MovingHead):
    def __init__(self, bus: can.BusABC, dbc_path: str, lamp: LampModel, *, node_id: int = 1,
                 pan_rate_deg_s: float = 360.0, tilt_rate_deg_s: float = 270.0, timeout_s: float = 0.5,
                 status_hz: float = 20.0, heartbeat_hz: float = 10.0, beam_half_angle_deg: float = 4.0, sink=None):
        super().__init__(lamp, pan_rate_deg_s, tilt_rate_deg_s, beam_half_angle_deg, sink)
        self.bus = bus
        self.db = cantools.database.load_file(str(dbc_path))
        self.cmd_msg = self.db.get_message_by_name("LAMP_CMD")
        self.status_msg = self.db.get_message_by_name("LAMP_STATUS")
        self.hb_msg = self.db.get_message_by_name("LAMP_HEARTBEAT")
        self.cmd_id = self.cmd_msg.frame_id + node_id
        self.status_id = self.status_msg.frame_id + node_id
        self.hb_id = self.hb_msg.frame_id + node_id
        self.timeout = timeout_s
        self.status_period = 1.0 / status_hz
        self.hb_period = 1.0 / heartbeat_hz
        self._last_ok: float | None = None
        self._counter: int | None = None
        self._tx_counter = 0
        self.accepted = 0
        self.rejected = {"checksum": 0, "counter": 0}
        self.silent = False  # a test may mute status and heartbeat
        self.last_frame_time: float | None = None
        self._thread = threading.Thread(target=self._run, name="can-lamp-emulator", daemon=True)
        self._thread.start()

    def _on_cmd(self, msg: can.Message, now: float) -> None:
        data = bytes(msg.data)
        st = self._st
        if len(data) != 8 or data[7] != _checksum(msg.arbitration_id, data):
            self.rejected["checksum"] += 1
            st.faults.add("fault_checksum")
            return
        d = self.cmd_msg.decode(data, decode_choices=False)
        c = int(d["counter"])
        if self._counter is not None and not 1 <= (c - self._counter) % 16 <= 7:
            self.rejected["counter"] += 1
            st.faults.add("fault_counter")
            return
        self._counter = c
        self._advance(now)
        st.target_pan = float(d["pan_deg"])
        st.target_tilt = float(d["tilt_deg"])
        st.dimmer = int(d["dimmer"]) / 255.0
        st.shutter_open = bool(d["shutter_open"])
        st.faults.discard("fault_timeout")
        self._last_ok = now
        self.accepted += 1
        self.last_frame_time = time.perf_counter()
        self._note_lit()
        self._changed.notify_all()

    def _advance(self, now: float) -> None:
        super()._advance(now)
        st = self._st
        if self._last_ok is not None and now - self._last_ok > self.timeout and st.lit:
            st.dimmer, st.shutter_open = 0.0, False
            st.faults.add("fault_timeout")
            self._note_lit()
            self._changed.notify_all()

    def _note_lit(self) -> None:
        lit = self._st.lit
        if lit != self._was_lit:
            self._was_lit = lit
            t = time.perf_counter()
            if lit:
                self.lit_at, self.dark_at = t, None
            else:
                self.dark_at = t

    def _send_status(self) -> None:
        st = self._st
        self._tx_counter = (self._tx_counter + 1) % 16
        sig = {"pan_deg": round(min(max(st.pan, 0.0), 540.0), 2), "tilt_deg": round(min(max(st.tilt, 0.0), 270.0), 2),
               "dimmer": int(round(st.dimmer * 255)), "shutter_open": int(st.shutter_open),
               "counter": self._tx_counter, "checksum": 0}
        for f in ("fault_checksum", "fault_counter", "fault_timeout", "fault_motor", "fault_overtemp"):
            sig[f] = int(f in st.faults)
        data = bytearray(self.status_msg.encode(sig))
        data[7] = _checksum(self.status_id, data)
        # flags report what happened since the last status
        st.faults.discard("fault_checksum")
        st.faults.discard("fault_counter")
        self.bus.send(can.Message(arbitration_id=self.status_id, data=bytes(data), is_extended_id=False))

    def _run(self) -> None:
        next_status = next_hb = time.monotonic()
        while not self._stop.is_set():
            timeout = max(0.0, min(next_status, next_hb) - time.monotonic())
            try:
                msg = self.bus.recv(timeout=min(timeout, 0.02))
            except (can.CanError, OSError, ValueError):
                time.sleep(0.01)
                continue
            now = time.monotonic()
            with self._lock:
                if msg is not None and not msg.is_error_frame and msg.arbitration_id == self.cmd_id:
                    self._on_cmd(msg, now)
                self._advance(now)
                try:
                    if now >= next_status:
                        next_status = now + self.status_period
                        if not self.silent:
                            self._send_status()
                    if now >= next_hb:
                        next_hb = now + self.hb_period
                        if not self.silent:
                            self.bus.send(can.Message(arbitration_id=self.hb_id, is_extended_id=False,
                                                      data=self.hb_msg.encode({"state": HB_OPERATIONAL})))
                except (can.CanError, OSError):
                    pass
            self._tell_sink()
