"""The push envs as training gets them: by factory or by gymnasium id, and
rollouts through the batched env the same as through one env per episode."""
import gymnasium as gym
import numpy as np
import pytest

from arena.errors import ConfigError
from controller.policy import GPPolicy
from controller.rollout import EnvFactory, RolloutRunner, episode_specs
from deploy.envs import ENV_ID, make_env, make_twin_vector_env
from sim.env import KilobotPushEnv
from sim.vector_env import KilobotPushVectorEnv


def test_registered_id_gives_single_and_batched_env():
    venv = gym.make_vec(ENV_ID, num_envs=3, robots=6, shape="square")
    assert isinstance(venv, KilobotPushVectorEnv) and venv.num_envs == 3
    assert venv.single_observation_space["robots"].shape == (6, 2)
    assert venv.action_space.shape == (3, 2)
    single = make_env(n_robots=6, part="square", w=0.5)
    assert isinstance(single.unwrapped, KilobotPushEnv) and single.unwrapped.w == 0.5
    assert make_env(num_envs=2, n_robots=4).num_envs == 2
    with pytest.raises(ConfigError):
        make_env("kbarena/NoSuchEnv-v0")
    with pytest.raises(ConfigError, match="num_envs"):
        make_twin_vector_env(num_envs=0)
    with pytest.raises(ConfigError, match="noise_streams"):
        make_twin_vector_env(num_envs=2, noise_streams="robot")


def test_rollouts_through_the_batched_env_equal_one_env_per_episode():
    policy = GPPolicy.prior(0.1, 0.05, action_scale=0.015)
    specs = episode_specs(np.random.SeedSequence(3), 5, ring_probability=0.5, light_radius=0.2)
    kw = {"w": 0.0, "shape": "square", "robots": 8}
    got = []
    for name in ("make_twin_env", "make_twin_vector_env"):
        with RolloutRunner(EnvFactory(f"deploy.envs:{name}", kw), progress=False, episodes_per_chunk=5) as r:
            got.append(r.run(policy, specs, 12))
    a, b = got
    assert len(a) == len(b) == 60
    for x, y in ((a.actions, b.actions), (a.rewards, b.rewards), (a.next_states.light, b.next_states.light),
                 (a.episode, b.episode), (a.terminal, b.terminal)):
        np.testing.assert_array_equal(x, y)
    assert np.abs(a.rewards).max() > 0.0
