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


def _reference_phototaxis_step(m, t, xy, light, dt, noise):
    """The phototaxis rule written with angles, as the model's docstring states it."""
    cfg = m.cfg
    h = m.heading.copy()
    due = t + 1e-9 >= m.next_sense
    a = h + m.sensor_angle
    p = xy + cfg.sensor_offset * np.stack([np.cos(a), np.sin(a)], -1)
    bearing = np.arctan2(light.state.y - p[:, 1], light.state.x - p[:, 0])
    off = np.abs(np.mod(bearing - h - m.sensor_facing + math.pi, 2 * math.pi) - math.pi)
    gain = 1.0 - cfg.sensor_directionality * off / math.pi
    r = np.round(np.clip(light.intensity_at(p) * gain + noise, 0.0, 1.0) * 1023) / 1023
    drop = due & (m.best >= 0.0) & (r < m.best * (1.0 - cfg.threshold))
    turn = np.where(drop, -m.turn, m.turn)
    best = np.where(drop, r, np.where(due, np.maximum(m.best, r), m.best))
    rate = np.where(turn > 0, m.rates[:, 0], m.rates[:, 1])
    omega = turn * rate
    mid = h + 0.5 * omega * dt
    v = (rate * m.r_pivot)[:, None] * np.stack([np.cos(mid), np.sin(mid)], -1)
    return v, turn, best, h + omega * dt


@pytest.mark.parametrize("profile,facing,hz", [("gaussian", 0.0, 10.0), ("cone", 30.0, 7.0), ("flat", -60.0, 3.0)])
def test_phototaxis_model_matches_the_angle_formulas(profile, facing, hz):
    from sim.kilobots import PhototaxisModel
    from sim.light import TwinLight
    cfg = config_from_dict({"robots": {"model": "phototaxis", "sensor_facing_deg": facing, "sensing_hz": hz},
                            "light": {"profile": profile, "radius": 0.25}})
    light = TwinLight(cfg.light, cfg.table.polygon)
    n = 300
    m = PhototaxisModel(cfg.robots, n, np.random.default_rng(3))
    xy = np.random.default_rng(1).uniform(-0.3, 0.3, (n, 2))
    flips = partial = 0
    for k in range(60):
        t = k * 0.1
        probe = np.random.Generator(np.random.PCG64())
        probe.bit_generator.state = m.rng.bit_generator.state           # the draw the model will make
        noise = probe.normal(0.0, cfg.robots.sensor_noise * 1023, n) / 1023
        v_ref, turn_ref, best_ref, h_ref = _reference_phototaxis_step(m, t, xy, light, 0.1, noise)
        partial += 0 < np.count_nonzero(t + 1e-9 >= m.next_sense) < n
        turn_before = m.turn.copy()
        v = m.command(t, xy, light, 0.1)
        # readings agree to one 10-bit level where rounding ties fall differently
        assert np.mean(m.turn == turn_ref) > 0.99 and np.allclose(m.best, best_ref, atol=1.01 / 1023)
        same = m.turn == turn_ref
        assert np.allclose(v[same], v_ref[same], atol=1e-12)
        assert np.allclose(np.angle(np.exp(1j * (m.heading - h_ref)))[same], 0.0, atol=1e-9)
        flips += np.count_nonzero(m.turn != turn_before)
        xy = xy + v * 0.1
    assert flips > 50
    assert (partial > 0) == (hz < 10.0)


def test_squared_distance_profiles_match_the_distance_ones():
    from sim.light import profile_intensity, profile_intensity_sq
    d = np.linspace(0.0, 0.5, 101)
    for profile in ("flat", "gaussian", "cone"):
        assert np.allclose(profile_intensity_sq(profile, d ** 2, 0.2, 0.7), profile_intensity(profile, d, 0.2, 0.7))
        assert np.all(profile_intensity_sq(profile, d ** 2, 0.0, 0.7) == 0.0)
    with pytest.raises(ValueError):
        profile_intensity_sq("square", d, 0.2, 1.0)


def test_direct_heading_follows_travel_and_survives_snapshots():
    t = make(robots={"count": 3, "model": "direct", "light_radius_only": True},
             light={"x": 0.0, "y": 0.0, "radius": 0.2})
    t.place_robots(np.array([[-0.1, 0.0], [0.0, 0.1], [0.4, 0.4]]), heading=np.array([0.3, 0.3, 0.3]))
    assert np.allclose(t.robot_heading(), 0.3)
    t.advance(1.0)
    h = t.robot_heading()
    assert h[0] == pytest.approx(0.0, abs=1e-9) and h[1] == pytest.approx(-math.pi / 2, abs=1e-9)
    assert h[2] == pytest.approx(0.3)             # outside the light: still, heading kept
    snap = t.snapshot()
    t.advance(3.0)
    after = (t.robot_xy(), t.robot_heading())
    t.restore(snap)
    assert np.allclose(t.robot_heading(), h)
    t.advance(3.0)
    assert np.array_equal(t.robot_xy(), after[0]) and np.array_equal(t.robot_heading(), after[1])


