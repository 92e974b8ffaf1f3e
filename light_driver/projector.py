"""Projector backend: a bright disc on black, drawn at the projector pixel of the target.

The window path opens a real fullscreen SDL2 window (pygame) on the chosen
display; the headless path renders into a numpy image, which the twin and the
tests read. Both use the same disc renderer, and both keep ``frame`` (H, W, 3)
uint8 up to date: only the disc's bounding box changes from frame to frame.

Profiles (d = distance from the centre, r = radius): ``flat`` 1 inside r;
``cone`` 1 - d/r; ``gaussian`` exp(-2 (d/r)^2), cut at 1.5 r.
"""
from __future__ import annotations

import os
import time

import numpy as np

from arena.light_config import ProjectorConfig
from arena.light_profile import profile_q
from arena.models import ProjectorMap

from .base import LINK_DOWN, LINK_UP, LightDriver, LightOutput, register_backend

_CUT = {"flat": 1.0, "cone": 1.0, "gaussian": 1.5}


def disc(radius_px: float, profile: str, intensity: float, color=(1.0, 1.0, 1.0), cx: float = 0.0, cy: float = 0.0):
    """The disc sprite (h, w, 3) uint8 and the pixel of its top-left corner,
    for a centre at (cx, cy) with sub-pixel accuracy."""
    reach = radius_px * _CUT[profile]
    x0, x1 = int(np.floor(cx - reach)), int(np.ceil(cx + reach)) + 1
    y0, y1 = int(np.floor(cy - reach)), int(np.ceil(cy + reach)) + 1
    xs = (np.arange(x0, x1, dtype=np.float32) - np.float32(cx)) / np.float32(max(radius_px, 1e-9))
    ys = (np.arange(y0, y1, dtype=np.float32) - np.float32(cy)) / np.float32(max(radius_px, 1e-9))
    d2 = ys[:, None] * ys[:, None] + xs[None, :] * xs[None, :]
    v = profile_q(profile, d2)
    if profile == "gaussian":
        v[d2 > _CUT["gaussian"] ** 2] = 0.0
    rgb = np.empty(v.shape + (3,), np.uint8)
    for c, k in enumerate(np.clip(np.asarray(color, float) * intensity, 0.0, 1.0)):
        rgb[..., c] = v * np.float32(255.0 * k) + np.float32(0.5)
    return rgb, (x0, y0)


