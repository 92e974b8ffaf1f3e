"""The projector's window in a process of its own, which goes black by itself.

A frozen process keeps its window on the screen with whatever it last drew,
so the light node does not own the projector window: this small presenter
does. The node sends it what to draw over a pipe and a heartbeat every tick;
when the pipe closes (the node died) or stays silent for ``timeout_ms`` (the
node froze) the presenter fills the screen black at once, and after the node
is gone it keeps the black window up for ``linger_s`` before it exits (give
the projector's desktop a black background for what follows).

Records: 4-byte little-endian length, then ``H`` (alive), ``B`` (black) or
``D`` + four little-endian doubles: centre x, y and radius in projector
pixels, intensity in [0, 1].

``KBARENA_PRESENTER_REPORT=PATH`` makes the presenter append one line per
presented frame, ``<monotonic seconds> <brightest pixel>``, read back from the
window surface (the light bench uses it).
"""
from __future__ import annotations

import json
import os
import select
import struct
import sys
import time

from .outguard import ChildPipe, _records

HEARTBEAT, BLACK, DRAW = b"H", b"B", b"D"


class PresenterLink(ChildPipe):
    """Node side: start the presenter and tell it what to show (never blocking the node)."""

    def __init__(self, width: int, height: int, *, display: int = 0, fullscreen: bool = True,
                 profile: str = "gaussian", color=(1.0, 1.0, 1.0), timeout_ms: float = 200.0, linger_s: float = 1.0):
        spec = {"width": int(width), "height": int(height), "display": int(display), "fullscreen": bool(fullscreen),
                "profile": profile, "color": list(map(float, color)), "timeout_s": timeout_ms / 1000.0,
                "linger_s": float(linger_s)}
        super().__init__("light_driver.presenter", ["--spec", json.dumps(spec)])

    def draw(self, cx: float, cy: float, r_px: float, intensity: float) -> bool:
        return self._send(DRAW + struct.pack("<4d", cx, cy, r_px, intensity))

    def black(self) -> bool:
        return self._send(BLACK)

    def close(self) -> None:
        self.black()
        super().close()


def presenter_main(fd: int, spec: dict) -> int:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import numpy as np
    import pygame

    from .projector import disc

    report_path = os.environ.get("KBARENA_PRESENTER_REPORT")
    report = open(report_path, "a", buffering=1) if report_path else None
    pygame.display.init()
    w, h = spec["width"], spec["height"]
    flags = pygame.FULLSCREEN | pygame.NOFRAME if spec["fullscreen"] else 0
    screen = pygame.display.set_mode((w, h), flags, display=spec["display"])
    pygame.display.set_caption("kbarena light")
    pygame.mouse.set_visible(False)
    timeout_s, linger_s = spec["timeout_s"], spec["linger_s"]

    def present(spot):
        screen.fill((0, 0, 0))
        if spot is not None:
            cx, cy, r, inten = spot
            if inten > 0 and r > 0:
                sprite, (sx, sy) = disc(r, spec["profile"], inten, spec["color"], cx, cy)
                surf = pygame.image.frombuffer(np.ascontiguousarray(sprite).tobytes(),
                                               (sprite.shape[1], sprite.shape[0]), "RGB")
                screen.blit(surf, (sx, sy))
        pygame.display.flip()
        if report is not None:
            px = pygame.surfarray.pixels3d(screen)
            peak = int(px.max())
            del px
            report.write(f"{time.monotonic():.6f} {peak}\n")

    present(None)
    buf = bytearray()
    last = time.monotonic()
    gone_at = None
    shown = None
    black_forced = False
    while True:
        now = time.monotonic()
        if gone_at is None:
            wait = max(0.005, min(0.05, last + timeout_s - now)) if not black_forced else 0.05
            try:
                r, _, _ = select.select([fd], [], [], wait)
            except InterruptedError:
                r = []
            now = time.monotonic()
            want = shown
            if r:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    data = b""
                if not data:
                    gone_at = now
                    want = None
                else:
                    last = now
                    black_forced = False
                    buf.extend(data)
                    for rec in _records(buf):
                        if rec[:1] == DRAW and len(rec) == 33:
                            want = struct.unpack("<4d", rec[1:])
                        elif rec[:1] == BLACK:
                            want = None
            if gone_at is None and now - last > timeout_s:
                want = None
                black_forced = True
            if want != shown or (want is None and shown is not None):
                shown = want
                present(shown)
        else:
            pygame.event.pump()
            if now - gone_at >= linger_s:
                pygame.display.quit()
                return 0
            time.sleep(0.02)
        pygame.event.pump()


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m light_driver.presenter",
                                description="The projector window, black whenever the light node stops (started by it).")
    p.add_argument("--fd", type=int, required=True, help="read end of the pipe from the node")
    p.add_argument("--spec", required=True, help="JSON: window size, display, profile, colour, timeout")
    a = p.parse_args(argv)
    return presenter_main(a.fd, json.loads(a.spec))


if __name__ == "__main__":
    sys.exit(main())
