"""The safety filter that sits in front of every backend.

It takes commanded targets and produces the output the hardware actually gets:
targets outside the table polygon are clamped onto it (and reported), the
output moves towards the target no faster than ``max_speed`` m/s and stays
inside the polygon on the way, intensity rises no faster than
``intensity_rate`` per second (it may always fall at once: dark is safe), and
non-finite numbers are rejected before they reach anything.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from arena.geometry import clamp_to_polygon
from arena.light_config import SafetyConfig

_EPS = 1e-12


class UnsafeCommand(ValueError):
    """A command the filter refuses outright (NaN, inf)."""


def _edges(poly: np.ndarray):
    a = poly
    b = np.roll(poly, -1, axis=0)
    return a, b


def inside(poly: np.ndarray, pts) -> np.ndarray:
    """Crossing-number test, vectorised over points (N, 2)."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    a, b = _edges(poly)
    px, py = pts[:, 0:1], pts[:, 1:2]
    ay, by = a[:, 1][None], b[:, 1][None]
    ax, bx = a[:, 0][None], b[:, 0][None]
    straddle = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = ax + (py - ay) * (bx - ax) / (by - ay)
    return np.count_nonzero(straddle & (px < xc), axis=1) % 2 == 1


def boundary_distance(poly: np.ndarray, pts, with_edge: bool = False):
    """Distance from each point to the polygon outline and the nearest outline
    point (and, with ``with_edge``, the index of the edge it lies on)."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    a, b = _edges(poly)
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), _EPS)
    ap = pts[:, None, :] - a[None]
    t = np.clip(np.einsum("nij,ij->ni", ap, ab) / L2, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    d = np.linalg.norm(pts[:, None, :] - q, axis=2)
    k = np.argmin(d, axis=1)
    idx = np.arange(len(pts))
    if with_edge:
        return d[idx, k], q[idx, k], k
    return d[idx, k], q[idx, k]


def _segment_params(poly: np.ndarray, p: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Parameters t in (0, 1) where p + t d crosses an edge of the polygon."""
    a, b = _edges(poly)
    e = b - a
    den = d[0] * e[:, 1] - d[1] * e[:, 0]
    ok = np.abs(den) > _EPS
    w = a - p
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
        u = (w[:, 0] * d[1] - w[:, 1] * d[0]) / den
    hit = ok & (t > 1e-12) & (t < 1.0) & (u >= -1e-12) & (u <= 1.0 + 1e-12)
    return np.sort(t[hit])


def travel_inside(poly: np.ndarray, p: np.ndarray, q: np.ndarray, tol: float = 1e-9) -> float:
    """Largest fraction of the segment p -> q that stays inside the polygon."""
    d = q - p
    if float(np.hypot(*d)) < _EPS:
        return 1.0
    ts = np.concatenate([[0.0], _segment_params(poly, p, d), [1.0]])
    for t0, t1 in zip(ts[:-1], ts[1:]):
        if t1 - t0 < 1e-15:
            continue
        mid = p + 0.5 * (t0 + t1) * d
        if not inside(poly, mid)[0] and boundary_distance(poly, mid)[0][0] > tol:
            return float(t0)
    return 1.0


@dataclass(frozen=True)
class FilterOutput:
    x: float
    y: float
    intensity: float
    radius: float
    clamped: bool
    settled: bool  # the output has reached the (clamped) target


class SafetyFilter:
    def __init__(self, cfg: SafetyConfig):
        self.cfg = cfg
        self.poly = np.asarray(cfg.bound, float).reshape(-1, 2)
        if len(self.poly) < 3:
            raise ValueError("the safety bound needs at least 3 corners")
        self.target: np.ndarray | None = None
        self.target_intensity = 0.0
        self.radius = cfg.min_radius
        self.clamped = False
        self.pos: np.ndarray | None = None
        self.intensity = 0.0
        self._t: float | None = None

    def set_target(self, x: float, y: float, intensity: float, radius: float) -> bool:
        """Take a new target; returns whether it had to be clamped."""
        vals = (x, y, intensity, radius)
        if not all(isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) for v in vals):
            raise UnsafeCommand(f"non-finite value in command (x={x}, y={y}, intensity={intensity}, radius={radius})")
        q, outside = clamp_to_polygon([(x, y)], self.poly)
        q, clamped = q[0], bool(outside[0])
        ti = min(max(float(intensity), 0.0), self.cfg.max_intensity)
        r = min(max(float(radius), self.cfg.min_radius), self.cfg.max_radius)
        clamped = clamped or ti != intensity or r != radius
        self.target = q
        self.target_intensity = ti
        self.radius = r
        self.clamped = clamped
        if self.pos is None:
            # The light starts dark, so the first output may sit at the target.
            self.pos = q.copy()
        return clamped

    def dark(self, now: float) -> None:
        """Intensity to zero at once; position is kept so a re-arm slews from here."""
        self.intensity = 0.0
        self._t = now

    def step(self, now: float) -> FilterOutput | None:
        """Advance the output towards the target by what the limits allow since the last step."""
        if self.target is None or self.pos is None:
            self._t = now
            return None
        dt = 0.0 if self._t is None else max(0.0, now - self._t)
        self._t = now
        budget = self.cfg.max_speed * dt
        p = self.pos
        d = self.target - p
        dist = float(np.hypot(*d))
        if dist > budget:
            q = p + d * (budget / dist)
        else:
            q = self.target.copy()
        f = travel_inside(self.poly, p, q)
        new = p + f * (q - p)
        if f < 1.0:
            # Blocked by a concave corner: slide along the nearest edge with what is left.
            left = (1.0 - f) * (q - p)
            _, _, k = boundary_distance(self.poly, new, with_edge=True)
            a, b = _edges(self.poly)
            e = b[k[0]] - a[k[0]]
            u = e / max(float(np.hypot(*e)), _EPS)
            slide = u * float(np.dot(left, u))
            g = travel_inside(self.poly, new, new + slide)
            new = new + g * slide
        self.pos = new
        di = self.target_intensity - self.intensity
        self.intensity = self.target_intensity if di <= 0 else self.intensity + min(di, self.cfg.intensity_rate * dt)
        settled = bool(np.allclose(self.pos, self.target, atol=1e-9)) and self.intensity == self.target_intensity
        return FilterOutput(float(new[0]), float(new[1]), float(self.intensity), float(self.radius),
                            bool(self.clamped), settled)


class AxisLimiter:
    """Per-axis rate limit on lamp angles (deg/s), for the pan-tilt backends."""

    def __init__(self, rate_deg_s: float):
        self.rate = float(rate_deg_s)
        self.pan: float | None = None
        self.tilt: float | None = None
        self._t: float | None = None

    def reset_to(self, pan: float, tilt: float, now: float):
        self.pan, self.tilt, self._t = float(pan), float(tilt), now

    def step(self, pan: float, tilt: float, now: float) -> tuple[float, float]:
        if self.pan is None:
            self.reset_to(pan, tilt, now)
            return self.pan, self.tilt
        dt = max(0.0, now - self._t)
        self._t = now
        m = self.rate * dt
        self.pan += min(max(pan - self.pan, -m), m)
        self.tilt += min(max(tilt - self.tilt, -m), m)
        return self.pan, self.tilt
