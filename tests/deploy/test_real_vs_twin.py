"""The real-vs-twin figure: crops at labelled centres, twin robots at the same radius and board grey."""
import cv2
import numpy as np
import pytest

from deploy.real_vs_twin import PAD, board_level, real_crops, twin_crops


def _disc_centre(crop):
    grey = crop.mean(-1)
    dark = grey < 0.8 * np.median(grey)
    yy, xx = np.nonzero(dark)
    return np.array([xx.mean(), yy.mean()]) - (crop.shape[1] - 1) / 2


def test_twin_crops_hold_centred_robots_of_the_radius_on_the_board_grey():
    r = 9.0
    crops = twin_crops(r, 140.0, k=3, jpeg_quality=0)
    assert len(crops) == 3
    h = int(round(PAD * r))
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    d = np.hypot(xx, yy) / r
    for c in crops:
        assert c.shape == (2 * h + 1, 2 * h + 1, 3)
        grey = cv2.cvtColor(c, cv2.COLOR_BGR2GRAY).astype(float)
        board = np.median(grey[d > 1.3])
        assert board == pytest.approx(140, abs=12)                  # the board's grey, matched
        # The robot's dark band just inside the crop's centred circle of radius r, board just outside.
        assert np.median(grey[(d > 0.78) & (d < 0.93)]) < 0.55 * board
        assert np.median(grey[(d > 1.12) & (d < 1.3)]) > 0.85 * board


def test_real_crops_cut_at_labels_and_skip_robots_cut_by_the_edge():
    img = np.full((120, 200, 3), 150, np.uint8)
    labels = np.array([[40.5, 60.5], [120.5, 60.5], [3.0, 60.0]])   # the last is cut by the edge
    for x, y in labels:
        cv2.circle(img, (int(x), int(y)), 10, (40, 40, 40), -1)
    crops = real_crops(img, labels, 10.0, k=4)
    assert len(crops) == 2
    for c in crops:
        assert np.linalg.norm(_disc_centre(c)) < 0.6
    assert board_level(img, labels[:2], 10.0) == pytest.approx(150, abs=1)
