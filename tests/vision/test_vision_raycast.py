"""The compiled outline fits: sub-pixel centres from a start a few pixels
off, neighbours painted out, the ring check, the LED direction."""
import numpy as np

from vision_testkit import draw_frame
from vision.raycast import fit_outlines, led_directions, ring_contrast

R = 12.0


def _grey(img):
    return img.max(axis=2)


def test_a_robot_is_refitted_to_its_centre_from_a_start_a_third_of_a_radius_off():
    truth = np.array([[60.3, 55.7], [140.8, 60.2]])
    img = _grey(draw_frame((200, 120), truth, R, noise=1.0, blur=0.6))
    board = np.full((120, 200), 170, np.float32)
    start = truth + [[3.5, -2.0], [-1.0, 4.0]]
    for ref, b, f in ((img, board, 1), (img.astype(np.float32) / 170, None, 0)):
        uv, fitted, rfit, inl = fit_outlines(ref, b, f, start, np.full(2, R))
        assert fitted.all()
        assert np.abs(uv - truth).max() < 0.1, uv - truth
        assert np.abs(rfit - R).max() < 0.5
        assert (inl > 0.9).all()


def test_a_close_start_is_read_once_and_a_far_one_twice_both_to_the_centre():
    truth = np.array([[60.3, 55.7], [140.8, 60.2]])
    img = _grey(draw_frame((200, 120), truth, R, noise=1.0, blur=0.6))
    board = np.full((120, 200), 170, np.float32)
    # 0.05 R and 0.35 R off: the first is under the second reading's threshold.
    start = truth + [[0.5, -0.3], [-2.0, 3.5]]
    once, fitted, _, _ = fit_outlines(img, board, 1, start, np.full(2, R), reread_from=0.1)
    always, _, _, _ = fit_outlines(img, board, 1, start, np.full(2, R))
    assert fitted.all()
    assert np.abs(once - truth).max() < 0.1, once - truth
    # The far start is read twice either way; the close one only with 0.
    assert np.array_equal(once[1], always[1])
    assert not np.array_equal(once[0], always[0])


def test_a_neighbour_painted_out_as_board_leaves_the_robot_whole_even_predicted_too_close():
    truth = np.array([[80.0, 60.0], [80.0 + 2 * R, 60.0]])
    img = _grey(draw_frame((160, 120), truth, R, noise=1.0, blur=0.6))
    board = np.full((120, 160), 170, np.float32)
    start = truth[:1] + [[0.8, -0.6]]
    for d in (2.0, 1.6):
        nb = np.array([[[80.0 + d * R, 60.0]]])
        uv, fitted, _, inl = fit_outlines(img, board, 1, start, np.array([R]), nb, R + 0.7)
        assert fitted[0] and np.hypot(*(uv[0] - truth[0])) < 0.3, (d, uv[0] - truth[0])
        assert inl[0] > 0.9


def test_a_robot_caged_by_six_painted_neighbours_is_refitted_from_a_start_off_centre():
    # Hexagonal packing: every ray's line meets a neighbour on one side or
    # the other. Only the discs ahead of a ray may paint it; the one behind
    # its start once painted every ray from the start's own radius, which
    # held the fit where it began.
    centre = np.array([100.0, 100.0])
    ring = centre + 2 * R * np.c_[np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3)]
    truth = np.vstack([centre, ring])
    img = _grey(draw_frame((200, 200), truth, R, noise=1.0, blur=0.6))
    board = np.full((200, 200), 170, np.float32)
    for off in ([1.5, 0.0], [-1.0, 1.2]):
        uv, fitted, _, _ = fit_outlines(img, board, 1, centre[None] + off, np.array([R]), ring[None], R + 0.7)
        assert fitted[0]
        assert np.hypot(*(uv[0] - centre)) < 0.35, (off, uv[0] - centre)


def test_the_ring_check_tells_a_robot_from_bare_board_and_from_a_coloured_disc():
    truth = np.array([[50.0, 50.0]])
    img = draw_frame((200, 100), truth, R, noise=1.0)
    # A red disc of a robot's size: dark in grey and blue, bright in red.
    cv2 = __import__("cv2")
    cv2.circle(img, (150, 50), int(R), (20, 20, 220), -1)
    board = np.full((100, 200), 170, np.float32)
    uv = np.array([[50.0, 50.0], [100.0, 50.0], [150.0, 50.0]])
    grey = img.min(axis=2)
    con = ring_contrast(grey, board, 1, img, uv, np.full(3, R))
    assert con[0] > 0.6 and con[1] < 0.1 and con[2] < 0.1
    con_grey = ring_contrast(grey, board, 1, img, uv, np.full(3, R), colour_for=np.array([True, True, False]))
    assert con_grey[2] > 0.6     # only the colour check rejects the red disc


def test_the_led_direction_points_at_the_lit_led_and_is_unknown_without_one():
    truth = np.array([[50.0, 50.0], [130.0, 50.0]])
    ang = np.radians(120.0)
    led = truth[:1] + 0.85 * R * np.array([[np.cos(ang), np.sin(ang)]])
    img = draw_frame((180, 100), truth, R, leds=led)
    d = led_directions(img, truth, np.full(2, R), 0.85, 40.0)
    assert abs(np.degrees(np.arctan2(d[0, 1], d[0, 0])) - 120.0) < 5.0
    assert np.isnan(d[1]).all()
