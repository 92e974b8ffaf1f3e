"""The AC-REPS training config (TOML).  Defaults are the paper's.

```toml
[run]     iterations = 20, episodes = 50, steps = 250, seed = 0, workers = 2,
          scheduler = "" (dask address), episodes_per_chunk = 5, output = "policy.npz"
[env]     factory = "deploy.envs:make_twin_env"   # called as factory(w=, part=, n_robots=, **kwargs)
[env.kwargs]  ...                                 # passed through to the factory
[task]    w = 0.0, part = "square", n_robots = 15, frame = "world" | "part"
[init]    ring_probability = 0.5, light_radius_start = 0.165, light_radius_end = 0.31
[acreps]  gamma = 0.975, n_features = 300, next_actions = 5, lstd_ridge = 1e-6,
          lstd_projection_ridge = 1e-8, epsilon = 0.5, kl_tolerance = 0.05, max_samples = 5000
[gp]      n_support = 300, prior_variance = 0.1, noise_variance = 0.05,
          action_scale = 0.015, max_action = 0.015, prior_mean = "zero" | "push", prior_gain = 1.0,
          prior_turn_fraction = 0.625, prior_route_ccw = false, prior_centre_gain = 2.0,
          prior_lead = 0.05
[kernel]  swarm_weight = 0.5, other_weight = 0.5, bandwidth_factor = 1.0,
          robot_bandwidth_points = 500, mmd_method = "auto", grid_spacing = 0.25
```
Unknown keys are rejected, so a typo is an error, not a silent default.
"""
from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from arena.config import PART_SHAPES, Section
from arena.errors import ConfigError

__all__ = ["RunConfig", "EnvConfig", "TaskConfig", "InitConfig", "ACREPSConfig", "GPConfig",
           "KernelConfig", "TrainConfig", "load_train_config", "train_config_from_dict"]


@dataclass(frozen=True)
class RunConfig:
    iterations: int = 20
    episodes: int = 50
    steps: int = 250
    seed: int = 0
    workers: int = 2
    scheduler: str = ""
    episodes_per_chunk: int = 5
    output: str = "policy.npz"


@dataclass(frozen=True)
class EnvConfig:
    factory: str = "deploy.envs:make_twin_env"
    kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class TaskConfig:
    w: float = 0.0
    part: str = "square"
    n_robots: int = 15
    # "world": the state in world axes about the part (the paper); "part": turned
    # into the part's own frame (for turning in place, w = 1).
    frame: str = "world"


@dataclass(frozen=True)
class InitConfig:
    ring_probability: float = 0.5
    light_radius_start: float = 0.165
    light_radius_end: float = 0.31


@dataclass(frozen=True)
class ACREPSConfig:
    gamma: float = 0.975
    n_features: int = 300
    next_actions: int = 5
    lstd_ridge: float = 1e-6
    lstd_projection_ridge: float = 1e-8
    epsilon: float = 0.5
    kl_tolerance: float = 0.05
    max_samples: int = 5000


@dataclass(frozen=True)
class GPConfig:
    n_support: int = 300
    prior_variance: float = 0.1
    noise_variance: float = 0.05
    action_scale: float = 0.015
    max_action: float = 0.015
    # "zero": the paper's GP (zero-motion prior mean); "push": the GP learns a
    # residual on the hand-made push field of controller.prior.PushPrior.
    prior_mean: str = "zero"
    prior_gain: float = 1.0
    # Sideways offset of the field's push line at w = 1, as a fraction of the
    # part radius (PushPrior.turn_fraction): further off-centre turns faster,
    # but a spread swarm spills round the corner and turns the part back.
    prior_turn_fraction: float = 0.625
    # The field walks the swarm round the part counter-clockwise only
    # (PushPrior.route_ccw), not on the side it is already on.
    prior_route_ccw: bool = False
    # While pushing, how hard the field draws the swarm to the middle of the
    # face (PushPrior.centre_gain, per metre of the swarm's sideways offset).
    prior_centre_gain: float = 2.0
    # How far ahead of the swarm the field's light leads it round the part (m,
    # PushPrior.lead): a phototaxis Kilobot near the middle of the spot reads
    # too flat a gradient against its sensor noise and wanders.
    prior_lead: float = 0.05


@dataclass(frozen=True)
class KernelConfig:
    swarm_weight: float = 0.5
    other_weight: float = 0.5
    bandwidth_factor: float = 1.0
    robot_bandwidth_points: int = 500
    mmd_method: str = "auto"
    grid_spacing: float = 0.25


