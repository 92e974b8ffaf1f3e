"""Calibration targets as the overhead camera would see them.

Everything here is planar: a chessboard or ChArUco board held in some 3D pose,
ArUco markers lying on the table, a projector image falling on the table, the
spot of a pan-tilt lamp. Each camera pixel is cast as a ray through the exact
lens model (the inverse of :meth:`CameraModel.project`), met with the plane, and
the plane's texture sampled there. Rendering happens on a supersampled grid and
is box-filtered down, so edges are integrated over the pixel like a sensor does;
blur, vignetting, shot/read noise and JPEG come last.

The truth is whatever CameraModel / ProjectorMap / LampModel the renderer is
given, so a calibration can be compared with it exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from arena.models import CameraModel, LampModel, ProjectorMap


# --------------------------------------------------------------------------- textures

def chessboard_texture(cols: int, rows: int, square_px: int = 24, margin_squares: float = 0.75) -> tuple[np.ndarray, float]:
    """A printed chessboard with ``cols`` x ``rows`` inner corners, white margin.

    Returns the float32 image (0 black .. 1 white) and the texel offset of the
    first inner corner (the board origin) in texels from the top-left texel edge.
    """
    nx, ny = cols + 1, rows + 1
    m = int(round(margin_squares * square_px))
    img = np.ones((ny * square_px + 2 * m, nx * square_px + 2 * m), np.float32)
    jj, ii = np.mgrid[0:ny, 0:nx]
    for j, i in zip(jj.ravel(), ii.ravel()):
        if (i + j) % 2 == 0:
            img[m + j * square_px:m + (j + 1) * square_px, m + i * square_px:m + (i + 1) * square_px] = 0.0
    return img, float(m + square_px)


def charuco_texture(squares_x: int, squares_y: int, square_px: int, marker_ratio: float,
                    dictionary: str = "DICT_4X4_50", margin_px: int = 16,
                    legacy: bool = False) -> tuple[np.ndarray, float]:
    """A ChArUco board image as OpenCV draws it (``legacy``: the pre-4.6 layout);
    returns image and board-origin offset in texels."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    board = cv2.aruco.CharucoBoard((squares_x, squares_y), 1.0, marker_ratio, d)
    board.setLegacyPattern(bool(legacy))
    size = (squares_x * square_px + 2 * margin_px, squares_y * square_px + 2 * margin_px)
    img = board.generateImage(size, marginSize=margin_px, borderBits=1)
    return img.astype(np.float32) / 255.0, float(margin_px)


def aruco_texture(dictionary: str, marker_id: int, cells_px: int = 8, quiet_cells: int = 1) -> np.ndarray:
    """One ArUco marker with a white quiet zone of ``quiet_cells`` cells around it."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = d.markerSize + 2
    img = cv2.aruco.generateImageMarker(d, int(marker_id), cells * cells_px, borderBits=1)
    img = cv2.copyMakeBorder(img, quiet_cells * cells_px, quiet_cells * cells_px, quiet_cells * cells_px,
                             quiet_cells * cells_px, cv2.BORDER_CONSTANT, value=255)
    return img.astype(np.float32) / 255.0


def aruco_cells(dictionary: str) -> int:
    """Cells along a marker side, black border included."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)).markerSize + 2


# --------------------------------------------------------------------------- the renderer

def _texel_map(u0: float, v0: float, res: float, v_up: bool, rows: int) -> np.ndarray:
    """Plane metres (u, v) -> texel (col, row); texel centres at half-integers of ``res``."""
    if v_up:  # v grows up the texture (table y)
        return np.array([[1 / res, 0, -u0 / res - 0.5], [0, -1 / res, (v0 + rows * res) / res - 0.5], [0, 0, 1.0]])
    return np.array([[1 / res, 0, -u0 / res - 0.5], [0, 1 / res, -v0 / res - 0.5], [0, 0, 1.0]])


