"""Real Kilobot crops beside twin crops at the same robot radius in pixels:
the figure ``docs/real_vs_twin.png`` (``kbarena figure real-vs-twin``).

Per real image (``shared/reference/real/``, as for ``kbarena bench real``):
a few labelled robots cut out at their labelled centres, and as many twin
robots rendered by the synthetic camera with its default look at the same
radius in pixels, exposed so the board has the real image's grey level and
JPEG-compressed like the real frames. Nothing else is matched: LED colours,
cells and clips are the twin's own variation, so the figure shows the twin
as it is, not as tuned to these pictures.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

PAD = 1.6          # crop half-size in robot radii
CELL_PX = 96       # displayed crop size, pixels
PER_ROW = 6        # robots per side
ROBOT_R = 0.0165   # m
CAMERA_H = 1.5     # m, the twin camera's height above the table


def real_crops(img: np.ndarray, xy: np.ndarray, radius_px: float, k: int = PER_ROW) -> list[np.ndarray]:
    """``k`` crops (2h+1 square, h = PAD x radius) at labelled centres ``xy``
    (pixels, origin at the top-left pixel corner), spread over the label list;
    robots cut by the image edge are skipped."""
    h = int(round(PAD * radius_px))
    H, W = img.shape[:2]
    inside = [(x, y) for x, y in xy if h <= x < W - h - 1 and h <= y < H - h - 1]
    pick = np.linspace(0, len(inside) - 1, min(k, len(inside))).round().astype(int)
    out = []
    for i in pick:
        u, v = int(round(inside[i][0] - 0.5)), int(round(inside[i][1] - 0.5))
        out.append(img[v - h:v + h + 1, u - h:u + h + 1].copy())
    return out


def board_level(img: np.ndarray, xy: np.ndarray, radius_px: float) -> float:
    """Median grey of the board in rings 1.5-2 radii around the labelled robots (0-255)."""
    import cv2
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
    H, W = g.shape
    yy, xx = np.mgrid[0:H, 0:W]
    vals = []
    for x, y in xy:
        h = int(2 * radius_px) + 1
        sl = (slice(max(int(y) - h, 0), int(y) + h + 1), slice(max(int(x) - h, 0), int(x) + h + 1))
        d = np.hypot(xx[sl] + 0.5 - x, yy[sl] + 0.5 - y) / radius_px
        vals.append(g[sl][(d > 1.5) & (d < 2.0)])
    return float(np.median(np.concatenate(vals))) if vals else 180.0


def twin_crops(radius_px: float, board_grey: float, k: int = PER_ROW, seed: int = 1,
               jpeg_quality: int = 70, first_id: int = 0) -> list[np.ndarray]:
    """``k`` twin robots (ids from ``first_id``) at ``radius_px`` pixels, default
    look, as crops like :func:`real_crops`."""
    from arena.models import CameraModel
    from sim.camera import SyntheticCamera
    from sim.render_options import RenderOptions
    from sim.scene import Scene
    opts0 = RenderOptions()
    # Pixels per metre on the table such that the robot tops (closer to the camera) show radius_px.
    ppm = radius_px / ROBOT_R * (CAMERA_H - opts0.robot_height) / CAMERA_H
    sp = 5 * ROBOT_R
    W = int(np.ceil(k * sp * ppm)) + 60
    H = int(np.ceil(2 * sp * ppm)) + 60
    tw, th = W / ppm, H / ppm
    model = CameraModel.overhead(tw, th, W, H, height_m=CAMERA_H, px_per_m=ppm)
    opts = opts0.replace(table_width=tw * 1.5, table_height=th * 1.5, clutter=False,
                         board_brightness=float(np.clip(board_grey / 255 / 0.97, 0.05, 1.0)),
                         jpeg_quality=jpeg_quality, vignetting=0.0)
    cam = SyntheticCamera(model, opts, seed=seed)
    rng = np.random.default_rng(seed)
    xy = np.c_[(np.arange(k) - (k - 1) / 2) * sp, np.zeros(k)]
    scene = Scene(time=0.0, robot_ids=first_id + np.arange(k), robot_xy=xy, robot_heading=rng.uniform(-np.pi, np.pi, k),
                  robot_led=np.tile([0.0, 1.0, 0.0], (k, 1)), robot_velocity=np.zeros((k, 2)), parts=(),
                  part_poses=np.zeros((0, 3)), part_velocity=np.zeros((0, 3)), light_xy=np.zeros(2),
                  light_radius=0.1, light_intensity=0.0, light_profile="gaussian")
    img, truth = cam.render(scene)
    h = int(round(PAD * radius_px))
    out = []
    for u, v in np.rint(truth.robot_top_px).astype(int):
        out.append(img[v - h:v + h + 1, u - h:u + h + 1].copy())
    return out


def _row(crops: list[np.ndarray], gap: int = 2) -> np.ndarray:
    import cv2
    cells = [cv2.resize(c, (CELL_PX, CELL_PX), interpolation=cv2.INTER_CUBIC) for c in crops]
    cells += [np.full((CELL_PX, CELL_PX, 3), 255, np.uint8)] * (PER_ROW - len(cells))
    sep = np.full((CELL_PX, gap, 3), 255, np.uint8)
    return np.hstack(sum(([c, sep] for c in cells), [])[:-1])


def figure(folder: Path, seed: int = 1) -> np.ndarray:
    """The figure as a BGR image: one labelled row per real image, real crops
    left, twin crops right, both at the image's median labelled radius."""
    import cv2

    from deploy.bench.real import load_set
    rows = []
    for n, im in enumerate(load_set(folder)):
        sys.stderr.write(f"figure real-vs-twin: {im.name}\n")
        img = im.image()
        sure = im.xy[im.sure]
        r = im.radius_px
        real = _row(real_crops(img, sure, r))
        twin = _row(twin_crops(r, board_level(img, sure, r), seed=seed, first_id=n * PER_ROW))
        body = np.hstack([real, np.full((CELL_PX, 16, 3), 255, np.uint8), twin])
        title = np.full((24, body.shape[1], 3), 255, np.uint8)
        cv2.putText(title, f"{im.name}: real (left), twin (right), robot radius {r:.1f} px", (4, 17),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        rows += [title, body]
    if not rows:
        from arena.errors import ConfigError
        raise ConfigError(str(folder), None, "no NAME.png with a NAME.csv of labels")
    return np.vstack(rows)


def write_figure(out: Path, folder: Path, seed: int = 1) -> Path:
    """Render :func:`figure` and write it as PNG to ``out``."""
    import cv2

    from arena.atomic import atomic_write
    ok, buf = cv2.imencode(".png", figure(folder, seed))
    if not ok:
        raise RuntimeError("cv2.imencode failed to produce a PNG")
    return atomic_write(out, buf.tobytes())
