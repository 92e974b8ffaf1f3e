"""Kilobot detection on what every Kilobot shares: a round dark body of known
diameter whose outline is a strong edge against the board.

Seen from above a Kilobot is a black PCB disc 33 mm across. What sits on it
varies from robot to robot and lab to lab -- a coin cell darker or brighter
than the board, a metal clip across it, legs at the rim, LEDs of any colour,
lit or not -- so none of that is used to find a robot. Three stages:

1. **Board-relative image.** The board is estimated by a grey closing (a max
   then a min filter over a window wider than a robot): dark robots vanish
   from it, light spots, vignetting and smooth projected light stay. The
   image divided by it is about 1 on bare board and well below 1 on a PCB,
   whatever the exposure.
2. **Fixed-radius gradient votes.** Every edge pixel (Canny on the
   board-relative image) whose gradient points from dark to light votes for
   the point one robot radius behind it, at a few radii around the expected
   one. A robot's outline puts most of its votes on its centre; a touching
   neighbour's outline votes for the neighbour's centre, so packed robots
   give one peak each. Support = votes / circumference, 0..1.
3. **Check and refine.** Around every peak the PCB annulus (0.72-0.9 R) must
   be dark against the board outside it (median over angles, so a lit LED
   or a clip does not matter): a cable loop, a letter "O" or a ring of a
   projected pattern has bright board inside and fails. Then along rays the
   outer edge is located to sub-pixel (steepest dark-to-light step) and a
   circle is fitted robustly; rays into a touching neighbour show no step
   and drop out.

The LED, where one is lit, gives the heading: samples on the circle it sits
on, the brightest coloured one wins; no lit LED, no heading.

Everything is vectorised over robots; the per-frame cost is a few image
filters at a resolution where a robot is about 5 px in radius.

Public, over plain arrays (trackpy style): :func:`locate` finds robots in
one image given the robot radius in pixels; :func:`estimate_radius` finds
that radius when it is not known.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, eq=False)
class RobotDetections:
    uv: np.ndarray        # (N, 2) refinement-image pixels, sub-pixel
    score: np.ndarray     # (N,) outline support, 0..1 (fraction of the circumference voting)
    led_uv: np.ndarray    # (N, 2) a point on the LED direction (refinement pixels), NaN where no LED is lit
    fitted: np.ndarray    # (N,) bool: the edge fit converged (else the vote peak is kept)
    cell: np.ndarray      # (N,) brightness of the robot's middle (grey levels): carries the lamp's gain
    radius: np.ndarray | None = None   # (N,) fitted outline radius (refinement px), NaN where not fitted
    contrast: np.ndarray | None = None  # (N,) 1 - PCB ring / board outside, 0..1

    def __len__(self):
        return len(self.uv)

    def subset(self, keep) -> "RobotDetections":
        return RobotDetections(self.uv[keep], self.score[keep], self.led_uv[keep], self.fitted[keep],
                               self.cell[keep], None if self.radius is None else self.radius[keep],
                               None if self.contrast is None else self.contrast[keep])

    @staticmethod
    def empty() -> "RobotDetections":
        return RobotDetections(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0),
                               np.zeros(0), np.zeros(0))


@dataclass(frozen=True)
class RobotDetectorParams:
    radius: float              # robot radius in detection-image pixels
    ref_factor: int = 1        # refinement pixels per detection pixel (a power of two)
    min_support: float = 0.35  # fraction of the outline that must vote for the centre
    min_contrast: float = 0.25  # PCB ring darker than the board outside it by this fraction
    radius_tolerance: float = 0.12  # relative: radii voted for around ``radius``
    min_edge: float = 0.08     # smallest board-relative step (fraction of the board) counted as an edge
    rays: int = 32
    min_rays: int = 6
    led: bool = True
    led_min: float = 40.0      # LED chroma (max - min over BGR) above the ring's median
    led_offset: float = 0.85   # LED distance from the centre, in robot radii (its glow on real robots: 0.84-0.92)
    peel_rounds: int = 6       # rounds of painting found robots out to reach those packed inside clusters
    polish: bool = True        # refit packed robots once more with all their neighbours painted out
    min_inliers: float = 0.36  # fraction of the rays whose edge lies on the fitted outline


# ---------------------------------------------------------------------------------------------- stage 1


def estimate_board(img: np.ndarray, radius: float, reach: float = 8.0) -> np.ndarray:
    """The bare board under an image of dark robots (float32, same size).

    A grey closing fills every dark region that a square ``2 reach`` robot
    radii wide does not fit into -- robots, packed clusters of a few dozen,
    their shadows -- while light spots, glare and vignetting, which are
    brighter than or as bright as the board around them, stay. It runs on a
    copy shrunk until a robot is about 1.5 px in radius, after an opening that
    takes out lit LEDs and specks of glare."""
    g = img if img.dtype == np.float32 else img.astype(np.float32)
    h, w = g.shape
    q = max(1, int(radius / 1.5))
    small = cv2.resize(g, (max(1, w // q), max(1, h // q)), interpolation=cv2.INTER_AREA) if q > 1 else g
    rs = radius / q
    small = cv2.morphologyEx(small, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    k = 2 * int(math.ceil(reach * rs)) + 1
    small = cv2.morphologyEx(small, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)),
                             borderType=cv2.BORDER_REPLICATE)
    # Smooth the closing's blocky steps so they make no edges of their own.
    kb = 2 * int(math.ceil(1.5 * rs)) + 1
    small = cv2.blur(small, (kb, kb), borderType=cv2.BORDER_REPLICATE)
    if q > 1:
        small = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    return small


def board_relative(img: np.ndarray, radius: float) -> np.ndarray:
    """``img`` over :func:`estimate_board` (float32, about 1 on bare board,
    well below on a dark robot)."""
    g = img if img.dtype == np.float32 else img.astype(np.float32)
    return cv2.divide(g, cv2.max(estimate_board(g, radius), 1e-3))


# ---------------------------------------------------------------------------------------------- stage 2


def _nonzero_uv(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column and row (int64) of the nonzero pixels of a uint8 or bool
    image, in row-major order (cv2.findNonZero: several times faster than
    np.nonzero on a sparse image)."""
    pts = cv2.findNonZero(mask.view(np.uint8) if mask.dtype == bool else mask)
    if pts is None:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pts = pts.reshape(-1, 2).astype(np.int64)
    return pts[:, 0], pts[:, 1]


