"""Projector backend: the disc lands on the projector pixel of the table target."""
import time

import numpy as np
import pytest

from arena.messages import LightCommand
from arena.models import ProjectorMap
from light_driver import open_light
from light_driver.projector import disc
from light_testkit import FakeClock, make_config

PMAP = ProjectorMap.fit_rectangle(1.2, 0.9, 320, 240)


def _light(profile="flat", headless=True, **proj):
    cfg = make_config({"backend": "projector", "projector": {"profile": profile, "headless": headless,
                                                             "fullscreen": False, **proj},
                       "safety": {"intensity_rate": 1000.0}})
    clock = FakeClock()
    return open_light(cfg, projector_map=PMAP, clock=clock), clock


def _centroid(img):
    g = img[..., 0].astype(float)
    ys, xs = np.nonzero(g)
    w = g[ys, xs]
    return np.array([np.sum(xs * w), np.sum(ys * w)]) / np.sum(w)


@pytest.mark.parametrize("profile", ["flat", "gaussian", "cone"])
def test_disc_centre_and_radius_follow_the_projector_map(profile):
    light, clock = _light(profile)
    light.command(LightCommand(time.time(), 1, 0.3, 0.2, 1.0, 0.05))
    clock.advance(0.05)
    light.command(LightCommand(time.time(), 2, 0.3, 0.2, 1.0, 0.05))
    frame = light.driver.frame
    want = PMAP.to_projector(np.array([[0.3, 0.2]]))[0]
    assert np.allclose(_centroid(frame), want, atol=0.3)
    r_px = 0.05 * PMAP.pixels_per_metre((0.3, 0.2))
    lit = np.count_nonzero(frame[..., 0])
    if profile == "flat":
        assert abs(lit - np.pi * r_px ** 2) / (np.pi * r_px ** 2) < 0.05
        assert frame[..., 0].max() == 255
    light.shutdown()


def test_safe_state_is_a_black_frame():
    light, clock = _light()
    light.command(LightCommand(time.time(), 1, 0.0, 0.0, 1.0, 0.05))
    clock.advance(0.05)
    light.command(LightCommand(time.time(), 2, 0.0, 0.0, 1.0, 0.05))
    assert light.driver.frame.any()
    clock.advance(1.0)
    assert light.tick() == "safe"
    assert not light.driver.frame.any()


def test_disc_clips_at_the_image_edge():
    img, (x0, y0) = disc(10.0, "flat", 0.5, (1.0, 0.5, 0.0), 3.2, 4.7)
    assert img.shape[2] == 3 and x0 < 0 and y0 < 0
    assert img[..., 0].max() == 128 and img[..., 1].max() == 64 and img[..., 2].max() == 0
    light, clock = _light()
    light.command(LightCommand(time.time(), 1, 0.6, 0.45, 1.0, 0.1))  # the table corner = image corner
    clock.advance(0.05)
    light.command(LightCommand(time.time(), 2, 0.6, 0.45, 1.0, 0.1))
    assert light.driver.frame[0, -1, 0] > 0


def test_window_path_draws_the_same_frame(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    import pygame
    light, clock = _light(headless=False)
    try:
        light.command(LightCommand(time.time(), 1, -0.2, 0.1, 1.0, 0.06))
        clock.advance(0.05)
        light.command(LightCommand(time.time(), 2, -0.2, 0.1, 1.0, 0.06))
        light.tick()
        shown = pygame.surfarray.array3d(pygame.display.get_surface()).transpose(1, 0, 2)
        assert shown.shape == light.driver.frame.shape
        assert np.array_equal(shown, light.driver.frame) and shown.any()
        clock.advance(1.0)
        light.tick()
        assert not pygame.surfarray.array3d(pygame.display.get_surface()).any()
    finally:
        light.shutdown()
