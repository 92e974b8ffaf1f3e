"""Robots frame after frame at a cost that follows the robots, not the image.

A full search (:func:`vision.robots.detect_robots`: votes over the whole
image, peaks, ring checks, edge fits, peel rounds for packed clusters) costs
the same on every frame whatever happened since the last one. Between two
frames a Kilobot moves a millimetre or so, so once a robot is tracked its
outline is refitted where the tracker expects it instead:

1. **Refine in place.** Every robot the tracker follows is refitted from its
   predicted centre by the same ray edge fit the full search ends with
   (:func:`vision.robots.refine_centres`), all robots at once, with its
   known neighbours painted out as bare board (an analytic ray-disc test per
   ray, so a packed robot's outline stands against "board" all round). It is
   kept when the fit converged near the prediction, enough rays agree on
   the circle and the PCB ring is dark against the board around it (the
   full search's ring checks); otherwise it is searched for.
2. **Search where something may be new.** The full search runs on crops
   only: a band of rows that moves down the image every frame (the whole
   image every ``sweep_frames`` frames, so a robot put down anywhere is
   found within that many frames), windows around the robots whose refit
   failed and around lost tracks, and the image borders where a robot can
   come into view from the table. What it finds next to a refitted robot is
   that robot again and is dropped.

With no robot followed (the first frame, after a reset, an empty table) the
whole image is searched.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .robots import (_ANG16, _RING_IN, _RING_OUT, RobotDetections, RobotDetectorParams, _ring_samples, centre_level,
                     find_peaks, led_directions, merge_close, vote)
from .robots import _sampler as board_sampler


def neighbours(uv: np.ndarray, reach: float, others: np.ndarray | None = None, k: int = 8) -> np.ndarray:
    """For each robot the centres (N, M, 2) of the others within ``reach``
    px (among ``uv`` and ``others``); far away where there are fewer."""
    n = len(uv)
    pool = uv if others is None or not len(others) else np.concatenate([uv, others])
    if n == 0 or len(pool) < 2:
        return np.zeros((n, 0, 2))
    d, j = cKDTree(pool).query(uv, k=min(k + 1, len(pool)), distance_upper_bound=reach)
    j = np.where(np.isfinite(d) & (j != np.arange(n)[:, None]), j, -1)
    # Keep only columns that hold a neighbour of some robot.
    j = j[:, (j >= 0).any(axis=0)]
    return np.where((j >= 0)[..., None], pool[np.maximum(j, 0)], 1e9)


def painted_sampler(sample, q: np.ndarray, r_paint: float):
    """A sampler that reads, for robot i, its neighbours' discs (centres
    ``q[i]`` (M, 2), radius ``r_paint``, refinement px) as bare board (1),
    from the robot's own radius outwards. Exact per ray: where the ray
    enters and leaves each disc. ``sample`` must return a new array."""
    if q.shape[1] == 0:
        return sample
    q = q.astype(np.float32)
    r2 = np.float32(r_paint ** 2)

    def painted(uv, radius, rho, angles):
        v = sample(uv, radius, rho, angles)
        c, s = np.cos(angles).astype(np.float32), np.sin(angles).astype(np.float32)
        d = q - uv[:, None, :].astype(np.float32)                # (N, M, 2)
        along = d[..., 0, None] * c + d[..., 1, None] * s        # (N, M, A)
        h2 = r2 - ((d ** 2).sum(-1)[..., None] - along ** 2)
        h = np.sqrt(np.maximum(h2, 0))
        miss = h2 <= 0
        t_in = np.where(miss, np.inf, along - h).min(axis=1)     # (N, A)
        t_out = np.where(miss, -np.inf, along + h).max(axis=1)
        # Never inside the robot's own outline: a neighbour predicted too
        # close (or a false one) must not wipe the robot out.
        rr = radius.astype(np.float32)
        t_in = np.maximum(t_in, rr[:, None])
        t = rr[:, None] * np.asarray(rho, np.float32)[None, :]   # (N, J)
        paint = (t[:, None, :] >= t_in[..., None]) & (t[:, None, :] <= t_out[..., None])
        np.copyto(v, np.float32(1.0), where=paint)
        return v
    return painted


def _fit_circles(e, w, B):
    """Weighted least squares of e_k = r + dx cos_k + dy sin_k for every
    robot at once. ``B`` (K, 6): 1, cos, sin, cos^2, cos sin, sin^2 of the
    rays. Returns dx, dy, r, good."""
    S = w @ B                                                  # (N, 6)
    b = (w * e) @ B[:, :3]                                     # (N, 3)
    S1, Sc, Ss, Scc, Scs, Sss = S.T
    # Cramer's rule on the symmetric 3x3 normal equations.
    c00 = Scc * Sss - Scs * Scs
    c01 = Scs * Ss - Sc * Sss
    c02 = Sc * Scs - Scc * Ss
    det = S1 * c00 + Sc * c01 + Ss * c02
    good = det > 1e-6 * np.maximum(S1, 1) ** 3
    det = np.where(good, det, 1.0)
    c11 = S1 * Sss - Ss * Ss
    c12 = Sc * Ss - S1 * Scs
    c22 = S1 * Scc - Sc * Sc
    be, bc, bs = b.T
    r = (c00 * be + c01 * bc + c02 * bs) / det
    dx = (c01 * be + c11 * bc + c12 * bs) / det
    dy = (c02 * be + c12 * bc + c22 * bs) / det
    return dx, dy, r, good


_RHO = np.arange(0.55, 1.5, 1.0 / 20.0).astype(np.float32)   # ray samples, in robot radii (as the full search)
_RHO_K = int(np.argmax(_RHO >= 1.2))   # the samples from 1.2 R out: the board beyond


def edge_steps(sample, uv: np.ndarray, radius: np.ndarray, rays: int):
    """:func:`vision.robots.edge_points` (distance to the steepest
    dark-to-light step along each ray, sub-sample, and its height), with
    gathers along the last axis instead of index grids."""
    ang = np.arange(rays) * (2 * np.pi / rays)
    P = sample(uv, radius, _RHO, ang).astype(np.float32, copy=False)     # (N, K, J)
    # Above the board level is a lit LED, glare or a glossy battery: clipped.
    top = np.maximum(P[..., _RHO_K:].mean(axis=(1, 2)), 1.0)
    P = np.minimum(P, (1.05 * top)[:, None, None])
    d = P[..., 2:] - P[..., :-2]                                           # centred at j + 1
    j = d.argmax(axis=2)[..., None]
    dm = np.take_along_axis(d, j, 2)[..., 0]
    dl = np.take_along_axis(d, np.maximum(j - 1, 0), 2)[..., 0]
    dr = np.take_along_axis(d, np.minimum(j + 1, d.shape[2] - 1), 2)[..., 0]
    den = dl - 2 * dm + dr
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (dl - dr) / den, 0.0)
    off = np.clip(off, -0.5, 0.5)
    e = (_RHO[0] + (j[..., 0] + 1 + off) * (1.0 / 20.0)) * radius[:, None]
    return e, dm, np.cos(ang)[None, :], np.sin(ang)[None, :]


def fit_outlines(sample, uv: np.ndarray, radius: np.ndarray, rays: int = 32, min_rays: int = 6,
                 tolerances=(0.3, 0.15, 0.08)):
    """One robust circle fit to the outer edge seen from ``uv`` per robot
    (the fit :func:`vision.robots.refine_centres` iterates), in a few array
    operations whatever the number of robots.

    Parameters
    ----------
    sample : callable
        ``sample(uv, radius, rho, angles)``: board-relative samples.
    uv : (N, 2) float
        Starting centres, refinement pixels.
    radius : (N,) float
        Expected radii, refinement pixels.
    rays : int
        Rays per robot.
    min_rays : int
        Fewest rays on the circle for a fit.
    tolerances : tuple of float
        Inlier bands (fractions of the radius) of the reweighting passes.

    Returns
    -------
    uv : (N, 2) float
        Fitted centres (the start where the fit failed).
    fitted : (N,) bool
    radius_fit : (N,) float
        NaN where not fitted.
    inliers : (N,) float
        Fraction of the rays whose edge lies on the fitted circle.
    """
    e, h, cos, sin = edge_steps(sample, uv, radius, rays)
    c, s = cos[0], sin[0]
    B = np.stack([np.ones_like(c), c, s, c * c, c * s, s * s], 1)
    e = e.astype(np.float64)
    # Rays into a touching neighbour or its shadow show a weak step, or none.
    q = (3 * h.shape[1]) // 4
    hmax = np.partition(h, q, axis=1)[:, q:q + 1]
    valid = h > 0.35 * hmax
    r0 = radius.astype(np.float64)
    use = valid
    for tol in tolerances:
        dx, dy, rr, good = _fit_circles(e, use.astype(np.float64), B)
        rr = np.clip(rr, 0.75 * r0, 1.25 * r0)
        res = e - (rr[:, None] + dx[:, None] * c + dy[:, None] * s)
        use = valid & (np.abs(res) < np.maximum(tol * radius[:, None], 0.6))
    dx, dy, rr, good = _fit_circles(e, use.astype(np.float64), B)
    n_in = use.sum(1)
    lim = 0.75 * r0
    good &= (n_in >= min_rays) & (np.abs(dx) < lim) & (np.abs(dy) < lim) & (np.abs(rr - r0) < 0.25 * r0)
    out = uv.astype(np.float64).copy()
    out[good, 0] += dx[good]
    out[good, 1] += dy[good]
    return out, good, np.where(good, rr, np.nan), n_in / h.shape[1]


_RING = np.r_[_RING_IN, _RING_OUT]


def _robust_ratio(inner, outer):
    """1 - median(inner) / max(upper quartile(outer), 1) over 16 angles
    (the statistics of :func:`vision.robots.ring_contrast`), by one sort."""
    a = np.sort(inner, axis=1)
    b = np.sort(outer, axis=1)
    ring = 0.5 * (a[:, 7] + a[:, 8])
    board = np.maximum(b[:, 11] + 0.25 * (b[:, 12] - b[:, 11]), 1.0)
    return 1.0 - ring / np.maximum(board, 1e-3)


def ring_check(sample, colour, uv: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """The full search's two ring checks in one (the smaller contrast):
    the PCB annulus against the board around it in the board-relative
    samples (:func:`vision.robots.ring_contrast`) and in the brightest colour
    channel (:func:`vision.robots.black_contrast`).

    Parameters
    ----------
    sample : callable
        Board-relative sampler (neighbours painted out).
    colour : (H, W, 3) uint8 or None
    uv : (N, 2) float
        Centres, refinement pixels.
    radius : (N,) float
        Radii, refinement pixels.

    Returns
    -------
    (N,) float
        Contrast, 0..1 (about 0.6-0.8 on a Kilobot).
    """
    if len(uv) == 0:
        return np.zeros(0)
    k = len(_RING_IN)
    v = sample(uv, radius, _RING, _ANG16)
    con = _robust_ratio(v[..., :k].min(axis=2), v[..., k:].max(axis=2))
    if colour is not None and colour.ndim == 3:
        c = _ring_samples(colour, uv, radius, _RING, _ANG16).max(axis=3)
        con = np.minimum(con, _robust_ratio(c[..., :k].min(axis=2).astype(np.float32),
                                            c[..., k:].max(axis=2).astype(np.float32)))
    return con


def refine_tracked(sample, colour, uv: np.ndarray, rad: np.ndarray, p: RobotDetectorParams,
                   max_shift: float, min_inliers: float, others: np.ndarray | None = None):
    """Refit robots from predicted centres, neighbours painted out.

    Parameters
    ----------
    sample : callable
        ``sample(uv, radius, rho, angles)``, board-relative samples of the
        refinement image (:func:`board_sampler`).
    colour : (H, W, 3) uint8 or None
        The refinement image in colour (black ring check).
    uv : (N, 2) float
        Predicted centres, refinement pixels.
    rad : (N,) float
        Expected robot radii, refinement pixels.
    max_shift : float
        Largest distance from the prediction accepted, in robot radii.
    min_inliers : float
        Fraction of the rays whose edge must lie on the fitted circle.
    others : (M, 2) float, optional
        Centres of robots (refinement px) painted out besides those in ``uv``.

    Returns
    -------
    uv, ok, rfit, inliers, contrast : arrays (N, ...)
        Refitted centres, whether each robot was confirmed in place, fitted
        radius (refinement px), inlier fraction, ring contrast.
    """
    n = len(uv)
    if n == 0:
        z = np.zeros(0)
        return np.zeros((0, 2)), np.zeros(0, bool), z, z, z
    # Only touching neighbours are painted (as the full search paints only
    # packed robots): a ray into one shows no step of its own robot's edge.
    # Painting a robot a gap away would cut its blurred edge short.
    q = neighbours(uv, 2.2 * float(rad.max()) + 1.0, others, k=6)
    r_paint = float(np.median(rad)) + 0.7
    smp = painted_sampler(sample, q, r_paint)
    new, fitted, rfit, inl = fit_outlines(smp, uv, rad, p.rays, p.min_rays)
    # The edges are read once more from the new centre, as the full search
    # does (a second reading takes the rms from 0.198 to 0.187 mm on the
    # light sweep).
    far = np.flatnonzero(fitted)
    if len(far):
        smp_f = painted_sampler(sample, q[far], r_paint)
        n2, f2, r2, i2 = fit_outlines(smp_f, new[far], rad[far], p.rays, p.min_rays, (0.15, 0.08))
        new[far] = np.where(f2[:, None], n2, new[far])
        fitted[far] = f2
        rfit[far] = r2
        inl[far] = i2
    con = ring_check(smp, colour, new, rad)
    shift = np.hypot(*(new - uv).T)
    ok = fitted & (con >= p.min_contrast) & (inl >= min_inliers) & (shift <= max_shift * rad)
    return new, ok, rfit, inl, con


class SearchPlan:
    """Where the full search runs on a frame: boxes of the detection image.

    Parameters
    ----------
    size : (w, h)
        Detection image size, px.
    radius : float
        Robot radius, detection px.
    sweep_frames : int
        Frames for the moving band to cover the image once.
    entry : (h, w) bool, optional
        Where robots can come into view (image borders over the table).
    """

    def __init__(self, size, radius: float, sweep_frames: int, entry: np.ndarray | None = None):
        self.w, self.h = int(size[0]), int(size[1])
        self.radius = float(radius)
        self.sweep = max(1, int(sweep_frames))
        self.entry = entry
        self.entry_boxes = []
        if entry is not None and entry.any():
            n, _, stats, _ = cv2.connectedComponentsWithStats(entry.astype(np.uint8), connectivity=8)
            self.entry_boxes = [(int(x), int(y), int(x + bw), int(y + bh)) for x, y, bw, bh, _ in stats[1:n]]
        self.k = 0

    def band(self, k: int) -> slice:
        i = k % self.sweep
        return slice(i * self.h // self.sweep, (i + 1) * self.h // self.sweep)

    def regions(self, windows_uv: np.ndarray, window_radius: float, margin: float):
        """This frame's centre regions (bool image: the band, the entry
        regions, windows of ``window_radius`` px around ``windows_uv``
        (M, 2) detection px) and boxes (x0, y0, x1, y1) covering them with
        ``margin`` px of context."""
        centre = np.zeros((self.h, self.w), np.uint8)
        rows = self.band(self.k)
        self.k += 1
        centre[rows] = 1
        boxes = [(0, rows.start, self.w, rows.stop)]
        if self.entry is not None:
            centre |= self.entry
            boxes += self.entry_boxes
        r = int(math.ceil(window_radius))
        for x, y in np.round(np.asarray(windows_uv).reshape(-1, 2)).astype(np.int64):
            b = (max(0, x - r), max(0, y - r), min(self.w, x + r + 1), min(self.h, y + r + 1))
            if b[0] < b[2] and b[1] < b[3]:
                centre[b[1]:b[3], b[0]:b[2]] = 1
                boxes.append(b)
        m = int(math.ceil(margin))
        grown = [(max(0, a - m), max(0, b - m), min(self.w, c + m), min(self.h, d + m)) for a, b, c, d in boxes]
        return centre.astype(bool), merge_boxes(grown, self.w, self.h)


def merge_boxes(boxes: list, w: int, h: int, cell: int = 4) -> list:
    """Boxes (x0, y0, x1, y1) in a ``w`` x ``h`` image merged where they
    overlap: the bounding boxes of the connected regions they cover, on a
    grid of ``cell`` px (so they may grow by up to a cell)."""
    if len(boxes) <= 1:
        return list(boxes)
    gw, gh = -(-w // cell), -(-h // cell)
    grid = np.zeros((gh, gw), np.uint8)
    for x0, y0, x1, y1 in boxes:
        grid[y0 // cell:-(-y1 // cell), x0 // cell:-(-x1 // cell)] = 1
    n, _, stats, _ = cv2.connectedComponentsWithStats(grid, connectivity=8)
    return [(int(x * cell), int(y * cell), int(min(w, (x + bw) * cell)), int(min(h, (y + bh) * cell)))
            for x, y, bw, bh, _ in stats[1:n]]


class IncrementalDetector:
    """Robots of one frame from the last frame's tracks plus a partial search.

    Parameters
    ----------
    params : RobotDetectorParams
        The full search's parameters (detection-image radius, ring checks).
    det_size : (w, h)
        Detection image size, px.
    sweep_frames : int
        Frames for the search band to cover the whole image.
    radius_ref : callable, optional
        uv (refinement px) -> robot radius (refinement px).
    entry : (h, w) bool, optional
        Detection pixels where a robot can come into view.
    """

    def __init__(self, params: RobotDetectorParams, det_size, sweep_frames: int = 8, radius_ref=None,
                 entry: np.ndarray | None = None, max_shift: float = 0.5, min_inliers: float = 0.25):
        self.p = params
        self.plan = SearchPlan(det_size, params.radius, sweep_frames, entry)
        self.radius_ref = radius_ref
        self.max_shift = max_shift
        self.min_inliers = min_inliers
        self.last_refined = 0      # robots confirmed in place on the last frame
        self.last_new = 0          # robots found by the search on the last frame
        self.last_boxes: list = []  # boxes (detection px) searched on the last frame

    def _radius(self, uv):
        f = self.p.ref_factor
        if self.radius_ref is None or len(uv) == 0:
            return np.full(len(uv), self.p.radius * f)
        return np.asarray(self.radius_ref(uv), float)

    def detect(self, det, ref_img, colour, mask, board, predicted_uv: np.ndarray,
               lost_uv: np.ndarray) -> RobotDetections:
        """Robots in this frame.

        Parameters
        ----------
        det : (h, w) grey
            Detection image.
        ref_img : (h f, w f) grey
            Refinement image.
        colour : (h f, w f, 3) uint8 or None
            Refinement image in colour (LEDs, black ring check).
        mask : (h, w) bool or None
            Where robot centres may be (off the parts).
        board : (h, w) float32
            Board model, detection resolution.
        predicted_uv : (N, 2)
            Refinement pixels where the followed robots are expected.
        lost_uv : (L, 2)
            Refinement pixels where lost robots were last seen.
        """
        p = self.p
        f = p.ref_factor
        board = board.astype(np.float32, copy=False)
        H, W = det.shape
        hr, wr = ref_img.shape[:2]
        # Predictions off the image (a robot leaving the view) are searched
        # for at the borders instead.
        on = ((predicted_uv[:, 0] >= 0) & (predicted_uv[:, 0] <= wr - 1) &
              (predicted_uv[:, 1] >= 0) & (predicted_uv[:, 1] <= hr - 1))
        pred = predicted_uv[on]
        rad = self._radius(pred)
        if len(pred) * 2000 > ref_img.size:
            # Many robots: dividing the whole image once costs less than
            # sampling the board at every ray sample.
            b = board if f == 1 else cv2.resize(board, (wr, hr), interpolation=cv2.INTER_LINEAR)
            rel = cv2.divide(ref_img, cv2.max(b, 1e-3), dtype=cv2.CV_32F)

            def sample(uv_, r_, rho, angles):
                return _ring_samples(rel, uv_, r_, rho, angles)
        else:
            sample = board_sampler(ref_img, board, f)
        uv, ok, rfit, inl, con = refine_tracked(sample, colour, pred, rad, p, self.max_shift, self.min_inliers)
        ok &= self._allowed(uv, mask, W, H)
        ok &= self._distinct(uv, inl + con, ok, rad)
        self.last_refined = int(ok.sum())
        kept = uv[ok]
        # The search: this frame's band, the failed refits, the lost tracks.
        win = np.concatenate([pred[~ok], np.asarray(lost_uv, float).reshape(-1, 2)])
        cand = self._candidates(det, board, mask, kept, (win - (f - 1) / 2.0) / f) * f + (f - 1) / 2.0
        crad = self._radius(cand)
        cu, cok, crf, cinl, ccon = refine_tracked(sample, colour, cand, crad, p, 0.75, self.min_inliers, others=kept)
        cok &= self._allowed(cu, mask, W, H)
        if len(cu) and len(kept):
            dist, _ = cKDTree(kept).query(cu)
            cok &= dist > 1.4 * crad
        cok &= self._distinct(cu, cinl + ccon, cok, crad)
        self.last_new = int(cok.sum())
        uv = np.concatenate([kept, cu[cok]])
        rad = np.concatenate([rad[ok], crad[cok]])
        score = np.concatenate([inl[ok], cinl[cok]])
        rfit = np.concatenate([rfit[ok], crf[cok]])
        con = np.concatenate([con[ok], ccon[cok]])
        led = np.full((len(uv), 2), np.nan)
        if p.led:
            d = led_directions(colour, uv, rad, p.led_offset, p.led_min)
            led = uv + d * (p.led_offset * rad)[:, None]
        return RobotDetections(uv, score, led, np.ones(len(uv), bool), centre_level(ref_img, uv, rad), rfit, con)

    def _allowed(self, uv, mask, W, H) -> np.ndarray:
        """Centres (refinement px) on the image and off the parts."""
        f = self.p.ref_factor
        c = np.round((uv - (f - 1) / 2.0) / f).astype(np.int64)
        inside = (c[:, 0] >= 0) & (c[:, 0] < W) & (c[:, 1] >= 0) & (c[:, 1] < H)
        if mask is None:
            return inside
        c = np.clip(c, 0, [W - 1, H - 1])
        return inside & mask[c[:, 1], c[:, 0]]

    @staticmethod
    def _distinct(uv, quality, ok, rad) -> np.ndarray:
        """Of two fits converged on one robot, the better stays."""
        keep = np.ones(len(uv), bool)
        idx = np.flatnonzero(ok)
        if len(idx) > 1:
            keep[idx[~merge_close(uv[idx], quality[idx], 1.2 * float(np.median(rad)))]] = False
        return keep

    def _candidates(self, det, board, mask, kept_uv, win_det) -> np.ndarray:
        """Outline vote peaks (detection px) in the search regions, with the
        robots confirmed in place painted out as board: peaks of robots not
        followed yet (a packed one's outline shows against its painted
        neighbours, as in the full search's peel rounds)."""
        p = self.p
        f = p.ref_factor
        R = float(p.radius)
        centre, boxes = self.plan.regions(win_det, 2.0 * R, 1.5 * R + 2)
        self.last_boxes = boxes
        kept_det = (kept_uv - (f - 1) / 2.0) / f
        tree = cKDTree(kept_det) if len(kept_det) else None
        out = []
        for x0, y0, x1, y1 in boxes:
            rel0 = cv2.divide(det[y0:y1, x0:x1].astype(np.float32), board[y0:y1, x0:x1], dtype=cv2.CV_32F)
            rel = rel0
            if len(kept_det):
                m2 = 2 * R
                near = ((kept_det[:, 0] > x0 - m2) & (kept_det[:, 0] < x1 + m2) &
                        (kept_det[:, 1] > y0 - m2) & (kept_det[:, 1] < y1 + m2))
                if near.any():
                    rel = rel0.copy()
                rp = int(round((R + 0.7) * 16))
                for x, y in np.round((kept_det[near] - [x0, y0]) * 16).astype(np.int64):
                    cv2.circle(rel, (int(x), int(y)), rp, 1.0, -1, cv2.LINE_8, shift=4)
            score = vote(rel, R, p.radius_tolerance, p.min_edge)
            m = centre[y0:y1, x0:x1]
            if mask is not None:
                m = m & mask[y0:y1, x0:x1]
            u, v = find_peaks(score, R, 0.4 * p.min_support, m)
            if len(u) == 0:
                continue
            sc = score[v, u]
            uv = np.stack([u, v], 1).astype(np.float64)
            strong = sc >= p.min_support
            if tree is not None:
                d, _ = tree.query(uv + [x0, y0])
                # A partial support only next to a painted robot (the arcs
                # facing it vote), a diameter away from it, and among dark
                # neighbours in the frame itself: the rim of a painted
                # robot's shadow votes too, from bare board.
                outer = _ring_samples(rel0, uv, np.full(len(uv), R), _RING_OUT, _ANG16).max(axis=2)
                packed = (d < 2.6 * R) & ((outer < 0.85).mean(axis=1) >= 0.4)
                keep = (d > 1.4 * R) & (strong | packed)
            else:
                keep = strong
            out.append(uv[keep] + [x0, y0])
        return np.concatenate(out) if out else np.zeros((0, 2))
