"""`locate` on drawn images: robots are black discs; ink is not."""
import cv2
import numpy as np

from vision.robots import black_level, locate

R = 14.0


def _board(h=200, w=300):
    img = np.full((h, w, 3), (168, 172, 170), np.uint8)
    rng = np.random.default_rng(3)
    return np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)


def _robot(img, x, y):
    cv2.circle(img, (x, y), int(R), (38, 40, 42), -1, cv2.LINE_AA)
    cv2.circle(img, (x, y), int(0.6 * R), (85, 88, 90), -1, cv2.LINE_AA)   # coin cell, darker than the board


def test_a_black_disc_is_a_robot_and_a_ring_of_coloured_ink_is_not():
    img = _board()
    _robot(img, 80, 100)
    # A blue "O" of a robot's size, as drawn over figures and videos.
    cv2.circle(img, (210, 100), int(0.8 * R), (230, 40, 30), 5, cv2.LINE_AA)
    d = locate(img, R)
    assert len(d) == 1, d.uv
    assert np.allclose(d.uv[0], (80, 100), atol=0.6)


def test_in_grey_the_ink_ring_would_pass_for_a_dark_ring():
    # The same picture without colour: the check on the brightest channel is
    # what tells them apart (a grey image keeps only the outline test).
    img = _board()
    cv2.circle(img, (150, 100), int(0.8 * R), (230, 40, 30), 5, cv2.LINE_AA)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert grey[100, 150 + int(0.8 * R)] < 0.6 * grey[100, 20]
    assert black_level(img)[100, 150 + int(0.8 * R)] > grey[100, 20]
