"""The GP policy's prior mean (the hand-made push field) and the part-frame rollouts."""
from dataclasses import replace

import numpy as np
import pytest

from controller.embedding import SwarmBatch, pad_swarms
from controller.kernels import StateBatch
from controller.movement import MovementPolicies
from controller.policy import GPPolicy, PolicyFileError, load_policy, save_policy
from controller.prior import PushPrior, prior_from_dict
from controller.rollout import EnvFactory, EpisodeSpec, RolloutRunner


def _state(light, robots):
    return StateBatch(np.asarray(light, float).reshape(1, 2), SwarmBatch.single(np.asarray(robots, float)))


def _blob(centre, n=15, seed=0):
    return np.asarray(centre) + np.random.default_rng(seed).normal(0, 0.01, (n, 2))


def test_swarm_behind_the_part_is_pushed_along_x():
    prior = PushPrior(w=0.0)
    robots = _blob((-0.14, 0.0))
    a = prior(_state((-0.12, 0.0), robots))[0]
    assert a[0] > 0.012 and abs(a[1]) < 0.3 * a[0]
    assert np.linalg.norm(a) <= prior.max_action + 1e-12


def test_swarm_in_front_is_led_round_the_part_not_through_it():
    prior = PushPrior(w=0.0)
    robots = _blob((0.2, 0.03))
    light = robots.mean(0)
    a = prior(_state(light, robots))[0]
    # The target lies beside the part, so the light moves mostly sideways (to +y, the side the swarm is on).
    assert a[1] > 0 and abs(a[1]) > abs(a[0]) * 0.5
    target = prior.targets(_state(light, robots))[0]
    assert np.linalg.norm(target) > prior.part_radius


def test_swarm_off_centre_behind_the_part_is_drawn_to_the_middle():
    prior = PushPrior(w=0.0)
    up = prior.targets(_state((-0.12, 0.04), _blob((-0.14, 0.04))))[0]
    down = prior.targets(_state((-0.12, -0.04), _blob((-0.14, -0.04))))[0]
    assert up[1] < 0 < down[1]


def test_turning_prior_pushes_the_minus_y_face_off_centre():
    prior = PushPrior(w=1.0)
    cap = prior.turn_fraction * prior.part_radius
    robots = _blob((cap, -0.13))
    t = prior.targets(_state((cap, -0.11), robots))[0]
    assert t[1] > 0.1 and t[0] > 0  # ahead along +y, right of centre: a counter-clockwise torque


def test_batches_with_padding_match_single_states():
    prior = PushPrior(w=0.25)
    rng = np.random.default_rng(3)
    swarms = [rng.normal(c, 0.02, (n, 2)) for c, n in (((-0.2, 0.1), 4), ((0.2, -0.1), 15), ((0.0, 0.25), 9))]
    lights = np.array([s.mean(0) for s in swarms])
    batch = StateBatch(lights, pad_swarms(swarms))
    one = np.array([prior(_state(l, s))[0] for l, s in zip(lights, swarms)])
    np.testing.assert_allclose(prior(batch), one, atol=1e-12)


def test_dict_round_trip_and_errors():
    p = PushPrior(w=0.5, gain=0.7)
    assert prior_from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="unknown prior mean keys"):
        prior_from_dict({"kind": "push", "speed": 1.0})
    with pytest.raises(ValueError, match="kind"):
        prior_from_dict({"kind": "circle"})
    with pytest.raises(ValueError, match="finite"):
        prior_from_dict({"w": float("nan")})


def test_policy_file_keeps_the_prior_mean(tmp_path):
    p = GPPolicy.prior(metadata={"w": 0.0, "part": "square", "n_robots": 15}, prior_mean=PushPrior(w=0.0))
    path = save_policy(tmp_path / "p.npz", p)
    q = load_policy(path)
    assert q.prior_mean == p.prior_mean
    robots = _blob((-0.14, 0.0))
    np.testing.assert_allclose(q.act((-0.12, 0.0), robots), p.act((-0.12, 0.0), robots))
    assert np.linalg.norm(q.act((-0.12, 0.0), robots)) > 0.01  # an untrained policy already moves


