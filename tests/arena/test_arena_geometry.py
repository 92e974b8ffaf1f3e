import numpy as np
from hypothesis import given, strategies as st

from arena.geometry import (clamp_to_polygon, points_in_polygon, se2_apply, se2_apply_inverse,
                            se2_compose, se2_invert, wrap_angle)

coords = st.floats(-10, 10, allow_nan=False)
angles = st.floats(-20, 20, allow_nan=False)
poses = st.tuples(coords, coords, angles).map(np.array)


def test_wrap_angle_range_and_pi_convention():
    assert wrap_angle(np.pi) == np.pi
    assert wrap_angle(-np.pi) == np.pi
    assert np.isclose(wrap_angle(3 * np.pi / 2), -np.pi / 2)
    a = np.linspace(-50, 50, 1001)
    w = wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))


@given(poses, poses)
def test_compose_matches_point_mapping(a, b):
    pts = np.array([[0.1, 0.2], [-1.0, 3.0]])
    direct = se2_apply(se2_compose(a, b), pts)
    stepwise = se2_apply(a, se2_apply(b, pts))
    assert np.allclose(direct, stepwise, atol=1e-9)


@given(poses)
def test_invert_is_inverse(p):
    ident = se2_compose(p, se2_invert(p))
    assert np.allclose(ident[:2], 0, atol=1e-9)
    assert np.isclose(np.cos(ident[2]), 1.0)
    pts = np.array([[0.3, -0.7]])
    assert np.allclose(se2_apply_inverse(p, se2_apply(p, pts)), pts, atol=1e-9)


def test_polygon_clamp():
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    pts = np.array([[0, 0], [2, 0], [3, 3], [0.5, -5]])
    assert points_in_polygon(pts, sq).tolist() == [True, False, False, False]
    out, was = clamp_to_polygon(pts, sq)
    assert was.tolist() == [False, True, True, True]
    assert np.allclose(out, [[0, 0], [1, 0], [1, 1], [0.5, -1]])
