"""The light and parts stages' cheaper paths give what the plain ones give."""
import math

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from arena.models import CameraModel
from vision.background import BackgroundModel
from vision.light import LightDetector, profile
from vision.mapping import PixelMap
from vision.nearest import nearest_within
from vision.masks import cells_below, disc_kernel, stamp_discs
from vision.robots import black_level


def test_nearest_within_agrees_with_a_kd_tree():
    rng = np.random.default_rng(0)
    for _ in range(200):
        n, m = int(rng.integers(1, 200)), int(rng.integers(1, 200))
        pts = rng.uniform(-0.5, 0.5, (n, 2))
        pts[: n // 4] = pts[n // 2: n // 2 + n // 4] + rng.normal(0, 0.002, (n // 4, 2))  # close pairs
        q = np.concatenate([pts[rng.integers(0, n, m)] + rng.normal(0, 0.003, (m, 2)),
                            rng.uniform(-0.6, 0.6, (m, 2))])
        d, j = cKDTree(pts).query(q, distance_upper_bound=0.004)
        np.testing.assert_array_equal(nearest_within(pts, q, 0.004), np.where(np.isfinite(d), j, -1))
    assert len(nearest_within(np.zeros((0, 2)), np.zeros((3, 2)), 0.01)) == 3
    assert (nearest_within(np.zeros((0, 2)), np.zeros((3, 2)), 0.01) == -1).all()


@pytest.mark.parametrize("r", [1.0, 2.5, 5.6, 9.3])
def test_stamped_discs_are_the_dilated_centres(r):
    rng = np.random.default_rng(1)
    h, w = 90, 130
    for n in (1, 40, 400):
        p = np.c_[rng.integers(0, w, n), rng.integers(0, h, n)]   # some near the borders
        want = np.zeros((h, w), np.uint8)
        want[p[:, 1], p[:, 0]] = 1
        want = cv2.dilate(want, disc_kernel(r))
        np.testing.assert_array_equal(stamp_discs(np.zeros((h, w), np.uint8), p, r), want)


@pytest.mark.parametrize("shape,halvings", [((128, 96), 1), ((120, 80), 2), ((64, 50), 0), ((67, 40), 1)])
def test_a_band_update_redoes_the_light_grid_as_a_whole_one_would(shape, halvings):
    rng = np.random.default_rng(2)
    h, w = shape
    board = rng.uniform(60, 200, shape).astype(np.float32)
    guess = rng.random(shape) < 0.2
    band, whole = BackgroundModel(shape, halvings), BackgroundModel(shape, halvings)
    band.set(board, "learned", guess)
    whole.set(board.copy(), "learned", guess)
    for k in range(12):
        rows = slice(k % 4 * h // 4, (k % 4 + 1) * h // 4)
        grey = (board[rows] * rng.uniform(0.8, 1.3, board[rows].shape)).clip(0, 255).astype(np.uint8)
        exclude = (rng.random(grey.shape) < 0.1).astype(np.uint8)
        band.update(grey, 1.02, exclude, rows)
        whole.update(grey, 1.02, exclude, rows)
        whole._derive()
        np.testing.assert_array_equal(band.board, whole.board)
        np.testing.assert_allclose(band.light_board, whole.light_board, rtol=0, atol=1e-4)
        np.testing.assert_allclose(band.smooth_board, whole.smooth_board, rtol=0, atol=1e-4)
        np.testing.assert_array_equal(band.light_guess, whole.light_guess)


def test_a_pixel_ray_carried_between_planes_meets_them_where_the_camera_model_does():
    cam = CameraModel.overhead(1.6, 1.2, 1600, 1200, height_m=1.8, dist=(-0.25, 0.08, 0.001, -0.002, 0.0), yaw=0.4)
    pm = PixelMap(cam, 2)
    px = np.random.default_rng(3).uniform(50, 1150, (300, 2))
    np.testing.assert_allclose(pm.along_ray(pm.to_table(px, 0.03), 0.03, 0.0), pm.to_table(px, 0.0), atol=1e-12)


def test_the_spot_fit_drops_a_shadow_and_holds_a_given_radius():
    xs = np.linspace(-0.5, 0.5, 101)
    gx, gy = np.meshgrid(xs, xs)
    c, r, a = (0.05, -0.08), 0.18, 0.6
    d = np.hypot(gx - c[0], gy - c[1])
    e = (a * profile("gaussian", d, r)).ravel()
    p = np.c_[gx.ravel(), gy.ravel()]
    keep = e > 0.05
    e, p = e[keep], p[keep]
    shadow = np.hypot(p[:, 0] - 0.15, p[:, 1] + 0.05) < 0.03   # a shadow the mask missed
    e = np.where(shadow, 0.3 * e, e)
    det = LightDetector("gaussian", r, 1.0, 1.0)
    free = det._gaussian(e, p)
    assert math.hypot(free.x - c[0], free.y - c[1]) < 1e-3 and abs(free.radius - r) < 1e-3
    assert free.points < len(e) - 0.8 * np.count_nonzero(shadow)
    held = det._gaussian(e, p, radius=0.2)
    assert held.radius == pytest.approx(0.2) and math.hypot(held.x - c[0], held.y - c[1]) < 0.01
    # Gain rising away from the middle (a bowl, not a spot) is no fit.
    bowl = 0.1 + 2.0 * ((p[:, 0] - c[0]) ** 2 + (p[:, 1] - c[1]) ** 2)
    assert det._gaussian(bowl, p) is None


@pytest.mark.parametrize("shape,s", [((64, 96), 2), ((67, 101), 2), ((128, 64), 4), ((130, 70), 8)])
def test_clipped_pixels_are_read_at_the_asked_cells_as_the_dilation_reads_them(shape, s):
    rng = np.random.default_rng(4)
    img = rng.integers(150, 234, shape).astype(np.uint8)
    img[rng.random(shape) < 0.01] = 250
    img[-1, -1] = img[0, 0] = 240
    gh, gw = shape[0] // s, shape[1] // s
    want = (cv2.dilate(img, cv2.getStructuringElement(cv2.MORPH_RECT, (s + 1, s + 1)))
            [s // 2::s, s // 2::s][:gh, :gw] < 235).ravel()
    cells = rng.permutation(gh * gw)[: gh * gw // 2]
    np.testing.assert_array_equal(cells_below(img, cells, gw, s, 235), want[cells])


@pytest.mark.parametrize("shape", [(1, 1, 3), (5, 7, 3), (64, 33, 3), (9, 8, 4)])
def test_the_brightest_channel_is_the_channels_maximum(shape):
    img = np.random.default_rng(3).integers(0, 256, shape, dtype=np.uint8)
    want = img[..., :3].max(axis=2)
    assert np.array_equal(black_level(img), want)
    # A strided view (a crop of every other column) gives the same.
    assert np.array_equal(black_level(img[:, ::2]), want[:, ::2])
