"""Object parts: their outlines, convex pieces, and pymunk bodies that rest on
the table with Coulomb friction.

Part frame (shared with the renderer, sim/render_parts.py): the origin is the
centre of the part's bounding box, x along ``width`` and y along ``height`` of
the config; for L, T and C the centre of mass sits elsewhere (``centroid``).
L, T and C are unions of bars of ``thickness``:

    L: a full-height bar on the left, a bar along the bottom
    T: a full-width bar along the top, a stem down the middle
    C: a full-height bar on the left, bars along the bottom and the top
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk

from arena.config import PartConfig

GRAVITY = 9.81


def _rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _pieces_bbox(shape: str, w: float, h: float, t: float) -> list[np.ndarray]:
    """Convex pieces in bounding-box coordinates ([0, w] x [0, h])."""
    if shape in ("square", "rect"):
        return [_rect(0, 0, w, h)]
    if shape == "L":
        return [_rect(0, 0, t, h), _rect(t, 0, w, t)]
    if shape == "T":
        c = w / 2
        return [_rect(0, h - t, w, h), _rect(c - t / 2, 0, c + t / 2, h - t)]
    if shape == "C":
        return [_rect(0, 0, t, h), _rect(t, 0, w, t), _rect(t, h - t, w, h)]
    raise ValueError(f"unknown part shape {shape!r}")


def _outline_bbox(shape: str, w: float, h: float, t: float) -> np.ndarray:
    if shape in ("square", "rect"):
        return _rect(0, 0, w, h)
    if shape == "L":
        pts = [(0, 0), (w, 0), (w, t), (t, t), (t, h), (0, h)]
    elif shape == "T":
        c = w / 2
        pts = [(c - t / 2, 0), (c + t / 2, 0), (c + t / 2, h - t), (w, h - t), (w, h),
               (0, h), (0, h - t), (c - t / 2, h - t)]
    elif shape == "C":
        pts = [(0, 0), (w, 0), (w, t), (t, t), (t, h - t), (w, h - t), (w, h), (0, h)]
    else:
        raise ValueError(f"unknown part shape {shape!r}")
    return np.array(pts, dtype=float)


def _area_centroid(pieces: list[np.ndarray]) -> tuple[float, np.ndarray]:
    area = 0.0
    moment = np.zeros(2)
    for p in pieces:
        x, y = p[:, 0], p[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        cross = x * yn - xn * y
        a = cross.sum() / 2
        area += a
        moment += np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / 6
    return area, moment / area


@dataclass(frozen=True)
class PartGeometry:
    pieces: tuple[np.ndarray, ...]   # convex polygons (K, 2), part frame, metres, CCW
    outline: np.ndarray              # simple polygon (M, 2), part frame, CCW
    area: float                      # m^2
    centroid: np.ndarray             # centre of mass in the part frame (m)
    mean_radius: float               # mean distance of the area from the centroid (m)


def part_geometry(cfg: PartConfig) -> PartGeometry:
    half = np.array([cfg.width, cfg.height]) / 2
    pieces = [p - half for p in _pieces_bbox(cfg.shape, cfg.width, cfg.height, cfg.thickness)]
    area, c = _area_centroid(pieces)
    outline = _outline_bbox(cfg.shape, cfg.width, cfg.height, cfg.thickness) - half
    return PartGeometry(tuple(pieces), outline, float(area), c, _mean_radius([p - c for p in pieces]))


def _mean_radius(pieces: list[np.ndarray], n: int = 200) -> float:
    """Friction torque of a uniformly pressed part is mu*m*g times this."""
    total, weight = 0.0, 0.0
    for p in pieces:
        (x0, y0), (x1, y1) = p.min(0), p.max(0)
        # Pieces are axis-aligned rectangles: a midpoint grid integrates exactly enough.
        xs = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
        ys = y0 + (np.arange(n) + 0.5) * (y1 - y0) / n
        r = np.hypot(xs[:, None], ys[None, :])
        a = (x1 - x0) * (y1 - y0)
        total += r.mean() * a
        weight += a
    return total / weight


def part_polygons_world(cfg: PartConfig, pose) -> list[np.ndarray]:
    """The convex pieces of a part at ``pose`` (x, y, theta), table frame."""
    from arena.geometry import se2_apply
    return [se2_apply(np.asarray(pose, float), p) for p in part_geometry(cfg).pieces]


def part_mass(cfg: PartConfig) -> float:
    """Mass in kg; ``density`` is per unit table area (kg/m^2)."""
    return cfg.density * part_geometry(cfg).area


def build_part(space: pymunk.Space, cfg: PartConfig, scale: float, index: int) -> pymunk.Body:
    """Add one part to ``space`` (lengths in pymunk units = metres * scale):
    a body of convex polygons, and ground friction as a pivot and a gear joint
    to the static body whose forces are capped at mu*m*g and mu*m*g*r_mean, so
    the table holds the part still unless something pushes harder than that."""
    geo = part_geometry(cfg)
    mass = cfg.density * geo.area
    body = pymunk.Body()
    shapes = []
    for p in geo.pieces:
        s = pymunk.Poly(body, [tuple(v) for v in p * scale])
        s.mass = mass * _poly_area(p) / geo.area
        s.friction = cfg.contact_friction
        shapes.append(s)
    space.add(body, *shapes)
    # Angle first: pymunk turns a body about its centre of mass, which would
    # move the part-frame origin if the position were set before.
    body.angle = cfg.theta
    body.position = (cfg.x * scale, cfg.y * scale)
    body.kb_role = ("part", index)
    g = GRAVITY * scale
    slide = pymunk.PivotJoint(space.static_body, body, (0, 0), tuple(body.center_of_gravity))
    slide.max_bias = 0.0
    slide.max_force = cfg.friction * mass * g
    spin = pymunk.GearJoint(space.static_body, body, 0.0, 1.0)
    spin.max_bias = 0.0
    spin.max_force = cfg.friction * mass * g * geo.mean_radius * scale
    # With max_bias 0 the joints only ever remove velocity (no position
    # error is corrected), and the static body never moves, so its anchor does
    # not matter: the pivot measures the part's velocity at its centre of mass.
    space.add(slide, spin)
    return body


def _poly_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum() / 2)
