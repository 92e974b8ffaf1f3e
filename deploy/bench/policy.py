"""Policy decision time, fast-MMD error and AC-REPS training wall time.

Prints ``{"decide_ms": {"15": .., "100": .., "1000": ..}, "mmd_rel_err_1000": ..,
"rollout_profile": {..}, "train_s": .., "train_iterations": .., "env": ..}``.  ``decide_ms`` is the median
time of one decision (swarm embedding + GP mean) against 300 support states;
``mmd_rel_err_1000`` the Frobenius relative error of the fast (grid) squared
MMD between 1000-robot swarms and the 15-robot support swarms, against the
exact sum.  ``rollout_profile`` splits one rollout step of a worker into the
batched policy decision (5 episodes in lockstep) and the env step.  Training is paper scale (15 robots, 50 episodes x 250 steps per
iteration, 20 iterations; ``--quick``: 3) on the env factory given by ``--env``.
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from controller.acreps import env_factory_for, task_kwargs, train
from controller.embedding import RFFEmbedding, SupportEmbedding, SwarmBatch, mmd2_gram, mmd2_gram_fast
from controller.kernels import Bandwidths, KernelSpec, StateBatch, state_kernel
from controller.policy import GPPolicy
from controller.rollout import EnvFactory, _load_target, observation_arrays
from controller.sparse_gp import fit_weighted_sparse_gp
from controller.train_config import TrainConfig

TOY_ENV = str(Path(__file__).resolve().parents[2] / "tests" / "controller" / "controller_toy_env.py") + ":make_toy_env"


def add_arguments(parser) -> None:
    parser.add_argument("--env", default="deploy.envs:make_twin_env",
                        help="env factory 'module:function' or 'file.py:function' for the training run "
                             "(falls back to the toy pushing env, labelled in the output, if not importable)")
    parser.add_argument("--quick", action="store_true", help="train 3 iterations instead of 20")
    parser.add_argument("--workers", type=int, default=2, help="rollout worker processes (default 2)")
    parser.add_argument("--scheduler", default="", help="dask.distributed scheduler address for rollouts")
    parser.add_argument("--no-train", action="store_true", help="skip the training run")
    parser.add_argument("--config", default="",
                        help="time this training config (e.g. deploy/configs/train_w0.toml, output into a "
                             "temporary folder) instead of the paper's 20 x 50 x 250 zero-prior schedule")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")


def _swarms(rng, B, n):
    centres = rng.uniform(-0.35, 0.35, (B, 1, 2))
    spread = rng.uniform(0.02, 0.1, (B, 1, 1))
    return SwarmBatch(centres + spread * rng.standard_normal((B, n, 2)), np.full(B, n))


def _policy(rng, n_support=300, n_samples=2000) -> GPPolicy:
    swarm = _swarms(rng, n_samples, 15)
    light = swarm.points.mean(1) + rng.normal(0, 0.05, (n_samples, 2))
    states = StateBatch(light, swarm)
    pooled = swarm.flat()[rng.choice(n_samples * 15, 500, replace=False)]
    sig = np.median(np.abs(pooled[:, None] - pooled[None]).reshape(-1, 2), axis=0)
    bw = Bandwidths(light=np.median(np.abs(light[:500, None] - light[None, :500]).reshape(-1, 2), axis=0),
                    robots=sig, action=[0.01, 0.01])
    actions = rng.normal(0, 1.0, (n_samples, 2))
    idx = rng.choice(n_samples, n_support, replace=False)
    k_xz = state_kernel(states, states.take(idx), bw)
    gp = fit_weighted_sparse_gp(k_xz, k_xz[idx], actions, rng.random(n_samples))
    return GPPolicy(states.take(idx), gp, bw, KernelSpec(), 0.015, 0.015,
                    {"w": 0.0, "part": "square", "n_robots": 15})


def _decide_ms(policy: GPPolicy, rng, sizes=(15, 100, 1000), reps=200) -> dict:
    out = {}
    for n in sizes:
        light = rng.normal(0, 0.1, 2)
        robots = light + rng.normal(0, 0.08, (n, 2))
        policy.act(light, robots)  # build the support embedding outside the timing
        times = []
        for _ in range(reps):
            t = time.perf_counter()
            policy.act(light, robots)
            times.append(time.perf_counter() - t)
        out[str(n)] = round(float(np.median(times)) * 1e3, 4)
    return out


def _mmd_errors(policy: GPPolicy, rng) -> dict:
    sigma = policy.bandwidths.robots
    support = policy.support.swarm
    emb = SupportEmbedding(support, sigma)
    queries = _swarms(rng, 20, 1000)
    exact = mmd2_gram(queries, support, sigma)
    fast = np.stack([emb.mmd2(queries.points[i]) for i in range(len(queries))])
    big_a, big_b = _swarms(rng, 10, 1000), _swarms(rng, 10, 1000)
    exact_big = mmd2_gram(big_a, big_b, sigma)
    grid_big = mmd2_gram_fast(big_a, big_b, sigma, method="grid")
    rff_big = RFFEmbedding(sigma, 1024, seed=1).gram(big_a, big_b)
    rel = lambda a, b: float(np.linalg.norm(a - b) / np.linalg.norm(b))  # noqa: E731
    return {"mmd_rel_err_1000": rel(fast, exact),
            "mmd_rel_err_1000_pairs_grid": rel(grid_big, exact_big),
            "mmd_rel_err_1000_pairs_rff1024": rel(rff_big, exact_big),
            "mmd_method": "grid (cloud-in-cell, spacing 0.25 sigma, bandwidth-corrected)"}


def _rollout_profile(policy: GPPolicy, env_target: str, seed: int, batch: int = 5, steps: int = 100) -> dict:
    """Per-step cost inside a rollout worker: the batched decision and one env step.

    ``env_target`` may make a single env (``batch`` of them are stepped one
    after the other) or a batched ``gymnasium.vector`` env (one with
    ``num_envs = batch``, stepped on arrays), as training handles either."""
    factory = EnvFactory(env_target, task_kwargs(EnvFactory(env_target).resolve(), w=0.0, part="square",
                                                 n_robots=15))
    probe = factory.make()
    batched = isinstance(getattr(probe, "num_envs", None), int)
    if batched:
        if probe.num_envs != batch:
            probe.close()
            probe = replace(factory, kwargs={**factory.kwargs, "num_envs": batch}).make()
        env = probe
        light, robots = observation_arrays(env.reset(seed=[seed + i for i in range(batch)])[0])
    else:
        envs = [probe] + [factory.make() for _ in range(batch - 1)]
        obs = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    rngs = [np.random.default_rng([seed, i]) for i in range(batch)]
    t_dec = t_env = 0.0
    for _ in range(steps):
        t = time.perf_counter()
        if batched:
            states = StateBatch(light, SwarmBatch(robots, np.full(batch, robots.shape[1])))
        else:
            states = StateBatch.from_observations(obs)
        acts = policy.act_batch(states, rngs)
        t_dec += time.perf_counter() - t
        t = time.perf_counter()
        if batched:
            light, robots = observation_arrays(env.step(acts)[0])
        else:
            obs = [e.step(a)[0] for e, a in zip(envs, acts)]
        t_env += time.perf_counter() - t
    for e in [env] if batched else envs:
        e.close()
    return {"decision_ms_per_step_batch5": round(t_dec / steps * 1e3, 3),
            "env_ms_per_episode_step": round(t_env / (steps * batch) * 1e3, 3),
            "decision_share": round(t_dec / (t_dec + t_env), 3),
            "env_batched": batched}


def run(args) -> dict:
    rng = np.random.default_rng(args.seed)
    print("building a 300-support policy", file=sys.stderr)
    policy = _policy(rng)
    result = {"decide_ms": _decide_ms(policy, rng)}
    result.update(_mmd_errors(policy, rng))
    env = args.env
    label = env
    try:
        _load_target(env)
    except (ValueError, Exception) as e:  # noqa: BLE001 - any import failure means: use the toy env
        label = f"toy pushing env ({TOY_ENV.split(':')[0]}); {env} unavailable: {str(e).splitlines()[0]}"
        env = TOY_ENV
    result["rollout_profile"] = _rollout_profile(policy, env, args.seed)
    if args.no_train:
        return result
    if args.config:
        from controller.train_config import load_train_config

        cfg = load_train_config(args.config)
        iterations = 3 if args.quick else cfg.run.iterations
        cfg = cfg.replace(run={"iterations": iterations, "workers": args.workers, "scheduler": args.scheduler})
        result["train_config"] = args.config
    else:
        iterations = 3 if args.quick else 20
        cfg = TrainConfig().replace(run={"iterations": iterations, "episodes": 50, "steps": 250,
                                         "workers": args.workers, "seed": args.seed, "scheduler": args.scheduler})
    factory = env_factory_for(cfg.replace(env={"factory": env}) if env != cfg.env.factory else cfg)
    t = time.perf_counter()
    res = train(cfg, factory, progress=True)
    result.update({"train_s": round(time.perf_counter() - t, 2), "train_iterations": iterations, "env": label,
                   "train_reward_per_step": [round(h.mean_reward, 4) for h in res.history],
                   "train_rollout_s": round(sum(h.rollout_s for h in res.history), 2),
                   "train_learn_s": round(sum(h.learn_s for h in res.history), 2)})
    return result
