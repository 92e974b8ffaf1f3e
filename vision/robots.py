"""Kilobot detection on a grey work image with a known robot radius.

1. Board brightness: a max filter removes the dark robots; a second, much wider
   one fills dense clusters where no board shows within a robot's reach. Both
   run on a further downscaled copy, so the cost is negligible.
2. Robot-ness: how much darker than the board each pixel is (a ratio, so the
   light spot, vignetting and room-light gradients cancel), mapped to 0..1.
3. Score: robot-ness averaged with a tent kernel of the robot's radius. Its
   peaks sit on robot centres even when robots touch (the kernel of a robot
   centre does not reach into its neighbours), unlike Hough circles.
4. Peaks: local maxima over a window just wider than the radius, a size
   check (a robot has board around it somewhere, a big dark blob does not),
   then sub-pixel centres from a parabola through the score.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def _odd(x: float) -> int:
    k = int(round(x))
    return k + 1 if k % 2 == 0 else k


@dataclass(frozen=True, eq=False)
class RobotDetections:
    uv: np.ndarray       # (N, 2) work-image pixels, sub-pixel
    score: np.ndarray    # (N,) mean robot-ness on the disc, 0..1
    led_uv: np.ndarray   # (N, 2) LED centroid in work pixels, NaN where none is lit

    def __len__(self):
        return len(self.uv)


@dataclass(frozen=True, eq=False)
class BoardModel:
    board: np.ndarray        # float32 work-size board brightness (robots removed)
    small: np.ndarray        # float32, board at 1/step of the work size
    filled: np.ndarray       # bool at small size: taken from the wide filter (no board in reach)
    step: int


def board_brightness(grey: np.ndarray, radius: float, step: int = 4) -> BoardModel:
    h, w = grey.shape
    sw, sh = max(1, w // step), max(1, h // step)
    small = cv2.resize(grey, (sw, sh), interpolation=cv2.INTER_AREA)
    rs = radius / step
    # Closing (max then min filter) removes dark things smaller than the
    # kernel and keeps the shape of bright ones: the light spot stays round.
    k_near = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_odd(4.6 * rs), _odd(4.6 * rs)))
    k_wide = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_odd(16 * rs), _odd(16 * rs)))
    near = cv2.morphologyEx(small, cv2.MORPH_CLOSE, k_near).astype(np.float32)
    wide = cv2.morphologyEx(small, cv2.MORPH_CLOSE, k_wide).astype(np.float32)
    # Inside a dense cluster no board shows within the near kernel.
    filled = near < 0.75 * wide
    bg = np.where(filled, wide, near)
    k = _odd(2 * rs)
    bg = cv2.blur(bg, (k, k))
    board = cv2.resize(bg, (w, h), interpolation=cv2.INTER_LINEAR)
    return BoardModel(board, bg, filled, step)


def robotness(grey: np.ndarray, board: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """0 where a pixel is at most ``lo`` darker than the board (relative), 1
    from ``hi`` on."""
    ratio = cv2.divide(grey.astype(np.float32), np.maximum(board, 1.0))
    # darkness d = 1 - ratio; r = (d - lo) / (hi - lo)
    a = -1.0 / (hi - lo)
    b = (1.0 - lo) / (hi - lo)
    r = cv2.addWeighted(ratio, a, ratio, 0.0, b)
    return np.clip(r, 0.0, 1.0, out=r)


def tent_score(r: np.ndarray, radius: float) -> np.ndarray:
    k = _odd(radius)
    s = cv2.blur(r, (k, k), borderType=cv2.BORDER_REPLICATE)
    return cv2.blur(s, (k, k), borderType=cv2.BORDER_REPLICATE)


def _ring_offsets(radius: float, n: int = 16) -> np.ndarray:
    a = np.arange(n) * 2 * np.pi / n
    return np.stack([np.cos(a), np.sin(a)], -1) * radius


def _sample(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    u = np.clip(np.round(uv[..., 0]).astype(np.int64), 0, w - 1)
    v = np.clip(np.round(uv[..., 1]).astype(np.int64), 0, h - 1)
    return img[v, u]


def find_peaks(score: np.ndarray, radius: float, min_score: float, mask: np.ndarray | None = None):
    k = _odd(2.2 * radius)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    m = cv2.dilate(score, kernel)
    peaks = (score >= m) & (score >= min_score)
    if mask is not None:
        peaks &= mask
    v, u = np.nonzero(peaks)
    return u, v


def subpixel(score: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    h, w = score.shape
    u = np.clip(u, 1, w - 2)
    v = np.clip(v, 1, h - 2)
    c = score[v, u]
    l, r = score[v, u - 1], score[v, u + 1]
    t, b = score[v - 1, u], score[v + 1, u]
    dx_den = l - 2 * c + r
    dy_den = t - 2 * c + b
    with np.errstate(divide="ignore", invalid="ignore"):
        dx = np.where(dx_den < 0, 0.5 * (l - r) / dx_den, 0.0)
        dy = np.where(dy_den < 0, 0.5 * (t - b) / dy_den, 0.0)
    return np.stack([u + np.clip(dx, -0.5, 0.5), v + np.clip(dy, -0.5, 0.5)], -1)


def merge_close(uv: np.ndarray, score: np.ndarray, min_dist: float):
    """Drop the weaker of any two peaks closer than ``min_dist`` (plateau ties)."""
    if len(uv) < 2:
        return np.ones(len(uv), bool)
    from scipy.spatial import cKDTree
    pairs = cKDTree(uv).query_pairs(min_dist, output_type="ndarray")
    keep = np.ones(len(uv), bool)
    if len(pairs):
        # Strongest first so a chain of ties keeps one representative per blob.
        order = np.argsort(-np.minimum(score[pairs[:, 0]], score[pairs[:, 1]]))
        for i, j in pairs[order]:
            if keep[i] and keep[j]:
                keep[j if score[j] < score[i] or (score[j] == score[i] and j > i) else i] = False
    return keep


def refine_centroid(r: np.ndarray, uv: np.ndarray, radius: float, iters: int = 2) -> np.ndarray:
    """Mean shift of the robot-ness inside a disc of the robot's radius: it
    converges on the disc centre because a touching neighbour never enters a
    window centred on the right place."""
    if len(uv) == 0:
        return uv
    n = int(np.ceil(radius)) + 1
    oy, ox = np.mgrid[-n:n + 1, -n:n + 1]
    h, w = r.shape
    for _ in range(iters):
        base = np.round(uv).astype(np.int64)
        fx = uv[:, 0] - base[:, 0]
        fy = uv[:, 1] - base[:, 1]
        xs = np.clip(base[:, 0, None, None] + ox, 0, w - 1)
        ys = np.clip(base[:, 1, None, None] + oy, 0, h - 1)
        patch = r[ys, xs]
        dx = ox[None] - fx[:, None, None]
        dy = oy[None] - fy[:, None, None]
        # Soft-edged window: weight falls from 1 to 0 across the last pixel.
        win = np.clip(radius + 0.5 - np.sqrt(dx * dx + dy * dy), 0.0, 1.0)
        wgt = patch * win
        tot = wgt.sum(axis=(1, 2))
        ok = tot > 1e-6
        sx = (wgt * dx).sum(axis=(1, 2))
        sy = (wgt * dy).sum(axis=(1, 2))
        step = np.zeros_like(uv)
        step[ok, 0] = sx[ok] / tot[ok]
        step[ok, 1] = sy[ok] / tot[ok]
        uv = uv + np.clip(step, -1.0, 1.0)
    return uv


def led_centroids(colour: np.ndarray | None, uv: np.ndarray, radius: float, min_level: float) -> np.ndarray:
    """LED centroid per robot from the colour image: the LED is the only
    saturated or bright spot on a dark robot body."""
    out = np.full((len(uv), 2), np.nan)
    if colour is None or colour.ndim != 3 or len(uv) == 0:
        return out
    n = int(np.ceil(0.85 * radius))
    oy, ox = np.mgrid[-n:n + 1, -n:n + 1]
    inside = (ox * ox + oy * oy) <= (0.85 * radius) ** 2
    h, w = colour.shape[:2]
    base = np.round(uv).astype(np.int64)
    xs = np.clip(base[:, 0, None, None] + ox, 0, w - 1)
    ys = np.clip(base[:, 1, None, None] + oy, 0, h - 1)
    patch = colour[ys, xs].astype(np.int16)
    # Chroma (max - min) picks out a coloured LED; brightness above the body's
    # median picks out a white one.
    chroma = patch.max(-1) - patch.min(-1)
    bright = patch.max(-1)
    med = np.median(bright.reshape(len(uv), -1), axis=1)
    level = np.maximum(chroma, bright - med[:, None, None] - 20)
    wgt = np.clip(level - min_level, 0, None).astype(np.float64) * inside
    tot = wgt.sum(axis=(1, 2))
    ok = tot > 4 * min_level
    cx = (wgt * ox).sum(axis=(1, 2))
    cy = (wgt * oy).sum(axis=(1, 2))
    out[ok, 0] = base[ok, 0] + cx[ok] / tot[ok]
    out[ok, 1] = base[ok, 1] + cy[ok] / tot[ok]
    # An LED sitting on the centre carries no heading.
    off = np.hypot(out[:, 0] - uv[:, 0], out[:, 1] - uv[:, 1])
    out[~(off > 0.15 * radius)] = np.nan
    return out


@dataclass(frozen=True)
class RobotDetectorParams:
    radius: float            # robot radius in work pixels
    min_score: float = 0.45
    lo: float = 0.2          # relative darkness that is still board
    hi: float = 0.45         # relative darkness of a robot's body
    max_ring: float = 0.93    # robot-ness on a ring just outside: above this it is no single robot
    led: bool = True
    led_min: float = 40.0


def detect_robots(grey: np.ndarray, p: RobotDetectorParams, colour: np.ndarray | None = None,
                  mask: np.ndarray | None = None, board: BoardModel | None = None):
    """Robots in a grey work image. ``mask`` (bool, work size) marks where
    robots may be (False over parts). Returns (RobotDetections, BoardModel, robotness)."""
    board = board or board_brightness(grey, p.radius)
    r = robotness(grey, board.board, p.lo, p.hi)
    if mask is not None:
        r = np.where(mask, r, 0.0).astype(np.float32)
    s = tent_score(r, p.radius)
    u, v = find_peaks(s, p.radius, p.min_score * 0.56)
    uv = subpixel(s, u, v)
    uv = refine_centroid(r, uv, p.radius)
    disc = _disc_mean(r, uv, p.radius)
    ring = _sample(r, uv[:, None, :] + _ring_offsets(1.12 * p.radius, 24)[None]).mean(axis=1)
    ok = (disc >= p.min_score) & (ring <= p.max_ring)
    uv, disc = uv[ok], disc[ok]
    keep = merge_close(uv, disc, 1.2 * p.radius)
    uv, disc = uv[keep], disc[keep]
    led = led_centroids(colour, uv, p.radius, p.led_min) if p.led else np.full((len(uv), 2), np.nan)
    return RobotDetections(uv, disc, led), board, r


def _disc_mean(r: np.ndarray, uv: np.ndarray, radius: float) -> np.ndarray:
    if len(uv) == 0:
        return np.zeros(0)
    n = int(np.ceil(radius))
    oy, ox = np.mgrid[-n:n + 1, -n:n + 1]
    inside = ((ox * ox + oy * oy) <= radius * radius).astype(np.float32)
    return (_sample(r, uv[:, None, None, :] + np.stack([ox, oy], -1)[None]) * inside).sum(axis=(1, 2)) / inside.sum()
