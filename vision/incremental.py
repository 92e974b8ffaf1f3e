"""Robots frame after frame at a cost that follows the robots, not the image.

A full search (:func:`vision.robots.detect_robots`: votes over the whole
image, peaks, ring checks, edge fits, peel rounds for packed clusters) costs
the same on every frame whatever happened since the last one. Between two
frames a Kilobot moves a millimetre or so, so once a robot is tracked its
outline is refitted where the tracker expects it instead:

1. **Refine in place.** Every robot the tracker follows is refitted from its
   predicted centre by the ray edge fit the full search ends with
   (:func:`vision.robots.refine_centres`; compiled, :mod:`vision.raycast`), with its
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

from .robots import (_ANG16, _ONE_ROBOT, _RING_OUT, CLEAR_RING, RobotDetections, RobotDetectorParams, _ring_samples,
                     centre_level, find_peaks, led_directions, merge_close, vote)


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


# A refit this sure of its circle, this close to where the robot was
# expected, needs no ring check on every frame: it had one when it was found
# and has one on every fourth frame (the check is a tenth of a frame's cost
# with a thousand robots).
_SURE_INLIERS = 0.6
_SURE_SHIFT = 0.2


def refine_tracked(images, colour, uv: np.ndarray, rad: np.ndarray, p: RobotDetectorParams,
                   max_shift: float, min_inliers: float, others: np.ndarray | None = None,
                   colour_for: np.ndarray | None = None, ring_for: np.ndarray | None = None):
    """Refit robots from predicted centres, neighbours painted out.

    Parameters
    ----------
    images : (ref, board, f)
        The refinement image (grey) and the board model ``f`` times coarser,
        or a board-relative refinement image, None and 0
        (:func:`vision.raycast.fit_outlines`).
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
    colour_for : (N,) bool, optional
        The robots the black ring check is made for (default: all).
    ring_for : (N,) bool, optional
        The robots whose ring is checked whatever their fit (default: all).
        The others are checked only where the fit is doubtful: under
        ``_SURE_INLIERS`` of the rays on the circle, or moved more than
        ``_SURE_SHIFT`` radii from the prediction.

    Returns
    -------
    uv, ok, rfit, inliers, contrast : arrays (N, ...)
        Refitted centres, whether each robot was confirmed in place, fitted
        radius (refinement px), inlier fraction, ring contrast (NaN where
        the ring was not checked).
    """
    n = len(uv)
    if n == 0:
        z = np.zeros(0)
        return np.zeros((0, 2)), np.zeros(0, bool), z, z, z
    from .raycast import fit_outlines, ring_contrast   # numba: loaded on the first refit
    ref, board, f = images
    # Only touching neighbours are painted (as the full search paints only
    # packed robots): a ray into one shows no step of its own robot's edge.
    # Painting a robot a gap away would cut its blurred edge short.
    q = neighbours(uv, 2.2 * float(rad.max()) + 1.0, others, k=6)
    r_paint = float(np.median(rad)) + 0.7
    # The edges are read a second time from the fitted centre, as the full
    # search does (that took the rms from 0.198 to 0.187 mm on the light
    # sweep); a robot with no touching neighbour, followed to within a
    # tenth of a radius, is read once (about half the fit's cost).
    new, fitted, rfit, inl = fit_outlines(ref, board, f, uv, rad, q, r_paint, p.rays, p.min_rays,
                                          reread_from=0.1)
    shift = np.hypot(*(new - uv).T)
    check = (np.ones(n, bool) if ring_for is None else
             np.asarray(ring_for, bool) | (inl < _SURE_INLIERS) | (shift > _SURE_SHIFT * rad) | ~fitted)
    con = np.full(n, np.nan)
    if check.any():
        cf = None if colour_for is None else np.asarray(colour_for, bool)[check]
        con[check] = ring_contrast(ref, board, f, colour, new[check], rad[check], q[check], r_paint, cf)
    ok = fitted & (~check | (con >= p.min_contrast)) & (inl >= min_inliers) & (shift <= max_shift * rad)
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
        if len(pred) * 10000 > ref_img.size:
            # Many robots: dividing the whole image once costs less than
            # reading the board at every ray sample. A refit reads some 1200
            # samples, each board read costing about what dividing eight
            # pixels does (measured: at 1920x1080 with 100 robots the
            # division saves 3 ms a frame; at 2048x2048 it breaks even).
            b = board if f == 1 else cv2.resize(board, (wr, hr), interpolation=cv2.INTER_LINEAR)
            images = (cv2.divide(ref_img, cv2.max(b, 1e-3), dtype=cv2.CV_32F), None, 0)
        else:
            images = (ref_img, board, f)
        # A followed robot passed the black ring check when it was found: it
        # is checked again on every fourth frame (a quarter of them each
        # frame, so the cost stays flat), which is enough to drop a track
        # that slid onto a coloured mark. New robots are always checked.
        again = (np.arange(len(pred)) + self.plan.k) % 4 == 0
        uv, ok, rfit, inl, con = refine_tracked(images, colour, pred, rad, p, self.max_shift, self.min_inliers,
                                                colour_for=again, ring_for=again)
        ok &= self._allowed(uv, mask, W, H)
        # Unchecked rings count as this frame's typical one.
        known = np.isfinite(con)
        ring = np.where(known, con, np.median(con[known]) if known.any() else 0.5)
        ok &= self._distinct(uv, inl + ring, ok, rad)
        self.last_refined = int(ok.sum())
        kept = uv[ok]
        # The search: this frame's band, the failed refits, the lost tracks.
        win = np.concatenate([pred[~ok], np.asarray(lost_uv, float).reshape(-1, 2)])
        cand = self._candidates(det, board, mask, kept, (win - (f - 1) / 2.0) / f) * f + (f - 1) / 2.0
        crad = self._radius(cand)
        cu, cok, crf, cinl, ccon = refine_tracked(images, colour, cand, crad, p, 0.75, self.min_inliers, others=kept)
        cok &= self._allowed(cu, mask, W, H)
        # A robot new to the tracker needs a clear PCB ring: the soft shadow
        # beside a robot passes the plain check, and once followed it would
        # be refitted there frame after frame.
        cok &= ccon >= p.min_contrast + CLEAR_RING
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
            keep[idx[~merge_close(uv[idx], quality[idx], _ONE_ROBOT * float(np.median(rad)))]] = False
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
