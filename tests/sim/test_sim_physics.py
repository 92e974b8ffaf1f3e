"""Physics of the twin: locomotion models, pushing, friction, determinism."""
import math

import numpy as np
import pytest

from arena.config import config_from_dict
from arena.errors import ConfigError
from sim.world import Twin


def make(robots=None, parts=None, light=None, sim=None, table=None, seed=0, goal=None):
    data = {"robots": robots or {}, "light": light or {}, "sim": sim or {}, "goal": goal or {}}
    if parts is not None:
        data["parts"] = parts
    if table is not None:
        data["table"] = table
    return Twin(config_from_dict(data), seed=seed)


def test_direct_robot_reaches_fixed_light_at_one_cm_per_second():
    t = make(robots={"count": 1, "model": "direct"}, light={"x": 0.0, "y": 0.0})
    t.place_robots(np.array([[-0.2, 0.0]]))
    t.advance(10.0)
    travelled = 0.2 - float(np.hypot(*t.robot_xy()[0]))
    assert travelled == pytest.approx(0.10, abs=0.003)
    t.advance(15.0)
    assert np.hypot(*t.robot_xy()[0]) < 0.005
    assert abs(t.robot_heading()[0]) < 0.05       # faced the light on the way


def test_direct_light_radius_only_leaves_far_robots_still():
    t = make(robots={"count": 2, "model": "direct", "light_radius_only": True},
             light={"x": 0.0, "y": 0.0, "radius": 0.1})
    t.place_robots(np.array([[-0.05, 0.0], [0.4, 0.0]]))
    t.advance(3.0)
    xy = t.robot_xy()
    assert xy[0, 0] > -0.025 and np.allclose(xy[1], [0.4, 0.0], atol=1e-9)


@pytest.mark.parametrize("profile", ["gaussian", "cone", "flat"])
def test_phototaxis_robot_reaches_light_along_a_zigzag(profile):
    for seed in range(3):
        t = make(robots={"count": 1, "model": "phototaxis", "sensor_noise": 0.01},
                 light={"x": 0.0, "y": 0.0, "profile": profile}, seed=seed)
        t.place_robots(np.array([[-0.15, 0.05]]))
        turns, dist = [], []
        for _ in range(600):                     # 60 s
            t.step()
            turns.append(t.model.turn[0])
            dist.append(float(np.hypot(*t.robot_xy()[0])))
        dist = np.array(dist)
        assert dist.min() < 0.02, f"seed {seed}: closest approach {dist.min():.3f} m"
        reached = int(np.argmax(dist < 0.02))
        # no faster than the quickest pivot rate allows, and by alternating pivots
        top = t.model.rates.max() * t.model.r_pivot
        assert reached * 0.1 >= (0.158 - 0.02) / top
        flips = np.count_nonzero(np.diff(turns[:reached]) != 0)
        assert flips >= 5


def test_phototaxis_motor_variation_differs_per_robot():
    t = make(robots={"count": 20, "model": "phototaxis", "motor_variation": 0.2})
    rates = t.model.rates
    assert rates.std() > 0.05 * rates.mean()
    t0 = make(robots={"count": 20, "model": "phototaxis", "motor_variation": 0.0})
    assert np.allclose(t0.model.rates, math.radians(45.0))


def _pusher(n, seed=1):
    t = make(robots={"count": n, "model": "direct", "light_radius_only": True},
             parts=[{"shape": "square"}], light={"x": 0.4, "y": 0.0, "radius": 0.6}, seed=seed)
    t.place_robots(t.free_spots(n, (-0.13, 0.0), 0.0), heading=np.zeros(n))
    return t


def test_ten_robots_push_a_square_forward():
    t = _pusher(10)
    t.advance(30.0)
    x, y, th = t.part_pose(0)
    assert x > 0.15 and abs(y) < 0.05 and abs(th) < 0.4


def test_two_robots_cannot_overcome_table_friction():
    t = _pusher(2)
    t.advance(20.0)
    assert np.hypot(*t.part_pose(0)[:2]) < 0.003


def test_unpushed_part_stops_within_millimetres():
    t = _pusher(10)
    t.advance(20.0)
    v = t.scene().part_velocity[0]
    assert v[0] > 0.005                          # moving with the swarm
    t.place_light(-0.5, 0.4)                     # every robot now outside the light: they stop
    start = t.part_pose(0)
    t.advance(5.0)
    stop = t.part_pose(0)
    assert np.hypot(*(stop[:2] - start[:2])) < 0.003
    assert np.allclose(t.scene().part_velocity[0], 0.0, atol=1e-6)