class PlaneRenderer:
    """Casts supersampled pixel rays of one camera onto planes.

    A plane is given by ``A``: plane (u, v, 1) -> camera-frame point, i.e. the
    columns r1, r2, t of the plane's pose in the camera frame.
    """

    def __init__(self, camera: CameraModel, supersample: int = 2):
        self.camera = camera
        self.ss = int(supersample)
        w, h = camera.width * self.ss, camera.height * self.ss
        ys, xs = np.mgrid[0:h, 0:w]
        # Sample centres inside each pixel; their box average lands on the
        # pixel centre, which OpenCV puts at integer coordinates.
        px = np.stack([(xs + 0.5) / self.ss - 0.5, (ys + 0.5) / self.ss - 0.5], -1).reshape(-1, 2)
        self.rays = camera.undistort(px).reshape(h, w, 2)  # normalised image coordinates
        self.shape = (h, w)

    def table_plane(self, z: float = 0.0) -> np.ndarray:
        R, t = self.camera.R, self.camera.tvec
        return np.column_stack([R[:, 0], R[:, 1], R[:, 2] * z + t])

    @staticmethod
    def pose_plane(rvec, tvec) -> np.ndarray:
        R = cv2.Rodrigues(np.asarray(rvec, float).reshape(3))[0]
        return np.column_stack([R[:, 0], R[:, 1], np.asarray(tvec, float).reshape(3)])

    def _roi(self, A, corners_uv):
        """Supersampled pixel box where a quad of the plane can appear (or None)."""
        c = np.column_stack([corners_uv, np.ones(len(corners_uv))]) @ A.T
        if np.any(c[:, 2] <= 1e-6):
            return (0, self.shape[0], 0, self.shape[1])
        px = self.camera.project_camera(c)
        # The lens bends straight edges: widen the box generously.
        pad = 0.08 * max(self.camera.width, self.camera.height)
        x0, y0 = (px.min(0) - pad + 0.5) * self.ss
        x1, y1 = (px.max(0) + pad + 0.5) * self.ss
        h, w = self.shape
        x0, x1 = int(np.clip(np.floor(x0), 0, w)), int(np.clip(np.ceil(x1), 0, w))
        y0, y1 = int(np.clip(np.floor(y0), 0, h)), int(np.clip(np.ceil(y1), 0, h))
        if x1 <= x0 or y1 <= y0:
            return None
        return (y0, y1, x0, x1)

    def plane_coords(self, A, roi=None):
        """Plane (u, v) under every supersampled pixel; NaN where the plane is behind the camera."""
        y0, y1, x0, x1 = roi or (0, self.shape[0], 0, self.shape[1])
        n = self.rays[y0:y1, x0:x1]
        Ai = np.linalg.inv(A)
        q = n[..., 0, None] * Ai[:, 0] + n[..., 1, None] * Ai[:, 1] + Ai[:, 2]
        # The camera-frame point is s * (n, 1) with s = 1 / q_w; behind means s < 0.
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = q[..., :2] / q[..., 2:3]
        uv[q[..., 2] <= 0] = np.nan
        return uv

    def draw(self, canvas: np.ndarray, A: np.ndarray, texture: np.ndarray, tex_from_plane: np.ndarray,
             corners_uv=None, opacity: float = 1.0) -> None:
        """Paint ``texture`` (float32, values 0..1) onto ``canvas`` where it covers the plane."""
        roi = self._roi(A, corners_uv) if corners_uv is not None else None
        if corners_uv is not None and roi is None:
            return
        roi = roi or (0, self.shape[0], 0, self.shape[1])
        uv = self.plane_coords(A, roi)
        G = tex_from_plane
        w = G[2, 0] * uv[..., 0] + G[2, 1] * uv[..., 1] + G[2, 2]
        mx = ((G[0, 0] * uv[..., 0] + G[0, 1] * uv[..., 1] + G[0, 2]) / w).astype(np.float32)
        my = ((G[1, 0] * uv[..., 0] + G[1, 1] * uv[..., 1] + G[1, 2]) / w).astype(np.float32)
        mx[~np.isfinite(mx)] = -1e6
        my[~np.isfinite(my)] = -1e6
        tex = np.dstack([texture.astype(np.float32), np.ones(texture.shape[:2], np.float32)])
        out = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
        a = out[..., 1] * opacity
        y0, y1, x0, x1 = roi
        region = canvas[y0:y1, x0:x1]
        region *= 1.0 - a
        region += out[..., 0] * opacity

    def downsample(self, canvas: np.ndarray) -> np.ndarray:
        h, w = self.camera.height, self.camera.width
        return canvas.reshape(h, self.ss, w, self.ss).mean(axis=(1, 3))


