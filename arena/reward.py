"""The paper's per-action reward for pushing a part with a translation/rotation
ratio ``w``: the one definition, used by the twin's env and the learning code.

``dx``/``dy`` are the part's translation along/across the push direction (m),
``dtheta`` its counter-clockwise rotation (rad), during one action. ``w = 0``
rewards pure +x translation, ``w = 1`` pure counter-clockwise rotation; the
(dtheta, dx) pair is rotated by ``w pi/2`` so the wanted motion lies along
dx', a1 in [0, 1] measures how far the motion points off that direction, and
backwards motion costs 30 per metre. Vectorised; scalars in, a float out.
:func:`push_rewards` is the same formula over a batch of episodes, to the
bit of one call each (the twin's batched env against its single one).
"""
from __future__ import annotations

import numpy as np

__all__ = ["push_reward", "push_rewards"]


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


def push_rewards(delta: np.ndarray, w: float) -> np.ndarray:
    """:func:`push_reward` of every row of ``delta``, the same
    floats as one call a row (what the single env gets).

    One call a row costs 30 to 160 us, a sixth of a batched arena's step.
    Here the elementwise ufuncs (products, sums, the arctangent, abs, sign)
    run over the whole batch: numpy's loops give an element the same bits
    whatever the array's length. The powers are the exception: a numpy
    scalar's ``**`` is libm's ``pow``, an array's ``**`` is a square root
    or a vectorised pow that differs in the last bit, so they are taken one
    Python float at a time, which is libm's ``pow`` again.

    Parameters
    ----------
    delta : numpy.ndarray
        (k, 3) the part's displacement per episode: dx, dy (m), dtheta (rad).
    w : float
        Translation/rotation ratio in [0, 1].

    Returns
    -------
    numpy.ndarray
        (k,) rewards (dimensionless).
    """
    if not 0.0 <= w <= 1.0:
        raise ValueError(f"w must be within [0, 1], got {w}")
    # push_reward's order of operations, expression by expression
    phi = np.asarray(w, dtype=np.float64) * np.pi / 2
    cos, sin = np.cos(phi), np.sin(phi)
    dx, dy, dtheta = delta[:, 0], delta[:, 1], delta[:, 2]
    dth_r = dtheta * cos - dx * sin
    dx_r = dtheta * sin + dx * cos
    turn = np.abs(np.arctan(dth_r / (dx_r + 1e-6)) / (np.pi / 2))
    sgn = np.sign(dx_r)
    side = 0.5 * np.abs(dy)
    out = np.empty(len(delta))
    for i, (t, xr, tr, sg, sd) in enumerate(zip(turn.tolist(), dx_r.tolist(), dth_r.tolist(), sgn.tolist(),
                                                 side.tolist())):
        a1 = t ** 0.5
        r = (1 - a1) ** 2 * 100 * (xr ** 2 + tr ** 2) ** 0.3 * (sg + 1) + (sg - 1) * xr * (-30)
        out[i] = r - sd
    return out
