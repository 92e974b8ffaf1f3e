"""The Kilobot overhead controller (OHC) over its serial link: the commands an
operator sends the whole swarm by infrared — run, pause, reset, sleep, wake,
show battery voltage — and bootloading a program, as KiloGUI does.

    ohc = OverheadController("/dev/ttyUSB0")
    ohc.run()                     # broadcast RUN for hold_s, then stop
    ohc.voltage()                 # robots show their battery on the LED
    ohc.flash(read_hex("phototaxis.hex"))
    ohc.close()

The OHC repeats a message until it gets the next packet, so every command is
a broadcast held for ``hold_s`` and then a STOP. A sleeping Kilobot listens
only every 8 s, so ``wake`` holds longer. Kilobots cannot answer the OHC:
battery voltages are read off the robots' LEDs (``VOLTAGE_BANDS``: kilolib's
colours for the 10-bit battery reading), by eye or by the overhead camera.

A port that cannot be opened, or fails mid-command (the OHC unplugged),
raises ``OhcError`` with the port and the cause; the driver closes the port
and opens it again on the next command, so a running arena carries on.
"""
from __future__ import annotations

import termios
import threading
import time
from dataclasses import dataclass
from typing import Callable

import serial

from arena.config import ArenaConfig, Section
from arena.errors import ArenaError

from .base import LINK_DOWN, LINK_UP
from .ohc_protocol import (BAUD, BOOT, CHARGE, RESET, RUN, SLEEP, VOLTAGE, WAKEUP, led_toggle_packet, message_packet,
                           page_packet, pages, size_packet, stop_packet)

# operator command -> Kilobot message (KiloGUI sends WAKEUP for "pause": kilolib's idle state)
COMMANDS = {"run": RUN, "pause": WAKEUP, "wake": WAKEUP, "reset": RESET, "sleep": SLEEP, "voltage": VOLTAGE,
            "charge": CHARGE}
SLEEP_LISTEN_S = 8.0            # a sleeping Kilobot wakes to listen this often


class OhcError(ArenaError):
    """The OHC's serial link failed: names the port and the cause."""


@dataclass(frozen=True)
class OhcConfig:
    port: str = ""
    baudrate: int = BAUD
    hold_s: float = 1.0             # how long a command is broadcast
    wake_hold_s: float = SLEEP_LISTEN_S + 1.0
    boot_s: float = 3.0             # BOOT broadcast before the pages
    page_interval_s: float = 0.13   # KiloGUI's pace between bootload packets
    rounds: int = 3                 # times every page is sent
    write_timeout_s: float = 2.0
    file: str | None = None


def ohc_config(cfg: ArenaConfig) -> OhcConfig | None:
    """``[ohc]`` of an arena config, or None when the arena has no OHC."""
    raw = (cfg.raw or {}).get("ohc")
    if raw is None:
        return None
    s = Section(raw, cfg.file, "ohc")
    d = OhcConfig()
    r = OhcConfig(
        port=s.str("port", d.port),
        baudrate=s.int("baudrate", d.baudrate, min=1200),
        hold_s=s.float("hold_s", d.hold_s, min=0.0, max=600.0),
        wake_hold_s=s.float("wake_hold_s", d.wake_hold_s, min=0.0, max=600.0),
        boot_s=s.float("boot_s", d.boot_s, min=0.0, max=600.0),
        page_interval_s=s.float("page_interval_s", d.page_interval_s, min=0.0, max=10.0),
        rounds=s.int("rounds", d.rounds, min=1, max=100),
        write_timeout_s=s.float("write_timeout_s", d.write_timeout_s, min=0.01, max=60.0),
        file=cfg.file,
    )
    s.finish()
    if not r.port:
        raise s.error("port", "the OHC's serial port is required, e.g. port = \"/dev/ttyUSB0\"")
    return r


def _open_serial(port: str, baudrate: int, write_timeout: float):
    return serial.Serial(port, baudrate=baudrate, bytesize=8, parity="N", stopbits=1, timeout=0,
                         write_timeout=write_timeout, exclusive=True)