@dataclass(frozen=True)
class TrainConfig:
    run: RunConfig = field(default_factory=RunConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    init: InitConfig = field(default_factory=InitConfig)
    acreps: ACREPSConfig = field(default_factory=ACREPSConfig)
    gp: GPConfig = field(default_factory=GPConfig)
    kernel: KernelConfig = field(default_factory=KernelConfig)
    file: str | None = None

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("file")
        return d

    def replace(self, **sections) -> "TrainConfig":
        """Copy with some fields of some sections changed: ``replace(run={"iterations": 3})``."""
        changes = {name: dataclasses.replace(getattr(self, name), **vals) for name, vals in sections.items()}
        return dataclasses.replace(self, **changes)


def _section(root: Section, name: str, cls, read) -> object:
    s = root.sub(name)
    defaults = cls()
    obj = read(s, defaults)
    s.finish()
    return obj


def train_config_from_dict(data: dict, file: str | None = None) -> TrainConfig:
    root = Section(data, file)
    d = TrainConfig()

    def run(s, x):
        return RunConfig(
            iterations=s.int("iterations", x.iterations, min=1),
            episodes=s.int("episodes", x.episodes, min=1),
            steps=s.int("steps", x.steps, min=1),
            seed=s.int("seed", x.seed, min=0),
            workers=s.int("workers", x.workers, min=1),
            scheduler=s.str("scheduler", x.scheduler),
            episodes_per_chunk=s.int("episodes_per_chunk", x.episodes_per_chunk, min=1),
            output=s.str("output", x.output))

    def env(s, x):
        factory = s.str("factory", x.factory)
        if ":" not in factory:
            raise s.error("factory", f"must look like 'module:function' or 'file.py:function', got {factory!r}")
        kw = s.sub("kwargs")
        kw._seen.update(kw.data)  # passed through to the factory as they are
        return EnvConfig(factory=factory, kwargs=dict(kw.data))

    def task(s, x):
        return TaskConfig(w=s.float("w", x.w, min=0.0, max=1.0),
                          part=s.choice("part", PART_SHAPES, x.part),
                          n_robots=s.int("n_robots", x.n_robots, min=1),
                          frame=s.choice("frame", ("world", "part"), x.frame))

    def init(s, x):
        return InitConfig(ring_probability=s.float("ring_probability", x.ring_probability, min=0.0, max=1.0),
                          light_radius_start=s.float("light_radius_start", x.light_radius_start, min=0.0),
                          light_radius_end=s.float("light_radius_end", x.light_radius_end, min=0.0))

    def acreps(s, x):
        return ACREPSConfig(
            gamma=s.float("gamma", x.gamma, min=0.0, max=0.9999),
            n_features=s.int("n_features", x.n_features, min=1),
            next_actions=s.int("next_actions", x.next_actions, min=1),
            lstd_ridge=s.float("lstd_ridge", x.lstd_ridge, min=0.0),
            lstd_projection_ridge=s.float("lstd_projection_ridge", x.lstd_projection_ridge, min=0.0),
            epsilon=s.float("epsilon", x.epsilon, min=0.0, min_exclusive=True),
            kl_tolerance=s.float("kl_tolerance", x.kl_tolerance, min=0.0, min_exclusive=True),
            max_samples=s.int("max_samples", x.max_samples, min=2))

    def gp(s, x):
        return GPConfig(
            n_support=s.int("n_support", x.n_support, min=1),
            prior_variance=s.float("prior_variance", x.prior_variance, min=0.0, min_exclusive=True),
            noise_variance=s.float("noise_variance", x.noise_variance, min=0.0, min_exclusive=True),
            action_scale=s.float("action_scale", x.action_scale, min=0.0, min_exclusive=True),
            max_action=s.float("max_action", x.max_action, min=0.0, min_exclusive=True),
            prior_mean=s.choice("prior_mean", ("zero", "push"), x.prior_mean),
            prior_gain=s.float("prior_gain", x.prior_gain, min=0.0, max=2.0),
            prior_turn_fraction=s.float("prior_turn_fraction", x.prior_turn_fraction, min=0.0, max=1.0),
            prior_route_ccw=s.bool("prior_route_ccw", x.prior_route_ccw),
            prior_centre_gain=s.float("prior_centre_gain", x.prior_centre_gain, min=0.0, max=10.0),
            prior_lead=s.float("prior_lead", x.prior_lead, min=0.0, max=0.3, min_exclusive=True))

    def kernel(s, x):
        return KernelConfig(
            swarm_weight=s.float("swarm_weight", x.swarm_weight, min=0.0),
            other_weight=s.float("other_weight", x.other_weight, min=0.0),
            bandwidth_factor=s.float("bandwidth_factor", x.bandwidth_factor, min=0.0, min_exclusive=True),
            robot_bandwidth_points=s.int("robot_bandwidth_points", x.robot_bandwidth_points, min=2),
            mmd_method=s.choice("mmd_method", ("auto", "exact", "grid"), x.mmd_method),
            grid_spacing=s.float("grid_spacing", x.grid_spacing, min=0.01, max=1.0))

    cfg = TrainConfig(
        run=_section(root, "run", RunConfig, run), env=_section(root, "env", EnvConfig, env),
        task=_section(root, "task", TaskConfig, task), init=_section(root, "init", InitConfig, init),
        acreps=_section(root, "acreps", ACREPSConfig, acreps), gp=_section(root, "gp", GPConfig, gp),
        kernel=_section(root, "kernel", KernelConfig, kernel), file=file)
    root.finish()
    return cfg


def load_train_config(path) -> TrainConfig:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(str(path), None, "no such training config file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(path), None, f"not valid TOML: {e}") from None
    return train_config_from_dict(data, str(path))
