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


def solver_share(sizes, seeds, acts, robots: int) -> dict:
    """The same episodes once more with the pymunk solver calls timed inside
    the compiled step loop (thread CPU, sim.direct_steps.DirectSteps.solver_clock):
    single env and batch of each K in ``sizes``. ``step_us`` is what one
    arena's physics step costs in all (the env's whole step over its
    physics steps), ``solver_us_per_step`` the part inside the solver call,
    ``solver_share`` their ratio. The solver is not shared between arenas,
    so the single env's ``step_us`` over a batch's ``solver_us_per_step``
    bounds what batching can gain (``speedup_bound``)."""
    def timed(env, clock, steps) -> tuple[int, int]:
        """(thread ns, solver ns) of stepping ``env`` through ``steps``."""
        clock.solver_clock = True        # counts from zero
        c0 = time.thread_time_ns()
        for a in steps:
            env.step(a)
        total = time.thread_time_ns() - c0
        clock.solver_clock = False
        return total, clock.solver_ns

    out = {}
    env = make_twin_env(robots=robots, shape="square", model="direct")
    solver = total = 0
    for s, ep in zip(seeds, acts):
        env.reset(seed=int(s))
        t, sv = timed(env, env.twin._direct, ep)
        total, solver = total + t, solver + sv
    out["single"] = _share(total, solver, len(seeds) * len(acts[0]) * 10)
    for k in sorted(set(int(k) for k in sizes)):
        venv = make_twin_vector_env(num_envs=k, robots=robots, shape="square", model="direct")
        solver = total = 0
        for c in range(0, len(seeds) - k + 1, k):
            venv.reset(seed=[int(x) for x in seeds[c:c + k]])
            t, sv = timed(venv, venv.batch._direct, np.ascontiguousarray(acts[c:c + k].transpose(1, 0, 2)))
            total, solver = total + t, solver + sv
        r = out[str(k)] = _share(total, solver, (len(seeds) // k) * k * len(acts[0]) * 10)
        r["speedup_bound"] = round(out["single"]["step_us"] / max(r["solver_us_per_step"], 1e-9), 2)
    return out


#: what solver_parts takes out of the arenas, one variant at a time
SOLVER_PARTS = ("as_built", "one_iteration", "no_drive_joints", "no_contacts", "bodies_only", "spatial_hash")


def solver_parts(k: int = 8, actions: int = 20, steps: int = 20, robots: int = ROBOTS, seed: int = 0,
                 rounds: int = 3) -> dict:
    """Where the solver's time goes: CPU microseconds of one ``cpSpaceStep``
    of one arena (called from Python, the call's own ~0.5 us included) in
    the push env's states, with parts of the scene taken out.

    ``k`` episodes (seeds ``seed ..``) run ``actions`` random actions; each
    variant starts from every arena's snapshot, takes its part out, steps 3
    untimed and ``steps`` timed physics steps per arena, arena after arena;
    each figure is the median of ``rounds`` rounds (the variants
    interleaved). ``as_built``: the twin's space; ``one_iteration``: one
    solver pass instead of ``sim.iterations``; ``no_drive_joints``: the
    robots' pivot joints to their control bodies removed; ``no_contacts``:
    every shape removed (bodies and joints only); ``bodies_only``: shapes
    and joints removed; ``spatial_hash``: pymunk's spatial hash (cell one
    robot diameter) instead of its bounding-box tree. ``arbiters``: mean
    colliding shape pairs per arena in ``as_built``."""
    import pymunk
    from pymunk._chipmunk import lib

    venv = make_twin_vector_env(num_envs=k, robots=robots, shape="square", model="direct")
    venv.reset(seed=list(range(seed, seed + k)))
    rng = np.random.default_rng(seed)
    for _ in range(actions):
        venv.step(_actions(rng, (k, 2)))
    twins = [venv.batch.twin(j) for j in range(k)]
    snaps = [tw.snapshot() for tw in twins]
    cell = 2.0 * venv.cfg.robots.radius * 1000.0

    def take_out(name: str, space) -> None:
        if name == "one_iteration":
            space.iterations = 1
        if name in ("no_contacts", "bodies_only"):
            space.remove(*space.shapes)
        if name == "no_drive_joints":
            space.remove(*[c for c in space.constraints if c.a.body_type == pymunk.Body.KINEMATIC])
        if name == "bodies_only":
            space.remove(*space.constraints)
        if name == "spatial_hash":
            space.use_spatial_hash(cell, 4 * len(space.shapes))

    times = {name: [] for name in SOLVER_PARTS}
    arbiters = 0.0
    for _ in range(rounds):
        for name in SOLVER_PARTS:
            spaces = []
            for tw, snap in zip(twins, snaps):
                tw.restore(snap)
                take_out(name, tw._space)
                for _ in range(3):
                    lib.cpSpaceStep(tw._space._space, tw.dt)
                spaces.append(tw._space)
            if name == "as_built":
                arbiters = float(np.mean([_arbiters(s) for s in spaces]))
            dt = twins[0].dt
            c0 = time.thread_time_ns()
            for s in spaces:
                ptr = s._space
                for _ in range(steps):
                    lib.cpSpaceStep(ptr, dt)
            times[name].append((time.thread_time_ns() - c0) / (steps * k) / 1e3)
    out = {name: round(float(np.median(v)), 1) for name, v in times.items()}
    out["arbiters"] = round(arbiters, 1)
    return out


def _arbiters(space) -> int:
    """Colliding shape pairs in ``space`` (each counted once)."""
    pairs = set()
    for b in space.bodies:
        b.each_arbiter(lambda arb: pairs.add(frozenset(map(id, arb.shapes))))
    return len(pairs)


def _share(total_ns: int, solver_ns: int, physics_steps: int) -> dict:
    return {"step_us": round(total_ns / physics_steps / 1e3, 1),
            "solver_us_per_step": round(solver_ns / physics_steps / 1e3, 1),
            "solver_share": round(solver_ns / max(total_ns, 1), 3)}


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
    for rnd in range(rounds):
        # the first round starts with the single env: the reference episodes
        for r in (runs if rnd % 2 == 0 else runs[::-1]):
            if r == "single":
                wall, cpu, finals = _single(seeds, acts, robots)
                if reference is None:
                    reference = finals
            else:
                wall, cpu, finals, _ = _batched(r, seeds, acts, robots)
            same &= bool(np.array_equal(finals, reference))
            best[r] = (min(best[r][0], wall), min(best[r][1], cpu))
    per_s = {str(r): round(total / best[r][0], 1) for r in runs}
    cpu_per_s = {str(r): round(total / max(best[r][1], 1e-9), 1) for r in runs}
    return {"steps_per_s": per_s, "cpu_steps_per_s": cpu_per_s, "same_episodes": same,
            "solver": solver_share(sizes, seeds, acts, robots),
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
