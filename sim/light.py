"""The twin's light: a circular spot on the table with an intensity profile,
moved either in capped jumps or towards a target at capped speed.

Profiles, with ``d`` the distance from the centre and ``r`` the radius:
    flat      I inside r, 0 outside (a projected disc)
    gaussian  I * exp(-d^2 / (2 (r/2)^2)): r is the 2-sigma edge where a camera
              sees the spot end (13.5 % of the peak)
    cone      I * max(0, 1 - d/r) (a lamp's falloff)
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from arena.config import LightConfig
from arena.geometry import clamp_to_polygon
from arena.light_profile import profile as light_profile
from arena.light_profile import profile_q


def profile_intensity(profile: str, d, radius: float, intensity: float) -> np.ndarray:
    """Light intensity at distances ``d`` (any shape) from the spot centre."""
    return intensity * light_profile(profile, d, radius)


def profile_intensity_sq(profile: str, d2, radius: float, intensity: float) -> np.ndarray:
    """``profile_intensity`` from squared distances: the per-step sensing
    path, where the Gaussian and the flat disc need no square root."""
    d2 = np.asarray(d2, dtype=float)
    if radius <= 0.0:
        return np.zeros_like(d2)
    return intensity * profile_q(profile, d2 * (1.0 / (radius * radius)))


@dataclass
class LightState:
    x: float
    y: float
    target_x: float
    target_y: float
    radius: float
    intensity: float


def axis_box(poly: np.ndarray):
    """(xmin, ymin, xmax, ymax) when ``poly`` is an axis-aligned rectangle
    (a table), else None. A point strictly inside it is inside the polygon
    for ``clamp_to_polygon`` too, so clamping can skip the polygon test."""
    poly = np.asarray(poly, dtype=float)
    if poly.shape != (4, 2):
        return None
    xs, ys = np.unique(poly[:, 0]), np.unique(poly[:, 1])
    if len(xs) != 2 or len(ys) != 2:
        return None
    corners = {(float(x), float(y)) for x in xs for y in ys}
    if {tuple(map(float, p)) for p in poly} != corners:
        return None
    return float(xs[0]), float(ys[0]), float(xs[1]), float(ys[1])


class TwinLight:
    """``motion="step"``: every command jumps the spot at once, by at most
    ``max_step`` from where it is. ``motion="target"``: the spot travels towards
    the last target at up to ``max_speed``, as a lamp or projector does.
    Targets are clamped to ``bound`` (the table polygon the light may reach)."""

    def __init__(self, cfg: LightConfig, bound):
        self.cfg = cfg
        self.bound = np.asarray(bound, dtype=float)
        self._box = axis_box(self.bound)
        x, y = self._clamp(cfg.x, cfg.y)
        self.state = LightState(x, y, x, y, cfg.radius, cfg.intensity)
        self._pos = np.empty(2)

    def _clamp(self, x, y):
        b = self._box
        if b is not None and b[0] < x < b[2] and b[1] < y < b[3]:
            return float(x), float(y)       # strictly inside the table: clamping keeps it
        p, _ = clamp_to_polygon(np.array([[x, y]], dtype=float), self.bound)
        return float(p[0, 0]), float(p[0, 1])

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.state.x, self.state.y])

    @property
    def pos(self) -> np.ndarray:
        """The spot centre (2,) (m) as the locomotion models read it: one
        array, refreshed on every read (do not keep it across steps)."""
        s, p = self.state, self._pos
        p[0] = s.x
        p[1] = s.y
        return p

    @property
    def radius(self) -> float:
        return self.state.radius

    @property
    def target(self) -> np.ndarray:
        return np.array([self.state.target_x, self.state.target_y])

    def intensity_at(self, pts) -> np.ndarray:
        pts = np.asarray(pts, dtype=float)
        d = np.hypot(pts[..., 0] - self.state.x, pts[..., 1] - self.state.y)
        return profile_intensity(self.cfg.profile, d, self.state.radius, self.state.intensity)

    def intensity_sq(self, d2) -> np.ndarray:
        """Intensity at squared distances ``d2`` (m^2) from the spot centre."""
        return profile_intensity_sq(self.cfg.profile, d2, self.state.radius, self.state.intensity)

    def _set_look(self, intensity, radius):
        if intensity is not None:
            if not np.isfinite(intensity) or not 0.0 <= intensity <= 1.0:
                raise ValueError(f"light intensity must be within [0, 1], got {intensity}")
            self.state.intensity = float(intensity)
        if radius is not None:
            if not np.isfinite(radius) or radius < 0.0:
                raise ValueError(f"light radius must be >= 0, got {radius}")
            self.state.radius = float(radius)

    def move(self, dx: float, dy: float) -> np.ndarray:
        """Displace by (dx, dy), its norm capped at ``max_step``; returns the
        displacement actually commanded (after capping and clamping)."""
        d = np.array([dx, dy], dtype=float)
        if not np.all(np.isfinite(d)):
            raise ValueError(f"light displacement must be finite, got {(dx, dy)}")
        n = float(np.hypot(*d))
        if n > self.cfg.max_step:
            d = d * (self.cfg.max_step / n)
        base = self.xy if self.cfg.motion == "step" else self.target
        return self._aim(*(base + d)) - base

    def set_target(self, x: float, y: float, intensity=None, radius=None) -> None:
        """Aim at (x, y). In step motion this is a jump capped at ``max_step``."""
        if not (np.isfinite(x) and np.isfinite(y)):
            raise ValueError(f"light target must be finite, got {(x, y)}")
        self._set_look(intensity, radius)
        if self.cfg.motion == "step":
            self.move(x - self.state.x, y - self.state.y)
        else:
            self._aim(x, y)

    def _aim(self, x, y) -> np.ndarray:
        tx, ty = self._clamp(x, y)
        self.state.target_x, self.state.target_y = tx, ty
        if self.cfg.motion == "step":
            self.state.x, self.state.y = tx, ty
        return np.array([tx, ty])

    def place(self, x: float, y: float) -> None:
        """Put the spot (and its target) at (x, y) at once, ignoring caps."""
        x, y = self._clamp(x, y)
        self.state = replace(self.state, x=x, y=y, target_x=x, target_y=y)

    def update(self, dt: float) -> None:
        if self.cfg.motion != "target":
            return
        s = self.state
        dx, dy = s.target_x - s.x, s.target_y - s.y
        if dx == 0.0 and dy == 0.0:       # arrived: the common case, nothing to move
            return
        n = np.hypot(dx, dy)
        reach = self.cfg.max_speed * dt
        if n <= reach:
            s.x, s.y = s.target_x, s.target_y
        else:
            s.x += dx * reach / n
            s.y += dy * reach / n

    def get_state(self) -> LightState:
        return replace(self.state)

    def set_state(self, state: LightState) -> None:
        self.state = replace(state)


class BatchLight:
    """The lights of ``k`` arenas of one config, one per arena, as arrays:
    what :class:`TwinLight` does for one, with the same arithmetic, for all
    at once. Positions are in each arena's own table frame. The locomotion
    models see it through the same three members as a TwinLight (``pos``,
    ``radius``, ``intensity_sq``), per robot: ``per`` robots in each arena,
    arena-major."""

    def __init__(self, cfg: LightConfig, bound, k: int, per: int):
        self.cfg = cfg
        self.bound = np.asarray(bound, dtype=float)
        self.k, self.per = int(k), int(per)
        self._box = axis_box(self.bound)
        one = TwinLight(cfg, bound)
        s = one.state
        self.xy = np.tile([s.x, s.y], (self.k, 1))
        self.target_xy = self.xy.copy()
        self.radius_k = np.full(self.k, s.radius)
        self.intensity_k = np.full(self.k, s.intensity)
        self._pos3 = np.empty((self.k, self.per, 2))
        self._pos = self._pos3.reshape(-1, 2)

    def load(self, j, state: LightState) -> None:
        """Arena ``j`` takes a single light's state."""
        self.xy[j] = state.x, state.y
        self.target_xy[j] = state.target_x, state.target_y
        self.radius_k[j] = state.radius
        self.intensity_k[j] = state.intensity

    def state(self, j: int) -> LightState:
        return LightState(float(self.xy[j, 0]), float(self.xy[j, 1]), float(self.target_xy[j, 0]),
                          float(self.target_xy[j, 1]), float(self.radius_k[j]), float(self.intensity_k[j]))

    def move(self, d) -> np.ndarray:
        """Displace every arena's light by its row of ``d`` (k, 2) (m), each
        norm capped at ``max_step``; returns the displacements actually
        commanded (k, 2), as :meth:`TwinLight.move` does for one."""
        d = np.array(d, dtype=float).reshape(self.k, 2)
        if not np.all(np.isfinite(d)):
            raise ValueError("light displacements must be finite")
        n = np.hypot(d[:, 0], d[:, 1])
        over = n > self.cfg.max_step
        if over.any():
            d[over] *= (self.cfg.max_step / n[over])[:, None]
        base = (self.xy if self.cfg.motion == "step" else self.target_xy).copy()
        aim = base + d
        b = self._box
        if b is None or not (np.all(aim[:, 0] > b[0]) and np.all(aim[:, 0] < b[2])
                             and np.all(aim[:, 1] > b[1]) and np.all(aim[:, 1] < b[3])):
            aim, _ = clamp_to_polygon(aim, self.bound)
        self.target_xy[:] = aim
        if self.cfg.motion == "step":
            self.xy[:] = aim
        return aim - base

    def update(self, dt: float) -> None:
        if self.cfg.motion != "target":
            return
        d = self.target_xy - self.xy
        n = np.hypot(d[:, 0], d[:, 1])
        reach = self.cfg.max_speed * dt
        far = n > reach
        self.xy[~far] = self.target_xy[~far]
        if far.any():
            self.xy[far] += d[far] * reach / n[far][:, None]     # as TwinLight.update rounds

    @property
    def pos(self) -> np.ndarray:
        """(k * per, 2): each robot's own arena's light (m), refreshed on every read."""
        self._pos3[:] = self.xy[:, None, :]
        return self._pos

    @property
    def radius(self) -> np.ndarray:
        return np.repeat(self.radius_k, self.per)

    def intensity_sq(self, d2) -> np.ndarray:
        """Intensity at squared distances ``d2`` (k * per,) (m^2), each from
        its robot's arena's light."""
        r = np.repeat(self.radius_k, self.per)
        lit = r > 0.0
        q = np.asarray(d2, dtype=float) * (1.0 / np.where(lit, r * r, 1.0))
        return np.where(lit, np.repeat(self.intensity_k, self.per) * profile_q(self.cfg.profile, q), 0.0)
