"""Detectors against frames with known truth: frames drawn with cv2, and
frames of the twin's synthetic camera."""
import math

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from vision_testkit import draw_frame, hex_cluster, part_scene
from vision.light import LightDetector, profile
from vision.robots import RobotDetectorParams, detect_robots


def _match(found, truth, tol):
    d, _ = cKDTree(found).query(truth) if len(found) else (np.full(len(truth), np.inf), None)
    return d, d < tol


def _detect(img, R, **kw):
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return detect_robots(grey.astype(np.float32), grey, RobotDetectorParams(R, **kw), img)


def test_touching_robots_and_a_packed_cluster_under_the_light_are_separated():
    R = 9.0
    cluster = hex_cluster(37, (420, 260), 2 * R + 0.2)     # touching, hexagonally packed
    pair = np.array([[100.0, 400.0], [100.0 + 2 * R, 400.0]])
    lone = np.array([[120.0, 90.0], [650.0, 80.0], [640.0, 440.0]])
    truth = np.vstack([cluster, pair, lone])
    # A bright spot on the cluster: the board clips, the robots do not.
    img = draw_frame((720, 500), truth, R, light=(420, 260, 130, 0.8), vignetting=0.35, noise=2.0, blur=0.8)
    det = _detect(img, R)
    d, ok = _match(det.uv, truth, 3.0)
    assert ok.all(), f"missed {np.count_nonzero(~ok)} of {len(truth)}"
    assert len(det) == len(truth)
    assert np.sqrt(np.mean(d ** 2)) < 0.3
    assert det.fitted.all()


def test_centres_are_sub_pixel_at_random_phases():
    R = 8.0
    rng = np.random.default_rng(4)
    truth = np.array([[40.0 + 45 * i, 40.0 + 45 * j] for i in range(5) for j in range(4)])
    truth += rng.uniform(-0.5, 0.5, truth.shape)
    det = _detect(draw_frame((260, 210), truth, R, noise=1.0, blur=0.6), R)
    d, ok = _match(det.uv, truth, 2.0)
    assert ok.all() and len(det) == len(truth)
    assert np.sqrt(np.mean(d ** 2)) < 0.15


def test_led_offset_gives_the_heading():
    R = 10.0
    centres = np.array([[60.0, 60.0], [160.0, 60.0], [60.0, 160.0], [160.0, 160.0]])
    ang = np.array([0.0, math.pi / 2, -2.0, 2.6])
    # Image y is down: a heading up the image is -y in pixels.
    leds = centres + 0.85 * R * np.c_[np.cos(ang), -np.sin(ang)]
    img = draw_frame((220, 220), centres, R, leds=leds)
    det = _detect(img, R)
    order = np.argmin(np.linalg.norm(det.uv[:, None] - centres[None], axis=2), axis=0)
    off = det.led_uv[order] - det.uv[order]
    got = np.arctan2(-off[:, 1], off[:, 0])
    err = np.abs(np.angle(np.exp(1j * (got - ang))))
    assert np.all(err < math.radians(8))


def test_an_unlit_robot_has_no_led_heading():
    det = _detect(draw_frame((120, 120), [[60.0, 60.0]], 10.0), 10.0)
    assert len(det) == 1 and np.isnan(det.led_uv).all()


def test_a_big_dark_blob_and_a_cable_loop_are_no_robots_but_a_plain_dark_disc_is():
    # A robot is a round dark body of the right size, whatever is on top of
    # it: a plain dark disc qualifies, a box does not, nor a ring of cable
    # with board inside it.
    img = np.full((200, 320, 3), 170, np.uint8)
    cv2.rectangle(img, (50, 50), (150, 150), (60, 60, 60), -1)
    cv2.circle(img, (210, 100), 9, (40, 40, 40), -1, cv2.LINE_AA)
    cv2.circle(img, (270, 100), 9, (30, 30, 30), 1, cv2.LINE_AA)
    det = _detect(img, 9.0)
    assert len(det) == 1 and np.hypot(*(det.uv[0] - [210, 100])) < 0.5


