"""The lamp's CAN frame set, described in ``data/lamp.dbc`` and encoded with cantools.

Every command and status frame carries a 4-bit rolling counter and a CRC-8
(SAE J1850) over the frame id and data bytes 0..6, so a receiver can tell a
fresh frame from a repeated, stale or corrupted one.
"""
from __future__ import annotations

from pathlib import Path

import cantools

from arena.errors import ConfigError

DEFAULT_DBC = Path(__file__).resolve().parent / "data" / "lamp.dbc"
COUNTER_MODULO = 16
# A counter that advances by more than this is taken as old (wrapped backwards).
MAX_COUNTER_STEP = 7

HB_BOOT, HB_STOPPED, HB_OPERATIONAL, HB_PRE_OPERATIONAL = 0, 4, 5, 127

STATUS_FAULTS = ("fault_checksum", "fault_counter", "fault_timeout", "fault_motor", "fault_overtemp")


def _crc8_table():
    table = []
    for b in range(256):
        c = b
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return bytes(table)


_CRC8 = _crc8_table()


def crc8_j1850(data: bytes) -> int:
    c = 0xFF
    for b in data:
        c = _CRC8[c ^ b]
    return c ^ 0xFF


def frame_checksum(arbitration_id: int, data: bytes) -> int:
    return crc8_j1850(bytes((arbitration_id & 0xFF, (arbitration_id >> 8) & 0xFF)) + bytes(data[:7]))


def counter_fresh(last: int | None, new: int) -> bool:
    """True when ``new`` advances on ``last`` by 1..7 steps mod 16; a repeat or a
    step back is not fresh."""
    if last is None:
        return True
    return 1 <= (new - last) % COUNTER_MODULO <= MAX_COUNTER_STEP


class ChecksumError(ValueError):
    pass


class LampProtocol:
    def __init__(self, dbc: str | Path | None = None, node_id: int = 1):
        path = Path(dbc) if dbc else DEFAULT_DBC
        try:
            self.db = cantools.database.load_file(str(path))
        except FileNotFoundError:
            raise ConfigError(str(path), "light_driver.can.dbc", "no such DBC file") from None
        except Exception as e:  # cantools raises its own parse errors
            raise ConfigError(str(path), "light_driver.can.dbc", f"not a readable DBC file ({e})") from None
        try:
            self.cmd = self.db.get_message_by_name("LAMP_CMD")
            self.status = self.db.get_message_by_name("LAMP_STATUS")
            self.heartbeat = self.db.get_message_by_name("LAMP_HEARTBEAT")
        except KeyError as e:
            raise ConfigError(str(path), "light_driver.can.dbc",
                              f"needs messages LAMP_CMD, LAMP_STATUS and LAMP_HEARTBEAT; missing {e}") from None
        self.node_id = int(node_id)
        self.cmd_id = self.cmd.frame_id + self.node_id
        self.status_id = self.status.frame_id + self.node_id
        self.heartbeat_id = self.heartbeat.frame_id + self.node_id

    def _seal(self, arb_id: int, data: bytes) -> bytes:
        b = bytearray(data)
        b[7] = frame_checksum(arb_id, b)
        return bytes(b)

    def _open(self, arb_id: int, data: bytes) -> None:
        if len(data) != 8:
            raise ChecksumError(f"frame 0x{arb_id:03X} has {len(data)} bytes, expected 8")
        want = frame_checksum(arb_id, data)
        if data[7] != want:
            raise ChecksumError(f"frame 0x{arb_id:03X} checksum 0x{data[7]:02X}, expected 0x{want:02X}")

    def encode_command(self, pan_deg: float, tilt_deg: float, dimmer: float, shutter_open: bool,
                       counter: int, speed_deg_s: float = 0.0) -> bytes:
        raw = self.cmd.encode({
            "pan_deg": round(float(pan_deg), 2), "tilt_deg": round(float(tilt_deg), 2),
            "dimmer": int(round(min(max(dimmer, 0.0), 1.0) * 255)), "shutter_open": int(bool(shutter_open)),
            "speed_deg_s": min(int(round(speed_deg_s / 10.0)) * 10, 1270),
            "counter": counter % COUNTER_MODULO, "checksum": 0,
        })
        return self._seal(self.cmd_id, raw)

    def decode_command(self, data: bytes) -> dict:
        self._open(self.cmd_id, data)
        d = self.cmd.decode(bytes(data), decode_choices=False)
        d["dimmer"] = d["dimmer"] / 255.0
        return d

    def encode_status(self, pan_deg, tilt_deg, dimmer, shutter_open, counter, faults=()) -> bytes:
        bad = set(faults) - set(STATUS_FAULTS)
        if bad:
            raise ValueError(f"unknown fault flags {sorted(bad)}; known: {', '.join(STATUS_FAULTS)}")
        sig = {"pan_deg": round(float(pan_deg), 2), "tilt_deg": round(float(tilt_deg), 2),
               "dimmer": int(round(min(max(dimmer, 0.0), 1.0) * 255)), "shutter_open": int(bool(shutter_open)),
               "counter": counter % COUNTER_MODULO, "checksum": 0}
        sig.update({f: int(f in faults) for f in STATUS_FAULTS})
        return self._seal(self.status_id, self.status.encode(sig))

    def decode_status(self, data: bytes) -> dict:
        self._open(self.status_id, data)
        d = self.status.decode(bytes(data), decode_choices=False)
        d["dimmer"] = d["dimmer"] / 255.0
        d["faults"] = tuple(f for f in STATUS_FAULTS if d[f])
        return d

    def encode_heartbeat(self, state: int) -> bytes:
        return self.heartbeat.encode({"state": int(state)})

    def decode_heartbeat(self, data: bytes) -> int:
        return int(self.heartbeat.decode(bytes(data), decode_choices=False)["state"])
