"""Collecting episodes from any gymnasium env with a policy, in parallel.

The env contract: ``reset(seed=, options=) -> (obs, info)`` and ``step(action) ->
(obs, reward, terminated, truncated, info)`` with ``obs = {"light": (2,),
"robots": (N, 2)}`` relative to the part (world axes) and ``action`` a light
displacement (2,) in metres.  Each episode is reset with ``options={"init":
"ring" | "light_circle", "light_radius": r}`` (the initial-state heuristic);
envs that do not know these options ignore them.

Envs are built inside the worker from an :class:`EnvFactory` (a "module:function"
or "path/to/file.py:function" string, or a picklable callable, plus keyword
arguments).  Each worker steps its episodes in lockstep so a single batched
policy evaluation serves all of them.  Episode seeds fix env resets and
exploration noise, so results do not depend on how episodes are spread over
workers.
"""
from __future__ import annotations

import importlib
import importlib.util
import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from threadpoolctl import threadpool_limits

from controller.embedding import SwarmBatch
from controller.kernels import StateBatch
from controller.policy import GPPolicy, clip_norm

__all__ = ["EnvFactory", "EpisodeSpec", "Transitions", "parse_observation", "run_chunk",
           "RolloutRunner", "episode_specs"]


def _load_target(target: str) -> Callable:
    if ":" not in target:
        raise ValueError(f"env factory {target!r} must look like 'module:function' or 'file.py:function'")
    mod_name, func_name = target.rsplit(":", 1)
    if mod_name.endswith(".py"):
        path = Path(mod_name)
        if not path.is_file():
            raise ValueError(f"env factory {target!r}: no such file {path}")
        name = f"_kbarena_env_{path.stem}"
        module = sys.modules.get(name)
        if module is None:
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            spec.loader.exec_module(module)
    else:
        try:
            module = importlib.import_module(mod_name)
        except ImportError as e:
            raise ValueError(f"env factory {target!r}: cannot import {mod_name}: {e}") from None
    fn = getattr(module, func_name, None)
    if not callable(fn):
        raise ValueError(f"env factory {target!r}: {mod_name} has no function {func_name}")
    return fn


@dataclass(frozen=True)
class EnvFactory:
    target: Any  # "module:function" | "file.py:function" | picklable callable
    kwargs: dict = field(default_factory=dict)

    def resolve(self) -> Callable:
        return _load_target(self.target) if isinstance(self.target, str) else self.target

    def make(self):
        return self.resolve()(**self.kwargs)

    def key(self) -> str:
        return repr((self.target if isinstance(self.target, str) else id(self.target),
                     sorted(self.kwargs.items())))


@dataclass(frozen=True)
class EpisodeSpec:
    index: int
    seed: int
    options: dict


def episode_specs(seed_seq: np.random.SeedSequence, n: int, *, ring_probability: float,
                  light_radius: float, first_index: int = 0) -> list[EpisodeSpec]:
    rng = np.random.default_rng(seed_seq)
    seeds = rng.integers(0, 2**31 - 1, size=n)
    ring = rng.random(n) < ring_probability
    return [EpisodeSpec(first_index + i, int(seeds[i]),
                        {"init": "ring" if ring[i] else "light_circle", "light_radius": float(light_radius)})
            for i in range(n)]


def observation_arrays(obs) -> tuple[np.ndarray, np.ndarray]:
    """The 'light' and 'robots' arrays (float64) of an env observation, of
    any shape; a ValueError naming what is missing."""
    if not isinstance(obs, dict):
        raise ValueError(f"observation must be a dict with 'light' and 'robots', got {type(obs).__name__}")
    for key in ("light", "robots"):
        if key not in obs:
            raise ValueError(f"observation has no key {key!r}")
    return np.asarray(obs["light"], dtype=np.float64), np.asarray(obs["robots"], dtype=np.float64)


def parse_observation(obs) -> tuple[np.ndarray, np.ndarray]:
    """Validate an env observation; returns light (2,), robots (N, 2)."""
    light, robots = observation_arrays(obs)
    if light.shape != (2,):
        raise ValueError(f"observation 'light' must have shape (2,), got {light.shape}")
    if robots.ndim != 2 or robots.shape[1] != 2 or len(robots) == 0:
        raise ValueError(f"observation 'robots' must have shape (N, 2) with N >= 1, got {robots.shape}")
    if not (np.all(np.isfinite(light)) and np.all(np.isfinite(robots))):
        raise ValueError("observation holds NaN or infinite positions")
    return light, robots