# --------------------------------------------------------------------------- the sensor

@dataclass(frozen=True)
class SensorModel:
    """What turns light into an 8-bit frame: optics blur, vignetting, noise, compression."""
    blur_px: float = 0.5
    vignetting: float = 0.15       # relative fall-off at the image corner
    read_noise: float = 0.008      # std, full scale 1
    shot_noise: float = 0.01       # std at full scale, grows with sqrt(signal)
    jpeg_quality: int | None = None

    def finish(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        img = img.astype(np.float32)
        if self.blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_px)
        h, w = img.shape
        if self.vignetting:
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
            img *= 1.0 - self.vignetting * r2
        noise = rng.standard_normal(img.shape).astype(np.float32)
        img = img + noise * np.sqrt(self.read_noise ** 2 + self.shot_noise ** 2 * np.clip(img, 0, None))
        out = np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)
        if self.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(self.jpeg_quality)])
            out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        return out


# --------------------------------------------------------------------------- board views

def board_pose_grid(camera: CameraModel, board_w: float, board_h: float, n: int, rng: np.random.Generator,
                    *, max_tilt_deg: float = 40.0, depth_range=(0.5, 1.0), margin_px: float = 4.0,
                    inset: float = 0.0, attempts: int = 4000) -> list[tuple[np.ndarray, np.ndarray]]:
    """Poses (rvec, tvec) of a board in the camera frame that keep it whole in view.

    ``depth_range`` is a fraction of the camera's height above the table (the
    distance of its centre), so boards are held between camera and table. The
    views spread over the image: each new one aims at the least-covered cell.
    Only the board less ``inset`` metres on each side (its white margin) has to
    be in view, so corners come close to the image rim.
    """
    height = float(np.linalg.norm(camera.center[2])) or 1.0
    corners = np.array([[0, 0, 0], [board_w, 0, 0], [board_w, board_h, 0], [0, board_h, 0]], float)
    corners -= [board_w / 2, board_h / 2, 0]
    must_see = corners * [(board_w - 2 * inset) / board_w, (board_h - 2 * inset) / board_h, 0]
    poses = []
    gx, gy = 4, 4
    hits = np.zeros((gy, gx))
    for _ in range(attempts):
        if len(poses) >= n:
            break
        cy, cx = np.unravel_index(np.argmin(hits + rng.random(hits.shape) * 0.1), hits.shape)
        target = np.array([(cx + rng.random()) / gx * camera.width, (cy + rng.random()) / gy * camera.height])
        # Boards aimed at the image rim are held further away so that they fit:
        # the lens is least known there.
        rim = max(abs(cx + 0.5 - gx / 2) / (gx / 2), abs(cy + 0.5 - gy / 2) / (gy / 2))
        lo, hi = depth_range
        z = rng.uniform(lo + (hi - lo) * 0.5 * rim, hi) * height
        nrm = camera.undistort(target).reshape(2)
        t = np.array([nrm[0] * z, nrm[1] * z, z])
        tilt = np.radians(rng.uniform(10.0, max_tilt_deg))
        axis_ang = rng.uniform(0, 2 * np.pi)
        spin = rng.uniform(-np.pi, np.pi)
        Rspin = cv2.Rodrigues(np.array([0, 0, spin]))[0]
        Rtilt = cv2.Rodrigues(tilt * np.array([np.cos(axis_ang), np.sin(axis_ang), 0.0]))[0]
        R = Rtilt @ Rspin
        pts = must_see @ R.T + t
        if np.any((corners @ R.T + t)[:, 2] < 0.05 * height):
            continue
        px = camera.project_camera(pts)
        if (px.min() < margin_px or np.any(px[:, 0] > camera.width - 1 - margin_px)
                or np.any(px[:, 1] > camera.height - 1 - margin_px)):
            continue
        # Corner order must survive the projection (no fold-over at wide angles).
        area = 0.5 * np.sum(px[:, 0] * np.roll(px[:, 1], -1) - np.roll(px[:, 0], -1) * px[:, 1])
        if abs(area) < 0.02 * camera.width * camera.height:
            continue
        # Shift the origin to the board's first corner: object points start at (0, 0).
        rvec = cv2.Rodrigues(R)[0].ravel()
        tvec = t - R @ np.array([board_w / 2, board_h / 2, 0.0])
        poses.append((rvec, tvec))
        hits[cy, cx] += 1
    return poses


