"""AC-REPS end to end on the toy pushing env: learning, repeatability, runners."""
from pathlib import Path

import numpy as np
import pytest

from controller.acreps import env_factory_for, task_kwargs, train
from controller.policy import GPPolicy, load_policy, save_policy
from controller.rollout import EnvFactory, RolloutRunner, episode_specs, parse_observation
from controller.train_config import TrainConfig, load_train_config

TOY = str(Path(__file__).with_name("controller_toy_env.py")) + ":make_toy_env"


def small_config(**run) -> TrainConfig:
    return TrainConfig().replace(
        run={"iterations": 2, "episodes": 4, "steps": 20, "workers": 1, "seed": 3, **run},
        env={"factory": TOY}, task={"n_robots": 6},
        acreps={"max_samples": 60, "n_features": 20}, gp={"n_support": 20})


@pytest.mark.slow
def test_short_training_run_improves_reward():
    cfg = TrainConfig().replace(
        run={"iterations": 8, "episodes": 12, "steps": 80, "workers": 1, "seed": 0},
        env={"factory": TOY}, task={"n_robots": 8},
        acreps={"max_samples": 1500, "n_features": 100}, gp={"n_support": 100},
        init={"light_radius_end": 0.165})
    res = train(cfg, progress=False)
    rewards = [h.mean_reward for h in res.history]
    assert all(h.reps_accepted for h in res.history)
    # The gain is noisy: an LSTD/REPS update moves by about 1 % when the swarm
    # distances move by 1e-12, so rounding alone picks the path (seeds 0 to 2
    # give 0.019 to 0.067 with float64 MMD sums, 0.001 to 0.055 with float32).
    assert np.mean(rewards[-2:]) > np.mean(rewards[:2]) + 0.01
    assert res.policy.n_support == 100 and res.policy.w == 0.0


def test_training_is_repeatable_and_pool_is_capped(tmp_path):
    a = train(small_config(), progress=False)
    b = train(small_config(), progress=False)
    assert [h.mean_reward for h in a.history] == [h.mean_reward for h in b.history]
    np.testing.assert_array_equal(a.policy.gp.alpha, b.policy.gp.alpha)
    assert a.history[-1].pool_size == 60
    path = save_policy(tmp_path / "toy.npz", a.policy)
    loaded = load_policy(path)
    assert loaded.metadata["config"]["acreps"]["max_samples"] == 60
    assert loaded.metadata["n_robots"] == 6


def test_worker_processes_give_the_same_episodes_as_in_process():
    factory = env_factory_for(small_config())
    policy = GPPolicy.prior()
    specs = episode_specs(np.random.SeedSequence(5), 4, ring_probability=0.5, light_radius=0.2)
    local = RolloutRunner(factory, workers=1, progress=False).run(policy, specs, 15)
    with RolloutRunner(factory, workers=2, progress=False, episodes_per_chunk=1) as pool:
        remote = pool.run(policy, specs, 15)
    np.testing.assert_array_equal(local.rewards, remote.rewards)
    np.testing.assert_array_equal(local.actions, remote.actions)
    assert len(local) == 60 and set(local.episode) == {0, 1, 2, 3}


def test_dask_runner_matches_in_process():
    import distributed
    factory = env_factory_for(small_config())
    policy = GPPolicy.prior()
    specs = episode_specs(np.random.SeedSequence(6), 3, ring_probability=0.5, light_radius=0.2)
    local = RolloutRunner(factory, progress=False).run(policy, specs, 10)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = RolloutRunner(factory, scheduler=client, progress=False).run(policy, specs, 10)
    np.testing.assert_array_equal(local.rewards, remote.rewards)


def test_factory_arguments_follow_the_factory_signature():
    def twin_like(*, robots, shape, w=0.0, seed=None):
        return None

    assert task_kwargs(twin_like, w=0.5, part="T", n_robots=9) == {"w": 0.5, "shape": "T", "robots": 9}
    with pytest.raises(ValueError, match="n_robots or robots"):
        task_kwargs(lambda w, part: None, w=0.0, part="square", n_robots=1)
    with pytest.raises(ValueError, match="cannot import"):
        EnvFactory("no_such_module_xyz:make").resolve()


def test_observations_are_validated():
    with pytest.raises(ValueError, match="'robots'"):
        parse_observation({"light": np.zeros(2)})
    with pytest.raises(ValueError, match="shape"):
        parse_observation({"light": np.zeros(3), "robots": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="NaN"):
        parse_observation({"light": np.zeros(2), "robots": np.full((2, 2), np.nan)})


def test_train_config_file_errors_name_key(tmp_path):
    p = tmp_path / "train.toml"
    p.write_text('[run]\niterations = 4\n[env]\nfactory = "x:y"\n[env.kwargs]\nepisode_steps = 10\n')
    cfg = load_train_config(p)
    assert cfg.run.iterations == 4 and cfg.env.kwargs == {"episode_steps": 10}
    p.write_text("[acreps]\nepsilon = -1\n")
    with pytest.raises(Exception, match=r"train.toml, key 'acreps.epsilon'"):
        load_train_config(p)
    p.write_text("[gp]\nnoise = 1\n")
    with pytest.raises(Exception, match="unknown key"):
        load_train_config(p)