@dataclass
class Transitions:
    """Flat transitions (s, a, r, s', terminal) with the episode each came from."""

    states: StateBatch
    actions: np.ndarray
    rewards: np.ndarray
    next_states: StateBatch
    terminal: np.ndarray
    episode: np.ndarray

    def __len__(self) -> int:
        return len(self.rewards)

    def take(self, idx) -> "Transitions":
        idx = np.asarray(idx)
        return Transitions(self.states.take(idx), self.actions[idx], self.rewards[idx],
                           self.next_states.take(idx), self.terminal[idx], self.episode[idx])

    @staticmethod
    def concat(parts) -> "Transitions":
        parts = [p for p in parts if len(p)]
        return Transitions(StateBatch.concat([p.states for p in parts]),
                           np.concatenate([p.actions for p in parts]),
                           np.concatenate([p.rewards for p in parts]),
                           StateBatch.concat([p.next_states for p in parts]),
                           np.concatenate([p.terminal for p in parts]),
                           np.concatenate([p.episode for p in parts]))

    @staticmethod
    def from_episode(ep: dict) -> "Transitions":
        light, robots = ep["light"], ep["robots"]  # (T+1, 2), (T+1, N, 2)
        T = len(ep["actions"])
        n = robots.shape[1]
        counts = np.full(T, n)
        return Transitions(StateBatch(light[:-1], SwarmBatch(robots[:-1], counts)), ep["actions"],
                           ep["rewards"], StateBatch(light[1:], SwarmBatch(robots[1:], counts)),
                           ep["terminal"], np.full(T, ep["index"]))


_ENV_CACHE: dict = {}


def _env_pool(factory: EnvFactory, n: int) -> list:
    envs = _ENV_CACHE.setdefault(factory.key(), [])
    while len(envs) < n:
        envs.append(factory.make())
    return envs[:n]


def run_chunk(factory: EnvFactory, policy_payload, specs, n_steps: int, mean_action: bool = False) -> list[dict]:
    with threadpool_limits(limits=1, user_api="blas"):  # one worker per core already
        return _run_chunk(factory, policy_payload, specs, n_steps, mean_action)


def _run_chunk(factory: EnvFactory, policy_payload, specs, n_steps: int, mean_action: bool = False) -> list[dict]:
    """Run ``specs`` episodes in lockstep; one dict of arrays per episode.

    ``policy_payload`` is ``GPPolicy.to_arrays()`` (plain arrays and a dict) so
    that nothing but numbers crosses the process boundary.  ``mean_action``
    takes the policy mean (evaluation) instead of sampling (exploration).
    """
    policy = GPPolicy.from_arrays(*policy_payload, source="policy payload")
    first = _env_pool(factory, 1)[0]
    if isinstance(getattr(first, "num_envs", None), int):     # a batched (gymnasium.vector) env
        from controller.rollout_vector import run_vector_chunk
        return run_vector_chunk(factory, first, policy, specs, n_steps, mean_action, _env_pool)
    envs = _env_pool(factory, len(specs))
    rngs = [np.random.default_rng([s.seed, 7]) for s in specs]
    # A policy learned in the part's own frame sees the state turned by the
    # part's heading, and its actions are turned back (the env reports the pose).
    part_frame = policy.metadata.get("frame") == "part"
    heading = np.zeros(len(specs))
    lights, robots, actions, rewards, terminal = [], [], [], [], []
    for k, (env, spec) in enumerate(zip(envs, specs)):
        obs, info = env.reset(seed=spec.seed, options=dict(spec.options))
        l, r = parse_observation(obs)
        if part_frame:
            heading[k] = _heading(info)
            l, r = _turn(l, -heading[k]), _turn(r, -heading[k])
        lights.append([l]); robots.append([r]); actions.append([]); rewards.append([]); terminal.append([])
    active = list(range(len(specs)))
    for _ in range(n_steps):
        if not active:
            break
        states = StateBatch.from_observations(
            [{"light": lights[i][-1], "robots": robots[i][-1]} for i in active])
        # The env gets the capped step; training stores the uncapped sample (see GPPolicy.act_batch).
        acts = policy.act_batch(states, None if mean_action else [rngs[i] for i in active], clip=False)
        moves = clip_norm(acts, policy.max_action)
        still = []
        for i, a, move in zip(active, acts, moves):
            obs, rew, term, trunc, info = envs[i].step(_turn(move, heading[i]) if part_frame else move)
            l, r = parse_observation(obs)
            if part_frame:
                heading[i] = _heading(info)
                l, r = _turn(l, -heading[i]), _turn(r, -heading[i])
            lights[i].append(l); robots[i].append(r); actions[i].append(a)
            rewards[i].append(float(rew)); terminal[i].append(bool(term))
            if not (term or trunc):
                still.append(i)
        active = still
    out = []
    for i, spec in enumerate(specs):
        out.append({"index": spec.index, "light": np.array(lights[i]), "robots": np.array(robots[i]),
                    "actions": np.array(actions[i]).reshape(-1, 2), "rewards": np.array(rewards[i]),
                    "terminal": np.array(terminal[i], dtype=bool)})
    return out


