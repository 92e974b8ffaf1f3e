"""The safety filter: bounds, slew and intensity limits hold for any command stream."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arena.light_config import SafetyConfig
from light_driver.pantilt import PanTiltAim
from arena.geometry import clamp_to_polygon
from light_driver.safety import AxisLimiter, SafetyFilter, UnsafeCommand, boundary_distance, inside
from light_testkit import RECT, lamp_model

L_SHAPE = ((-0.5, -0.4), (0.5, -0.4), (0.5, 0.0), (0.0, 0.0), (0.0, 0.4), (-0.5, 0.4))

coord = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)
cmd = st.tuples(coord, coord, st.floats(-1.0, 2.0), st.floats(0.0, 2.0), st.floats(0.0, 0.3))


def _in_bound(poly, x, y, tol=1e-7):
    p = np.array([[x, y]])
    return bool(inside(poly, p)[0]) or boundary_distance(poly, p)[0][0] <= tol


@settings(max_examples=150, deadline=None)
@given(st.sampled_from([RECT, L_SHAPE]), st.lists(cmd, min_size=1, max_size=30),
       st.floats(0.05, 2.0), st.floats(0.5, 10.0))
def test_output_never_leaves_bound_nor_exceeds_slew_or_ramp(poly, cmds, vmax, rate):
    f = SafetyFilter(SafetyConfig(bound=poly, max_speed=vmax, intensity_rate=rate, max_radius=0.5))
    now = 0.0
    prev = None
    for x, y, inten, radius, dt in cmds:
        f.set_target(x, y, inten, radius)
        for _ in range(3):
            now += dt
            out = f.step(now)
            assert _in_bound(f.poly, out.x, out.y)
            assert 0.0 <= out.intensity <= 1.0 and 0.01 <= out.radius <= 0.5
            if prev is not None:
                assert math.hypot(out.x - prev[0], out.y - prev[1]) <= vmax * dt + 1e-9
                assert out.intensity - prev[2] <= rate * dt + 1e-9
            prev = (out.x, out.y, out.intensity)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(coord, coord, st.floats(0.0, 0.2)), min_size=2, max_size=25), st.floats(5.0, 400.0))
def test_lamp_angles_never_exceed_the_axis_rate(targets, rate):
    aim = PanTiltAim(lamp_model(), rate)
    now, prev = 0.0, None
    for x, y, dt in targets:
        now += dt
        pan, tilt = aim.step(x, y, now)
        if prev is not None:
            assert abs(pan - prev[0]) <= rate * dt + 1e-9 and abs(tilt - prev[1]) <= rate * dt + 1e-9
        assert 0.0 <= pan <= 540.0 and 0.0 <= tilt <= 270.0
        prev = (pan, tilt)


def test_target_outside_is_clamped_and_reported():
    f = SafetyFilter(SafetyConfig(bound=RECT))
    assert f.set_target(2.0, 0.1, 1.0, 0.2) is True
    assert np.allclose(f.target, [0.6, 0.1])
    assert f.set_target(0.1, 0.1, 1.0, 0.2) is False
    q, c = clamp_to_polygon([(0.3, 0.3)], np.array(L_SHAPE))  # in the notch of the L
    assert c[0] and _in_bound(np.array(L_SHAPE), *q[0])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_commands_are_rejected(bad):
    f = SafetyFilter(SafetyConfig(bound=RECT))
    for args in ((bad, 0, 1, 0.1), (0, bad, 1, 0.1), (0, 0, bad, 0.1), (0, 0, 1, bad)):
        with pytest.raises(UnsafeCommand):
            f.set_target(*args)
    assert f.target is None


def test_intensity_falls_at_once_and_rises_at_the_ramp():
    f = SafetyFilter(SafetyConfig(bound=RECT, intensity_rate=2.0))
    f.set_target(0, 0, 1.0, 0.1)
    f.step(0.0)
    assert f.step(0.25).intensity == pytest.approx(0.5)
    f.set_target(0, 0, 0.0, 0.1)
    assert f.step(0.26).intensity == 0.0


def test_slew_goes_round_the_notch_of_a_concave_bound():
    f = SafetyFilter(SafetyConfig(bound=L_SHAPE, max_speed=0.2))
    f.set_target(0.4, -0.2, 1.0, 0.1)
    f.step(0.0)
    f.set_target(-0.2, 0.3, 1.0, 0.1)
    out = None
    for i in range(1, 200):
        out = f.step(i * 0.05)
        assert _in_bound(f.poly, out.x, out.y)
    assert out.settled


def test_lamp_takes_the_near_pan_branch_across_the_seam():
    aim = PanTiltAim(lamp_model(), 1000.0)
    # crossing the -x axis flips atan2 from +180 to -180: the lamp must not swing a full turn
    p0, _ = aim.step(-0.5, 0.01, 0.0)
    p1, _ = aim.step(-0.5, -0.01, 1.0)
    assert abs(p1 - p0) < 5.0


def test_axis_limiter_rate():
    a = AxisLimiter(10.0)
    a.step(0.0, 0.0, 0.0)
    assert a.step(100.0, -100.0, 1.0) == (10.0, -10.0)
