"""AC-REPS training: rollouts -> LSTD critic -> REPS weights -> weighted sparse GP policy.

Each iteration collects ``run.episodes`` new episodes with the current policy,
adds them to the sample pool and keeps a random ``acreps.max_samples`` of it
(sample reuse), recomputes median-heuristic bandwidths, and fits the new
policy on the pool.  The run is repeatable: every random draw comes from one
``SeedSequence(run.seed)``.
"""
from __future__ import annotations

import inspect
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from controller.kernels import KernelSpec, median_bandwidths, other_distances, swarm_distances
from controller.lstd import lstd
from controller.policy import GPPolicy
from controller.prior import PushPrior
from controller.reps import reps_weights
from controller.rollout import EnvFactory, RolloutRunner, Transitions, episode_specs
from controller.sparse_gp import fit_weighted_sparse_gp
from controller.train_config import TrainConfig
from controller.value import ValueFunction

__all__ = ["IterationStats", "TrainResult", "learn_policy", "train", "env_factory_for", "task_kwargs",
           "prior_mean_for"]


@dataclass(frozen=True)
class IterationStats:
    iteration: int
    mean_reward: float       # per step, over the episodes collected this iteration
    mean_return: float       # per episode
    pool_size: int
    kl: float
    eta: float
    reps_accepted: bool
    rollout_s: float
    learn_s: float
    light_radius: float = float("nan")  # of the light-circle start states this iteration
    ess: float = float("nan")           # REPS effective sample size 1/sum(p^2), fraction of the pool
    median_step: float = float("nan")   # median |mean action| of the new policy on the pool, m
    median_std: float = float("nan")    # median exploration std of the new policy on the pool, m

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class TrainResult:
    policy: GPPolicy
    history: list[IterationStats] = field(default_factory=list)
    seconds: float = 0.0


# Names under which an env factory may take the task settings, first match wins.
_TASK_ALIASES = {"w": ("w",), "part": ("part", "shape"), "n_robots": ("n_robots", "robots")}


def task_kwargs(fn, *, w: float, part: str, n_robots: int) -> dict:
    """Task settings keyed by the parameter names ``fn`` accepts.

    ``deploy.envs:make_twin_env`` calls them ``w``, ``shape`` and ``robots``; the
    canonical names are used for factories that take ``**kwargs`` only.
    """
    params = inspect.signature(fn).parameters
    var_kw = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    values = {"w": w, "part": part, "n_robots": n_robots}
    out = {}
    for key, names in _TASK_ALIASES.items():
        name = next((n for n in names if n in params), key if var_kw else None)
        if name is None:
            raise ValueError(f"env factory {getattr(fn, '__name__', fn)} takes no {' or '.join(names)} argument")
        out[name] = values[key]
    return out


def env_factory_for(cfg: TrainConfig) -> EnvFactory:
    """The factory is called with the task settings (w, part, robots) plus ``env.kwargs``."""
    probe = EnvFactory(cfg.env.factory)
    kwargs = task_kwargs(probe.resolve(), w=cfg.task.w, part=cfg.task.part, n_robots=cfg.task.n_robots)
    kwargs.update(cfg.env.kwargs)
    return EnvFactory(cfg.env.factory, kwargs)


def prior_mean_for(cfg: TrainConfig) -> PushPrior | None:
    """The GP's prior mean for this config: None (zero motion) or the push field."""
    if cfg.gp.prior_mean == "zero":
        return None
    from arena.config import config_from_dict
    from arena.shapes import part_radius

    part = config_from_dict({"parts": [{"shape": cfg.task.part}]}).parts[0]
    return PushPrior(w=cfg.task.w, part_radius=part_radius(part), gain=cfg.gp.prior_gain,
                     max_action=cfg.gp.max_action, turn_fraction=cfg.gp.prior_turn_fraction,
                     route_ccw=1.0 if cfg.gp.prior_route_ccw else 0.0, centre_gain=cfg.gp.prior_centre_gain,
                     lead=cfg.gp.prior_lead)


def _metadata(cfg: TrainConfig, iteration: int) -> dict:
    return {"w": cfg.task.w, "part": cfg.task.part, "n_robots": cfg.task.n_robots, "frame": cfg.task.frame,
            "iterations": iteration, "config": cfg.to_dict(), "env_factory": cfg.env.factory}


