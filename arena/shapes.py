"""Part geometry in the part's own frame.

The part frame has its origin at the centre of the part's bounding box, x
along the config's ``width`` and y along its ``height``; a part's pose
``(x, y, theta)`` is the pose of this frame on the table. For the square and
the rectangle that is also the centre of mass; for L, T and C the centre of
mass is ``part_centroid``. Shapes are unions of axis-aligned bars of
``thickness``, so physics can use the convex pieces and vision and drawing the
outline:

    L: a full-height bar on the left, a bar along the bottom
    T: a full-width bar along the top, a stem down the middle
    C: a full-height bar on the left, bars along the bottom and the top
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from .config import PartConfig


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def _pieces_raw(shape: str, w: float, h: float, t: float) -> list[np.ndarray]:
    if shape in ("square", "rect"):
        return [_box(0, 0, w, h)]
    if shape == "L":
        return [_box(0, 0, t, h), _box(t, 0, w, t)]
    if shape == "T":
        return [_box(0, h - t, w, h), _box((w - t) / 2, 0, (w + t) / 2, h - t)]
    if shape == "C":
        return [_box(0, 0, t, h), _box(t, h - t, w, h), _box(t, 0, w, t)]
    raise ValueError(f"unknown part shape {shape!r}")


def _outline_raw(shape: str, w: float, h: float, t: float) -> np.ndarray:
    if shape in ("square", "rect"):
        return _box(0, 0, w, h)
    if shape == "L":
        return np.array([[0, 0], [w, 0], [w, t], [t, t], [t, h], [0, h]], float)
    if shape == "T":
        a, b = (w - t) / 2, (w + t) / 2
        return np.array([[a, 0], [b, 0], [b, h - t], [w, h - t], [w, h], [0, h], [0, h - t], [a, h - t]], float)
    if shape == "C":
        return np.array([[0, 0], [w, 0], [w, t], [t, t], [t, h - t], [w, h - t], [w, h], [0, h]], float)
    raise ValueError(f"unknown part shape {shape!r}")


@lru_cache(maxsize=256)
def _geometry(shape: str, w: float, h: float, t: float):
    pieces = _pieces_raw(shape, w, h, t)
    areas = np.array([np.prod(p.max(0) - p.min(0)) for p in pieces])
    centres = np.array([p.mean(0) for p in pieces])
    half = np.array([w, h]) / 2
    com = (areas[:, None] * centres).sum(0) / areas.sum() - half
    return tuple(p - half for p in pieces), _outline_raw(shape, w, h, t) - half, float(areas.sum()), com


def part_pieces(part: PartConfig) -> list[np.ndarray]:
    """Convex pieces (each (4, 2), counter-clockwise) in the part frame."""
    return [p.copy() for p in _geometry(part.shape, part.width, part.height, part.thickness)[0]]


def part_outline(part: PartConfig) -> np.ndarray:
    """The outline polygon (M, 2), counter-clockwise, in the part frame."""
    return _geometry(part.shape, part.width, part.height, part.thickness)[1].copy()


def part_area(part: PartConfig) -> float:
    return _geometry(part.shape, part.width, part.height, part.thickness)[2]


def part_centroid(part: PartConfig) -> np.ndarray:
    """Centre of mass (2,) in the part frame."""
    return _geometry(part.shape, part.width, part.height, part.thickness)[3].copy()


def part_radius(part: PartConfig) -> float:
    """Radius of the circle about the frame origin that holds the whole part."""
    return float(np.max(np.linalg.norm(part_outline(part), axis=1)))


def outline_on_table(part: PartConfig, pose) -> np.ndarray:
    pose = np.asarray(pose, float)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    o = part_outline(part)
    return np.c_[pose[0] + c * o[:, 0] - s * o[:, 1], pose[1] + s * o[:, 0] + c * o[:, 1]]


def marker_layout(part: PartConfig, marker_size: float = 0.0) -> tuple[np.ndarray, float]:
    """Where a part's ArUco marker is printed: centre (2,) in the part frame
    and side length (black border included).

    Squares and rectangles carry it in the middle; L, T and C on the thickest
    solid spot: the corner of an L, the middle of a T's top bar, the middle of
    a C's back. ``marker_size`` <= 0 picks the largest size that fits well.
    """
    w, h, t = part.width / 2, part.height / 2, part.thickness
    if part.shape in ("square", "rect"):
        c = np.zeros(2)
        auto = min(0.45 * min(part.width, part.height), 0.08)
    else:
        c = {"L": np.array([-w + t / 2, -h + t / 2]), "T": np.array([0.0, h - t / 2]),
             "C": np.array([-w + t / 2, 0.0])}[part.shape]
        auto = 0.7 * t
    return c, float(marker_size if marker_size > 0 else auto)