def render_board(camera: CameraModel, texture: np.ndarray, origin_texel: float, texel_m: float,
                 rvec, tvec, rng: np.random.Generator, *, sensor: SensorModel = SensorModel(),
                 renderer: PlaneRenderer | None = None, background: float = 0.45, photo: bool = False) -> np.ndarray:
    """One view of a board whose origin (first inner corner) sits at pose (rvec, tvec) in the camera frame.

    Board plane coordinates are metres along texture columns (u) and rows (v),
    exactly as OpenCV's object points (i * square, j * square, 0).
    ``photo`` adds what a photograph of a paper print has: uneven light over
    the sheet, paper that is not quite white, ink that is not quite black.
    """
    r = renderer or PlaneRenderer(camera)
    canvas = np.empty(r.shape, np.float32)
    # Table below, a soft light gradient across it.
    A_table = r.table_plane(0.0)
    uv = r.plane_coords(A_table)
    canvas[:] = background * (1.0 + 0.15 * np.tanh(np.nan_to_num(uv[..., 0])))
    tex = texture
    if photo:
        hh, ww = texture.shape
        yy, xx = np.mgrid[0:hh, 0:ww].astype(np.float32)
        light = 0.85 + 0.15 * np.cos(xx / ww * 2.1 + 0.4) * np.cos(yy / hh * 1.7 - 0.3)
        tex = (0.08 + 0.82 * texture) * light
    A = r.pose_plane(rvec, tvec)
    G = np.array([[1 / texel_m, 0, origin_texel - 0.5], [0, 1 / texel_m, origin_texel - 0.5], [0, 0, 1.0]])
    h, w = texture.shape
    o = origin_texel * texel_m
    corners = np.array([[-o, -o], [w * texel_m - o, -o], [w * texel_m - o, h * texel_m - o], [-o, h * texel_m - o]])
    r.draw(canvas, A, tex, G, corners)
    return sensor.finish(r.downsample(canvas), rng)


# --------------------------------------------------------------------------- the table

@dataclass(frozen=True)
class TableMarker:
    id: int
    x: float
    y: float
    yaw: float = 0.0  # radians; 0 = marker top edge towards table +y


def table_canvas(renderer: PlaneRenderer, table_w: float, table_h: float, *, albedo: float = 0.55,
                 surround: float = 0.2) -> np.ndarray:
    """The bare table (supersampled, linear light), darker surround off its edges."""
    uv = renderer.plane_coords(renderer.table_plane(0.0))
    on = (np.abs(uv[..., 0]) <= table_w / 2) & (np.abs(uv[..., 1]) <= table_h / 2)
    return np.where(on, albedo, surround).astype(np.float32)


