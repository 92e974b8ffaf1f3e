"""The twin's overhead camera: renders a :class:`~sim.scene.Scene` as a real
overhead camera would see it, with the ground truth of the frame.

Per frame: copy the precomputed background (board, room light, vignetting,
clutter), draw the parts (shadow, sides, top face with its ArUco marker) by
warping their textures through the camera's ray map -- a part that has not
moved since the last frame is not warped again, and the background with the
parts that stay put is kept for the next frames -- paste the robots' soft
shadows, bodies (LED housings included) and coin cells as pre-rendered sprites
for all robots at once, brighten what the light spot falls on, multiply in a
projected pattern when there is one, add the LEDs' own glow, then sensor noise
from a precomputed bank and, when asked, a JPEG round trip.
Robot tops are drawn where the camera sees them, at ``robot_height`` above
the table, and shadows lie on the table plane.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from arena.camera_config import camera_model_from_config
from arena.config import ArenaConfig, PartConfig
from arena.models import CameraModel

from . import render_robots as rr
from .render_background import Background, build_background
from .render_effects import NoiseBank, jpeg_roundtrip, line_kernel
from .render_geometry import RayMap, warp_plane
from .render_light import apply_light
from .render_options import RenderOptions
from .render_parts import MATERIALS, marker_corners, part_bbox, part_texture, sample_texture
from .scene import Scene
from .truth import FrameTruth


class _RobotSprites:
    def __init__(self, model: CameraModel, opts: RenderOptions, radius: float):
        self.levels = self._scale_levels(model, opts, radius)
        blur = opts.blur
        self.body = rr.build_robot_sprites(self.levels, radius, opts.headings, opts.subpixel, blur)
        self.battery = rr.build_battery_sprites(self.levels, radius, opts.headings, opts.subpixel, blur)
        self.shadow = rr.build_shadow_sprites(self.levels, radius, opts.shadow_softness, opts.shadow_strength,
                                              opts.subpixel, blur)
        self.led, self.glow = rr.build_led_sprites(float(np.median(self.levels)), opts.subpixel, blur)
        self.log_levels = np.log(self.levels)

    @staticmethod
    def _scale_levels(model, opts, radius) -> np.ndarray:
        """Apparent robot scales (px per m at robot height) over the table; a
        few levels when the lens or a tilted camera makes them vary."""
        gx, gy = np.meshgrid(np.linspace(-0.5, 0.5, 9) * opts.table_width, np.linspace(-0.5, 0.5, 7) * opts.table_height)
        s = _local_scale(model, np.stack([gx.ravel(), gy.ravel()], 1), opts.robot_height)
        px = model.project(np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, opts.robot_height)])
        inside = (px[:, 0] >= 0) & (px[:, 0] < model.width) & (px[:, 1] >= 0) & (px[:, 1] < model.height)
        s = s[inside & np.isfinite(s)] if np.any(inside) else s[np.isfinite(s)]
        lo, hi = float(s.min()), float(s.max())
        if hi / lo < 1.015:
            return np.array([float(np.median(s))])
        n = min(8, int(math.ceil(math.log(hi / lo) / math.log(1.02))) + 1)
        return np.geomspace(lo, hi, n)

    def scale_index(self, scales: np.ndarray) -> np.ndarray:
        if len(self.levels) == 1:
            return np.zeros(len(scales), np.int64)
        return np.abs(np.log(scales)[:, None] - self.log_levels[None, :]).argmin(1)


def _local_scale(model: CameraModel, xy: np.ndarray, z: float, d: float = 0.004) -> np.ndarray:
    n = len(xy)
    p = np.concatenate([np.c_[xy, np.full(n, z)], np.c_[xy + [d, 0], np.full(n, z)], np.c_[xy + [0, d], np.full(n, z)]])
    q = model.project(p)
    c, ex, ey = q[:n], q[n:2 * n], q[2 * n:]
    return 0.5 * (np.linalg.norm(ex - c, axis=1) + np.linalg.norm(ey - c, axis=1)) / d


def _upsample(a: np.ndarray, q: int, offset: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """Back to full resolution from samples at tile centres q j + (q - 1) / 2 (where
    cv2.resize by exactly q puts them), cropped from ``offset`` to ``size``."""
    up = cv2.resize(a, (a.shape[1] * q, a.shape[0] * q), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(up[offset[1]:offset[1] + size[1], offset[0]:offset[0] + size[0]])


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _apply_part(img: np.ndarray, layer) -> None:
    """Composite one part's planes (see :meth:`SyntheticCamera._part_planes`) into ``img`` in place."""
    (x0, y0, x1, y1), shade3, keep3, lit = layer
    roi = img[y0:y1, x0:x1]
    if shade3 is not None:
        cv2.multiply(roi, shade3, dst=roi, scale=1.0 / 255)
    cv2.multiply(roi, keep3, dst=roi, scale=1.0 / 255)
    cv2.add(roi, lit, dst=roi)


