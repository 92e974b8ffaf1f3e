"""A policy in the part's frame gives the same episodes through the batched twin env as through one env each."""
import numpy as np

from controller.policy import GPPolicy
from controller.prior import PushPrior
from controller.rollout import EnvFactory, RolloutRunner, episode_specs


def test_part_frame_rollouts_through_the_batched_env_equal_one_env_per_episode():
    meta = {"w": 1.0, "part": "square", "n_robots": 6, "frame": "part"}
    policy = GPPolicy.prior(0.1, 0.05, metadata=meta, prior_mean=PushPrior(w=1.0))
    specs = episode_specs(np.random.SeedSequence(4), 3, ring_probability=0.0, light_radius=0.16)
    kw = {"w": 1.0, "shape": "square", "robots": 6}
    got = []
    for name in ("make_twin_env", "make_twin_vector_env"):
        with RolloutRunner(EnvFactory(f"deploy.envs:{name}", kw), progress=False, episodes_per_chunk=3) as r:
            got.append(r.run(policy, specs, 40))
    a, b = got
    for x, y in ((a.actions, b.actions), (a.rewards, b.rewards), (a.states.light, b.states.light),
                 (a.next_states.light, b.next_states.light)):
        np.testing.assert_allclose(x, y, atol=1e-12)
    # The swarm reached the part and moved it (the heading changes, so the frames differ from the world axes).
    assert np.abs(a.rewards).max() > 0.0


def test_world_frame_rollouts_of_a_learned_policy_are_bit_for_bit_those_of_one_env_per_episode():
    from pathlib import Path

    from controller.policy import load_policy

    policy = load_policy(Path(__file__).parents[2] / "deploy" / "policies" / "square_w0.npz")
    assert policy.n_support > 0 and policy.metadata.get("frame", "world") == "world"
    specs = episode_specs(np.random.SeedSequence(9), 4, ring_probability=0.5, light_radius=0.2)
    kw = {"w": 0.0, "shape": "square", "robots": policy.metadata["n_robots"]}
    got = []
    for name in ("make_twin_env", "make_twin_vector_env"):
        with RolloutRunner(EnvFactory(f"deploy.envs:{name}", kw), progress=False, episodes_per_chunk=4) as r:
            got.append(r.run(policy, specs, 25))
    a, b = got
    for x, y in ((a.actions, b.actions), (a.rewards, b.rewards), (a.states.light, b.states.light),
                 (a.states.swarm.points, b.states.swarm.points), (a.next_states.swarm.points,
                                                                  b.next_states.swarm.points),
                 (a.terminal, b.terminal), (a.episode, b.episode)):
        np.testing.assert_array_equal(x, y)
    assert len(a) == 100 and np.abs(a.rewards).max() > 0.0
