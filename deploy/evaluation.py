"""Evaluations of learned movement policies in the twin (the paper's figures and a
push task against the hand-coded baseline).

- :func:`value_grid` / :func:`plot_values` -- Fig. 2: the learned value around
  the part, the light on a grid, the swarm gathered in the light as in the
  initial-state heuristic.
- :func:`swarm_size_eval` / :func:`plot_swarm_size` -- Fig. 3: a policy learned
  with one swarm size run with others, mean action, average reward per step.
- :func:`push_eval` -- push the part by a distance along +x from the same start
  states with a policy and with :class:`controller.baseline.BaselineController`.
"""
from __future__ import annotations

import csv
import io
import math
import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arena.errors import ConfigError
from controller.kernels import StateBatch
from controller.embedding import pad_swarms
from controller.policy import GPPolicy, load_policy
from controller.rollout import EnvFactory, EpisodeSpec, RolloutRunner

__all__ = ["value_grid", "plot_values", "swarm_size_eval", "plot_swarm_size", "write_rows_csv",
           "PushTask", "push_episode", "push_eval", "summarise_push", "load_policies"]

FIG3_SIZES = (5, 10, 15, 25, 50, 75, 100, 150, 200)


def load_policies(paths) -> list[tuple[str, GPPolicy]]:
    return [(str(p), load_policy(p)) for p in paths]


def _twin_env(policy: GPPolicy, robots: int, model: str = "direct", seed: int = 0):
    from deploy.envs import make_twin_env

    return make_twin_env(robots=robots, shape=policy.metadata.get("part", "square"), model=model,
                         w=float(policy.w or 0.0), seed=seed)


# ------------------------------------------------------------------ Fig. 2
def value_grid(policy: GPPolicy, *, extent: float = 0.4, resolution: int = 41, n_robots: int | None = None,
               kind: str = "v", seed: int = 0) -> dict:
    """Value with the light at each node of a square grid around the part.

    The part sits at the origin at 0 rad; at each light position the robots are
    gathered round the light as in the "light_circle" initial state. ``kind``:
    "v" the REPS state value, "q" the LSTD critic at the policy's mean action.
    Nodes where the light is over the part are NaN (no swarm can stand there).
    """
    if policy.value is None:
        raise ConfigError(str(policy.metadata.get("config_file") or "policy"), "value_theta_v",
                          "this policy file stores no value function; retrain it with `kbarena train`")
    if kind not in ("v", "q"):
        raise ValueError(f"kind must be 'v' or 'q', got {kind!r}")
    n = int(n_robots or policy.metadata.get("n_robots", 15))
    env = _twin_env(policy, n, seed=seed)
    env.reset(seed=seed, options={"init": "light_circle"})
    twin = env.twin
    xs = np.linspace(-extent, extent, resolution)
    lights, swarms, keep = [], [], []
    from arena.geometry import points_in_polygon, se2_apply
    from arena.shapes import outline_on_table, part_pieces

    poly = [se2_apply(np.zeros(3), piece) for piece in part_pieces(env.part)]
    outline = outline_on_table(env.part, np.zeros(3))
    rr = env.cfg.robots.radius
    for y in xs:
        for x in xs:
            light = np.array([x, y])
            over = any(points_in_polygon(light[None], pc)[0] for pc in poly)
            keep.append(not over)
            if over:
                continue
            lights.append(light)
            swarms.append(twin.free_spots(n, light, 0.0, noise=2.0 * rr))
    states = StateBatch(np.array(lights), pad_swarms(swarms))
    if kind == "v":
        vals = policy.value.v(states)
    else:
        vals = policy.value.q(states, policy.act_batch(states))
    grid = np.full(resolution * resolution, np.nan)
    grid[np.array(keep)] = vals
    return {"x": xs, "y": xs, "value": grid.reshape(resolution, resolution), "w": policy.w,
            "kind": kind, "n_robots": n, "part_outline": [np.asarray(outline).tolist()]}


