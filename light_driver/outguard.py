"""The output guard: a small separate process that blacks the light out when
the process driving it is killed or frozen.

A dead-man inside the light node cannot act once the node itself is stopped,
and some hardware keeps the last output forever (an Enttec DMX USB Pro repeats
its last frame). So the node starts this guard in its own session and writes
a heartbeat to it over a pipe every tick, with the "safe" output to fall back
on whenever that changes (for DMX: the current universe with dimmer 0 and the
shutter closed, so the head does not swing while dark). When the pipe closes
(the node died) or stays silent for ``timeout_ms`` (the node froze), the guard
opens the output itself and writes the safe output at the refresh rate until
heartbeats return; after the node is gone it keeps the output dark for
``linger_s`` and exits, leaving a widget that repeats the dark frame, or a
fixture that holds it.

Node side: :class:`OutputGuard`. Guard side: ``python -m light_driver.outguard``.
Records on the pipe: 4-byte little-endian length, then ``H`` (alive) or
``S`` + safe slots (alive, and the new fallback).
"""
from __future__ import annotations

import json
import logging
import os
import select
import struct
import subprocess
import sys
import time

log = logging.getLogger(__name__)

HEARTBEAT, SAFE = b"H", b"S"


class ChildPipe:
    """A helper process of our own, started in its own session (a signal to the
    node's process group does not reach it), fed length-prefixed records over
    a pipe that never blocks the sender."""

    def __init__(self, module: str, args: list[str]):
        r, w = os.pipe()
        try:
            self.proc = subprocess.Popen([sys.executable, "-m", module, "--fd", str(r), *args],
                                         pass_fds=(r,), stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            os.close(r)
        os.set_blocking(w, False)
        self._w = w
        self.dropped = 0

    def _send(self, payload: bytes) -> bool:
        if self._w is None:
            return False
        try:
            os.write(self._w, struct.pack("<I", len(payload)) + payload)
            return True
        except BlockingIOError:  # the child is behind (or frozen): never block the node for it
            self.dropped += 1
            return False
        except OSError:
            return False

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        """Close the pipe (the child darkens and exits) and wait for it."""
        if self._w is not None:
            os.close(self._w)
            self._w = None
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class OutputGuard(ChildPipe):
    """Start the guard process and feed it.

    Parameters
    ----------
    spec : dict
        What the guard drives: ``{"kind": "dmx", "port", "protocol", "slots",
        "fps", "break_us", "mab_us", "safe": hex of the safe slots}``.
    timeout_ms : float
        Silence after which the guard takes over.
    linger_s : float
        How long the guard keeps the output dark after the node is gone.
    """

    def __init__(self, spec: dict, timeout_ms: float = 200.0, linger_s: float = 1.0):
        super().__init__("light_driver.outguard", ["--timeout-ms", str(timeout_ms), "--linger-s", str(linger_s),
                                                   "--spec", json.dumps(spec)])
        self.spec = spec

    def beat(self, safe: bytes | None = None) -> bool:
        """Tell the guard the node is alive (and, when given, the new safe output)."""
        return self._send(HEARTBEAT if safe is None else SAFE + bytes(safe))


# -- the guard process -------------------------------------------------------------


class _DmxOut:
    def __init__(self, spec: dict):
        from .enttec import enttec_dmx_frame, open_dmx_frame, open_dmx_send
        self.spec = spec
        self._frame = enttec_dmx_frame if spec["protocol"] == "enttec" else (
            lambda u: open_dmx_frame(u, int(spec["slots"])))
        self._send_open = open_dmx_send
        self.port = None
        self.frames = 0

    def open(self) -> bool:
        """Open the port ahead of need (opening it takes time the takeover does not have)."""
        import serial
        if self.port is None:
            try:
                self.port = serial.Serial(self.spec["port"], baudrate=250000, bytesize=8, parity="N", stopbits=2,
                                          timeout=0, write_timeout=0.5)
            except (serial.SerialException, OSError, ValueError):
                self.port = None
        return self.port is not None

    def write(self, slots: bytes) -> None:
        import serial
        frame = self._frame(slots)
        for _ in range(2):  # a port held since start may be stale (the adapter came back): reopen once
            if not self.open():
                return
            try:
                if self.spec["protocol"] == "enttec":
                    self.port.write(frame)
                else:
                    self._send_open(self.port, frame, self.spec["break_us"] * 1e-6, self.spec["mab_us"] * 1e-6)
                self.frames += 1
                return
            except (serial.SerialException, OSError, ValueError):
                self.release()

    def release(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            except Exception:
                pass
            self.port = None


def _records(buf: bytearray):
    while len(buf) >= 4:
        (n,) = struct.unpack_from("<I", buf)
        if len(buf) < 4 + n:
            return
        payload = bytes(buf[4:4 + n])
        del buf[:4 + n]
        yield payload


def guard_main(fd: int, spec: dict, timeout_s: float, linger_s: float) -> int:
    if spec.get("kind") != "dmx":
        print(f"output guard: unknown output kind {spec.get('kind')!r}", file=sys.stderr)
        return 2
    out = _DmxOut(spec)
    out.open()
    safe = bytes.fromhex(spec["safe"])
    period = 1.0 / float(spec.get("fps", 40.0))
    buf = bytearray()
    last = time.monotonic()
    gone_at = None
    next_write = 0.0
    while True:
        now = time.monotonic()
        wait = period if (gone_at is not None or now - last > timeout_s) else max(0.0, last + timeout_s - now)
        r = []
        if gone_at is None:
            try:
                r, _, _ = select.select([fd], [], [], min(wait, period))
            except InterruptedError:
                r = []
        else:
            time.sleep(max(0.0, min(wait, next_write - time.monotonic())))
        now = time.monotonic()
        if r:
            try:
                data = os.read(fd, 65536)
            except OSError:
                data = b""
            if not data:
                gone_at = now
            else:
                buf.extend(data)
                for rec in _records(buf):
                    if rec[:1] == SAFE:
                        safe = rec[1:]
                last = now
        silent = gone_at is not None or now - last > timeout_s
        if silent:
            if now >= next_write:
                out.write(safe)
                next_write = now + period
            if gone_at is not None and now - gone_at >= linger_s:
                out.release()
                return 0
        else:
            next_write = 0.0  # the node is back: the output is its own again (the port stays open, unused)


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m light_driver.outguard",
                                description="Black the light out when the light node stops (started by the node).")
    p.add_argument("--fd", type=int, required=True, help="read end of the heartbeat pipe")
    p.add_argument("--timeout-ms", type=float, default=200.0, help="silence before taking over")
    p.add_argument("--linger-s", type=float, default=1.0, help="dark output after the node is gone")
    p.add_argument("--spec", required=True, help="JSON: what to drive")
    a = p.parse_args(argv)
    return guard_main(a.fd, json.loads(a.spec), a.timeout_ms / 1000.0, a.linger_s)


if __name__ == "__main__":
    sys.exit(main())
