"""The projector and the lamp driven directly for calibration.

Calibration needs what normal running forbids: a whole pattern on the
projector, raw fixture angles on the lamp. Both are adapters around the
configured hardware; each keeps refreshing its output while waiting, so the
backends' own dead-man never sees a stall.
"""
from __future__ import annotations

import os
import time

import numpy as np

from arena.config import ArenaConfig
from arena.errors import ConfigError
from arena.light_config import light_driver_config


class ProjectorWindow:
    """A fullscreen SDL window on the projector's display that shows whole frames."""

    def __init__(self, cfg: ArenaConfig, width: int, height: int):
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        lcfg = light_driver_config(cfg)
        self.pg = pygame
        pygame.display.init()
        n = pygame.display.get_num_displays()
        disp = lcfg.projector.display
        if disp >= n:
            raise ConfigError(cfg.file, "light_driver.projector.display",
                              f"display {disp} does not exist; this machine has {n} (0..{n - 1})")
        flags = pygame.FULLSCREEN | pygame.NOFRAME if lcfg.projector.fullscreen else 0
        self.screen = pygame.display.set_mode((width, height), flags, display=disp)
        pygame.mouse.set_visible(False)
        self.size = (width, height)
        self.show(None)

    def show(self, image: np.ndarray | None) -> None:
        pg = self.pg
        if image is None:
            self.screen.fill((0, 0, 0))
        else:
            img = np.asarray(image)
            if img.ndim == 2:
                img = np.repeat(img[..., None], 3, axis=2)
            self.screen.blit(pg.surfarray.make_surface(np.ascontiguousarray(img.transpose(1, 0, 2))), (0, 0))
        pg.display.flip()

    def wait(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.pg.event.pump()
            time.sleep(0.02)

    def close(self) -> None:
        self.show(None)
        self.pg.display.quit()


class RawLamp:
    """Raw pan/tilt on the configured DMX or CAN lamp backend."""

    def __init__(self, cfg: ArenaConfig, lamp_nominal):
        import light_driver

        lcfg = light_driver_config(cfg)
        if lcfg.backend not in ("dmx", "can"):
            raise ConfigError(cfg.file, "light_driver.backend",
                              f"lamp calibration needs a dmx or can backend, the config has {lcfg.backend!r}")
        self.driver = light_driver.open_driver(lcfg, lamp=lamp_nominal)
        self.kind = lcfg.backend
        self._cmd = None

    def set(self, pan: float, tilt: float, on: bool = True) -> None:
        self._cmd = (float(pan), float(tilt), 1.0 if on else 0.0, bool(on))
        self._send()

    def _send(self):
        self.driver.set_raw(*self._cmd)

    def wait(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            if self._cmd is not None:
                self._send()
            time.sleep(0.05)

    def close(self) -> None:
        self.driver.close()
