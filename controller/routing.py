"""Swarm routing between pushes: A* with a potential field, as in the paper.

The swarm is the mover on an 8-connected grid over the table. Other parts and
the walls are obstacles: cells within ``clearance`` of a part are blocked, and
every obstacle point within ``q`` of a cell adds a repulsive term to the cost
of stepping into it,

    cost(step) = length + sum_points 10 * length * (1/d - 1/q)^2,   d < q,

so the path keeps its distance where it can and squeezes past where it must.
Obstacle points are the part outlines and the table edge, sampled at the grid
spacing. The goal is a point behind the part, opposite its next waypoint.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from arena.geometry import nearest_on_edges, points_in_polygon

SQRT2 = math.sqrt(2.0)
_MOVES = tuple((di, dj, SQRT2 if di and dj else 1.0) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj)


@dataclass(frozen=True)
class RoutingParams:
    cell: float = 0.02           # grid spacing (m)
    q: float = 0.4               # reach of the repulsive potential (m)
    gain: float = 10.0           # weight of the potential term
    clearance: float = 0.03      # blocked band around each part (m)
    # Obstacle points closer than this count as this close (m): keeps the
    # potential finite at the edge of the blocked band.
    d_min: float = 0.01


def potential(cells: np.ndarray, points: np.ndarray, q: float, gain: float = 10.0,
              d_min: float = 0.01) -> np.ndarray:
    """Repulsive potential per unit path length at ``cells`` (N, 2) from
    obstacle ``points`` (M, 2): sum over points within ``q`` of gain*(1/d - 1/q)^2."""
    cells = np.asarray(cells, float).reshape(-1, 2)
    points = np.asarray(points, float).reshape(-1, 2)
    if len(points) == 0:
        return np.zeros(len(cells))
    dx = cells[:, 0, None] - points[None, :, 0]
    dy = cells[:, 1, None] - points[None, :, 1]
    d = np.sqrt(dx * dx + dy * dy)
    np.maximum(d, d_min, out=d)
    inv = 1.0 / d - 1.0 / q
    np.maximum(inv, 0.0, out=inv)     # zero beyond q
    return gain * np.einsum("ij,ij->i", inv, inv)


def step_cost(a, b, points: np.ndarray, q: float = 0.4, gain: float = 10.0) -> float:
    """The reference cost of one step from ``a`` to ``b`` (m), potential taken at ``b``."""
    length = float(np.linalg.norm(np.subtract(b, a)))
    return length * (1.0 + float(potential(np.asarray(b, float)[None], points, q, gain)[0]))


def sample_outline(poly: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` (m) along a closed polygon's edges."""
    poly = np.asarray(poly, float)
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
        t = np.arange(n)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)


