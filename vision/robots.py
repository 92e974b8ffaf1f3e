"""Kilobot detection: a ring template at low resolution, then the PCB's outer
edge fitted along rays at a finer one.

Seen from above a Kilobot is a dark PCB ring around a bright coin cell. That
pattern, not "a dark disc", is what separates robots packed edge to edge:

1. Template score on the detection image (a robot ~5-10 px in radius):
   ``(C - M) / C`` with C the mean over a box inside the coin cell and M the
   mean over the square annulus around it (the dark ring). Two box filters,
   O(1) per pixel, and a ratio, so the light spot, vignetting and clipping
   cancel. Between two touching robots the centre box covers dark PCB, so the
   score dips there and peaks sit on robot centres.
2. Peaks: local maxima over a window of the robot's radius (touching robots
   are a diameter apart), above ``min_score``.
3. Edge fit on the refinement image: along ``rays`` rays from the peak, the
   crossing of each ray's own midpoint between the dark ring and whatever lies
   outside (board, shadowed board, light spot) gives one edge point. Rays that
   run into a touching neighbour have no bright outside and drop out; the
   centre follows from the rest with the radius held at the frame's robust
   estimate. Everything is vectorised over robots (one cv2.remap per pass).
4. LED: samples on the circle the LED sits on; the brightest coloured one
   gives the direction the robot faces.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, eq=False)
class RobotDetections:
    uv: np.ndarray        # (N, 2) refinement-image pixels, sub-pixel
    score: np.ndarray     # (N,) template score, 0..1
    led_uv: np.ndarray    # (N, 2) a point on the LED direction (refinement pixels), NaN where no LED is lit
    fitted: np.ndarray    # (N,) bool: the edge fit converged (else the template peak is kept)
    cell: np.ndarray      # (N,) coin-cell brightness (grey levels): it carries the lamp's gain on the robot

    def __len__(self):
        return len(self.uv)

    def subset(self, keep) -> "RobotDetections":
        return RobotDetections(self.uv[keep], self.score[keep], self.led_uv[keep], self.fitted[keep],
                               self.cell[keep])

    @staticmethod
    def empty() -> "RobotDetections":
        return RobotDetections(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0))


@dataclass(frozen=True)
class RobotDetectorParams:
    radius: float              # robot radius in detection-image pixels
    ref_factor: int = 1        # refinement pixels per detection pixel (a power of two)
    min_score: float = 0.3     # template contrast (C - M) / C
    rays: int = 24
    min_rays: int = 4
    min_ring: float = 0.8      # fraction of rays that must cross a dark ring
    led: bool = True
    led_min: float = 40.0      # LED chroma (max - min over BGR) above the ring's median
    led_offset: float = 0.76   # LED distance from the centre, in robot radii (12.5 mm of 16.5 mm)


def template_score(img: np.ndarray, radius: float) -> np.ndarray:
    """Ring-template score (float32, same size as ``img``)."""
    a = max(1, int(round(0.36 * radius)))
    b = max(a + 1, int(round(0.78 * radius)))
    ka, kb = 2 * a + 1, 2 * b + 1
    c = cv2.boxFilter(img, cv2.CV_32F, (ka, ka), borderType=cv2.BORDER_REPLICATE)
    big = cv2.boxFilter(img, cv2.CV_32F, (kb, kb), borderType=cv2.BORDER_REPLICATE)
    na, nb = float(ka * ka), float(kb * kb)
    # M = (big nb - c na) / (nb - na); score = (c - M) / c = (c nb - big nb) / (c (nb - na))
    num = cv2.subtract(c, big)
    den = cv2.max(c, 1e-3)
    s = cv2.divide(num, den, scale=nb / (nb - na))
    return s


def find_peaks(score: np.ndarray, radius: float, min_score: float, mask: np.ndarray | None = None):
    h = max(1, int(round(0.9 * radius)))
    m = cv2.dilate(score, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * h + 1, 2 * h + 1)))
    peaks = (score >= m) & (score >= min_score)
    if mask is not None:
        peaks &= mask
    v, u = np.nonzero(peaks)
    return u.astype(np.int64), v.astype(np.int64)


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


def merge_close(uv: np.ndarray, score: np.ndarray, min_dist: float) -> np.ndarray:
    """Keep-mask dropping the weaker of any two peaks closer than ``min_dist``
    (plateaus give several maxima for one robot)."""
    keep = np.ones(len(uv), bool)
    if len(uv) < 2:
        return keep
    from scipy.spatial import cKDTree
    pairs = cKDTree(uv).query_pairs(min_dist, output_type="ndarray")
    if len(pairs):
        order = np.argsort(-np.minimum(score[pairs[:, 0]], score[pairs[:, 1]]))
        for i, j in pairs[order]:
            if keep[i] and keep[j]:
                keep[j if score[j] < score[i] or (score[j] == score[i] and j > i) else i] = False
    return keep


def _fit_centres(e, valid, cos, sin, r0):
    """Least-squares centre shift (dx, dy) from edge radii e (N, K) with the
    radius fixed to r0 (N,): e_k - r0 = dx cos_k + dy sin_k."""
    w = valid.astype(np.float64)
    res = np.where(valid, e - r0[:, None], 0.0)
    a11 = (w * cos * cos).sum(1)
    a12 = (w * cos * sin).sum(1)
    a22 = (w * sin * sin).sum(1)
    b1 = (w * res * cos).sum(1)
    b2 = (w * res * sin).sum(1)
    det = a11 * a22 - a12 * a12
    good = det > 0.05 * np.maximum(w.sum(1), 1) ** 2 / 4
    with np.errstate(divide="ignore", invalid="ignore"):
        dx = np.where(good, (a22 * b1 - a12 * b2) / det, 0.0)
        dy = np.where(good, (a11 * b2 - a12 * b1) / det, 0.0)
    return dx, dy, good


_RHO = np.arange(0.7, 1.33, 1.0 / 16.0).astype(np.float32)   # sample radii, in robot radii
_J_IN = int(np.count_nonzero(_RHO <= 0.97))                    # inside: the PCB ring
_J_OUT = int(np.argmax(_RHO >= 1.06))                          # outside: up to 1.3 R


def edge_radii(img: np.ndarray, uv: np.ndarray, radius: np.ndarray, rays: int):
    """Edge crossing distance along each ray: (e (N, K), valid (N, K), cos, sin, lo (N, K))."""
    n = len(uv)
    ang = np.arange(rays) * (2 * np.pi / rays)
    cos, sin = np.cos(ang)[None, :], np.sin(ang)[None, :]
    J = len(_RHO)
    rho = radius.astype(np.float32)[:, None] * _RHO[None, :]                  # (N, J)
    mx = uv[:, 0, None, None].astype(np.float32) + cos.astype(np.float32)[:, :, None] * rho[:, None, :]
    my = uv[:, 1, None, None].astype(np.float32) + sin.astype(np.float32)[:, :, None] * rho[:, None, :]
    # Maps one row per robot: cv2.remap takes fewer than 32767 rows.
    V = cv2.remap(img, mx.reshape(n, rays * J), my.reshape(n, rays * J), cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_REPLICATE).reshape(n * rays, J)
    inner = V[:, :_J_IN]
    jmin = inner.argmin(axis=1)
    m = n * rays
    rows = np.arange(m)
    lo = inner[rows, jmin].astype(np.float32)
    hi = V[:, _J_OUT:].max(axis=1).astype(np.float32)
    thr = 0.5 * (lo + hi)
    thr_v = np.ceil(thr).astype(V.dtype) if V.dtype == np.uint8 else thr
    above = (V >= thr_v[:, None]) & (np.arange(J)[None, :] > jmin[:, None])
    first = above.argmax(axis=1)
    valid = (first > 0) & (hi > 1.8 * lo + 4.0)
    f = np.maximum(first, 1)
    v0 = V[rows, f - 1].astype(np.float32)
    v1 = V[rows, f].astype(np.float32)
    t = np.clip((thr - v0) / np.maximum(v1 - v0, 1e-3), 0.0, 1.0)
    e = (_RHO[f - 1] + t * np.float32(1.0 / 16.0)).reshape(n, rays) * radius[:, None]
    return e, valid.reshape(n, rays), cos, sin, lo.reshape(n, rays)


_CELL = np.r_[[0.0], 0.33 * np.cos(np.arange(12) * np.pi / 6)], np.r_[[0.0], 0.33 * np.sin(np.arange(12) * np.pi / 6)]


def centre_level(img: np.ndarray, uv: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Mean brightness of the coin cell: its centre and a ring at 0.33 R
    (the ring's mean does not change as the robot turns)."""
    ox, oy = _CELL
    mx = (uv[:, 0, None] + radius[:, None] * ox[None]).astype(np.float32)
    my = (uv[:, 1, None] + radius[:, None] * oy[None]).astype(np.float32)
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32).mean(1)


