"""What is really in the board photos when the spec does not match them.

A spec smaller than the printed board (8x6 given for a 9x6 chessboard) is
found as a part of it; a chessboard spec for a ChArUco board, a wrong
dictionary or the other ChArUco layout finds nothing. The checks here look at
a few photos for the board actually there and say what it is.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import cv2
import numpy as np

from .boardspec import format_board
from .targets import Board, BoardDetection, to_gray

_MAX_SIDE = 1600
# The largest of each marker family: smaller dictionaries of a family are its first ids.
_FAMILIES = ("DICT_4X4_1000", "DICT_5X5_1000", "DICT_6X6_1000", "DICT_7X7_1000", "DICT_APRILTAG_36h11",
             "DICT_ARUCO_ORIGINAL")


def _small(gray: np.ndarray) -> np.ndarray:
    scale = min(1.0, _MAX_SIDE / max(gray.shape))
    return gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)


def chessboard_size(gray: np.ndarray, at_least=(3, 3)) -> tuple[int, int] | None:
    """Inner corners (cols, rows, cols >= rows) of the whole chessboard in the image, or None."""
    ok, _, meta = cv2.findChessboardCornersSBWithMeta(_small(gray), at_least,
                                                      cv2.CALIB_CB_LARGER | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok or meta is None:
        return None
    r, c = meta.shape[:2]
    return (max(r, c), min(r, c))


def marker_families(gray: np.ndarray) -> list[tuple[str, list[int]]]:
    """ArUco families with at least four markers in the image: (dictionary, ids seen)."""
    out = []
    small = _small(gray)
    for name in _FAMILIES:
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)))
        _, ids, _ = det.detectMarkers(small)
        if ids is not None and len(ids) >= 4:
            out.append((name, sorted(int(i) for i in ids.ravel())))
    return out


def _family_hint(name: str, ids: list[int]) -> str:
    if name.endswith("_1000"):
        fam = name[:-5]
        size = next(n for n in (50, 100, 250, 1000) if max(ids) < n)
        return f"{fam}_{size}"
    return name


def check_board(board: Board, images: Sequence[tuple[str, np.ndarray]],
                detections: Sequence[BoardDetection | None], max_checks: int = 2) -> list[str]:
    """Warnings (empty when the spec fits) about how the spec and the photos disagree.

    Looks at up to ``max_checks`` photos: ones where the board was found (is
    it only part of a larger board?) or, when it was found nowhere, ones where
    it was not (what is there instead?).
    """
    cfg = board.cfg
    spec = format_board(cfg)
    found = [i for i, d in enumerate(detections) if d is not None]
    pick = (found or list(range(len(images))))[:max_checks]
    warnings: list[str] = []
    for i in pick:
        name, image = images[i]
        gray = to_gray(image)
        if cfg.type == "chessboard":
            w = _check_chessboard(board, gray, detections[i] is not None)
        else:
            w = _check_charuco(board, gray, detections[i])
        if w:
            warnings.append(f"{name}: {w}")
            break
    return warnings


def _check_chessboard(board: Board, gray: np.ndarray, was_found: bool) -> str | None:
    cfg = board.cfg
    want = (max(cfg.cols, cfg.rows), min(cfg.cols, cfg.rows))
    size = chessboard_size(gray, (cfg.cols, cfg.rows) if was_found else (3, 3))
    if was_found:
        if size is not None and size != want:
            fix = format_board(replace(cfg, cols=size[0], rows=size[1]))
            return (f"the spec {format_board(cfg)} fits only part of the board: the chessboard there has "
                    f"{size[0]}x{size[1]} inner corners ({size[0] + 1}x{size[1] + 1} squares); "
                    f"use --board {fix} (square size as measured)")
        return None
    fams = marker_families(gray)
    if fams:
        name, ids = fams[0]
        return (f"no {cfg.cols}x{cfg.rows} chessboard, but {len(ids)} ArUco markers of {_family_hint(name, ids)} "
                f"(ids {ids[0]}..{ids[-1]}): a ChArUco board? e.g. --board charuco:COLSxROWS:SQUARE:MARKER:"
                f"{_family_hint(name, ids)}")
    if size is not None:
        fix = format_board(replace(cfg, cols=size[0], rows=size[1]))
        return (f"no {cfg.cols}x{cfg.rows} chessboard, but one with {size[0]}x{size[1]} inner corners "
                f"({size[0] + 1}x{size[1] + 1} squares): --board {fix}?")
    return None


def _charuco_corners(cfg, gray) -> int:
    d = Board(cfg).detect(gray)
    return 0 if d is None else len(d)


def _check_charuco(board: Board, gray: np.ndarray, det: BoardDetection | None) -> str | None:
    cfg = board.cfg
    n_markers = len(board._charuco.getIds())
    d = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.dictionary)))
    _, ids, _ = d.detectMarkers(_small(gray))
    ids = [] if ids is None else sorted(int(i) for i in ids.ravel())
    if ids and max(ids) >= n_markers:
        beyond = [i for i in ids if i >= n_markers]
        return (f"markers {beyond[:6]}{'...' if len(beyond) > 6 else ''} are seen, but the spec "
                f"{format_board(cfg)} has ids 0..{n_markers - 1} only: the board is larger than "
                f"{cfg.cols}x{cfg.rows} squares (or another board is in view)")
    if len(ids) < 4:
        fams = [f for f in marker_families(gray) if f[0] != cfg.dictionary]
        if fams:
            name, fids = fams[0]
            return (f"no {cfg.dictionary} markers, but {len(fids)} of {_family_hint(name, fids)}: "
                    f"the dictionary in the spec is wrong? (…:{_family_hint(name, fids)})")
        size = chessboard_size(gray)
        if size is not None:
            return (f"no ChArUco markers, but a plain chessboard with {size[0]}x{size[1]} inner corners: "
                    f"--board chessboard:{size[0]}x{size[1]}:SQUARE?")
        return None
    # Many markers but few corners: the other layout (even rows differ) puts the markers elsewhere.
    have = 0 if det is None else len(det)
    if have < 0.5 * len(ids):
        other = replace(cfg, legacy=not cfg.legacy)
        alt = _charuco_corners(other, gray)
        if alt > max(2 * have, 6):
            return (f"{len(ids)} markers but only {have} corners with the {'legacy' if cfg.legacy else 'current'} "
                    f"layout, {alt} with the {'current' if cfg.legacy else 'legacy'} one: use --board "
                    f"{format_board(other)}")
    return None