def draw_table_markers(renderer: PlaneRenderer, canvas: np.ndarray, markers, size: float,
                       dictionary: str = "DICT_4X4_50", z: float = 0.0, cells_px: int = 6,
                       ink: float = 0.0, paper: float = 1.0) -> None:
    """Paint ArUco markers (black border side ``size`` metres) lying on the plane at height z."""
    cells = aruco_cells(dictionary)
    cell_m = size / cells
    A = renderer.table_plane(z)
    for m in markers:
        tex = ink + (paper - ink) * aruco_texture(dictionary, m.id, cells_px=cells_px, quiet_cells=1)
        side = (cells + 2) * cell_m
        res = cell_m / cells_px
        # Marker frame (a, b) with b the marker's "up"; table = c + Rot(yaw) (a, b).
        c, s = np.cos(m.yaw), np.sin(m.yaw)
        # texel <- marker-local metres (a right, b up) <- table metres.
        T_local = _texel_map(-side / 2, -side / 2, res, v_up=True, rows=tex.shape[0])
        local_from_table = np.array([[c, s, -(c * m.x + s * m.y)], [-s, c, s * m.x - c * m.y], [0, 0, 1.0]])
        G = T_local @ local_from_table
        corners = np.array([[-side, -side], [side, -side], [side, side], [-side, side]]) / 2
        corners = corners @ np.array([[c, s], [-s, c]]) + [m.x, m.y]
        renderer.draw(canvas, A, tex, G, corners)