class ProjectorDriver(LightDriver):
    name = "projector"

    def __init__(self, cfg: ProjectorConfig, pmap: ProjectorMap, headless: bool | None = None,
                 presenter: bool = False, presenter_timeout_ms: float = 200.0):
        self.cfg = cfg
        self.map = pmap
        self.width, self.height = int(pmap.width), int(pmap.height)
        self.headless = cfg.headless if headless is None else headless
        self.frame = np.zeros((self.height, self.width, 3), np.uint8)
        self._box: tuple[int, int, int, int] | None = None  # y0, y1, x0, x1 of the drawn disc
        self._shown = None
        self.frames_drawn = 0
        self.last_write: tuple[int, float] | None = None
        self._screen = None
        self._pg = None
        self._link = LINK_UP
        self._detail = ""
        self._spot = None
        # With a presenter the window lives in a process of its own that goes
        # black by itself when this one is killed or frozen.
        self._presenter = None
        if not self.headless and presenter:
            from .presenter import PresenterLink
            self._presenter = PresenterLink(self.width, self.height, display=cfg.display, fullscreen=cfg.fullscreen,
                                            profile=cfg.profile, color=cfg.color, timeout_ms=presenter_timeout_ms)
        elif not self.headless:
            self._open_window()
        self._present()

    def _open_window(self) -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame
        self._pg = pygame
        pygame.display.init()
        flags = pygame.FULLSCREEN | pygame.NOFRAME if self.cfg.fullscreen else 0
        n = pygame.display.get_num_displays()
        if self.cfg.display >= n:
            from arena.errors import ConfigError
            raise ConfigError(None, "light_driver.projector.display",
                              f"display {self.cfg.display} does not exist; this machine has {n} (0..{n - 1})")
        self._screen = pygame.display.set_mode((self.width, self.height), flags, display=self.cfg.display)
        pygame.display.set_caption("kbarena light")
        pygame.mouse.set_visible(False)

    # -- drawing -----------------------------------------------------------------

    def _clear_box(self) -> None:
        if self._box is not None:
            y0, y1, x0, x1 = self._box
            self.frame[y0:y1, x0:x1] = 0
            self._box = None

    def _draw(self, out: LightOutput) -> None:
        self._clear_box()
        self._spot = None
        if out.intensity <= 0.0:
            return
        px = self.map.to_projector(np.array([[out.x, out.y]]))[0]
        r_px = out.radius * self.map.pixels_per_metre((out.x, out.y))
        self._spot = (float(px[0]), float(px[1]), float(r_px), float(out.intensity))
        sprite, (sx, sy) = disc(r_px, self.cfg.profile, out.intensity, self.cfg.color, px[0], px[1])
        h, w = sprite.shape[:2]
        y0, y1 = max(sy, 0), min(sy + h, self.height)
        x0, x1 = max(sx, 0), min(sx + w, self.width)
        if y0 >= y1 or x0 >= x1:
            return
        self.frame[y0:y1, x0:x1] = sprite[y0 - sy:y1 - sy, x0 - sx:x1 - sx]
        self._box = (y0, y1, x0, x1)

    def _present(self, old_box=None) -> None:
        if self._presenter is not None:
            if self._box is not None and self._spot is not None:
                ok = self._presenter.draw(*self._spot)
            else:
                ok = self._presenter.black()
            alive = self._presenter.alive
            self._link = LINK_UP if alive else LINK_DOWN
            self._detail = "" if alive else "projector presenter process ended"
            if not ok and alive:
                self._shown = None  # not delivered: send again on the next apply
        elif self._screen is not None:
            pg = self._pg
            try:
                # only the old and the new disc change: update just those rectangles
                rects = []
                if old_box is None and self.frames_drawn == 0:
                    self._screen.fill((0, 0, 0))
                    rects.append(self._screen.get_rect())
                if old_box is not None:
                    y0, y1, x0, x1 = old_box
                    r = pg.Rect(x0, y0, x1 - x0, y1 - y0)
                    self._screen.fill((0, 0, 0), r)
                    rects.append(r)
                if self._box is not None:
                    y0, y1, x0, x1 = self._box
                    tile = np.ascontiguousarray(self.frame[y0:y1, x0:x1])
                    surf = pg.image.frombuffer(tile.tobytes(), (x1 - x0, y1 - y0), "RGB")
                    self._screen.blit(surf, (x0, y0))
                    rects.append(pg.Rect(x0, y0, x1 - x0, y1 - y0))
                pg.display.update(rects)
                self._link, self._detail = LINK_UP, ""
            except pg.error as e:
                self._link, self._detail = LINK_DOWN, f"projector window: {e}"
        self.frames_drawn += 1
        self.last_write = (self.frames_drawn, time.perf_counter())

    def apply(self, out: LightOutput, now: float) -> None:
        key = (out.x, out.y, out.intensity, out.radius)
        if key == self._shown:
            return
        self._shown = key
        old = self._box
        self._draw(out)
        self._present(old)

    def go_safe(self, now: float) -> None:
        if self._shown == "dark":
            return
        self._spot = None
        self._shown = "dark"
        try:
            old = self._box
            self._clear_box()
            self._present(old)
        except Exception:
            pass

    def poll(self, now: float) -> None:
        if self._presenter is not None:
            # the heartbeat carries what should show, so a presenter that blacked
            # out while this process was frozen shows it again when it thaws
            if self._box is not None and self._spot is not None:
                self._presenter.draw(*self._spot)
            else:
                self._presenter.black()
        if self._pg is not None:
            # keep the window responsive; closing it is not a way to stop the light
            self._pg.event.pump()

    @property
    def link(self) -> str:
        return self._link

    @property
    def detail(self) -> str:
        return self._detail

    def close(self) -> None:
        self.go_safe(0.0)
        if self._presenter is not None:
            self._presenter.close()
            self._presenter = None
        if self._pg is not None:
            self._pg.display.quit()
            self._pg = None
            self._screen = None


@register_backend("projector")
def _make(cfg, *, projector_map: ProjectorMap | None = None, headless: bool | None = None, presenter: bool = False,
          **_):
    if projector_map is None:
        from arena.calibfile import load
        from arena.errors import ConfigError
        if cfg.projector.map is None:
            raise ConfigError(cfg.file, "light_driver.projector.map",
                              "the projector backend needs a projector calibration file (arena calibfile kind \"projector\")")
        projector_map = load(cfg.projector.map, "projector")
    return ProjectorDriver(cfg.projector, projector_map, headless, presenter=presenter,
                           presenter_timeout_ms=cfg.node.guard_timeout_ms)