class Grid:
    """The table as a grid of cell centres, with blocked cells and the
    potential of every cell precomputed for one set of obstacles."""

    def __init__(self, width: float, height: float, obstacles: list[np.ndarray], params: RoutingParams = RoutingParams(),
                 walls: bool = True):
        self.params = p = params
        self.nx = max(2, int(round(width / p.cell)))
        self.ny = max(2, int(round(height / p.cell)))
        self.x0 = -width / 2 + width / self.nx / 2
        self.y0 = -height / 2 + height / self.ny / 2
        self.dx = width / self.nx
        self.dy = height / self.ny
        gx, gy = np.meshgrid(self.x0 + np.arange(self.nx) * self.dx, self.y0 + np.arange(self.ny) * self.dy, indexing="ij")
        self.centres = np.stack([gx, gy], -1)                       # (nx, ny, 2)
        flat = self.centres.reshape(-1, 2)
        blocked = np.zeros(len(flat), bool)
        points = [np.zeros((0, 2))]
        for poly in obstacles:
            poly = np.asarray(poly, float)
            blocked |= points_in_polygon(flat, poly) | (nearest_on_edges(flat, poly)[1] < p.clearance)
            points.append(sample_outline(poly, p.cell))
        parts = np.concatenate(points)
        field = potential(flat, parts, p.q, p.gain, p.d_min)
        if walls:
            # The clearance is no part of the walls' field: one cache entry per table.
            wall_points, wall_field = _walls(width, height, RoutingParams(p.cell, p.q, p.gain, 0.0, p.d_min))
            parts = np.concatenate([parts, wall_points])
            field = field + wall_field
        self.points = parts
        self.blocked = blocked.reshape(self.nx, self.ny)
        self.field = field.reshape(self.nx, self.ny)

    def index(self, xy) -> tuple[int, int]:
        i = int(np.clip(round((xy[0] - self.x0) / self.dx), 0, self.nx - 1))
        j = int(np.clip(round((xy[1] - self.y0) / self.dy), 0, self.ny - 1))
        return i, j

    def centre(self, ij) -> np.ndarray:
        return self.centres[ij[0], ij[1]].copy()

    def nearest_free(self, ij) -> tuple[int, int]:
        if not self.blocked[ij]:
            return ij
        free = np.argwhere(~self.blocked)
        if len(free) == 0:
            return ij
        k = int(np.argmin(np.sum((free - np.array(ij)) ** 2, axis=1)))
        return int(free[k, 0]), int(free[k, 1])

    def astar(self, start, goal) -> list[np.ndarray] | None:
        """Cheapest path of cell centres from ``start`` to ``goal`` (table m).

        A start inside the blocked band leaves it by the cheapest way out (a
        swarm pressed against a part must still get away); a blocked goal is
        moved to the nearest free cell. Returns None if the goal cannot be
        reached."""
        si, sj = self.index(start)
        gi, gj = self.nearest_free(self.index(goal))
        nx, ny = self.nx, self.ny
        step = math.hypot(self.dx, self.dy) / SQRT2
        # Flat Python lists: the search indexes one cell at a time, where
        # numpy scalar access would cost more than the arithmetic.
        field = self.field.ravel().tolist()
        blocked = self.blocked.ravel().tolist()
        s, g = si * ny + sj, gi * ny + gj
        best = {s: 0.0}
        came: dict[int, int] = {}
        heap = [(0.0, 0.0, s)]
        moves = [(di, dj, di * ny + dj, ln * step) for di, dj, ln in _MOVES]
        # No step costs less than its length times (1 + the lowest potential
        # anywhere): distance times that is an admissible heuristic, and much
        # tighter than distance alone where walls and parts raise the field.
        floor = step * (1.0 + float(self.field.min()))
        while heap:
            _, cost, cur = heapq.heappop(heap)
            if cur == g:
                break
            if cost > best.get(cur, math.inf):
                continue
            ci, cj = divmod(cur, ny)
            leaving = blocked[cur]
            for di, dj, dk, length in moves:
                ni, nj = ci + di, cj + dj
                if ni < 0 or nj < 0 or ni >= nx or nj >= ny:
                    continue
                nxt = cur + dk
                # Blocked cells may be left (the start) but not entered.
                if blocked[nxt] and not leaving:
                    continue
                c = cost + length * (1.0 + field[nxt])
                if c < best.get(nxt, math.inf):
                    best[nxt] = c
                    came[nxt] = cur
                    h = math.hypot(ni - gi, nj - gj) * floor
                    heapq.heappush(heap, (c + h, c, nxt))
        if g not in best:
            return None
        path = [g]
        while path[-1] != s:
            path.append(came[path[-1]])
        return [self.centre(divmod(k, ny)) for k in reversed(path)]


@lru_cache(maxsize=8)
def _walls(width: float, height: float, p: RoutingParams) -> tuple[np.ndarray, np.ndarray]:
    """The table edge's obstacle points and their potential on the grid: the
    same for every plan on one table, so computed once."""
    g = Grid(width, height, [], p, walls=False)
    w, h = width / 2, height / 2
    pts = sample_outline(np.array([[-w, -h], [w, -h], [w, h], [-w, h]]), p.cell)
    return pts, potential(g.centres.reshape(-1, 2), pts, p.q, p.gain, p.d_min)


def path_length(path) -> float:
    pts = np.asarray(path, float)
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) if len(pts) > 1 else 0.0


def carrot(path, position, lead: float) -> np.ndarray:
    """The point ``lead`` (m) further along ``path`` than the path point nearest
    ``position``: where the light goes to draw the swarm along the path."""
    pts = np.asarray(path, float)
    if len(pts) == 1:
        return pts[0].copy()
    seg = np.diff(pts, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    ap = np.asarray(position, float) - pts[:-1]
    t = np.clip(np.einsum("ij,ij->i", ap, seg) / np.maximum(seg_len ** 2, 1e-12), 0.0, 1.0)
    near = pts[:-1] + t[:, None] * seg
    k = int(np.argmin(np.linalg.norm(near - position, axis=1)))
    s = float(np.concatenate([[0.0], np.cumsum(seg_len)])[k] + t[k] * seg_len[k]) + lead
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    if s >= cum[-1]:
        return pts[-1].copy()
    m = int(np.searchsorted(cum, s, side="right") - 1)
    f = (s - cum[m]) / max(seg_len[m], 1e-12)
    return pts[m] + f * seg[m]


def staging_point(part_xy, waypoint_xy, behind: float) -> np.ndarray:
    """The point ``behind`` (m) from the part's centre, opposite its waypoint."""
    part_xy = np.asarray(part_xy, float)
    d = np.asarray(waypoint_xy, float) - part_xy
    n = float(np.linalg.norm(d))
    u = d / n if n > 1e-9 else np.array([1.0, 0.0])
    return part_xy - u * behind