def test_gaussian_spot_fit_ignores_a_covered_centre():
    # The lamp's gain on a grid of table points, its middle hidden (a cluster).
    xs = np.linspace(-0.6, 0.6, 121)
    gx, gy = np.meshgrid(xs, xs * 0.75)
    xy = np.stack([gx, gy], -1)
    c, r, A = np.array([0.12, -0.05]), 0.15, 0.5
    d = np.hypot(gx - c[0], gy - c[1])
    rng = np.random.default_rng(0)
    gain = 1 + A * profile("gaussian", d, r) + rng.normal(0, 0.005, d.shape)
    valid = d > 0.6 * r
    det = LightDetector("gaussian", 0.15, 1.2, 0.9)
    obs = det.detect(gain, xy, valid)
    assert obs is not None
    assert math.hypot(obs.x - c[0], obs.y - c[1]) < 0.003
    assert abs(obs.radius - r) < 0.01 and abs(obs.intensity - A) < 0.05


@pytest.mark.parametrize("kind", ["cone", "flat"])
def test_cone_and_flat_spots_are_fitted_on_their_half_level(kind):
    xs = np.linspace(-0.6, 0.6, 121)
    gx, gy = np.meshgrid(xs, xs * 0.75)
    c, r = np.array([-0.2, 0.1]), 0.18
    d = np.hypot(gx - c[0], gy - c[1])
    gain = 1 + 0.6 * profile(kind, d, r)
    obs = LightDetector(kind, 0.18, 1.2, 0.9).detect(gain, np.stack([gx, gy], -1), np.ones_like(d, bool))
    assert obs is not None and math.hypot(obs.x - c[0], obs.y - c[1]) < 0.004
    assert abs(obs.radius - r) < 0.02


