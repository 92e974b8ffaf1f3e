"""A gymnasium env in which the light pushes one part: the paper's learning
set-up on the twin.

Action: light displacement (dx, dy) in metres, its norm capped at
``light.max_step``; one action lasts ``sim.action_period`` seconds.
Observation: {"light": (2,), "robots": (N, 2)}, positions minus the part's
position, in world axes. Reward: :func:`sim.reward.push_reward` for ratio w.
Episodes are truncated after ``episode_steps`` actions; the part starts at the
origin at 0 deg.

Initial states (``reset(options={"init": ...})``), the paper's heuristic:
    "light_circle"  light on a circle of radius ``light_radius`` around the
                    part, robots clustered around the light with noise;
    "ring"          light on the part centre, robots on a 0.18 m ring;
    "mixed"         either, 50/50 (default).
"""
from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from arena.config import ArenaConfig, PartConfig, config_from_dict
from arena.geometry import wrap_angle

from .reward import push_reward
from .world import Twin

INITS = ("mixed", "light_circle", "ring")
RING_RADIUS = 0.18


def single_part_config(cfg: ArenaConfig) -> tuple[ArenaConfig, PartConfig]:
    """The config with only the part to push (goal.part if present, else the
    first, else a default square), placed at the origin at 0 deg."""
    if cfg.parts:
        part = next((p for p in cfg.parts if p.id == cfg.goal.part), cfg.parts[0])
    else:
        part = config_from_dict({"parts": [{"shape": "square"}]}).parts[0]
    part = replace(part, x=0.0, y=0.0, theta=0.0)
    return replace(cfg, parts=(part,), goal=replace(cfg.goal, part=part.id)), part


class KilobotPushEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, cfg: ArenaConfig | None = None, *, w: float = 0.0, episode_steps: int = 250,
                 init: str = "mixed", light_radius: float = 0.165, seed: int | None = None):
        cfg = ArenaConfig() if cfg is None else cfg
        if not 0.0 <= w <= 1.0:
            raise ValueError(f"w must be within [0, 1], got {w}")
        if init not in INITS:
            raise ValueError(f"init must be one of {', '.join(INITS)}; got {init!r}")
        if episode_steps < 1:
            raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
        self.cfg, self.part = single_part_config(cfg)
        self.w = float(w)
        self.episode_steps = int(episode_steps)
        self.init = init
        self.light_radius = float(light_radius)
        self.twin = Twin(self.cfg, seed=self.cfg.sim.seed if seed is None else seed)
        n = self.cfg.robots.count
        reach = math.hypot(self.cfg.table.width, self.cfg.table.height)
        self.observation_space = spaces.Dict({
            "light": spaces.Box(-reach, reach, shape=(2,), dtype=np.float64),
            "robots": spaces.Box(-reach, reach, shape=(n, 2), dtype=np.float64),
        })
        step = self.cfg.light.max_step
        self.action_space = spaces.Box(-step, step, shape=(2,), dtype=np.float64)
        self._t = 0
        if seed is not None:
            self.reset(seed=seed)

    # ------------------------------------------------------------------
    def _obs(self, poses=None) -> dict:
        robots, parts = self.twin.poses() if poses is None else poses
        p = parts[0]
        return {
            "light": self.twin.light.xy - p[:2],
            "robots": robots - p[:2],
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        init = options.pop("init", self.init)
        radius = float(options.pop("light_radius", self.light_radius))
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; known: init, light_radius")
        if init not in INITS:
            raise ValueError(f"init must be one of {', '.join(INITS)}; got {init!r}")
        if init == "mixed":
            init = "ring" if self.np_random.random() < 0.5 else "light_circle"
        twin = self.twin
        twin.reset(seed=int(self.np_random.integers(2**31 - 1)))
        twin.place_part(self.part.id, 0.0, 0.0, 0.0)
        n, rr = twin.n_robots, self.cfg.robots.radius
        if init == "ring":
            twin.place_light(0.0, 0.0)
            xy = twin.free_spots(n, (0.0, 0.0), rr, ring=RING_RADIUS)
        else:
            a = self.np_random.uniform(-math.pi, math.pi)
            twin.place_light(radius * math.cos(a), radius * math.sin(a))
            xy = twin.free_spots(n, twin.light.xy, 0.0, noise=2.0 * rr)
        twin.place_robots(xy)
        self._t = 0
        return self._obs(), {"part_pose": twin.part_poses()[0], "init": init}

    def step(self, action):
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 2 finite numbers (dx, dy) in metres, got {action!r}")
        twin = self.twin
        before = twin.poses()[1][0]
        moved = twin.move_light(a[0], a[1])
        twin.advance(self.cfg.sim.action_period)
        poses = twin.poses()
        after = poses[1][0]
        delta = np.array([after[0] - before[0], after[1] - before[1], wrap_angle(after[2] - before[2])])
        reward = push_reward(delta[0], delta[1], delta[2], self.w)
        self._t += 1
        truncated = self._t >= self.episode_steps
        info = {"part_pose": after, "part_delta": delta, "light_step": moved, "time": twin.time}
        return self._obs(poses), float(reward), False, truncated, info
