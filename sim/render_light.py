"""The light spot as the camera sees it: a multiplicative gain on what it falls on.

Profiles (d = distance from the spot centre on the table, r = radius):
``flat``: 1 inside r with a soft 5 % edge; ``gaussian``: exp(-2 d^2 / r^2)
(r is the 1/e^2 beam radius); ``cone``: max(0, 1 - d / r). The gain is
computed on a grid 8x coarser than the image over the spot's bounding box and
upsampled, then applied with one saturating uint8 multiply.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from arena.light_profile import profile as light_profile

from .render_geometry import RayMap

_STEP = 8


def profile(d: np.ndarray, radius: float, kind: str) -> np.ndarray:
    """arena.light_profile, with the flat disc's edge softened as a lens does."""
    if kind == "flat" and radius > 0:
        return np.clip((1.05 * radius - d) / (0.1 * radius), 0.0, 1.0)
    return light_profile(kind, d, radius)


def extent(radius: float, kind: str) -> float:
    """Distance beyond which the profile is below 1/200."""
    return {"flat": 1.05, "gaussian": 1.63, "cone": 1.0}.get(kind, 1.63) * radius


def apply_light(img: np.ndarray, raymap: RayMap, xy, radius: float, intensity: float, kind: str,
                gain: float) -> tuple[int, int, int, int] | None:
    """Brighten ``img`` in place by ``1 + gain * intensity * profile``; returns the box touched."""
    peak = gain * intensity
    if peak <= 0 or radius <= 0 or not np.all(np.isfinite(xy)):
        return None
    H, W = img.shape[:2]
    R = extent(radius, kind)
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([xy[0] + R * np.cos(a), xy[1] + R * np.sin(a)], 1)
    px = raymap.project_outline(np.concatenate([ring, np.asarray(xy, float).reshape(1, 2)]), 0.0)
    # Box aligned to the coarse grid, so that the upsampled gain lands on the right pixels.
    gx0 = max(0, math.floor(px[:, 0].min() / _STEP))
    gy0 = max(0, math.floor(px[:, 1].min() / _STEP))
    gx1 = min(math.ceil(W / _STEP), math.ceil(px[:, 0].max() / _STEP) + 1)
    gy1 = min(math.ceil(H / _STEP), math.ceil(px[:, 1].max() / _STEP) + 1)
    if gx1 <= gx0 or gy1 <= gy0:
        return None
    # cv2.resize by exactly 8 puts source sample j at destination pixel 8 j + 3.5.
    bx, by = raymap.block_slopes(_STEP)
    X, Y = raymap.table_xy(bx[gy0:gy1, gx0:gx1], by[gy0:gy1, gx0:gx1], 0.0)
    d = np.hypot(X - xy[0], Y - xy[1])
    g = 1.0 + peak * np.nan_to_num(profile(d, radius, kind))
    # Fixed point with the finest step that still holds the peak gain.
    scale = float(min(128, 2 ** math.floor(math.log2(255.0 / float(g.max())))))
    g8 = np.clip(np.rint(g * scale), 0, 255).astype(np.uint8)
    x0, y0 = gx0 * _STEP, gy0 * _STEP
    x1, y1 = min(W, gx1 * _STEP), min(H, gy1 * _STEP)
    # Channels interleaved: upsampling to 3x the width gives every channel its
    # pixel's gain to within a third of a pixel of a smooth field.
    full = cv2.resize(g8, ((gx1 - gx0) * _STEP * 3, (gy1 - gy0) * _STEP), interpolation=cv2.INTER_LINEAR)
    roi = img[y0:y1, x0:x1].reshape(y1 - y0, (x1 - x0) * 3)
    cv2.multiply(roi, full[: y1 - y0, : (x1 - x0) * 3], dst=roi, scale=1.0 / scale)
    return x0, y0, x1, y1
