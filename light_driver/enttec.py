"""DMX512 on the wire: Enttec DMX USB Pro messages and Open DMX frames.

Enttec DMX USB Pro (the widget does the DMX timing):
    0x7E, label, length LSB, length MSB, payload[length], 0xE7
Label 6 "Output Only Send DMX Packet": payload = start code 0x00 + 24..512 slots.
Label 4 "Set Widget Parameters": payload = user config size LSB, MSB (0 here),
break time (10.67 us units, 9..127), mark-after-break (10.67 us units, 1..127),
output rate (packets/s, 1..40; 0 = as fast as possible).

Open DMX (plain FTDI, host-timed): hold the line in BREAK for >= 92 us, release
for the MAB (>= 12 us), then write the start code and the slots at 250 kbit/s 8N2.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

SOM = 0x7E
EOM = 0xE7
LABEL_SET_PARAMS = 4
LABEL_SEND_DMX = 6
START_CODE = 0x00
MIN_SLOTS = 24
MAX_SLOTS = 512
ENTTEC_TICK_S = 10.67e-6

DMX_BAUD = 250000
BREAK_MIN_S = 92e-6
MAB_MIN_S = 12e-6


class FrameError(ValueError):
    """Bytes that are not a well-formed Enttec message."""


def enttec_message(label: int, payload: bytes) -> bytes:
    if not 0 <= label <= 255:
        raise ValueError(f"label must fit one byte, got {label}")
    n = len(payload)
    if n > 600:
        raise ValueError(f"payload of {n} bytes exceeds the widget's 600-byte limit")
    return bytes((SOM, label, n & 0xFF, n >> 8)) + bytes(payload) + bytes((EOM,))


def enttec_dmx_frame(slots: bytes | np.ndarray) -> bytes:
    """Label 6 message for one universe; short universes are padded to 24 slots
    because the widget rejects fewer."""
    data = bytes(np.asarray(slots, dtype=np.uint8)) if not isinstance(slots, (bytes, bytearray)) else bytes(slots)
    if len(data) > MAX_SLOTS:
        raise ValueError(f"a DMX universe holds at most {MAX_SLOTS} slots, got {len(data)}")
    if len(data) < MIN_SLOTS:
        data = data + bytes(MIN_SLOTS - len(data))
    return enttec_message(LABEL_SEND_DMX, bytes((START_CODE,)) + data)


def enttec_params_message(break_us: float = 96.0, mab_us: float = 12.0, rate_hz: int = 40) -> bytes:
    brk = int(np.ceil(break_us * 1e-6 / ENTTEC_TICK_S - 1e-9))
    mab = int(np.ceil(mab_us * 1e-6 / ENTTEC_TICK_S - 1e-9))
    if not 9 <= brk <= 127:
        raise ValueError(f"break {break_us} us is outside the widget's 96..1355 us")
    if not 1 <= mab <= 127:
        raise ValueError(f"mark-after-break {mab_us} us is outside the widget's 10.67..1355 us")
    if not 0 <= rate_hz <= 40:
        raise ValueError(f"output rate {rate_hz} must be 0..40 packets/s")
    return enttec_message(LABEL_SET_PARAMS, bytes((0, 0, brk, mab, int(rate_hz))))


@dataclass(frozen=True)
class EnttecMessage:
    label: int
    payload: bytes


class EnttecParser:
    """Incremental decoder: feed arbitrary chunks of a byte stream, get whole
    messages back; garbage before a start byte is skipped and counted."""

    def __init__(self):
        self._buf = bytearray()
        self.skipped = 0
        self.bad = 0

    def feed(self, data: bytes) -> list[EnttecMessage]:
        self._buf.extend(data)
        out = []
        buf = self._buf
        while True:
            start = buf.find(SOM)
            if start < 0:
                self.skipped += len(buf)
                buf.clear()
                break
            if start:
                self.skipped += start
                del buf[:start]
            if len(buf) < 4:
                break
            n = buf[2] | (buf[3] << 8)
            if n > 600:
                # not a real header: resync on the next start byte
                self.bad += 1
                del buf[:1]
                continue
            if len(buf) < n + 5:
                break
            if buf[4 + n] != EOM:
                self.bad += 1
                del buf[:1]
                continue
            out.append(EnttecMessage(buf[1], bytes(buf[4:4 + n])))
            del buf[:n + 5]
        return out


def open_dmx_frame(slots: bytes | np.ndarray, n_slots: int = MAX_SLOTS) -> bytes:
    """The bytes Open DMX writes after the break: start code + n_slots slots."""
    data = bytes(np.asarray(slots, dtype=np.uint8)) if not isinstance(slots, (bytes, bytearray)) else bytes(slots)
    if len(data) > n_slots:
        raise ValueError(f"{len(data)} slots do not fit a universe of {n_slots}")
    return bytes((START_CODE,)) + data + bytes(n_slots - len(data))


def _hold(seconds: float):
    # time.sleep may return early on some kernels for sub-ms waits; spin to be sure
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def open_dmx_send(port, frame: bytes, break_s: float = 100e-6, mab_s: float = 16e-6):
    """Host-timed DMX: BREAK, MAB, then the frame. ``port`` is a pyserial Serial."""
    if break_s < BREAK_MIN_S or mab_s < MAB_MIN_S:
        raise ValueError(f"break {break_s}s / MAB {mab_s}s below the DMX minimum 92us / 12us")
    port.break_condition = True
    _hold(break_s)
    port.break_condition = False
    _hold(mab_s)
    port.write(frame)
