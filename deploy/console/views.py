"""A snapshot as the page draws it: pixel coordinates at the size of the image sent.

The page knows no camera model; every table-frame point is projected here, on
the console's thread, through the same ``CameraModel`` the tracker uses.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from arena.config import ArenaConfig
from arena.models import CameraModel
from arena.shapes import outline_on_table

from .hub import Snapshot

ROBOT_TOP_Z = 0.034


def _px(cam: CameraModel, xy, scale: float, z: float = 0.0) -> list:
    xy = np.asarray(xy, float).reshape(-1, 2)
    if not len(xy):
        return []
    p = cam.project(np.c_[xy, np.full(len(xy), z)]) * scale
    return np.round(p, 1).tolist()


def encode_frame(frame: np.ndarray, width: int, quality: int = 80) -> tuple[bytes, float]:
    """The camera image scaled to ``width`` pixels across, as JPEG bytes, and the scale used."""
    scale = min(1.0, width / frame.shape[1])
    img = frame
    if scale < 1.0:
        img = cv2.resize(frame, (int(round(frame.shape[1] * scale)), int(round(frame.shape[0] * scale))),
                         interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes(), scale


_REDUCED = {2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4, 8: cv2.IMREAD_REDUCED_COLOR_8}


def decode_reduced(jpeg: bytes, full_width: int, width: int) -> np.ndarray | None:
    """A camera JPEG decoded at 1/2, 1/4 or 1/8 of its size, the smallest still
    at least ``width`` pixels across (libjpeg skips the detail it would throw
    away: a fraction of a full decode, and no resize); None if undecodable.

    Parameters
    ----------
    full_width : int
        The JPEG's width, px.
    width : int
        Width wanted, px.
    """
    k = next((k for k in (8, 4, 2) if full_width / k >= width), 1)
    buf = np.frombuffer(jpeg, np.uint8)
    return cv2.imdecode(buf, _REDUCED[k] if k > 1 else cv2.IMREAD_COLOR)


def snapshot_view(snap: Snapshot, cfg: ArenaConfig, cam: CameraModel, scale: float) -> dict:
    """JSON for one snapshot: the state panel's figures and the overlay in image pixels.

    Parameters
    ----------
    scale : float
        Image pixels per camera pixel of the frame the page gets.
    """
    st = snap.state
    parts_cfg = {p.id: p for p in cfg.parts}
    info = snap.info or {}
    errors = info.get("errors", {}) or {}
    out: dict = {
        "type": "frame",
        "t": round(float(snap.t), 3),
        "seq": int(snap.seq),
        "capture_wall": float(snap.capture_wall),
        # The overlay's own frame, when it is older than the image (shown before tracking).
        "state_capture_wall": None if snap.state_wall is None else float(snap.state_wall),
        "image": {"width": int(round(cam.width * scale)), "height": int(round(cam.height * scale))},
        "phase": info.get("phase", ""),
        "controller": info.get("controller", ""),
        "mode": info.get("mode", ""),
        "choices": info.get("choices", []),
        "heartbeats": info.get("heartbeats", {}),
        "recording": info.get("recording", {"on": False, "file": None}),
        "stale": bool(st.stale) if st is not None else True,
    }
    robots = []
    parts = []
    if st is not None:
        robots = _px(cam, st.robot_xy, scale, ROBOT_TOP_Z)
        for ps in st.parts:
            part = parts_cfg.get(ps.id)
            if part is None:
                continue
            err = errors.get(ps.id) or errors.get(str(ps.id)) or {}
            parts.append({"id": ps.id, "shape": ps.shape,
                          "outline": _px(cam, outline_on_table(part, (ps.x, ps.y, ps.theta)), scale),
                          "x": round(ps.x, 4), "y": round(ps.y, 4), "theta_deg": round(math.degrees(ps.theta), 2),
                          "error_mm": err.get("mm"), "error_deg": err.get("deg")})
    out["robots"] = robots
    out["robots_seen"] = len(robots)
    out["robots_expected"] = int(cfg.robots.count)
    out["robot_radius_px"] = round(cfg.robots.radius / cam.metres_per_pixel() * scale, 2)
    out["parts"] = parts
    goals = []
    for g in info.get("goals", []) or []:
        part = parts_cfg.get(g["part"])
        if part is not None:
            goals.append({"part": g["part"], "current": bool(g.get("current", True)),
                          "outline": _px(cam, outline_on_table(part, (g["x"], g["y"], g["theta"])), scale)})
    out["goals"] = goals
    out["path"] = _px(cam, info.get("path") or np.zeros((0, 2)), scale)
    light = None
    if st is not None and st.light is not None:
        c = _px(cam, [[st.light.x, st.light.y]], scale)[0]
        light = {"center": c, "radius_px": round(st.light.radius / cam.metres_per_pixel() * scale, 1)}
    out["light"] = light
    cmd = snap.command
    out["target"] = None if cmd is None else {
        "px": _px(cam, [[cmd.x, cmd.y]], scale)[0], "x": round(cmd.x, 4), "y": round(cmd.y, 4),
        "intensity": round(cmd.intensity, 3)}
    s = snap.status
    out["light_status"] = None if s is None else {
        "state": s.state, "clamped": bool(s.clamped), "link": s.link, "backend": s.backend, "detail": s.detail,
        "command_age": None if s.command_age is None else round(s.command_age, 3)}
    return out


def pixel_to_table(cam: CameraModel, u: float, v: float, scale: float) -> tuple[float, float]:
    """A click on the page's image (its own pixels) to a point on the table plane, metres."""
    xy = cam.pixel_to_table(np.array([[u / scale, v / scale]]), 0.0)[0]
    return float(xy[0]), float(xy[1])
