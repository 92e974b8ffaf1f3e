"""Masks at the work resolutions, compiled.

- Robot discs (and their shadows) around many centres: a dilation of the
  centres' pixels by a disc costs the same whatever the number of robots; a
  stamp costs only the discs' pixels, one run of pixels per row of the disc.
- Light cells free of clipped pixels, read only at the cells a caller asks
  about: a dilation of the whole detection image and a strided pick of it
  cost a millisecond at 1024 x 1024 for the few thousand cells the lamp fit
  can use.

Compiles on first use and caches next to this file.
"""
from __future__ import annotations

import functools
import math

import cv2
import numpy as np
from numba import njit


@njit(cache=True)
def _stamp(m, px, py, dy, lo, hi):
    h, w = m.shape
    for i in range(px.shape[0]):
        for r in range(dy.shape[0]):
            y = py[i] + dy[r]
            if y < 0 or y >= h:
                continue
            x0 = max(px[i] + lo[r], 0)
            x1 = min(px[i] + hi[r], w - 1)
            for x in range(x0, x1 + 1):
                m[y, x] = 1


def disc_kernel(r: float) -> np.ndarray:
    """The disc of radius ``r`` pixels as a dilation kernel: an ellipse
    (cv2.MORPH_ELLIPSE) 2 ceil(r) + 1 pixels across."""
    k = 2 * int(math.ceil(r)) + 1
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


@functools.lru_cache(maxsize=16)
def _disc_runs(r: float):
    """Row offsets and first / last column offsets of ``disc_kernel(r)``."""
    kernel = disc_kernel(r)
    k = kernel != 0
    rows = np.flatnonzero(k.any(axis=1))
    k = k[rows]
    lo = np.argmax(k, axis=1)
    hi = k.shape[1] - 1 - np.argmax(k[:, ::-1], axis=1)
    c = kernel.shape[0] // 2
    return (rows - c).astype(np.int64), (lo - c).astype(np.int64), (hi - c).astype(np.int64)


def stamp_discs(mask: np.ndarray, centres: np.ndarray, r: float) -> np.ndarray:
    """Set ``mask`` to 1 on the disc of radius ``r`` pixels around each of
    ``centres``: what ``cv2.dilate`` of the centres' pixels by
    ``disc_kernel(r)`` gives.

    Parameters
    ----------
    mask : (h, w) uint8
        Written in place.
    centres : (N, 2) int
        Pixel (column, row) of each centre.
    r : float
        Disc radius, pixels.

    Returns
    -------
    (h, w) uint8
        ``mask``.
    """
    dy, lo, hi = _disc_runs(float(r))
    c = np.asarray(centres, np.int64).reshape(-1, 2)
    _stamp(mask, np.ascontiguousarray(c[:, 0]), np.ascontiguousarray(c[:, 1]), dy, lo, hi)
    return mask


@njit(cache=True)
def _cells_below(img, rows, cols, s, limit):
    h, w = img.shape
    out = np.empty(rows.shape[0], np.bool_)
    for n in range(rows.shape[0]):
        y0, x0 = s * rows[n], s * cols[n]
        y1, x1 = min(y0 + s, h - 1), min(x0 + s, w - 1)
        ok = True
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                if img[y, x] >= limit:
                    ok = False
                    break
            if not ok:
                break
        out[n] = ok
    return out


def cells_below(img: np.ndarray, cells: np.ndarray, grid_w: int, s: int, limit: int) -> np.ndarray:
    """For cells of a grid ``s`` times coarser than ``img``, whether every
    pixel of the cell's window is below ``limit``: the window is the
    (s + 1) x (s + 1) block from pixel (s i, s j), i.e. what
    ``cv2.dilate(img, rect(s + 1))[s // 2::s, s // 2::s] < limit`` reads there
    (pixels beyond the image are no part of a window).

    Parameters
    ----------
    img : (H, W) uint8
        The fine image.
    cells : (N,) int
        Flat indices of the cells, in a grid of ``grid_w`` columns.
    grid_w : int
        Columns of the cell grid.
    s : int
        Grid step, pixels (>= 1).
    limit : int
        Grey level at and above which a pixel is clipped.

    Returns
    -------
    (N,) bool
    """
    cells = np.asarray(cells, np.int64)
    return _cells_below(np.ascontiguousarray(img), cells // grid_w, cells % grid_w, int(s), int(limit))
