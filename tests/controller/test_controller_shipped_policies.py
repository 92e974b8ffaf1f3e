"""The policies shipped in deploy/policies/ load, act and carry their value function."""
from pathlib import Path

import numpy as np
import pytest

from controller.movement import MovementPolicies
from controller.policy import load_policy
from controller.train_config import load_train_config, train_config_from_dict

POLICIES = Path(__file__).resolve().parents[2] / "deploy" / "policies"
CONFIGS = POLICIES.parent / "configs"
TAGS = {"w0": 0.0, "w025": 0.25, "w05": 0.5, "w075": 0.75, "w1": 1.0}
SHIPPED = {f"square_{t}.npz": w for t, w in TAGS.items()}
SHIPPED.update({f"square_{t}_phototaxis.npz": w for t, w in TAGS.items()})
MODELS = {n: "phototaxis" if "phototaxis" in n else "direct" for n in SHIPPED}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_shipped_policy_loads_and_acts(name):
    p = load_policy(POLICIES / name)
    assert p.w == SHIPPED[name] and p.metadata["part"] == "square" and p.metadata["n_robots"] == 15
    assert p.metadata["robot_model"] == MODELS[name] and p.metadata["config"]["env"]["kwargs"]["model"] == MODELS[name]
    assert p.metadata["trained_by"] == "kbarena train" and p.value is not None
    assert p.metadata["complete"] and p.metadata["iterations"] == p.metadata["config"]["run"]["iterations"]
    # The shipped file is what its config in deploy/configs/ trains (all but the output path).
    tag = name.removeprefix("square_").removesuffix(".npz")
    cfg = load_train_config(CONFIGS / f"train_{tag}.toml").to_dict()
    # Read back through the loader: keys added since the file was trained take
    # their defaults, which is what the file's own prior mean holds.
    stored = train_config_from_dict(p.metadata["config"]).to_dict()
    for section in ("task", "init", "acreps", "gp", "kernel", "env"):
        assert stored[section] == cfg[section], section
    assert {k: v for k, v in stored["run"].items() if k != "output"} == \
        {k: v for k, v in cfg["run"].items() if k != "output"}
    assert p.prior_mean is not None and p.prior_mean.w == p.w
    assert p.metadata["frame"] == ("part" if p.w == 1.0 else "world")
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


def test_every_shipped_policy_has_its_learning_curve():
    for name in SHIPPED:
        stem = name.removesuffix(".npz")
        for ext in ("csv", "png"):
            assert (POLICIES / f"{stem}_curve.{ext}").is_file(), f"{stem}_curve.{ext}"


def test_shipped_set_picks_by_w():
    mp = MovementPolicies([load_policy(POLICIES / n) for n in ("square_w0.npz", "square_w05.npz", "square_w1.npz")])
    assert sorted(mp.ws.tolist()) == [0.0, 0.5, 1.0]
    step = mp.act((0.0, 0.0, 0.0), (0.3, 0.0, 0.0), (-0.15, 0.0), np.random.default_rng(2).normal(0, 0.03, (15, 2))
                  + [-0.15, 0.0])
    assert step.w_used == 0.0 and step.action.shape == (2,)
