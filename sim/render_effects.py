"""Sensor and optics effects applied to a whole frame: noise, JPEG, motion blur kernels."""
from __future__ import annotations

import math

import cv2
import numpy as np


class NoiseBank:
    """Gaussian sensor noise drawn once; each frame adds a randomly offset window.

    Stored as two saturating uint8 planes (positive and negative part) so a
    frame costs two SIMD adds instead of a float pass.
    """

    PAD_Y, PAD_X = 61, 193

    def __init__(self, height: int, width: int, sigma: float, rng: np.random.Generator):
        self.h, self.w3 = height, width * 3
        n = rng.normal(0.0, sigma, (height + self.PAD_Y, self.w3 + self.PAD_X)).astype(np.float32)
        n = np.rint(n)
        self.pos = np.clip(n, 0, 255).astype(np.uint8)
        self.neg = np.clip(-n, 0, 255).astype(np.uint8)

    def apply(self, img: np.ndarray, rng: np.random.Generator) -> None:
        oy = int(rng.integers(self.PAD_Y + 1))
        ox = int(rng.integers(self.PAD_X + 1))
        flat = img.reshape(self.h, self.w3)
        cv2.add(flat, self.pos[oy:oy + self.h, ox:ox + self.w3], dst=flat)
        cv2.subtract(flat, self.neg[oy:oy + self.h, ox:ox + self.w3], dst=flat)


def jpeg_roundtrip(img: np.ndarray, quality: int) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("cv2.imencode failed to produce a JPEG")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def line_kernel(dx: float, dy: float) -> np.ndarray | None:
    """Normalised kernel of a straight motion streak (dx, dy) pixels long; None when under a pixel."""
    L = math.hypot(dx, dy)
    if L < 1.0:
        return None
    n = int(math.ceil(L)) | 1
    n += 2
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2
    steps = max(2, int(math.ceil(L * 4)))
    for t in np.linspace(-0.5, 0.5, steps):
        x, y = c + t * dx, c + t * dy
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        k[y0, x0] += (1 - fx) * (1 - fy)
        k[y0, x0 + 1] += fx * (1 - fy)
        k[y0 + 1, x0] += (1 - fx) * fy
        k[y0 + 1, x0 + 1] += fx * fy
    return k / k.sum()
