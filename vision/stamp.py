"""Discs stamped into a mask around many centres at once, compiled.

A robot's disc (and its shadow) in a work-resolution mask: a dilation of
the centres' pixels by a disc costs the same whatever the number of robots;
a stamp costs only the discs' pixels, one run of pixels per row of the
disc. Compiles on first use and caches next to this file.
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
