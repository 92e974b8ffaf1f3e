"""The paper's (2016) per-action reward for pushing a part with a
translation/rotation ratio w: w = 0 rewards pure +x translation, w = 1 pure
counter-clockwise rotation, values between a mix of the two."""
from __future__ import annotations

import math


def push_reward(dx: float, dy: float, dtheta: float, w: float) -> float:
    """``dx``, ``dy`` (m) and ``dtheta`` (rad): the part's displacement during
    one action, world axes. The (dtheta, dx) pair is rotated by w*pi/2 so that
    the wanted motion lies along dx'; a1 in [0, 1] measures how far the motion
    points off that direction; backwards motion costs 30 per metre."""
    if not 0.0 <= w <= 1.0:
        raise ValueError(f"w must be within [0, 1], got {w}")
    dx, dy, dtheta = float(dx), float(dy), float(dtheta)
    phi = w * math.pi / 2
    c, s = math.cos(phi), math.sin(phi)
    dth_r = c * dtheta - s * dx
    dx_r = s * dtheta + c * dx
    a1 = abs(math.atan(dth_r / (dx_r + 1e-6)) / (math.pi / 2)) ** 0.5
    sgn = float((dx_r > 0) - (dx_r < 0))
    r = (1 - a1) ** 2 * 100 * (dx_r ** 2 + dth_r ** 2) ** 0.3 * (sgn + 1) + (sgn - 1) * dx_r * (-30)
    return r - 0.5 * abs(dy)
