"""AC-REPS training cost in CPU seconds per iteration, rollouts and learning apart, and exact-MMD throughput.

Prints ``{"mmd_exact_ns_per_pair": {...}, "iterations": [...], "cpu_s_per_iteration": ..,
"paper_run_cpu_s": .., ...}``. Training runs in this process (workers = 1) so
that process CPU time counts all of it: the figures stay meaningful on a
shared machine, where wall-clock time is mostly other people's jobs. Each
iteration reports its CPU seconds, the part spent collecting episodes
(``rollout_cpu_s``: the twin and the policy's decisions) and the rest
(``learn_cpu_s``: bandwidths, swarm distances, LSTD, REPS, the sparse GP).
``paper_run_cpu_s`` extrapolates the paper's 20 iterations from the measured
ones: the first (prior policy, no support states) plus 19 times the mean of
the later ones (``null`` with a single iteration).

``mmd_exact_ns_per_pair``: the exact squared-MMD Gram matrix of 15-robot
swarms (``controller.embedding.mmd2_gram``) in CPU nanoseconds per robot
pair, at the sizes training meets: a decision (25 states against 300 support
states) and a learning block (``--mmd-states`` states against 300).
"""
from __future__ import annotations

import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

from controller.acreps import env_factory_for, train
from controller.embedding import SwarmBatch, mmd2_gram
from controller.rollout import RolloutRunner
from controller.train_config import TrainConfig


def add_arguments(parser) -> None:
    parser.add_argument("--iterations", type=int, default=3, help="AC-REPS iterations to time (default %(default)s)")
    parser.add_argument("--episodes", type=int, default=50, help="episodes an iteration (default %(default)s)")
    parser.add_argument("--steps", type=int, default=250, help="steps an episode (default %(default)s)")
    parser.add_argument("--robots", type=int, default=15, help="robots (default %(default)s)")
    parser.add_argument("--env", default="deploy.envs:make_twin_vector_env",
                        help="env factory (default %(default)s; deploy.envs:make_twin_env is one env an episode)")
    parser.add_argument("--episodes-per-chunk", type=int, default=25,
                        help="episodes stepped in lockstep, one batched decision for all (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default %(default)s)")
    parser.add_argument("--mmd-states", type=int, default=1000,
                        help="states of the learning-sized MMD block, against 300 (default %(default)s)")
    parser.add_argument("--no-train", action="store_true", help="only the MMD throughput")


def _cpu(f, reps: int = 3) -> float:
    best = float("inf")
    for _ in range(reps):
        t = time.process_time()
        f()
        best = min(best, time.process_time() - t)
    return best


def _mmd_ns(n_states: int, rng) -> dict:
    def swarms(B):
        centres = rng.uniform(-0.3, 0.3, (B, 1, 2))
        return SwarmBatch(centres + 0.05 * rng.standard_normal((B, 15, 2)), np.full(B, 15))

    sigma = np.array([0.12, 0.12])
    support = swarms(300)
    out = {}
    for name, B, reps in (("decision_25x300", 25, 20), (f"learn_{n_states}x300", n_states, 1)):
        q = swarms(B)
        t = _cpu(lambda: [mmd2_gram(q, support, sigma) for _ in range(reps)])
        out[name] = round(t / (reps * B * 300 * 15 * 15) * 1e9, 3)
    return out


class _TimedRunner(RolloutRunner):
    """An in-process runner that adds up the CPU time of its rollouts."""

    cpu = 0.0

    def run(self, *a, **kw):
        t = time.process_time()
        try:
            return super().run(*a, **kw)
        finally:
            self.cpu += time.process_time() - t


def run(args) -> dict:
    rng = np.random.default_rng(args.seed)
    with threadpool_limits(limits=1, user_api="blas"):
        result = {"mmd_exact_ns_per_pair": _mmd_ns(args.mmd_states, rng)}
    if args.no_train:
        return result
    cfg = TrainConfig().replace(
        run={"iterations": args.iterations, "episodes": args.episodes, "steps": args.steps, "workers": 1,
             "seed": args.seed, "episodes_per_chunk": args.episodes_per_chunk},
        env={"factory": args.env, "kwargs": {"model": "direct"}}, task={"n_robots": args.robots})
    runner = _TimedRunner(env_factory_for(cfg), workers=1, progress=False,
                          episodes_per_chunk=args.episodes_per_chunk)
    rows = []
    mark = {"cpu": time.process_time(), "rollout": 0.0}

    def done(stats, policy):
        now = time.process_time()
        cpu, roll = now - mark["cpu"], runner.cpu - mark["rollout"]
        rows.append({"iteration": stats.iteration, "cpu_s": round(cpu, 2), "rollout_cpu_s": round(roll, 2),
                     "learn_cpu_s": round(cpu - roll, 2), "reward_per_step": round(stats.mean_reward, 6)})
        print(f"iteration {stats.iteration}: {cpu:.1f} s CPU (rollouts {roll:.1f} s)", file=sys.stderr)
        mark.update(cpu=now, rollout=runner.cpu)

    t0, w0 = time.process_time(), time.perf_counter()
    try:
        train(cfg, runner=runner, progress=False, callback=done)
    finally:
        runner.close()
    later = [r["cpu_s"] for r in rows[1:]]
    result.update({
        "env": args.env, "episodes_per_chunk": args.episodes_per_chunk, "robots": args.robots,
        "episodes": args.episodes, "steps": args.steps, "iterations": rows,
        "cpu_s": round(time.process_time() - t0, 2), "wall_s": round(time.perf_counter() - w0, 2),
        "cpu_s_per_iteration": round(float(np.mean(later)), 2) if later else None,
        "paper_run_cpu_s": round(rows[0]["cpu_s"] + 19 * float(np.mean(later)), 1) if later else None,
    })
    return result