def _heading(info) -> float:
    pose = info.get("part_pose") if isinstance(info, dict) else None
    if pose is None or len(pose) < 3:
        raise ValueError("a policy in the part frame needs the env to report info['part_pose'] (x, y, theta)")
    return float(pose[2])


def _turn(v, angle: float) -> np.ndarray:
    """Row vectors ``v`` (..., 2) turned counter-clockwise by ``angle`` rad."""
    c, s = np.cos(angle), np.sin(angle)
    v = np.asarray(v, dtype=np.float64)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


class RolloutRunner:
    """Runs episode chunks in-process, in worker processes, or on dask.distributed.

    ``workers <= 1`` and no scheduler: in this process.  ``scheduler`` is a dask
    scheduler address ("tcp://host:8786") or a ``distributed.Client``.
    """

    def __init__(self, factory: EnvFactory, *, workers: int = 1, scheduler=None, progress: bool = True,
                 episodes_per_chunk: int = 5):
        self.factory = factory
        self.workers = workers
        self.progress = progress
        self.episodes_per_chunk = max(1, episodes_per_chunk)
        self._pool = None
        self._client = None
        self._own_client = False
        if scheduler is not None:
            from distributed import Client  # optional dependency, only for --scheduler
            if isinstance(scheduler, str):
                self._client = Client(scheduler)
                self._own_client = True
            else:
                self._client = scheduler
        elif workers > 1:
            self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver"))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._client is not None and self._own_client:
            self._client.close()
        self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def run(self, policy: GPPolicy, specs: list[EpisodeSpec], n_steps: int, desc: str = "episodes", *,
            mean_action: bool = False, factory: EnvFactory | None = None) -> Transitions:
        """Episodes of ``specs``, in index order; ``factory`` overrides the runner's env."""
        from tqdm import tqdm

        factory = factory or self.factory
        payload = policy.to_arrays(include_value=False)
        # The same chunks everywhere: a batched decision over a different set of
        # episodes rounds differently, and episodes would then depend on workers.
        size = self.episodes_per_chunk
        chunks = [specs[i:i + size] for i in range(0, len(specs), size)]
        episodes = []
        bar = tqdm(total=len(specs), desc=desc, unit="ep", file=sys.stderr, disable=not self.progress,
                   leave=False)
        try:
            if self._client is not None:
                from distributed import as_completed as dask_completed
                futures = self._client.map(run_chunk, [factory] * len(chunks), [payload] * len(chunks),
                                           chunks, [n_steps] * len(chunks), [mean_action] * len(chunks),
                                           pure=False)
                for fut in dask_completed(futures):
                    eps = fut.result()
                    episodes.extend(eps)
                    bar.update(len(eps))
            elif self._pool is not None:
                futures = [self._pool.submit(run_chunk, factory, payload, c, n_steps, mean_action) for c in chunks]
                for fut in as_completed(futures):
                    eps = fut.result()
                    episodes.extend(eps)
                    bar.update(len(eps))
            else:
                for c in chunks:
                    eps = run_chunk(factory, payload, c, n_steps, mean_action)
                    episodes.extend(eps)
                    bar.update(len(eps))
        finally:
            bar.close()
        episodes.sort(key=lambda e: e["index"])
        return Transitions.concat([Transitions.from_episode(e) for e in episodes])
