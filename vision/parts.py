"""Object parts: pose from the ArUco marker printed centred on each part.

After the first frame the marker search runs only in a window around each
part's last pose (a whole-image search every few frames while a part is
missing catches anything that moved unseen). Corners are mapped to the
table on the marker's plane, so the pose is metric and parallax-free; the
marker's centre is the part's centre and its x edge the part's x axis.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from arena.config import PartConfig
from arena.messages import PartState
from arena.shapes import marker_layout

from .mapping import PixelMap

DICTIONARY = cv2.aruco.DICT_4X4_50


def marker_offset(part: PartConfig) -> np.ndarray:
    """Where the marker centre sits in the part frame (arena.shapes)."""
    return marker_layout(part)[0]


def _detector(threshold_window: int | None = None):
    """The marker detector; ``threshold_window`` (odd, px) fixes the
    adaptive threshold's window to one size instead of OpenCV's 3, 13 and
    23 px."""
    d = cv2.aruco.getPredefinedDictionary(DICTIONARY)
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    p.cornerRefinementWinSize = 3
    if threshold_window is not None:
        p.adaptiveThreshWinSizeMin = p.adaptiveThreshWinSizeMax = int(threshold_window)
    return cv2.aruco.ArucoDetector(d, p)


def _mean_side(c: np.ndarray) -> float:
    """Mean side length of the quadrilateral ``c`` (4, 2)."""
    q = c.tolist()
    return sum(math.hypot(q[i][0] - q[i - 1][0], q[i][1] - q[i - 1][1]) for i in range(4)) / 4.0


def threshold_window(side_px: float) -> int:
    """Adaptive threshold window (odd, 3 to 23 px) for a marker of
    ``side_px``: one and a half of its cells (a 4x4 marker with its border
    is 6 cells a side), so each cell is judged against its neighbours."""
    return int(min(max(2 * round(0.75 * side_px / 6.0) + 1, 3), 23))


class PartTracker:
    """Part poses from their markers.

    Every frame: a marker search in a small full-resolution window around
    each part's last marker. While a marker is missing from its window, a
    whole-image search on a downscaled grey copy (every fifth frame, and
    every ``full_search_every`` frames) finds what moved unseen; its hits
    are refined in full-resolution windows at once. A part whose marker is hidden (a robot on it, glare)
    keeps its last pose and is listed in ``hidden``.
    """

    def __init__(self, parts: tuple[PartConfig, ...], pixmap: PixelMap, z: float = 0.01,
                 full_search_every: int = 30):
        self.parts = tuple(parts)
        self.by_marker = {p.marker: p for p in self.parts if p.marker is not None}
        self.offsets = {p.id: marker_offset(p) for p in self.parts}
        self.pixmap = pixmap
        self.z = z
        self.full_every = max(1, int(full_search_every))
        self.detector = _detector()
        self._window_detectors: dict[int, object] = {}
        self.last: dict[int, PartState] = {}
        self.corners: dict[int, np.ndarray] = {}     # marker id -> last corners (full pixels)
        self.hidden: set[int] = set()
        self.side: dict[int, float] = {}   # part id -> marker side (metres) last seen
        self.frames = 0

    def reset(self):
        self.last.clear()
        self.corners.clear()
        self.hidden.clear()
        self.frames = 0

    def _window(self, c: np.ndarray, shape, margin: float = 14.0):
        """The search window around last corners ``c`` (4, 2): the marker's
        circumcircle grown by half and ``margin`` pixels (a window only 30 %
        wider loses a 45 px marker of a 10 cm part on its first refinement).
        Returns (x0, y0, x1, y1) or None when clipped to a sliver."""
        h, w = shape
        # Four corners: plain floats cost less than numpy's per-call overhead.
        q = c.tolist()
        cx = (q[0][0] + q[1][0] + q[2][0] + q[3][0]) / 4.0
        cy = (q[0][1] + q[1][1] + q[2][1] + q[3][1]) / 4.0
        rad = max(math.hypot(x - cx, y - cy) for x, y in q) * 1.5 + margin
        x0, y0 = int(max(0, cx - rad)), int(max(0, cy - rad))
        x1, y1 = int(min(w, cx + rad + 1)), int(min(h, cy + rad + 1))
        return (x0, y0, x1, y1) if x1 - x0 > 12 and y1 - y0 > 12 else None

    def _search(self, grey: np.ndarray, x0=0, y0=0, scale=1, detector=None):
        corners, ids, _ = (detector or self.detector).detectMarkers(grey)
        out = {}
        if ids is not None:
            for c, i in zip(corners, ids.ravel()):
                if int(i) in self.by_marker:
                    out[int(i)] = c.reshape(4, 2).astype(np.float64) * scale + (scale - 1) / 2.0 + (x0, y0)
        return out

    def _refine(self, image: np.ndarray, guesses: dict) -> dict:
        found = {}
        for mid, c in guesses.items():
            win = self._window(c, image.shape[:2])
            if win is None:
                continue
            x0, y0, x1, y1 = win
            roi = image[y0:y1, x0:x1]
            if roi.ndim == 3:
                roi = cv2.cvtColor(roi, cv2.COLOR_BGR2GRAY)
            # The marker's size is known here: one threshold scale instead of
            # three (2.5x faster; the same corners), and only outlines of
            # about its perimeter are candidates, not every robot and LED in
            # the window (a contour's point count: from 2.8 sides for a
            # marker turned 45 degrees to 4 for an upright one).
            side = _mean_side(c)
            tw = threshold_window(side)
            det = self._window_detectors.get(tw)
            if det is None:
                det = self._window_detectors[tw] = _detector(tw)
            size = max(roi.shape[:2])
            p = det.getDetectorParameters()
            p.minMarkerPerimeterRate = 2.0 * side / size
            det.setDetectorParameters(p)
            hit = self._search(roi, x0, y0, detector=det)
            if mid in hit:
                found[mid] = hit[mid]
        return found

    def detect(self, image: np.ndarray, small_grey: np.ndarray | None = None, small_scale: int = 1
               ) -> tuple[PartState, ...]:
        """Parts in a camera frame (BGR or grey, full resolution); ``small_grey``
        is a grey copy downscaled by ``small_scale`` for whole-image searches."""
        k = self.frames
        self.frames += 1
        if not self.by_marker:
            return ()
        found = self._refine(image, {m: self.corners[m] for m in self.by_marker if m in self.corners})
        missing = [m for m in self.by_marker if m not in found]
        # While every marker shows in its window a whole-image search could
        # only find them again.
        if missing and (k % self.full_every == 0 or k % 5 == 0):
            if small_grey is not None and small_scale > 1:
                coarse = self._search(small_grey, scale=small_scale)
                coarse = {m: c for m, c in coarse.items() if m not in found}
                found.update(self._refine(image, coarse))
            else:
                g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
                found.update({m: c for m, c in self._search(g).items() if m not in found})
        states = []
        # All the corners mapped to the table at once (one undistortion call, not one a marker).
        table = self.pixmap.to_table(np.concatenate(list(found.values())), self.z) if found else None
        for k, (mid, c) in enumerate(found.items()):
            part = self.by_marker[mid]
            self.corners[mid] = c
            t = table[4 * k:4 * k + 4]
            self.side[part.id] = _mean_side(t)
            # ArUco corner order: top-left, top-right, bottom-right, bottom-left.
            q = t.tolist()
            theta = math.atan2((q[1][1] - q[0][1]) + (q[2][1] - q[3][1]), (q[1][0] - q[0][0]) + (q[2][0] - q[3][0]))
            cs, sn = math.cos(theta), math.sin(theta)
            ox, oy = self.offsets[part.id].tolist()
            mx = (q[0][0] + q[1][0] + q[2][0] + q[3][0]) / 4.0
            my = (q[0][1] + q[1][1] + q[2][1] + q[3][1]) / 4.0
            st = PartState(part.id, part.shape, mx - (cs * ox - sn * oy), my - (sn * ox + cs * oy), theta)
            self.last[part.id] = st
            states.append(st)
        seen = {s.id for s in states}
        self.hidden = {pid for pid in self.last if pid not in seen}
        # Parts move only when pushed, slowly: a hidden marker keeps the last pose.
        states += [s for pid, s in self.last.items() if pid not in seen]
        return tuple(sorted(states, key=lambda s: s.id))
