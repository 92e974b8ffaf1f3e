"""``num_envs`` push episodes in one process, one space: the batched
counterpart of :class:`sim.env.KilobotPushEnv`, following gymnasium.vector.

Every sub-environment is the single env's episode: the same action,
observation, reward, truncation and start states (reset options ``init`` and
``light_radius``, each a value for all or a sequence of ``num_envs``). A
sub-environment reset with seed ``s`` starts exactly where ``KilobotPushEnv``
reset with ``s`` starts (the start is drawn by a single env and loaded into
the arena) and, the arenas being independent, goes on bit for bit as the
single env would under the same actions: always with the direct model, and
with the phototaxis model when ``noise_streams="episode"`` (each episode's
sensor noise from its own twin's generator, as in the single env; the
default ``"batch"`` draws every robot's noise from one generator for the
batch, which gives other, equally likely episodes). The arenas
step together in a :class:`sim.batch.TwinBatch`.

Autoreset follows gymnasium's default ``NEXT_STEP`` mode: the step after a
sub-environment's episode ended returns its first observation of a new
episode (reward 0, not terminated or truncated) and ignores its action.
``reset(options={"reset_mask": mask})`` resets only the marked ones.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from arena.config import ArenaConfig
from arena.geometry import wrap_angle

from .batch import NOISE_STREAMS, TwinBatch
from .env import INITS, KilobotPushEnv
from .reward import push_rewards

_RESET_KEYS = ("init", "light_radius")


class KilobotPushVectorEnv(VectorEnv):
    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, cfg: ArenaConfig | None = None, *, w: float = 0.0,
                 episode_steps: int = 250, init: str = "mixed", light_radius: float = 0.165,
                 seed: int | None = None, noise_streams: str = "batch"):
        if noise_streams not in NOISE_STREAMS:
            raise ValueError(f"noise_streams must be one of {', '.join(NOISE_STREAMS)}; got {noise_streams!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        self.num_envs = int(num_envs)
        # the single env that draws every start (and checks the arguments)
        self._starter = KilobotPushEnv(cfg, w=w, episode_steps=episode_steps, init=init,
                                       light_radius=light_radius)
        self.cfg, self.part = self._starter.cfg, self._starter.part
        self.w, self.episode_steps = self._starter.w, self._starter.episode_steps
        self.init, self.light_radius = init, float(light_radius)
        self.single_observation_space = self._starter.observation_space
        self.single_action_space = self._starter.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.batch = TwinBatch(self.cfg, self.num_envs, seed=self.cfg.sim.seed if seed is None else int(seed),
                               noise=noise_streams)
        self._t = np.zeros(self.num_envs, dtype=np.int64)
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._rng = np.random.default_rng(seed)
        if seed is not None:
            self.reset(seed=seed)

    # ------------------------------------------------------------------
    def _obs(self) -> dict:
        """The observation, from one fresh read; keeps the part poses for
        the next step's reward."""
        robots, parts = self.batch.poses()
        p = self._part = parts[:, 0, :]
        return {"light": self.batch.light.xy - p[:, :2], "robots": robots - p[:, None, :2]}

    def _per_env(self, options: dict) -> list[dict]:
        out = [{} for _ in range(self.num_envs)]
        for key in _RESET_KEYS:
            if key not in options:
                continue
            v = options[key]
            if isinstance(v, (str, float, int)) or np.ndim(v) == 0:
                v = [v] * self.num_envs
            if len(v) != self.num_envs:
                raise ValueError(f"reset option {key!r} needs one value or {self.num_envs}, got {len(v)}")
            for o, x in zip(out, v):
                o[key] = x
        return out

    def _start(self, j: int, seed, options: dict) -> str:
        _, info = self._starter.reset(seed=None if seed is None else int(seed), options=options)
        # the arena takes the freshly reset twin; the starter rebuilds the old one next time
        self._starter.twin = self.batch.swap(j, self._starter.twin)
        self._t[j] = 0
        self._ended[j] = False
        return info["init"]

    def reset(self, *, seed=None, options: dict | None = None):
        """Start new episodes. ``seed``: None, an int (sub-environment ``j``
        gets ``seed + j``) or a sequence of ``num_envs`` ints or Nones.
        ``options``: ``init`` and ``light_radius`` (one value or one per
        sub-environment), ``reset_mask`` (bool per sub-environment)."""
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        unknown = sorted(set(options) - set(_RESET_KEYS))
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; known: init, light_radius, reset_mask")
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask must have shape ({self.num_envs},), got {mask.shape}")
        if seed is None:
            seeds = [None] * self.num_envs
        elif np.ndim(seed) == 0:
            seeds = [int(seed) + j for j in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"need {self.num_envs} seeds, got {len(seeds)}")
        per = self._per_env(options)
        for o in per:
            if "init" in o and o["init"] not in INITS:
                raise ValueError(f"init must be one of {', '.join(INITS)}; got {o['init']!r}")
        inits = np.full(self.num_envs, "", dtype=object)
        for j in np.flatnonzero(mask):
            inits[j] = self._start(j, seeds[j], per[j])
        obs = self._obs()
        return obs, {"part_pose": self._part.copy(), "_part_pose": mask.copy(), "init": inits,
                     "_init": mask.copy()}

    def step(self, actions):
        a = np.asarray(actions, dtype=float)
        if a.shape != (self.num_envs, 2) or not np.all(np.isfinite(a)):
            raise ValueError(f"actions must be finite, shape ({self.num_envs}, 2) (dx, dy in metres), "
                             f"got shape {a.shape}")
        batch = self.batch
        restart = self._ended.copy()
        before = self._part
        moved = batch.light.move(a)
        batch.advance(self.cfg.sim.action_period)
        robots, parts = batch.poses()
        after = parts[:, 0, :]
        dth = np.asarray(wrap_angle(after[:, 2] - before[:, 2])).reshape(-1)
        delta = np.column_stack([after[:, :2] - before[:, :2], dth])
        reward = push_rewards(delta, self.w)
        self._t += 1
        truncated = self._t >= self.episode_steps
        terminated = np.zeros(self.num_envs, dtype=bool)
        for j in np.flatnonzero(restart):
            self._start(j, None, {})
        reward[restart] = 0.0
        truncated[restart] = False
        delta[restart] = 0.0
        moved[restart] = 0.0
        self._ended = terminated | truncated
        done = ~restart
        if restart.any():
            obs = self._obs()
        else:
            self._part = after
            obs = {"light": batch.light.xy - after[:, :2], "robots": robots - after[:, None, :2]}
        info = {"part_pose": self._part.copy(), "_part_pose": np.ones(self.num_envs, dtype=bool),
                "part_delta": delta, "_part_delta": done, "light_step": moved, "_light_step": done,
                "time": batch.time(), "_time": np.ones(self.num_envs, dtype=bool)}
        return obs, reward, terminated, truncated, info
