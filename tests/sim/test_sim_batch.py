"""Batched arenas and the batched push env: each sub-environment is the
single env, bit for bit, and the gymnasium.vector conventions hold."""
import numpy as np
import pytest

from arena.config import config_from_dict
from sim.batch import TwinBatch
from sim.env import KilobotPushEnv
from sim.vector_env import KilobotPushVectorEnv
from sim.world import Twin


def _cfg(**robots):
    return config_from_dict({"robots": {"count": 15, **robots}, "parts": [{"shape": "square"}],
                             "light": {"motion": "target", "x": -0.2, "y": 0.05}})


@pytest.mark.parametrize("model", ["direct", "phototaxis"])
def test_batch_arenas_follow_single_twins_bit_for_bit(model):
    # noise-free sensors: the batch's one noise stream is then no difference
    cfg = _cfg(model=model, sensor_noise=0.0)
    batch = TwinBatch(cfg, 3, seed=5)
    twins = [Twin(cfg, seed=5 + j) for j in range(3)]
    for k in range(12):
        batch.light.move(np.full((3, 2), 0.01))
        for t in twins:
            t.move_light(0.01, 0.01)
        batch.step(10)
        for t in twins:
            t.step(10)
    robots, parts = batch.poses()
    for j, t in enumerate(twins):
        np.testing.assert_array_equal(robots[j], t.robot_xy())
        np.testing.assert_array_equal(parts[j], t.part_poses())
        np.testing.assert_array_equal(batch.robot_heading()[j], t.robot_heading())
    assert np.all(batch.time() == twins[0].time)
    assert np.abs(robots - robots[:, :1]).max() > 0.01       # robots really moved apart from one another


def test_vector_env_sub_envs_are_the_single_env():
    single = KilobotPushEnv(_cfg(), w=0.5)
    venv = KilobotPushVectorEnv(3, _cfg(), w=0.5)
    seeds, inits = [21, 22, 23], ["ring", "light_circle", "mixed"]
    obs, info = venv.reset(seed=seeds, options={"init": inits, "light_radius": 0.2})
    acts = np.random.default_rng(1).uniform(-0.02, 0.02, (15, 3, 2))
    got = [venv.step(a) for a in acts]
    for j in range(3):
        o, _ = single.reset(seed=seeds[j], options={"init": inits[j], "light_radius": 0.2})
        np.testing.assert_array_equal(o["robots"], obs["robots"][j])
        for t in range(15):
            o, r, term, trunc, inf = single.step(acts[t, j])
            np.testing.assert_array_equal(o["robots"], got[t][0]["robots"][j])
            np.testing.assert_array_equal(o["light"], got[t][0]["light"][j])
            assert r == got[t][1][j] and term == got[t][2][j] and trunc == got[t][3][j]
            np.testing.assert_array_equal(inf["light_step"], got[t][4]["light_step"][j])
    assert venv.observation_space.contains(got[-1][0])


def test_vector_env_autoresets_on_the_next_step_and_by_mask():
    venv = KilobotPushVectorEnv(2, _cfg(), episode_steps=3)
    obs, _ = venv.reset(seed=4)
    a = np.full((2, 2), 0.01)
    for _ in range(2):
        _, _, _, trunc, _ = venv.step(a)
        assert not trunc.any()
    last, _, _, trunc, _ = venv.step(a)
    assert trunc.all()
    new, rew, term, trunc, info = venv.step(a)        # the next step starts new episodes
    assert not trunc.any() and not term.any() and np.all(rew == 0.0)
    assert not info["_part_delta"].any()
    assert np.abs(new["robots"] - last["robots"]).max() > 0.01
    _, _, _, trunc, _ = venv.step(a)
    assert not trunc.any()
    before = venv.batch.poses()[0].copy()
    obs, info = venv.reset(seed=[None, 9], options={"reset_mask": [False, True], "init": "ring"})
    np.testing.assert_array_equal(venv.batch.poses()[0][0], before[0])
    assert list(info["_init"]) == [False, True] and info["init"][1] == "ring"


