"""Pixels <-> table metres, through the arena camera model.

Detection runs on a downscaled work image; this module owns the conversion
between work pixels, camera pixels and table metres on a given plane height
(robot tops, part tops, the table itself), so parallax is exact everywhere.
"""
from __future__ import annotations

import numpy as np

from arena.models import CameraModel


class PixelMap:
    def __init__(self, camera: CameraModel, scale: int = 1):
        self.camera = camera
        self._centre = None   # camera centre in the table frame, metres (on first use)
        self.scale = int(scale)
        self.width, self.height = int(camera.width), int(camera.height)

    # Work pixels are box-averaged blocks of ``scale`` camera pixels; their
    # centres sit at scale * u + (scale - 1) / 2 in camera pixels.
    def work_to_camera(self, uv) -> np.ndarray:
        uv = np.asarray(uv, float).reshape(-1, 2)
        return uv * self.scale + (self.scale - 1) / 2.0

    def camera_to_work(self, px) -> np.ndarray:
        px = np.asarray(px, float).reshape(-1, 2)
        return (px - (self.scale - 1) / 2.0) / self.scale

    def to_table(self, px, z: float = 0.0) -> np.ndarray:
        px = np.asarray(px, float).reshape(-1, 2)
        if len(px) == 0:
            return np.zeros((0, 2))
        return self.camera.pixel_to_table(px, z)

    def to_pixels(self, xy, z: float = 0.0) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        if len(xy) == 0:
            return np.zeros((0, 2))
        return self.camera.project(np.concatenate([xy, np.full((len(xy), 1), float(z))], axis=1))

    def along_ray(self, xy, z_from: float, z_to: float) -> np.ndarray:
        """Where the pixel rays through table points ``xy`` (N, 2) on the
        plane at height ``z_from`` meet the plane at ``z_to``, metres: every
        ray passes through the camera centre, so no pixel is undistorted
        again."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        if self._centre is None:
            self._centre = np.asarray(self.camera.center, float)
        c = self._centre
        return c[:2] + (xy - c[:2]) * ((z_to - c[2]) / (z_from - c[2]))

    def px_per_m(self, xy=(0.0, 0.0), z: float = 0.0) -> float:
        return 1.0 / self.camera.metres_per_pixel(xy, z)

    def table_grid(self, step: int, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Table xy under a grid of camera pixels every ``step`` pixels,
        sampled at the centres of ``step``-sized blocks; returns (xy (h, w, 2), px)."""
        ys = np.arange(self.height // step) * step + (step - 1) / 2.0
        xs = np.arange(self.width // step) * step + (step - 1) / 2.0
        gx, gy = np.meshgrid(xs, ys)
        px = np.stack([gx, gy], -1).reshape(-1, 2)
        return self.to_table(px, z).reshape(len(ys), len(xs), 2), px.reshape(len(ys), len(xs), 2)
