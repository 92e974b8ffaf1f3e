"""Ground truth that comes with every synthetic frame.

Table coordinates are metres in the table frame; pixel coordinates are
distorted image pixels (OpenCV convention: pixel centres at integers) of the
camera model the frame was rendered with (``FrameTruth.camera``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arena.models import CameraModel


@dataclass(frozen=True, eq=False)
class FrameTruth:
    time: float
    frame: int                       # index of the frame rendered by this camera, from 0
    camera: CameraModel
    robot_ids: np.ndarray            # (N,) int64
    robot_xy: np.ndarray             # (N, 2) table metres
    robot_heading: np.ndarray        # (N,) radians
    robot_px: np.ndarray             # (N, 2) pixel of the robot centre on the table plane (z = 0)
    robot_top_px: np.ndarray         # (N, 2) pixel of the robot top centre (z = robot_height): what a camera sees
    robot_led_px: np.ndarray         # (N, 2) pixel of the LED (z = robot_height)
    robot_led: np.ndarray            # (N, 3) LED colour RGB in [0, 1]
    robot_visible: np.ndarray        # (N,) bool: top centre inside the image
    robot_radius: float
    robot_radius_px: np.ndarray      # (N,) apparent radius of the robot top in pixels
    robot_height: float
    part_ids: np.ndarray             # (P,) int64
    part_poses: np.ndarray           # (P, 3) x, y, theta (table)
    part_px: np.ndarray              # (P, 2) pixel of the part origin on its top face (z = part_height)
    part_marker_ids: np.ndarray      # (P,) int64, -1 = no marker drawn
    marker_corners_table: np.ndarray  # (P, 4, 3) table xyz of marker corners (cv2.aruco order), NaN if none
    marker_corners_px: np.ndarray    # (P, 4, 2) pixels of the marker corners, NaN if none
    part_height: float
    light_xy: np.ndarray             # (2,)
    light_px: np.ndarray             # (2,) pixel of the spot centre on the table
    light_radius: float
    light_radius_px: float           # radius measured along image x at the spot centre
    light_intensity: float
    light_profile: str

    def robot_index(self, robot_id: int) -> int:
        hits = np.flatnonzero(self.robot_ids == robot_id)
        if len(hits) == 0:
            raise KeyError(f"no robot with id {robot_id} in this frame")
        return int(hits[0])
