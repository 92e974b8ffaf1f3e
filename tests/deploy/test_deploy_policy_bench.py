"""``kbarena bench policy``: its rollout profile on the single and on the batched twin."""
import numpy as np
import pytest

from deploy.bench.policy import _policy, _rollout_profile


@pytest.mark.parametrize("target", ["deploy.envs:make_twin_env", "deploy.envs:make_twin_vector_env"])
def test_rollout_profile_steps_single_and_batched_twins(target):
    policy = _policy(np.random.default_rng(0), n_support=20, n_samples=200)
    out = _rollout_profile(policy, target, seed=3, batch=3, steps=4)
    assert out["env_batched"] is (target.endswith("vector_env"))
    assert out["decision_ms_per_step_batch5"] > 0 and out["env_ms_per_episode_step"] > 0
    assert 0 < out["decision_share"] < 1
