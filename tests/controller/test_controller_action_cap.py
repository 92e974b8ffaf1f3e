"""Training stores the sampled actions before their norm is capped.

The env moves the light by the capped step, but the pool keeps the uncapped
sample, so the GP is fit to the Gaussian it sampled from.  Fit to capped
samples, the mean shrinks wherever it sits at the cap (every sample longer
than the cap is pulled in), and the steps get shorter iteration by iteration.
"""
from pathlib import Path

import numpy as np

from controller.acreps import learn_policy
from controller.policy import GPPolicy, clip_norm
from controller.prior import PushPrior
from controller.rollout import EnvFactory, RolloutRunner, episode_specs
from controller.train_config import TrainConfig

import importlib.util

_spec = importlib.util.spec_from_file_location("toy_env_for_cap", Path(__file__).with_name("controller_toy_env.py"))
_toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_toy)

RECEIVED: list[np.ndarray] = []


class RecordingToyEnv(_toy.ToyPushEnv):
    def step(self, action):
        RECEIVED.append(np.array(action, dtype=np.float64))
        return super().step(action)


def make_recording_env(**kwargs):
    return RecordingToyEnv(**kwargs)


def _pool(policy, n_eps=4, steps=30):
    RECEIVED.clear()
    specs = episode_specs(np.random.SeedSequence(11), n_eps, ring_probability=0.0, light_radius=0.2)
    factory = EnvFactory(make_recording_env, {"n_robots": 8})
    return RolloutRunner(factory, workers=1, progress=False, episodes_per_chunk=n_eps).run(policy, specs, steps)


def test_rollout_stores_the_uncapped_sample_and_steps_the_env_with_the_capped_one():
    # A 4 mm cap against a 5.8 mm exploration std: most samples are longer than the cap.
    policy = GPPolicy.prior(max_action=0.004)
    pool = _pool(policy)
    norms = np.linalg.norm(pool.actions, axis=1)
    assert np.mean(norms > 0.004 + 1e-9) > 0.5
    # The env saw exactly the capped version of every stored action (episodes step in lockstep).
    received = np.array(RECEIVED)
    assert len(received) == len(pool)
    stored = pool.actions.reshape(4, 30, 2).transpose(1, 0, 2).reshape(-1, 2)
    np.testing.assert_allclose(received, clip_norm(stored, 0.004), atol=1e-15)
    assert np.all(np.linalg.norm(received, axis=1) <= 0.004 + 1e-12)
    # The stored samples are the policy's Gaussian: zero mean, std sqrt(0.1 + 0.05) x 15 mm per axis.
    assert np.all(np.abs(pool.actions.mean(0)) < 0.001)
    np.testing.assert_allclose(pool.actions.std(0), np.sqrt(0.15) * 0.015, rtol=0.15)


def test_a_policy_update_keeps_a_mean_that_sits_at_the_cap():
    """On the policy's own samples, with the push field as prior mean (mostly at the 15 mm cap),
    the updated mean keeps its length: the residual the GP fits has no inward bias."""
    prior = PushPrior(w=0.0, part_radius=0.106, max_action=0.015)
    cfg = TrainConfig().replace(task={"n_robots": 8}, acreps={"n_features": 30, "max_samples": 500},
                                gp={"n_support": 30, "prior_mean": "push"})
    behaviour = GPPolicy.prior(prior_mean=prior, metadata={"w": 0.0, "part": "square", "n_robots": 8})
    pool = _pool(behaviour, n_eps=6, steps=40)
    at_cap = np.linalg.norm(behaviour.prior_actions(pool.states), axis=1) > 0.0149
    assert at_cap.mean() > 0.5
    # The stored residuals about the mean have no component along it (capped ones would point inwards).
    mean_dir = behaviour.prior_actions(pool.states)[at_cap]
    mean_dir /= np.linalg.norm(mean_dir, axis=1, keepdims=True)
    radial = np.einsum("ij,ij->i", pool.actions[at_cap] - behaviour.prior_actions(pool.states)[at_cap], mean_dir)
    assert abs(radial.mean()) < 3 * radial.std() / np.sqrt(len(radial)) + 2e-4
    policy, _ = learn_policy(pool, behaviour, cfg, np.random.default_rng(0))
    mean, _ = policy.mean_and_std(pool.states.take(np.flatnonzero(at_cap)))
    steps = np.linalg.norm(clip_norm(mean, 0.015), axis=1)
    assert np.median(steps) > 0.0145
