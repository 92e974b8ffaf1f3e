"""One call per frame: ``Pipeline.process(frame) -> ArenaState``.

Per frame the full-resolution image is touched only by one 2x downscale (and
small windows around the part markers):

    frame -(halve)-> refinement colour + grey (robot radius ~8 px)
          -(halve)-> detection grey (radius ~5 px) / board model
                     -> outline votes, peaks -> edge fit on the refinement grey
          -(halve)-> light grid: gain = grey / board -> closed-form spot fit
    markers in windows around the last poses -> parts
    table metres (camera model, exact parallax per plane) -> tracker

The board model is learned from reference frames (``learn_background``) or
bootstrapped from the first frame, and kept current by a slow running update
over bare-board pixels.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from arena.config import ArenaConfig
from arena.messages import ArenaState, PartState
from arena.models import CameraModel
from arena.shapes import part_outline

from .background import BackgroundModel, halve
from .config import VisionConfig, camera_model, vision_config
from .incremental import IncrementalDetector
from .light import LightDetector
from .mapping import PixelMap
from .outline import OutlineTracker
from .parts import PartTracker
from .robots import RobotDetections, RobotDetectorParams, black_level, detect_robots
from .sources import Frame, frame_health
from .tracking import Tracker


@dataclass
class PipelineStats:
    frames: int = 0
    stale: int = 0
    unhealthy: int = 0
    errors: int = 0
    last_error: str = ""
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)


# A painted-in guess of the board is a few per cent off where it misses a
# glare peak or a pattern's specks, some ten times a bare cell's noise: by
# variance, a cell of it weighs a hundredth of a seen one in the lamp fit.
_GUESS_WEIGHT = 0.01


def _halvings(radius: float, target: float) -> int:
    k = 0
    while radius / 2 ** (k + 1) >= target:
        k += 1
    return k


def _size_after(w: int, h: int, k: int) -> tuple[int, int]:
    for _ in range(k):
        w, h = w // 2, h // 2
    return w, h


class Pipeline:
    def __init__(self, cfg: ArenaConfig, camera: CameraModel | None = None, vcfg: VisionConfig | None = None):
        self.cfg = cfg
        self.vcfg = vcfg or vision_config(cfg)
        self.camera = camera or camera_model(cfg)
        rc = self.vcfg.robots
        W, H = int(self.camera.width), int(self.camera.height)
        self.full_map = PixelMap(self.camera, 1)
        r_nominal = cfg.robots.radius * self.full_map.px_per_m((0.0, 0.0), rc.z)
        r_full = rc.radius_px or r_nominal
        # A radius given in pixels scales the lens model's radius everywhere.
        self._radius_gain = r_full / r_nominal if r_nominal > 0 else 1.0
        self.robot_radius_px = r_full
        self.ref_h = _halvings(r_full, rc.refine_radius_px)
        self.det_h = _halvings(r_full / 2 ** self.ref_h, rc.detect_radius_px)
        # The light grid: cells of about 8 camera pixels.
        self.light_h = max(0, 3 - self.ref_h - self.det_h)
        self.ref_scale = 2 ** self.ref_h
        self.det_scale = self.ref_scale * 2 ** self.det_h
        self.light_scale = self.det_scale * 2 ** self.light_h
        self.ref_size = _size_after(W, H, self.ref_h)
        self.det_size = _size_after(*self.ref_size, self.det_h)
        self.light_size = _size_after(*self.det_size, self.light_h)
        self.ref_map = PixelMap(self.camera, self.ref_scale)
        self.det_map = PixelMap(self.camera, self.det_scale)
        self.light_map = PixelMap(self.camera, self.light_scale)
        self.robot_params = RobotDetectorParams(
            r_full / self.det_scale, ref_factor=2 ** self.det_h, min_support=rc.min_support,
            min_contrast=rc.min_contrast, rays=rc.rays, led=rc.led, led_min=rc.led_min, led_offset=rc.led_offset)
        lw, lh = self.light_size
        self._light_xy, _ = self.light_map.table_grid(self.light_scale, 0.0)
        self._light_xy = self._light_xy[:lh, :lw].astype(np.float32)
        self._radius_grid = self._radius_lookup(rc.z)
        self._det_xy = None
        self._up_maps = None            # light grid -> detection grid rows and columns (nearest)
        self._ref_cells = None          # (xy, coin-cell brightness over the board) of robots in the reference frames
        self._cell_ref = np.zeros(0)    # by track id: coin-cell brightness over the board, lamp off (NaN: unknown)
        self._outlines_px = None        # (parts, {grow: camera-pixel outlines}) of the last parts masked
        self._grown = {}                # (part id, grows) -> grown outlines in the part frame
        self._guess_weight = (None, None)   # (board version, light-cell weights of painted-in board)
        self.tracker = Tracker(self.vcfg.track)
        self.parts = PartTracker(cfg.parts, self.full_map, self.vcfg.parts.z, self.vcfg.parts.full_search_every)
        self.outlines = OutlineTracker(cfg.parts, self.full_map, self.vcfg.parts.z) if self.vcfg.parts.contour else None
        self.light = (LightDetector(cfg.light.profile, cfg.light.radius, cfg.table.width, cfg.table.height,
                                    self.vcfg.light.min_excess) if self.vcfg.light.enabled else None)
        self.background = BackgroundModel((self.det_size[1], self.det_size[0]), self.light_h,
                                          self.vcfg.background.rate)
        self.incremental = (IncrementalDetector(self.robot_params, self.det_size, rc.sweep_frames, self._radius_ref,
                                                self._entry_mask()) if rc.incremental else None)
        self.last_state: ArenaState | None = None
        self._part_seen_at: dict[int, float] = {}  # part id -> stamp of the frame it was last seen in
        self.last_detections: RobotDetections | None = None
        self.stats = PipelineStats()
        self._k = 0

    # ------------------------------------------------------------------ geometry
    def _radius_lookup(self, z: float) -> np.ndarray:
        """Robot radius in refinement pixels on a coarse grid over the image
        (the lens makes it vary by a few per cent)."""
        step = 64
        W, H = self.camera.width, self.camera.height
        us = np.arange(0, W + step, step, dtype=float).clip(0, W - 1)
        vs = np.arange(0, H + step, step, dtype=float).clip(0, H - 1)
        gu, gv = np.meshgrid(us, vs)
        px = np.c_[gu.ravel(), gv.ravel()]
        xy = self.full_map.to_table(px, z)
        d = 0.005
        q = self.full_map.to_pixels(np.concatenate([xy + [d, 0], xy - [d, 0], xy + [0, d], xy - [0, d]]), z)
        n = len(xy)
        s = 0.25 * (np.linalg.norm(q[:n] - q[n:2 * n], axis=1) + np.linalg.norm(q[2 * n:3 * n] - q[3 * n:], axis=1)) / d
        r = self.cfg.robots.radius * s * self._radius_gain / self.ref_scale
        r = np.where(np.isfinite(r), r, self.robot_radius_px / self.ref_scale)
        return r.reshape(len(vs), len(us)).astype(np.float32)

    def _radius_ref(self, uv: np.ndarray) -> np.ndarray:
        px = self.ref_map.work_to_camera(uv) / 64.0
        g = self._radius_grid
        return cv2.remap(g, px[:, 0].astype(np.float32)[None], px[:, 1].astype(np.float32)[None], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)[0].astype(np.float64)

    def _entry_mask(self) -> np.ndarray | None:
        """Detection pixels near the image border over the table, where a
        robot comes into view (None when the whole table is in view).

        Only where the table runs on out of view, across the image's edge,
        can a robot drive in: a strip along a wall inside the frame is table
        in full view, searched by the band like the rest."""
        w, h = self.det_size
        b = 2.0 * self.robot_params.radius
        r = self.cfg.robots.radius

        def on_table(u, v):
            xy = self.full_map.to_table(self.det_map.work_to_camera(np.c_[u, v].astype(float)), self.vcfg.robots.z)
            return ((np.abs(xy[:, 0]) < self.cfg.table.width / 2 - r) &
                    (np.abs(xy[:, 1]) < self.cfg.table.height / 2 - r))

        cols, rows = np.arange(w), np.arange(h)
        # Where each image edge itself is over the table, then the strip inward of it.
        top, bottom = on_table(cols, np.zeros(w)), on_table(cols, np.full(w, h - 1))
        left, right = on_table(np.zeros(h), rows), on_table(np.full(h, w - 1), rows)
        u, v = np.meshgrid(cols, rows)
        near = (((v < b) & top[u]) | ((v > h - 1 - b) & bottom[u]) |
                ((u < b) & left[v]) | ((u > w - 1 - b) & right[v]))
        if not near.any():
            return None
        uu, vv = u[near], v[near]
        ins = on_table(uu, vv)
        if not ins.any():
            return None
        m = np.zeros((h, w), np.uint8)
        m[vv[ins], uu[ins]] = 1
        return m

    def _light_to_det_rows(self, mask: np.ndarray, rows: slice) -> np.ndarray:
        """``rows`` of a light-grid mask brought up to the detection
        resolution as cv2.resize(INTER_NEAREST) would (its row and column
        maps, taken once from cv2 itself), without resizing the rest."""
        if self._up_maps is None:
            (w, h), (lw, lh) = self.det_size, self.light_size
            up = lambda n, m: cv2.resize(np.arange(n, dtype=np.int32)[:, None], (1, m),
                                         interpolation=cv2.INTER_NEAREST)[:, 0]
            self._up_maps = (up(lh, h), up(lw, w))
        ry, rx = self._up_maps
        return np.ascontiguousarray(mask[ry[rows]][:, rx])

    def _det_grid_xy(self) -> np.ndarray:
        if self._det_xy is None:
            # Only the lamp's smooth gain is evaluated on it: the light grid,
            # interpolated, is exact enough and costs nothing to build.
            self._det_xy = cv2.resize(self._light_xy, self.det_size, interpolation=cv2.INTER_LINEAR)
        return self._det_xy

    # ------------------------------------------------------------------ images
    def _levels(self, image: np.ndarray):
        ref = halve(image, self.ref_h) if self.ref_h else image
        if ref.ndim == 3:
            # "max": the brightest channel, where only black things (the PCB,
            # marker squares) are dark, not ink or coloured light.
            ref_grey = (black_level(ref) if self.vcfg.robots.channel == "max"
                        else cv2.cvtColor(ref, cv2.COLOR_BGR2GRAY))
            colour = ref
        else:
            ref_grey, colour = ref, None
        det = halve(ref_grey, self.det_h) if self.det_h else ref_grey
        return colour, ref_grey, det

    def _part_mask(self, parts, grow: float = -0.002, level: str = "det") -> np.ndarray | None:
        """uint8 mask at the detection (or light) resolution, 1 inside the
        parts' outlines grown by ``grow`` metres (negative: shrunk, so a robot
        pressed against an edge stays visible)."""
        if not parts:
            return None
        pixmap, (w, h) = (self.det_map, self.det_size) if level == "det" else (self.light_map, self.light_size)
        mask = np.zeros((h, w), np.uint8)
        for px in self._part_outlines_px(parts, grow):
            px = pixmap.camera_to_work(px)
            cv2.fillPoly(mask, [np.round(px * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
        return mask

    # The grown outlines every frame masks: robots are searched off the parts,
    # the light off them and their shadows.
    _FRAME_GROWS = (-0.002, 0.008)

    def _part_outlines_px(self, parts, grow: float) -> list:
        """Camera-pixel outlines of ``parts`` grown by ``grow`` metres. The
        outlines of one frame's parts are projected for all the frame's
        masks at once and kept with those parts."""
        kept = self._outlines_px
        if kept is None or kept[0] is not parts or grow not in kept[1]:
            grows = tuple(sorted({grow, *self._FRAME_GROWS}))
            cfg_parts = {p.id: p for p in self.cfg.parts}
            shown = [(st, cfg_parts[st.id]) for st in parts if st.id in cfg_parts]
            by_grow = {g: [] for g in grows}
            if shown:
                # Grown in the part's own frame (growing about the outline's
                # centre commutes with the pose), then posed all at once.
                local = [self._grown_outlines(p, grows) for _, p in shown]
                table = []
                for (st, _), o in zip(shown, local):
                    cs, sn = math.cos(st.theta), math.sin(st.theta)
                    table.append(o @ np.array([[cs, sn], [-sn, cs]]) + (st.x, st.y))
                px = self.full_map.to_pixels(np.concatenate(table), self.vcfg.parts.z)
                i = 0
                for o in local:
                    m = len(o) // len(grows)
                    for g in grows:
                        by_grow[g].append(px[i:i + m])
                        i += m
            kept = self._outlines_px = (parts, by_grow)
        return kept[1][grow]

    def _grown_outlines(self, part, grows) -> np.ndarray:
        """The part's outline in its own frame grown by each of ``grows``
        metres about its centre, stacked ((len(grows) * M, 2)); kept per part."""
        key = (part.id, grows)
        o = self._grown.get(key)
        if o is None:
            base = part_outline(part)
            c = base.mean(axis=0)
            d = base - c
            n = np.linalg.norm(d, axis=1, keepdims=True)
            o = self._grown[key] = np.concatenate([c + d * np.maximum(n + g, 0) / np.maximum(n, 1e-9)
                                                   for g in grows])
        return o

    def _robot_mask(self, uv_ref: np.ndarray, size, scale_from_ref: float, radius: float) -> np.ndarray:
        """uint8 mask of discs (robot and its shadow) around robot centres."""
        w, h = size
        m = np.zeros((h, w), np.uint8)
        if len(uv_ref):
            p = np.round((uv_ref + 0.5) / scale_from_ref - 0.5).astype(np.int64)
            ok = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
            from .masks import stamp_discs   # compiled: numba loads with the first robot
            stamp_discs(m, p[ok], radius)
        return m

    # ------------------------------------------------------------------ background
    def learn_background(self, frames) -> None:
        """Learn the bare board from reference frames (Frame objects or
        images), best taken with the lamp off. Robots and marked parts in them
        are found and painted over from the board around them."""
        greys, masks, cells = [], [], []
        for f in frames:
            image = f.image if isinstance(f, Frame) else np.asarray(f)
            self._check_shape(image)
            colour, ref_grey, det = self._levels(image)
            greys.append(det)
            m, dets = self._objects_mask(image, colour, ref_grey, det)
            masks.append(m)
            cells.append(dets)
        if not greys:
            raise ValueError("learn_background needs at least one frame")
        mask = np.bitwise_or.reduce(np.stack(masks)) if len(masks) > 1 else masks[0]
        self.background.set(BackgroundModel.from_images(greys, mask), "learned", mask)
        # The coin cells as they look with the lamp off, relative to the room
        # light where they stand: a robot's later brightness (relative to the
        # room light where it is then) over this is the lamp's gain on it.
        d = cells[0]
        self._ref_cells = (self.ref_map.to_table(self.ref_map.work_to_camera(d.uv), self.vcfg.robots.z),
                           d.cell / self._board_at(d.uv))

    def _objects_mask(self, image, colour, ref_grey, det) -> np.ndarray:
        pt = PartTracker(self.cfg.parts, self.full_map, self.vcfg.parts.z, 1)
        parts = pt.detect(image, ref_grey, self.ref_scale)
        pm = self._part_mask(parts, grow=0.006)
        # Parts without a marker: around their configured pose, generously.
        free = [PartState(p.id, p.shape, p.x, p.y, p.theta) for p in self.cfg.parts if p.marker is None]
        if free:
            fm = self._part_mask(free, grow=0.03)
            pm = fm if pm is None else pm | fm
        dets = detect_robots(det.astype(np.float32), ref_grey, self.robot_params, colour,
                             None if pm is None else pm == 0, self._radius_ref)
        m = self._robot_mask(dets.uv, self.det_size, 2 ** self.det_h, 1.8 * self.robot_params.radius)
        if pm is not None:
            m |= pm
        return m, dets

    def _check_shape(self, image):
        if image.shape[:2] != (self.camera.height, self.camera.width):
            raise ValueError(f"frame is {image.shape[1]}x{image.shape[0]}, camera model is "
                             f"{self.camera.width}x{self.camera.height}")

    # ------------------------------------------------------------------ the call
    def process(self, frame: Frame) -> ArenaState:
        t0 = time.perf_counter()
        self.stats.frames += 1
        # Frames from any source (or built by hand) are judged: frozen, black,
        # saturated or noise is no view of the table, and the state says so.
        health = frame.health if frame.health is not None else frame_health(frame.image, frame.frozen)
        if health != "ok":
            self.stats.unhealthy += 1
            return self._stale(frame)
        try:
            state = self._process(frame)
        except Exception as e:  # one bad frame never stops the loop
            self.stats.errors += 1
            self.stats.last_error = f"{type(e).__name__}: {e}"
            return self._stale(frame)
        state = self._mark_seen(state)
        if frame.source.startswith("camera:") and time.time() - frame.stamp > self.vcfg.stale_after:
            state = ArenaState(state.stamp, state.seq, state.robot_ids, state.robot_xy, state.robot_heading,
                               state.parts, state.light, stale=True)
            self.stats.stale += 1
        self.last_state = state
        self.stats.seconds += time.perf_counter() - t0
        return state

    def _mark_seen(self, state: ArenaState) -> ArenaState:
        """Parts this frame did not show keep their last pose, reported as not seen with its age."""
        hidden = self.hidden_parts
        parts = []
        for p in state.parts:
            if p.id in hidden:
                since = self._part_seen_at.get(p.id, state.stamp)
                parts.append(replace(p, seen=False, age=max(0.0, state.stamp - since)))
            else:
                self._part_seen_at[p.id] = state.stamp
                parts.append(replace(p, seen=True, age=0.0))
        return replace(state, parts=tuple(parts))

    def _stale(self, frame: Frame) -> ArenaState:
        self.stats.stale += 1
        s = self.last_state
        if s is None:
            return ArenaState(frame.stamp, frame.seq, stale=True)
        parts = tuple(replace(p, seen=False, age=max(0.0, frame.stamp - self._part_seen_at.get(p.id, s.stamp)))
                      for p in s.parts)
        return ArenaState(s.stamp, frame.seq, s.robot_ids, s.robot_xy, s.robot_heading, parts, s.light, stale=True)

    def _tick(self, name: str, t0: float) -> float:
        t = time.perf_counter()
        self.stats.timings[name] = self.stats.timings.get(name, 0.0) + (t - t0)
        return t

    def _process(self, frame: Frame) -> ArenaState:
        image = frame.image
        self._check_shape(image)
        t = time.perf_counter()
        colour, ref_grey, det = self._levels(image)
        t = self._tick("levels", t)
        bg = self.background
        if not bg.ready:
            mask = self._objects_mask(image, colour, ref_grey, det)[0]
            bg.set(BackgroundModel.from_images([det], mask), "bootstrap", mask)
        t = self._tick("background", t)
        parts = self.parts.detect(image, ref_grey, self.ref_scale)
        if self.outlines is not None and self.outlines.parts:
            # Outline fits for parts without a marker, and for parts whose
            # marker is too small for the angle (under 4 cm a side).
            seen = {p.id: p for p in parts if p.id not in self.parts.hidden}
            small = {i for i, sd in self.parts.side.items() if sd < 0.04 and i in seen}
            unmarked = {p.id for p in self.cfg.parts if p.marker is None}
            fits = self.outlines.detect(image, {i: seen[i].pose for i in small},
                                        only=small | unmarked)
            good = {f.id: f for f in fits if f.id in unmarked or f.id not in self.outlines.hidden}
            parts = tuple(sorted([good.get(p.id, p) for p in parts] +
                                 [f for i, f in good.items() if i in unmarked], key=lambda s: s.id))
        pm = self._part_mask(parts)
        t = self._tick("parts", t)
        p = self.robot_params
        z = self.vcfg.robots.z
        free = None if pm is None else pm == 0
        live, lost = self.tracker.predicted(frame.stamp)
        if self.incremental is not None and len(live):
            to_ref = self.ref_map.camera_to_work
            dets = self.incremental.detect(det, ref_grey, colour, free, bg.board,
                                           to_ref(self.full_map.to_pixels(live, z)),
                                           to_ref(self.full_map.to_pixels(lost, z)))
        else:
            dets = detect_robots(det, ref_grey, p, colour, free, self._radius_ref, board=bg.board)
        t = self._tick("robots", t)
        xy = self.ref_map.to_table(self.ref_map.work_to_camera(dets.uv), z)
        # Walls keep every robot on the table: anything beyond is clutter.
        hw = self.cfg.table.width / 2 - 0.4 * self.cfg.robots.radius
        hh = self.cfg.table.height / 2 - 0.4 * self.cfg.robots.radius
        on = (np.abs(xy[:, 0]) <= hw) & (np.abs(xy[:, 1]) <= hh)
        if not on.all():
            dets = dets.subset(on)
            xy = xy[on]
        self.last_detections = dets
        heading = np.full(len(xy), np.nan)
        lit = np.flatnonzero(np.isfinite(dets.led_uv[:, 0]))
        if len(lit):
            lxy = self.ref_map.to_table(self.ref_map.work_to_camera(dets.led_uv[lit]), z)
            d = lxy - xy[lit]
            heading[lit] = np.arctan2(d[:, 1], d[:, 0])
        t = self._tick("mapping", t)

        out = self.tracker.update(frame.stamp, xy, heading)
        t = self._tick("tracking", t)
        light = None
        objects = None
        ue = self.vcfg.background.update_every
        k = self._k
        self._k += 1
        update = bool(ue) and k % ue == ue - 1
        if self.light is not None or update:
            objects = self._robot_mask(dets.uv, self.light_size, self.light_scale / self.ref_scale,
                                       1.8 * p.radius / 2 ** self.light_h + 1.0)
            if parts:
                objects |= self._part_mask(parts, grow=0.008, level="light")
        if self.light is not None:
            light = self._light(det, objects, out, xy, dets.cell)
        t = self._tick("light", t)
        if update:
            # One band of rows per update keeps the cost flat.
            w, h = self.det_size
            nb = 8
            band = (k // ue) % nb
            rows = slice(band * h // nb, (band + 1) * h // nb)
            exclude = self._light_to_det_rows(objects, rows)
            gain = self.light.gain_at(self._det_grid_xy()[rows]) if self.light is not None else 1.0
            bg.update(det[rows], gain, exclude, rows)
        t = self._tick("background", t)
        return ArenaState(frame.stamp, frame.seq, out.ids, out.xy, out.heading, parts, light)

    def _board_at(self, uv_ref: np.ndarray) -> np.ndarray:
        """The room light (vignetting, glare, gradient) under robots at
        refinement pixels ``uv_ref``: the board model smoothed over a few
        robot sizes, so that a guess painted in under a robot weighs little."""
        b = self.background.smooth_board
        h, w = b.shape
        p = np.round((uv_ref + 0.5) / 2 ** (self.det_h + self.light_h) - 0.5).astype(np.int64)
        return b[p[:, 1].clip(0, h - 1), p[:, 0].clip(0, w - 1)].astype(np.float64)

    def _robot_gains(self, out, xy, cell, xy0):
        """The lamp's gain on tracked robots: coin-cell brightness over the
        same robot's brightness with the lamp off (from the reference frames,
        or learned while the robot is outside the spot). Returns (xy, gain),
        xy where the robot top's pixel ray meets the table (``xy0``): the
        lamp sits by the camera, so that is where its profile is read."""
        if not len(xy) or not len(out.ids):
            return np.zeros((0, 2)), np.zeros(0)
        from .nearest import nearest_within   # compiled: numba loads on the first frame with a lamp
        j = nearest_within(xy, out.xy, 0.003)
        hit = np.flatnonzero((j >= 0) & out.detected)
        j = j[hit]
        ids, txy, c, sxy = out.ids[hit], out.xy[hit], cell[j].astype(float), xy0[j]
        # Room light and vignetting change a coin cell's brightness as much as
        # the lamp does: brightness is kept relative to the board beneath it.
        raw = c
        c = c / self._board_at(self.last_detections.uv[j])
        # Track ids count up from 0: the lamp-off brightness lives in an array indexed by id.
        if len(ids) and ids.max() >= len(self._cell_ref):
            grow = np.full(int(ids.max()) + 1 - len(self._cell_ref) + 256, np.nan)
            self._cell_ref = np.concatenate([self._cell_ref, grow])
        ref = self._cell_ref
        new = np.isnan(ref[ids])
        if new.any() and self._ref_cells is not None and len(self._ref_cells[0]):
            rj = nearest_within(self._ref_cells[0], txy[new], 0.004)
            ok = rj >= 0
            ref[ids[new][ok]] = self._ref_cells[1][rj[ok]]
        g_now = np.ones(len(txy))
        if self.light.last is not None:
            g_now = np.asarray(self.light.gain_at(txy), float).reshape(-1)
        # Outside the spot the robot shows its own lamp-off brightness.
        dark = (g_now < 1.03) & (raw < 245)
        cur = ref[ids[dark]]
        est = c[dark] / g_now[dark]
        ref[ids[dark]] = np.where(np.isnan(cur), est, cur + 0.1 * (est - cur))
        cref = ref[ids]
        use = np.isfinite(cref) & (raw < 245) & (cref > 0.02)
        return sxy[use], c[use] / cref[use]

    def _light(self, det: np.ndarray, objects: np.ndarray, out=None, xy=None, cell=None):
        s = 2 ** self.light_h
        lw, lh = self.light_size
        grey_l = halve(det, self.light_h) if self.light_h else det
        gain = cv2.divide(grey_l, self.background.light_board, dtype=cv2.CV_32F)
        # Bare, unclipped board only: no robot, part or shadow in the cell,
        # and no clipped pixel in its window (the cell's pixels and the next
        # row and column). The window is read only at cells the fit can use.
        from .masks import cells_below   # compiled: numba loads with the first frame
        cand = np.flatnonzero((objects == 0) & (gain > np.float32(1.0 + self.light.min_excess)))
        if s > 1:
            clear = cells_below(det, cand, lw, s, 235)
        else:
            clear = np.ravel(det)[cand] < 235
        valid = np.zeros((lh, lw), bool)
        valid.reshape(-1)[cand[clear]] = True
        extra = None
        if out is not None:
            xy0 = self.ref_map.along_ray(xy, self.vcfg.robots.z, 0.0)
            rxy, rg = self._robot_gains(out, xy, cell, xy0)
            # A robot is one sample against a cell's 64 pixels of bare board.
            extra = (rxy, rg, np.full(len(rg), 0.15))
        # Board painted in under robots at start-up is a guess: until a band
        # update has seen it bare, a cell of it counts for little in the fit
        # (by the share of the cell painted in).
        bg = self.background
        if self._guess_weight[0] != bg.version:
            lg = bg.light_guess
            self._guess_weight = (bg.version, None if lg is None or not lg.any() else 1.0 - (1.0 - _GUESS_WEIGHT) * lg)
        return self.light.detect(gain, self._light_xy, valid, extra, self._guess_weight[1])

    @property
    def hidden_parts(self) -> set[int]:
        """Ids of parts reported at their last pose because they were not seen
        this frame (a robot on the marker, glare, a failed outline fit)."""
        h = set(self.parts.hidden)
        if self.outlines is not None:
            unmarked = {p.id for p in self.cfg.parts if p.marker is None}
            h |= self.outlines.hidden & unmarked
        return h

    def reset(self):
        self.tracker.reset()
        self._cell_ref = np.zeros(0)
        self.parts.reset()
        if self.outlines is not None:
            self.outlines.reset()
        if self.light is not None:
            self.light.last = None
        self.last_state = None
        self._part_seen_at.clear()