class SyntheticCamera:
    """An overhead camera of the twin.

    ``SyntheticCamera(model, options=None, seed=0)``; ``render(scene)`` returns
    ``(image, truth)``: image (H, W, 3) uint8 BGR, truth a FrameTruth. The same
    seed and the same sequence of scenes give the same frames.
    """

    def __init__(self, model: CameraModel, options: RenderOptions | None = None, seed: int = 0):
        self.options = opts = options or RenderOptions()
        if not opts.distortion:
            model = model.ideal()
        self.model = model
        self.seed = int(seed)
        self.width, self.height = int(model.width), int(model.height)
        self.raymap = RayMap(model)
        self.background: Background = build_background(self.raymap, opts, np.random.default_rng([self.seed, 0]))
        self._noise = (NoiseBank(self.height, self.width, opts.noise_sigma, np.random.default_rng([self.seed, 2]))
                       if opts.noise_sigma > 0 else None)
        self._rng = np.random.default_rng([self.seed, 1])
        self.looks = rr.RobotLooks(self.seed, opts.robot_variation, opts.led_mix, opts.led_off)
        self._sprites: dict[float, _RobotSprites] = {}
        self._textures: dict[tuple, object] = {}
        self._sides: dict[int, np.ndarray] = {}
        self._glows: dict[tuple, np.ndarray] = {}
        self._tex_ppm = 2.0 / model.metres_per_pixel(z=opts.part_height)
        # Parts that stay put: their planes (by part index) and the background with them drawn.
        self._part_layers: dict[int, tuple] = {}
        self._base: tuple | None = None
        self._base_wanted: tuple | None = None
        self._frame = 0

    @classmethod
    def from_config(cls, cfg: ArenaConfig, seed: int = 0) -> "SyntheticCamera":
        return cls(camera_model_from_config(cfg), RenderOptions.from_config(cfg), seed)

    # -- planar textures (chessboards, marker boards) -------------------------------------------

    def render_plane(self, texture: np.ndarray, texture_to_table, z: float = 0.0, *, background=None,
                     supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """A planar texture at height z as this camera sees it; see :func:`sim.render_geometry.warp_plane`."""
        return warp_plane(self.raymap, texture, texture_to_table, z, background=background, supersample=supersample)

    # -- frames -------------------------------------------------------------------------------

    def render(self, scene: Scene) -> tuple[np.ndarray, FrameTruth]:
        opts = self.options
        truth = self._truth(scene)
        img = self._draw_parts(scene) if len(scene.parts) else self.background.image.copy()
        n = len(scene.robot_ids)
        if n:
            sprites = self._robot_sprites(float(scene.robot_radius))
            leds = self._draw_robots(img, scene, truth, sprites)
        if scene.light_intensity > 0:
            apply_light(img, self.raymap, np.asarray(scene.light_xy, float), float(scene.light_radius),
                        float(scene.light_intensity), scene.light_profile, opts.light_gain)
        if self.background.pattern is not None:
            cv2.multiply(img, self.background.pattern, dst=img, scale=1.0 / 128)
        if n and opts.led_brightness > 0:
            self._draw_led_glow(img, scene, sprites, *leds)
        if self._noise is not None:
            self._noise.apply(img, self._rng)
        if opts.jpeg_quality > 0:
            img = jpeg_roundtrip(img, opts.jpeg_quality)
        self._frame += 1
        return img, truth

    def _robot_sprites(self, radius: float) -> _RobotSprites:
        s = self._sprites.get(radius)
        if s is None:
            s = self._sprites[radius] = _RobotSprites(self.model, self.options, radius)
        return s

    def _truth(self, scene: Scene) -> FrameTruth:
        opts = self.options
        m = self.model
        n = len(scene.robot_ids)
        xy = np.asarray(scene.robot_xy, float).reshape(n, 2)
        th = np.asarray(scene.robot_heading, float).reshape(n)
        h = opts.robot_height
        fwd = np.c_[np.cos(th), np.sin(th)]
        if n:
            q = m.project(np.concatenate([np.c_[xy, np.zeros(n)], np.c_[xy, np.full(n, h)],
                                          np.c_[xy + rr.LED_OFFSET * fwd, np.full(n, h)]]))
            px0, top, led_px = q[:n], q[n:2 * n], q[2 * n:]
            rad_px = scene.robot_radius * _local_scale(m, xy, h)
        else:
            px0 = top = led_px = np.zeros((0, 2))
            rad_px = np.zeros(0)
        vis = (top[:, 0] >= -0.5) & (top[:, 0] < self.width - 0.5) & (top[:, 1] >= -0.5) & (top[:, 1] < self.height - 0.5)
        P = len(scene.parts)
        poses = np.asarray(scene.part_poses, float).reshape(P, 3)
        hp = opts.part_height
        part_px = m.project(np.c_[poses[:, :2], np.full(P, hp)]) if P else np.zeros((0, 2))
        mids = np.full(P, -1, np.int64)
        ct = np.full((P, 4, 3), np.nan)
        cp = np.full((P, 4, 2), np.nan)
        for i, part in enumerate(scene.parts):
            if opts.marked_parts and part.marker is not None:
                mids[i] = part.marker
                c = marker_corners(part, poses[i], opts.marker_size)
                ct[i] = np.c_[c, np.full(4, hp)]
                cp[i] = m.project(ct[i])
        lxy = np.asarray(scene.light_xy, float).reshape(2)
        lq = m.project(np.array([[lxy[0], lxy[1], 0.0], [lxy[0] + max(scene.light_radius, 1e-6), lxy[1], 0.0]]))
        led = np.asarray(scene.robot_led, float).reshape(n, 3) if n else np.zeros((0, 3))
        if n:
            # The colour each LED shows (robots differ), not only the one asked for.
            led = np.clip(self.looks.led(np.asarray(scene.robot_ids).reshape(n), np.clip(np.nan_to_num(led), 0, 1)),
                          0, 1)
        return FrameTruth(
            time=float(scene.time), frame=self._frame, camera=m,
            robot_ids=np.asarray(scene.robot_ids, np.int64).reshape(n), robot_xy=xy, robot_heading=th,
            robot_px=px0, robot_top_px=top, robot_led_px=led_px,
            robot_led=led, robot_visible=vis, robot_radius=float(scene.robot_radius), robot_radius_px=rad_px,
            robot_height=h, part_ids=np.array([p.id for p in scene.parts], np.int64), part_poses=poses,
            part_px=part_px, part_marker_ids=mids, marker_corners_table=ct, marker_corners_px=cp, part_height=hp,
            light_xy=lxy, light_px=lq[0], light_radius=float(scene.light_radius),
            light_radius_px=float(np.linalg.norm(lq[1] - lq[0])) if scene.light_radius > 0 else 0.0,
            light_intensity=float(scene.light_intensity), light_profile=str(scene.light_profile),
        )

    # -- robots -----------------------------------------------------------------------------------

    def _draw_robots(self, img, scene: Scene, truth: FrameTruth, sp: _RobotSprites):
        opts = self.options
        m = self.model
        n = len(truth.robot_ids)
        xy = truth.robot_xy
        top = truth.robot_top_px
        ok = np.all(np.isfinite(top), axis=1) & np.all(np.isfinite(xy), axis=1)
        iu = np.clip(np.rint(np.nan_to_num(top[:, 0])), 0, self.width - 1).astype(np.int64)
        iv = np.clip(np.rint(np.nan_to_num(top[:, 1])), 0, self.height - 1).astype(np.int64)
        g = self.background.gain[iv, iu].astype(float)
        si = sp.scale_index(np.maximum(truth.robot_radius_px / max(scene.robot_radius, 1e-9), 1e-6))
        # The sprites overlap only their footprint boxes: skip robots whose box lies off the image.
        margin = max(sp.body.size, sp.shadow.size)
        near = ok & (top[:, 0] > -margin) & (top[:, 0] < self.width + margin) & \
            (top[:, 1] > -margin) & (top[:, 1] < self.height + margin)
        # Shadows first, all of them: the PCB disc, high above the table, thrown along the shadow direction.
        if opts.shadows and opts.shadow_strength > 0:
            off = opts.shadow_length * opts.robot_height * rr.PCB_TOP_HEIGHT_FRACTION * np.array(opts.shadow_dir)
            spx = m.project(np.c_[xy + off, np.zeros(n)])
            tx, ty, sx, sy = rr.placement(spx, sp.shadow)
            mul = sp.shadow.mul
            draw = np.flatnonzero(near & np.all(np.isfinite(spx), axis=1))
            for i, x, y, a, b, c in zip(draw.tolist(), tx[draw].tolist(), ty[draw].tolist(), si[draw].tolist(),
                                        sy[draw].tolist(), sx[draw].tolist()):
                rr.paste(img, x, y, mul[a, 0, b, c], None)
        # Bodies at their projected top, oriented by the image direction of the heading.
        d = truth.robot_led_px - top
        phi = np.arctan2(d[:, 1], d[:, 0])
        head = np.rint(np.nan_to_num(phi) / (2 * np.pi) * opts.headings).astype(np.int64) % opts.headings
        tx, ty, sx, sy = rr.placement(top, sp.body)
        streaks = np.zeros((n, 2))
        if opts.motion_blur and opts.exposure > 0 and len(scene.robot_velocity):
            v = np.nan_to_num(np.asarray(scene.robot_velocity, float).reshape(n, 2))
            if np.any(v):
                ahead = m.project(np.c_[xy + v * opts.exposure, np.full(n, opts.robot_height)])
                streaks = np.nan_to_num(ahead - top)
        moving = (np.hypot(streaks[:, 0], streaks[:, 1]) >= 1.0).tolist()
        bm, ba = sp.body.mul, sp.body.add
        draw = np.flatnonzero(near)
        gb = (g * sp.body.add_scale * self.looks.body(truth.robot_ids)).tolist()
        for i, x, y, a, h_, b, c in zip(draw.tolist(), tx[draw].tolist(), ty[draw].tolist(), si[draw].tolist(),
                                        head[draw].tolist(), sy[draw].tolist(), sx[draw].tolist()):
            if moving[i]:
                self._paste_streaked(img, bm[a, h_, b, c], ba[a, h_, b, c], x, y, gb[i], streaks[i])
            else:
                rr.paste(img, x, y, bm[a, h_, b, c], ba[a, h_, b, c], gb[i])
        # Coin cells, each robot's own brightness as the paste gain.
        cx_, cy_, csx, csy = rr.placement(top, sp.battery)
        cm, ca = sp.battery.mul, sp.battery.add
        cg = (g * sp.battery.add_scale * self.looks.battery(truth.robot_ids)).tolist()
        for i, x, y, a, h_, b, c in zip(draw.tolist(), cx_[draw].tolist(), cy_[draw].tolist(), si[draw].tolist(),
                                        head[draw].tolist(), csy[draw].tolist(), csx[draw].tolist()):
            if moving[i]:
                self._paste_streaked(img, cm[a, h_, b, c], ca[a, h_, b, c], x, y, cg[i], streaks[i])
            else:
                rr.paste(img, x, y, cm[a, h_, b, c], ca[a, h_, b, c], cg[i])
        # Where the LEDs' glow goes (added after the light; the bodies draw the housings).
        lx, ly, lsx, lsy = rr.placement(truth.robot_led_px, sp.led)
        return lx, ly, lsx, lsy, near

    @staticmethod
    def _paste_streaked(img, mul, add, x, y, g, streak):
        """A moving robot: its sprite smeared along the image motion during the exposure."""
        k = line_kernel(float(streak[0]), float(streak[1]))
        pad = k.shape[0] // 2 + 1
        a = 1.0 - mul.astype(np.float32) / 255.0
        c = add.astype(np.float32) / 255.0
        a = cv2.filter2D(cv2.copyMakeBorder(a, pad, pad, pad, pad, cv2.BORDER_CONSTANT), -1, k,
                         borderType=cv2.BORDER_CONSTANT)
        c = cv2.filter2D(cv2.copyMakeBorder(c, pad, pad, pad, pad, cv2.BORDER_CONSTANT), -1, k,
                         borderType=cv2.BORDER_CONSTANT)
        rr.paste(img, x - pad, y - pad, rr._u8(1.0 - a), rr._u8(c), g)

    def _draw_led_glow(self, img, scene: Scene, sp: _RobotSprites, lx, ly, lsx, lsy, near):
        rgb = np.clip(np.nan_to_num(np.asarray(scene.robot_led, float).reshape(-1, 3)), 0, 1)
        rgb = np.clip(self.looks.led(np.asarray(scene.robot_ids).reshape(-1), rgb), 0, 2)
        on = np.flatnonzero(near & (rgb.max(1) > 0))
        for i in on.tolist():
            key = (int(lsy[i]), int(lsx[i]), *rgb[i].round(3).tolist())
            glow = self._glows.get(key)
            if glow is None:
                glow = self._glow(sp, lsy[i], lsx[i], rgb[i])
                if len(self._glows) < 4096:  # Kilobot LEDs have 64 colours; cap the cache anyway
                    self._glows[key] = glow
            rr.paste(img, int(lx[i]), int(ly[i]), None, glow, 255.0)

    def _glow(self, sp: _RobotSprites, sy, sx, rgb) -> np.ndarray:
        """The LED's own light: a core that saturates the sensor (white in the middle, the
        LED's colour around it) and a coloured halo past the robot's edge."""
        prof = sp.glow[sy, sx]
        bgr = rgb[::-1]
        glow = (prof[..., 0:1] * (rr.LED_CORE_GAIN * (bgr + 0.45 * bgr.max())) + prof[..., 1:2] * (0.35 * bgr))
        return np.clip(glow * 255.0 * self.options.led_brightness, 0, 255).astype(np.uint8)

    # -- parts ------------------------------------------------------------------------------------

    def _texture_key(self, part: PartConfig) -> tuple:
        opts = self.options
        return (part.id, part.shape, part.width, part.height, part.thickness, part.marker, opts.marked_parts,
                opts.marker_size)

    def _texture(self, part: PartConfig):
        opts = self.options
        key = self._texture_key(part)
        t = self._textures.get(key)
        if t is None:
            t = self._textures[key] = part_texture(part, self._tex_ppm, opts.marked_parts, opts.marker_size,
                                                   blur_texels=opts.blur * 2.0)
        return t

    def _draw_parts(self, scene: Scene) -> np.ndarray:
        """The background with all parts drawn, in order, each as ``roi = roi * shade * keep + lit`` (uint8 planes).

        A part that has not moved since the last frame reuses its planes, and
        the parts that stay put are drawn once into a copy of the background
        that later frames start from. The pixels come out the same as drawing
        every part afresh in index order: a part is moved ahead of an earlier,
        moving one only when their boxes do not overlap."""
        n = len(scene.parts)
        vels = scene.part_velocity if len(scene.part_velocity) else None
        layers = []
        for i, part in enumerate(scene.parts):
            pose = np.asarray(scene.part_poses[i], float)
            vel = None if vels is None else np.asarray(vels[i], float)
            key = (self._texture_key(part), pose.tobytes(), None if vel is None else vel.tobytes())
            hit = self._part_layers.get(i)
            if hit is not None and hit[0] == key:
                layers.append((key, hit[1], True))
            else:
                lay = self._part_planes(part, pose, vel)
                self._part_layers[i] = (key, lay)
                layers.append((key, lay, False))
        for i in list(self._part_layers):
            if i >= n:
                del self._part_layers[i]
        # The still parts that no earlier part drawn afresh overlaps go into
        # the cached base (a still part drawn afresh, after a moving one it
        # overlaps, must stay under the still parts after it too).
        still, fresh_boxes = [], []
        for i, (key, lay, same) in enumerate(layers):
            if lay is None:
                continue
            if same and not any(_overlap(lay[0], b) for b in fresh_boxes):
                still.append(i)
            else:
                fresh_boxes.append(lay[0])
        base_key = tuple((i, layers[i][0]) for i in still)
        if still and self._base is not None and self._base[0] == base_key:
            img = self._base[1].copy()
            rest = [i for i in range(n) if i not in still]
        else:
            img = self.background.image.copy()
            rest = list(range(n))
            if still and self._base_wanted == base_key:
                # Still for two frames running: worth a copy of its own.
                for i in still:
                    _apply_part(img, layers[i][1])
                self._base = (base_key, img.copy())
                rest = [i for i in rest if i not in still]
            self._base_wanted = base_key
        for i in rest:
            if layers[i][1] is not None:
                _apply_part(img, layers[i][1])
        return img

    def _part_planes(self, part: PartConfig, pose, vel):
        """The part's box and its uint8 planes: ``(box, shade (or None), keep, lit)``,
        the box's pixels becoming ``roi * shade / 255 * keep / 255 + lit``; None
        when the part is off the image or its pose is not finite."""
        opts = self.options
        if not np.all(np.isfinite(pose)):
            return None
        hp = opts.part_height
        tex = self._texture(part)
        shift = np.array(opts.shadow_dir) * opts.shadow_length * hp if opts.shadows else np.zeros(2)
        kernel = None
        if opts.motion_blur and opts.exposure > 0 and vel is not None:
            q = self.model.project(np.array([[pose[0], pose[1], hp],
                                             [pose[0] + vel[0] * opts.exposure, pose[1] + vel[1] * opts.exposure, hp]]))
            kernel = line_kernel(*(q[1] - q[0]))
        pad = int(math.ceil(3 * opts.blur + 3 * opts.shadow_softness / self.model.metres_per_pixel())) + 3
        if kernel is not None:
            pad += kernel.shape[0]
        box = part_bbox(self.raymap, part, pose, (0.0, hp), shift, pad)
        if box is None:
            return None
        x0, y0, x1, y1 = box
        # All in saturating uint8 OpenCV calls: a part covers 10^5 pixels at 2048 px.
        shade3 = None
        if opts.shadows and opts.shadow_strength > 0:
            # The shadow is soft: sampled, blurred and smeared at a quarter of the resolution.
            q = 4
            sig = opts.shadow_softness / self.model.metres_per_pixel()
            sm = sample_texture(self.raymap, tex, pose, 0.0, box, alpha_only=True, shift=shift, step=q)
            if sig / q > 0.3:
                sm = cv2.GaussianBlur(sm, (0, 0), sig / q)
            sm = _upsample(sm, q, (x0 % q, y0 % q), (x1 - x0, y1 - y0))
            if kernel is not None:
                sm = cv2.filter2D(sm, -1, kernel, borderType=cv2.BORDER_CONSTANT)
            shade = cv2.subtract(255, cv2.multiply(sm, opts.shadow_strength))
            shade3 = cv2.merge([shade, shade, shade])
        side = sample_texture(self.raymap, tex, pose, 0.0, box, alpha_only=True)
        top = sample_texture(self.raymap, tex, pose, hp, box)
        if kernel is not None:
            side = cv2.filter2D(side, -1, kernel, borderType=cv2.BORDER_CONSTANT)
            top = cv2.filter2D(top, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        col_top, a_top = cv2.cvtColor(top, cv2.COLOR_BGRA2BGR), cv2.extractChannel(top, 3)
        keep = cv2.subtract(255, a_top)
        side_w = cv2.multiply(side, keep, scale=1.0 / 255)
        bg_w = cv2.subtract(keep, side_w)
        # out = bg (1 - side)(1 - top) + gain (side colour * side (1 - top) + top colour)
        lit = cv2.multiply(cv2.merge([side_w, side_w, side_w]), self._side_colour(part, y1 - y0, x1 - x0),
                           scale=1.0 / 255)
        lit = cv2.add(lit, col_top)
        lit = cv2.multiply(lit, self._gain3()[y0:y1, x0:x1], scale=2.0 / 255)
        return box, shade3, cv2.merge([bg_w, bg_w, bg_w]), lit

    def _side_colour(self, part: PartConfig, h: int, w: int) -> np.ndarray:
        """A constant image of the part's side colour (uint8 multiplies by a
        per-channel scalar take OpenCV's slow path; by an image they do not)."""
        img = self._sides.get(part.id)
        if img is None or img.shape[0] < h or img.shape[1] < w:
            col = np.clip(np.rint(MATERIALS[part.id % len(MATERIALS)] * 0.55 * 255), 0, 255).astype(np.uint8)
            img = self._sides[part.id] = np.broadcast_to(col, (int(h * 1.3) + 8, int(w * 1.3) + 8, 3)).copy()
        return img[:h, :w]

    def _gain3(self) -> np.ndarray:
        """Static gain / 2 as a 3-channel uint8 image (for uint8 multiplies)."""
        if getattr(self, "_g3", None) is None:
            g = np.clip(np.rint(self.background.gain / 2), 0, 255).astype(np.uint8)
            self._g3 = cv2.merge([g, g, g])
        return self._g3
