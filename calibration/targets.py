"""Printed calibration targets and finding them in a frame.

A detection is the board's object points (metres, board frame, z = 0) and the
sub-pixel image points that go with them.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .config import BoardConfig

_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 60, 1e-4)
# Photographs come large; corners are found on a reduced copy, then refined at full size.
_DETECT_MAX_SIDE = 1600


@dataclass(frozen=True, eq=False)
class BoardDetection:
    object_points: np.ndarray  # (N, 3) float32
    image_points: np.ndarray   # (N, 2) float32

    def __len__(self):
        return len(self.image_points)


def to_gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return img


class Board:
    """The target described by ``[calibration.board]``."""

    def __init__(self, cfg: BoardConfig):
        self.cfg = cfg
        if cfg.type == "charuco":
            d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.dictionary))
            self._charuco = cv2.aruco.CharucoBoard((cfg.cols, cfg.rows), cfg.square, cfg.marker, d)
            self._charuco.setLegacyPattern(bool(cfg.legacy))
            params = cv2.aruco.CharucoParameters()
            det = cv2.aruco.DetectorParameters()
            det.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            self._detector = cv2.aruco.CharucoDetector(self._charuco, params, det)
            self.pattern = None
        else:
            self.pattern = (cfg.cols, cfg.rows)
            obj = np.zeros((cfg.cols * cfg.rows, 3), np.float32)
            obj[:, :2] = np.mgrid[0:cfg.cols, 0:cfg.rows].T.reshape(-1, 2) * cfg.square
            self._obj = obj

    @property
    def min_points(self) -> int:
        return 6 if self.cfg.type == "charuco" else self.cfg.cols * self.cfg.rows

    @property
    def corners(self) -> int:
        """Corners on the whole board."""
        if self.cfg.type == "charuco":
            return (self.cfg.cols - 1) * (self.cfg.rows - 1)
        return self.cfg.cols * self.cfg.rows

    @property
    def description(self) -> str:
        from .boardspec import describe_board

        return describe_board(self.cfg)

    def detect(self, image: np.ndarray) -> BoardDetection | None:
        gray = to_gray(image)
        if self.cfg.type == "charuco":
            return self._detect_charuco(gray)
        return self._detect_chessboard(gray)

    def _detect_chessboard(self, gray):
        scale = min(1.0, _DETECT_MAX_SIDE / max(gray.shape))
        small = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        ok, corners = cv2.findChessboardCornersSB(small, self.pattern, cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE)
        if not ok:
            ok, corners = cv2.findChessboardCorners(
                small, self.pattern, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            return None
        corners = (corners.reshape(-1, 2) + 0.5) / scale - 0.5
        # The refinement window must stay inside one square.
        grid = corners.reshape(self.pattern[1], self.pattern[0], 2)
        spacing = min(np.linalg.norm(np.diff(grid, axis=1), axis=2).min(), np.linalg.norm(np.diff(grid, axis=0), axis=2).min())
        win = int(np.clip(spacing * 0.4, 2, 15))
        refined = cv2.cornerSubPix(gray, corners.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1), _SUBPIX)
        return BoardDetection(self._obj.copy(), refined.reshape(-1, 2))

    def _detect_charuco(self, gray):
        corners, ids, _, _ = self._detector.detectBoard(gray)
        if ids is None or len(ids) < self.min_points:
            return None
        obj, img = self._charuco.matchImagePoints(corners, ids)
        if obj is None or len(obj) < self.min_points:
            return None
        obj = obj.reshape(-1, 3).astype(np.float32)
        # Collinear corners (one row) cannot fix a plane pose.
        if np.linalg.matrix_rank(obj[:, :2] - obj[:, :2].mean(0), tol=1e-6) < 2:
            return None
        return BoardDetection(obj, img.reshape(-1, 2).astype(np.float32))

    def texture(self, square_px: int = 24):
        """The board as the twin prints it: (image 0..1, origin texel, metres per texel)."""
        from sim.boards import charuco_texture, chessboard_texture

        if self.cfg.type == "charuco":
            tex, origin = charuco_texture(self.cfg.cols, self.cfg.rows, square_px, self.cfg.marker / self.cfg.square,
                                          self.cfg.dictionary, margin_px=square_px // 2, legacy=self.cfg.legacy)
        else:
            tex, origin = chessboard_texture(self.cfg.cols, self.cfg.rows, square_px)
        return tex, origin, self.cfg.square / square_px
