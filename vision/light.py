"""The light spot: centre and radius in table metres.

Works on the board brightness (robots already removed by the max filter, so
robots sitting in the spot do not pull it around). The board is modelled as a
smooth room-light surface S (quadratic in table x, y: vignetting and
gradients) times (1 + g * profile(|p - c| / radius)), the profile being the
arena's configured one. For given (c, radius, g) the surface is linear, so the
fit solves only four parameters nonlinearly, warm-started from the last frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from arena.messages import LightObs


def profile(kind: str, d: np.ndarray, radius: float, edge: float) -> np.ndarray:
    """Relative light over distance d (gaussian: radius = 2 sigma, the 1/e^2
    beam radius; cone: linear to zero at the radius; flat: a disc whose edge
    ``edge`` softens, so the fit has a gradient to follow)."""
    radius = max(radius, 1e-4)
    if kind == "gaussian":
        return np.exp(-0.5 * (d / (radius / 2.0)) ** 2)
    if kind == "cone":
        return np.clip(1.0 - d / radius, 0.0, None)
    if kind == "flat":
        return 0.5 * (1.0 - np.tanh((d - radius) / edge))
    raise ValueError(f"unknown light profile {kind!r}")


@dataclass
class LightFit:
    x: float
    y: float
    radius: float
    gain: float
    cost: float


class LightDetector:
    """Fits the spot in a window around it, where room light is close to a
    plane; glare and uneven room light further away cannot pull the fit."""

    def __init__(self, kind: str, nominal_radius: float, table_w: float, table_h: float,
                 min_excess: float = 0.12, max_points: int = 1500):
        self.kind = kind
        self.nominal_radius = nominal_radius
        self.table = (table_w, table_h)
        self.min_excess = min_excess
        self.max_points = max_points
        self.last: LightFit | None = None

    def _model(self, theta, pts):
        cx, cy, r, g = theta
        d = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)
        return 1.0 + g * profile(self.kind, d, r, 0.05 * max(r, 1e-3))

    def _residual(self, theta, b, basis, pts):
        A = basis * self._model(theta, pts)[:, None]
        coef = np.linalg.solve(A.T @ A + 1e-9 * np.eye(A.shape[1]), A.T @ b)
        return A @ coef - b

    def detect(self, board_small: np.ndarray, xy: np.ndarray, valid: np.ndarray | None = None) -> LightObs | None:
        """``board_small``: board brightness (h, w); ``xy``: table xy of those
        pixels (h, w, 2); ``valid``: pixels where the board was actually seen
        and not clipped."""
        w, h = self.table
        inside = (np.abs(xy[..., 0]) < w / 2 - 0.03) & (np.abs(xy[..., 1]) < h / 2 - 0.03)
        seen = inside if valid is None else inside & valid
        if self.last is not None:
            c0 = np.array([self.last.x, self.last.y])
            r0 = max(self.last.radius, 0.5 * self.nominal_radius)
        else:
            # Cold start: the brightest part of the board against a plane.
            b = board_small[inside].astype(np.float64)
            p = xy[inside]
            A = np.c_[np.ones(len(p)), p]
            coef = np.linalg.lstsq(A, b, rcond=None)[0]
            ex = b / np.maximum(A @ coef, 1.0) - 1.0
            # Clipped pixels are the brightest of all: count them in here.
            i = int(np.argmax(ex))
            if ex[i] < self.min_excess * 0.5:
                return None
            top = ex >= ex[i] - 0.5 * (ex[i] - np.median(ex))
            c0 = np.average(p[top], axis=0, weights=ex[top] - ex[top].min() + 1e-6)
            r0 = self.nominal_radius
        fit = None
        for _ in range(2):
            reach = 2.6 * r0 if self.kind != "flat" else 1.8 * r0
            sel = seen & (np.hypot(xy[..., 0] - c0[0], xy[..., 1] - c0[1]) < reach)
            b = board_small[sel].astype(np.float64)
            pts = xy[sel]
            if len(b) < 30:
                return None
            if len(b) > self.max_points:
                k = np.linspace(0, len(b) - 1, self.max_points).astype(np.int64)
                b, pts = b[k], pts[k]
            scale = float(np.median(b)) or 1.0
            b = b / scale
            basis = np.c_[np.ones(len(pts)), pts - c0]
            s0 = [c0[0], c0[1], r0, self.last.gain if self.last else 0.5]
            lo = [-w, -h, 0.01, 0.0]
            hi = [w, h, max(w, h), 20.0]
            s0 = np.clip(s0, np.array(lo) + 1e-6, np.array(hi) - 1e-6)
            fit = least_squares(self._residual, s0, args=(b, basis, pts), bounds=(lo, hi), loss="soft_l1",
                                f_scale=0.02, x_scale=[0.02, 0.02, 0.02, 0.1], max_nfev=40)
            c_new = fit.x[:2]
            moved = np.hypot(*(c_new - c0))
            c0, r0 = c_new, fit.x[2]
            if moved < 0.1 * r0:
                break
        cx, cy, r, g = fit.x
        if g < self.min_excess:
            self.last = None
            return None
        self.last = LightFit(cx, cy, r, g, fit.cost)
        # intensity: the measured relative brightening at the spot centre.
        return LightObs(float(cx), float(cy), float(r), float(g))
