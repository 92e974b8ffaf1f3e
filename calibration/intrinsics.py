"""Camera intrinsics and lens distortion from board views.

Each view gets its own reprojection error; views that are much worse than the
rest (a blurred frame, a bent print, a wrong corner order) are dropped one at a
time and the fit redone. A coverage check says which parts of the image have
no corners yet: distortion is only known where the board has been.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import cv2
import numpy as np

from arena.models import CameraModel

from .config import IntrinsicsConfig
from .errors import CalibrationRefused
from .targets import Board, BoardDetection

_CRIT = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


@dataclass
class ViewReport:
    name: str
    points: int
    rms_px: float | None = None   # None: the board was not found
    used: bool = False
    reason: str = ""


@dataclass
class Coverage:
    counts: np.ndarray            # (rows, cols) corners per cell
    fraction: float               # cells with enough corners
    missing: list[str] = field(default_factory=list)

    @property
    def message(self) -> str:
        if not self.missing:
            return "corners cover the whole image"
        return "more views needed near: " + ", ".join(self.missing)


@dataclass
class IntrinsicsResult:
    camera: CameraModel           # pose left at zero: intrinsics only
    rms_px: float
    views: list[ViewReport]
    coverage: Coverage
    image_points: list[np.ndarray] = field(default_factory=list, repr=False)
    residuals_px: list[np.ndarray] = field(default_factory=list, repr=False)

    def residuals(self) -> dict:
        return {"rms_px": self.rms_px,
                "views": [{"name": v.name, "points": v.points, "rms_px": v.rms_px, "used": v.used, "reason": v.reason}
                          for v in self.views],
                "coverage": self.coverage.fraction, "coverage_missing": self.coverage.missing}


def _cell_name(i: int, j: int, gx: int, gy: int) -> str:
    fx, fy = (i + 0.5) / gx, (j + 0.5) / gy
    v = "top" if fy < 1 / 3 else ("bottom" if fy > 2 / 3 else "middle")
    h = "left" if fx < 1 / 3 else ("right" if fx > 2 / 3 else "centre")
    return "centre" if (v, h) == ("middle", "centre") else f"{v}-{h}"


def coverage(points: Iterable[np.ndarray], width: int, height: int, grid=(4, 3), min_points: int = 4) -> Coverage:
    gx, gy = grid
    counts = np.zeros((gy, gx), int)
    for p in points:
        p = np.asarray(p).reshape(-1, 2)
        ix = np.clip((p[:, 0] / width * gx).astype(int), 0, gx - 1)
        iy = np.clip((p[:, 1] / height * gy).astype(int), 0, gy - 1)
        np.add.at(counts, (iy, ix), 1)
    empty = counts < min_points
    names = []
    for j, i in zip(*np.nonzero(empty)):
        n = _cell_name(int(i), int(j), gx, gy)
        if n not in names:
            names.append(n)
    return Coverage(counts, float(1.0 - empty.mean()), names)


def _view_errors(obj, img, rvecs, tvecs, K, dist):
    errs = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs):
        p, _ = cv2.projectPoints(o, r, t, K, dist)
        errs.append(p.reshape(-1, 2) - i.reshape(-1, 2))
    return errs


def calibrate_intrinsics(detections: Sequence[BoardDetection | None], width: int, height: int,
                         cfg: IntrinsicsConfig = IntrinsicsConfig(), names: Sequence[str] | None = None,
                         flags: int = 0) -> IntrinsicsResult:
    """Fit K and 5 distortion coefficients (k1 k2 p1 p2 k3) to the views found."""
    names = list(names) if names is not None else [f"view {i}" for i in range(len(detections))]
    views = [ViewReport(n, 0 if d is None else len(d)) for n, d in zip(names, detections)]
    for v, d in zip(views, detections):
        if d is None:
            v.reason = "board not found"
    active = [i for i, d in enumerate(detections) if d is not None]
    if len(active) < cfg.min_views:
        raise CalibrationRefused("camera", f"the board was found in {len(active)} of {len(detections)} views; "
                                           f"need at least {cfg.min_views} (calibration.intrinsics.min_views)")
    while True:
        obj = [detections[i].object_points.reshape(-1, 1, 3) for i in active]
        img = [detections[i].image_points.reshape(-1, 1, 2) for i in active]
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, (width, height), None, None, flags=flags, criteria=_CRIT)
        errs = _view_errors(obj, img, rvecs, tvecs, K, dist)
        per_view = np.array([np.sqrt(np.mean(np.sum(e ** 2, 1))) for e in errs])
        med = float(np.median(per_view))
        limit = max(cfg.reject_factor * med, 0.05)
        worst = int(np.argmax(per_view))
        bad = per_view[worst] > cfg.max_view_rms_px or per_view[worst] > limit
        if not bad:
            break
        i = active[worst]
        views[i].rms_px = float(per_view[worst])
        views[i].reason = (f"rms {per_view[worst]:.2f} px > {cfg.max_view_rms_px:g} px"
                           if per_view[worst] > cfg.max_view_rms_px
                           else f"rms {per_view[worst]:.2f} px > {cfg.reject_factor:g} x median {med:.2f} px")
        active.pop(worst)
        if len(active) < cfg.min_views:
            raise CalibrationRefused("camera", f"only {len(active)} views left after dropping bad ones "
                                               f"(need {cfg.min_views}); " + "; ".join(
                                                   f"{v.name}: {v.reason}" for v in views if v.reason))
    for k, i in enumerate(active):
        views[i].rms_px = float(per_view[k])
        views[i].used = True
    all_err = np.concatenate(errs)
    cov = coverage([detections[i].image_points for i in active], width, height, cfg.coverage_grid,
                   cfg.min_points_per_cell)
    cam = CameraModel(K, np.asarray(dist).reshape(-1)[:5], width, height, np.zeros(3), np.zeros(3))
    return IntrinsicsResult(cam, float(np.sqrt(np.mean(np.sum(all_err ** 2, 1)))), views, cov,
                            [detections[i].image_points for i in active], errs)


def calibrate_from_images(images: Iterable[tuple[str, np.ndarray]], board: Board, cfg: IntrinsicsConfig,
                          progress: Callable[[str], None] = lambda s: None) -> IntrinsicsResult:
    """Detect the board in each (name, image) and fit; all images must share one size."""
    dets, names, size = [], [], None
    for name, image in images:
        h, w = image.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise CalibrationRefused("camera", f"{name} is {w}x{h}, the first image was {size[0]}x{size[1]}")
        d = board.detect(image)
        progress(f"{name}: {'board found, %d corners' % len(d) if d is not None else 'no board'}")
        dets.append(d)
        names.append(name)
    if size is None:
        raise CalibrationRefused("camera", "no images")
    return calibrate_intrinsics(dets, size[0], size[1], cfg, names)
