"""A small pure-numpy pushing simulation that follows the controller's env contract.

Point Kilobots drive straight at a point light (at most 1 cm/s); a square part
on the ground is pushed quasi-statically where robots overlap it: each overlap
is resolved partly by moving the robot out and partly by moving (and turning)
the part.  One action = 10 steps of 0.1 s.  The reward is the paper's for ``w``.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from controller.reward import paper_reward


class ToyPushEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, n_robots: int = 15, w: float = 0.0, part: str = "square", half_size: float = 0.075,
                 max_steps: int = 250, robot_radius: float = 0.0165, push_share: float = 0.35):
        self.n = n_robots
        self.w = w
        self.part = part
        self.half = half_size
        self.max_steps = max_steps
        self.rr = robot_radius
        self.share = push_share
        self.observation_space = gym.spaces.Dict({
            "light": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
            "robots": gym.spaces.Box(-np.inf, np.inf, (n_robots, 2), np.float64),
        })
        self.action_space = gym.spaces.Box(-0.015, 0.015, (2,), np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        rng = self.np_random
        opts = options or {}
        self.pose = np.zeros(3)
        if opts.get("init") == "ring":
            self.light = np.zeros(2)
            ang = rng.uniform(0, 2 * np.pi, self.n)
            self.robots = 0.18 * np.c_[np.cos(ang), np.sin(ang)] + rng.normal(0, 0.005, (self.n, 2))
        else:
            r = float(opts.get("light_radius", 0.2))
            a = rng.uniform(0, 2 * np.pi)
            self.light = r * np.array([np.cos(a), np.sin(a)])
            self.robots = self.light + rng.normal(0, 0.03, (self.n, 2))
        self._resolve()
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        c = self.pose[:2]
        return {"light": self.light - c, "robots": self.robots - c}

    def _resolve(self):
        c, th = self.pose[:2], self.pose[2]
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        p = (self.robots - c) @ R  # part frame
        q = np.abs(p) - self.half
        outside = np.linalg.norm(np.maximum(q, 0), axis=1)
        sdf = outside + np.minimum(q.max(1), 0)
        depth = self.rr - sdf
        hit = depth > 0
        if not hit.any():
            return
        n_out = np.where(outside[:, None] > 1e-12, np.maximum(q, 0) / np.maximum(outside, 1e-12)[:, None],
                         np.where((q[:, 0] > q[:, 1])[:, None], [1.0, 0.0], [0.0, 1.0]))
        n_out = n_out * np.where(p >= 0, 1.0, -1.0)
        n_world = n_out @ R.T
        d = depth[hit, None] * n_world[hit]
        self.robots[hit] += (1 - self.share) * d
        push = -self.share * d
        arm = self.robots[hit] - c
        self.pose[:2] += push.sum(0) / max(1, hit.sum()) ** 0.5
        torque = arm[:, 0] * push[:, 1] - arm[:, 1] * push[:, 0]
        self.pose[2] += torque.sum() / (self.half ** 2) * 0.5

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(2)
        norm = np.linalg.norm(a)
        if norm > 0.015:
            a = a * 0.015 / norm
        self.light = self.light + a
        before = self.pose.copy()
        for _ in range(10):
            v = self.light - self.robots
            dist = np.linalg.norm(v, axis=1, keepdims=True)
            self.robots += v * np.minimum(1.0, 0.01 * 0.1 / np.maximum(dist, 1e-12))
            self._resolve()
        dx, dy = self.pose[:2] - before[:2]
        dth = self.pose[2] - before[2]
        reward = float(paper_reward(dx, dy, dth, self.w))
        self.t += 1
        return self._obs(), reward, False, self.t >= self.max_steps, {"part_pose": self.pose.copy()}


def make_toy_env(**kwargs) -> ToyPushEnv:
    return ToyPushEnv(**kwargs)