def draw_projection(renderer: PlaneRenderer, canvas: np.ndarray, projector: ProjectorMap, image: np.ndarray,
                    *, gain: float = 0.9, albedo: float = 0.55) -> None:
    """Add the light of a projector image (float 0..1, H x W) falling on the table."""
    uv = renderer.plane_coords(renderer.table_plane(0.0))
    G = projector.H
    w = G[2, 0] * uv[..., 0] + G[2, 1] * uv[..., 1] + G[2, 2]
    mx = ((G[0, 0] * uv[..., 0] + G[0, 1] * uv[..., 1] + G[0, 2]) / w).astype(np.float32)
    my = ((G[1, 0] * uv[..., 0] + G[1, 1] * uv[..., 1] + G[1, 2]) / w).astype(np.float32)
    mx[~np.isfinite(mx)] = -1e6
    my[~np.isfinite(my)] = -1e6
    light = cv2.remap(image.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    canvas += albedo * gain * light


def lamp_irradiance(uv: np.ndarray, lamp: LampModel, pan_deg: float, tilt_deg: float, beam_sigma_deg: float) -> np.ndarray:
    """Relative irradiance of a Gaussian beam on the table points ``uv`` (..., 2):
    angular profile about the beam axis, times cos(incidence) / r^2 (normalised to 1 m)."""
    d = lamp.beam(pan_deg, tilt_deg).reshape(3)
    v = np.concatenate([uv - lamp.position[:2], np.full(uv.shape[:-1] + (1,), -lamp.position[2])], -1)
    r = np.linalg.norm(v, axis=-1)
    cosang = np.clip((v @ d) / r, -1.0, 1.0)
    ang = np.degrees(np.arccos(cosang))
    incidence = lamp.position[2] / r
    return np.exp(-0.5 * (ang / beam_sigma_deg) ** 2) * incidence / (r * r) * lamp.position[2] ** 2


# --------------------------------------------------------------------------- the rig

@dataclass
class CalibrationTwin:
    """A table with a camera, a projector and a pan-tilt lamp of known geometry.

    It behaves like the hardware a calibration drives: ``show(image)`` puts an
    image on the projector (headless image mode), ``set_lamp(pan, tilt, on)``
    moves the lamp, ``grab()`` returns the camera frame of what is on the table
    now. Markers may be laid on the table with ``lay_markers``.
    """
    camera: CameraModel
    table_w: float
    table_h: float
    projector: ProjectorMap | None = None
    lamp: LampModel | None = None
    sensor: SensorModel = field(default_factory=SensorModel)
    supersample: int = 2
    seed: int = 0
    beam_sigma_deg: float = 1.2
    lamp_gain: float = 0.8
    projector_gain: float = 0.9
    room_light: float = 0.5    # light on the table with projector and lamp dark
    lamp_works: bool = True    # False: the lamp never lights up (a failed fixture)

    def __post_init__(self):
        self.renderer = PlaneRenderer(self.camera, self.supersample)
        self.rng = np.random.default_rng(self.seed)
        self._projector_image = None
        self._lamp = None
        self._markers: tuple = ()
        self._marker_size = 0.0
        self._marker_dict = "DICT_4X4_50"
        self._marker_z = 0.0
        self._uv = self.renderer.plane_coords(self.renderer.table_plane(0.0))

    # -- hardware-like calls
    def show(self, image: np.ndarray | None) -> None:
        """Projector frame (uint8 or float 0..1, grey), or None for black."""
        if image is None:
            self._projector_image = None
            return
        img = np.asarray(image)
        if img.ndim == 3:
            img = img.mean(axis=2)
        if self.projector is not None and img.shape != (self.projector.height, self.projector.width):
            raise ValueError(f"projector image must be {self.projector.height}x{self.projector.width}, got {img.shape}")
        self._projector_image = img.astype(np.float32) / (255.0 if img.dtype == np.uint8 else 1.0)

    def set_lamp(self, pan_deg: float, tilt_deg: float, on: bool = True) -> None:
        self._lamp = (float(pan_deg), float(tilt_deg)) if on else None

    def lay_markers(self, markers, size: float, dictionary: str = "DICT_4X4_50", z: float = 0.0) -> None:
        self._markers, self._marker_size, self._marker_dict, self._marker_z = tuple(markers), size, dictionary, z

    def grab(self) -> np.ndarray:
        r = self.renderer
        on = (np.abs(self._uv[..., 0]) <= self.table_w / 2) & (np.abs(self._uv[..., 1]) <= self.table_h / 2)
        albedo = np.where(on, 0.6, 0.25).astype(np.float32)
        if self._markers:
            # Printed markers change what the table reflects, not the light on it.
            draw_table_markers(r, albedo, self._markers, self._marker_size, self._marker_dict, self._marker_z,
                               ink=0.05, paper=0.9)
        light = np.full(r.shape, self.room_light, np.float32)
        if self._projector_image is not None and self.projector is not None:
            draw_projection(r, light, self.projector, self._projector_image, gain=self.projector_gain, albedo=1.0)
        if self._lamp is not None and self.lamp is not None and self.lamp_works:
            e = lamp_irradiance(np.nan_to_num(self._uv), self.lamp, *self._lamp, self.beam_sigma_deg)
            light += self.lamp_gain * e.astype(np.float32)
        return self.sensor.finish(r.downsample(np.clip(albedo * light, 0, 1.5)), self.rng)

    # -- boards held up in front of the camera
    def board_views(self, texture: np.ndarray, origin_texel: float, texel_m: float, n: int,
                    *, photo: bool = False, max_tilt_deg: float = 40.0):
        """``n`` views of a board; returns (images, poses) with poses (rvec, tvec) in the camera frame."""
        h, w = texture.shape
        poses = board_pose_grid(self.camera, w * texel_m, h * texel_m, n, self.rng, max_tilt_deg=max_tilt_deg,
                                inset=0.6 * origin_texel * texel_m)
        images, out = [], []
        for rvec, tvec in poses:
            # board_pose_grid places the texture's corner; move to the board origin.
            R = cv2.Rodrigues(rvec)[0]
            t0 = tvec + R @ np.array([origin_texel * texel_m, origin_texel * texel_m, 0.0])
            images.append(render_board(self.camera, texture, origin_texel, texel_m, rvec, t0, self.rng,
                                       sensor=self.sensor, renderer=self.renderer, photo=photo))
            out.append((rvec, t0))
        return images, out