def learn_policy(pool: Transitions, behaviour: GPPolicy, cfg: TrainConfig, rng: np.random.Generator,
                 metadata: dict | None = None):
    """One AC-REPS policy update on ``pool``; returns (policy, RepsResult)."""
    ac, gpc, kc = cfg.acreps, cfg.gp, cfg.kernel
    spec = KernelSpec(kc.swarm_weight, kc.other_weight, kc.mmd_method, kc.grid_spacing)
    n = len(pool)
    bw = median_bandwidths(pool.states, pool.actions, rng=rng, factor=kc.bandwidth_factor,
                           robot_points=kc.robot_bandwidth_points)
    ow, sw = spec.other_weight, spec.swarm_weight

    # Critic: Q(s, a) on kernel features centred at stored (s, a) samples.
    centres = rng.choice(n, min(ac.n_features, n), replace=False)
    c_states, c_actions = pool.states.take(centres), pool.actions[centres]
    d_sw = swarm_distances(pool.states, c_states, bw, spec)
    d_light = other_distances(pool.states.light, c_states.light, bw.light)
    phi = np.exp(-0.5 * (ow * (d_light + other_distances(pool.actions, c_actions, bw.action)) + sw * d_sw))
    d_sw_next = swarm_distances(pool.next_states, c_states, bw, spec)
    d_light_next = other_distances(pool.next_states.light, c_states.light, bw.light)
    next_actions = behaviour.sample_actions(pool.next_states, ac.next_actions, rng, clip=False)
    phi_next = np.zeros_like(phi)
    for a in next_actions:  # the swarm distance is shared by all sampled actions
        phi_next += np.exp(-0.5 * (ow * (d_light_next + other_distances(a, c_actions, bw.action))
                                   + sw * d_sw_next))
    phi_next /= len(next_actions)
    theta = lstd(phi, phi_next, pool.rewards, ac.gamma, terminal=pool.terminal,
                 ridge=ac.lstd_ridge, projection_ridge=ac.lstd_projection_ridge)
    q = phi @ theta

    # Actor: REPS weights with a state-value baseline on the same centres.
    psi = np.exp(-0.5 * (ow * d_light + sw * d_sw))
    reps = reps_weights(q, psi, epsilon=ac.epsilon, tolerance=ac.kl_tolerance)

    # Weighted sparse GP on support states drawn from the pool.
    support = rng.choice(n, min(gpc.n_support, n), replace=False)
    z = pool.states.take(support)
    d_z = swarm_distances(pool.states, z, bw, spec)
    k_xz = np.exp(-0.5 * (ow * other_distances(pool.states.light, z.light, bw.light) + sw * d_z))
    # The GP learns the residual about the prior mean (zero for the paper's GP).
    residual = pool.actions - behaviour.prior_actions(pool.states)
    gp = fit_weighted_sparse_gp(k_xz, k_xz[support], residual / gpc.action_scale, reps.weights,
                                prior_variance=gpc.prior_variance, noise_variance=gpc.noise_variance)
    value = ValueFunction(c_states, c_actions, theta, reps.theta_v, bw, spec)
    policy = GPPolicy(z, gp, bw, spec, gpc.action_scale, gpc.max_action, dict(metadata or {}), value=value,
                      prior_mean=behaviour.prior_mean)
    return policy, reps


def train(cfg: TrainConfig, factory: EnvFactory | None = None, *, runner: RolloutRunner | None = None,
          progress: bool = True, callback=None) -> TrainResult:
    """Run AC-REPS for ``cfg.run.iterations``; ``callback(stats, policy)`` after each."""
    factory = factory or env_factory_for(cfg)
    own_runner = runner is None
    if own_runner:
        runner = RolloutRunner(factory, workers=cfg.run.workers, scheduler=cfg.run.scheduler or None,
                               progress=progress, episodes_per_chunk=cfg.run.episodes_per_chunk)
    policy = GPPolicy.prior(cfg.gp.prior_variance, cfg.gp.noise_variance, action_scale=cfg.gp.action_scale,
                            max_action=cfg.gp.max_action, metadata=_metadata(cfg, 0),
                            prior_mean=prior_mean_for(cfg))
    result = TrainResult(policy)
    pool = None
    t_start = time.perf_counter()
    try:
        for it in range(cfg.run.iterations):
            roll_seq, learn_seq = np.random.SeedSequence([cfg.run.seed, it]).spawn(2)
            frac = it / max(1, cfg.run.iterations - 1)
            radius = cfg.init.light_radius_start + frac * (cfg.init.light_radius_end - cfg.init.light_radius_start)
            specs = episode_specs(roll_seq, cfg.run.episodes, ring_probability=cfg.init.ring_probability,
                                  light_radius=radius, first_index=it * cfg.run.episodes)
            t0 = time.perf_counter()
            new = runner.run(policy, specs, cfg.run.steps, desc=f"iteration {it + 1}/{cfg.run.iterations}")
            t1 = time.perf_counter()
            rng = np.random.default_rng(learn_seq)
            pool = new if pool is None else Transitions.concat([pool, new])
            if len(pool) > cfg.acreps.max_samples:
                pool = pool.take(np.sort(rng.choice(len(pool), cfg.acreps.max_samples, replace=False)))
            # Multi-threaded BLAS on these mid-sized products loses badly to one
            # thread when rollout workers share the cores.
            with threadpool_limits(limits=1, user_api="blas"):
                policy, reps = learn_policy(pool, policy, cfg, rng, _metadata(cfg, it + 1))
                probe = new.states.take(np.arange(0, len(new), max(1, len(new) // 500)))
                mean, std = policy.mean_and_std(probe)
            t2 = time.perf_counter()
            n_eps = len(np.unique(new.episode))
            stats = IterationStats(it + 1, float(new.rewards.mean()), float(new.rewards.sum() / n_eps),
                                   len(pool), reps.kl, reps.eta, reps.accepted, t1 - t0, t2 - t1, radius,
                                   ess=float(1.0 / np.sum(reps.weights ** 2) / len(pool)),
                                   median_step=float(np.median(np.linalg.norm(mean, axis=1))),
                                   median_std=float(np.median(std)))
            result.history.append(stats)
            result.policy = policy
            if progress:
                print(f"iteration {it + 1}: reward/step {stats.mean_reward:.4f}  kl {stats.kl:.3f}"
                      f"  ess {stats.ess:.2f}  step {1000 * stats.median_step:.1f} mm"
                      f"{'' if stats.reps_accepted else ' (REPS fell back to uniform)'}"
                      f"  rollout {stats.rollout_s:.1f}s  learn {stats.learn_s:.1f}s", file=sys.stderr)
            if callback is not None:
                callback(stats, policy)
    finally:
        if own_runner:
            runner.close()
    result.seconds = time.perf_counter() - t_start
    return result
