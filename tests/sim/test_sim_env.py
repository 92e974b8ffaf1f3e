"""The push env: spaces, observation, reward, resets; and the light."""
import math

import numpy as np
import pytest

from arena.config import LightConfig, config_from_dict
from arena.errors import ConfigError
from deploy.envs import make_twin_env
from sim.light import TwinLight, profile_intensity
from sim.reward import push_reward

TABLE = ((-0.6, -0.45), (0.6, -0.45), (0.6, 0.45), (-0.6, 0.45))


def test_reward_matches_hand_computed_values():
    # w=0, dx=0.01: dx'=0.01, dth'=0, a1=0 -> 100 * (1e-4)^0.3 * 2 = 200 * 10^-1.2
    assert push_reward(0.01, 0.0, 0.0, 0.0) == pytest.approx(200 * 10 ** -1.2, rel=1e-6)
    # backwards: (sign-1) * dx' * -30 = (-2)(-0.01)(-30) = -0.6, then -0.5*|dy| = -0.01
    assert push_reward(-0.01, 0.02, 0.0, 0.0) == pytest.approx(-0.61, rel=1e-9)
    # w=1 turns the frame a quarter: dtheta=0.1 becomes dx'=0.1 -> 200 * 0.01^0.3
    assert push_reward(0.0, 0.0, 0.1, 1.0) == pytest.approx(200 * 0.01 ** 0.3, rel=1e-6)
    # w=1 and pure translation points 90 deg off: a1 -> 1, reward -> 0
    assert abs(push_reward(0.01, 0.0, 0.0, 1.0)) < 1e-6
    # 45 deg off: a1 = sqrt(atan(0.01/0.010001)/(pi/2))
    a1 = math.sqrt(math.atan(0.01 / 0.010001) / (math.pi / 2))
    want = (1 - a1) ** 2 * 100 * (2e-4) ** 0.3 * 2
    assert push_reward(0.01, 0.0, 0.01, 0.0) == pytest.approx(want, rel=1e-9)
    assert want == pytest.approx(1.333, abs=1e-3)
    with pytest.raises(ValueError):
        push_reward(0, 0, 0, 1.5)


def test_env_spaces_obs_and_step():
    env = make_twin_env(robots=8, w=0.0, seed=0, episode_steps=3)
    assert env.action_space.shape == (2,) and env.action_space.high[0] == pytest.approx(0.015)
    assert env.observation_space["robots"].shape == (8, 2)
    obs, info = env.reset(seed=5)
    assert env.observation_space.contains(obs)
    assert np.allclose(info["part_pose"], 0.0)
    for k in range(3):
        obs, r, term, trunc, info = env.step(np.array([0.5, 0.0]))    # capped to 0.015
        assert np.isfinite(r) and not term and trunc == (k == 2)
        assert set(info) >= {"part_pose", "part_delta"}
        assert np.linalg.norm(info["light_step"]) == pytest.approx(0.015)
    p = env.twin.part_poses()[0]
    assert np.allclose(obs["light"], env.twin.light.xy - p[:2])
    assert np.allclose(obs["robots"], env.twin.robot_xy() - p[:2])
    assert env.twin.time == pytest.approx(3.0)
    with pytest.raises(ValueError):
        env.step(np.array([np.nan, 0.0]))


def test_env_reward_is_the_formula_on_the_part_delta():
    env = make_twin_env(robots=15, w=0.5, seed=1)
    env.reset(seed=2, options={"init": "ring"})
    rewards = []
    for _ in range(15):
        _, r, _, _, info = env.step(np.array([0.015, 0.0]))
        d = info["part_delta"]
        assert r == pytest.approx(push_reward(d[0], d[1], d[2], 0.5))
        rewards.append(r)
    assert any(abs(r) > 1e-3 for r in rewards)                 # the swarm did move the part


def test_env_initial_state_heuristics():
    env = make_twin_env(robots=15, seed=0)
    obs, info = env.reset(seed=3, options={"init": "ring"})
    assert np.allclose(obs["light"], 0.0)
    assert np.all(np.abs(np.hypot(*obs["robots"].T) - 0.18) < 0.03)
    obs, _ = env.reset(seed=3, options={"init": "light_circle", "light_radius": 0.25})
    assert np.hypot(*obs["light"]) == pytest.approx(0.25)
    assert np.median(np.hypot(*(obs["robots"] - obs["light"]).T)) < 0.1
    kinds = {env.reset(seed=s)[1]["init"] for s in range(12)}
    assert kinds == {"ring", "light_circle"}
    with pytest.raises(ValueError):
        env.reset(options={"init": "spiral"})


def test_env_is_deterministic_for_a_seed():
    def roll(seed):
        env = make_twin_env(robots=10, model="phototaxis", shape="T", seed=0)
        obs, _ = env.reset(seed=seed)
        out = [obs["robots"].copy()]
        for _ in range(5):
            obs, *_ = env.step(np.array([0.01, -0.005]))
            out.append(obs["robots"].copy())
        return np.array(out)
    assert np.array_equal(roll(7), roll(7))
    assert not np.array_equal(roll(7), roll(8))


def test_make_twin_env_overrides_and_errors():
    env = make_twin_env(robots=4, shape="L", model="phototaxis", w=1.0)
    assert env.part.shape == "L" and env.cfg.robots.model == "phototaxis" and env.w == 1.0
    cfg = config_from_dict({"robots": {"count": 6}, "parts": [{"shape": "rect"}]})
    assert make_twin_env(cfg).observation_space["robots"].shape == (6, 2)
    for bad in ({"shape": "star"}, {"model": "fast"}, {"robots": -1}, {"w": 2.0}):
        with pytest.raises(ConfigError):
            make_twin_env(**bad)


def test_light_step_motion_caps_each_jump():
    light = TwinLight(LightConfig(x=0.0, y=0.0, motion="step", max_step=0.015), TABLE)
    moved = light.move(0.3, 0.4)
    assert np.linalg.norm(moved) == pytest.approx(0.015)
    assert np.allclose(light.xy, [0.009, 0.012])
    light.set_target(0.009, 0.1)
    assert np.allclose(light.xy, [0.009, 0.027])


def test_light_target_motion_caps_speed_and_clamps_to_table():
    light = TwinLight(LightConfig(x=0.0, y=0.0, motion="target", max_speed=0.05), TABLE)
    light.set_target(2.0, 0.0, intensity=0.5, radius=0.1)
    assert np.allclose(light.target, [0.6, 0.0])
    for _ in range(10):
        light.update(0.1)
    assert np.allclose(light.xy, [0.05, 0.0])
    for _ in range(200):
        light.update(0.1)
    assert np.allclose(light.xy, [0.6, 0.0])
    assert light.state.intensity == 0.5 and light.state.radius == 0.1
    with pytest.raises(ValueError):
        light.set_target(0.0, 0.0, intensity=2.0)


def test_light_profiles():
    d = np.array([0.0, 0.1, 0.2, 0.3])
    assert np.allclose(profile_intensity("flat", d, 0.2, 0.8), [0.8, 0.8, 0.8, 0.0])
    assert np.allclose(profile_intensity("cone", d, 0.2, 1.0), [1.0, 0.5, 0.0, 0.0])
    g = profile_intensity("gaussian", d, 0.2, 1.0)
    assert g[0] == 1.0 and g[2] == pytest.approx(math.exp(-2.0)) and np.all(np.diff(g) < 0)
