"""The static part of a frame: whiteboard, its frame, the room around it and
the clutter at its edges, lit by uneven room light and seen through a
vignetting lens. Built once per camera model.

Everything is drawn first into a raster in the table frame (so cables and tape
are plain cv2 drawing), then warped into the camera through the ray map. The
static light gain (room light x vignetting) is kept as its own map, because
objects drawn later must be lit by the same light.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .render_geometry import RayMap
from .render_options import RenderOptions

# Reflectances (BGR, board white = 1).
BOARD = np.array([0.97, 0.98, 0.97])
FRAME = np.array([0.62, 0.63, 0.64])
SURROUND = np.array([0.22, 0.26, 0.30])
FRAME_WIDTH = 0.018


@dataclass
class Background:
    image: np.ndarray   # (H, W, 3) uint8: what the camera sees with no objects and no lamp
    gain: np.ndarray    # (H, W) float32: static light x vignetting x exposure, times 255
    glare_xy: tuple[float, float]
    # (H, W, 3) uint8, 128 = 1: a projected pattern's light, multiplied into the whole frame
    # (board, parts and robots alike) after they are drawn; None without one.
    pattern: np.ndarray | None = None


def value_noise(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """Smooth noise in [-1, 1] with about ``cells`` blobs across the long side."""
    h, w = shape
    gh = max(2, round(cells * h / max(h, w)) + 2)
    gw = max(2, round(cells * w / max(h, w)) + 2)
    g = rng.uniform(-1, 1, (gh, gw)).astype(np.float32)
    return cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC).clip(-1, 1)


class _Raster:
    """A table-frame canvas: pixel (col, row) <-> table (x, y), y up."""

    def __init__(self, x0, x1, y0, y1, ppm):
        self.x0, self.y1, self.ppm = x0, y1, ppm
        self.w = int(math.ceil((x1 - x0) * ppm)) + 1
        self.h = int(math.ceil((y1 - y0) * ppm)) + 1

    def px(self, xy) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.stack([(xy[:, 0] - self.x0) * self.ppm, (self.y1 - xy[:, 1]) * self.ppm], 1)

    def ipx(self, xy, shift=4) -> np.ndarray:
        return np.round(self.px(xy) * (1 << shift)).astype(np.int32)


def _draw_clutter(img: np.ndarray, r: _Raster, opts: RenderOptions, rng: np.random.Generator):
    """Cables, tape and small objects at the board edges, the way a lab table looks."""
    w, h = opts.table_width / 2, opts.table_height / 2
    sh = 4

    def edge_point(inset):
        side = rng.integers(4)
        t = rng.uniform(-0.9, 0.9)
        pts = {0: (t * w, -h - inset), 1: (w + inset, t * h), 2: (t * w, h + inset), 3: (-w - inset, t * h)}
        normal = {0: (0, 1), 1: (-1, 0), 2: (0, -1), 3: (1, 0)}
        return np.array(pts[int(side)]), np.array(normal[int(side)], float)

    # Cables: come in from outside, wander along the edge, some cross onto the board margin.
    for _ in range(rng.integers(4, 7)):
        p, n = edge_point(rng.uniform(0.03, 0.07))
        tang = np.array([-n[1], n[0]]) * rng.choice([-1, 1])
        ctrl = [p - n * 0.1, p + n * rng.uniform(0.0, 0.07) + tang * rng.uniform(0.0, 0.1),
                p + n * rng.uniform(-0.02, 0.06) + tang * rng.uniform(0.1, 0.3),
                p - n * rng.uniform(0.0, 0.1) + tang * rng.uniform(0.3, 0.6)]
        t = np.linspace(0, 1, 60)[:, None]
        c = ctrl
        curve = ((1 - t) ** 3) * c[0] + 3 * ((1 - t) ** 2) * t * c[1] + 3 * (1 - t) * t * t * c[2] + t ** 3 * c[3]
        width_m = rng.uniform(0.004, 0.008)
        shade = rng.choice([0.05, 0.08, 0.7, 0.12])
        col = (np.full(3, shade) * rng.uniform(0.9, 1.1, 3)).clip(0, 1)
        thick = max(1, int(round(width_m * r.ppm)))
        cv2.polylines(img, [r.ipx(curve, sh)], False, col.tolist(), thick, cv2.LINE_AA, sh)
        # Highlight along the cable top: cables are round and glossy.
        hl = (col * 0.4 + 0.5).clip(0, 1)
        cv2.polylines(img, [r.ipx(curve + 0.25 * width_m * np.array([-0.6, 0.8]), sh)], False, hl.tolist(),
                      max(1, thick // 4), cv2.LINE_AA, sh)

    # Tape strips holding the board or marking positions, partly on the board.
    for _ in range(rng.integers(2, 5)):
        p, n = edge_point(rng.uniform(-0.03, 0.01))
        ang = math.atan2(n[1], n[0]) + rng.uniform(-0.4, 0.4)
        L, Wd = rng.uniform(0.04, 0.09), rng.uniform(0.018, 0.025)
        col = [np.array([0.85, 0.55, 0.25]), np.array([0.35, 0.85, 0.95]), np.array([0.8, 0.82, 0.8])][rng.integers(3)]
        _fill_rotated_rect(img, r, p, L, Wd, ang, col, sh)

    # A pen and a sticky note off the board.
    for kind in ("pen", "note"):
        p, n = edge_point(rng.uniform(0.04, 0.09))
        ang = rng.uniform(-math.pi, math.pi)
        if kind == "pen":
            _fill_rotated_rect(img, r, p, 0.14, 0.011, ang, np.array([0.5, 0.15, 0.1]), sh)
            _fill_rotated_rect(img, r, p + 0.06 * np.array([math.cos(ang), math.sin(ang)]), 0.03, 0.012, ang,
                               np.array([0.08, 0.08, 0.08]), sh)
        else:
            _fill_rotated_rect(img, r, p, 0.076, 0.076, ang, np.array([0.45, 0.9, 0.95]), sh)


def _fill_rotated_rect(img, r: _Raster, c, L, Wd, ang, col, sh):
    ca, sa = math.cos(ang), math.sin(ang)
    corners = np.array([[-L / 2, -Wd / 2], [L / 2, -Wd / 2], [L / 2, Wd / 2], [-L / 2, Wd / 2]])
    corners = corners @ np.array([[ca, sa], [-sa, ca]]) + c
    cv2.fillConvexPoly(img, r.ipx(corners, sh), np.asarray(col, float).tolist(), cv2.LINE_AA, sh)


def projected_pattern(kind: str, X: np.ndarray, Y: np.ndarray, scale: float, rng: np.random.Generator) -> np.ndarray:
    """A projector's pattern on the table, in [-1, 1], at table points (X, Y):
    ``specks`` (bright and dark dots of a few mm on a jittered grid),
    ``stripes`` or ``checker`` with period ``scale`` metres."""
    if kind == "stripes":
        return np.sign(np.sin(2 * np.pi * X / scale)).astype(np.float32)
    if kind == "checker":
        return (np.sign(np.sin(2 * np.pi * X / scale)) * np.sign(np.sin(2 * np.pi * Y / scale))).astype(np.float32)
    # Specks: one dot per grid cell, jittered, of random radius and sign.
    i = np.floor(X / scale).astype(np.int64)
    j = np.floor(Y / scale).astype(np.int64)
    lo_i, lo_j = int(i.min()), int(j.min())
    ni, nj = int(i.max()) - lo_i + 1, int(j.max()) - lo_j + 1
    jit = rng.uniform(0.2, 0.8, (nj, ni, 2))
    rad = rng.uniform(0.08, 0.25, (nj, ni)) * scale
    sign = np.where(rng.random((nj, ni)) < 0.5, -1.0, 1.0)
    ii, jj = i - lo_i, j - lo_j
    cx = (i + jit[jj, ii, 0]) * scale
    cy = (j + jit[jj, ii, 1]) * scale
    d = np.hypot(X - cx, Y - cy)
    return (sign[jj, ii] * np.clip((rad[jj, ii] - d) / (0.15 * rad[jj, ii]) + 0.5, 0, 1)).astype(np.float32)


def build_background(raymap: RayMap, opts: RenderOptions, rng: np.random.Generator) -> Background:
    W, H = raymap.width, raymap.height
    ax, ay = raymap.full()
    X, Y = raymap.table_xy(ax, ay, 0.0)
    finite = np.isfinite(X) & np.isfinite(Y)
    Xf = np.where(finite, X, 0).astype(np.float32)
    Yf = np.where(finite, Y, 0).astype(np.float32)
    # Table-frame raster over what the camera sees, at about 1.3x the image resolution.
    ppm = 1.3 / raymap.model.metres_per_pixel()
    x0, x1 = float(Xf[finite].min()), float(Xf[finite].max())
    y0, y1 = float(Yf[finite].min()), float(Yf[finite].max())
    while (x1 - x0) * ppm * (y1 - y0) * ppm > 30e6:
        ppm *= 0.8
    r = _Raster(x0 - 0.01, x1 + 0.01, y0 - 0.01, y1 + 0.01, ppm)
    tex = np.empty((r.h, r.w, 3), np.float32)
    tex[:] = SURROUND * (1 + 0.08 * value_noise(rng, (r.h, r.w), 12))[..., None]
    w, h = opts.table_width / 2, opts.table_height / 2
    sh = 4
    fr = FRAME_WIDTH
    outer = np.array([[-w - fr, -h - fr], [w + fr, -h - fr], [w + fr, h + fr], [-w - fr, h + fr]])
    cv2.fillConvexPoly(tex, r.ipx(outer, sh), FRAME.tolist(), cv2.LINE_AA, sh)
    inner = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
    cv2.polylines(tex, [r.ipx(inner * 1.0 + np.sign(inner) * 0.002, sh)], True, (FRAME * 0.6).tolist(),
                  max(1, int(0.003 * ppm)), cv2.LINE_AA, sh)
    board = np.zeros((r.h, r.w), np.float32)
    cv2.fillConvexPoly(board, r.ipx(inner, sh), 1.0, cv2.LINE_AA, sh)
    # Whiteboard: faint ghosting of wiped ink (low frequency) and a fine grain.
    smudge = 1 - 0.035 * np.abs(value_noise(rng, (r.h, r.w), 9)) - 0.012 * value_noise(rng, (r.h, r.w), 40)
    smudge += rng.normal(0, 0.006, (r.h, r.w)).astype(np.float32)
    board_col = BOARD[None, None, :] * smudge[..., None]
    tex = tex * (1 - board[..., None]) + board_col * board[..., None]
    if opts.clutter:
        _draw_clutter(tex, r, opts, rng)
    mx = ((Xf - r.x0) * r.ppm).astype(np.float32)
    my = ((r.y1 - Yf) * r.ppm).astype(np.float32)
    refl = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    refl[~finite] = 0

    # Static light: a gradient across the table, one broad glare patch, vignetting.
    a = math.radians(opts.illumination_direction_deg)
    ext = max(opts.table_width, opts.table_height)
    light = 1 + opts.illumination_gradient * ((math.cos(a) * Xf + math.sin(a) * Yf) / ext)
    light += 0.04 * opts.illumination_gradient * value_noise(rng, (H, W), 3)
    gxy = (float(rng.uniform(-0.35, 0.35) * opts.table_width), float(rng.uniform(-0.35, 0.35) * opts.table_height))
    gs = 0.12 * ext
    light += opts.glare * np.exp(-((Xf - gxy[0]) ** 2 + (Yf - gxy[1]) ** 2) / (2 * gs * gs))
    pattern = None
    if opts.pattern != "none" and opts.pattern_contrast > 0:
        pat = 1 + opts.pattern_contrast * projected_pattern(opts.pattern, Xf, Yf, opts.pattern_scale, rng)
        if opts.blur > 0:
            pat = cv2.GaussianBlur(pat, (0, 0), opts.blur)
        pat = np.clip(np.rint(128 * pat), 0, 255).astype(np.uint8)
        pattern = cv2.merge([pat, pat, pat])
    K = raymap.model.K
    cx, cy = K[0, 2], K[1, 2]
    u = (np.arange(W, dtype=np.float32) - cx)[None, :]
    v = (np.arange(H, dtype=np.float32) - cy)[:, None]
    rn2 = (u * u + v * v) / np.float32(max(cx, W - cx) ** 2 + max(cy, H - cy) ** 2)
    vig = 1 - opts.vignetting * rn2 * (0.55 + 0.45 * rn2)
    gain = (light * vig * np.float32(255 * opts.board_brightness)).astype(np.float32)
    img = refl * gain[..., None]
    if opts.blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), opts.blur)
    return Background(np.clip(np.rint(img), 0, 255).astype(np.uint8), gain, gxy, pattern)
