"""The shipped movement policies really push, and their training configs reproduce them.

A regression in learning, in the prior mean or in the policy files shows up
here as a part that no longer reaches its goal.
"""
from pathlib import Path

import numpy as np
import pytest

from controller.acreps import train
from controller.policy import save_policy
from controller.train_config import load_train_config
from deploy.evaluation import PushTask, push_episode

ROOT = Path(__file__).resolve().parents[2]
POLICIES = ROOT / "deploy" / "policies"
CONFIGS = ROOT / "deploy" / "configs"


@pytest.mark.parametrize("name,model", [("square_w0.npz", "direct"), ("square_w0_phototaxis.npz", "phototaxis")])
def test_shipped_w0_policy_pushes_the_square_03m_on_seed_0(name, model):
    task = PushTask(distance=0.3, tolerance=0.03, time_limit=300.0)
    row = push_episode("policy", (str(POLICIES / name),), model, 0, task)
    assert row["success"], row
    assert row["time_s"] <= 250.0, row
    assert row["dx_m"] > 0.25 and abs(row["dy_m"]) < 0.05, row


def test_shipped_w1_policy_turns_the_square_on_seed_0():
    task = PushTask(distance=0.0, tolerance=0.03, time_limit=300.0, theta_deg=90.0, angle_tolerance_deg=10.0)
    row = push_episode("policy", (str(POLICIES / "square_w1.npz"),), "direct", 0, task)
    # A counter-clockwise quarter turn in place (187 s; the turner that walked
    # round the part either way took 346 s).
    assert row["success"] and row["time_s"] <= 260.0, row
    assert row["dtheta_deg"] > 80.0 and np.hypot(row["dx_m"], row["dy_m"]) < 0.03, row


def test_shipped_phototaxis_w1_policy_turns_the_square_on_seed_0():
    task = PushTask(distance=0.0, tolerance=0.03, time_limit=320.0, theta_deg=90.0, angle_tolerance_deg=10.0)
    row = push_episode("policy", (str(POLICIES / "square_w1_phototaxis.npz"),), "phototaxis", 0, task)
    # The slower, spread phototaxis swarm turns the part by walking round it one way only.
    assert row["success"] and row["time_s"] <= 290.0, row
    assert row["dtheta_deg"] > 80.0 and np.hypot(row["dx_m"], row["dy_m"]) < 0.03, row


def test_training_config_reproduces_the_shipped_policy_on_a_short_run(tmp_path):
    """The shipped w = 0 config, cut to a tiny schedule, gives a policy that pushes like the shipped one."""
    cfg = load_train_config(CONFIGS / "train_w0.toml")
    cfg = cfg.replace(run={"iterations": 1, "episodes": 2, "steps": 25, "workers": 1,
                           "output": str(tmp_path / "tiny.npz")},
                      acreps={"n_features": 20, "max_samples": 50}, gp={"n_support": 20})
    res = train(cfg, progress=False)
    path = save_policy(tmp_path / "tiny.npz", res.policy)
    task = PushTask(distance=0.3, tolerance=0.03, time_limit=90.0)
    for seed in (1, 2):
        tiny = push_episode("policy", (str(path),), "direct", seed, task)
        shipped = push_episode("policy", (str(POLICIES / "square_w0.npz"),), "direct", seed, task)
        assert tiny["dx_m"] > 0.1 and shipped["dx_m"] > 0.1, (tiny, shipped)
        assert abs(tiny["dx_m"] - shipped["dx_m"]) < 0.1, (tiny, shipped)


@pytest.mark.slow
def test_shipped_phototaxis_w1_policy_closes_the_position_once_the_heading_is_done():
    """Seed 7 turns far enough by 300 s with the part 0.035 m off its place; the
    last push comes from whichever end of a face the swarm reaches first (with
    the end chosen by the sign of the heading error it walked round the part
    for 100-200 s at a time and was still 0.041 m off at 600 s)."""
    task = PushTask(distance=0.0, tolerance=0.03, time_limit=360.0, theta_deg=90.0, angle_tolerance_deg=10.0)
    row = push_episode("policy", (str(POLICIES / "square_w1_phototaxis.npz"),), "phototaxis", 7, task)
    assert row["success"] and row["time_s"] <= 330.0, row
    assert row["dtheta_deg"] > 80.0 and np.hypot(row["dx_m"], row["dy_m"]) < 0.03, row
