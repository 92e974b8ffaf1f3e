"""Table frame and SE(2) helpers.

The table frame has its origin at the table centre, x to the right, y up, z
towards the camera; angles are counter-clockwise and wrapped to (-pi, pi].
Poses are arrays ``(x, y, theta)``; every function broadcasts over leading axes.
"""
from __future__ import annotations

import numpy as np


def wrap_angle(a):
    """Wrap angles to (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    # mod maps +pi to -pi; the convention keeps +pi.
    w = np.where(w <= -np.pi, w + 2.0 * np.pi, w)
    return w if w.ndim else float(w)


def rot2(theta):
    """2x2 rotation matrices, shape (..., 2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def se2_compose(a, b):
    """Pose a followed by pose b expressed in a's frame: a ∘ b."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], -1)


def se2_invert(p):
    p = np.asarray(p, dtype=float)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = -(c * p[..., 0] + s * p[..., 1])
    y = -(-s * p[..., 0] + c * p[..., 1])
    return np.stack([x, y, wrap_angle(-p[..., 2])], -1)


def se2_apply(pose, pts):
    """Map points (N, 2) given in the pose's frame into the parent frame."""
    pose = np.asarray(pose, dtype=float)
    pts = np.asarray(pts, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    x = pose[..., 0, None] + c[..., None] * pts[..., 0] - s[..., None] * pts[..., 1]
    y = pose[..., 1, None] + s[..., None] * pts[..., 0] + c[..., None] * pts[..., 1]
    return np.stack([x, y], -1)


def se2_apply_inverse(pose, pts):
    """Map points (N, 2) from the parent frame into the pose's frame."""
    pose = np.asarray(pose, dtype=float)
    pts = np.asarray(pts, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    dx = pts[..., 0] - pose[..., 0, None]
    dy = pts[..., 1] - pose[..., 1, None]
    return np.stack([c[..., None] * dx + s[..., None] * dy, -s[..., None] * dx + c[..., None] * dy], -1)


def points_in_polygon(pts, poly):
    """Boolean mask of points (N, 2) inside a simple polygon (M, 2) (even-odd rule)."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    poly = np.asarray(poly, dtype=float)
    x, y = pts[:, 0:1], pts[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.count_nonzero(crosses & (x < xint), axis=1) % 2 == 1


def nearest_on_edges(pts, poly):
    """For points (N, 2): the nearest point on the polygon's boundary and the distance to it."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    a = np.asarray(poly, dtype=float)
    ab = np.roll(a, -1, axis=0) - a
    ap = pts[:, None, :] - a[None]
    t = np.clip(np.einsum("nmk,mk->nm", ap, ab) / np.einsum("mk,mk->m", ab, ab), 0.0, 1.0)
    proj = a[None] + t[..., None] * ab[None]
    d2 = np.sum((pts[:, None, :] - proj) ** 2, -1)
    k = np.argmin(d2, axis=1)
    idx = np.arange(len(pts))
    return proj[idx, k], np.sqrt(d2[idx, k])


def clamp_to_polygon(pts, poly):
    """Nearest point inside a simple polygon; returns (clamped, was_outside)."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    inside = points_in_polygon(pts, poly)
    nearest, _ = nearest_on_edges(pts, poly)
    return np.where(inside[:, None], pts, nearest), ~inside


def goal_errors(pose, goal):
    """Position error (m, goal minus pose, shape (..., 2)) and heading error
    (rad, wrapped) of part poses ``(x, y, theta)`` against a goal pose."""
    pose = np.asarray(pose, dtype=float)
    goal = np.asarray(goal, dtype=float)
    return goal[..., :2] - pose[..., :2], wrap_angle(goal[..., 2] - pose[..., 2])


def at_goal(pose, goal, position_tolerance: float, angle_tolerance: float):
    """Whether a part pose is within ``position_tolerance`` (m) and
    ``angle_tolerance`` (rad) of the goal pose: the one definition of "at goal"."""
    e_pos, e_rot = goal_errors(pose, goal)
    ok = (np.linalg.norm(e_pos, axis=-1) <= position_tolerance) & (np.abs(e_rot) <= angle_tolerance)
    return bool(ok) if np.ndim(ok) == 0 else ok
