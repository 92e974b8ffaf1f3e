"""The light spot: centre, radius and gain in table metres, in closed form.

Input is the lamp's gain over the board, ``frame / board`` on a coarse grid
(1/8 of the camera resolution or so), with robots, parts, shadows and clipped
pixels masked out. On bare board that ratio is ``1 + A p(|x - c| / r)``:

- gaussian (``p = exp(-2 d^2 / r^2)``, r the 1/e^2 radius): ``ln(g - 1)`` is a
  quadratic ``c0 + c1 x + c2 y + c3 (x^2 + y^2)``; one weighted linear least
  squares gives centre, radius and gain, and it needs only the flanks, so a
  cluster of robots covering the middle of the spot does not bias it.
- cone / flat: an algebraic circle fit (Kasa) through the pixels at half the
  peak gain; the radius follows from the profile (cone: twice the half-level
  radius; flat: the half level is the edge).

Only pixels within reach of the last fit are used once the spot is found, so
board-model errors elsewhere cannot pull it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from arena.messages import LightObs


@dataclass
class LightFit:
    x: float
    y: float
    radius: float
    gain: float
    points: int
    rms: float = 0.0


def profile(kind: str, d: np.ndarray, radius: float) -> np.ndarray:
    """Relative light over distance d (the renderer's and the lamp's definitions)."""
    radius = max(radius, 1e-6)
    if kind == "gaussian":
        return np.exp(-2.0 * (d / radius) ** 2)
    if kind == "cone":
        return np.clip(1.0 - d / radius, 0.0, None)
    if kind == "flat":
        return np.clip((1.05 * radius - d) / (0.1 * radius), 0.0, 1.0)
    raise ValueError(f"unknown light profile {kind!r}")


def _circle_fit(p: np.ndarray, w: np.ndarray):
    A = np.c_[p, np.ones(len(p))]
    b = -(p ** 2).sum(1)
    sw = np.sqrt(w)[:, None]
    sol, *_ = np.linalg.lstsq(A * sw, b * sw[:, 0], rcond=None)
    cx, cy = -sol[0] / 2, -sol[1] / 2
    r2 = cx * cx + cy * cy - sol[2]
    return cx, cy, float(np.sqrt(max(r2, 0.0)))


class LightDetector:
    def __init__(self, kind: str, nominal_radius: float, table_w: float, table_h: float,
                 min_excess: float = 0.05):
        if kind not in ("gaussian", "cone", "flat"):
            raise ValueError(f"unknown light profile {kind!r}")
        self.kind = kind
        self.nominal_radius = nominal_radius
        self.table = (table_w, table_h)
        self.min_excess = min_excess
        self.last: LightFit | None = None
        self.radius_prior = float(nominal_radius)

    def gain_at(self, xy: np.ndarray) -> np.ndarray | float:
        """The last fitted lamp gain at table points (..., 2); 1 without a fit."""
        f = self.last
        if f is None:
            return 1.0
        # A gaussian fit holds plain floats, so numpy keeps a float32 grid in
        # float32 all the way: the shortcuts below take the same steps.
        plain = self.kind == "gaussian" and all(type(v) is float for v in (f.x, f.y, f.radius, f.gain))
        if plain and xy.dtype == np.float32 and xy.ndim == 3:
            # A band of the detection grid: the exponent compiled, the rest
            # numpy's float32 exp and arithmetic in place.
            from .spotfit import gaussian_exponent
            p = gaussian_exponent(np.ascontiguousarray(xy), f.x, f.y, max(f.radius, 1e-6))
            np.exp(p, out=p)
            np.multiply(p, f.gain, out=p)
            np.add(p, 1.0, out=p)
            return p
        dx, dy = xy[..., 0] - f.x, xy[..., 1] - f.y
        if dx.dtype == np.float32 and dx.ndim:
            # float32 hypot goes through libm value by value; glibc's rounds
            # the float64 root, which vector arithmetic gives as well.
            dx, dy = dx.astype(np.float64), dy.astype(np.float64)
            np.multiply(dx, dx, out=dx)
            np.multiply(dy, dy, out=dy)
            np.add(dx, dy, out=dx)
            d = np.sqrt(dx, out=dx).astype(np.float32)
        else:
            d = np.hypot(dx, dy)
        return (1.0 + f.gain * profile(self.kind, d, f.radius)).astype(np.float32)

    def _grid(self, xy: np.ndarray):
        """For the grid ``xy`` (h, w, 2): its cells on the table, a centimetre
        in from the walls, and its points as one float64 (h * w, 2) array to
        gather from (kept for the grid last asked about: it is the same every
        frame)."""
        if getattr(self, "_inside_xy", None) is not xy:
            w, h = self.table
            self._inside_mask = (np.abs(xy[..., 0]) < w / 2 - 0.01) & (np.abs(xy[..., 1]) < h / 2 - 0.01)
            self._flat_xy = np.ascontiguousarray(xy, np.float64).reshape(-1, 2)
            self._inside_xy = xy
        return self._inside_mask, self._flat_xy

    def detect(self, gain: np.ndarray, xy: np.ndarray, valid: np.ndarray, extra=None,
               weight: np.ndarray | None = None) -> LightObs | None:
        """``gain``: frame / board (h, w); ``xy``: table xy of those cells
        (h, w, 2); ``valid``: cells showing bare, unclipped board. ``extra``:
        optional (xy (M, 2), gain (M,), weight (M,)) samples taken elsewhere
        (the lamp's gain on robot tops, where robots hide the board);
        ``weight``: optional (h, w) weights of the cells (1 when not given)."""
        # Only cells above the excess can count: they are picked out first,
        # on the grid, so the cost follows the spot and not the grid.
        inside, flat_xy = self._grid(xy)
        ok = np.flatnonzero(valid & inside & (gain > np.float32(1.0 + self.min_excess)))
        e = np.ravel(gain)[ok].astype(np.float64) - 1.0
        p = flat_xy[ok]
        wx = np.ones(len(e)) if weight is None else np.ravel(weight)[ok].astype(np.float64)
        if extra is not None and len(extra[0]):
            p = np.concatenate([p, np.asarray(extra[0], float).reshape(-1, 2)])
            e = np.concatenate([e, np.asarray(extra[1], float) - 1.0])
            wx = np.concatenate([wx, np.asarray(extra[2], float)])
        if self.last is not None:
            reach = 2.2 * max(self.last.radius, 0.5 * self.nominal_radius) + 0.05
            near = np.hypot(p[:, 0] - self.last.x, p[:, 1] - self.last.y) < reach
        else:
            near = np.ones(len(e), bool)
        sel = near & (e > self.min_excess)
        if np.count_nonzero(sel) < 8:
            if self.last is not None:
                # Lost in the window: look over the whole board once.
                self.last = None
                return self.detect(gain, xy, valid, extra, weight)
            return None
        e, p, wx = e[sel], p[sel], wx[sel]
        if self.kind == "gaussian":
            fit = self._gaussian(e, p, None, wx)
            # Seen only on one flank (robots and clipping hide the rest), a
            # wider, weaker spot further off fits about as well: then the
            # radius is held at the one of recent frames unless the data
            # clearly say it changed.
            r0 = self.radius_prior
            if fit is None or abs(fit.radius / r0 - 1.0) > 0.15:
                held = self._gaussian(e, p, r0, wx)
                if held is not None and (fit is None or held.rms < 1.5 * fit.rms):
                    fit = held
        else:
            fit = self._level(e, p)
        if fit is None or fit.gain < self.min_excess or not (0.2 * self.nominal_radius < fit.radius
                                                              < 5 * self.nominal_radius + 0.05):
            self.last = None
            return None
        self.last = fit
        self.radius_prior += 0.2 * (fit.radius - self.radius_prior)
        return LightObs(float(fit.x), float(fit.y), float(fit.radius), float(fit.gain))

    def _gaussian(self, e, p, radius: float | None = None, wx=None) -> LightFit | None:
        """Weighted least squares of ln e = c0 + c1 x + c2 y + c3 (x^2 + y^2);
        with ``radius`` given, c3 = -2 / radius^2 is held. Up to three
        refits, each without the cells that disagree strongly with the last
        (a shadow or robot the mask missed): see :func:`vision.spotfit.gaussian_fit`."""
        from .spotfit import gaussian_fit
        wx = np.ones(len(e)) if wx is None else np.ascontiguousarray(wx, float)
        status, c, o, n, rms = gaussian_fit(np.ascontiguousarray(p, float), np.ascontiguousarray(e, float), wx,
                                            math.nan if radius is None else -2.0 / radius ** 2, 3)
        if status:
            return None
        cc3 = c[3]
        cx, cy = -c[1] / (2 * cc3), -c[2] / (2 * cc3)
        rad = float(np.sqrt(-2.0 / cc3))
        gain = float(np.exp(c[0] - cc3 * (cx * cx + cy * cy)))
        return LightFit(float(cx + o[0]), float(cy + o[1]), rad, gain, int(n), float(rms))

    def _level(self, e, p) -> LightFit | None:
        peak = float(np.percentile(e, 97))
        band = (e > 0.3 * peak) & (e < 0.7 * peak)
        if np.count_nonzero(band) < 12:
            return None
        wgt = 1.0 - np.abs(e[band] / peak - 0.5) / 0.2
        cx, cy, r = _circle_fit(p[band], np.clip(wgt, 0.05, None))
        if self.kind == "flat":
            return LightFit(cx, cy, r, peak, int(np.count_nonzero(band)))
        # Cone: the gain falls linearly with distance; a line through (d, e)
        # gives peak and radius without relying on the few cells at the tip.
        d = np.hypot(p[:, 0] - cx, p[:, 1] - cy)
        use = e > 0.15 * peak
        sol, *_ = np.linalg.lstsq(np.c_[np.ones(np.count_nonzero(use)), d[use]], e[use], rcond=None)
        if sol[1] >= 0:
            return None
        return LightFit(cx, cy, float(-sol[0] / sol[1]), float(sol[0]), int(np.count_nonzero(band)))