def refine_centres(img: np.ndarray, uv: np.ndarray, radius: np.ndarray, rays: int = 24, iters: int = 1,
                   min_rays: int = 4):
    """Sub-pixel robot centres from the PCB's outer edge. Returns (uv, fitted,
    ring, cell): ring is the fraction of rays whose ring is clearly darker
    than the coin cell (about 1 for a robot, low for board beside a cluster),
    cell the coin cell's mean brightness."""
    n = len(uv)
    if n == 0:
        return uv, np.zeros(0, bool), np.zeros(0), np.zeros(0)
    uv = uv.astype(np.float64).copy()
    fitted = np.zeros(n, bool)
    scale = 1.0
    for it in range(iters):
        e, valid, cos, sin, lo = edge_radii(img, uv, radius, rays)
        # One apparent-radius factor per frame (blur and threshold move every edge alike).
        ratio = e / radius[:, None]
        if valid.sum() >= 8:
            scale = float(np.median(ratio[valid]))
        r0 = radius * scale
        dx, dy, good = _fit_centres(e, valid, cos, sin, r0)
        # One robust pass: rays far from the fitted circle (an LED's glow, a
        # neighbour's bright housing) are dropped.
        res = e - (r0[:, None] + dx[:, None] * cos + dy[:, None] * sin)
        n_valid = valid.sum(1)
        valid &= np.abs(res) < np.maximum(0.08 * radius[:, None], 0.75)
        # A gap between three robots also looks like a bright middle in a dark
        # ring, but its "edges" (the neighbours' coin cells) lie on no circle.
        inliers = valid.sum(1) / np.maximum(n_valid, 1)
        dx, dy, good = _fit_centres(e, valid, cos, sin, r0)
        good &= valid.sum(1) >= min_rays
        lim = 0.35 * radius
        dx = np.clip(dx, -lim, lim)
        dy = np.clip(dy, -lim, lim)
        uv[good, 0] += dx[good]
        uv[good, 1] += dy[good]
        fitted = good
    cell = centre_level(img, uv, radius)
    ring = (lo < 0.55 * cell[:, None]).mean(1)
    # A robot shows its edge on enough rays, and those lie on one circle.
    ring = np.where(fitted & (inliers >= 0.7), ring, 0.0)
    return uv, fitted, ring, cell


