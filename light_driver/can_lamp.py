"""CAN pan-tilt backend: LAMP_CMD frames from the DBC, sent at a steady rate.

A sender thread sends the current command as soon as it changes and at
``rate_hz`` otherwise, each frame with the next rolling counter and its CRC; a
receiver thread decodes the lamp's status and heartbeat frames and watches for
error frames. Bus-off (an error frame with the bus-off class, or a bus that
reports ``BusState.ERROR``) and failing sends close the bus and reopen it
after ``reconnect_s``.

Like the DMX writer, the sender has a dead-man of its own: if the owning loop
stops calling ``apply``/``go_safe`` it sends dark commands.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Callable

import can

from arena.errors import ConfigError
from arena.light_config import CanConfig, SafetyConfig, WatchdogConfig
from arena.models import LampModel

from .base import LINK_DOWN, LINK_RECONNECTING, LINK_UP, LightDriver, LightOutput, register_backend
from .can_protocol import HB_OPERATIONAL, ChecksumError, LampProtocol, counter_fresh
from .pantilt import PanTiltAim

log = logging.getLogger(__name__)

# SocketCAN error-frame classes (linux/can/error.h), carried in the arbitration id.
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100


def open_bus(cfg: CanConfig) -> can.BusABC:
    kw = dict(cfg.options)
    if cfg.bitrate is not None:
        kw["bitrate"] = cfg.bitrate
    return can.Bus(interface=cfg.interface, channel=cfg.channel, **kw)


class CanDriver(LightDriver):
    name = "can"

    def __init__(self, cfg: CanConfig, lamp: LampModel, safety: SafetyConfig, watchdog: WatchdogConfig, *,
                 bus_factory: Callable[[CanConfig], can.BusABC] = open_bus, output_timeout_s: float | None = None,
                 file: str | None = None):
        self.cfg = cfg
        self.proto = LampProtocol(cfg.dbc, cfg.node_id)
        park = (watchdog.park_pan_deg, watchdog.park_tilt_deg) if watchdog.safe_mode == "park" else None
        self.aim = PanTiltAim(lamp, safety.max_lamp_rate_deg, park)
        self.lamp = lamp
        self.bus_factory = bus_factory
        self.output_timeout = output_timeout_s if output_timeout_s is not None else 2 * watchdog.timeout_ms / 1000.0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        mid_pan, mid_tilt = lamp.pan_range_deg / 2, lamp.tilt_offset_deg
        self._dark_cmd = (mid_pan, mid_tilt, 0.0, False)
        self._cmd = self._dark_cmd
        self._version = 0
        self._touched = time.monotonic()
        self._counter = 0
        self._bus: can.BusABC | None = None
        self._generation = 0
        self._link_state = LINK_DOWN
        self._reconnect_at = 0.0
        self._bus_detail = ""
        self._err_detail = ""
        self._stalled = False
        self._last_lamp = None  # monotonic time of the last status/heartbeat
        self.lamp_status: dict | None = None
        self.lamp_state: int | None = None
        self._lamp_counter: int | None = None
        self.error_frames = 0
        self.bus_offs = 0
        self.bad_frames = 0
        self.frames_sent = 0
        self.last_write: tuple[int, float] | None = None
        self.last_set: tuple[int, float] | None = None
        try:
            self._bus = bus_factory(cfg)
            self._generation += 1
        except can.CanInterfaceNotImplementedError as e:
            raise ConfigError(file, "light_driver.can.interface",
                              f"{e}; python-can knows: {', '.join(sorted(can.VALID_INTERFACES))}") from None
        except (can.CanError, OSError, ValueError) as e:
            # the bus may come later (adapter unplugged): keep retrying in the sender
            self._bus_detail = f"CAN bus {cfg.interface}:{cfg.channel} not available ({e})"
            self._link_state = LINK_RECONNECTING
        self._tx = threading.Thread(target=self._send_loop, name="can-tx", daemon=True)
        self._rx = threading.Thread(target=self._recv_loop, name="can-rx", daemon=True)
        self._tx.start()
        self._rx.start()

    # -- LightDriver -----------------------------------------------------------

    def _set(self, cmd) -> None:
        with self._lock:
            self._touched = time.monotonic()
            self._stalled = False
            if cmd != self._cmd:
                self._cmd = cmd
                self._version += 1
                self.last_set = (self._version, time.perf_counter())
                self._wake.set()

    def apply(self, out: LightOutput, now: float) -> None:
        pan, tilt = self.aim.step(out.x, out.y, now)
        self._set((round(pan, 2), round(tilt, 2), out.intensity, out.intensity > 0.0))

    def set_raw(self, pan_deg: float, tilt_deg: float, dimmer: float, shutter_open: bool) -> None:
        """Fixture angles directly, for calibration sweeps; the sender's own
        stall dead-man still applies, so the caller must keep refreshing."""
        self._set((round(float(pan_deg), 2), round(float(tilt_deg), 2), float(dimmer), bool(shutter_open)))

    def go_safe(self, now: float) -> None:
        try:
            a = self.aim.step_park(now)
            if a is None:
                self._set(self._dark_cmd)
            else:
                self._set((round(a[0], 2), round(a[1], 2), 0.0, False))
        except Exception:
            self._set(self._dark_cmd)

    @property
    def link(self) -> str:
        if self._bus is None:
            return self._link_state
        if self._last_lamp is None or time.monotonic() - self._last_lamp > self.cfg.lamp_timeout_ms / 1000.0:
            return LINK_DOWN
        return LINK_UP

    @property
    def fault(self) -> str | None:
        st = self.lamp_status
        if st is None:
            return None
        faults = [f for f in st["faults"] if f != "fault_timeout"]
        return ", ".join(f.removeprefix("fault_") for f in faults) or None

    @property
    def detail(self) -> str:
        parts = [d for d in (self._bus_detail, self._err_detail) if d]
        if self._stalled:
            parts.append("owning loop stalled: dark")
        if self._bus is not None and self.link == LINK_DOWN:
            parts.append("no status or heartbeat from the lamp")
        return "; ".join(parts)

    def close(self) -> None:
        self.go_safe(0.0)
        self._wake.set()
        self._stop.set()
        self._tx.join(timeout=2.0)
        self._rx.join(timeout=2.0)
        bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:
                pass

    # -- bus handling ---------------------------------------------------------

    def _drop_bus(self, why: str) -> None:
        with self._lock:
            bus, self._bus = self._bus, None
            if bus is None:
                return
            self._link_state = LINK_RECONNECTING
            self._bus_detail = f"{why}; reconnecting"
            self._reconnect_at = time.monotonic() + self.cfg.reconnect_s
            self._lamp_counter = None
        log.warning("CAN %s:%s: %s", self.cfg.interface, self.cfg.channel, why)
        try:
            bus.shutdown()
        except Exception:
            pass

    def _try_reopen(self) -> None:
        if time.monotonic() < self._reconnect_at:
            return
        try:
            bus = self.bus_factory(self.cfg)
        except Exception as e:
            self._bus_detail = f"CAN bus {self.cfg.interface}:{self.cfg.channel} not available ({e}); reconnecting"
            self._reconnect_at = time.monotonic() + self.cfg.reconnect_s
            return
        with self._lock:
            self._bus = bus
            self._generation += 1
            self._bus_detail = ""
            self._version += 1  # send the current command at once

    def _send_loop(self) -> None:
        period = 1.0 / self.cfg.rate_hz
        next_tx = 0.0
        sent_version = -1
        while True:
            stop = self._stop.is_set()
            if self._bus is None:
                if stop:
                    return
                self._try_reopen()
                if self._bus is None:
                    self._wake.wait(min(period, self.cfg.reconnect_s))
                    self._wake.clear()
                    continue
            with self._lock:
                if time.monotonic() - self._touched > self.output_timeout and not stop and self._cmd != self._dark_cmd:
                    self._cmd = self._dark_cmd
                    self._version += 1
                    self._stalled = True
                cmd, version, bus = self._cmd, self._version, self._bus
            now = time.monotonic()
            if bus is not None and (version != sent_version or now >= next_tx or stop):
                self._counter = (self._counter + 1) % 16
                data = self.proto.encode_command(cmd[0], cmd[1], cmd[2], cmd[3], self._counter)
                try:
                    bus.send(can.Message(arbitration_id=self.proto.cmd_id, data=data, is_extended_id=False),
                             timeout=0.05)
                    self.frames_sent += 1
                    self.last_write = (version, time.perf_counter())
                    sent_version = version
                    next_tx = now + period
                except (can.CanError, OSError, ValueError) as e:
                    self._drop_bus(f"send failed ({e})")
                    continue
            if stop:
                return
            self._wake.wait(max(0.0, next_tx - time.monotonic()))
            self._wake.clear()

    def _recv_loop(self) -> None:
        while not self._stop.is_set():
            bus = self._bus
            if bus is None:
                time.sleep(0.01)
                continue
            try:
                msg = bus.recv(timeout=0.05)
                state = getattr(bus, "state", can.BusState.ACTIVE)
            except (can.CanError, OSError, ValueError, AttributeError) as e:
                if bus is self._bus:
                    self._drop_bus(f"receive failed ({e})")
                continue
            if state == can.BusState.ERROR:
                self.bus_offs += 1
                self._drop_bus("bus-off (controller in error state)")
                continue
            if msg is None:
                continue
            if msg.is_error_frame:
                self._on_error_frame(msg)
                continue
            self._on_frame(msg)

    def _on_error_frame(self, msg: can.Message) -> None:
        self.error_frames += 1
        cls = msg.arbitration_id
        if cls & CAN_ERR_BUSOFF:
            self.bus_offs += 1
            self._drop_bus("bus-off")
            return
        names = [n for bit, n in ((CAN_ERR_TX_TIMEOUT, "tx timeout"), (CAN_ERR_CRTL, "controller"),
                                  (CAN_ERR_PROT, "protocol"), (CAN_ERR_ACK, "no ack"),
                                  (CAN_ERR_BUSERROR, "bus error"), (CAN_ERR_RESTARTED, "restarted")) if cls & bit]
        self._err_detail = f"{self.error_frames} error frames (last: {', '.join(names) or hex(cls)})"

    def _on_frame(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.proto.heartbeat_id:
            try:
                self.lamp_state = self.proto.decode_heartbeat(msg.data)
            except Exception:
                self.bad_frames += 1
                return
            if self.lamp_state == HB_OPERATIONAL:
                self._last_lamp = time.monotonic()
        elif msg.arbitration_id == self.proto.status_id:
            try:
                st = self.proto.decode_status(msg.data)
            except (ChecksumError, ValueError, KeyError):
                self.bad_frames += 1
                return
            if not counter_fresh(self._lamp_counter, st["counter"]):
                self.bad_frames += 1
                return
            self._lamp_counter = st["counter"]
            self.lamp_status = st
            self._last_lamp = time.monotonic()


@register_backend("can")
def _make(cfg, *, lamp: LampModel | None = None, bus_factory=None, **_):
    from .dmx import _load_lamp
    lamp = lamp or _load_lamp(cfg.can.lamp, cfg.file, "light_driver.can.lamp")
    kw = {"bus_factory": bus_factory} if bus_factory is not None else {}
    return CanDriver(cfg.can, lamp, cfg.safety, cfg.watchdog, file=cfg.file, **kw)
