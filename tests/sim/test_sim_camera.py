"""The synthetic overhead camera: its frames agree with their ground truth and with the camera model."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from arena import calibfile
from arena.config import PartConfig, config_from_dict
from arena.errors import ConfigError
from arena.models import CameraModel
from sim import render_robots as rr
from sim.camera import SyntheticCamera
from sim.render_options import RenderOptions
from sim.render_parts import marker_corners
from sim.scene import Scene

W, H = 640, 480
TABLE = (1.2, 0.9)


def model(dist=(0, 0, 0, 0, 0), width=W, height=H, **kw) -> CameraModel:
    return CameraModel.overhead(*TABLE, width, height, dist=dist, **kw)


def square(pid=0, marker=3, side=0.15) -> PartConfig:
    return PartConfig(id=pid, shape="square", width=side, height=side, thickness=side, x=0.0, y=0.0, theta=0.0,
                      marker=marker, friction=0.4, density=2.0)


def scene(robots=(), headings=None, parts=(), poses=(), light=(0.0, 0.0), radius=0.15, intensity=0.0,
          led=None, velocity=None, part_velocity=None, profile="gaussian", t=0.0) -> Scene:
    xy = np.asarray(robots, float).reshape(-1, 2)
    n = len(xy)
    p = len(parts)
    return Scene(
        time=t, robot_ids=np.arange(n, dtype=np.int64), robot_xy=xy,
        robot_heading=np.zeros(n) if headings is None else np.asarray(headings, float),
        robot_led=np.zeros((n, 3)) if led is None else np.asarray(led, float).reshape(n, 3),
        robot_velocity=np.zeros((n, 2)) if velocity is None else np.asarray(velocity, float).reshape(n, 2),
        parts=tuple(parts), part_poses=np.asarray(poses, float).reshape(p, 3),
        part_velocity=np.zeros((p, 3)) if part_velocity is None else np.asarray(part_velocity, float).reshape(p, 3),
        light_xy=np.asarray(light, float), light_radius=radius, light_intensity=intensity, light_profile=profile)


def detect_markers(img):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for c, i in zip(corners, ids.ravel())}


def silhouette_centre(gray, top, r, mask=True):
    """Centre of the pixels darker than the board within 1.3 radii of ``top``: the robot's
    outline (its inside is not symmetric: parts, clip, legs, specular spot)."""
    yy, xx = np.mgrid[0:gray.shape[0], 0:gray.shape[1]]
    body = (gray < 0.8 * np.median(gray)) & (np.hypot(xx - top[0], yy - top[1]) < 1.3 * r) & mask
    return np.array([xx[body].mean(), yy[body].mean()])


def zoomed(dist=(0, 0, 0, 0, 0)) -> CameraModel:
    """640 x 480 px over the middle 0.64 m x 0.48 m: markers ~50 px, as on a full-HD arena camera."""
    return model(dist=dist, px_per_m=1000.0)


@pytest.fixture(scope="module")
def clean_cam():
    return SyntheticCamera(model(), RenderOptions.clean(), seed=0)


@pytest.fixture(scope="module")
def real_cam():
    return SyntheticCamera(model(dist=(-0.12, 0.03, 0, 0, 0)), RenderOptions(), seed=0)


def test_truth_agrees_with_camera_model(real_cam):
    robots = [(-0.4, 0.3), (0.1, -0.2), (0.45, 0.35)]
    part = square(marker=7)
    sc = scene(robots, headings=[0.3, -2.0, 1.5], parts=[part], poses=[(0.2, 0.1, 0.4)], light=(0.1, 0.05),
               intensity=1.0)
    img, tr = real_cam.render(sc)
    m = real_cam.model
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    h = real_cam.options.robot_height
    xy = np.asarray(robots)
    np.testing.assert_allclose(tr.robot_top_px, m.project(np.c_[xy, np.full(3, h)]), atol=1e-9)
    np.testing.assert_allclose(tr.robot_px, m.project(np.c_[xy, np.zeros(3)]), atol=1e-9)
    # Robot tops seen at their height: back on the table plane at z = h they land on the robot.
    np.testing.assert_allclose(m.pixel_to_table(tr.robot_top_px, z=h), xy, atol=1e-6)
    fwd = np.c_[np.cos(sc.robot_heading), np.sin(sc.robot_heading)]
    np.testing.assert_allclose(m.pixel_to_table(tr.robot_led_px, z=h), xy + rr.LED_OFFSET * fwd, atol=1e-6)
    corners = marker_corners(part, (0.2, 0.1, 0.4))
    np.testing.assert_allclose(tr.marker_corners_px[0], m.project(np.c_[corners, np.full(4, tr.part_height)]),
                               atol=1e-9)
    assert tr.part_marker_ids.tolist() == [7]
    np.testing.assert_allclose(tr.light_px, m.project([[0.1, 0.05, 0.0]])[0], atol=1e-9)
    assert tr.robot_visible.all()
    assert 7.8 < tr.robot_radius_px.mean() < 8.9  # 16.5 mm at 512 px/m, a little more at 34 mm up


def test_robots_are_dark_rings_where_truth_says(clean_cam):
    # Far off-centre, so that the top (z = 34 mm) and the floor point differ by several pixels.
    robots = [(-0.5, 0.36), (0.5, -0.36), (0.0, 0.0), (0.3, 0.2), (0.3 + 0.033, 0.2)]  # last two touch
    img, tr = clean_cam.render(scene(robots))
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(float)
    board = np.median(gray)
    yy, xx = np.mgrid[0:H, 0:W]
    for i, (top, floor, r) in enumerate(zip(tr.robot_top_px, tr.robot_px, tr.robot_radius_px)):
        d = np.hypot(xx - top[0], yy - top[1])
        # The PCB band around the cell: as dark as real robots' (0.3-0.45 of the board).
        ring = gray[(d > 0.75 * r) & (d < 0.9 * r)]
        assert ring.mean() < 0.5 * board, f"robot {i}: ring not dark ({ring.mean():.0f} vs board {board:.0f})"
        assert gray[(d > 1.6 * r) & (d < 2.0 * r)].mean() > 0.6 * board
        # The outline is centred on the top pixel, not on the floor point.
        nearest = np.argmin([np.hypot(xx - t[0], yy - t[1]) for t in tr.robot_top_px], axis=0)
        c = silhouette_centre(gray, top, r, nearest == i)
        assert np.linalg.norm(c - top) < 0.6, f"robot {i}: outline centre {c} vs top {top}"
    assert np.linalg.norm(tr.robot_top_px[0] - tr.robot_px[0]) > 4  # parallax is visible there


def test_led_shows_the_heading():
    # Dimmed so that nothing saturates: the glow alone (LEDs on minus off) is centred on the LED.
    cam = SyntheticCamera(model(), RenderOptions.clean(led_brightness=0.05), seed=0)
    headings = np.array([0.0, 1.0, 2.5, -2.0])
    robots = [(-0.3, 0.2), (0.2, 0.2), (-0.2, -0.2), (0.25, -0.15)]
    led = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
    img, tr = cam.render(scene(robots, headings=headings, led=led))
    dark, _ = cam.render(scene(robots, headings=headings, led=0 * led))
    glow = img.astype(float) - dark
    for i in range(4):
        x, y = np.rint(tr.robot_led_px[i]).astype(int)
        r = int(math.ceil(tr.robot_radius_px[i]))
        w = glow[y - r:y + r + 1, x - r:x + r + 1] @ tr.robot_led[i][::-1]  # BGR
        w = np.clip(w - 0.2 * w.max(), 0, None)
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        found = np.array([x + (xx * w).sum() / w.sum(), y + (yy * w).sum() / w.sum()])
        assert np.linalg.norm(found - tr.robot_led_px[i]) < 0.5
        d = tr.robot_led_px[i] - tr.robot_top_px[i]
        # Image y points down, table y up: the image direction of the LED is the heading mirrored.
        assert abs(math.remainder(math.atan2(-d[1], d[0]) - headings[i], 2 * math.pi)) < 1e-6


@pytest.mark.parametrize("opts", [RenderOptions.clean(), RenderOptions(noise_sigma=3.0, jpeg_quality=85)],
                         ids=["clean", "noisy-jpeg"])
def test_aruco_marker_detected_where_truth_says(opts):
    cam = SyntheticCamera(zoomed(dist=(-0.12, 0.03, 0, 0, 0)), opts, seed=3)
    parts = [square(0, marker=3), square(1, marker=11, side=0.12), square(2, marker=None)]
    sc = scene(parts=parts, poses=[(-0.16, 0.1, 0.5), (0.18, -0.12, -1.2), (0.15, 0.14, 0.0)])
    img, tr = cam.render(sc)
    found = detect_markers(img)
    assert set(found) == {3, 11}
    for i, mid in enumerate(tr.part_marker_ids):
        if mid < 0:
            assert np.isnan(tr.marker_corners_px[i]).all()
            continue
        e = found[int(mid)] - tr.marker_corners_px[i]
        clean = opts.noise_sigma == 0
        # ArUco's sub-pixel corners are biased by up to ~0.25 px on rotated markers (the same on
        # markers warped by render_plane); their mean is not.
        assert np.linalg.norm(e, axis=1).max() < (0.6 if clean else 0.9), f"marker {mid}: corners off by {e}"
        assert np.linalg.norm(e.mean(0)) < (0.15 if clean else 0.25), f"marker {mid}: centre off by {e.mean(0)}"


def test_unmarked_parts_option():
    cam = SyntheticCamera(model(), RenderOptions.clean(marked_parts=False), seed=0)
    img, tr = cam.render(scene(parts=[square(0, marker=3)], poses=[(0.0, 0.0, 0.0)]))
    assert detect_markers(img) == {}
    assert tr.part_marker_ids.tolist() == [-1]
    # The part is still there: its face differs from the board.
    x, y = np.rint(tr.part_px[0]).astype(int)
    assert np.abs(img[y, x].astype(int) - img[20, 20].astype(int)).sum() > 60


@pytest.mark.parametrize("profile", ["gaussian", "flat", "cone"])
def test_light_spot_brightens_what_it_falls_on(clean_cam, profile):
    robots = [(-0.2, 0.0)]
    dark, _ = clean_cam.render(scene(robots, light=(-0.2, 0.0), intensity=0.0, profile=profile))
    lit, tr = clean_cam.render(scene(robots, light=(-0.2, 0.0), intensity=0.6, radius=0.12, profile=profile))
    g0 = cv2.cvtColor(dark, cv2.COLOR_BGR2GRAY).astype(float)
    g1 = cv2.cvtColor(lit, cv2.COLOR_BGR2GRAY).astype(float)
    yy, xx = np.mgrid[0:H, 0:W]
    d = np.hypot(xx - tr.light_px[0], yy - tr.light_px[1])
    near = (d > 1.5 * tr.robot_radius_px[0]) & (d < 0.4 * tr.light_radius_px)
    far = d > 2.0 * tr.light_radius_px
    assert g1[near].mean() > 1.15 * g0[near].mean()
    assert np.abs(g1[far] - g0[far]).max() <= 1
    # The robot under the spot is lit too, but stays dark.
    top = tr.robot_top_px[0]
    ring = (np.hypot(xx - top[0], yy - top[1]) > 0.75 * tr.robot_radius_px[0]) & \
        (np.hypot(xx - top[0], yy - top[1]) < 0.9 * tr.robot_radius_px[0])
    assert g0[ring].mean() < g1[ring].mean() < 0.5 * g1[near].mean()
    # Brightest where the truth puts the spot centre (smoothed board, robot masked out).
    diff = cv2.GaussianBlur(g1 - g0, (0, 0), 3)
    diff[np.hypot(xx - top[0], yy - top[1]) < 2.5 * tr.robot_radius_px[0]] = 0
    if profile != "flat":
        ratio = diff / np.maximum(g0, 1)
        py, px = np.unravel_index(np.argmax(np.where(d < 0.6 * tr.light_radius_px, ratio, 0)), ratio.shape)
        assert np.hypot(px - tr.light_px[0], py - tr.light_px[1]) < 0.35 * tr.light_radius_px


def test_same_seed_same_frames_other_seed_other_noise():
    sc = scene([(0.0, 0.0), (0.2, 0.1)], parts=[square()], poses=[(-0.2, 0.0, 0.3)], intensity=1.0)
    a = SyntheticCamera(model(), RenderOptions(), seed=5)
    b = SyntheticCamera(model(), RenderOptions(), seed=5)
    c = SyntheticCamera(model(), RenderOptions(), seed=6)
    fa = [a.render(sc)[0] for _ in range(3)]
    fb = [b.render(sc)[0] for _ in range(3)]
    assert all(np.array_equal(x, y) for x, y in zip(fa, fb))
    assert not np.array_equal(fa[0], fa[1])  # fresh sensor noise every frame
    assert not np.array_equal(fa[0], c.render(sc)[0])


def test_distortion_moves_points_as_the_model_says():
    dist = (-0.8, 0.3, 0.0, 0.0, 0.0)
    part = square(0, marker=5, side=0.12)
    sc = scene([(0.27, -0.19)], parts=[part], poses=[(-0.22, 0.15, 0.2)])
    on = SyntheticCamera(zoomed(dist=dist), RenderOptions.clean(), seed=0)
    off = SyntheticCamera(zoomed(dist=dist), RenderOptions.clean(distortion=False), seed=0)
    assert not np.any(off.model.dist)
    img_on, tr_on = on.render(sc)
    img_off, tr_off = off.render(sc)
    want_shift = tr_on.marker_corners_px[0] - tr_off.marker_corners_px[0]
    assert np.abs(want_shift).max() > 5  # the lens visibly moves the corner region
    got_on, got_off = detect_markers(img_on)[5], detect_markers(img_off)[5]
    np.testing.assert_allclose((got_on - got_off).mean(0), want_shift.mean(0), atol=0.1)
    np.testing.assert_allclose(got_on - got_off, want_shift, atol=0.4)
    np.testing.assert_allclose(got_on, on.model.project(np.c_[marker_corners(part, sc.part_poses[0]),
                                                              np.full(4, tr_on.part_height)]), atol=0.3)
    # Robots move with the lens too.
    for img, tr in ((img_on, tr_on), (img_off, tr_off)):
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(float)
        top = tr.robot_top_px[0]
        assert np.linalg.norm(silhouette_centre(gray, top, tr.robot_radius_px[0]) - top) < 0.6
    assert np.linalg.norm(tr_on.robot_top_px[0] - tr_off.robot_top_px[0]) > 3


def test_render_plane_chessboard_corners_follow_the_model():
    m = model(dist=(-0.15, 0.04, 0.0, 0.0, 0.0))
    cam = SyntheticCamera(m, RenderOptions.clean(), seed=0)
    sq, nx, ny = 0.05, 9, 7  # squares; inner corners (nx - 1) x (ny - 1)
    k = 40  # texture pixels per square
    tex = np.kron((np.indices((ny, nx)).sum(0) % 2) * 255, np.ones((k, k))).astype(np.uint8)
    tex = cv2.copyMakeBorder(tex, k, k, k, k, cv2.BORDER_CONSTANT, value=255)
    origin = np.array([-0.5, 0.38])  # table position of the texture's top-left corner (pixel edge)
    s = sq / k
    T = np.array([[s, 0, origin[0] + 0.5 * s], [0, -s, origin[1] - 0.5 * s], [0, 0, 1]])
    img, cov = cam.render_plane(tex, T, z=0.002)
    assert img.shape == (H, W) and cov.max() == pytest.approx(1.0, abs=1e-3)
    ok, corners = cv2.findChessboardCornersSB(img, (nx - 1, ny - 1), flags=cv2.CALIB_CB_ACCURACY)
    assert ok
    gx, gy = np.meshgrid(np.arange(1, nx), np.arange(1, ny))
    table = np.c_[origin[0] + (gx.ravel() + 1) * sq, origin[1] - (gy.ravel() + 1) * sq, np.full(gx.size, 0.002)]
    want = m.project(table)
    got = corners.reshape(-1, 2)
    # The detector may start from either end of the board.
    if np.linalg.norm(got[0] - want[0]) > np.linalg.norm(got[0] - want[-1]):
        got = got[::-1]
    assert np.abs(got - want).max() < 0.15


def test_robots_at_and_beyond_the_image_border_and_moving():
    cam = SyntheticCamera(model(), RenderOptions.clean(motion_blur=True, exposure=0.05), seed=0)
    m = cam.model
    edge = m.pixel_to_table([[2.0, 240.0]], z=0.034)[0]
    sc = scene([edge, (5.0, 5.0), (0.0, 0.0), (0.2, 0.0)], velocity=[(0, 0), (0, 0), (0, 0), (0.5, 0.0)])
    img, tr = cam.render(sc)
    assert tr.robot_visible.tolist() == [True, False, True, True]
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(float)
    yy, xx = np.mgrid[0:H, 0:W]
    d = np.hypot(xx - tr.robot_top_px[0, 0], yy - tr.robot_top_px[0, 1])
    ring = (d > 0.75 * tr.robot_radius_px[0]) & (d < 0.9 * tr.robot_radius_px[0])
    assert gray[ring].mean() < 0.5 * np.median(gray)
    # The moving robot (2.5 cm, 13 px, during the exposure) is smeared along x, the still one is not.
    def width(row, x0):
        return int((row[x0 - 40:x0 + 40] < 0.9 * np.median(gray)).sum())
    still = np.rint(tr.robot_top_px[2]).astype(int)
    fast = np.rint(tr.robot_top_px[3]).astype(int)
    assert width(gray[fast[1]], fast[0]) > width(gray[still[1]], still[0]) + 6


def test_from_config_and_calibration_file(tmp_path):
    cfg = config_from_dict({"camera": {"width": 320, "height": 240, "distortion": [-0.1, 0.01, 0, 0, 0]},
                            "render": {"noise_sigma": 0.0, "jpeg_quality": 70, "clutter": False}}, "arena.toml")
    cam = SyntheticCamera.from_config(cfg, seed=1)
    assert (cam.width, cam.height) == (320, 240)
    assert cam.options.jpeg_quality == 70 and cam.options.noise_sigma == 0.0
    np.testing.assert_allclose(cam.model.dist, [-0.1, 0.01, 0, 0, 0])
    img, _ = cam.render(scene([(0.0, 0.0)]))
    assert img.shape == (240, 320, 3)
    calib = model(width=400, height=300, yaw=0.05)
    calibfile.save(tmp_path / "cam.json", calib)
    (tmp_path / "arena.toml").write_text('[camera]\ncalibration = "cam.json"\n')
    from arena.config import load_config
    cam2 = SyntheticCamera.from_config(load_config(tmp_path / "arena.toml"))
    assert (cam2.width, cam2.height) == (400, 300)
    np.testing.assert_allclose(cam2.model.rvec, calib.rvec)


@pytest.mark.parametrize("render, key", [({"noise_sigmaa": 1.0}, "render.noise_sigmaa"),
                                         ({"vignetting": 2.0}, "render.vignetting"),
                                         ({"jpeg_quality": "high"}, "render.jpeg_quality"),
                                         ({"shadows": 1}, "render.shadows")])
def test_render_section_errors_name_the_key(render, key):
    cfg = config_from_dict({"render": render}, "arena.toml")
    with pytest.raises(ConfigError) as e:
        RenderOptions.from_config(cfg)
    assert e.value.key == key and "arena.toml" in str(e.value)


def test_parts_that_stay_put_are_reused_and_frames_match_a_fresh_render():
    """Still parts are drawn once and reused; every frame equals a camera's first render of
    that scene, also when a moving part touches a still one drawn after it, or a part leaves."""
    opts = RenderOptions(noise_sigma=0.0)
    a, b, c = square(0, marker=1, side=0.12), square(1, marker=2, side=0.1), square(2, marker=None, side=0.08)
    still_b, still_c = (0.0, 0.0, 0.4), (0.4, -0.3, 0.0)
    frames = [((a, b, c), [(-0.4, 0.2, 0.0), still_b, still_c], [(0.0, 0.0, 0.0)] * 3)] * 3
    for k in range(4):  # part 0 pushed against part 1 (drawn after it), then still there
        x = -0.25 + 0.07 * min(k, 2)
        v = (0.05, 0.0, 0.1) if k < 3 else (0.0, 0.0, 0.0)
        frames.append(((a, b, c), [(x, 0.05, 0.1 * k), still_b, still_c], [v, (0, 0, 0), (0, 0, 0)]))
    frames += [frames[-1]] * 2 + [((a, c), [(-0.11, 0.05, 0.2), still_c], [(0.0, 0.0, 0.0)] * 2)] * 3
    cam = SyntheticCamera(model(dist=(-0.05, 0.01, 0, 0, 0)), opts, seed=3)
    used_base = False
    for parts, poses, vel in frames:
        sc = scene(parts=parts, poses=poses, part_velocity=vel, light=(-0.1, 0.0), intensity=1.0)
        got = cam.render(sc)[0]
        used_base |= cam._base is not None and len(cam._base[0]) > 0
        want = SyntheticCamera(model(dist=(-0.05, 0.01, 0, 0, 0)), opts, seed=3).render(sc)[0]
        assert np.array_equal(got, want)
    assert used_base


def test_a_still_part_drawn_after_a_redrawn_one_keeps_its_place_in_the_order():
    """Part 0 moves; part 1, still, overlaps it and so is drawn afresh after it;
    part 2, still and overlapping only part 1, must still be drawn after part 1."""
    opts = RenderOptions(noise_sigma=0.0)
    a, b, c = square(0, marker=1, side=0.1), square(1, marker=2, side=0.1), square(2, marker=None, side=0.1)
    still_b, still_c = (0.0, 0.0, 0.0), (0.07, 0.03, 0.3)
    cam = SyntheticCamera(model(), opts, seed=3)
    for k in range(5):
        poses = [(-0.1 + 0.005 * k, -0.02, 0.0), still_b, still_c]
        vel = [(0.05, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
        sc = scene(parts=(a, b, c), poses=poses, part_velocity=vel, light=(0.0, 0.0), intensity=1.0)
        got = cam.render(sc)[0]
        want = SyntheticCamera(model(), opts, seed=3).render(sc)[0]
        assert np.array_equal(got, want), k