def led_directions(colour: np.ndarray | None, uv: np.ndarray, radius: np.ndarray, offset: float,
                   min_level: float, samples: int = 32) -> np.ndarray:
    """Unit vectors (N, 2) from centre towards the lit LED, NaN where none is lit.

    The LED sits on a known circle; a coloured LED shows as chroma there, a
    white one as brightness above the ring's median."""
    n = len(uv)
    out = np.full((n, 2), np.nan)
    if colour is None or colour.ndim != 3 or n == 0:
        return out
    ang = np.arange(samples) * (2 * np.pi / samples)
    ca, sa = np.cos(ang), np.sin(ang)
    r = offset * radius
    mx = (uv[:, 0, None] + r[:, None] * ca[None]).astype(np.float32)
    my = (uv[:, 1, None] + r[:, None] * sa[None]).astype(np.float32)
    p = cv2.remap(colour, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.int16)
    chroma = p.max(-1) - p.min(-1)
    bright = p.max(-1)
    # The LED covers a few of the samples: the mean is the ring's own level.
    level = np.maximum(chroma - chroma.mean(axis=1, keepdims=True),
                       bright - bright.mean(axis=1, keepdims=True) - 20).astype(np.float32)
    k = level.argmax(axis=1)
    peak = level[np.arange(n), k]
    # Circular mean of the samples around the peak (the LED spans a few samples).
    w = np.clip(level - 0.4 * peak[:, None], 0, None)
    d = (np.arange(samples)[None, :] - k[:, None] + samples // 2) % samples - samples // 2
    w = np.where(np.abs(d) <= 3, w, 0.0)
    vx = (w * ca[None]).sum(1)
    vy = (w * sa[None]).sum(1)
    ok = (peak >= min_level) & (np.hypot(vx, vy) > 0)
    norm = np.hypot(vx, vy)
    out[ok, 0] = vx[ok] / norm[ok]
    out[ok, 1] = vy[ok] / norm[ok]
    return out


def detect_robots(det_img: np.ndarray, ref_img: np.ndarray, p: RobotDetectorParams,
                  colour: np.ndarray | None = None, mask: np.ndarray | None = None,
                  radius_ref: np.ndarray | None = None) -> RobotDetections:
    """Robots in one frame.

    ``det_img``: float32 detection image (grey, ideally divided by the learned
    board); ``ref_img``: uint8/float32 grey at ``p.ref_factor`` times the
    detection resolution, with ``colour`` (BGR) of the same size for the LEDs;
    ``mask`` (bool, detection size): where robots may be; ``radius_ref``:
    callable uv -> robot radius (refinement px) when the lens makes it vary.
    """
    score = template_score(det_img, p.radius)
    u, v = find_peaks(score, p.radius, p.min_score, mask)
    if len(u) == 0:
        return RobotDetections.empty()
    uv = subpixel(score, u, v)
    s = score[v, u].astype(np.float64)
    keep = merge_close(uv, s, 1.0 * p.radius)
    uv, s = uv[keep], s[keep]
    f = p.ref_factor
    uv = uv * f + (f - 1) / 2.0
    rad = (np.full(len(uv), p.radius * f) if radius_ref is None else np.asarray(radius_ref(uv), float))
    uv, fitted, ring, cell = refine_centres(ref_img, uv, rad, p.rays, min_rays=p.min_rays)
    # Board beside a cluster scores on the template but has no dark ring all round.
    keep = ring >= p.min_ring
    uv, s, fitted, rad, cell = uv[keep], s[keep], fitted[keep], rad[keep], cell[keep]
    # Two peaks that converged on the same robot.
    keep = merge_close(uv, s + fitted, 1.2 * float(np.median(rad)) if len(rad) else 1.0)
    uv, s, fitted, rad, cell = uv[keep], s[keep], fitted[keep], rad[keep], cell[keep]
    if p.led:
        d = led_directions(colour, uv, rad, p.led_offset, p.led_min)
        led = uv + d * (p.led_offset * rad)[:, None]
    else:
        led = np.full((len(uv), 2), np.nan)
    return RobotDetections(uv, s, led, fitted, cell)
