"""How far a recovered model is from the truth (twin) or from the data (residuals).

The table figures are RMS over a grid of table points, in millimetres: for the
camera, where a pixel is placed on the table; for the projector and the lamp,
where the light lands when it is aimed at a point.
"""
from __future__ import annotations

import numpy as np

from arena.models import CameraModel, LampModel, ProjectorMap


def table_grid(table_w: float, table_h: float, n: int = 25, inset: float = 0.02) -> np.ndarray:
    xs = np.linspace(-table_w / 2 + inset, table_w / 2 - inset, n)
    ys = np.linspace(-table_h / 2 + inset, table_h / 2 - inset, max(2, int(round(n * table_h / table_w))))
    return np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)


def rms_mm(err_xy: np.ndarray) -> float:
    e = np.asarray(err_xy).reshape(-1, 2)
    return float(np.sqrt(np.nanmean(np.sum(e ** 2, 1))) * 1000.0)


def image_grid(width: int, height: int, n: int = 33) -> np.ndarray:
    xs = np.linspace(0, width - 1, n)
    ys = np.linspace(0, height - 1, max(2, int(round(n * height / width))))
    return np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)


def undistortion_field(cam: CameraModel, px: np.ndarray) -> np.ndarray:
    """Pixel shift the lens correction applies at each pixel (ideal pinhole pixel - observed pixel)."""
    n = cam.undistort(px)
    ideal = n @ cam.K[:2, :2].T + cam.K[:2, 2]
    return ideal - px


def distortion_error_px(true: CameraModel, rec: CameraModel) -> float:
    """Largest difference, over the image, between the corrections the two lens models apply."""
    px = image_grid(true.width, true.height)
    d = undistortion_field(rec, px) - undistortion_field(true, px)
    return float(np.max(np.linalg.norm(d, axis=1)))


def focal_error_pct(true: CameraModel, rec: CameraModel) -> float:
    return float(100.0 * max(abs(rec.K[0, 0] / true.K[0, 0] - 1), abs(rec.K[1, 1] / true.K[1, 1] - 1)))


def camera_table_error_mm(true: CameraModel, rec: CameraModel, pts: np.ndarray, z: float = 0.0) -> float:
    """Where the recovered model puts the pixel of each true table point at height z."""
    xyz = np.column_stack([pts, np.full(len(pts), z)])
    px = true.project(xyz)
    inside = (px[:, 0] >= 0) & (px[:, 0] <= true.width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= true.height - 1)
    return rms_mm(rec.pixel_to_table(px[inside], z=z) - pts[inside])


def projector_error_mm(true: ProjectorMap, rec: ProjectorMap, pts: np.ndarray) -> float:
    """Where light aimed at each table point with the recovered map really lands."""
    return rms_mm(true.to_table(rec.to_projector(pts)) - pts)


def lamp_error_mm(true: LampModel, rec: LampModel, pts: np.ndarray) -> float:
    pan, tilt = rec.aim(pts)
    return rms_mm(true.spot(pan, tilt) - pts)
