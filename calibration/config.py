"""The ``[calibration]`` section of an arena config.

    [calibration]
    output_dir = "calibration"        # relative to the config file's folder
    robot_height = 0.034              # m, the plane of the robot tops

    [calibration.board]               # the printed target for intrinsics (or --board SPEC)
    type = "chessboard"               # chessboard | charuco
    cols = 9                          # inner corners (chessboard) / squares (charuco)
    rows = 6
    square = 0.025                    # m
    marker = 0.018                    # m, charuco only
    dictionary = "DICT_4X4_50"        # charuco only
    legacy = false                    # charuco only: OpenCV's layout before 4.6 (even rows differ)

    [calibration.intrinsics]
    lens = "auto"                     # pinhole | rational | fisheye | auto (held-out error decides)
    min_views = 0                     # 0: as many as min_corners needs (at least 4)
    min_corners = 200                 # corners over all views kept
    max_view_rms_px = 1.0             # a view worse than this is dropped
    reject_factor = 3.0               # ... and so is one worse than factor x median
    coverage_grid = [4, 3]            # cells across, down
    min_points_per_cell = 4

    [calibration.table]
    dictionary = "DICT_4X4_50"
    marker_size = 0.05                # m, black border side
    min_markers = 4
    max_residual_mm = 2.0             # worst marker
    frames = 3                        # frames averaged
    markers = [ {id = 0, x = -0.5, y = -0.35}, {id = 1, x = 0.5, y = -0.35}, ... ]

    [calibration.projector]
    width = 1280                      # projector pixels
    height = 800
    markers_x = 8
    markers_y = 5
    dictionary = "DICT_4X4_250"
    min_markers = 6
    max_residual_mm = 3.0             # RMS over the marker corners

    [calibration.lamp]
    pan = [120.0, 150.0, ...]         # sweep grid, fixture degrees
    tilt = [140.0, 146.0, ...]
    height_guess = 2.0                # m above the table, a starting point for the fit
    min_spots = 8
    max_residual_mm = 10.0            # RMS over the spots
    settle_s = 0.5                    # wait after each move before grabbing
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2

from arena.config import ArenaConfig, Section

BOARD_TYPES = ("chessboard", "charuco")
ARUCO_DICTIONARIES = tuple(n for n in dir(cv2.aruco) if n.startswith("DICT_"))


@dataclass(frozen=True)
class BoardConfig:
    type: str = "chessboard"
    cols: int = 9
    rows: int = 6
    square: float = 0.025
    marker: float = 0.018
    dictionary: str = "DICT_4X4_50"
    legacy: bool = False


LENS_CHOICES = ("pinhole", "rational", "fisheye", "auto")


@dataclass(frozen=True)
class IntrinsicsConfig:
    lens: str = "auto"
    min_views: int = 0            # 0: follow min_corners
    min_corners: int = 200
    max_view_rms_px: float = 1.0
    reject_factor: float = 3.0
    coverage_grid: tuple[int, int] = (4, 3)
    min_points_per_cell: int = 4


@dataclass(frozen=True)
class MarkerPosition:
    id: int
    x: float
    y: float


@dataclass(frozen=True)
class TableCalConfig:
    dictionary: str = "DICT_4X4_50"
    marker_size: float = 0.05
    min_markers: int = 4
    max_residual_mm: float = 2.0
    frames: int = 3
    markers: tuple[MarkerPosition, ...] = ()


@dataclass(frozen=True)
class ProjectorCalConfig:
    width: int = 1280
    height: int = 800
    markers_x: int = 8
    markers_y: int = 5
    dictionary: str = "DICT_4X4_250"
    min_markers: int = 6
    max_residual_mm: float = 3.0


@dataclass(frozen=True)
class LampCalConfig:
    # Around the nominal zeros (pan 270, tilt 135) of a 540/270-degree head
    # 1.5-2.5 m above a ~1 m table: tilts of 5-23 degrees keep the spot on it.
    pan: tuple[float, ...] = tuple(float(p) for p in range(120, 421, 30))
    tilt: tuple[float, ...] = (140.0, 146.0, 152.0, 158.0)
    height_guess: float = 2.0
    min_spots: int = 8
    max_residual_mm: float = 10.0
    settle_s: float = 0.5


@dataclass(frozen=True)
class CalibrationConfig:
    output_dir: str = "calibration"
    robot_height: float = 0.034
    board: BoardConfig = field(default_factory=BoardConfig)
    intrinsics: IntrinsicsConfig = field(default_factory=IntrinsicsConfig)
    table: TableCalConfig = field(default_factory=TableCalConfig)
    projector: ProjectorCalConfig = field(default_factory=ProjectorCalConfig)
    lamp: LampCalConfig = field(default_factory=LampCalConfig)


def _board(s: Section) -> BoardConfig:
    d = BoardConfig()
    b = BoardConfig(
        type=s.choice("type", BOARD_TYPES, d.type),
        cols=s.int("cols", d.cols, min=2, max=100),
        rows=s.int("rows", d.rows, min=2, max=100),
        square=s.float("square", d.square, min=0.001, max=1.0),
        marker=s.float("marker", d.marker, min=0.001, max=1.0),
        dictionary=s.choice("dictionary", ARUCO_DICTIONARIES, d.dictionary),
        legacy=s.bool("legacy", d.legacy),
    )
    if b.type == "charuco" and b.marker >= b.square:
        raise s.error("marker", f"must be smaller than square ({b.square}), got {b.marker}")
    if b.cols == b.rows:
        # A square grid of corners can be matched rotated by 90 degrees.
        raise s.error("rows", f"must differ from cols ({b.cols}) so the board's orientation is unambiguous")
    s.finish()
    return b


def _intrinsics(s: Section) -> IntrinsicsConfig:
    d = IntrinsicsConfig()
    grid = s.floats("coverage_grid", d.coverage_grid, length=2)
    if any(g < 1 or g > 20 or not float(g).is_integer() for g in grid):
        raise s.error("coverage_grid", f"must be two whole numbers from 1 to 20, got {list(grid)}")
    r = IntrinsicsConfig(
        lens=s.choice("lens", LENS_CHOICES, d.lens),
        min_views=s.int("min_views", d.min_views, min=0, max=1000),
        min_corners=s.int("min_corners", d.min_corners, min=10, max=1000000),
        max_view_rms_px=s.float("max_view_rms_px", d.max_view_rms_px, min=0.01, max=100.0),
        reject_factor=s.float("reject_factor", d.reject_factor, min=1.0, max=100.0),
        coverage_grid=(int(grid[0]), int(grid[1])),
        min_points_per_cell=s.int("min_points_per_cell", d.min_points_per_cell, min=1),
    )
    if 0 < r.min_views < 3:
        raise s.error("min_views", f"must be 0 (automatic) or at least 3 (a planar board needs 3 views), got {r.min_views}")
    s.finish()
    return r


def _table(s: Section) -> TableCalConfig:
    d = TableCalConfig()
    markers = []
    for m in s.subs("markers"):
        markers.append(MarkerPosition(m.int("id", min=0, max=999), m.float("x"), m.float("y")))
        m.finish()
    ids = [m.id for m in markers]
    if len(set(ids)) != len(ids):
        raise s.error("markers", f"marker ids must be unique, got {ids}")
    r = TableCalConfig(
        dictionary=s.choice("dictionary", ARUCO_DICTIONARIES, d.dictionary),
        marker_size=s.float("marker_size", d.marker_size, min=0.005, max=1.0),
        min_markers=s.int("min_markers", d.min_markers, min=4, max=1000),
        max_residual_mm=s.float("max_residual_mm", d.max_residual_mm, min=0.01, max=1000.0),
        frames=s.int("frames", d.frames, min=1, max=100),
        markers=tuple(markers),
    )
    s.finish()
    return r


def _projector(s: Section) -> ProjectorCalConfig:
    d = ProjectorCalConfig()
    r = ProjectorCalConfig(
        width=s.int("width", d.width, min=16, max=16384),
        height=s.int("height", d.height, min=16, max=16384),
        markers_x=s.int("markers_x", d.markers_x, min=2, max=100),
        markers_y=s.int("markers_y", d.markers_y, min=2, max=100),
        dictionary=s.choice("dictionary", ARUCO_DICTIONARIES, d.dictionary),
        min_markers=s.int("min_markers", d.min_markers, min=2, max=10000),
        max_residual_mm=s.float("max_residual_mm", d.max_residual_mm, min=0.01, max=1000.0),
    )
    s.finish()
    return r


def _lamp(s: Section) -> LampCalConfig:
    d = LampCalConfig()
    r = LampCalConfig(
        pan=s.floats("pan", d.pan),
        tilt=s.floats("tilt", d.tilt),
        height_guess=s.float("height_guess", d.height_guess, min=0.1, max=50.0),
        min_spots=s.int("min_spots", d.min_spots, min=5, max=100000),
        max_residual_mm=s.float("max_residual_mm", d.max_residual_mm, min=0.01, max=10000.0),
        settle_s=s.float("settle_s", d.settle_s, min=0.0, max=60.0),
    )
    if not r.pan:
        raise s.error("pan", "needs at least one angle")
    if not r.tilt:
        raise s.error("tilt", "needs at least one angle")
    s.finish()
    return r


def calibration_config(cfg: ArenaConfig) -> CalibrationConfig:
    s = cfg.section("calibration")
    d = CalibrationConfig()
    r = CalibrationConfig(
        output_dir=s.str("output_dir", d.output_dir),
        robot_height=s.float("robot_height", d.robot_height, min=0.0, max=1.0),
        board=_board(s.sub("board")),
        intrinsics=_intrinsics(s.sub("intrinsics")),
        table=_table(s.sub("table")),
        projector=_projector(s.sub("projector")),
        lamp=_lamp(s.sub("lamp")),
    )
    s.finish()
    return r


def default_table_markers(table_w: float, table_h: float, inset: float = 0.08) -> tuple[MarkerPosition, ...]:
    """Eight markers: the corners and edge midpoints, ``inset`` in from the edges."""
    x, y = table_w / 2 - inset, table_h / 2 - inset
    pts = [(-x, -y), (0.0, -y), (x, -y), (x, 0.0), (x, y), (0.0, y), (-x, y), (-x, 0.0)]
    return tuple(MarkerPosition(i, float(px), float(py)) for i, (px, py) in enumerate(pts))
