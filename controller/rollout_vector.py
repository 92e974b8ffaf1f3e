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

from controller.kernels import StateBatch
from controller.policy import clip_norm


def run_vector_chunk(factory, env, policy, specs, n_steps: int, mean_action: bool, env_pool) -> list[dict]:
    """``specs`` episodes, ``n_steps`` steps at most each, from the batched
    env ``env`` made by ``factory`` (remade with ``num_envs = len(specs)``
    when it holds another number; ``env_pool(factory, 1)`` caches it).
    Returns one dict of arrays per episode, as ``controller.rollout`` does."""
    from controller.rollout import parse_observation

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
    lights, robots = [[None] for _ in specs], [[None] for _ in specs]
    actions, rewards, terminal = [[] for _ in specs], [[] for _ in specs], [[] for _ in specs]
    for i in range(k):
        l, r = parse_observation({"light": obs["light"][i], "robots": obs["robots"][i]})
        lights[i][0], robots[i][0] = _turn(l, -heading[i]), _turn(r, -heading[i])
    active = list(range(k))
    act = np.zeros((k, 2))
    for _ in range(n_steps):
        if not active:
            break
        states = StateBatch.from_observations([{"light": lights[i][-1], "robots": robots[i][-1]} for i in active])
        # The env gets the capped step; training stores the uncapped sample (see GPPolicy.act_batch).
        acts = policy.act_batch(states, None if mean_action else [rngs[i] for i in active], clip=False)
        act[:] = 0.0
        for i, move in zip(active, clip_norm(acts, policy.max_action)):
            act[i] = _turn(move, heading[i])
        obs, rew, term, trunc, info = env.step(act)
        if part_frame:
            heading = _headings(info, k)
        still = []
        for i, a in zip(active, acts):
            l, r = parse_observation({"light": obs["light"][i], "robots": obs["robots"][i]})
            l, r = _turn(l, -heading[i]), _turn(r, -heading[i])
            lights[i].append(l); robots[i].append(r); actions[i].append(a)
            rewards[i].append(float(rew[i])); terminal[i].append(bool(term[i]))
            if not (term[i] or trunc[i]):
                still.append(i)
        active = still
    return [{"index": spec.index, "light": np.array(lights[i]), "robots": np.array(robots[i]),
             "actions": np.array(actions[i]).reshape(-1, 2), "rewards": np.array(rewards[i]),
             "terminal": np.array(terminal[i], dtype=bool)} for i, spec in enumerate(specs)]


def _headings(info, k: int) -> np.ndarray:
    pose = info.get("part_pose") if isinstance(info, dict) else None
    pose = None if pose is None else np.asarray(pose, dtype=np.float64)
    if pose is None or pose.shape != (k, 3):
        raise ValueError("a policy in the part frame needs the batched env to report info['part_pose'] "
                         f"with shape ({k}, 3)")
    return pose[:, 2].copy()


def _turn(v, angle: float) -> np.ndarray:
    """Row vectors ``v`` (..., 2) turned counter-clockwise by ``angle`` rad."""
    c, s = np.cos(angle), np.sin(angle)
    v = np.asarray(v, dtype=np.float64)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)
