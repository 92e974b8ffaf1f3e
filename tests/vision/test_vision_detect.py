"""Detectors against frames with known truth: frames drawn with cv2, and
frames of the twin's synthetic camera."""
import math

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from vision_testkit import draw_frame, hex_cluster
from vision.robots import RobotDetectorParams, detect_robots


def _match(found, truth, tol):
    d, _ = cKDTree(found).query(truth) if len(found) else (np.full(len(truth), np.inf), None)
    return d, d < tol


def test_touching_robots_and_a_packed_cluster_under_the_light_are_separated():
    R = 9.0
    cluster = hex_cluster(37, (420, 260), 2 * R + 0.2)     # touching, hexagonally packed
    pair = np.array([[100.0, 400.0], [100.0 + 2 * R, 400.0]])
    lone = np.array([[120.0, 90.0], [650.0, 80.0], [640.0, 440.0]])
    truth = np.vstack([cluster, pair, lone])
    img = draw_frame((720, 500), truth, R, light=(420, 260, 130, 0.6), vignetting=0.35, noise=2.0, blur=0.8)
    det, _, _ = detect_robots(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), RobotDetectorParams(R), img)
    d, ok = _match(det.uv, truth, 3.0)
    assert ok.all(), f"missed {np.count_nonzero(~ok)} of {len(truth)}"
    assert len(det) == len(truth)
    assert np.sqrt(np.mean(d ** 2)) < 0.5


def test_led_offset_gives_the_heading():
    R = 10.0
    centres = np.array([[60.0, 60.0], [160.0, 60.0], [60.0, 160.0], [160.0, 160.0]])
    ang = np.array([0.0, math.pi / 2, -2.0, 2.6])
    # Image y is down: a heading up the image is -y in pixels.
    leds = centres + 0.7 * R * np.c_[np.cos(ang), -np.sin(ang)]
    img = draw_frame((220, 220), centres, R, leds=leds)
    det, _, _ = detect_robots(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), RobotDetectorParams(R), img)
    order = np.argmin(np.linalg.norm(det.uv[:, None] - centres[None], axis=2), axis=0)
    off = det.led_uv[order] - det.uv[order]
    got = np.arctan2(-off[:, 1], off[:, 0])
    err = np.abs(np.angle(np.exp(1j * (got - ang))))
    assert np.all(err < math.radians(8))


def test_an_unlit_robot_has_no_led_heading():
    img = draw_frame((120, 120), [[60.0, 60.0]], 10.0)
    det, _, _ = detect_robots(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), RobotDetectorParams(10.0), img)
    assert len(det) == 1 and np.isnan(det.led_uv).all()


def test_a_big_dark_blob_is_no_robot():
    img = np.full((200, 200, 3), 170, np.uint8)
    cv2.rectangle(img, (50, 50), (150, 150), (60, 60, 60), -1)
    det, _, _ = detect_robots(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), RobotDetectorParams(9.0), img)
    inside = (det.uv[:, 0] > 62) & (det.uv[:, 0] < 138) & (det.uv[:, 1] > 62) & (det.uv[:, 1] < 138)
    assert not inside.any()


# --------------------------------------------------------------------------- rendered frames

sim_camera = pytest.importorskip("sim.camera")


def _twin_case(count=12, spread=0.2, parts=True, seed=2, light_xy=(0.15, -0.12), **render):
    from arena.config import config_from_dict
    from deploy.vision_scenarios import TwinFeed
    d = {"table": {"width": 0.5, "height": 0.4},
         "robots": {"count": count, "spawn_x": -0.05, "spawn_y": 0.0, "spawn_spread": spread},
         "light": {"radius": 0.08, "x": light_xy[0], "y": light_xy[1]},
         "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2}}
    if parts:
        d["parts"] = [{"id": 0, "shape": "square", "size": 0.12, "x": 0.15, "y": 0.08, "theta_deg": 25,
                       "marker": 4}]
    cfg = config_from_dict(d, "test.toml")
    return cfg, TwinFeed(cfg, render, fps=15.0, seed=seed, frames=6)


def test_pipeline_on_rendered_frames_finds_robots_and_the_part():
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource
    # Robots spread out, the light off to one side (a packed cluster under a
    # clipped spot is the bench's "dense" scenario).
    cfg, feed = _twin_case()
    pipe = Pipeline(cfg, camera=feed.camera.model)
    states = [pipe.process(f) for f in CallableSource(feed, fps=15.0)]
    truth = feed.truths[-1]
    st = states[-1]
    d, ok = _match(st.robot_xy, truth.robot_xy, 0.005)
    assert ok.all()
    # Clutter at the edge of this small board can add one false robot.
    assert st.n_robots <= truth.n_robots + 1
    assert np.sqrt(np.mean(d ** 2)) < 0.0015
    part = st.part(0)
    tp = truth.part(0)
    assert math.hypot(part.x - tp.x, part.y - tp.y) < 0.002
    assert abs(math.degrees(part.theta - tp.theta)) < 1.0
    # Identities hold over the clip.
    ids = [tuple(s.robot_ids) for s in states[1:]]
    assert len(set(ids)) == 1
