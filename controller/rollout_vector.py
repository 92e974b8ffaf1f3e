"""Episodes of a chunk collected from one batched env (``gymnasium.vector``
conventions: ``num_envs``, ``reset(seed=[...], options=...)`` and ``step``
on arrays with a row per sub-environment), instead of one env per episode.

The batched env gets one sub-environment per episode of the chunk, reset
with the episode's seed and options (``{"init": [...], "light_radius":
[...]}``, a value per sub-environment), and the policy decides for every
running episode in one call, exactly as the one-env-per-episode path does:
with a batched env whose sub-environments follow the single env bit for bit,
the episodes come out the same.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from controller.embedding import SwarmBatch
from controller.kernels import StateBatch
from controller.policy import clip_norm
from controller.rollout import observation_arrays


def run_vector_chunk(factory, env, policy, specs, n_steps: int, mean_action: bool, env_pool) -> list[dict]:
    """``specs`` episodes, ``n_steps`` steps at most each, from the batched
    env ``env`` made by ``factory`` (remade with ``num_envs = len(specs)``
    when it holds another number; ``env_pool(factory, 1)`` caches it).
    Returns one dict of arrays per episode, as ``controller.rollout`` does.

    The episodes are kept in arrays with a row per sub-environment, written a
    step at a time for every running episode at once: a step costs the same
    few numpy calls however many episodes the chunk holds."""
    k = len(specs)
    if env.num_envs != k:
        factory = replace(factory, kwargs={**factory.kwargs, "num_envs": k})
        env = env_pool(factory, 1)[0]
    keys = sorted({key for s in specs for key in s.options})
    options = {key: [s.options.get(key) for s in specs] for key in keys}
    obs, info = env.reset(seed=[s.seed for s in specs], options=options)
    # A policy learned in the part's own frame sees the state turned by the
    # part's heading, and its actions are turned back (as controller.rollout does).
    part_frame = policy.metadata.get("frame") == "part"
    heading = _headings(info, k) if part_frame else np.zeros(k)
    rngs = [np.random.default_rng([s.seed, 7]) for s in specs]
    everyone = np.arange(k)
    light0, robots0 = _observed(obs, k, everyone)
    n = robots0.shape[1]
    lights = np.empty((k, n_steps + 1, 2))
    robots = np.empty((k, n_steps + 1, n, 2))
    actions = np.empty((k, n_steps, 2))
    rewards = np.empty((k, n_steps))
    terminal = np.zeros((k, n_steps), dtype=bool)
    if part_frame:
        light0, robots0 = _turn(light0, -heading), _turn(robots0, -heading[:, None])
    lights[:, 0], robots[:, 0] = light0, robots0
    steps = np.zeros(k, dtype=np.int64)
    running = np.ones(k, dtype=bool)
    act = np.zeros((k, 2))
    counts = np.full(k, n)
    for t in range(n_steps):
        idx = np.flatnonzero(running)
        if not idx.size:
            break
        # every running episode has made t steps: its state is row t
        states = StateBatch(lights[idx, t], SwarmBatch(robots[idx, t], counts[:idx.size]))
        # The env gets the capped step; training stores the uncapped sample (see GPPolicy.act_batch).
        acts = policy.act_batch(states, None if mean_action else [rngs[i] for i in idx], clip=False)
        act[:] = 0.0
        moves = clip_norm(acts, policy.max_action)
        act[idx] = _turn(moves, heading[idx]) if part_frame else moves
        obs, rew, term, trunc, info = env.step(act)
        light, robot = _observed(obs, k, idx)
        if part_frame:
            heading = _headings(info, k)
            h = heading[idx]
            light, robot = _turn(light, -h), _turn(robot, -h[:, None])
        lights[idx, t + 1], robots[idx, t + 1] = light, robot
        actions[idx, t] = acts
        rewards[idx, t] = np.asarray(rew, dtype=np.float64)[idx]
        ended = np.asarray(term, dtype=bool)[idx]
        terminal[idx, t] = ended
        steps[idx] += 1
        running[idx] = ~(ended | np.asarray(trunc, dtype=bool)[idx])
    return [{"index": spec.index, "light": lights[i, :steps[i] + 1].copy(),
             "robots": robots[i, :steps[i] + 1].copy(), "actions": actions[i, :steps[i]].copy(),
             "rewards": rewards[i, :steps[i]].copy(), "terminal": terminal[i, :steps[i]].copy()}
            for i, spec in enumerate(specs)]


def _observed(obs, k: int, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Light (len idx, 2) and robots (len idx, N, 2) of sub-environments
    ``idx`` from a batched observation, checked as
    ``controller.rollout.parse_observation`` checks a single one."""
    light, robots = observation_arrays(obs)
    if light.shape != (k, 2):
        raise ValueError(f"batched observation 'light' must have shape ({k}, 2), got {light.shape}")
    if robots.ndim != 3 or robots.shape[0] != k or robots.shape[2] != 2 or robots.shape[1] == 0:
        raise ValueError(f"batched observation 'robots' must have shape ({k}, N, 2) with N >= 1, "
                         f"got {robots.shape}")
    light, robots = light[idx], robots[idx]
    if not (np.isfinite(light).all() and np.isfinite(robots).all()):
        raise ValueError("observation holds NaN or infinite positions")
    return light, robots


def _headings(info, k: int) -> np.ndarray:
    pose = info.get("part_pose") if isinstance(info, dict) else None
    pose = None if pose is None else np.asarray(pose, dtype=np.float64)
    if pose is None or pose.shape != (k, 3):
        raise ValueError("a policy in the part frame needs the batched env to report info['part_pose'] "
                         f"with shape ({k}, 3)")
    return pose[:, 2].copy()


def _turn(v, angle) -> np.ndarray:
    """Row vectors ``v`` (..., 2) turned counter-clockwise by ``angle`` rad
    (a number, or an array that broadcasts against ``v[..., 0]``)."""
    c, s = np.cos(angle), np.sin(angle)
    v = np.asarray(v, dtype=np.float64)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)
