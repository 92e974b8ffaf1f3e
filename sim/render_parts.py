"""Object parts: their outlines, printed ArUco markers, and drawing them.

Part frame and shapes: arena.shapes (origin at the centre of the part's
bounding box). A marker (cv2.aruco DICT_4X4_50, id = PartConfig.marker) is
printed on a white label with a one-cell quiet zone, its "up" along the part's
+y, centred on the thickest solid spot of the part.

A part is drawn as its footprint at z = 0 in a darker side colour (the side
walls a camera sees away from the image centre) under its top face at
``part_height``, both warped through the camera's ray map, so distortion and
parallax are exact.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from arena.config import PartConfig
from arena.shapes import marker_layout
from arena.shapes import part_pieces as part_polygons

from .render_geometry import RayMap

ARUCO_DICT = cv2.aruco.DICT_4X4_50
INK = 0.06
PAPER = 0.96
MATERIALS = (np.array([0.45, 0.62, 0.78]),   # plywood (BGR)
             np.array([0.70, 0.45, 0.25]),   # blue acrylic
             np.array([0.30, 0.60, 0.35]),   # green foam
             np.array([0.25, 0.40, 0.80]))   # orange acrylic


def marker_corners(part: PartConfig, pose, marker_size: float = 0.0) -> np.ndarray:
    """Marker corners (4, 2) in the table frame, in cv2.aruco order (TL, TR, BR, BL as seen from above)."""
    c, s = marker_layout(part, marker_size)
    loc = c + 0.5 * s * np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]], float)
    x, y, th = pose
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    return loc @ R.T + np.array([x, y])


@dataclass
class PartTexture:
    top: np.ndarray    # (h, w, 4) uint8: 255 x premultiplied reflectance BGR, 255 x alpha
    ppm: float         # texture pixels per metre
    width: float
    height: float
    alpha: np.ndarray | None = None  # (h, w) uint8, contiguous copy of top[..., 3]

    def __post_init__(self):
        if self.alpha is None:
            self.alpha = np.ascontiguousarray(self.top[..., 3])


def part_texture(part: PartConfig, ppm: float, marked: bool, marker_size: float = 0.0,
                 blur_texels: float = 0.0) -> PartTexture:
    """The top face of a part; ``blur_texels`` pre-blurs it (the camera's optical blur
    carried into texture space, so that warping it needs no blur afterwards)."""
    W = int(math.ceil(part.width * ppm)) + 2
    H = int(math.ceil(part.height * ppm)) + 2
    sh = 4
    sc = 1 << sh

    def tpx(pts):
        pts = np.asarray(pts, float)
        col = (pts[:, 0] + part.width / 2) * ppm + 0.5
        row = (part.height / 2 - pts[:, 1]) * ppm + 0.5
        return np.round(np.stack([col, row], 1) * sc).astype(np.int32)

    alpha = np.zeros((H, W), np.float32)
    for poly in part_polygons(part):
        cv2.fillConvexPoly(alpha, tpx(poly), 1.0, cv2.LINE_AA, sh)
    mat = MATERIALS[part.id % len(MATERIALS)]
    col = np.empty((H, W, 3), np.float32)
    col[:] = mat
    # Edges a little darker (chamfer), the face slightly uneven.
    edge = cv2.GaussianBlur(alpha, (0, 0), max(0.6, 0.0012 * ppm))
    col *= (0.8 + 0.2 * np.clip(edge * 2 - 1, 0, 1))[..., None]
    rng = np.random.default_rng(part.id + 7)
    col *= (1 + rng.normal(0, 0.015, (H, W)).astype(np.float32))[..., None]
    if marked and part.marker is not None:
        c, s = marker_layout(part, marker_size)
        bits = 6  # 4x4 data + a one-cell black border on each side
        label = s * (bits + 2) / bits
        dictionary = cv2.aruco.getPredefinedDictionary(ARUCO_DICT)
        cells = cv2.aruco.generateImageMarker(dictionary, int(part.marker), bits, borderBits=1) > 127
        lab = np.ones((bits + 2, bits + 2), np.float32)
        lab[1:-1, 1:-1] = cells
        refl = INK + (PAPER - INK) * lab
        # Label reflectance averaged over 4 x 4 samples per texel: crisp, antialiased edges.
        n = 4
        sub = (np.arange(n) + 0.5) / n - 0.5
        cc = (np.arange(W)[:, None] + sub[None, :]).ravel()
        rr = (np.arange(H)[:, None] + sub[None, :]).ravel()
        px = (cc - 0.5) / ppm - part.width / 2
        py = part.height / 2 - (rr - 0.5) / ppm
        gx = (px - (c[0] - label / 2)) / label * (bits + 2)   # label cell units, x right
        gy = ((c[1] + label / 2) - py) / label * (bits + 2)   # rows down from the label top
        inx = (gx >= 0) & (gx < bits + 2)
        iny = (gy >= 0) & (gy < bits + 2)
        ix = np.clip(gx.astype(int), 0, bits + 1)
        iy = np.clip(gy.astype(int), 0, bits + 1)
        vals = refl[iy[:, None], ix[None, :]] * (iny[:, None] & inx[None, :])
        ins = (iny[:, None] & inx[None, :]).astype(np.float32)
        vals = vals.reshape(H, n, W, n).mean(axis=(1, 3))
        ins = ins.reshape(H, n, W, n).mean(axis=(1, 3))
        col = col * (1 - ins[..., None]) + vals[..., None]
    top = np.concatenate([col * alpha[..., None], alpha[..., None]], -1).astype(np.float32)
    if blur_texels > 0.05:
        top = cv2.GaussianBlur(top, (0, 0), blur_texels)
    top = np.clip(np.rint(top * 255), 0, 255).astype(np.uint8)
    return PartTexture(top, ppm, part.width, part.height)


def part_bbox(raymap: RayMap, part: PartConfig, pose, heights, shift=(0.0, 0.0), pad=4) -> tuple[int, int, int, int] | None:
    """Image rectangle (x0, y0, x1, y1) covering the part at the given heights."""
    pts = []
    x, y, th = pose
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    for poly in part_polygons(part):
        # Edges sampled densely: lens distortion bends them.
        t = np.linspace(0, 1, 6)[:, None]
        e = np.concatenate([poly[i] * (1 - t) + poly[(i + 1) % 4] * t for i in range(4)])
        pts.append(e @ R.T + np.array([x, y]))
    pts = np.concatenate(pts)
    px = []
    for z in heights:
        px.append(raymap.project_outline(pts, z))
    px.append(raymap.project_outline(pts + np.asarray(shift), 0.0))
    px = np.concatenate(px)
    x0 = int(math.floor(px[:, 0].min())) - pad
    y0 = int(math.floor(px[:, 1].min())) - pad
    x1 = int(math.ceil(px[:, 0].max())) + pad + 1
    y1 = int(math.ceil(px[:, 1].max())) + pad + 1
    x0, y0 = max(0, x0), max(0, y0)
    x1, y1 = min(raymap.width, x1), min(raymap.height, y1)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def table_to_texture(tex: PartTexture, pose, shift=(0.0, 0.0)) -> np.ndarray:
    """2x3 affine: table xy -> texture pixel (col, row) of the part at ``pose`` (moved by ``shift``)."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    px, py = x + shift[0], y + shift[1]
    # u = c (X - px) + s (Y - py), v = -s (X - px) + c (Y - py); col = ppm (u + w/2) + 0.5, row = ppm (h/2 - v) + 0.5
    k = tex.ppm
    return np.array([[k * c, k * s, -k * (c * px + s * py) + k * tex.width / 2 + 0.5],
                     [k * s, -k * c, k * (-s * px + c * py) + k * tex.height / 2 + 0.5]])


def sample_texture(raymap: RayMap, tex: PartTexture, pose, z: float, box, alpha_only: bool = False,
                   shift=(0.0, 0.0), step: int = 1) -> np.ndarray:
    """The part texture as the camera sees it on the plane at height z, over ``box``.

    With ``step`` > 1 only the centres of step x step pixel tiles are sampled
    (for soft things such as shadows), at pixels ``x0 + step j + (step - 1) / 2``.
    """
    x0, y0, x1, y1 = box
    A = raymap.plane_affine(z, table_to_texture(tex, pose, shift))
    if step > 1:
        # Tiles from the one holding (x0, y0); the caller upsamples and crops by the offset.
        j0, i0 = x0 // step, y0 // step
        sub = raymap.block_slopes2(step)[i0:-(-y1 // step), j0:-(-x1 // step)]
        maps = cv2.transform(np.ascontiguousarray(sub), A)
        return cv2.remap(tex.alpha if alpha_only else tex.top, maps, None, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    maps = cv2.transform(raymap.full2()[y0:y1, x0:x1], A)
    return cv2.remap(tex.alpha if alpha_only else tex.top, maps, None, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)