def test_walls_keep_robots_on_the_table():
    t = make(robots={"count": 5, "model": "direct", "spawn_x": 0.5, "spawn_y": 0.0},
             light={"x": 0.6, "y": 0.0}, table={"width": 1.2, "height": 0.9})
    t.set_light_target(5.0, 0.0)                 # clamped to the table edge
    t.advance(30.0)
    assert np.all(t.robot_xy()[:, 0] < 0.6 - 0.0165 + 1e-3)


def _trajectory(seed, steps=200):
    t = make(robots={"count": 10, "model": "phototaxis"}, parts=[{"shape": "L", "x": -0.15}],
             light={"x": -0.2, "y": 0.05}, seed=seed)
    out = []
    for _ in range(steps // 20):
        t.step(20)
        out.append(np.concatenate([t.robot_xy().ravel(), t.part_poses().ravel(), t.robot_heading()]))
    return np.array(out)


def test_same_seed_same_trajectory():
    a, b = _trajectory(4), _trajectory(4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _trajectory(5))


def test_snapshot_restore_reproduces_the_future():
    t = make(robots={"count": 12, "model": "phototaxis"}, parts=[{"shape": "square", "x": -0.15}],
             light={"x": -0.2, "y": 0.0, "motion": "target"}, seed=2)
    t.advance(5.0)
    t.set_light_target(0.2, 0.1)
    snap = t.snapshot()
    def run():
        rows = []
        for _ in range(5):
            t.step(10)
            rows.append(np.concatenate([t.robot_xy().ravel(), t.part_poses().ravel(),
                                        t.light.xy, t.robot_heading(), [t.time]]))
        return np.array(rows)
    first = run()
    t.restore(snap)
    assert t.time == pytest.approx(5.0)
    second = run()
    assert np.array_equal(first, second)
    assert not np.allclose(first[0], first[-1])


def test_truth_and_scene_agree():
    t = make(robots={"count": 7}, parts=[{"shape": "T", "x": 0.1, "theta_deg": 30}])
    t.advance(2.0)
    s, sc = t.truth(seq=9), t.scene()
    assert s.seq == 9 and s.stamp == sc.time == pytest.approx(2.0)
    assert np.array_equal(s.robot_xy, sc.robot_xy) and s.robot_xy.shape == (7, 2)
    assert s.parts[0].shape == "T" and s.parts[0].theta == pytest.approx(math.radians(30), abs=1e-3)
    assert sc.robot_led.shape == (7, 3) and sc.part_poses.shape == (1, 3)
    assert s.light.x == sc.light_xy[0]


def test_place_part_and_robot_shape_errors():
    t = make(robots={"count": 3}, parts=[{"shape": "C", "id": 4}], goal={"part": 4})
    t.place_part(4, 0.2, -0.1, 1.0)
    assert np.allclose(t.part_pose(4), [0.2, -0.1, 1.0])
    with pytest.raises(KeyError):
        t.place_part(1, 0, 0, 0)
    with pytest.raises(ValueError):
        t.place_robots(np.zeros((2, 2)))


def test_too_many_robots_for_the_table_is_an_error():
    with pytest.raises(ValueError, match="do not fit"):
        make(robots={"count": 2000}, table={"width": 0.5, "height": 0.5})


def test_added_config_fields_are_validated():
    with pytest.raises(ConfigError, match="robots.led_rgb"):
        config_from_dict({"robots": {"led_rgb": [0, 2, 0]}})
    with pytest.raises(ConfigError, match="robots.push_force"):
        config_from_dict({"robots": {"push_force": -1}})
    with pytest.raises(ConfigError, match="sim.iterations"):
        config_from_dict({"sim": {"iterations": 0}})
    with pytest.raises(ConfigError, match=r"parts\[0\].contact_friction"):
        config_from_dict({"parts": [{"shape": "L", "contact_friction": "x"}]})


def test_part_frame_matches_the_renderer():
    from sim import render_parts
    from sim.parts import part_geometry
    for shape in ("square", "rect", "L", "T", "C"):
        p = config_from_dict({"parts": [{"shape": shape}]}).parts[0]
        ours = sorted(map(tuple, np.round(np.concatenate(part_geometry(p).pieces), 9)))
        theirs = sorted(map(tuple, np.round(np.concatenate(render_parts.part_polygons(p)), 9)))
        assert ours == theirs, shape
