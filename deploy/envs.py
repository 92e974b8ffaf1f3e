"""Environments handed to the controller's training: the twin's push env
and its batched form (many episodes in one process), built from an arena
config with a few keyword overrides, and registered with gymnasium as
``kbarena/KilobotPush-v0`` (``gymnasium.make`` gives the single env,
``gymnasium.make_vec`` the batched one). Training configs name either by
factory (``deploy.envs:make_twin_env``, ``deploy.envs:make_twin_vector_env``)
or by id (``deploy.envs:make_env`` with ``id`` and ``num_envs``)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gymnasium as gym

from arena.config import PART_SHAPES, ROBOT_MODELS, ArenaConfig, config_from_dict, load_config
from arena.errors import ConfigError
from sim.env import KilobotPushEnv
from sim.vector_env import NOISE_STREAMS, KilobotPushVectorEnv

ENV_ID = "kbarena/KilobotPush-v0"


def push_config(cfg: ArenaConfig | str | Path | None = None, *, robots: int | None = None,
                shape: str | None = None, model: str | None = None) -> ArenaConfig:
    """The arena config of a push env: ``cfg`` (an ArenaConfig, a path to an
    arena TOML file, or None for the defaults) with ``robots`` (count),
    ``shape`` (the part to push) and ``model`` (locomotion) overridden."""
    if cfg is None:
        cfg = ArenaConfig()
    elif isinstance(cfg, (str, Path)):
        cfg = load_config(cfg)
    elif not isinstance(cfg, ArenaConfig):
        raise ConfigError(None, None, f"cfg must be an ArenaConfig or a path, got {type(cfg).__name__}")
    if robots is not None:
        if isinstance(robots, bool) or not isinstance(robots, int) or robots < 0:
            raise ConfigError(cfg.file, "robots.count", f"must be a whole number >= 0, got {robots!r}")
        cfg = replace(cfg, robots=replace(cfg.robots, count=robots))
    if model is not None:
        if model not in ROBOT_MODELS:
            raise ConfigError(cfg.file, "robots.model", f"must be one of {', '.join(ROBOT_MODELS)}; got {model!r}")
        cfg = replace(cfg, robots=replace(cfg.robots, model=model))
    if shape is not None:
        if shape not in PART_SHAPES:
            raise ConfigError(cfg.file, "parts.shape", f"must be one of {', '.join(PART_SHAPES)}; got {shape!r}")
        part = config_from_dict({"parts": [{"shape": shape}]}).parts[0]
        cfg = replace(cfg, parts=(part,), goal=replace(cfg.goal, part=part.id))
    return cfg


def _check_w(cfg: ArenaConfig, w) -> None:
    if not 0.0 <= w <= 1.0:
        raise ConfigError(cfg.file, "w", f"must be within [0, 1], got {w!r}")


def make_twin_env(cfg: ArenaConfig | str | Path | None = None, *, robots: int | None = None,
                  shape: str | None = None, model: str | None = None, w: float = 0.0,
                  seed: int | None = None, **env_kwargs) -> KilobotPushEnv:
    """A :class:`sim.env.KilobotPushEnv`. ``cfg``, ``robots``, ``shape`` and
    ``model`` as :func:`push_config`; ``env_kwargs`` go to the env
    (episode_steps, init, light_radius)."""
    cfg = push_config(cfg, robots=robots, shape=shape, model=model)
    _check_w(cfg, w)
    return KilobotPushEnv(cfg, w=w, seed=seed, **env_kwargs)


def make_twin_vector_env(cfg: ArenaConfig | str | Path | None = None, *, num_envs: int = 8,
                         robots: int | None = None, shape: str | None = None, model: str | None = None,
                         w: float = 0.0, seed: int | None = None, **env_kwargs) -> KilobotPushVectorEnv:
    """A :class:`sim.vector_env.KilobotPushVectorEnv` of ``num_envs``
    episodes stepped together in one process; the other arguments as
    :func:`make_twin_env`, and ``noise_streams`` ("batch" or "episode":
    the phototaxis sensor noise from one generator for all, or each
    episode's own, which makes every episode the single env's)."""
    cfg = push_config(cfg, robots=robots, shape=shape, model=model)
    _check_w(cfg, w)
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ConfigError(cfg.file, "num_envs", f"must be a whole number >= 1, got {num_envs!r}")
    streams = env_kwargs.get("noise_streams", "batch")
    if streams not in NOISE_STREAMS:
        raise ConfigError(cfg.file, "noise_streams", f"must be one of {', '.join(NOISE_STREAMS)}; got {streams!r}")
    return KilobotPushVectorEnv(num_envs, cfg, w=w, seed=seed, **env_kwargs)


def register_envs() -> None:
    """Register ``kbarena/KilobotPush-v0`` with gymnasium (once)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="deploy.envs:make_twin_env",
                     vector_entry_point="deploy.envs:make_twin_vector_env", disable_env_checker=True)


def make_env(id: str = ENV_ID, *, num_envs: int | None = None, w: float = 0.0, part: str | None = None,
             n_robots: int | None = None, **kwargs):
    """The registered env ``id``: ``gymnasium.make_vec`` with ``num_envs``
    (the batched env), else ``gymnasium.make``. The task (``w``, ``part``,
    ``n_robots``) and ``kwargs`` go to the env's factory (for this project's
    id: cfg, model, seed, episode_steps, init, light_radius)."""
    register_envs()
    kwargs["w"] = w
    if part is not None:
        kwargs["shape"] = part
    if n_robots is not None:
        kwargs["robots"] = n_robots
    try:
        if num_envs is not None:
            return gym.make_vec(id, num_envs=num_envs, **kwargs)
        return gym.make(id, **kwargs)
    except gym.error.Error as e:
        raise ConfigError(None, "env.id", str(e)) from None


register_envs()
