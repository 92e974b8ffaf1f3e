"""One call per frame: ``Pipeline.process(frame) -> ArenaState``.

Frame -> work image (downscaled so a robot is ~7 px in radius, grey) ->
board model -> light spot, parts, robots -> table metres -> tracker.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from arena.config import ArenaConfig
from arena.messages import ArenaState
from arena.models import CameraModel
from arena.shapes import outline_on_table

from .config import VisionConfig, camera_model, vision_config
from .light import LightDetector
from .mapping import PixelMap
from .parts import PartTracker
from .robots import RobotDetections, RobotDetectorParams, detect_robots
from .sources import Frame
from .tracking import Tracker


@dataclass
class PipelineStats:
    frames: int = 0
    stale: int = 0
    errors: int = 0
    last_error: str = ""
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)


class Pipeline:
    def __init__(self, cfg: ArenaConfig, camera: CameraModel | None = None, vcfg: VisionConfig | None = None):
        self.cfg = cfg
        self.vcfg = vcfg or vision_config(cfg)
        self.camera = camera or camera_model(cfg)
        rc = self.vcfg.robots
        base = PixelMap(self.camera, 1)
        r_px = cfg.robots.radius * base.px_per_m((0.0, 0.0), rc.z)
        self.scale = max(1, int(round(r_px / rc.work_radius_px)))
        self.pixmap = PixelMap(self.camera, self.scale)
        self.robot_radius_work = r_px / self.scale
        self.robot_params = RobotDetectorParams(self.robot_radius_work, min_score=rc.min_score,
                                                lo=0.45 * rc.contrast, hi=rc.contrast, led=rc.led,
                                                led_min=rc.led_min)
        self.work_size = (self.camera.width // self.scale, self.camera.height // self.scale)
        self.tracker = Tracker(self.vcfg.track)
        self.parts = PartTracker(cfg.parts, self.pixmap, self.vcfg.parts.z, self.vcfg.parts.full_search_every)
        self.light = (LightDetector(cfg.light.profile, cfg.light.radius, cfg.table.width, cfg.table.height,
                                    self.vcfg.light.min_excess) if self.vcfg.light.enabled else None)
        self._light_grid = None
        self.last_state: ArenaState | None = None
        self.last_detections: RobotDetections | None = None
        self.stats = PipelineStats()

    # -- helpers
    def _work_images(self, image: np.ndarray):
        w, h = self.work_size
        if self.scale > 1:
            small = cv2.resize(image[:h * self.scale, :w * self.scale], (w, h), interpolation=cv2.INTER_AREA)
        else:
            small = image
        if small.ndim == 3:
            return cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), small
        return small, None

    def _grid(self, small_shape, step):
        if self._light_grid is None or self._light_grid[0] != small_shape:
            h, w = small_shape
            block = self.scale * step
            ys = np.arange(h) * block + (block - 1) / 2.0
            xs = np.arange(w) * block + (block - 1) / 2.0
            gx, gy = np.meshgrid(xs, ys)
            xy = self.pixmap.to_table(np.stack([gx, gy], -1).reshape(-1, 2), 0.0).reshape(h, w, 2)
            self._light_grid = (small_shape, xy)
        return self._light_grid[1]

    def _part_mask(self, parts) -> np.ndarray | None:
        if not parts:
            return None
        w, h = self.work_size
        mask = np.ones((h, w), np.uint8)
        cfg_parts = {p.id: p for p in self.cfg.parts}
        for st in parts:
            p = cfg_parts.get(st.id)
            if p is None:
                continue
            # Shrunk by 2 mm: a robot pressed against the edge must stay visible.
            outline = outline_on_table(p, (st.x, st.y, st.theta))
            c = outline.mean(axis=0)
            d = outline - c
            n = np.linalg.norm(d, axis=1, keepdims=True)
            outline = c + d * np.maximum(n - 0.002, 0) / np.maximum(n, 1e-9)
            px = self.pixmap.camera_to_work(self.pixmap.to_pixels(outline, self.vcfg.parts.z))
            cv2.fillPoly(mask, [np.round(px * 16).astype(np.int32)], 0, cv2.LINE_8, shift=4)
        return mask.astype(bool)

    # -- the call
    def process(self, frame: Frame) -> ArenaState:
        t0 = time.perf_counter()
        self.stats.frames += 1
        if frame.frozen and self.last_state is not None:
            return self._stale(frame)
        try:
            state = self._process(frame)
        except Exception as e:  # one bad frame never stops the loop
            self.stats.errors += 1
            self.stats.last_error = f"{type(e).__name__}: {e}"
            return self._stale(frame)
        if frame.source.startswith("camera:") and time.time() - frame.stamp > self.vcfg.stale_after:
            state = ArenaState(state.stamp, state.seq, state.robot_ids, state.robot_xy, state.robot_heading,
                               state.parts, state.light, stale=True)
            self.stats.stale += 1
        self.last_state = state
        self.stats.seconds += time.perf_counter() - t0
        return state

    def _stale(self, frame: Frame) -> ArenaState:
        self.stats.stale += 1
        s = self.last_state
        if s is None:
            return ArenaState(frame.stamp, frame.seq, stale=True)
        return ArenaState(s.stamp, frame.seq, s.robot_ids, s.robot_xy, s.robot_heading, s.parts, s.light, stale=True)

    def _process(self, frame: Frame) -> ArenaState:
        image = frame.image
        if image.shape[:2] != (self.camera.height, self.camera.width):
            raise ValueError(f"frame is {image.shape[1]}x{image.shape[0]}, camera model is "
                             f"{self.camera.width}x{self.camera.height}")
        grey, colour = self._work_images(image)
        from .robots import board_brightness
        board = board_brightness(grey, self.robot_radius_work)
        light = None
        if self.light is not None:
            xy = self._grid(board.small.shape, board.step)
            # Clipped pixels say only "bright": the flanks of the spot carry its shape.
            light = self.light.detect(board.small, xy, ~board.filled & (board.small < 250.0))
        parts = self.parts.detect(image) if self.parts.by_marker else ()
        mask = self._part_mask(parts)
        det, _, _ = detect_robots(grey, self.robot_params, colour, mask, board)
        self.last_detections = det
        z = self.vcfg.robots.z
        xy = self.pixmap.to_table(self.pixmap.work_to_camera(det.uv), z)
        # Walls keep every robot on the table: anything beyond is clutter.
        hw = self.cfg.table.width / 2 - 0.4 * self.cfg.robots.radius
        hh = self.cfg.table.height / 2 - 0.4 * self.cfg.robots.radius
        on = (np.abs(xy[:, 0]) <= hw) & (np.abs(xy[:, 1]) <= hh)
        if not on.all():
            det = RobotDetections(det.uv[on], det.score[on], det.led_uv[on])
            xy = xy[on]
            self.last_detections = det
        heading = np.full(len(xy), np.nan)
        lit = np.flatnonzero(np.isfinite(det.led_uv[:, 0]))
        if len(lit):
            lxy = self.pixmap.to_table(self.pixmap.work_to_camera(det.led_uv[lit]), z)
            d = lxy - xy[lit]
            heading[lit] = np.arctan2(d[:, 1], d[:, 0])
        out = self.tracker.update(frame.stamp, xy, heading)
        return ArenaState(frame.stamp, frame.seq, out.ids, out.xy, out.heading, parts, light)

    def reset(self):
        self.tracker.reset()
        self.parts.last.clear()
        if self.light is not None:
            self.light.last = None
        self.last_state = None
