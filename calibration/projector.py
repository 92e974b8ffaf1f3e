"""Projector <-> table, from ArUco markers the projector itself puts on the table.

The projector shows a grid of markers whose corners sit at known projector
pixels; the calibrated camera finds them and places them on the table plane;
a homography table -> projector is fitted to the pairs. The markers carry
their ids, so no correspondence search is needed and a partly covered table
still calibrates from the markers that are seen.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np

from arena.models import CameraModel, ProjectorMap

from .config import ProjectorCalConfig
from .errors import CalibrationRefused
from .table import detect_markers


@dataclass(frozen=True, eq=False)
class ProjectorPattern:
    image: np.ndarray                     # (height, width) uint8, white background
    corners: dict[int, np.ndarray]        # id -> (4, 2) projector pixels, OpenCV corner order


def marker_pattern(cfg: ProjectorCalConfig) -> ProjectorPattern:
    """A white frame with ``markers_x`` x ``markers_y`` markers, quiet zones between them."""
    w, h, nx, ny = cfg.width, cfg.height, cfg.markers_x, cfg.markers_y
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.dictionary))
    if nx * ny > d.bytesList.shape[0]:
        raise CalibrationRefused("projector", f"{nx * ny} markers asked for, {cfg.dictionary} has only "
                                              f"{d.bytesList.shape[0]} (calibration.projector.dictionary)")
    cells = d.markerSize + 2
    pitch_x, pitch_y = w / nx, h / ny
    # Whole pixels per marker cell keep the printed edges sharp.
    cell = int(np.floor(0.6 * min(pitch_x, pitch_y) / cells))
    if cell < 2:
        raise CalibrationRefused("projector", f"{nx}x{ny} markers do not fit {w}x{h} projector pixels; "
                                              "use fewer markers (calibration.projector.markers_x/_y)")
    side = cell * cells
    img = np.full((h, w), 255, np.uint8)
    corners = {}
    for j in range(ny):
        for i in range(nx):
            mid = j * nx + i
            x0 = int(round((i + 0.5) * pitch_x - side / 2))
            y0 = int(round((j + 0.5) * pitch_y - side / 2))
            img[y0:y0 + side, x0:x0 + side] = cv2.aruco.generateImageMarker(d, mid, side, borderBits=1)
            # Corner k of the marker sits on the outer edge of its border:
            # pixel edges at x0 - 0.5 and x0 + side - 0.5 in centre-based coordinates.
            a, b = x0 - 0.5, x0 + side - 0.5
            c, e = y0 - 0.5, y0 + side - 0.5
            corners[mid] = np.array([[a, c], [b, c], [b, e], [a, e]], float)
    return ProjectorPattern(img, corners)


@dataclass
class ProjectorResult:
    projector: ProjectorMap
    rms_mm: float
    max_mm: float
    table_xy: np.ndarray = field(repr=False)        # (N, 2) seen corner positions on the table
    residual_xy: np.ndarray = field(repr=False)     # (N, 2) fitted - seen, metres
    markers_seen: int = 0
    markers_shown: int = 0
    outliers: int = 0

    def residuals(self) -> dict:
        return {"rms_mm": self.rms_mm, "max_mm": self.max_mm, "markers_seen": self.markers_seen,
                "markers_shown": self.markers_shown, "outlier_corners": self.outliers}


def fit_projector(camera: CameraModel, detections: dict[int, np.ndarray], pattern: ProjectorPattern,
                  cfg: ProjectorCalConfig) -> ProjectorResult:
    ids = sorted(k for k in detections if k in pattern.corners)
    if len(ids) < cfg.min_markers:
        raise CalibrationRefused("projector", f"saw {len(ids)} of the {len(pattern.corners)} projected markers; "
                                              f"need {cfg.min_markers} (calibration.projector.min_markers). "
                                              "Is the projector on, focused, and aimed at the table, and the room dark enough?")
    px = np.concatenate([detections[k] for k in ids])
    proj = np.concatenate([pattern.corners[k] for k in ids])
    xy = camera.pixel_to_table(px, z=0.0)
    H, inl = cv2.findHomography(xy, proj, cv2.RANSAC, 3.0)
    if H is None:
        raise CalibrationRefused("projector", "no homography fits the projected markers")
    keep = inl.ravel().astype(bool)
    # Least squares on the consistent pairs, in table units (the figure that matters).
    H, _ = cv2.findHomography(xy[keep], proj[keep], 0)
    pm = ProjectorMap(H, cfg.width, cfg.height)
    res = pm.to_table(proj) - xy
    err = np.linalg.norm(res, axis=1) * 1000.0
    # A corner RANSAC set aside (a marker half on the table edge, a reflection)
    # does not count against the fit, but many of them mean something is wrong.
    r = ProjectorResult(pm, float(np.sqrt(np.mean(err[keep] ** 2))), float(err[keep].max()), xy[keep], res[keep],
                        len(ids), len(pattern.corners))
    r.outliers = int((~keep).sum())
    if r.outliers > 0.1 * len(keep):
        raise CalibrationRefused("projector", f"{r.outliers} of {len(keep)} marker corners disagree with any "
                                              "projector map; is something on the table or is it not flat?", r)
    if r.rms_mm > cfg.max_residual_mm:
        raise CalibrationRefused("projector", f"residual {r.rms_mm:.2f} mm RMS exceeds {cfg.max_residual_mm:g} mm "
                                              "(calibration.projector.max_residual_mm); is the table flat and the "
                                              "camera calibration current?", r)
    return r


def calibrate_projector(camera: CameraModel, show: Callable[[np.ndarray | None], None],
                        grab: Callable[[], np.ndarray], cfg: ProjectorCalConfig, *, frames: int = 2,
                        wait: Callable[[], None] = lambda: None,
                        progress: Callable[[str], None] = lambda s: None) -> ProjectorResult:
    """Show the marker pattern, grab frames, fit; leaves the projector black."""
    pattern = marker_pattern(cfg)
    try:
        show(pattern.image)
        wait()
        acc: dict[int, list] = {}
        for k in range(frames):
            found = detect_markers(grab(), cfg.dictionary)
            progress(f"frame {k + 1}/{frames}: {len(found)} markers")
            for i, c in found.items():
                acc.setdefault(i, []).append(c)
    finally:
        show(None)
    det = {i: np.mean(v, axis=0) for i, v in acc.items()}
    return fit_projector(camera, det, pattern, cfg)
