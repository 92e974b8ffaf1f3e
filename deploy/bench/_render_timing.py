"""Render time of the twin's synthetic overhead camera (called by ``kbarena bench twin``)."""
from __future__ import annotations

import time

import cv2
import numpy as np

from arena.config import PartConfig
from arena.models import CameraModel
from sim.camera import SyntheticCamera
from sim.render_options import RenderOptions
from sim.scene import Scene

CASES = (("1920x1080@100", 1920, 1080, 100), ("2048x2048@100", 2048, 2048, 100), ("2048x2048@1000", 2048, 2048, 1000))


def bench_scene(n: int, table=(1.2, 0.9), seed: int = 0) -> Scene:
    """n robots (half packed edge to edge in a block, half scattered), LEDs on, one square part, the light on."""
    rng = np.random.default_rng(seed)
    k = int(np.ceil(np.sqrt(n / 2)))
    grid = np.stack(np.meshgrid(np.arange(k), np.arange(k)), -1).reshape(-1, 2) * 0.033
    packed = grid[: n // 2] - grid[: n // 2].mean(0) + [-0.25, 0.0]
    loose = rng.uniform([-0.55, -0.42], [0.55, 0.42], (n - len(packed), 2))
    xy = np.concatenate([packed, loose])
    part = PartConfig(id=0, shape="square", width=0.15, height=0.15, thickness=0.15, x=0.2, y=0.1, theta=0.3,
                      marker=0, friction=0.4, density=2.0)
    return Scene(time=0.0, robot_ids=np.arange(n), robot_xy=xy, robot_heading=rng.uniform(-np.pi, np.pi, n),
                 robot_led=(rng.random((n, 1)) < 0.5) * np.array([[1.0, 0.0, 0.0]]),
                 robot_velocity=rng.normal(0, 0.01, (n, 2)), parts=(part,), part_poses=np.array([[0.2, 0.1, 0.3]]),
                 part_velocity=np.array([[0.005, 0.0, 0.01]]), light_xy=np.array([-0.25, 0.0]), light_radius=0.2,
                 light_intensity=1.0, light_profile="gaussian")


def measure(frames: int = 20, options: RenderOptions | None = None) -> dict:
    """Milliseconds of CPU time per rendered frame (one OpenCV thread, median of ``frames``), default options."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        out = {}
        for name, w, h, n in CASES:
            cam = SyntheticCamera(CameraModel.overhead(1.2, 0.9, w, h, dist=(-0.05, 0.01, 0, 0, 0)), options, seed=0)
            sc = bench_scene(n)
            cam.render(sc)  # sprite banks and part textures are built on first use
            times = []
            for _ in range(frames):
                t0 = time.process_time()
                cam.render(sc)
                times.append(time.process_time() - t0)
            out[name] = round(1e3 * float(np.median(times)), 2)
        return out
    finally:
        cv2.setNumThreads(threads)
