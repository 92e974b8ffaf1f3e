"""Pixel rays of a camera model, and planar textures warped through it.

For every pixel the lens distortion is undone once (on a coarse grid, then
interpolated: the distortion field is smooth) and the ray through the pixel is
stored as its table-frame slope ``(ax, ay) = (ray_x, ray_y) / ray_z``. The
point a pixel sees on the plane at height z is then
``xy = C_xy + (z - C_z) * (ax, ay)``, C the camera centre: exact for every
height, so parallax of robot tops and part faces costs nothing extra.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from arena.models import CameraModel


class RayMap:
    """Per-pixel ray slopes of one camera model (distorted image pixels)."""

    def __init__(self, model: CameraModel, step: int = 8):
        self.model = model
        self.width, self.height = int(model.width), int(model.height)
        self.step = int(step)
        # Grid nodes from one step before the first pixel to two past the last,
        # so cubic interpolation always has its four neighbours.
        nx = math.ceil((self.width - 1) / step) + 4
        ny = math.ceil((self.height - 1) / step) + 4
        gu, gv = np.meshgrid((np.arange(nx) - 1.0) * step, (np.arange(ny) - 1.0) * step)
        ax, ay = self._exact(gu.ravel(), gv.ravel())
        valid = np.isfinite(ax) & np.isfinite(ay)
        self._coarse = [np.where(valid, ax, 0.0).reshape(ny, nx), np.where(valid, ay, 0.0).reshape(ny, nx),
                        valid.reshape(ny, nx).astype(float)]
        self.center = model.center
        self._full: tuple[np.ndarray, np.ndarray] | None = None
        self._blocks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._full2: np.ndarray | None = None

    def _exact(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        n = self.model.undistort(np.stack([np.ravel(u), np.ravel(v)], 1))
        rays = np.concatenate([n, np.ones((len(n), 1))], 1) @ self.model.R  # R.T @ ray per row
        rz = rays[:, 2]
        # Rays that never come down to the table are invalid.
        with np.errstate(divide="ignore", invalid="ignore"):
            ax = np.where(rz < -1e-9, rays[:, 0] / rz, np.nan)
            ay = np.where(rz < -1e-9, rays[:, 1] / rz, np.nan)
        return ax, ay

    def slopes_at(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Exact ray slopes at scattered (distorted) pixel positions, any shape."""
        u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
        ax, ay = self._exact(u, v)
        return ax.reshape(u.shape), ay.reshape(u.shape)

    def _weights(self, x: np.ndarray, n: int) -> np.ndarray:
        """Cubic (Catmull-Rom) interpolation matrix from grid nodes to positions x."""
        g = x / self.step + 1.0
        i = np.floor(g).astype(int)
        t = g - i
        w = np.stack([((-t + 2) * t - 1) * t / 2, ((3 * t - 5) * t * t + 2) / 2,
                      ((-3 * t + 4) * t + 1) * t / 2, (t - 1) * t * t / 2], 1)
        M = np.zeros((len(x), n))
        rows = np.arange(len(x))
        for k in range(4):
            np.add.at(M, (rows, np.clip(i - 1 + k, 0, n - 1)), w[:, k])
        return M

    def slopes_grid(self, us, vs) -> tuple[np.ndarray, np.ndarray]:
        """Slopes on the grid of pixel columns ``us`` x rows ``vs``: (len(vs), len(us)) float32.

        Interpolated (separable cubic) from the exact coarse grid; the error is
        far below 0.01 px for any lens OpenCV models well.
        """
        Wu = self._weights(np.asarray(us, float), self._coarse[0].shape[1])
        Wv = self._weights(np.asarray(vs, float), self._coarse[0].shape[0])
        ax, ay, ok = (Wv @ c @ Wu.T for c in self._coarse)
        bad = ok < 0.999
        ax[bad] = np.nan
        ay[bad] = np.nan
        return ax.astype(np.float32), ay.astype(np.float32)

    def full(self) -> tuple[np.ndarray, np.ndarray]:
        """Slopes for every pixel, (H, W) float32 each (computed once)."""
        if self._full is None:
            self._full = self.slopes_grid(np.arange(self.width), np.arange(self.height))
        return self._full

    def full2(self) -> np.ndarray:
        """Slopes for every pixel as one (H, W, 2) float32 array (for cv2.transform)."""
        if self._full2 is None:
            ax, ay = self.full()
            self._full2 = np.ascontiguousarray(np.dstack([ax, ay]))
        return self._full2

    def plane_affine(self, z: float, table_to_target) -> np.ndarray:
        """2x3 affine taking a pixel's slopes (ax, ay) to ``table_to_target`` (2x3
        affine of table xy) of the point it sees on the plane at height z."""
        dz = z - self.center[2]
        A = np.asarray(table_to_target, float).reshape(2, 3)
        L = A[:, :2]
        return np.column_stack([L * dz, L @ self.center[:2] + A[:, 2]])

    def block_slopes(self, block: int) -> tuple[np.ndarray, np.ndarray]:
        """Slopes at the centres of block x block pixel tiles (where cv2.resize by
        ``block`` puts its source samples): (ceil(H/block), ceil(W/block)), float64."""
        if block not in self._blocks:
            us = np.arange(math.ceil(self.width / block)) * block + (block - 1) / 2
            vs = np.arange(math.ceil(self.height / block)) * block + (block - 1) / 2
            ax, ay = self.slopes_grid(us, vs)
            self._blocks[block] = (ax.astype(float), ay.astype(float))
        return self._blocks[block]

    def block_slopes2(self, block: int) -> np.ndarray:
        """:meth:`block_slopes` as one (h, w, 2) float32 array (for cv2.transform)."""
        key = -block
        if key not in self._blocks:
            bx, by = self.block_slopes(block)
            self._blocks[key] = np.ascontiguousarray(np.dstack([bx, by]).astype(np.float32))
        return self._blocks[key]

    def table_xy(self, ax, ay, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Table point seen along the given slopes on the plane at height z."""
        dz = z - self.center[2]
        if isinstance(ax, np.ndarray) and ax.dtype == np.float32:
            return np.float32(self.center[0]) + np.float32(dz) * ax, np.float32(self.center[1]) + np.float32(dz) * ay
        return self.center[0] + dz * ax, self.center[1] + dz * ay

    def project_outline(self, pts_xy: np.ndarray, z: float) -> np.ndarray:
        """Table points (N, 2) at height z -> distorted pixels (N, 2)."""
        pts = np.asarray(pts_xy, float).reshape(-1, 2)
        return self.model.project(np.concatenate([pts, np.full((len(pts), 1), z)], 1))


def warp_plane(camera: CameraModel | RayMap, texture: np.ndarray, texture_to_table, z: float = 0.0, *,
               background: np.ndarray | None = None, supersample: int = 2,
               interpolation: int = cv2.INTER_LINEAR, band_rows: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """Render a planar texture lying at height ``z`` as the camera sees it.

    ``texture``: (h, w) or (h, w, C) uint8 or float32 image. ``texture_to_table``:
    3x3 homography taking texture pixel coordinates (column, row, 1), pixel
    centres at integers, to table-frame (x, y, 1) metres on that plane; an
    affine 2x3 is accepted too. The lens distortion of the model is applied
    exactly (through the model's own undistortion). ``supersample`` renders
    s x s samples per pixel and box-averages them, which keeps fine patterns
    (chessboard corners, marker edges) free of aliasing.

    Returns ``(image, coverage)``: image (H, W[, C]) in the texture's dtype,
    composited over ``background`` (same shape) when given, else over zeros;
    coverage (H, W) float32 in [0, 1], the fraction of each pixel the texture
    covers.
    """
    rm = camera if isinstance(camera, RayMap) else RayMap(camera)
    T = np.asarray(texture_to_table, float)
    if T.shape == (2, 3):
        T = np.vstack([T, [0.0, 0.0, 1.0]])
    if T.shape != (3, 3):
        raise ValueError(f"texture_to_table must be 3x3 or 2x3, got shape {T.shape}")
    Ti = np.linalg.inv(T)
    tex = np.asarray(texture)
    squeeze = tex.ndim == 2
    tex3 = tex[..., None] if squeeze else tex
    ch = tex3.shape[2]
    src = np.concatenate([tex3.astype(np.float32), np.ones(tex3.shape[:2] + (1,), np.float32)], 2)
    s = max(1, int(supersample))
    W, H = rm.width, rm.height
    out = np.zeros((H, W, ch), np.float32)
    cov = np.zeros((H, W), np.float32)
    us = (np.arange(W * s, dtype=np.float32) + 0.5) / s - 0.5
    for r0 in range(0, H, band_rows):
        r1 = min(H, r0 + band_rows)
        vs = (np.arange(r0 * s, r1 * s, dtype=np.float32) + 0.5) / s - 0.5
        ax, ay = rm.slopes_grid(us, vs)
        X, Y = rm.table_xy(ax, ay, z)
        den = Ti[2, 0] * X + Ti[2, 1] * Y + Ti[2, 2]
        mx = ((Ti[0, 0] * X + Ti[0, 1] * Y + Ti[0, 2]) / den).astype(np.float32)
        my = ((Ti[1, 0] * X + Ti[1, 1] * Y + Ti[1, 2]) / den).astype(np.float32)
        bad = ~np.isfinite(mx) | ~np.isfinite(my)
        mx[bad] = -1e6
        my[bad] = -1e6
        samp = _remap_channels(src, mx, my, interpolation)
        if s > 1:
            samp = cv2.resize(samp, (W, r1 - r0), interpolation=cv2.INTER_AREA)
        samp = samp.reshape(r1 - r0, W, ch + 1)
        out[r0:r1] = samp[..., :ch]
        cov[r0:r1] = samp[..., ch]
    np.clip(cov, 0.0, 1.0, out=cov)
    if background is not None:
        bg = np.asarray(background, np.float32).reshape(H, W, ch)
        out = out + bg * (1.0 - cov[..., None])
    if np.issubdtype(tex.dtype, np.integer):
        info = np.iinfo(tex.dtype)
        out = np.clip(np.rint(out), info.min, info.max).astype(tex.dtype)
    else:
        out = out.astype(tex.dtype)
    return (out[..., 0] if squeeze else out), cov


def _remap_channels(src: np.ndarray, mx: np.ndarray, my: np.ndarray, interpolation: int) -> np.ndarray:
    """cv2.remap for any channel count (OpenCV handles at most 4 at once)."""
    parts = [cv2.remap(src[..., i:i + 4], mx, my, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
             for i in range(0, src.shape[2], 4)]
    parts = [p[..., None] if p.ndim == 2 else p for p in parts]
    return np.concatenate(parts, 2) if len(parts) > 1 else parts[0]