def _edges(rel: np.ndarray, radius: float, min_edge: float):
    """Edge pixels of the board-relative image and their unit gradients."""
    s = max(0.5, 0.12 * radius)
    sm = cv2.GaussianBlur(rel, (0, 0), s)
    gx = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    # A step of height h blurred over about 2.5 sigma has a slope of about h / (2.5 s).
    lo = min_edge / (2.5 * max(s, 1.0))
    u8 = np.clip(sm * 200.0, 0, 255).astype(np.uint8)
    # Canny on the scaled image only for its thin, non-maximum-suppressed edges.
    e = cv2.Canny(u8, 200.0 * lo * 8 * 0.5, 200.0 * lo * 8, L2gradient=True)
    u, v = _nonzero_uv(e)
    dx, dy = gx[v, u], gy[v, u]
    mag = np.hypot(dx, dy)
    ok = mag > lo
    u, v, dx, dy, mag = u[ok], v[ok], dx[ok], dy[ok], mag[ok]
    return u, v, dx / mag, dy / mag


def vote(rel: np.ndarray, radius: float, tolerance: float = 0.12, min_edge: float = 0.08) -> np.ndarray:
    """Outline support per pixel (float32, size of ``rel``): the fraction of a
    dark disc's circumference of ``radius`` px whose edge pixels vote for it."""
    h, w = rel.shape
    u, v, nx, ny = _edges(rel, radius, min_edge)
    radii = radius * np.array([1.0 - tolerance, 1.0 - tolerance / 2, 1.0, 1.0 + tolerance / 2, 1.0 + tolerance])
    acc = np.zeros(h * w, np.float32)
    if len(u):
        # Gradient points from dark to light: the centre lies behind the edge.
        cu = np.rint(u[None, :] - radii[:, None] * nx[None, :]).astype(np.int64).ravel()
        cv = np.rint(v[None, :] - radii[:, None] * ny[None, :]).astype(np.int64).ravel()
        ok = (cu >= 0) & (cu < w) & (cv >= 0) & (cv < h)
        acc = np.bincount(cv[ok] * w + cu[ok], minlength=h * w).astype(np.float32)
    acc = acc.reshape(h, w)
    # Votes of one outline scatter over about a pixel: gather them in a 3x3 box.
    acc = cv2.boxFilter(acc, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
    # A thin edge has about one pixel per unit of length (1.1 on average over directions).
    return acc / np.float32(len(radii) * 2 * math.pi * radius * 1.1)


def find_peaks(score: np.ndarray, radius: float, min_score: float, mask: np.ndarray | None = None):
    """Local maxima of ``score`` over a window of about one radius, above ``min_score``."""
    h = max(1, int(round(0.8 * radius)))
    m = cv2.dilate(score, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * h + 1, 2 * h + 1)))
    peaks = (score >= m) & (score >= min_score)
    if mask is not None:
        peaks &= mask
    return _nonzero_uv(peaks)


def merge_close(uv: np.ndarray, score: np.ndarray, min_dist: float) -> np.ndarray:
    """Keep-mask dropping the weaker of any two points closer than ``min_dist``
    (a plateau gives several maxima for one robot)."""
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


# ---------------------------------------------------------------------------------------------- stage 3


