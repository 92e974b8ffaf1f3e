"""Push-env throughput for ``kbarena bench twin``: environment steps per
second of the single env and of the batched env at K sub-environments, and
the fixed cost of a physics step on an empty arena.

Every path runs the very same episodes: ``E`` = the largest K episodes
(seeds ``seed .. seed + E - 1``, mixed starts, the same random actions), the
single env one after another, the batched env K at a time. A sub-environment
follows the single env bit for bit, so the work is identical and the bench
checks it (``same_episodes``): the speed-up is not a different set of
episodes being cheaper to simulate (an episode whose robots push the part
costs the solver twice what one whose robots roam does)."""
from __future__ import annotations

import time

import numpy as np

from arena.config import config_from_dict
from deploy.envs import make_twin_env, make_twin_vector_env
from sim.world import Twin

ROBOTS = 15


def _actions(rng, shape):
    return rng.uniform(-0.015, 0.015, shape)


def _single(seeds, acts, robots: int) -> tuple[float, float, np.ndarray]:
    env = make_twin_env(robots=robots, shape="square", model="direct")
    wall = cpu = 0.0
    finals = []
    for s, ep in zip(seeds, acts):
        env.reset(seed=int(s))
        w0, c0 = time.perf_counter(), time.process_time()
        for a in ep:
            obs, *_ = env.step(a)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        finals.append(obs["robots"])
    return wall, cpu, np.array(finals)


def _batched(k: int, seeds, acts, robots: int) -> tuple[float, float, np.ndarray, list]:
    envs = {}
    wall = cpu = 0.0
    finals = []
    for c in range(0, len(seeds), k):
        m = min(k, len(seeds) - c)             # the last batch may hold fewer
        if m not in envs:
            envs[m] = make_twin_vector_env(num_envs=m, robots=robots, shape="square", model="direct")
        env = envs[m]
        env.reset(seed=[int(s) for s in seeds[c:c + m]])
        chunk = np.ascontiguousarray(acts[c:c + m].transpose(1, 0, 2))
        w0, c0 = time.perf_counter(), time.process_time()
        for a in chunk:
            obs, *_ = env.step(a)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        finals.extend(obs["robots"])
    return wall, cpu, np.array(finals), list(envs.values())


def solver_us(envs, steps: int = 10) -> float:
    """CPU microseconds of one ``cpSpaceStep`` per arena in the arenas of
    ``envs`` as they are now: the floor of a batched physics step."""
    from pymunk._chipmunk import lib

    spaces = [tw._space._space for env in envs for tw in env.batch.twins]
    c0 = time.process_time()
    for _ in range(steps):
        for p in spaces:
            lib.cpSpaceStep(p, 0.1)
    return (time.process_time() - c0) / (steps * len(spaces)) * 1e6


def env_throughput(sizes, steps: int, robots: int = ROBOTS, seed: int = 0, rounds: int = 2) -> dict:
    """Push-env steps per second (wall and CPU) of the single env and of the
    batched env at each K of ``sizes``, over the same ``max(sizes)``
    episodes of ``steps`` steps; each figure the best of ``rounds`` rounds
    (run in alternating order, so a slow spell of a shared machine does
    not hit one path only). Resets are not timed."""
    n_eps = max(sizes)
    seeds = np.arange(seed, seed + n_eps)
    acts = _actions(np.random.default_rng(seed), (n_eps, steps, 2))
    total = n_eps * steps
    runs = ["single"] + [int(k) for k in sizes]
    best = {r: (float("inf"), float("inf")) for r in runs}
    same = True
    reference = None
    last_envs = []
    for rnd in range(rounds):
        # the first round starts with the single env: the reference episodes
        for r in (runs if rnd % 2 == 0 else runs[::-1]):
            if r == "single":
                wall, cpu, finals = _single(seeds, acts, robots)
                if reference is None:
                    reference = finals
            else:
                wall, cpu, finals, envs = _batched(r, seeds, acts, robots)
                if r == max(sizes):
                    last_envs = envs
            same &= bool(np.array_equal(finals, reference))
            best[r] = (min(best[r][0], wall), min(best[r][1], cpu))
    per_s = {str(r): round(total / best[r][0], 1) for r in runs}
    cpu_per_s = {str(r): round(total / max(best[r][1], 1e-9), 1) for r in runs}
    floor = solver_us(last_envs) if last_envs else None
    return {"steps_per_s": per_s, "cpu_steps_per_s": cpu_per_s, "same_episodes": same,
            "solver_us_per_arena_step": None if floor is None else round(floor, 1),
            "episodes": n_eps, "steps_per_episode": steps, "rounds": rounds}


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
    s0, t0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        lib.cpSpaceStep(ptr, twin.dt)
    solver, solver_cpu = time.perf_counter() - s0, time.process_time() - t0
    return {"fixed_step_us": round(wall / steps * 1e6, 2), "fixed_step_cpu_us": round(cpu / steps * 1e6, 2),
            "fixed_solver_us": round(solver / steps * 1e6, 2), "fixed_solver_cpu_us": round(solver_cpu / steps * 1e6, 2)}
