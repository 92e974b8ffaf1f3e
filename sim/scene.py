"""What the twin hands to its renderer: one instant of the table, as arrays.

The physics fills it, the synthetic camera draws it, and the ground truth that
comes with every rendered frame is derived from it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from arena.config import PartConfig


@dataclass(frozen=True, eq=False)
class Scene:
    time: float
    robot_ids: np.ndarray            # (N,) int64
    robot_xy: np.ndarray             # (N, 2) table metres
    robot_heading: np.ndarray        # (N,) radians, the direction the robot faces
    robot_led: np.ndarray            # (N, 3) LED colour, floats in [0, 1] (RGB); zeros = off
    robot_velocity: np.ndarray       # (N, 2) m/s, for motion blur
    parts: tuple[PartConfig, ...]
    part_poses: np.ndarray           # (P, 3) x, y, theta
    part_velocity: np.ndarray        # (P, 3)
    light_xy: np.ndarray             # (2,)
    light_radius: float
    light_intensity: float
    light_profile: str
    robot_radius: float = 0.0165
    extra: dict = field(default_factory=dict)
