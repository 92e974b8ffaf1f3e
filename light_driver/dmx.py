"""DMX pan-tilt backend over a serial port: Enttec DMX USB Pro or Open DMX.

A writer thread owns the port. It sends the current universe as soon as it
changes and refreshes it at ``fps`` otherwise; when a write fails or the port
disappears it closes it and tries to reopen the same path every
``reconnect_s`` until it is back, then sends the current universe at once.

The thread also holds a dead-man of its own: if the owning loop stops calling
``apply``/``go_safe`` (a stalled node), it writes the dark universe. An Enttec
widget repeats its last frame forever, so silence is never safe on DMX.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Callable

import numpy as np
import serial

from arena.light_config import DmxConfig, SafetyConfig, WatchdogConfig
from arena.models import LampModel

from .base import LINK_DOWN, LINK_RECONNECTING, LINK_UP, LightDriver, LightOutput, register_backend
from .dmx_map import ChannelMap
from .enttec import DMX_BAUD, enttec_dmx_frame, enttec_params_message, open_dmx_frame, open_dmx_send
from .pantilt import PanTiltAim

log = logging.getLogger(__name__)


def _open_port(path: str, protocol: str):
    # The Pro's virtual COM port ignores line settings; Open DMX needs 250k 8N2.
    return serial.Serial(path, baudrate=DMX_BAUD, bytesize=8, parity="N", stopbits=2,
                         timeout=0, write_timeout=0.5, exclusive=None)


class DmxDriver(LightDriver):
    name = "dmx"

    def __init__(self, cfg: DmxConfig, lamp: LampModel, safety: SafetyConfig, watchdog: WatchdogConfig, *,
                 opener: Callable = _open_port, clock: Callable[[], float] = time.monotonic,
                 output_timeout_s: float | None = None, file: str | None = None, start: bool = True):
        self.cfg = cfg
        self.map = ChannelMap(cfg.fixture, cfg.slots, lamp.pan_range_deg, lamp.tilt_range_deg, file=file)
        park = (watchdog.park_pan_deg, watchdog.park_tilt_deg) if watchdog.safe_mode == "park" else None
        self.aim = PanTiltAim(lamp, safety.max_lamp_rate_deg, park)
        self.opener = opener
        self.clock = clock
        self.output_timeout = output_timeout_s if output_timeout_s is not None else 2 * watchdog.timeout_ms / 1000.0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = False
        self._dark = self.map.universe(0.0, 0.0, 0.0, False)
        self._universe = self._dark.copy()
        self._version = 0
        self._sent_version = -1
        self._touched = time.monotonic()
        self._port = None
        self._link = LINK_DOWN
        self._detail = ""
        self._stalled = False
        self.frames_sent = 0
        self.reconnects = 0
        # (version, perf_counter) of the last universe written: the latency bench reads it
        self.last_write: tuple[int, float] | None = None
        self.last_set: tuple[int, float] | None = None
        self._thread = threading.Thread(target=self._run, name="dmx-writer", daemon=True)
        if start:
            self._thread.start()

    # -- LightDriver -----------------------------------------------------------

    def _set(self, u: np.ndarray) -> None:
        with self._lock:
            self._touched = time.monotonic()
            self._stalled = False
            if not np.array_equal(u, self._universe):
                self._universe = u
                self._version += 1
                self.last_set = (self._version, time.perf_counter())
                self._wake.set()

    def apply(self, out: LightOutput, now: float) -> None:
        pan, tilt = self.aim.step(out.x, out.y, now)
        self._set(self.map.universe(pan, tilt, out.intensity, out.intensity > 0.0))

    def set_raw(self, pan_deg: float, tilt_deg: float, dimmer: float, shutter_open: bool) -> None:
        """Fixture angles directly, for calibration sweeps; the writer's own
        stall dead-man still applies, so the caller must keep refreshing."""
        self._set(self.map.universe(float(pan_deg), float(tilt_deg), float(dimmer), bool(shutter_open)))

    def go_safe(self, now: float) -> None:
        try:
            a = self.aim.step_park(now)
            u = self._dark if a is None else self.map.universe(a[0], a[1], 0.0, False)
            self._set(u)
        except Exception:  # never raise from go_safe; fall back to the plain dark universe
            self._set(self._dark)

    def guard_spec(self) -> dict:
        self._guard_sent = self.map.darken(self.universe)
        return {"kind": "dmx", "port": self.cfg.port, "protocol": self.cfg.protocol, "slots": self.cfg.slots,
                "fps": self.cfg.fps, "break_us": self.cfg.break_us, "mab_us": self.cfg.mab_us,
                "safe": bytes(self._guard_sent).hex()}

    def guard_safe(self) -> bytes | None:
        d = self.map.darken(self.universe)
        prev = getattr(self, "_guard_sent", None)
        if prev is not None and np.array_equal(prev, d):
            return None
        self._guard_sent = d
        return bytes(d)

    @property
    def link(self) -> str:
        return self._link

    @property
    def detail(self) -> str:
        return "; ".join(d for d in (self._detail, "owning loop stalled: dark" if self._stalled else "") if d)

    @property
    def universe(self) -> np.ndarray:
        with self._lock:
            return self._universe.copy()

    def close(self) -> None:
        self.go_safe(self.clock())
        with self._lock:
            self._stop = True
            self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._close_port()

    # -- writer thread -----------------------------------------------------------

    def _frame(self, u: np.ndarray) -> bytes:
        if self.cfg.protocol == "enttec":
            return enttec_dmx_frame(u)
        return open_dmx_frame(u, self.cfg.slots)

    def _write(self, u: np.ndarray) -> None:
        frame = self._frame(u)
        if self.cfg.protocol == "enttec":
            self._port.write(frame)
        else:
            open_dmx_send(self._port, frame, self.cfg.break_us * 1e-6, self.cfg.mab_us * 1e-6)
        self.frames_sent += 1

    def _close_port(self) -> None:
        p, self._port = self._port, None
        if p is not None:
            try:
                p.close()
            except Exception:
                pass

    def _try_open(self) -> bool:
        try:
            self._port = self.opener(self.cfg.port, self.cfg.protocol)
            if self.cfg.protocol == "enttec":
                self._port.write(enttec_params_message(self.cfg.break_us, self.cfg.mab_us, int(min(self.cfg.fps, 40))))
        except (serial.SerialException, OSError, ValueError) as e:
            self._close_port()
            self._detail = f"serial port {self.cfg.port}: {e}"
            return False
        if self._link != LINK_UP and self.frames_sent:
            self.reconnects += 1
        self._link = LINK_UP
        self._detail = ""
        self._sent_version = -1  # resend the current universe at once
        return True

    def _run(self) -> None:
        period = 1.0 / self.cfg.fps
        next_open = 0.0
        next_refresh = 0.0
        while True:
            if self._port is None:
                now = time.monotonic()
                if now >= next_open:
                    if not self._try_open():
                        if self._link == LINK_UP:
                            self._link = LINK_RECONNECTING
                        next_open = now + self.cfg.reconnect_s
                with self._lock:
                    if self._stop:
                        return
                if self._port is None:
                    self._wake.wait(max(0.0, min(self.cfg.reconnect_s, next_open - time.monotonic())))
                    self._wake.clear()
                    continue
            with self._lock:
                stop = self._stop
                if time.monotonic() - self._touched > self.output_timeout and not stop:
                    if not np.array_equal(self._universe, self._dark):
                        self._universe = self._dark.copy()
                        self._version += 1
                        self._stalled = True
                u, version = self._universe, self._version
            now = time.monotonic()
            if version != self._sent_version or now >= next_refresh or stop:
                try:
                    self._write(u)
                    self.last_write = (version, time.perf_counter())
                    self._sent_version = version
                    next_refresh = now + period
                except (serial.SerialException, OSError) as e:
                    log.warning("DMX port %s lost: %s", self.cfg.port, e)
                    self._close_port()
                    self._link = LINK_RECONNECTING
                    self._detail = f"serial port {self.cfg.port} lost ({e}); reconnecting"
                    next_open = time.monotonic() + self.cfg.reconnect_s / 4
                    if stop:
                        return
                    continue
            if stop:
                if self._port is not None:
                    try:
                        self._port.flush()
                    except Exception:
                        pass
                return
            self._wake.wait(max(0.0, next_refresh - time.monotonic()))
            self._wake.clear()


def _load_lamp(path, file, key):
    from arena.calibfile import load
    from arena.errors import ConfigError
    if path is None:
        raise ConfigError(file, key, "a pan-tilt backend needs a lamp calibration file (arena calibfile kind \"lamp\")")
    return load(path, "lamp")


@register_backend("dmx")
def _make(cfg, *, lamp: LampModel | None = None, clock=time.monotonic, opener=None, **_):
    lamp = lamp or _load_lamp(cfg.dmx.lamp, cfg.file, "light_driver.dmx.lamp")
    kw = {"opener": opener} if opener is not None else {}
    return DmxDriver(cfg.dmx, lamp, cfg.safety, cfg.watchdog, clock=clock, file=cfg.file, **kw)
