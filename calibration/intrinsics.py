"""Camera intrinsics and lens distortion from board views.

The lens is pinhole, rational or fisheye (see :mod:`arena.models`), or chosen
by held-out reprojection error: each lens is fitted on all views but a few,
and scored on the views it has not seen.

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
    object_points: list[np.ndarray] = field(default_factory=list, repr=False)
    lens_scores: dict = field(default_factory=dict)    # lens -> held-out rms px (auto only)
    straightness: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    sample: tuple | None = field(default=None, repr=False)  # (name, image, view index) for the report

    def residuals(self) -> dict:
        return {"rms_px": self.rms_px, "lens": self.camera.lens,
                "lens_held_out_rms_px": self.lens_scores,
                "straight_lines": self.straightness,
                "warnings": self.warnings,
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


LENS_ORDER = ("pinhole", "fisheye", "rational")   # simplest first: ties go to the earlier one
LENS_PARAMS = {"pinhole": 9, "fisheye": 8, "rational": 12}
# A more complex lens is chosen only when its held-out error is this much lower.
LENS_MARGIN = 0.03


def _fit(lens: str, obj, img, size):
    """One OpenCV fit: (rms, K, dist, rvecs, tvecs)."""
    if lens == "fisheye":
        o = [np.asarray(x, np.float64).reshape(1, -1, 3) for x in obj]
        i = [np.asarray(x, np.float64).reshape(1, -1, 2) for x in img]
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        rms, K, D, rv, tv = cv2.fisheye.calibrate(o, i, size, None, None, flags=flags, criteria=_CRIT)
        return rms, K, np.asarray(D).reshape(-1)[:4], [np.asarray(r).reshape(3) for r in rv], \
            [np.asarray(t).reshape(3) for t in tv]
    flags = cv2.CALIB_RATIONAL_MODEL if lens == "rational" else 0
    rms, K, dist, rv, tv = cv2.calibrateCamera(obj, img, size, None, None, flags=flags, criteria=_CRIT)
    n = 8 if lens == "rational" else 5
    return rms, K, np.asarray(dist).reshape(-1)[:n], [np.asarray(r).reshape(3) for r in rv], \
        [np.asarray(t).reshape(3) for t in tv]


def _view_errors(cam: CameraModel, obj, img, rvecs, tvecs):
    return [cam.with_pose(r, t).project(np.asarray(o).reshape(-1, 3)) - np.asarray(i).reshape(-1, 2)
            for o, i, r, t in zip(obj, img, rvecs, tvecs)]


def _rms(errs) -> float:
    e = np.concatenate([np.asarray(x).reshape(-1, 2) for x in errs])
    return float(np.sqrt(np.mean(np.sum(e ** 2, 1))))


def view_pose(cam: CameraModel, obj: np.ndarray, img: np.ndarray):
    """The board pose (rvec, tvec) in one view with the lens known: PnP on the undistorted corners."""
    n = cam.undistort(np.asarray(img).reshape(-1, 2))
    o = np.asarray(obj, np.float64).reshape(-1, 3)
    ok, r, t = cv2.solvePnP(o, n.reshape(-1, 1, 2), np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, r, t = cv2.solvePnP(o, n.reshape(-1, 1, 2), np.eye(3), None)
    r, t = cv2.solvePnPRefineLM(o, n.reshape(-1, 1, 2), np.eye(3), None, r, t)
    return r.reshape(3), t.reshape(3)


def held_out_rms(lens: str, obj, img, size, folds: int = 4) -> float:
    """Reprojection rms (px) on views left out of the fit, ``folds``-fold over the views.

    A lens with more coefficients always fits the views it is fitted to at
    least as well; only on views it has not seen does it show whether the
    extra coefficients describe the lens or the noise.
    """
    n = len(obj)
    k = min(folds, n)
    errs = []
    for f in range(k):
        test = list(range(f, n, k))
        train = [i for i in range(n) if i % k != f]
        _, K, dist, _, _ = _fit(lens, [obj[i] for i in train], [img[i] for i in train], size)
        cam = CameraModel(K, dist, size[0], size[1], np.zeros(3), np.zeros(3), lens)
        for i in test:
            r, t = view_pose(cam, obj[i], img[i])
            errs.append(cam.with_pose(r, t).project(np.asarray(obj[i]).reshape(-1, 3)) - np.asarray(img[i]).reshape(-1, 2))
    return _rms(errs)


def choose_lens(obj, img, size, progress: Callable[[str], None] = lambda s: None) -> tuple[str, dict]:
    """The lens with the lowest held-out error, the simplest unless another is clearly better.

    Returns the lens and the held-out rms (px) of each lens tried (None where the fit failed).
    """
    scores: dict[str, float | None] = {}
    for lens in LENS_ORDER:
        try:
            scores[lens] = held_out_rms(lens, obj, img, size)
        except cv2.error:
            scores[lens] = None
        v = scores[lens]
        progress(f"lens {lens}: held-out rms {'fit failed' if v is None else f'{v:.3f} px'}")
    ok = {k: v for k, v in scores.items() if v is not None and np.isfinite(v)}
    if not ok:
        raise CalibrationRefused("camera", "no lens model (pinhole, fisheye, rational) could be fitted to the views")
    best = min(ok.values())
    lens = next(k for k in LENS_ORDER if k in ok and ok[k] <= best * (1 + LENS_MARGIN))
    return lens, scores


def views_needed(cfg: IntrinsicsConfig, counts: Sequence[int]) -> int:
    """Views the fit needs: ``min_views`` when set, else enough for ``min_corners`` (at least 4)."""
    if cfg.min_views:
        return cfg.min_views
    if not counts:
        return 4
    per_view = float(np.median(counts))
    return max(4, int(np.ceil(cfg.min_corners / max(per_view, 1.0))))


def calibrate_intrinsics(detections: Sequence[BoardDetection | None], width: int, height: int,
                         cfg: IntrinsicsConfig = IntrinsicsConfig(), names: Sequence[str] | None = None,
                         flags: int = 0, board: str = "the board", hints: Sequence[str] = (),
                         progress: Callable[[str], None] = lambda s: None) -> IntrinsicsResult:
    """Fit K and the lens distortion to the views found.

    Parameters
    ----------
    detections : per view, the board corners found (None: not found)
    width, height : image size, px
    cfg : view rejection, views needed, the lens (``auto``: by held-out error)
    board : the board searched for, in words, for messages
    hints : what a check of the photos found (a wrong spec), added to a refusal

    Returns
    -------
    IntrinsicsResult
        The camera (pose zero), rms in px, per-view reports, coverage.
    """
    names = list(names) if names is not None else [f"view {i}" for i in range(len(detections))]
    views = [ViewReport(n, 0 if d is None else len(d)) for n, d in zip(names, detections)]
    for v, d in zip(views, detections):
        if d is None:
            v.reason = "board not found"
    active = [i for i, d in enumerate(detections) if d is not None]
    need = views_needed(cfg, [len(detections[i]) for i in active])
    why = (f"(calibration.intrinsics.min_views)" if cfg.min_views else
           f"for {cfg.min_corners} corners (calibration.intrinsics.min_corners) at "
           f"{int(np.median([len(detections[i]) for i in active])) if active else 0} corners a view")
    hint = (". " + "; ".join(hints)) if hints else ""
    if len(active) < need:
        raise CalibrationRefused("camera", f"{board} was found in {len(active)} of {len(detections)} views; "
                                           f"{need} are needed {why}{hint}")
    size = (width, height)
    obj_all = [detections[i].object_points.reshape(-1, 1, 3) for i in active]
    img_all = [detections[i].image_points.reshape(-1, 1, 2) for i in active]
    lens, scores = cfg.lens, {}
    if lens == "auto":
        if len(active) >= 5:
            lens, scores = choose_lens(obj_all, img_all, size, progress)
        else:
            lens = "pinhole"
            progress("lens: pinhole (fewer than 5 views: too few to compare lenses on held-out views)")
    while True:
        obj = [detections[i].object_points.reshape(-1, 1, 3) for i in active]
        img = [detections[i].image_points.reshape(-1, 1, 2) for i in active]
        try:
            _, K, dist, rvecs, tvecs = _fit(lens, obj, img, size)
        except cv2.error as e:
            raise CalibrationRefused("camera", f"the {lens} fit failed on the views of {board} "
                                               f"({str(e).strip().splitlines()[-1]}); try another --lens") from None
        cam = CameraModel(K, dist, width, height, np.zeros(3), np.zeros(3), lens)
        errs = _view_errors(cam, obj, img, rvecs, tvecs)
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
        if len(active) < need:
            raise CalibrationRefused("camera", f"only {len(active)} views of {board} left after dropping bad ones "
                                               f"(need {need}); " + "; ".join(
                                                   f"{v.name}: {v.reason}" for v in views if v.reason) + hint)
    for k, i in enumerate(active):
        views[i].rms_px = float(per_view[k])
        views[i].used = True
    cov = coverage([detections[i].image_points for i in active], width, height, cfg.coverage_grid,
                   cfg.min_points_per_cell)
    res = IntrinsicsResult(cam, _rms(errs), views, cov, [detections[i].image_points for i in active], errs)
    res.lens_scores = scores
    res.object_points = [detections[i].object_points for i in active]
    res.straightness = straightness(cam, res.object_points, res.image_points)
    return res


def _line_dev(p: np.ndarray) -> np.ndarray:
    """Distances (px) of points from their total-least-squares line."""
    c = p - p.mean(0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    return np.abs(c @ vt[1])


def board_lines(obj: np.ndarray) -> list[np.ndarray]:
    """Index sets of the board's corner rows and columns (three corners or more)."""
    o = np.asarray(obj).reshape(-1, 3)
    lines = []
    for axis in (0, 1):
        keys = np.round(o[:, axis] * 1e6).astype(np.int64)
        for k in np.unique(keys):
            idx = np.flatnonzero(keys == k)
            if len(idx) >= 3:
                lines.append(idx)
    return lines


