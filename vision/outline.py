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

from arena.config import PartConfig
from arena.messages import PartState
from arena.shapes import outline_on_table, part_radius

from .mapping import PixelMap


def _segments(part: PartConfig, pose) -> tuple[np.ndarray, np.ndarray]:
    o = outline_on_table(part, pose)
    return o, np.roll(o, -1, axis=0)


def fit_outline(part: PartConfig, pose, pts: np.ndarray, iters: int = 10, trim: float = 0.003):
    """SE(2) pose whose outline best fits boundary points ``pts`` (K, 2),
    starting from ``pose``. Returns (pose, inlier fraction, rms metres)."""
    pose = np.asarray(pose, float).copy()
    if len(pts) < 8:
        return pose, 0.0, math.inf
    inl = np.ones(len(pts), bool)
    rms = math.inf
    for it in range(iters):
        a, b = _segments(part, pose)
        ab = b - a
        L2 = np.maximum((ab ** 2).sum(1), 1e-12)
        t = np.clip(((pts[:, None, :] - a[None]) * ab[None]).sum(2) / L2[None], 0.0, 1.0)
        q = a[None] + t[..., None] * ab[None]
        d2 = ((pts[:, None, :] - q) ** 2).sum(2)
        j = d2.argmin(1)
        qj = q[np.arange(len(pts)), j]
        nrm = np.stack([ab[j, 1], -ab[j, 0]], axis=1) / np.sqrt(L2[j])[:, None]
        r = ((pts - qj) * nrm).sum(1)
        if it >= 1:
            inl = np.abs(r) < max(trim, 2.5 * np.median(np.abs(r)))
        if inl.sum() < 8:
            return pose, 0.0, math.inf
        c = pose[:2]
        # Model point q moves by (dx - dth (qy - cy), dy + dth (qx - cx)); residual r = n . (p - q).
        J = np.stack([nrm[:, 0], nrm[:, 1], -nrm[:, 0] * (qj[:, 1] - c[1]) + nrm[:, 1] * (qj[:, 0] - c[0])], axis=1)
        Ji, ri = J[inl], r[inl]
        step, *_ = np.linalg.lstsq(Ji, ri, rcond=None)
        pose += step
        rms = float(np.sqrt(np.mean(ri ** 2)))
        if abs(step[0]) + abs(step[1]) < 1e-5 and abs(step[2]) < 1e-4:
            break
    return pose, float(inl.mean()), rms


class OutlineTracker:
    """Fits parts without a marker, and refines parts whose marker is too
    small to give the angle well (a marker on the bar of an L or T: ArUco's
    corner noise over a short side is over a degree)."""

    def __init__(self, parts: tuple[PartConfig, ...], full_map: PixelMap, z: float):
        self.parts = tuple(parts)
        self.map = full_map
        self.z = z
        self.pose = {p.id: np.array([p.x, p.y, p.theta], float) for p in self.parts}
        self.colour: dict[int, np.ndarray] = {}   # id -> chromaticity (3,) of the top face
        self.hidden: set[int] = set()

    def reset(self):
        self.pose = {p.id: np.array([p.x, p.y, p.theta], float) for p in self.parts}
        self.colour.clear()
        self.hidden.clear()

    def _window(self, part, pose, shape, margin=0.03):
        c = self.map.to_pixels([pose[:2]], self.z)[0]
        rad = (part_radius(part) + margin) * self.map.px_per_m(tuple(pose[:2]), self.z)
        h, w = shape
        x0, y0 = int(max(0, c[0] - rad)), int(max(0, c[1] - rad))
        x1, y1 = int(min(w, c[0] + rad + 1)), int(min(h, c[1] + rad + 1))
        return (x0, y0, x1, y1) if x1 - x0 > 8 and y1 - y0 > 8 else None

    def _inside(self, part, pose, win, grow: float):
        """uint8 mask of the window inside the outline, grown by ``grow``
        metres (negative: shrunk) as a dilation by a disc would grow it, so
        concave corners stay right: the pixels within that distance of the
        outline's inside (or further than it inside). A Euclidean distance
        transform (OpenCV's 5 x 5 mask: within 2 % of the true distance) costs
        the same whatever the distance, where dilating by a disc 2 cm across
        took 8 ms a part on a 1080p frame."""
        x0, y0, x1, y1 = win
        px = self.map.to_pixels(outline_on_table(part, pose), self.z) - (x0, y0)
        m = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillPoly(m, [np.round(px * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
        r = int(round(abs(grow) * self.map.px_per_m(tuple(pose[:2]), self.z)))
        if r:
            if grow > 0:
                d = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5)
                m = (d <= r).astype(np.uint8)
            else:
                d = cv2.distanceTransform(m, cv2.DIST_L2, 5)
                m = (d > r).astype(np.uint8)
        return m

    def detect(self, image: np.ndarray, seeds: dict | None = None, only=None) -> tuple[PartState, ...]:
        """``image``: full-resolution BGR frame; ``seeds``:
        part id -> pose measured this frame (from its marker) to start from;
        ``only``: ids of the parts to fit."""
        out = []
        if image.ndim != 3:
            return ()
        seeds = seeds or {}
        for part in self.parts:
            if only is not None and part.id not in only:
                continue
            if part.id in seeds:
                self.pose[part.id] = np.asarray(seeds[part.id], float).copy()
            pose = self.pose[part.id]
            win = self._window(part, pose, image.shape[:2])
            if win is None:
                continue
            x0, y0, x1, y1 = win
            roi = image[y0:y1, x0:x1].astype(np.float32)
            chans = cv2.split(roi)
            s = chans[0] + chans[1] + chans[2] + np.float32(1e-3)
            if part.id not in self.colour:
                core = self._inside(part, pose, win, -0.006).astype(bool)
                if core.sum() < 20:
                    continue
                self.colour[part.id] = np.median(roi[core] / s[core][:, None], axis=0)
            c0 = self.colour[part.id]
            tol = max(0.35 * float(np.linalg.norm(c0 - 1.0 / 3.0)), 0.02)
            # |chroma - c0| < tol, with chroma = roi / s, as |roi - c0 s| < tol s:
            # no per-pixel division or square root.
            d2 = (chans[0] - np.float32(c0[0]) * s) ** 2
            d2 += (chans[1] - np.float32(c0[1]) * s) ** 2
            d2 += (chans[2] - np.float32(c0[2]) * s) ** 2
            hue = d2 < (np.float32(tol) * s) ** 2
            # The top face against its brightest neighbourhood: the side walls
            # (same colour, about half as bright) fall below, while the lamp,
            # vignetting and room light change little over a centimetre.
            v = np.where(hue, s / 3.0, 0.0).astype(np.float32)
            r = max(1, int(round(0.008 * self.map.px_per_m(tuple(pose[:2]), self.z))))
            local = cv2.dilate(v, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
            mask = (hue & (v > 0.75 * local)).astype(np.uint8)
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
            # Only the blob where the part is expected, not another part of the same colour.
            near = self._inside(part, pose, win, 0.02)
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
            else:
                self.hidden.add(part.id)
            p = self.pose[part.id]
            out.append(PartState(part.id, part.shape, float(p[0]), float(p[1]), float(p[2])))
        return tuple(out)
