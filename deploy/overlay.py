"""Drawing the arena's state over a camera picture: what an operator looks at."""
from __future__ import annotations

import cv2
import numpy as np

from arena.config import ArenaConfig
from arena.messages import ArenaState, LightCommand
from arena.models import CameraModel
from arena.shapes import outline_on_table

ROBOT_TOP_Z = 0.034

GREEN = (60, 200, 60)
CYAN = (220, 200, 0)
YELLOW = (0, 215, 255)
MAGENTA = (200, 60, 220)
WHITE = (255, 255, 255)


def _poly(img, cam: CameraModel, xy, colour, thickness, scale, closed=True):
    px = cam.project(np.c_[xy, np.zeros(len(xy))]) * scale
    cv2.polylines(img, [np.round(px * 16).astype(np.int32)], closed, colour, thickness, cv2.LINE_AA, shift=4)


def draw_overlay(img: np.ndarray, cam: CameraModel, cfg: ArenaConfig, state: ArenaState,
                 goal_pose=None, command: LightCommand | None = None, text: list[str] | None = None) -> np.ndarray:
    """Robots, parts with their heading, the goal pose, the light and its target.

    ``img`` may be a downscaled copy of the camera frame; the scale is taken
    from its width.
    """
    out = img.copy()
    scale = out.shape[1] / cam.width
    parts_by_id = {p.id: p for p in cfg.parts}
    if goal_pose is not None:
        part = parts_by_id.get(goal_pose[0])
        if part is not None:
            _poly(out, cam, outline_on_table(part, goal_pose[1:]), MAGENTA, 2, scale)
    for ps in state.parts:
        part = parts_by_id.get(ps.id)
        if part is None:
            continue
        _poly(out, cam, outline_on_table(part, (ps.x, ps.y, ps.theta)), GREEN, 2, scale)
        tip = np.array([[ps.x, ps.y], [ps.x + 0.06 * np.cos(ps.theta), ps.y + 0.06 * np.sin(ps.theta)]])
        _poly(out, cam, tip, GREEN, 2, scale, closed=False)
    if state.n_robots:
        px = cam.project(np.c_[state.robot_xy, np.full(state.n_robots, ROBOT_TOP_Z)]) * scale
        r = max(2, int(round(cfg.robots.radius / cam.metres_per_pixel() * scale)))
        for (u, v) in np.round(px).astype(int):
            cv2.circle(out, (u, v), r, CYAN, 1, cv2.LINE_AA)
    if state.light is not None:
        c = cam.project([[state.light.x, state.light.y, 0.0]])[0] * scale
        r = int(round(state.light.radius / cam.metres_per_pixel() * scale))
        cv2.circle(out, tuple(np.round(c).astype(int)), r, YELLOW, 1, cv2.LINE_AA)
    if command is not None:
        c = np.round(cam.project([[command.x, command.y, 0.0]])[0] * scale).astype(int)
        cv2.drawMarker(out, tuple(c), YELLOW, cv2.MARKER_CROSS, 18, 2, cv2.LINE_AA)
    if text:
        # White text on a darkened band stays readable over board and glare alike.
        font, size = cv2.FONT_HERSHEY_SIMPLEX, 0.6
        width = max(cv2.getTextSize(line, font, size, 1)[0][0] for line in text)
        band = out[:12 + 24 * len(text), :width + 24]
        band[:] = (band * 0.35).astype(out.dtype)
        for i, line in enumerate(text):
            cv2.putText(out, line, (12, 24 + 24 * i), font, size, WHITE, 1, cv2.LINE_AA)
    return out