def test_vector_env_rejects_bad_input():
    venv = KilobotPushVectorEnv(2, _cfg())
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.array([[np.nan, 0.0], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="unknown reset options"):
        venv.reset(options={"colour": "red"})
    with pytest.raises(ValueError, match="init"):
        venv.reset(options={"init": ["ring", "square"]})
    with pytest.raises(ValueError, match="num_envs"):
        KilobotPushVectorEnv(0, _cfg())


def test_throughput_bench_runs_the_same_episodes_both_ways():
    from deploy.bench._twin_batch import empty_step_us, env_throughput
    r = env_throughput([1, 3], steps=3, robots=6, rounds=1)
    assert r["same_episodes"] is True and r["episodes"] == 3
    assert set(r["steps_per_s"]) == {"single", "1", "3"} and min(r["cpu_steps_per_s"].values()) > 0
    sv = r["solver"]
    assert set(sv) == {"single", "1", "3"} and 0 < sv["3"]["solver_share"] < 1 and sv["single"]["solver_us_per_step"] > 0
    assert sv["3"]["speedup_bound"] == round(sv["single"]["step_us"] / sv["3"]["solver_us_per_step"], 2)
    fixed = empty_step_us(steps=50)
    assert fixed["fixed_solver_cpu_us"] >= 0 and fixed["fixed_step_us"] > 0


def test_solver_parts_takes_the_scene_apart():
    from deploy.bench._twin_batch import SOLVER_PARTS, solver_parts
    r = solver_parts(k=2, actions=2, steps=2, robots=6, rounds=1)
    assert set(r) == set(SOLVER_PARTS) | {"arbiters"} and min(r[p] for p in SOLVER_PARTS) > 0
    assert r["arbiters"] >= 1                               # the start puts robots against the part


def test_phototaxis_episodes_with_their_own_noise_are_the_single_env():
    cfg = _cfg(model="phototaxis")                         # sensor noise on (the default 0.02)
    single = KilobotPushEnv(cfg)
    venv = KilobotPushVectorEnv(3, cfg, noise_streams="episode")
    shared = KilobotPushVectorEnv(3, cfg)
    seeds = [5, 6, 7]
    venv.reset(seed=seeds, options={"init": "light_circle"})
    shared.reset(seed=seeds, options={"init": "light_circle"})
    acts = np.random.default_rng(2).uniform(-0.01, 0.01, (8, 3, 2))
    got = [venv.step(a)[0]["robots"].copy() for a in acts]
    other = [shared.step(a)[0]["robots"].copy() for a in acts]
    for j in range(3):
        single.reset(seed=seeds[j], options={"init": "light_circle"})
        for t in range(8):
            o, *_ = single.step(acts[t, j])
            np.testing.assert_array_equal(o["robots"], got[t][j])
    assert not np.array_equal(got[-1], other[-1])           # one stream for the batch: other episodes
    with pytest.raises(ValueError, match="noise_streams"):
        KilobotPushVectorEnv(2, cfg, noise_streams="robot")


@pytest.mark.parametrize("w", [0.0, 0.25, 0.5, 1.0])
def test_batched_rewards_are_the_single_env_rewards_bit_for_bit(w):
    from sim.reward import push_reward
    from sim.reward import push_rewards
    rng = np.random.default_rng(int(w * 8))
    scale = 10.0 ** rng.integers(-7, 0, (4000, 1))
    delta = rng.normal(0.0, 1.0, (4000, 3)) * scale
    delta[:5] = [[0.0, 0.0, 0.0], [-1e-6, 0.0, 0.0], [1e-3, -2e-3, 0.0], [0.0, 0.0, -0.1], [-0.02, 0.01, 0.3]]
    with np.errstate(divide="ignore", invalid="ignore"):
        got = push_rewards(delta, w)
        want = np.array([push_reward(dx, dy, dth, w) for dx, dy, dth in delta.tolist()])
    np.testing.assert_array_equal(got, want)
