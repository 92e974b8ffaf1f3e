"""Parts without a marker: pose from the outline of the part's top face.

The top face is segmented by its colour in a window around the predicted
pose: chromaticity (each channel over their sum) does not change under the
lamp or vignetting, and a bright-enough test (against the brightest of the
part within a centimetre) drops the part's darker side walls, so the boundary found is the top face's
edge at the part's height. The boundary, mapped to the table on that plane,
is fitted to the part's known outline (arena.shapes.part_outline) by
point-to-line ICP with trimming: a robot pushing at an edge or parked on the
part only removes some boundary points.

The colour is learned in the first frame inside the outline at the
configured start pose; a symmetric part (a square) keeps its orientation by
continuity, so a quarter turn between frames cannot be told apart.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit

from arena.config import PartConfig
from arena.messages import PartState
from arena.shapes import marker_layout, outline_on_table, part_outline, part_radius

from .mapping import PixelMap


@njit(cache=True)
def _fit(local, pose0, pts, iters, trim):
    """:func:`fit_outline` on the part-frame outline ``local`` (M, 2)."""
    pose = pose0.copy()
    n, m = pts.shape[0], local.shape[0]
    inl = np.ones(n, np.bool_)
    rms = np.inf
    ax, ay, bx, by = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    r = np.empty(n)
    jac = np.empty((n, 3))
    eps = np.finfo(np.float64).eps
    for it in range(iters):
        c, s = np.cos(pose[2]), np.sin(pose[2])
        for j in range(m):
            ax[j] = pose[0] + c * local[j, 0] - s * local[j, 1]
            ay[j] = pose[1] + s * local[j, 0] + c * local[j, 1]
        for j in range(m):
            bx[j], by[j] = ax[(j + 1) % m], ay[(j + 1) % m]
        cx, cy = pose[0], pose[1]
        # Each point against its nearest outline segment (the first of equals).
        for k in range(n):
            px, py = pts[k, 0], pts[k, 1]
            best, jb, qbx, qby = np.inf, 0, 0.0, 0.0
            for j in range(m):
                abx, aby = bx[j] - ax[j], by[j] - ay[j]
                L2 = max(abx * abx + aby * aby, 1e-12)
                t = min(max(((px - ax[j]) * abx + (py - ay[j]) * aby) / L2, 0.0), 1.0)
                qx, qy = ax[j] + t * abx, ay[j] + t * aby
                d2 = (px - qx) * (px - qx) + (py - qy) * (py - qy)
                if d2 < best:
                    best, jb, qbx, qby = d2, j, qx, qy
            abx, aby = bx[jb] - ax[jb], by[jb] - ay[jb]
            ln = np.sqrt(max(abx * abx + aby * aby, 1e-12))
            nx, ny = aby / ln, -abx / ln
            r[k] = (px - qbx) * nx + (py - qby) * ny
            # Model point q moves by (dx - dth (qy - cy), dy + dth (qx - cx)); residual r = n . (p - q).
            jac[k, 0], jac[k, 1], jac[k, 2] = nx, ny, -nx * (qby - cy) + ny * (qbx - cx)
        if it >= 1:
            lim = max(trim, 2.5 * np.median(np.abs(r)))
            for k in range(n):
                inl[k] = abs(r[k]) < lim
        ni = int(inl.sum())
        if ni < 8:
            return pose, 0.0, np.inf
        ji, ri = np.empty((ni, 3)), np.empty(ni)
        i = 0
        for k in range(n):
            if inl[k]:
                ji[i, 0], ji[i, 1], ji[i, 2], ri[i] = jac[k, 0], jac[k, 1], jac[k, 2], r[k]
                i += 1
        step = np.linalg.lstsq(ji, ri, eps * max(ni, 3))[0]
        pose += step
        rms = np.sqrt(np.mean(ri ** 2))
        if abs(step[0]) + abs(step[1]) < 1e-5 and abs(step[2]) < 1e-4:
            break
    return pose, inl.mean(), rms


def fit_outline(part: PartConfig, pose, pts: np.ndarray, iters: int = 10, trim: float = 0.003):
    """SE(2) pose whose outline best fits boundary points ``pts`` (K, 2),
    starting from ``pose``. Returns (pose, inlier fraction, rms metres).

    Point-to-line Gauss-Newton: each point against its nearest outline
    segment; after the first step, points further than 2.5 median residuals
    (and ``trim``) are left out. Compiled: the numpy form of the same steps
    took 4-5 ms a part with a few hundred points."""
    pose = np.asarray(pose, float).copy()
    pts = np.ascontiguousarray(pts, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 8:
        return pose, 0.0, math.inf
    new, frac, rms = _fit(np.ascontiguousarray(part_outline(part), dtype=np.float64), pose, pts, int(iters),
                          float(trim))
    return new, float(frac), float(rms)


# The bright test's levels: a pixel's channel sum S (0 .. 765, an integer)
# stands for the float32 level (S + 1e-3) / 3 and the test's threshold for
# 0.75 of that.
_LEVEL = (np.arange(766, dtype=np.float32) + np.float32(1e-3)) / 3.0
_LIMIT = 0.75 * _LEVEL


@njit(cache=True)
def _colour_test(roi, c0, tol):
    """Per pixel of the BGR uint8 ``roi``: whether its chromaticity is within
    ``tol`` of ``c0`` (as |bgr - c0 s| < tol s, s the channel sum, float32)
    and its channel sum where it is (0 elsewhere, uint16)."""
    h, w = roi.shape[0], roi.shape[1]
    hue = np.zeros((h, w), np.uint8)
    code = np.zeros((h, w), np.uint16)
    e = np.float32(1e-3)
    for y in range(h):
        for x in range(w):
            b, g, r = np.float32(roi[y, x, 0]), np.float32(roi[y, x, 1]), np.float32(roi[y, x, 2])
            s = b + g + r + e
            d = b - c0[0] * s
            d2 = d * d
            d = g - c0[1] * s
            d2 = d2 + d * d
            d = r - c0[2] * s
            d2 = d2 + d * d
            t = tol * s
            if d2 < t * t:
                hue[y, x] = 1
                code[y, x] = np.uint16(roi[y, x, 0]) + np.uint16(roi[y, x, 1]) + np.uint16(roi[y, x, 2])
    return hue, code


@njit(cache=True)
def _bright_levels(hue, code, local, level, limit):
    h, w = hue.shape
    out = np.zeros((h, w), np.uint8)
    for y in range(h):
        for x in range(w):
            if hue[y, x] and level[code[y, x]] > limit[local[y, x]]:
                out[y, x] = 1
    return out


def _bright(hue, code, local):
    """Pixels of the colour brighter than 0.75 of the brightest of the
    colour around them (``local``: the dilated channel sums)."""
    return _bright_levels(hue, code, local, _LEVEL, _LIMIT)


class OutlineTracker:
    """Fits parts without a marker, and refines parts whose marker is too
    small to give the angle well (a marker on the bar of an L or T: ArUco's
    corner noise over a short side is over a degree).

    A marked part whose marker centre has moved less than ``still_move``
    metres (and its angle less than ``still_turn`` radians) since the last
    frame's fit is not fitted again in this one: its fitted pose, moved with
    the marker centre, stands for it. Every other frame at most, so each
    reported pose rests on a fit at most one frame old and on this frame's
    marker. Parts without a marker are fitted every frame."""

    def __init__(self, parts: tuple[PartConfig, ...], full_map: PixelMap, z: float,
                 still_move: float = 0.0005, still_turn: float = math.radians(2.0)):
        self.parts = tuple(parts)
        self.map = full_map
        self.z = z
        self.still_move = float(still_move)
        self.still_turn = float(still_turn)
        self.marker_at = {p.id: marker_layout(p)[0] for p in self.parts}
        self.pose = {p.id: np.array([p.x, p.y, p.theta], float) for p in self.parts}
        self.colour: dict[int, np.ndarray] = {}   # id -> chromaticity (3,) of the top face
        self.hidden: set[int] = set()
        self.fitted: dict[int, tuple] = {}        # id -> (call, marker centre, marker angle, pose) of its last fit
        self.skipped: set[int] = set()            # ids not fitted this frame (still since the last)
        self.calls = 0

    def reset(self):
        self.pose = {p.id: np.array([p.x, p.y, p.theta], float) for p in self.parts}
        self.colour.clear()
        self.hidden.clear()
        self.fitted.clear()
        self.skipped.clear()
        self.calls = 0

    def _marker_centre(self, part, pose) -> np.ndarray:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        ox, oy = self.marker_at[part.id]
        return np.array([pose[0] + c * ox - s * oy, pose[1] + s * ox + c * oy])

    def _still(self, part, seed) -> np.ndarray | None:
        """The pose standing for a fit of ``part`` this frame, from its
        marker pose ``seed``, or None when it needs the fit."""
        last = self.fitted.get(part.id)
        if last is None or last[0] != self.calls - 1 or part.id in self.skipped or part.id in self.hidden:
            return None
        _, m0, th0, pose0 = last
        m = self._marker_centre(part, seed)
        d = m - m0
        if math.hypot(d[0], d[1]) >= self.still_move or abs(math.remainder(seed[2] - th0, math.tau)) >= self.still_turn:
            return None
        pose = pose0.copy()
        pose[:2] += d
        return pose

    def _window(self, part, pose, shape, margin=0.03):
        c = self.map.to_pixels([pose[:2]], self.z)[0]
        rad = (part_radius(part) + margin) * self.map.px_per_m(tuple(pose[:2]), self.z)
        h, w = shape
        x0, y0 = int(max(0, c[0] - rad)), int(max(0, c[1] - rad))
        x1, y1 = int(min(w, c[0] + rad + 1)), int(min(h, c[1] + rad + 1))
        return (x0, y0, x1, y1) if x1 - x0 > 8 and y1 - y0 > 8 else None

    def _inside(self, part, pose, win, grow: float, px=None, ppm: float | None = None):
        """uint8 mask of the window inside the outline, grown by ``grow``
        metres (negative: shrunk) as a dilation by a disc would grow it, so
        concave corners stay right: the pixels within that distance of the
        outline's inside (or further than it inside). A Euclidean distance
        transform (OpenCV's 5 x 5 mask: within 2 % of the true distance) costs
        the same whatever the distance, where dilating by a disc 2 cm across
        took 8 ms a part on a 1080p frame. ``px``, ``ppm``: the outline in
        camera pixels and the pixels per metre there, when already known."""
        x0, y0, x1, y1 = win
        if px is None:
            px = self.map.to_pixels(outline_on_table(part, pose), self.z)
        px = px - (x0, y0)
        m = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillPoly(m, [np.round(px * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
        if ppm is None:
            ppm = self.map.px_per_m(tuple(pose[:2]), self.z)
        r = int(round(abs(grow) * ppm))
        if r:
            if grow > 0:
                d = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5)
                m = (d <= r).astype(np.uint8)
            else:
                d = cv2.distanceTransform(m, cv2.DIST_L2, 5)
                m = (d > r).astype(np.uint8)
        return m

    def _crop(self, win, px, pad: int):
        """The part of window ``win`` within ``pad`` pixels of the bounding
        box of the outline ``px`` (camera pixels)."""
        x0, y0, x1, y1 = win
        lo = np.floor(px.min(0)).astype(int) - pad
        hi = np.ceil(px.max(0)).astype(int) + pad + 1
        c = (max(x0, int(lo[0])), max(y0, int(lo[1])), min(x1, int(hi[0])), min(y1, int(hi[1])))
        return c if c[2] - c[0] > 2 and c[3] - c[1] > 2 else None

    def detect(self, image: np.ndarray, seeds: dict | None = None, only=None) -> tuple[PartState, ...]:
        """``image``: full-resolution BGR frame; ``seeds``:
        part id -> pose measured this frame (from its marker) to start from;
        ``only``: ids of the parts to fit."""
        out = []
        if image.ndim != 3:
            return ()
        self.calls += 1
        seeds = seeds or {}
        for part in self.parts:
            if only is not None and part.id not in only:
                continue
            seed = seeds.get(part.id)
            if seed is not None:
                seed = np.asarray(seed, float)
                still = self._still(part, seed)
                if still is not None:
                    self.pose[part.id] = still
                    self.skipped.add(part.id)
                    out.append(PartState(part.id, part.shape, float(still[0]), float(still[1]), float(still[2])))
                    continue
                self.pose[part.id] = seed.copy()
            self.skipped.discard(part.id)
            self.fitted.pop(part.id, None)
            pose = self.pose[part.id]
            win = self._window(part, pose, image.shape[:2])
            if win is None:
                continue
            ppm = self.map.px_per_m(tuple(pose[:2]), self.z)
            r = max(1, int(round(0.008 * ppm)))
            grow = 0.02
            # Only pixels near the expected outline can count, and the mask
            # there depends on the pixels within the bright test's disc and
            # the 3 x 3 opening of it: the window is cut down to the outline's
            # box grown by that much (the same mask there, a half to a third
            # of the pixels of the square around the part's circle).
            outline_px = self.map.to_pixels(outline_on_table(part, pose), self.z)
            win = self._crop(win, outline_px, int(math.ceil(1.03 * round(grow * ppm))) + 2 + r + 3)
            if win is None:
                continue
            x0, y0, x1, y1 = win
            roi = image[y0:y1, x0:x1]
            if part.id not in self.colour:
                core = self._inside(part, pose, win, -0.006, outline_px, ppm).astype(bool)
                if core.sum() < 20:
                    continue
                rf = roi.astype(np.float32)
                chans = cv2.split(rf)
                s = chans[0] + chans[1] + chans[2] + np.float32(1e-3)
                self.colour[part.id] = np.median(rf[core] / s[core][:, None], axis=0)
            c0 = self.colour[part.id]
            tol = max(0.35 * float(np.linalg.norm(c0 - 1.0 / 3.0)), 0.02)
            # The top face's colour: |chroma - c0| < tol, with chroma = roi / s
            # (s the channels' sum); its brightness s where it has the colour.
            hue, code = _colour_test(roi, np.asarray(c0, np.float32), np.float32(tol))
            # The top face against its brightest neighbourhood: the side walls
            # (same colour, about half as bright) fall below, while the lamp,
            # vignetting and room light change little over a centimetre. The
            # channel sums are integers: dilated as uint16 (twice as fast as
            # float32) and compared through the float32 levels they stand for.
            local = cv2.dilate(code, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
            mask = _bright(hue, code, local)
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
            # Only the blob where the part is expected, not another part of the same colour.
            near = self._inside(part, pose, win, grow, outline_px, ppm)
            mask &= near
            cs, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            if not cs:
                self.hidden.add(part.id)
                out.append(PartState(part.id, part.shape, *map(float, pose)))
                continue
            cnt = max(cs, key=cv2.contourArea).reshape(-1, 2).astype(float)
            step = max(1, len(cnt) // 400)
            px = cnt[::step] + (x0, y0)
            pts = self.map.to_table(px, self.z)
            new, frac, rms = fit_outline(part, pose, pts)
            ok = frac > 0.5 and rms < 0.004 and np.hypot(*(new[:2] - pose[:2])) < 0.05
            if ok:
                new[2] = math.atan2(math.sin(new[2]), math.cos(new[2]))
                self.pose[part.id] = new
                self.hidden.discard(part.id)
                if seed is not None:
                    self.fitted[part.id] = (self.calls, self._marker_centre(part, seed), float(seed[2]), new.copy())
            else:
                self.hidden.add(part.id)
            p = self.pose[part.id]
            out.append(PartState(part.id, part.shape, float(p[0]), float(p[1]), float(p[2])))
        return tuple(out)