def test_bad_prior_mean_in_a_file_is_named(tmp_path):
    p = GPPolicy.prior(metadata={"w": 0.0, "part": "square", "n_robots": 15}, prior_mean=PushPrior())
    p.metadata["prior_mean"] = None
    arrays, meta = p.to_arrays()
    meta["prior_mean"] = {"kind": "push", "lead": "far"}
    import json
    with open(tmp_path / "bad.npz", "wb") as fh:
        np.savez(fh, metadata=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(PolicyFileError, match="metadata.prior_mean"):
        load_policy(tmp_path / "bad.npz")


class _TurnedEnv:
    """A one-robot env whose part is turned by 90 degrees: the light moves by the action."""

    def reset(self, *, seed=None, options=None):
        self.light = np.array([0.1, 0.0])
        return self._obs(), {"part_pose": np.array([0.0, 0.0, np.pi / 2])}

    def _obs(self):
        return {"light": self.light.copy(), "robots": self.light[None].copy()}

    def step(self, action):
        self.light = self.light + np.asarray(action)
        return self._obs(), 0.0, False, False, {"part_pose": np.array([0.0, 0.0, np.pi / 2])}


def _turned_env():
    return _TurnedEnv()


def test_part_frame_rollouts_turn_states_and_actions():
    meta = {"w": 1.0, "part": "square", "n_robots": 1, "frame": "part"}
    pol = GPPolicy.prior(1e-12, 1e-12, metadata=meta, prior_mean=PushPrior(w=1.0))
    with RolloutRunner(EnvFactory(_turned_env), progress=False) as run:
        tr = run.run(pol, [EpisodeSpec(0, 1, {})], 2, mean_action=True)
    # World (0.1, 0) is (0, -0.1) in the frame of a part turned by +90 degrees.
    np.testing.assert_allclose(tr.states.light[0], [0.0, -0.1], atol=1e-12)
    # The stored action is in the part frame, and the light moved by it turned back.
    a = tr.actions[0]
    moved = tr.next_states.light[0] - tr.states.light[0]
    np.testing.assert_allclose(moved, a, atol=1e-12)


def test_turning_policies_choose_the_face_that_closes_the_position_error():
    meta = {"w": 1.0, "part": "square", "n_robots": 15, "frame": "part"}
    mp = MovementPolicies([GPPolicy.prior(metadata=meta, prior_mean=PushPrior(w=1.0))])
    robots = _blob((0.0, -0.14))
    for e_pos in ((0.0, 0.05), (0.05, 0.0), (0.0, -0.05), (-0.05, 0.0)):
        step = mp.act((0.0, 0.0, 0.0), (e_pos[0], e_pos[1], 1.5), robots.mean(0), robots)
        push = step.frame.to_world(np.array([0.0, 1.0]))
        assert np.dot(push, e_pos) > 0.04


def test_config_turn_fraction_sets_the_turning_push_line():
    from arena.errors import ConfigError
    from controller.acreps import prior_mean_for
    from controller.train_config import train_config_from_dict

    cfgs = {f: train_config_from_dict({"task": {"w": 1.0, "frame": "part"},
                                       "gp": {"prior_mean": "push", "prior_turn_fraction": f}})
            for f in (0.35, 0.625)}
    priors = {f: prior_mean_for(c) for f, c in cfgs.items()}
    assert priors[0.35].turn_fraction == 0.35 and priors[0.625].turn_fraction == 0.625
    # The swarm waits below the -y face, nearer its middle with the smaller fraction.
    spots = {f: p.swarm_spot(15) for f, p in priors.items()}
    assert spots[0.35][1] < -0.1 and spots[0.625][1] < -0.1
    assert 0.0 < spots[0.35][0] < spots[0.625][0]
    np.testing.assert_allclose(spots[0.35][0], 0.35 * priors[0.35].part_radius)
    assert train_config_from_dict({}).gp.prior_turn_fraction == PushPrior().turn_fraction
    with pytest.raises(ConfigError, match="prior_turn_fraction"):
        train_config_from_dict({"gp": {"prior_turn_fraction": 1.5}})


def test_config_centre_gain_and_lead_set_the_push_field():
    from arena.errors import ConfigError
    from controller.acreps import prior_mean_for
    from controller.train_config import train_config_from_dict

    cfg = train_config_from_dict({"gp": {"prior_mean": "push", "prior_centre_gain": 3.0, "prior_lead": 0.09}})
    prior = prior_mean_for(cfg)
    assert prior.centre_gain == 3.0 and prior.lead == 0.09
    default = train_config_from_dict({}).gp
    assert (default.prior_centre_gain, default.prior_lead) == (PushPrior().centre_gain, PushPrior().lead)
    # A swarm on its way round the part: the field's light is ``lead`` ahead of the swarm centre.
    robots = _blob((0.0, -0.2))
    states = StateBatch(robots.mean(0)[None], SwarmBatch.single(robots))
    for lead in (0.05, 0.09):
        target = replace(prior, lead=lead).targets(states)[0]
        np.testing.assert_allclose(np.linalg.norm(target - robots.mean(0)), lead, rtol=1e-6)
    # Pushing, a swarm off the push line draws the light against its offset, in proportion to the gain.
    behind = _blob((-0.2, 0.02))
    st = StateBatch(behind.mean(0)[None], SwarmBatch.single(behind))
    ys = [replace(prior, centre_gain=g).targets(st)[0, 1] for g in (2.0, 3.0)]
    assert ys[1] < ys[0] < 0.0
    for key, bad in (("prior_centre_gain", -1.0), ("prior_lead", 0.0)):
        with pytest.raises(ConfigError, match=key):
            train_config_from_dict({"gp": {key: bad}})
