"""Short twin runs whose every number is pinned by tests/sim/data/twin_reference.npz:
the twin's trajectories for a seed, as recorded from the step loop before it
was made lean. ``python tests/sim/twin_reference.py`` rewrites the file (only
when the physics is meant to change)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).with_name("data") / "twin_reference.npz"
# (key, robots, model, start): bench scenarios, light circling the part
CASES = (("direct15", 15, "direct", "spread"), ("photo15", 15, "phototaxis", "gathered"),
         ("direct100", 100, "direct", "gathered"), ("photo100", 100, "phototaxis", "spread"))
STEPS = 200           # 20 s at dt 0.1, the light re-aimed once a second
EVERY = 50


def twin_run(n: int, model: str, start: str) -> dict:
    from deploy.bench.twin import bench_config
    from sim.world import Twin
    twin = Twin(bench_config(n, model, 0.1, start, 10), seed=0)
    xy, part, heading = [], [], []
    for k in range(STEPS):
        if k % 10 == 0:
            a = 2 * math.pi * k / 600 + math.pi
            twin.set_light_target(0.25 * math.cos(a), 0.25 * math.sin(a))
        twin.step()
        if (k + 1) % EVERY == 0:
            xy.append(twin.robot_xy())
            part.append(twin.part_poses())
            heading.append(twin.robot_heading())
    return {"xy": np.array(xy), "part": np.array(part), "heading": np.array(heading)}


def env_run(init: str, seed: int, model: str = "direct") -> dict:
    from deploy.envs import make_twin_env
    env = make_twin_env(robots=15, shape="square", model=model, w=0.0)
    obs, _ = env.reset(seed=seed, options={"init": init, "light_radius": 0.2})
    acts = np.random.default_rng(seed).uniform(-0.015, 0.015, (12, 2))
    robots, lights, rewards = [obs["robots"]], [obs["light"]], []
    for a in acts:
        obs, r, _, _, _ = env.step(a)
        robots.append(obs["robots"]); lights.append(obs["light"]); rewards.append(r)
    return {"robots": np.array(robots), "light": np.array(lights), "reward": np.array(rewards)}


ENV_CASES = (("env_ring", "ring", 3, "direct"), ("env_circle", "light_circle", 4, "direct"),
             ("env_photo", "light_circle", 5, "phototaxis"))


def record() -> dict:
    out = {}
    for key, n, model, start in CASES:
        for field, v in twin_run(n, model, start).items():
            out[f"{key}/{field}"] = v
    for key, init, seed, model in ENV_CASES:
        for field, v in env_run(init, seed, model).items():
            out[f"{key}/{field}"] = v
    return out


if __name__ == "__main__":
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(REFERENCE, **record())
    print(f"wrote {REFERENCE}")