def straightness(cam: CameraModel, obj_views, img_views) -> dict:
    """How straight the board's rows and columns are before and after the lens correction.

    Lines are fitted to the corners of each board row and column, in the image
    as taken (``raw``) and undistorted to an ideal pinhole with the same focal
    length (``undistorted``); the figures are the largest and the rms distance
    of a corner from its line, px.
    """
    raw, und = [], []
    f = cam.K[:2, :2]
    for o, i in zip(obj_views, img_views):
        i = np.asarray(i, float).reshape(-1, 2)
        u = cam.undistort(i) @ f.T + cam.K[:2, 2]
        for idx in board_lines(o):
            raw.append(_line_dev(i[idx]))
            und.append(_line_dev(u[idx]))
    if not raw:
        return {}
    raw, und = np.concatenate(raw), np.concatenate(und)
    return {"raw_max_px": float(raw.max()), "raw_rms_px": float(np.sqrt(np.mean(raw ** 2))),
            "undistorted_max_px": float(und.max()), "undistorted_rms_px": float(np.sqrt(np.mean(und ** 2)))}


def calibrate_from_images(images: Iterable[tuple[str, np.ndarray]], board: Board, cfg: IntrinsicsConfig,
                          progress: Callable[[str], None] = lambda s: None,
                          warn: Callable[[str], None] | None = None) -> IntrinsicsResult:
    """Detect the board in each (name, image) and fit; all images must share one size.

    A few photos are checked for a board that does not match the spec (see
    :mod:`calibration.boardcheck`); what the check finds goes to ``warn``, into
    the result's warnings, and into the message of a refusal.
    """
    from .boardcheck import check_board

    warn = warn or progress
    dets, names, size = [], [], None
    # Photos can be large: keep only the few the board check and the report look at.
    found_imgs, missed_imgs, far_imgs = [], [], []
    for name, image in images:
        h, w = image.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise CalibrationRefused("camera", f"{name} is {w}x{h}, the first image was {size[0]}x{size[1]}")
        d = board.detect(image)
        progress(f"{name}: {'board found, %d corners' % len(d) if d is not None else 'no board'}")
        k = len(dets)
        dets.append(d)
        names.append(name)
        if d is None:
            if len(missed_imgs) < 3:
                missed_imgs.append((k, name, image))
        else:
            if len(found_imgs) < 3:
                found_imgs.append((k, name, image))
            reach = float(np.max(np.linalg.norm(d.image_points - np.array([w / 2, h / 2]), axis=1)))
            far_imgs = sorted(far_imgs + [(reach, k, name, image)], key=lambda t: -t[0])[:3]
    if size is None:
        raise CalibrationRefused("camera", "no images")
    sample = found_imgs or missed_imgs
    warnings = check_board(board, [(n, im) for _, n, im in sample], [dets[k] for k, _, _ in sample])
    for w_ in warnings:
        warn(f"warning: {w_}")
    r = calibrate_intrinsics(dets, size[0], size[1], cfg, names, board=board.description, hints=warnings,
                             progress=progress)
    r.warnings = warnings
    # The used view whose corners reach furthest from the centre: where the lens bends most.
    r.sample = next(((n, im, dets[k]) for _, k, n, im in far_imgs if r.views[k].used), None)
    return r
