"""Environments handed to the controller's training: the twin's push env,
built from an arena config with a few keyword overrides."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from arena.config import PART_SHAPES, ROBOT_MODELS, ArenaConfig, config_from_dict, load_config
from arena.errors import ConfigError
from sim.env import KilobotPushEnv


def make_twin_env(cfg: ArenaConfig | str | Path | None = None, *, robots: int | None = None,
                  shape: str | None = None, model: str | None = None, w: float = 0.0,
                  seed: int | None = None, **env_kwargs) -> KilobotPushEnv:
    """A :class:`sim.env.KilobotPushEnv`. ``cfg`` is an ArenaConfig, a path to
    an arena TOML file, or None for the defaults; ``robots`` (count),
    ``shape`` (the part to push) and ``model`` (locomotion) override it;
    ``env_kwargs`` go to the env (episode_steps, init, light_radius)."""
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
    if not 0.0 <= w <= 1.0:
        raise ConfigError(cfg.file, "w", f"must be within [0, 1], got {w!r}")
    return KilobotPushEnv(cfg, w=w, seed=seed, **env_kwargs)