def plot_values(grids: list[dict], out_png: Path, titles: list[str] | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    fig, axes = plt.subplots(1, len(grids), figsize=(4.2 * len(grids), 4.0), dpi=110, squeeze=False)
    for i, (ax, g) in enumerate(zip(axes[0], grids)):
        v = g["value"]
        im = ax.pcolormesh(g["x"], g["y"], v, shading="auto", cmap="viridis")
        for outline in g["part_outline"]:
            ax.add_patch(Polygon(outline, closed=True, fc="0.85", ec="k", lw=1.0))
        # The wanted motion: +x translation for w = 0, a counter-clockwise turn for w = 1.
        w = float(g["w"] or 0.0)
        if w < 1.0:
            ax.annotate("", xy=(0.12 * (1 - w) + 0.02, 0.0), xytext=(0.0, 0.0),
                        arrowprops=dict(arrowstyle="->", color="w", lw=1.5))
        if w > 0.0:
            ax.annotate("", xy=(-0.03, 0.04), xytext=(0.03, -0.04),
                        arrowprops=dict(arrowstyle="->", color="w", lw=1.5, connectionstyle="arc3,rad=0.9"))
        ax.set_aspect("equal")
        ax.set_xlabel("light x relative to part (m)")
        if i == 0:
            ax.set_ylabel("light y relative to part (m)")
        label = "V (REPS)" if g["kind"] == "v" else "Q(s, mean a) (LSTD)"
        ax.set_title(titles[i] if titles else f"w = {g['w']:g}  ({label})")
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    fig.savefig(out_png)
    plt.close(fig)
    return out_png


# ------------------------------------------------------------------ Fig. 3
def swarm_size_eval(policy: GPPolicy, sizes=FIG3_SIZES, *, episodes: int = 100, steps: int = 50,
                    seed: int = 0, workers: int = 2, init: str = "mixed", light_radius: float = 0.165,
                    model: str = "direct", progress: bool = True, scheduler=None,
                    sample: bool = False) -> list[dict]:
    """Average reward per step of ``policy`` (mean action; ``sample``: with its
    exploration noise, seeded per episode) for each swarm size.

    Episode ``k`` starts from the same seed at every size, so sizes differ by the
    swarm only. The spread is over episodes (each its own seed)."""
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2**31 - 1, size=episodes)
    ring = rng.random(episodes) < 0.5
    specs = [EpisodeSpec(k, int(seeds[k]), {"init": ("ring" if ring[k] else "light_circle") if init == "mixed"
                                            else init, "light_radius": float(light_radius)})
             for k in range(episodes)]
    shape = policy.metadata.get("part", "square")
    rows = []
    base = EnvFactory("deploy.envs:make_twin_env", {"robots": 15, "shape": shape, "w": float(policy.w or 0.0),
                                                    "model": model, "episode_steps": steps})
    with RolloutRunner(base, workers=workers, scheduler=scheduler, progress=progress,
                       episodes_per_chunk=max(1, min(10, episodes // (2 * max(1, workers))))) as runner:
        for n in sizes:
            factory = EnvFactory(base.target, {**base.kwargs, "robots": int(n)})
            tr = runner.run(policy, specs, steps, desc=f"{n} robots", mean_action=not sample,
                            factory=factory)
            per_ep = np.array([tr.rewards[tr.episode == k].mean() for k in range(episodes)])
            row = {"robots": int(n), "episodes": episodes, "steps": steps,
                   "mean_reward_per_step": float(per_ep.mean()), "std": float(per_ep.std(ddof=1)) if episodes > 1 else 0.0,
                   "sem": float(per_ep.std(ddof=1) / math.sqrt(episodes)) if episodes > 1 else 0.0,
                   "q25": float(np.percentile(per_ep, 25)), "median": float(np.median(per_ep)),
                   "q75": float(np.percentile(per_ep, 75))}
            rows.append(row)
            if progress:
                print(f"{n:4d} robots: reward/step {row['mean_reward_per_step']:.4f} +- {row['sem']:.4f} (sem)",
                      file=sys.stderr)
    return rows


def plot_swarm_size(rows: list[dict], out_png: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [r["robots"] for r in rows]
    m = np.array([r["mean_reward_per_step"] for r in rows])
    sem = np.array([r["sem"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=110)
    ax.fill_between(n, [r["q25"] for r in rows], [r["q75"] for r in rows], color="tab:blue", alpha=0.15,
                    label="25-75 % of episodes")
    ax.errorbar(n, m, yerr=2 * sem, fmt="o-", color="tab:blue", capsize=3, label="mean +- 2 s.e.")
    ax.axvline(15, color="0.5", ls=":", lw=1)
    ax.set_xlabel("number of Kilobots")
    ax.set_ylabel("average reward per step")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png)
    plt.close(fig)
    return out_png


def write_rows_csv(path: Path, rows: list[dict]) -> Path:
    """Write ``rows`` (dicts with the same keys) as a CSV in one step: a run
    killed while writing leaves the previous file, never half of one."""
    from arena.atomic import atomic_write
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    return atomic_write(path, buf.getvalue())


# ------------------------------------------------------------------ push task
@dataclass(frozen=True)
class PushTask:
    distance: float = 0.3          # metres along +x
    tolerance: float = 0.03        # success radius around the goal position
    time_limit: float = 600.0      # seconds of twin time
    robots: int = 15
    init: str = "light_circle"
    light_radius: float = 0.2
    # Goal heading and its tolerance (degrees); the default accepts any heading.
    theta_deg: float = 0.0
    angle_tolerance_deg: float = 180.0
    shape: str = "square"


def push_episode(controller: str, policy_paths: tuple[str, ...], model: str, seed: int, task: PushTask,
                 sample: bool = False) -> dict:
    """One push from the start state of ``seed``; ``controller`` "policy" or "baseline".

    The policy takes its mean action unless ``sample`` (then its Gaussian
    exploration, seeded by ``seed``).

    Both controllers act once per ``sim.action_period`` and move the light by at
    most ``light.max_step`` per action, so they face the same limits."""
    from arena.geometry import at_goal, wrap_angle
    from controller.baseline import Goal
    from controller.movement import PolicyController, load_movement_policies
    from deploy.demo import baseline_for, twin_light, twin_plant
    from deploy.loop import Loop, TruthPerception
    from deploy.envs import make_twin_env
    from dataclasses import replace

    env = make_twin_env(robots=task.robots, shape=task.shape, model=model, w=0.0, seed=seed)
    env.reset(seed=seed, options={"init": task.init, "light_radius": task.light_radius})
    twin, cfg = env.twin, env.cfg
    goal_xy = np.array([task.distance, 0.0])
    goal_th, ang_tol = math.radians(task.theta_deg), min(math.pi, math.radians(task.angle_tolerance_deg))

    if controller == "policy":
        ctrl = PolicyController(load_movement_policies(policy_paths), env.part.id, goal_xy, goal_th,
                                position_tolerance=task.tolerance, angle_tolerance=ang_tol,
                                decision_period=cfg.sim.action_period,
                                rng=np.random.default_rng([seed, 11]) if sample else None)
    elif controller == "baseline":
        cfg_b = replace(cfg, goal=replace(cfg.goal, part=env.part.id, x=task.distance, y=0.0, theta=goal_th,
                                          position_tolerance=task.tolerance, angle_tolerance=ang_tol))
        base = baseline_for(cfg_b)
        base.goal = Goal(env.part.id, task.distance, 0.0, goal_th, task.tolerance, ang_tol)
        ctrl = base
    else:
        raise ValueError(f"controller must be 'policy' or 'baseline', got {controller!r}")
    steps = int(round(task.time_limit / cfg.sim.action_period))
    start = twin.part_poses()[0]
    d0 = float(np.linalg.norm(goal_xy - start[:2]))
    # The light goes through SafeLight as on the table; with the twin's "step"
    # motion each command is one jump of at most light.max_step.
    light = twin_light(cfg, twin)
    loop = Loop(TruthPerception(twin), ctrl, light, plant=twin_plant(cfg, twin, light),
                clock=lambda: twin.time, strict=True)
    goal = (goal_xy[0], goal_xy[1], goal_th)
    result = loop.run(until=lambda tick: at_goal(tick.truth.part(env.part.id).pose, goal, task.tolerance, ang_tol),
                      max_steps=steps)
    success_t = twin.time if result.reason == "until" else None
    end = twin.part_poses()[0]
    t = success_t if success_t is not None else twin.time
    d1 = float(np.linalg.norm(goal_xy - end[:2]))
    return {"controller": controller + ("_sampled" if sample and controller == "policy" else ""), "model": model, "seed": int(seed), "success": success_t is not None,
            "time_s": round(float(t), 2), "progress_m": round(d0 - d1, 5),
            "distance_per_min_m": round((d0 - d1) / max(t, 1e-9) * 60.0, 5),
            "dx_m": round(float(end[0] - start[0]), 5), "dy_m": round(float(end[1] - start[1]), 5),
            "dtheta_deg": round(math.degrees(float(wrap_angle(end[2] - start[2]))), 3),
            "final_error_m": round(d1, 5)}


def push_eval(policy_paths, *, baseline: bool, seeds: int, models=("direct", "phototaxis"),
              task: PushTask = PushTask(), workers: int = 2, first_seed: int = 0, progress: bool = True,
              sample: bool = False) -> list[dict]:
    """Episodes for each model x controller x seed; with ``sample`` the sampling
    policy runs too, next to the mean-action one."""
    from tqdm import tqdm

    arms = [("policy", False)] + ([("policy", True)] if sample else []) + ([("baseline", False)] if baseline else [])
    jobs = [(c, tuple(str(p) for p in policy_paths), m, first_seed + s, task, smp)
            for m in models for c, smp in arms for s in range(seeds)]
    rows = []
    bar = tqdm(total=len(jobs), desc="push episodes", unit="ep", file=sys.stderr, disable=not progress)
    try:
        if workers <= 1:
            for j in jobs:
                rows.append(push_episode(*j))
                bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver")) as pool:
                for fut in as_completed([pool.submit(push_episode, *j) for j in jobs]):
                    rows.append(fut.result())
                    bar.update(1)
    finally:
        bar.close()
    rows.sort(key=lambda r: (r["model"], r["controller"], r["seed"]))
    return rows


def summarise_push(rows: list[dict]) -> dict:
    out = {}
    for key in sorted({(r["model"], r["controller"]) for r in rows}):
        sel = [r for r in rows if (r["model"], r["controller"]) == key]
        dpm = np.array([r["distance_per_min_m"] for r in sel])
        succ = np.array([r["success"] for r in sel])
        t_succ = [r["time_s"] for r in sel if r["success"]]
        out.setdefault(key[0], {})[key[1]] = {
            "episodes": len(sel), "success_rate": round(float(succ.mean()), 3),
            "distance_per_min_m_mean": round(float(dpm.mean()), 4),
            "distance_per_min_m_sem": round(float(dpm.std(ddof=1) / math.sqrt(len(dpm))) if len(dpm) > 1 else 0.0, 4),
            "median_time_to_goal_s": round(float(np.median(t_succ)), 1) if t_succ else None,
            "mean_abs_dtheta_deg": round(float(np.mean([abs(r["dtheta_deg"]) for r in sel])), 2)}
    return out
