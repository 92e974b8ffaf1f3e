"""The nearest point within a small radius, for a few thousand points.

Matching a tracked position to the detection it came from looks a few
millimetres around it. Points sorted by x, each query scans only the
points whose x is within the radius of its own: compiled, a thousand
queries take microseconds, where building a k-d tree every frame took a
millisecond. Compiles on first use and caches next to this file.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _nearest(px, py, qx, qy, radius):
    order = np.argsort(px)
    xs = px[order]
    r2 = radius * radius
    out = np.full(qx.shape[0], -1, np.int64)
    for i in range(qx.shape[0]):
        x, y = qx[i], qy[i]
        best = r2
        j = np.searchsorted(xs, x - radius)
        while j < xs.shape[0] and xs[j] < x + radius:
            p = order[j]
            d2 = (px[p] - x) ** 2 + (py[p] - y) ** 2
            if d2 < best:
                best = d2
                out[i] = p
            j += 1
    return out


def nearest_within(points: np.ndarray, queries: np.ndarray, radius: float) -> np.ndarray:
    """For each query, the index of the nearest point closer than ``radius``.

    Parameters
    ----------
    points : (N, 2) float
        The points (table metres, or any unit shared with ``radius``).
    queries : (M, 2) float
        Where to look.
    radius : float
        Search radius, > 0.

    Returns
    -------
    (M,) int64
        Index into ``points``, -1 where none is closer than ``radius``.
    """
    points = np.asarray(points, np.float64).reshape(-1, 2)
    queries = np.asarray(queries, np.float64).reshape(-1, 2)
    if not len(points) or not len(queries):
        return np.full(len(queries), -1, np.int64)
    return _nearest(np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1]),
                    np.ascontiguousarray(queries[:, 0]), np.ascontiguousarray(queries[:, 1]), float(radius))