def _ring_samples(img, uv, radius, rho, angles):
    """Samples (N, len(angles), len(rho)) of ``img`` on circles around ``uv``."""
    n = len(uv)
    ca, sa = np.cos(angles).astype(np.float32), np.sin(angles).astype(np.float32)
    r = radius.astype(np.float32)[:, None] * rho.astype(np.float32)[None, :]
    mx = uv[:, 0, None, None].astype(np.float32) + ca[None, :, None] * r[:, None, :]
    my = uv[:, 1, None, None].astype(np.float32) + sa[None, :, None] * r[:, None, :]
    k = len(angles) * len(rho)
    # One row per robot: cv2.remap takes fewer than 32767 rows and columns.
    out = cv2.remap(img, mx.reshape(n, k), my.reshape(n, k), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(n, len(angles), len(rho), *img.shape[2:])


_ANG16 = np.arange(16) * (2 * np.pi / 16)
_RING_IN = np.array([0.66, 0.75, 0.84])    # the PCB annulus, in robot radii
_RING_OUT = np.array([1.2, 1.32, 1.45])    # the board around it


def ring_contrast(sample, uv: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """1 - (PCB annulus / board around it), both robust over angles: about
    0.6-0.8 on a Kilobot, near 0 where the inside is board.

    The annulus must be dark across its width (max over radius) on most of
    the way round (upper quartile over angles: a lit LED, a clip or a leg
    may cover the rest)."""
    if len(uv) == 0:
        return np.zeros(0)
    inner = sample(uv, radius, _RING_IN, _ANG16).min(axis=2)
    outer = sample(uv, radius, _RING_OUT, _ANG16).max(axis=2)
    ring = np.median(inner, axis=1)
    # Touching neighbours darken part of the outside: its upper quartile is
    # the board, and never less than the board estimate itself (1).
    board = np.maximum(np.percentile(outer, 75, axis=1), 1.0)
    return 1.0 - ring / np.maximum(board, 1e-3)


def black_contrast(colour: np.ndarray | None, uv: np.ndarray, radius: np.ndarray) -> np.ndarray | None:
    """:func:`ring_contrast` on the brightest colour channel: 1 - (PCB annulus
    / board around it). The PCB is black, dark in every channel; a drawn
    digit, a coloured mark or a saturated pattern on the board is dark in
    grey but bright in one channel, and scores near 0 or below. None
    without a colour image.

    Parameters
    ----------
    colour : (H, W, 3) uint8 BGR or None
        The image the centres ``uv`` (pixels) and ``radius`` (pixels) are in.
    """
    if colour is None or colour.ndim != 3:
        return None
    if len(uv) == 0:
        return np.zeros(0)
    inner = _ring_samples(colour, uv, radius, _RING_IN, _ANG16).max(axis=3).min(axis=2).astype(np.float32)
    outer = _ring_samples(colour, uv, radius, _RING_OUT, _ANG16).max(axis=3).max(axis=2).astype(np.float32)
    board = np.maximum(np.percentile(outer, 75, axis=1), 1.0)
    return 1.0 - np.median(inner, axis=1) / board


RHO = np.arange(0.55, 1.5, 1.0 / 20.0)     # ray samples, in robot radii
_RHO = RHO.astype(np.float32)


def _fit_circle(e, valid, cos, sin, r0, free_radius):
    """Least squares on e_k = r + dx cos_k + dy sin_k (r fixed to r0 unless free)."""
    w = valid.astype(np.float64)
    ew = np.where(valid, e, 0.0)
    c = np.broadcast_to(cos, w.shape)
    s_ = np.broadcast_to(sin, w.shape)
    wc, ws = w * c, w * s_
    S1, Sc, Ss = w.sum(1), wc.sum(1), ws.sum(1)
    Scc, Scs, Sss = (wc * c).sum(1), (wc * s_).sum(1), (ws * s_).sum(1)
    be, bc, bs = ew.sum(1), (ew * c).sum(1), (ew * s_).sum(1)
    if free_radius:
        M = np.stack([np.stack([S1, Sc, Ss], -1), np.stack([Sc, Scc, Scs], -1), np.stack([Ss, Scs, Sss], -1)], -2)
        det = np.linalg.det(M)
        good = det > 1e-6 * np.maximum(S1, 1) ** 3
        M[~good] = np.eye(3)
        x = np.linalg.solve(M, np.stack([be, bc, bs], -1)[..., None])[..., 0]
        return x[:, 1], x[:, 2], np.where(good, x[:, 0], r0), good
    b1 = bc - r0 * Sc
    b2 = bs - r0 * Ss
    det = Scc * Sss - Scs * Scs
    good = det > 0.05 * np.maximum(S1, 1) ** 2 / 4
    with np.errstate(divide="ignore", invalid="ignore"):
        dx = np.where(good, (Sss * b1 - Scs * b2) / det, 0.0)
        dy = np.where(good, (Scc * b2 - Scs * b1) / det, 0.0)
    return dx, dy, r0.copy(), good


def edge_points(sample, uv: np.ndarray, radius: np.ndarray, rays: int):
    """Distance (N, K) from ``uv`` to the steepest dark-to-light step along each
    of ``rays`` rays, its height (N, K), and the rays' cos, sin (1, K).
    ``sample(uv, radius, rho, angles)`` gives board-relative samples."""
    ang = np.arange(rays) * (2 * np.pi / rays)
    P = sample(uv, radius, _RHO, ang).astype(np.float32)                   # (N, K, J)
    # Above the board level is a lit LED, glare or a glossy battery: clipped,
    # so only the step from the dark PCB up to the board counts (the board
    # itself may be brighter under the lamp).
    top = np.maximum(P[..., _RHO >= 1.2].mean(axis=(1, 2)), 1.0)
    P = np.minimum(P, 1.05 * top[:, None, None])
    # Smooth along the ray a little, then the step over two samples.
    d = P[..., 2:] - P[..., :-2]                                           # centred at j + 1
    j = d.argmax(axis=2)
    n, k = j.shape
    ii, kk = np.meshgrid(np.arange(n), np.arange(k), indexing="ij")
    dm = d[ii, kk, j]
    dl = d[ii, kk, np.maximum(j - 1, 0)]
    dr = d[ii, kk, np.minimum(j + 1, d.shape[2] - 1)]
    den = dl - 2 * dm + dr
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (dl - dr) / den, 0.0)
    off = np.clip(off, -0.5, 0.5)
    step = 1.0 / 20.0
    e = (_RHO[0] + (j + 1 + off) * step) * radius[:, None]
    return e, dm, np.cos(ang)[None, :], np.sin(ang)[None, :]


def refine_centres(sample, uv: np.ndarray, radius: np.ndarray, rays: int = 32, min_rays: int = 6,
                   iters: int = 2, skip: np.ndarray | None = None):
    """Sub-pixel centres from the outer edge. Returns (uv, fitted, radius_fit,
    inliers): inliers the fraction of rays whose edge lies on the fitted circle."""
    n = len(uv)
    if n == 0:
        return uv, np.zeros(0, bool), np.zeros(0), np.zeros(0)
    uv = uv.astype(np.float64).copy()
    fitted = np.zeros(n, bool)
    rfit = np.full(n, np.nan)
    inl = np.zeros(n)
    for it in range(iters):
        e, h, cos, sin = edge_points(sample, uv, radius, rays)
        # Rays into a touching neighbour or its shadow show a weak step, or none.
        q = (3 * h.shape[1]) // 4
        hmax = np.partition(h, q, axis=1)[:, q:q + 1]
        valid = h > 0.35 * hmax
        if skip is not None:
            valid &= ~skip
        r0 = radius.astype(np.float64)
        # Iteratively reweighted: rays whose step is an LED's glow, a clip or
        # a neighbour drop out as the tolerance tightens.
        use = valid
        for tol in ((0.3, 0.15, 0.08) if it == 0 else (0.15, 0.08)):
            dx, dy, rr, good = _fit_circle(e, use, cos, sin, r0, free_radius=True)
            rr = np.clip(rr, 0.75 * r0, 1.25 * r0)
            res = e - (rr[:, None] + dx[:, None] * cos + dy[:, None] * sin)
            use = valid & (np.abs(res) < np.maximum(tol * radius[:, None], 0.6))
        valid = use
        dx, dy, rr, good = _fit_circle(e, valid, cos, sin, r0, free_radius=True)
        inl = valid.mean(1)
        good &= valid.sum(1) >= min_rays
        # A vote peak can sit well off the centre when part of the outline
        # lies against something dark (a wall, a neighbour): the first fit
        # may move further than the second.
        lim = (0.75 if it == 0 else 0.35) * radius
        good &= (np.abs(dx) < lim) & (np.abs(dy) < lim) & (np.abs(rr - r0) < 0.25 * r0)
        uv[good, 0] += dx[good]
        uv[good, 1] += dy[good]
        rfit = np.where(good, rr, np.nan)
        fitted = good
    return uv, fitted, rfit, inl


_CELL = np.r_[[0.0], 0.33 * np.cos(np.arange(12) * np.pi / 6)], np.r_[[0.0], 0.33 * np.sin(np.arange(12) * np.pi / 6)]


def centre_level(img: np.ndarray, uv: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Mean brightness of the robot's middle: its centre and a ring at 0.33 R
    (the ring's mean does not change as the robot turns)."""
    if len(uv) == 0:
        return np.zeros(0)
    ox, oy = _CELL
    mx = (uv[:, 0, None] + radius[:, None] * ox[None]).astype(np.float32)
    my = (uv[:, 1, None] + radius[:, None] * oy[None]).astype(np.float32)
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32).mean(1)


def led_directions(colour: np.ndarray | None, uv: np.ndarray, radius: np.ndarray, offset: float,
                   min_level: float, samples: int = 32) -> np.ndarray:
    """Unit vectors (N, 2) from centre towards the lit LED, NaN where none is lit.

    The LED sits on a known circle; a coloured LED shows as chroma there, a
    white one as brightness above the ring's median."""
    if colour is None or colour.ndim != 3 or len(uv) == 0:
        return np.full((len(uv), 2), np.nan)
    from .raycast import led_directions as compiled   # numba, loaded on first use
    return compiled(colour, uv, radius, offset, min_level, samples)


# ---------------------------------------------------------------------------------------------- the call


def _sampler(ref_img, board, f):
    """Board-relative samples on circles of the refinement image: divided by
    the board model (detection resolution, ``f`` times coarser) sampled at
    the same points."""
    def sample(uv, radius, rho, angles):
        v = _ring_samples(ref_img, uv, radius, rho, angles).astype(np.float32)
        b = _ring_samples(board, (uv - (f - 1) / 2.0) / f, radius / f, rho, angles)
        return v / np.maximum(b, 1e-3)
    return sample


def _paint_board(rel: np.ndarray, uv: np.ndarray, R: float) -> None:
    """Paint discs of radius R + 0.7 px around ``uv`` (detection px) as bare
    board (1) in the board-relative image ``rel``, in place."""
    r = int(round((R + 0.7) * 16))
    for (x, y) in uv:
        cv2.circle(rel, (int(round(x * 16)), int(round(y * 16))), r, 1.0, -1, cv2.LINE_8, shift=4)


def _has_dark_neighbour(rel, uv, R):
    """Whether the board one diameter from each centre is dark somewhere (a
    touching neighbour, maybe not yet found)."""
    if len(uv) == 0:
        return np.zeros(0, bool)
    ring = _ring_samples(rel, uv, np.full(len(uv), R), np.array([2.0]), _ANG16)[..., 0]
    return ring.min(axis=1) < 0.6


def _painted(sample, uv_found, r_found, own=None):
    """A sampler that reads robots already found as bare board (1).
    ``own`` (N,): for each robot the sampler will be asked about, in order,
    its own index among those found (it is not painted over itself), -1
    for none."""
    from scipy.spatial import cKDTree
    uv_found = np.asarray(uv_found, np.float64)
    tree = cKDTree(uv_found)
    r_paint = (np.asarray(r_found, np.float64) + 0.7).astype(np.float32)
    rmax = float(np.max(r_paint))
    k = min(len(uv_found), 8)
    cf = np.vstack([uv_found, [[np.inf, np.inf]]]).astype(np.float32)   # row n: no robot
    rf = np.r_[r_paint, np.float32(0.0)]

    def painted(uv, radius, rho, angles):
        v = sample(uv, radius, rho, angles)
        # Only the few robots within reach of a sampled circle can cover it.
        reach = float(np.max(radius) * np.max(rho)) + rmax
        _, j = tree.query(uv, k=k, distance_upper_bound=reach)
        j = np.asarray(j).reshape(len(uv), k)
        if own is not None:
            j = np.where(j == np.asarray(own)[:, None], len(uv_found), j)
        ca, sa = np.cos(angles).astype(np.float32), np.sin(angles).astype(np.float32)
        r = radius.astype(np.float32)[:, None] * rho.astype(np.float32)[None, :]
        px = uv[:, 0, None, None].astype(np.float32) + ca[None, :, None] * r[:, None, :]     # (N, A, J)
        py = uv[:, 1, None, None].astype(np.float32) + sa[None, :, None] * r[:, None, :]
        hit = np.zeros(px.shape, bool)
        for m in range(k):
            c = cf[j[:, m]]
            rr = rf[j[:, m]][:, None, None]
            dx = px - c[:, 0, None, None]
            dy = py - c[:, 1, None, None]
            hit |= dx * dx + dy * dy < rr * rr
        v = v.copy()
        v[hit] = 1.0
        return v
    return painted


_ANG12 = np.arange(12) * (2 * np.pi / 12)


def neighbour_hypotheses(rel: np.ndarray, uv: np.ndarray, radius: float, mask: np.ndarray | None = None,
                         min_contrast: float = 0.25) -> np.ndarray:
    """Where an unfound robot touching one already found may sit.

    In a packed cluster the outline between two touching robots is a dark
    rim against a dark rim: hardly an edge, so the middle of a cluster
    casts almost no votes. Its robots are where the packing puts them: a
    diameter from a robot already found. Each found robot proposes the 12
    points a diameter away; those whose PCB annulus is dark against what
    lies around it in ``rel`` (found robots painted out as board) are kept.

    Parameters
    ----------
    rel : (H, W) float32
        Board-relative detection image with the robots found painted as board (1).
    uv : (N, 2)
        Centres of the robots found, detection pixels.
    radius : float
        Robot radius, detection pixels.
    mask : (H, W) bool, optional
        Where robot centres may be.

    Returns
    -------
    (M, 2) float
        Candidate centres, detection pixels, at least a radius apart.
    """
    if len(uv) == 0:
        return np.zeros((0, 2))
    h, w = rel.shape
    c = (uv[:, None, :] + 2.05 * radius * np.stack([np.cos(_ANG12), np.sin(_ANG12)], 1)[None]).reshape(-1, 2)
    inside = (c[:, 0] >= radius) & (c[:, 0] < w - radius) & (c[:, 1] >= radius) & (c[:, 1] < h - radius)
    c = c[inside]
    if mask is not None and len(c):
        c = c[mask[np.rint(c[:, 1]).astype(int), np.rint(c[:, 0]).astype(int)]]
    if len(c) == 0:
        return c
    # Not on a robot already found.
    from scipy.spatial import cKDTree
    d, _ = cKDTree(uv).query(c)
    c = c[d > 1.6 * radius]

    def on_rel(uv_, r_, rho, angles):
        return _ring_samples(rel, uv_, r_, rho, angles)
    con = ring_contrast(on_rel, c, np.full(len(c), radius))
    c, con = c[con >= 0.6 * min_contrast], con[con >= 0.6 * min_contrast]
    keep = merge_close(c, con, 0.9 * radius)
    return c[keep]


# Vote peaks down to this share of min_support are fitted too, and kept on
# the stronger evidence of the ray fit and a clear ring.
_WEAK_SUPPORT = 0.7
_WEAK_INLIERS = 0.6
# A clear PCB ring: this much above min_contrast (a Kilobot shows about 0.6,
# a robot's soft shadow 0.26-0.31).
CLEAR_RING = 0.1
# Fits closer than this many radii are of one robot.
_ONE_ROBOT = 1.75


def _detect_round(rel, sample, p, mask, radius_ref, found, roi=None, colour=None):
    """One round of votes, peaks, fits and checks; peaks next to robots of
    earlier rounds only, and not on them. ``roi`` (x0, y0, x1, y1): vote
    only there (detection pixels)."""
    R = float(p.radius)
    f = p.ref_factor
    x0, y0 = 0, 0
    rel_all = rel
    if roi is not None:
        x0, y0, x1, y1 = roi
        rel = rel[y0:y1, x0:x1]
        mask_roi = None if mask is None else mask[y0:y1, x0:x1]
    else:
        mask_roi = mask
    score = vote(rel, R, p.radius_tolerance, p.min_edge)
    # Inside a cluster only the arcs facing robots already painted out vote:
    # a robot there needs less support, and must sit a diameter from one.
    u, v = find_peaks(score, R, p.min_support * (0.4 if found else _WEAK_SUPPORT), mask_roi)
    s = score[v, u].astype(np.float64)
    uv = np.stack([u + x0, v + y0], 1).astype(np.float64)
    # Whether a candidate touches a robot found by construction.
    touching = np.zeros(len(uv), bool)
    if found:
        from scipy.spatial import cKDTree
        prev_det = (np.concatenate([g[0] for g in found]) - (f - 1) / 2.0) / f
        hyp = neighbour_hypotheses(rel_all, prev_det, R, mask, p.min_contrast)
        if len(hyp) and len(uv):
            # Where both propose one robot the vote peak stands for both.
            touching = cKDTree(hyp).query(uv)[0] <= 0.8 * R
            hyp = hyp[cKDTree(uv).query(hyp)[0] > 0.8 * R]
        hs = score[np.clip(np.rint(hyp[:, 1]).astype(int) - y0, 0, score.shape[0] - 1),
                   np.clip(np.rint(hyp[:, 0]).astype(int) - x0, 0, score.shape[1] - 1)]
        uv = np.concatenate([uv, hyp])
        s = np.concatenate([s, hs.astype(np.float64)])
        touching = np.concatenate([touching, np.ones(len(hyp), bool)])
    if len(uv) == 0:
        return None
    keep = merge_close(uv, s, 1.0 * R)
    uv, s, touching = uv[keep] * f + (f - 1) / 2.0, s[keep], touching[keep]
    if found:
        prev = np.concatenate([g[0] for g in found])
        d, _ = cKDTree(prev).query(uv)
        keep = (d > 1.4 * R * f) & (d < 2.6 * R * f)
        uv, s, touching = uv[keep], s[keep], touching[keep]
        if len(uv) == 0:
            return None
    rad = (np.full(len(uv), R * f) if radius_ref is None else np.asarray(radius_ref(uv), float))
    if found:
        # Only robots hidden among dark neighbours are looked for in these
        # rounds: much of the way round them is darker than board in the frame
        # (a neighbour hypothesis touches a robot found by construction).
        outer = sample(uv, rad, _RING_OUT, _ANG16).max(axis=2)
        keep = ((outer < 0.85).mean(axis=1) >= 0.4) | touching
        uv, s, rad = uv[keep], s[keep], rad[keep]
        if len(uv) == 0:
            return None
        sample = _painted(sample, np.concatenate([g[0] for g in found]), np.concatenate([g[3] for g in found]))
    uv, fitted, rfit, inl = refine_centres(sample, uv, rad, p.rays, p.min_rays)
    con = ring_contrast(sample, uv, rad)
    black = black_contrast(colour, uv, rad)
    if black is not None:
        con = np.minimum(con, black)
    keep = (con >= p.min_contrast) & fitted & (inl >= p.min_inliers)
    if not found:
        # A weakly voted peak (a compressed or defocused outline breaks into
        # short edges) stands only on a clear circle and a clear PCB ring.
        weak = s < p.min_support
        keep &= ~weak | ((inl >= _WEAK_INLIERS) & (con >= p.min_contrast + CLEAR_RING))
    uv, s, fitted, rad, rfit, con = uv[keep], s[keep], fitted[keep], rad[keep], rfit[keep], con[keep]
    # Two peaks that converged on the same robot: rigid discs are two radii
    # apart at the least, so two fits closer than 1.75 are one robot (a fit
    # pulled half off a robot towards its LED glow or shadow, 1.2 radii
    # from one on it, was a second robot).
    keep = merge_close(uv, s + fitted + con, _ONE_ROBOT * float(np.median(rad)) if len(rad) else 1.0)
    uv, s, fitted, rad, rfit, con = uv[keep], s[keep], fitted[keep], rad[keep], rfit[keep], con[keep]
    if found and len(uv):
        from scipy.spatial import cKDTree
        d, _ = cKDTree(np.concatenate([g[0] for g in found])).query(uv)
        keep = d > 1.4 * R * f
        uv, s, fitted, rad, rfit, con = uv[keep], s[keep], fitted[keep], rad[keep], rfit[keep], con[keep]
    if len(uv) == 0:
        return None
    return uv, s, fitted, rad, rfit, con


def led_rays(colour, uv: np.ndarray, radius: np.ndarray, p: RobotDetectorParams,
             half_width: float = 0.6) -> np.ndarray | None:
    """(N, rays) rays within ``half_width`` radians of each robot's lit LED,
    None without colour or lit LEDs. The LED sits at the rim and its glow
    moves the edge outwards there; in a pack the few rays through the gaps
    are all a robot's own edge has, and one glowing side pulls its centre
    towards the LED."""
    if colour is None or colour.ndim != 3 or not p.led or len(uv) == 0:
        return None
    d = led_directions(colour, uv, radius, p.led_offset, p.led_min)
    lit = np.isfinite(d[:, 0])
    if not lit.any():
        return None
    ang = np.arange(p.rays) * (2 * np.pi / p.rays)
    a = np.arctan2(d[:, 1], d[:, 0])
    off = np.abs(np.angle(np.exp(1j * (ang[None, :] - a[:, None]))))
    return lit[:, None] & (off < half_width)


def _explain_packed(sample, colour, rel, mask, radius_ref, uv, s, fitted, rad, rfit, con, p, rounds: int = 6):
    """Packed clusters, explained robot by robot against all the others.

    Each robot with a dark neighbour is refitted with every other robot
    painted out as board; what then shows no PCB annulus of its own, or
    no outline, was a gap between robots or a fit across two and goes.
    Rigid discs cannot overlap: of two closer than 1.75 radii the weaker
    goes. The holes this leaves, and robots packed too deep for the
    votes, are looked for a diameter from the robots kept, against the
    same painted neighbours. A few rounds, until nothing changes."""
    R = float(p.radius)
    f = p.ref_factor
    cols = [uv, s, fitted, rad, rfit, con]
    for k in range(rounds + 1):
        uv, s, fitted, rad, rfit, con = cols
        n0 = len(uv)
        uv_det = (uv - (f - 1) / 2.0) / f
        near = np.flatnonzero(_has_dark_neighbour(rel, uv_det, R))
        drop = np.zeros(n0, bool)
        if len(near):
            r_paint = np.where(np.isfinite(rfit), rfit, rad)
            smp = _painted(sample, uv, r_paint, own=near)
            new, ok, rf, inl = refine_centres(smp, uv[near], rad[near], p.rays, p.min_rays, iters=1,
                                              skip=led_rays(colour, uv[near], rad[near], p))
            # Only small corrections: a packed robot cannot move far.
            ok &= np.hypot(*(new - uv[near]).T) < 0.3 * rad[near]
            uv, rfit = uv.copy(), rfit.copy()
            uv[near[ok]] = new[ok]
            rfit[near[ok]] = rf[ok]
            own = ring_contrast(_painted(sample, uv, np.where(np.isfinite(rfit), rfit, rad), own=near),
                                uv[near], rad[near])
            drop[near] = (own < p.min_contrast) | (inl < p.min_inliers)
            con = con.copy()
            con[near] = np.minimum(con[near], own)
        cols = [a[~drop] for a in (uv, s, fitted, rad, rfit, con)]
        keep = merge_close(cols[0], cols[1] + cols[5] + cols[2], 1.75 * float(np.median(cols[3])))
        cols = [a[keep] for a in cols]
        if k == rounds:
            break
        added = _fill_holes(sample, colour, rel, mask, radius_ref, cols, p)
        if added is not None:
            cols = [np.concatenate([a, b]) for a, b in zip(cols, added)]
        if added is None and len(cols[0]) == n0 and not drop.any():
            break
    return tuple(cols)


def _fill_holes(sample, colour, rel, mask, radius_ref, cols, p):
    """Robots a diameter from those found, against them painted out; None if none."""
    uv, s, fitted, rad, rfit, con = cols
    if len(uv) == 0:
        return None
    R = float(p.radius)
    f = p.ref_factor
    uv_det = (uv - (f - 1) / 2.0) / f
    near = _has_dark_neighbour(rel, uv_det, R)
    if not near.any():
        return None
    rel_p = rel.copy()
    _paint_board(rel_p, uv_det, R)
    hyp = neighbour_hypotheses(rel_p, uv_det[near], R, mask, p.min_contrast)
    if len(hyp) == 0:
        return None
    from scipy.spatial import cKDTree
    hyp = hyp[cKDTree(uv_det).query(hyp)[0] > 1.6 * R]
    if len(hyp) == 0:
        return None
    c = hyp * f + (f - 1) / 2.0
    r = np.full(len(c), R * f) if radius_ref is None else np.asarray(radius_ref(c), float)
    r_paint = np.where(np.isfinite(rfit), rfit, rad)
    smp = _painted(sample, uv, r_paint)
    c, ok, rf, inl = refine_centres(smp, c, r, p.rays, p.min_rays)
    cc = ring_contrast(smp, c, r)
    black = black_contrast(colour, c, r)
    if black is not None:
        cc = np.minimum(cc, black)
    ok &= (cc >= p.min_contrast) & (inl >= p.min_inliers)
    ok &= cKDTree(uv).query(c)[0] > 1.75 * R * f
    if mask is not None:
        cd = np.rint((c - (f - 1) / 2.0) / f).astype(int)
        h, w = mask.shape
        inside = (cd[:, 0] >= 0) & (cd[:, 0] < w) & (cd[:, 1] >= 0) & (cd[:, 1] < h)
        ok[inside] &= mask[cd[inside, 1], cd[inside, 0]]
        ok &= inside
    if not ok.any():
        return None
    c, cc, inl, r, rf = c[ok], cc[ok], inl[ok], r[ok], rf[ok]
    keep = merge_close(c, cc + inl, 1.75 * R * f)
    c, cc, inl, r, rf = c[keep], cc[keep], inl[keep], r[keep], rf[keep]
    return c, inl, np.ones(len(c), bool), r, rf, cc


def detect_robots(det_img: np.ndarray, ref_img: np.ndarray, p: RobotDetectorParams,
                  colour: np.ndarray | None = None, mask: np.ndarray | None = None,
                  radius_ref=None, board: np.ndarray | None = None) -> RobotDetections:
    """Robots in one frame, at two resolutions.

    Parameters
    ----------
    det_img : (H, W) grey, float32 or uint8
        Detection image, robot radius ``p.radius`` px.
    ref_img : (H f, W f) grey, uint8 or float32
        Refinement image at ``f = p.ref_factor`` times the detection
        resolution, where edges are fitted.
    colour : (H f, W f, 3) uint8 BGR, optional
        The refinement image in colour, for the LEDs.
    mask : (H, W) bool, optional
        Where robot centres may be.
    radius_ref : callable, optional
        uv (refinement px) -> robot radius (refinement px) when the lens
        makes it vary over the image.
    board : (H, W) float32, optional
        The bare board at the detection resolution, in the grey levels of
        both images (a learned board model). Without it the board is
        estimated from the image itself (a grey closing).

    Returns
    -------
    RobotDetections
        Centres in refinement pixels (pixel centres at integers).
    """
    R = float(p.radius)
    if board is not None:
        rel = cv2.divide(det_img.astype(np.float32), board.astype(np.float32), dtype=cv2.CV_32F)
    else:
        rel = board_relative(det_img, R)
    f = p.ref_factor
    if board is not None:
        board = board.astype(np.float32)
        sample = _sampler(ref_img, board, f)
    else:
        ref_rel = board_relative(ref_img, R * f) if f > 1 else rel

        def sample(uv_, r_, rho, angles):
            return _ring_samples(ref_rel, uv_, r_, rho, angles)
    found = []
    rel_k = rel
    roi = None
    H, W = rel.shape
    for k in range(max(1, p.peel_rounds + 1)):
        got = _detect_round(rel_k, sample, p, mask, radius_ref, found, roi, colour)
        if got is None:
            break
        found.append(got)
        if k == p.peel_rounds:
            break
        # Peel: paint the robots found as bare board. A robot packed inside a
        # cluster shows no edge against its neighbours; once they are
        # painted out its outline stands against "board" and votes -- in a
        # box around the robots with a dark neighbour only.
        uv_det = (got[0] - (f - 1) / 2.0) / f
        near = _has_dark_neighbour(rel_k, uv_det, R)
        if not near.any():
            break
        lo = np.floor(uv_det[near].min(0) - 3.5 * R).astype(int)
        hi = np.ceil(uv_det[near].max(0) + 3.5 * R).astype(int) + 1
        roi = (max(lo[0], 0), max(lo[1], 0), min(hi[0], W), min(hi[1], H))
        if k == 0:
            rel_k = rel_k.copy()
        _paint_board(rel_k, uv_det, R)
    if not found:
        return RobotDetections.empty()
    uv, s, fitted, rad, rfit, con = (np.concatenate(a) for a in zip(*found))
    if len(found) > 1 and p.polish:
        uv, s, fitted, rad, rfit, con = _explain_packed(sample, colour, rel, mask, radius_ref,
                                                        uv, s, fitted, rad, rfit, con, p)
    cell = centre_level(ref_img, uv, rad)
    if p.led:
        d = led_directions(colour, uv, rad, p.led_offset, p.led_min)
        led = uv + d * (p.led_offset * rad)[:, None]
    else:
        led = np.full((len(uv), 2), np.nan)
    return RobotDetections(uv, s, led, fitted, cell, rfit, con)


def _halvings(radius: float, target: float) -> int:
    k = 0
    while radius / 2 ** (k + 1) >= target:
        k += 1
    return k


def _halve(img: np.ndarray, times: int) -> np.ndarray:
    for _ in range(times):
        h, w = img.shape[:2]
        img = cv2.resize(img, (w // 2, h // 2), interpolation=cv2.INTER_LINEAR)
    return img


_CHANNELS = np.ones((1, 3), np.uint8)


def black_level(image: np.ndarray) -> np.ndarray:
    """The brightest channel of a BGR image (grey stays grey). The PCB is
    dark in every channel; ink, coloured marks and saturated light are not,
    so in this image only black things are dark."""
    if image.ndim != 3:
        return image
    h, w, c = image.shape
    if c != 3:
        return cv2.max(cv2.max(image[..., 0], image[..., 1]), image[..., 2])
    image = np.ascontiguousarray(image)
    # The row's bytes as one image: a 1 x 3 dilation puts each pixel's
    # brightest channel on its first byte (a third cheaper than cv2.max of
    # the channel views, which cv2 copies out one by one).
    m = cv2.dilate(image.reshape(h, w * 3), _CHANNELS, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(m[:, ::3])


def locate(image: np.ndarray, radius_px: float, *, min_support: float = 0.35, min_contrast: float = 0.25,
           mask: np.ndarray | None = None, led: bool = True, detect_radius_px: float = 5.0,
           refine_radius_px: float = 12.0, packed: bool = True) -> RobotDetections:
    """Kilobots in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8
        Grey or BGR frame.
    radius_px : float
        Robot radius in image pixels (half the PCB's 33 mm).
    min_support : float
        Fraction of the outline that must vote for a centre, 0..1.
    min_contrast : float
        How much darker the PCB ring must be than the board around it, 0..1.
    mask : (H, W) bool, optional
        Where robot centres may be (e.g. the table).
    led : bool
        Read headings from lit LEDs.
    detect_radius_px, refine_radius_px : float
        The image is halved until a robot is about this many pixels in
        radius for finding (never below it), and for fitting edges.

    Returns
    -------
    RobotDetections
        ``uv`` (N, 2) centres in image pixels (pixel centres at integers,
        x right, y down), ``led_uv`` a point towards the lit LED (NaN where
        none is lit), ``score`` the outline support, ``radius`` the fitted
        radius in image pixels.
    """
    if radius_px <= 0 or not np.isfinite(radius_px):
        raise ValueError(f"radius_px must be positive, got {radius_px!r}")
    colour = image if image.ndim == 3 else None
    grey = black_level(image)
    ref_h = _halvings(radius_px, refine_radius_px)
    ref_grey = _halve(grey, ref_h)
    ref_col = _halve(colour, ref_h) if colour is not None else None
    det_h = _halvings(radius_px / 2 ** ref_h, detect_radius_px)
    det = _halve(ref_grey, det_h)
    scale = 2 ** (ref_h + det_h)
    m = None
    if mask is not None:
        m = cv2.resize(mask.astype(np.uint8), (det.shape[1], det.shape[0]), interpolation=cv2.INTER_NEAREST) > 0
    p = RobotDetectorParams(radius_px / scale, ref_factor=2 ** det_h, min_support=min_support,
                            min_contrast=min_contrast, led=led, peel_rounds=6 if packed else 0)
    d = detect_robots(det.astype(np.float32), ref_grey, p, ref_col, m)
    s = 2 ** ref_h
    # Refinement pixel centres sit at s j + (s - 1) / 2 in the full image.
    uv = d.uv * s + (s - 1) / 2.0
    led_uv = d.led_uv * s + (s - 1) / 2.0
    rad = d.radius * s if d.radius is not None else np.full(len(uv), np.nan)
    return RobotDetections(uv, d.score, led_uv, d.fitted, d.cell, rad, d.contrast)


@dataclass(frozen=True)
class RadiusEstimate:
    radius_px: float            # robot radius in image pixels (NaN: no robot seen)
    robots: int                 # clear robots found at that radius (the best of the first frames)
    searched: tuple             # (smallest, largest) radius tried, px
    scores: dict                # radius tried -> evidence (coherent outline pixels, first frame)


def estimate_radius(frames, min_radius_px: float = 5.0, max_radius_px: float = 80.0,
                    step: float = 1.15) -> RadiusEstimate:
    """The robot radius in pixels of a recording, from a few of its frames.

    Robots are looked for at radii on a geometric grid from ``min_radius_px``
    to ``max_radius_px``; at each the evidence is the summed outline support
    of the clear robots found (support >= 0.5, ring contrast >= 0.4): many
    round, dark bodies of one size, each with a clear outline. Specks and
    clutter give a few weak candidates at every size; the robots give many
    strong ones at theirs. The best radius is then refined to the median of
    the radii fitted to those robots' outlines.

    Parameters
    ----------
    frames : iterable of (H, W) or (H, W, 3) uint8
        A few frames (the first seconds of a video).
    min_radius_px, max_radius_px : float
        Range searched, image pixels.
    step : float
        Ratio between radii tried.

    Returns
    -------
    RadiusEstimate
        ``radius_px`` NaN when no radius shows a clear robot.
    """
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ValueError("estimate_radius needs at least one frame")
    h, w = frames[0].shape[:2]
    hi = max(min_radius_px, min(max_radius_px, 0.25 * min(h, w)))
    n = max(1, int(math.floor(math.log(hi / min_radius_px) / math.log(step))) + 1)
    radii = min_radius_px * step ** np.arange(n)
    def evidence(f, r):
        d = locate(f, float(r), led=False, packed=False)
        good = (d.score >= 0.5) & (d.contrast >= 0.4)
        # Coherent edge pixels: support x circumference, summed over robots.
        return float(d.score[good].sum()) * 2 * math.pi * r, d.radius[good & np.isfinite(d.radius)]

    scores, best = {}, (0.0, math.nan)
    for r in radii:
        ev, _ = evidence(frames[0], r)
        scores[round(float(r), 1)] = round(ev, 1)
        if ev > best[0]:
            best = (ev, float(r))
    if not np.isfinite(best[1]):
        return RadiusEstimate(math.nan, 0, (float(radii[0]), float(radii[-1])), scores)
    # Refine on every frame given: the median fitted outline, then once more there.
    r = best[1]
    for _ in range(2):
        fits = np.concatenate([evidence(f, r)[1] for f in frames])
        if len(fits):
            r = float(np.median(fits))
    count = max(int(np.count_nonzero(np.isfinite(evidence(f, r)[1]))) for f in frames[:3])
    return RadiusEstimate(r, count, (float(radii[0]), float(radii[-1])), scores)