def test_outline_fit_recovers_the_pose_of_a_T_with_a_robot_in_the_way():
    from arena.config import config_from_dict
    from arena.shapes import outline_on_table
    from vision.outline import fit_outline
    part = config_from_dict({"parts": [{"id": 0, "shape": "T", "width": 0.15, "height": 0.12, "thickness": 0.04,
                                        "x": 0.0, "y": 0.0}]}, "a.toml").parts[0]
    true = np.array([0.1, -0.05, 0.4])
    o = outline_on_table(part, true)
    t = np.linspace(0, 1, 40, endpoint=False)[:, None]
    pts = np.concatenate([a + (b - a) * t for a, b in zip(o, np.roll(o, -1, axis=0))])
    rng = np.random.default_rng(0)
    pts = pts + rng.normal(0, 0.0004, pts.shape)
    # A robot pressed against one edge bends 10 % of the boundary outward.
    k = rng.choice(len(pts), len(pts) // 10, replace=False)
    pts[k] += 0.012
    pose, frac, rms = fit_outline(part, true + [0.01, -0.008, 0.08], pts)
    assert np.hypot(*(pose[:2] - true[:2])) < 0.0005
    assert abs(pose[2] - true[2]) < np.radians(0.3)
    assert frac > 0.85


@pytest.mark.parametrize("shape", ["L", "T"])
def test_parts_without_markers_are_tracked_by_their_outline(shape):
    from arena.config import config_from_dict
    from deploy.vision_scenarios import TwinFeed
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource
    d = part_scene({"id": 0, "shape": shape, "width": 0.15, "height": 0.12, "thickness": 0.04, "x": 0.12,
                    "y": 0.06, "theta_deg": 25, "marked": False})
    cfg = config_from_dict(d, "t.toml")
    feed = TwinFeed(cfg, {}, fps=15.0, seed=2, frames=4)
    # The part is not where the config says: the fit pulls it in.
    feed.twin.place_part(0, 0.125, 0.056, math.radians(27))
    pipe = Pipeline(cfg, camera=feed.camera.model)
    pipe.learn_background(feed.reference(1))
    st = [pipe.process(f) for f in CallableSource(feed, fps=15.0)][-1]
    assert pipe.stats.errors == 0, pipe.stats.last_error
    tp, sp = feed.truths[-1].part(0), st.part(0)
    assert math.hypot(sp.x - tp.x, sp.y - tp.y) < 0.002
    assert abs(math.degrees(sp.theta - tp.theta)) < 1.0
    assert not pipe.outlines.hidden


def test_no_spot_means_no_light():
    xs = np.linspace(-0.6, 0.6, 61)
    gx, gy = np.meshgrid(xs, xs)
    gain = 1 + np.random.default_rng(1).normal(0, 0.01, gx.shape)
    assert LightDetector("gaussian", 0.15, 1.2, 1.2).detect(gain, np.stack([gx, gy], -1),
                                                             np.ones_like(gx, bool)) is None


# --------------------------------------------------------------------------- rendered frames



def _twin_case(count=12, spread=0.2, parts=True, seed=2, light_xy=(0.15, -0.12), light=None, frames=6,
               **render):
    from arena.config import config_from_dict
    from deploy.vision_scenarios import TwinFeed
    li = {"radius": 0.08, "x": light_xy[0], "y": light_xy[1]}
    li.update(light or {})
    d = {"table": {"width": 0.5, "height": 0.4},
         "robots": {"count": count, "spawn_x": -0.05, "spawn_y": 0.0, "spawn_spread": spread},
         "light": li,
         "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2}}
    if parts:
        d["parts"] = [{"id": 0, "shape": "square", "size": 0.12, "x": 0.15, "y": 0.08, "theta_deg": 25,
                       "marker": 4}]
    cfg = config_from_dict(d, "test.toml")
    return cfg, TwinFeed(cfg, render, fps=15.0, seed=seed, frames=frames)


def test_pipeline_on_rendered_frames_finds_robots_the_part_and_the_light():
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource
    cfg, feed = _twin_case()
    pipe = Pipeline(cfg, camera=feed.camera.model)
    pipe.learn_background(feed.reference(2))
    states = [pipe.process(f) for f in CallableSource(feed, fps=15.0)]
    assert pipe.stats.errors == 0, pipe.stats.last_error
    truth = feed.truths[-1]
    st = states[-1]
    d, ok = _match(st.robot_xy, truth.robot_xy, 0.005)
    assert ok.all() and st.n_robots == truth.n_robots
    assert np.sqrt(np.mean(d ** 2)) < 0.0006
    part = st.part(0)
    tp = truth.part(0)
    assert math.hypot(part.x - tp.x, part.y - tp.y) < 0.002
    assert abs(math.degrees(part.theta - tp.theta)) < 1.0
    assert st.light is not None
    assert math.hypot(st.light.x - truth.light.x, st.light.y - truth.light.y) < 0.003
    # Headings from the LEDs.
    i = np.argmin(np.linalg.norm(truth.robot_xy[:, None] - st.robot_xy[None], axis=2), axis=1)
    err = np.abs(np.angle(np.exp(1j * (st.robot_heading[i] - truth.robot_heading))))
    assert np.median(np.degrees(err)) < 5
    # Identities hold over the clip.
    ids = [tuple(s.robot_ids) for s in states[1:]]
    assert len(set(ids)) == 1


def test_learned_board_paints_over_the_robots_in_the_reference():
    from vision.pipeline import Pipeline
    cfg, feed = _twin_case(parts=False)
    pipe = Pipeline(cfg, camera=feed.camera.model)
    pipe.learn_background(feed.reference(1))
    board = pipe.background.board
    img, _, truth = feed()
    # Where the robots stand, the learned board is as bright as the board around.
    uv = pipe.det_map.camera_to_work(truth.robot_top_px)
    vals = board[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]
    assert np.all(vals > 0.85 * np.median(board))


def test_dense_cluster_under_a_clipping_spot_is_fully_found():
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource
    # 30 robots packed under a spot bright enough to clip the board.
    cfg, feed = _twin_case(count=30, spread=0.05, parts=False, light_xy=(-0.05, 0.0),
                           light={"radius": 0.1}, frames=3, light_gain=0.9)
    feed.twin.advance(6.0)
    pipe = Pipeline(cfg, camera=feed.camera.model)
    pipe.learn_background(feed.reference(1))
    st = [pipe.process(f) for f in CallableSource(feed, fps=15.0)][-1]
    truth = feed.truths[-1]
    d, ok = _match(st.robot_xy, truth.robot_xy, 0.005)
    # The twin's real-robot look: grey PCBs, glossy cells that clip under the spot, LEDs spilling
    # onto the neighbours' rims. Every robot is found, none is invented, centres within a millimetre.
    assert ok.all() and st.n_robots == truth.n_robots, f"{int(ok.sum())}/{len(ok)} found, {st.n_robots} reported"
    assert float(np.sqrt(np.mean(d ** 2))) < 0.001


def test_a_robot_on_the_marker_keeps_the_part_at_its_last_pose():
    from vision.pipeline import Pipeline
    from vision.sources import Frame
    cfg, feed = _twin_case(count=3)
    pipe = Pipeline(cfg, camera=feed.camera.model)
    img, t, truth = feed()
    st = pipe.process(Frame(img, t, 0))
    before = st.part(0)
    assert not pipe.parts.hidden
    # Cover the marker with a dark disc (a robot parked on it).
    c = truth.marker_corners_px[0].mean(axis=0)
    cv2.circle(img, (int(c[0]), int(c[1])), 40, (20, 20, 20), -1)
    st = pipe.process(Frame(img, t + 0.1, 1))
    assert pipe.parts.hidden == {0} and pipe.hidden_parts == {0}
    assert st.part(0) == before


def test_the_gap_between_three_robots_is_no_robot():
    R = 10.0
    # Three robots around a gap as wide as a robot: a bright middle ringed by dark PCB.
    c = np.array([120.0, 110.0])
    ang = np.radians([90, 210, 330])
    truth = c + 2.05 * R * np.c_[np.cos(ang), np.sin(ang)]
    det = _detect(draw_frame((240, 220), truth, R, noise=1.0, blur=0.6), R)
    d, ok = _match(det.uv, truth, 2.0)
    assert ok.all() and len(det) == 3


def test_light_under_a_cluster_is_read_off_the_robot_tops():
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource
    # The whole spot falls on a packed cluster: no bare board in it.
    cfg, feed = _twin_case(count=30, spread=0.05, parts=False, light_xy=(-0.05, 0.0),
                           light={"radius": 0.07}, frames=4)
    feed.twin.advance(6.0)
    pipe = Pipeline(cfg, camera=feed.camera.model)
    pipe.learn_background(feed.reference(1))
    st = [pipe.process(f) for f in CallableSource(feed, fps=15.0)][-1]
    t = feed.truths[-1].light
    assert st.light is not None
    assert math.hypot(st.light.x - t.x, st.light.y - t.y) < 0.003


def test_bad_and_frozen_frames_give_the_last_state_marked_stale():
    from vision.pipeline import Pipeline
    from vision.sources import Frame
    cfg, feed = _twin_case(count=4, parts=False)
    pipe = Pipeline(cfg, camera=feed.camera.model)
    img, t, _ = feed()
    good = pipe.process(Frame(img, t, 0))
    assert not good.stale and good.n_robots == 4
    frozen = pipe.process(Frame(img, t + 0.1, 1, frozen=True))
    assert frozen.stale and np.array_equal(frozen.robot_xy, good.robot_xy)
    wrong = pipe.process(Frame(img[:100, :100], t + 0.2, 2))
    assert wrong.stale and pipe.stats.errors == 1 and "camera model" in pipe.stats.last_error
    again = pipe.process(Frame(img, t + 0.3, 3))
    assert not again.stale and again.n_robots == 4


def test_running_board_update_follows_a_change_in_room_light():
    from vision.background import BackgroundModel
    bg = BackgroundModel((40, 60), 1, rate=0.2)
    true = np.full((40, 60), 180.0, np.float32)
    bg.set(true * 0.93, "learned")
    exclude = np.zeros((40, 60), np.uint8)
    exclude[10:20, 10:20] = 1              # a robot sits here
    for _ in range(25):
        bg.update(true.astype(np.uint8), 1.0, exclude)
    free = exclude == 0
    assert np.allclose(bg.board[free], 180.0, atol=1.0)
    assert np.allclose(bg.board[~free], 180.0 * 0.93, atol=0.5)
    assert bg.light_board.shape == (20, 30)


def test_spot_seen_only_on_part_of_its_flank_is_centred_despite_the_painted_in_board():
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource
    from vision_testkit import hex_cluster
    # The board is learned with robots standing in the room's glare around
    # the spot: painted in there it misses the glare's curvature and the rims
    # of the robots' shadows, a few per cent of false lamp gain once they
    # leave. They park aside, the board is seen bare, then they pack the
    # spot's core and the table edge cuts its flank: the fit rests on a thin
    # partial ring next to those places.
    c = (0.1, 0.0)
    cfg, feed = _twin_case(count=12, spread=0.0, parts=False, light_xy=c, light={"radius": 0.1}, frames=0,
                           vignetting=0.75, illumination_gradient=0.35, glare=0.45)
    a = np.linspace(0.55 * np.pi, 1.45 * np.pi, 8)
    d = np.where(np.arange(8) % 2 == 0, 0.11, 0.16)
    park = np.c_[np.repeat([-0.21, -0.16], 6), np.tile(np.linspace(-0.15, 0.15, 6), 2)]
    feed.twin.place_robots(np.r_[np.c_[c[0] + d * np.cos(a), c[1] + d * np.sin(a)], park[:4]])
    feed.twin.place_light(*c)
    pipe = Pipeline(cfg, camera=feed.camera.model)
    pipe.learn_background(feed.reference(1))
    feed.twin.place_robots(park)
    feed.frames = 44
    for f in CallableSource(feed, fps=15.0):
        pipe.process(f)
    feed.twin.place_robots(hex_cluster(12, c, 0.0345))
    feed.frames += 4
    states = [pipe.process(f) for f in CallableSource(feed, fps=15.0)]
    assert pipe.stats.errors == 0, pipe.stats.last_error
    for st, t in zip(states, feed.truths[-4:]):
        assert st.light is not None
        assert math.hypot(st.light.x - t.light.x, st.light.y - t.light.y) < 0.003


def test_painted_in_board_is_replaced_at_first_clean_sight_and_the_rest_blends_slowly():
    from vision.background import BackgroundModel
    bg = BackgroundModel((8, 8), 1, rate=0.05)
    guess = np.zeros((8, 8), np.uint8)
    guess[2:4, 2:4] = 1
    bg.set(np.full((8, 8), 100.0), "learned", guess)
    seen = np.full((8, 8), 105.0, np.float32)
    bg.update(seen, 1.0, None)
    assert np.allclose(bg.board[2:4, 2:4], 105.0)
    assert np.allclose(bg.board[guess == 0], 100.25)
    # Replaced once: from then on those pixels blend like the others.
    bg.update(np.full((8, 8), 110.0, np.float32), 1.0, None)
    assert np.allclose(bg.board[2:4, 2:4], 105.25)


def test_a_painted_in_guess_far_off_the_board_is_replaced_and_a_bare_pixel_far_off_is_not():
    from vision.background import BackgroundModel
    bg = BackgroundModel((8, 8), 1, rate=0.05)
    guess = np.zeros((8, 8), np.uint8)
    guess[2:4, 2:4] = 1
    bg.set(np.full((8, 8), 100.0), "learned", guess)
    # A bright speck of a pattern under a robot at start-up: 28 % over the
    # guess. Elsewhere the same step is a shadow or a robot the mask missed.
    bg.update(np.full((8, 8), 128.0, np.float32), 1.0, None)
    assert np.allclose(bg.board[2:4, 2:4], 128.0)
    assert np.allclose(bg.board[guess == 0], 100.0)


def test_a_few_bright_cells_far_out_on_the_flank_do_not_move_the_spot():
    h, w = 60, 80
    ys, xs = np.mgrid[0:h, 0:w]
    xy = np.dstack([(xs - w / 2) * 0.01, (ys - h / 2) * 0.01]).astype(np.float32)
    d = np.hypot(xy[..., 0] - 0.02, xy[..., 1] + 0.01)
    gain = (1.0 + 0.5 * profile("gaussian", d, 0.12)).astype(np.float32)
    valid = d > 0.06                       # the core clipped, as under a bright lamp
    # Bright patches the board model lacks, a spot's radius and more away.
    for u, v in ((6, 30), (72, 50), (70, 6)):
        gain[v:v + 3, u:u + 3] = 1.25
    det = LightDetector("gaussian", 0.12, w * 0.01, h * 0.01)
    det.detect(gain, xy, valid)            # the first sight: the whole board
    obs = det.detect(gain, xy, valid)
    assert obs is not None
    assert math.hypot(obs.x - 0.02, obs.y + 0.01) < 0.003, obs


def test_painted_in_board_missing_a_patterns_specks_does_not_pull_the_spot():
    # Robots cover the spot's middle; where others stood at start-up the
    # board was painted in and misses a projected pattern's bright specks:
    # they read as lamp gain on the spot's flank unless those cells weigh little.
    xs = np.linspace(-0.6, 0.6, 121)
    gx, gy = np.meshgrid(xs, xs * 0.75)
    xy = np.stack([gx, gy], -1)
    d = np.hypot(gx, gy)
    rng = np.random.default_rng(0)
    guess = np.hypot(gx - 0.15, gy - 0.05) < 0.08
    gain = (1 + 0.5 * profile("gaussian", d, 0.15) + rng.normal(0, 0.003, d.shape)
            + np.where(guess & (rng.random(d.shape) < 0.5), 0.25, 0.0))
    valid = d > 0.075
    errs = {}
    for name, weight in (("plain", None), ("weighted", np.where(guess, 0.01, 1.0))):
        det = LightDetector("gaussian", 0.15, 1.2, 0.9)
        for _ in range(3):
            obs = det.detect(gain, xy, valid, None, weight)
        errs[name] = math.hypot(obs.x, obs.y)
        if name == "weighted":
            assert abs(obs.radius - 0.15) < 0.003
    assert errs["plain"] > 0.02 and errs["weighted"] < 0.001, errs
