"""Object parts as pymunk bodies that rest on the table with Coulomb friction.

Shapes and the part frame come from arena.shapes (origin at the centre of the
part's bounding box; for L, T and C the centre of mass sits elsewhere,
``PartGeometry.centroid``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk

from arena.config import PartConfig
from arena.shapes import part_outline, part_pieces

GRAVITY = 9.81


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
    pieces = part_pieces(cfg)
    area, c = _area_centroid(pieces)
    outline = part_outline(cfg)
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