class OverheadController:
    """
    Parameters
    ----------
    port : str
        The OHC's serial device (e.g. ``/dev/ttyUSB0``), opened at 38400 baud 8N1.
    cfg : OhcConfig, optional
        Broadcast times (s) and bootload pacing; defaults as in ``OhcConfig``.
    opener : callable(port, baudrate, write_timeout_s), optional
        Opens the port (pyserial by default).
    sleep : callable(seconds)
        How the driver waits while a broadcast is held.
    """

    def __init__(self, port: str, cfg: OhcConfig | None = None, *, opener: Callable | None = None,
                 sleep: Callable[[float], None] = time.sleep):
        self.cfg = cfg or OhcConfig(port=port)
        self.port_name = port
        self.opener = opener or _open_serial
        self.sleep = sleep
        self._port = None
        self._lock = threading.RLock()
        self.packets_sent = 0
        self.failures = 0
        self.last_error: str | None = None

    @classmethod
    def from_config(cls, cfg: OhcConfig, **kw) -> "OverheadController":
        return cls(cfg.port, cfg, **kw)

    # ------------------------------------------------------------ the link
    @property
    def link(self) -> str:
        return LINK_UP if self._port is not None else LINK_DOWN

    def open(self) -> None:
        with self._lock:
            if self._port is not None:
                return
            try:
                self._port = self.opener(self.port_name, self.cfg.baudrate, self.cfg.write_timeout_s)
            except (serial.SerialException, OSError, termios.error, ValueError) as e:
                self._fail(f"cannot open ({_why(e)})")

    def close(self) -> None:
        with self._lock:
            p, self._port = self._port, None
        if p is not None:
            try:
                p.close()
            except Exception:           # a vanished port may fail to close; it is gone either way
                pass

    def _fail(self, what: str):
        self.failures += 1
        self.last_error = f"OHC on {self.port_name}: {what}"
        self.close()
        raise OhcError(self.last_error)

    def send(self, raw: bytes) -> None:
        """Write one packet and wait until it has left."""
        with self._lock:
            self.open()
            try:
                n = self._port.write(raw)
                self._port.flush()
            except serial.SerialTimeoutException:
                self._fail("write stalled (is the OHC powered and plugged in?)")
            except (serial.SerialException, OSError, termios.error, ValueError, AttributeError, TypeError) as e:
                self._fail(f"link lost ({_why(e)})")
            if n is not None and n != len(raw):
                self._fail(f"wrote {n} of {len(raw)} bytes")
            self.packets_sent += 1

    # ------------------------------------------------------------ broadcasts
    def start(self, msg_type: int, data: bytes = b"") -> None:
        """Begin broadcasting a Kilobot message; it goes on until ``stop``."""
        self.send(message_packet(msg_type, data))

    def stop(self) -> None:
        self.send(stop_packet())

    def broadcast(self, msg_type: int, data: bytes = b"", hold_s: float | None = None) -> None:
        """Broadcast a message, then stop.

        Parameters
        ----------
        msg_type : int
            Kilobot message type (``ohc_protocol.RUN`` ...).
        data : bytes
            Up to 9 data bytes.
        hold_s : float, optional
            Seconds to broadcast (default ``cfg.hold_s``).
        """
        self.start(msg_type, data)
        try:
            self.sleep(self.cfg.hold_s if hold_s is None else hold_s)
        finally:
            self.stop()

    def command(self, name: str, hold_s: float | None = None) -> None:
        """One of ``COMMANDS`` by name."""
        if name not in COMMANDS:
            raise OhcError(f"unknown OHC command {name!r}; one of {', '.join(COMMANDS)}")
        if hold_s is None and name == "wake":
            hold_s = self.cfg.wake_hold_s
        self.broadcast(COMMANDS[name], hold_s=hold_s)

    def run(self, hold_s=None):
        self.command("run", hold_s)

    def pause(self, hold_s=None):
        self.command("pause", hold_s)

    def reset(self, hold_s=None):
        self.command("reset", hold_s)

    def sleep_robots(self, hold_s=None):
        self.command("sleep", hold_s)

    def wake(self, hold_s=None):
        self.command("wake", hold_s)

    def voltage(self, hold_s=None):
        """Robots show their battery on the LED (see ``VOLTAGE_BANDS``) until the next command."""
        self.command("voltage", hold_s)

    def led_toggle(self) -> None:
        """The OHC's own LED (to find which controller is which)."""
        self.send(led_toggle_packet())

    # ------------------------------------------------------------ bootloading
    def flash(self, image: bytes, *, boot_s: float | None = None, rounds: int | None = None,
              page_interval_s: float | None = None, progress: Callable[[int, int], None] | None = None) -> int:
        """Bootload ``image`` (a program from address 0) into every robot in
        range: BOOT for ``boot_s``, then ``rounds`` of the page count and
        every page, ``page_interval_s`` apart; then stop. Returns the number
        of pages. ``progress(sent, total)`` is told after every packet.

        Parameters
        ----------
        image : bytes
            The program from flash address 0 (``ohc_protocol.read_hex``).
        boot_s : float, optional
            Seconds BOOT is broadcast first (default ``cfg.boot_s``).
        rounds : int, optional
            Times every page is sent (default ``cfg.rounds``).
        page_interval_s : float, optional
            Seconds between bootload packets (default ``cfg.page_interval_s``).

        Returns
        -------
        int
            Pages sent per round.
        """
        cut = pages(image)
        boot_s = self.cfg.boot_s if boot_s is None else boot_s
        rounds = self.cfg.rounds if rounds is None else rounds
        gap = self.cfg.page_interval_s if page_interval_s is None else page_interval_s
        total = rounds * (len(cut) + 1)
        sent = 0
        self.start(BOOT)
        try:
            self.sleep(boot_s)
            for _ in range(rounds):
                for raw in [size_packet(len(cut))] + [page_packet(i, p) for i, p in enumerate(cut)]:
                    self.send(raw)
                    sent += 1
                    if progress:
                        progress(sent, total)
                    self.sleep(gap)
        finally:
            try:
                self.stop()
            except OhcError:
                if sent == total:
                    raise
        return len(cut)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _why(e: BaseException) -> str:
    why = getattr(e, "strerror", None)
    if not why and len(e.args) == 2 and isinstance(e.args[1], str):     # termios.error: (errno, text)
        why = e.args[1]
    return why or str(e) or type(e).__name__
