"""The paper's per-action reward for a translation/rotation ratio ``w``.

``dx``/``dy`` are the part's translation along/across the push direction (m),
``dtheta`` its counter-clockwise rotation (rad).  ``w = 0`` rewards pure +x
translation, ``w = 1`` pure counter-clockwise rotation.  Vectorised.
"""
from __future__ import annotations

import numpy as np

__all__ = ["paper_reward"]


def paper_reward(dx, dy, dtheta, w):
    dx = np.asarray(dx, dtype=np.float64)
    dy = np.asarray(dy, dtype=np.float64)
    dtheta = np.asarray(dtheta, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    if np.any((w < 0) | (w > 1)):
        raise ValueError(f"w must lie in [0, 1], got {w}")
    phi = w * np.pi / 2
    # rotate the vector (dtheta, dx) counter-clockwise by phi: at w=1 dx' = dtheta
    dth_r = dtheta * np.cos(phi) - dx * np.sin(phi)
    dx_r = dtheta * np.sin(phi) + dx * np.cos(phi)
    a1 = np.abs(np.arctan(dth_r / (dx_r + 1e-6)) / (np.pi / 2)) ** 0.5
    sgn = np.sign(dx_r)
    R = (1 - a1) ** 2 * 100 * (dx_r ** 2 + dth_r ** 2) ** 0.3 * (sgn + 1) + (sgn - 1) * dx_r * (-30)
    r = R - 0.5 * np.abs(dy)
    return r if r.ndim else float(r)
