import cv2
import numpy as np
import pytest

from calibration import metrics
from calibration.config import BoardConfig, IntrinsicsConfig
from calibration.errors import CalibrationRefused
from calibration.intrinsics import calibrate_intrinsics, coverage
from calibration.targets import Board, BoardDetection
from sim.boards import CalibrationTwin, SensorModel

W, H = 480, 360  # the twin camera of conftest.py


def test_recovers_known_intrinsics(ccfg, truth, board_views):
    board = Board(ccfg.board)
    dets = [board.detect(im) for im in board_views]
    assert sum(d is not None for d in dets) >= 10
    r = calibrate_intrinsics(dets, W, H, IntrinsicsConfig(min_views=6))
    assert r.rms_px < 0.3
    assert metrics.focal_error_pct(truth.camera, r.camera) < 1.0
    assert abs(r.camera.K[0, 2] - truth.camera.K[0, 2]) < 3.0
    # Lens correction known to within a pixel over the whole image (few small views).
    assert metrics.distortion_error_px(truth.camera, r.camera) < 1.5
    assert all(v.rms_px is not None for v in r.views)


def test_bad_view_is_dropped_and_named(ccfg, board_views):
    board = Board(ccfg.board)
    dets = [board.detect(im) for im in board_views[:9]]
    d = dets[2]
    # Corners of a bent print or a mis-ordered detection: swap two rows.
    pts = d.image_points.copy().reshape(ccfg.board.rows, ccfg.board.cols, 2)
    pts[[1, 3]] = pts[[3, 1]]
    dets[2] = BoardDetection(d.object_points, pts.reshape(-1, 2))
    r = calibrate_intrinsics(dets, W, H, IntrinsicsConfig(min_views=5, lens="pinhole"), names=[f"img{i}" for i in range(9)])
    bad = r.views[2]
    assert not bad.used and "rms" in bad.reason
    assert all(v.used for i, v in enumerate(r.views) if i != 2)
    assert r.rms_px < 0.3


def test_too_few_views_refused(ccfg, board_views):
    board = Board(ccfg.board)
    dets = [board.detect(im) for im in board_views[:3]] + [None] * 4
    with pytest.raises(CalibrationRefused, match=r"the board was found in 3 of 7 views; 6 are needed"):
        calibrate_intrinsics(dets, W, H, IntrinsicsConfig(min_views=6))


def test_coverage_names_empty_regions():
    pts = [np.array([[10.0, 10.0]] * 10 + [[W - 10.0, 10.0]] * 10)]  # only along the top
    c = coverage(pts, W, H, grid=(3, 3), min_points=4)
    assert "bottom-left" in c.missing and "bottom-right" in c.missing and "top-left" not in c.missing
    assert c.fraction == pytest.approx(2 / 9)
    assert "more views needed" in c.message


def test_photo_like_chessboard_found_and_accurate(truth):
    """A paper print photographed: uneven light, grey paper, blur, noise, JPEG, strong perspective."""
    board = Board(BoardConfig(cols=9, rows=6, square=0.025))
    tex, origin, texel = board.texture(square_px=20)
    sensor = SensorModel(blur_px=1.0, read_noise=0.015, shot_noise=0.02, vignetting=0.3, jpeg_quality=80)
    tw = CalibrationTwin(truth.camera, 1.2, 0.9, sensor=sensor, seed=11)
    from sim.boards import board_pose_grid, render_board
    poses = board_pose_grid(truth.camera, tex.shape[1] * texel, tex.shape[0] * texel, 4, tw.rng, max_tilt_deg=50)
    found = 0
    for rvec, tvec in poses:
        R = cv2.Rodrigues(rvec)[0]
        t0 = tvec + R @ np.array([origin * texel, origin * texel, 0.0])
        img = render_board(truth.camera, tex, origin, texel, rvec, t0, tw.rng, sensor=sensor, renderer=tw.renderer,
                           photo=True)
        # A colour photo, as cameras save them.
        d = board.detect(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        if d is None:
            continue
        found += 1
        true_px, _ = cv2.projectPoints(d.object_points, rvec, t0, truth.camera.K, truth.camera.dist)
        true_px = true_px.reshape(-1, 2)
        e = min(np.abs(d.image_points - true_px).max(), np.abs(d.image_points[::-1] - true_px).max())
        assert e < 0.6
    assert found >= 3


def test_charuco_board_detected(truth):
    cfg = BoardConfig(type="charuco", cols=7, rows=5, square=0.04, marker=0.03, dictionary="DICT_4X4_50")
    board = Board(cfg)
    tex, origin, texel = board.texture(square_px=24)
    tw = CalibrationTwin(truth.camera, 1.2, 0.9, seed=2)
    imgs, poses = tw.board_views(tex, origin, texel, 3)
    n = 0
    for im, (rvec, tvec) in zip(imgs, poses):
        d = board.detect(im)
        if d is None:
            continue
        n += 1
        true_px, _ = cv2.projectPoints(d.object_points, rvec, tvec, truth.camera.K, truth.camera.dist)
        assert np.abs(d.image_points - true_px.reshape(-1, 2)).max() < 0.5
    assert n >= 2
