"""Push-env throughput for ``kbarena bench twin``: environment steps per
second of the single env and of the batched env at K sub-environments, and
the fixed cost of a physics step on an empty arena."""
from __future__ import annotations

import time

import numpy as np

from arena.config import config_from_dict
from deploy.envs import make_twin_env, make_twin_vector_env
from sim.world import Twin

ROBOTS = 15


def _actions(rng, shape):
    return rng.uniform(-0.015, 0.015, shape)


def env_steps_per_s(k: int | None, steps: int, robots: int = ROBOTS, seed: int = 0) -> dict:
    """Environment steps (one action each, summed over sub-environments)
    per wall and per CPU second over ``steps`` steps of every episode, after
    5 untimed ones; ``k`` None is the single env. Default arena config,
    the direct model, mixed starts, random actions."""
    rng = np.random.default_rng(seed)
    if k is None:
        env = make_twin_env(robots=robots, shape="square", model="direct")
        env.reset(seed=seed)
        shape, n = (2,), 1
    else:
        env = make_twin_vector_env(num_envs=k, robots=robots, shape="square", model="direct")
        env.reset(seed=seed)
        shape, n = (k, 2), k
    for _ in range(5):
        env.step(_actions(rng, shape))
    acts = _actions(rng, (steps,) + shape)
    w0, c0 = time.perf_counter(), time.process_time()
    for a in acts:
        env.step(a)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return {"steps_per_s": round(steps * n / wall, 1), "cpu_steps_per_s": round(steps * n / max(cpu, 1e-9), 1)}


def empty_step_us(steps: int = 20000) -> dict:
    """Wall and CPU microseconds per physics step of an arena with no
    robots and no parts (walls and the light only): the fixed cost of a step,
    and the part of it inside the pymunk solver call."""
    from pymunk._chipmunk import lib

    twin = Twin(config_from_dict({"robots": {"count": 0}, "parts": [], "light": {"motion": "target"}}))
    twin.set_light_target(0.3, 0.2)
    twin.step(100)
    w0, c0 = time.perf_counter(), time.process_time()
    twin.step(steps)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    ptr = twin._space._space
    s0 = time.perf_counter()
    for _ in range(steps):
        lib.cpSpaceStep(ptr, twin.dt)
    solver = time.perf_counter() - s0
    return {"fixed_step_us": round(wall / steps * 1e6, 2), "fixed_step_cpu_us": round(cpu / steps * 1e6, 2),
            "fixed_solver_us": round(solver / steps * 1e6, 2)}
