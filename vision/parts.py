"""Object parts: pose from the ArUco marker printed centred on each part.

After the first frame the marker search runs only in a window around each
part's last pose (a whole-image search every few dozen frames, or when a part
went missing, catches anything that moved unseen). Corners are mapped to the
table on the marker's plane, so the pose is metric and parallax-free; the
marker's centre is the part's centre and its x edge the part's x axis.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from arena.config import PartConfig
from arena.messages import PartState
from arena.shapes import part_outline, part_radius

from .mapping import PixelMap

DICTIONARY = cv2.aruco.DICT_4X4_50


def marker_offset(part: PartConfig) -> np.ndarray:
    """Where the marker centre sits in the part frame (origin at the centre of
    mass, as arena.shapes defines it). Squares and rectangles carry it in the
    middle; L, T and C on the thickest solid spot: the corner of an L, the
    middle of a T's top bar, the middle of a C's back."""
    w, h, t = part.width / 2, part.height / 2, part.thickness
    if part.shape in ("square", "rect"):
        c = np.zeros(2)
    else:
        c = {"L": np.array([-w + t / 2, -h + t / 2]), "T": np.array([0.0, h - t / 2]),
             "C": np.array([-w + t / 2, 0.0])}[part.shape]
    o = part_outline(part)
    bbox_centre = (o.min(axis=0) + o.max(axis=0)) / 2
    return c + bbox_centre


def _detector():
    d = cv2.aruco.getPredefinedDictionary(DICTIONARY)
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    p.cornerRefinementWinSize = 3
    return cv2.aruco.ArucoDetector(d, p)


class PartTracker:
    def __init__(self, parts: tuple[PartConfig, ...], pixmap: PixelMap, z: float = 0.01,
                 full_search_every: int = 30):
        self.parts = tuple(parts)
        self.by_marker = {p.marker: p for p in self.parts if p.marker is not None}
        self.offsets = {p.id: marker_offset(p) for p in self.parts}
        self.pixmap = pixmap
        self.z = z
        self.full_every = full_search_every
        self.detector = _detector()
        self.last: dict[int, PartState] = {}
        self.frames = 0

    def _rois(self, shape):
        """Pixel windows around the last known poses, or None for a full search."""
        if self.frames % self.full_every == 0 or len(self.last) < len(self.by_marker):
            return None
        h, w = shape
        out = []
        for part in self.by_marker.values():
            st = self.last[part.id]
            c = self.pixmap.to_pixels([[st.x, st.y]], self.z)[0]
            rad = part_radius(part) * self.pixmap.px_per_m((st.x, st.y), self.z) * 1.2 + 20
            x0, y0 = int(max(0, c[0] - rad)), int(max(0, c[1] - rad))
            x1, y1 = int(min(w, c[0] + rad)), int(min(h, c[1] + rad))
            if x1 - x0 > 16 and y1 - y0 > 16:
                out.append((x0, y0, x1, y1))
        return out

    def detect(self, image: np.ndarray) -> tuple[PartState, ...]:
        """Parts in a camera frame (BGR or grey, full resolution)."""
        rois = self._rois(image.shape[:2])
        self.frames += 1
        found: dict[int, np.ndarray] = {}
        windows = [(0, 0, image.shape[1], image.shape[0])] if rois is None else rois
        for x0, y0, x1, y1 in windows:
            win = image[y0:y1, x0:x1]
            if win.ndim == 3:
                win = cv2.cvtColor(win, cv2.COLOR_BGR2GRAY)
            corners, ids, _ = self.detector.detectMarkers(win)
            if ids is None:
                continue
            for c, i in zip(corners, ids.ravel()):
                if int(i) in self.by_marker:
                    found[int(i)] = c.reshape(4, 2) + (x0, y0)
        states = []
        for mid, c in found.items():
            part = self.by_marker[mid]
            t = self.pixmap.to_table(c, self.z)
            # ArUco corner order: top-left, top-right, bottom-right, bottom-left.
            xdir = (t[1] - t[0]) + (t[2] - t[3])
            theta = math.atan2(xdir[1], xdir[0])
            c, s_ = math.cos(theta), math.sin(theta)
            o = self.offsets[part.id]
            centre = t.mean(axis=0) - np.array([c * o[0] - s_ * o[1], s_ * o[0] + c * o[1]])
            st = PartState(part.id, part.shape, float(centre[0]), float(centre[1]), theta)
            self.last[part.id] = st
            states.append(st)
        # A part whose marker is hidden this frame (a robot on it, glare) keeps
        # its last pose: parts only move when pushed, slowly.
        seen = {s.id for s in states}
        states += [s for pid, s in self.last.items() if pid not in seen]
        return tuple(sorted(states, key=lambda s: s.id))
