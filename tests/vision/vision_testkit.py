"""Frames drawn with cv2 for detector tests: Kilobots (a dark PCB disc
around a bright coin cell) on a grey board, a light spot and vignetting, all
at known positions."""
from __future__ import annotations

import cv2
import numpy as np


def hex_cluster(n: int, centre, spacing: float) -> np.ndarray:
    pts = []
    ring = 0
    while len(pts) < n:
        if ring == 0:
            pts.append((0.0, 0.0))
        else:
            for side in range(6):
                a0, a1 = np.radians(60 * side), np.radians(60 * (side + 1))
                p0 = ring * np.array([np.cos(a0), np.sin(a0)])
                p1 = ring * np.array([np.cos(a1), np.sin(a1)])
                for k in range(ring):
                    pts.append(tuple(p0 + (p1 - p0) * k / ring))
        ring += 1
    return np.asarray(pts[:n]) * spacing + np.asarray(centre)


def draw_frame(size, centres_px, radius_px, *, board=170, robot=25, cell=110, cell_radius=0.6, light=None,
               vignetting=0.0, noise=0.0, blur=0.0, leds=None, seed=0, ss=4) -> np.ndarray:
    """BGR frame; ``light`` = (cx, cy, r_px, gain) gaussian with r = 2 sigma;
    ``leds`` = (N, 2) LED centres in pixels (green dots); ``cell`` is the coin
    cell's grey level (None: a plain dark disc)."""
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    illum = np.ones((h, w), np.float32)
    if light is not None:
        cx, cy, r, g = light
        illum *= 1.0 + g * np.exp(-0.5 * ((xx - cx) ** 2 + (yy - cy) ** 2) / (r / 2) ** 2)
    if vignetting:
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        illum *= 1.0 - vignetting * r2
    big = np.full((h * ss, w * ss), float(board), np.float32)
    for c in np.asarray(centres_px).reshape(-1, 2):
        cc = tuple(int(round((v + 0.5) * ss * 16 - 0.5 * 16)) for v in c)
        cv2.circle(big, cc, int(round(radius_px * ss * 16)), float(robot), -1, cv2.LINE_AA, shift=4)
        if cell is not None:
            cv2.circle(big, cc, int(round(cell_radius * radius_px * ss * 16)), float(cell), -1, cv2.LINE_AA, shift=4)
    refl = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    img = np.dstack([refl * illum] * 3)
    if leds is not None:
        for c in np.asarray(leds).reshape(-1, 2):
            cv2.circle(img, tuple(int(round(v)) for v in c), max(1, int(radius_px * 0.2)), (40, 230, 40), -1)
    if blur:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise:
        img = img + np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def part_scene(part: dict) -> dict:
    """Arena config (as TOML gives it) of a small twin scene: six Kilobots
    gathered left of the centre, the light beside them and ``part`` (one
    part's table entry), seen from 1.2 m at 1 px/mm."""
    return {"table": {"width": 0.5, "height": 0.4},
            "robots": {"count": 6, "spawn_x": -0.1, "spawn_y": 0.0, "spawn_spread": 0.08},
            "light": {"radius": 0.08, "x": 0.1, "y": 0.05},
            "parts": [part],
            "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2}}
