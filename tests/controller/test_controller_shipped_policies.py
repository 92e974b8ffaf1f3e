"""The policies shipped in deploy/policies/ load, act and carry their value function."""
from pathlib import Path

import numpy as np
import pytest

from controller.movement import MovementPolicies
from controller.policy import load_policy

POLICIES = Path(__file__).resolve().parents[2] / "deploy" / "policies"
SHIPPED = {"square_w0.npz": 0.0, "square_w05.npz": 0.5, "square_w1.npz": 1.0}
MODELS = {**{n: "direct" for n in SHIPPED}, "square_w0_phototaxis.npz": "phototaxis"}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_shipped_policy_loads_and_acts(name):
    p = load_policy(POLICIES / name)
    assert p.w == SHIPPED.get(name, 0.0) and p.metadata["part"] == "square" and p.metadata["n_robots"] == 15
    assert p.metadata["robot_model"] == MODELS[name] and p.metadata["config"]["env"]["kwargs"]["model"] == MODELS[name]
    assert p.metadata["trained_by"] == "kbarena train" and p.value is not None
    assert p.metadata["complete"] and p.metadata["iterations"] == 20
    assert p.metadata["config"]["run"]["episodes"] == 50 and p.metadata["config"]["run"]["steps"] == 250
    rng = np.random.default_rng(0)
    light = np.array([-0.15, 0.02])
    for n in (5, 15, 60):
        robots = light + rng.normal(0, 0.03, (n, 2))
        a = p.act(light, robots)
        assert a.shape == (2,) and np.all(np.isfinite(a))
        assert np.linalg.norm(a) <= p.max_action + 1e-12
        np.testing.assert_array_equal(a, p.act(light, robots))  # mean action is deterministic
    sampled = p.act(light, robots, np.random.default_rng(1))
    assert not np.allclose(sampled, p.act(light, robots))


def test_shipped_set_picks_by_w():
    mp = MovementPolicies([load_policy(POLICIES / n) for n in sorted(SHIPPED)])
    assert sorted(mp.ws.tolist()) == [0.0, 0.5, 1.0]
    step = mp.act((0.0, 0.0, 0.0), (0.3, 0.0, 0.0), (-0.15, 0.0), np.random.default_rng(2).normal(0, 0.03, (15, 2))
                  + [-0.15, 0.0])
    assert step.w_used == 0.0 and step.action.shape == (2,)