def test_batch_rows_become_slices_only_when_evenly_spaced():
    from sim.world import _as_slice
    rows = np.arange(3, 13, 2)
    sel = _as_slice(rows)
    assert isinstance(sel, slice)
    assert np.array_equal(np.arange(20)[sel], rows)
    assert isinstance(_as_slice(np.array([4])), slice) and np.arange(9)[_as_slice(np.array([4]))].tolist() == [4]
    assert np.arange(5)[_as_slice(np.zeros(0, dtype=np.intp))].size == 0
    odd = np.array([1, 2, 5])
    assert _as_slice(odd) is odd
    assert _as_slice(np.array([5, 3, 1])).tolist() == [5, 3, 1]


def test_robot_and_control_rows_are_contiguous_blocks_after_restore():
    t = make(robots={"count": 6, "model": "direct"}, parts=[{"shape": "L", "x": 0.2}])
    t.advance(1.0)
    snap = t.snapshot()
    for _ in range(2):
        assert isinstance(t._sel_robot, slice) and t._sel_robot.step == 1
        assert isinstance(t._sel_ctrl, slice) and t._sel_ctrl.step == 1
        rows = t._read()
        assert np.array_equal(rows[t._sel_robot, 1:3] / 1000.0, t.robot_xy())
        t.restore(snap)


def test_empty_swarm_steps():
    t = make(robots={"count": 0}, parts=[{"shape": "square"}], light={"motion": "target"})
    t.set_light_target(0.2, 0.1)
    t.advance(2.0)
    assert t.robot_xy().shape == (0, 2) and np.allclose(t.part_pose(0), 0.0)


def test_bench_scenarios_and_output(capsys):
    import argparse
    from deploy.bench import twin as bench
    spread = Twin(bench.bench_config(400, "direct", scenario="spread"), seed=0)
    packed = Twin(bench.bench_config(400, "direct", scenario="gathered"), seed=0)
    spread.advance(4.0)
    packed.advance(4.0)
    side = bench.table_side(400)[0]
    assert side == pytest.approx(math.sqrt(400 * math.pi * 0.0165 ** 2 / 0.15))
    # spread: robots over the whole table and rarely touching; gathered: packed round the light
    assert np.ptp(spread.robot_xy(), axis=0).min() > 0.85 * side
    assert bench.robot_contacts(spread) / 400 < 0.5 and bench.robot_contacts(packed) / 400 > 3.5
    assert np.ptp(packed.robot_xy(), axis=0).max() < 0.5 * side
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    out = bench.run(p.parse_args(["--counts", "5", "--seconds", "2", "--warmup", "1", "--no-render",
                                  "--iterations", "4", "--batch-sizes", "1,2", "--env-steps", "2",
                                  "--env-rounds", "1"]))
    for key in ("rtf", "rtf_realistic", "rtf_gathered", "rtf_realistic_gathered"):
        assert out[key]["5"] > 0 and out["cpu_rtf"][key]["5"] > 0 and out["contacts_per_robot"][key]["5"] >= 0
    assert out["iterations"] == 4 and out["dt"] == 0.1 and out["tables_m"]["5"] == [1.2, 1.2]
    assert "spread" in out["scenario"]
    assert set(out["steps_per_s"]["batched"]) == {"1", "2"} and out["same_episodes"] is True
    assert out["fixed_cost"]["fixed_step_cpu_us"] > 0
    for bad in (["--counts", "x"], ["--seconds", "0"], ["--iterations", "0"], ["--dt", "-1"],
                ["--batch-sizes", "0"], ["--env-rounds", "0"]):
        with pytest.raises(ConfigError):
            bench.run(p.parse_args(bad))


def test_snapshot_keeps_every_body_exactly_and_checks_its_fit():
    t = make(robots={"count": 9, "model": "direct"}, parts=[{"shape": "L", "x": 0.1, "theta_deg": 37}])
    t.place_part(0, 0.123456789, -0.0987654321, 2.5)     # the L's centre of mass is off its frame origin
    t.advance(1.5)
    before = t._read().copy()
    snap = t.snapshot()
    assert np.array_equal(t._read(), before)
    t.advance(2.0)
    t.restore(snap)
    assert np.array_equal(t._read(), before)
    assert t.time == pytest.approx(1.5)
    other = make(robots={"count": 4}, parts=[{"shape": "L"}])
    with pytest.raises(ValueError, match="does not fit"):
        other.restore(snap)
