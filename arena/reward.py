"""The paper's per-action reward for pushing a part with a translation/rotation
ratio ``w``: the one definition, used by the twin's env and the learning code.

``dx``/``dy`` are the part's translation along/across the push direction (m),
``dtheta`` its counter-clockwise rotation (rad), during one action. ``w = 0``
rewards pure +x translation, ``w = 1`` pure counter-clockwise rotation; the
(dtheta, dx) pair is rotated by ``w pi/2`` so the wanted motion lies along
dx', a1 in [0, 1] measures how far the motion points off that direction, and
backwards motion costs 30 per metre. Vectorised; scalars in, a float out.
"""
from __future__ import annotations

import numpy as np

__all__ = ["push_reward"]


def push_reward(dx, dy, dtheta, w):
    """Reward of one action (dimensionless); see the module docstring."""
    dx = np.asarray(dx, dtype=np.float64)
    dy = np.asarray(dy, dtype=np.float64)
    dtheta = np.asarray(dtheta, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    if not np.all((w >= 0) & (w <= 1)):
        raise ValueError(f"w must be within [0, 1], got {w}")
    phi = w * np.pi / 2
    # rotate the vector (dtheta, dx) counter-clockwise by phi: at w=1 dx' = dtheta
    dth_r = dtheta * np.cos(phi) - dx * np.sin(phi)
    dx_r = dtheta * np.sin(phi) + dx * np.cos(phi)
    a1 = np.abs(np.arctan(dth_r / (dx_r + 1e-6)) / (np.pi / 2)) ** 0.5
    sgn = np.sign(dx_r)
    r = (1 - a1) ** 2 * 100 * (dx_r ** 2 + dth_r ** 2) ** 0.3 * (sgn + 1) + (sgn - 1) * dx_r * (-30)
    r = r - 0.5 * np.abs(dy)
    return r if r.ndim else float(r)
