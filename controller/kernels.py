"""State and state-action kernels over (light, swarm[, action]) and their bandwidths.

A state is the light position and the robot positions relative to the part
(part-centred, world axes).  The kernel between two states is

    K = exp(-1/2 [w_other * d_other + w_swarm * d_swarm])

with ``d_other = sum_d (delta_d / sigma_d)^2`` over the light dims (and the
action dims for the state-action kernel) and ``d_swarm`` the squared MMD of the
two swarms under a Gaussian kernel with per-axis robot bandwidths.  Both weights
are 0.5 by default.  Bandwidths follow the median heuristic.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.embedding import SwarmBatch, mmd2_gram_fast, pad_swarms

__all__ = ["StateBatch", "Bandwidths", "KernelSpec", "median_bandwidths", "swarm_distances",
           "state_kernel", "state_action_kernel", "other_distances"]


@dataclass(frozen=True)
class StateBatch:
    """A batch of states: light ``(B, 2)`` and a padded swarm batch."""

    light: np.ndarray
    swarm: SwarmBatch

    def __post_init__(self) -> None:
        light = np.asarray(self.light, dtype=np.float64)
        if light.shape != (len(self.swarm), 2):
            raise ValueError(f"light must have shape ({len(self.swarm)}, 2), got {light.shape}")
        object.__setattr__(self, "light", light)

    def __len__(self) -> int:
        return len(self.swarm)

    def take(self, idx) -> "StateBatch":
        return StateBatch(self.light[np.asarray(idx)], self.swarm.take(idx))

    @staticmethod
    def concat(batches) -> "StateBatch":
        batches = list(batches)
        return StateBatch(np.concatenate([b.light for b in batches]),
                          SwarmBatch.concat([b.swarm for b in batches]))

    @staticmethod
    def from_observations(observations) -> "StateBatch":
        """Batch a sequence of ``{"light": (2,), "robots": (N, 2)}`` observations."""
        light = np.array([np.asarray(o["light"], dtype=np.float64).reshape(2) for o in observations])
        return StateBatch(light.reshape(-1, 2), pad_swarms([o["robots"] for o in observations]))


@dataclass(frozen=True)
class Bandwidths:
    """Per-dimension bandwidths (metres): light (2,), robots (2,), action (2,)."""

    light: np.ndarray
    robots: np.ndarray
    action: np.ndarray

    def __post_init__(self) -> None:
        for name in ("light", "robots", "action"):
            v = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if v.shape != (2,) or np.any(~np.isfinite(v)) or np.any(v <= 0):
                raise ValueError(f"bandwidth {name!r} must be two positive numbers, got {v}")
            object.__setattr__(self, name, v)

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("light", "robots", "action")}


@dataclass(frozen=True)
class KernelSpec:
    """How distances are combined and how swarm distances are computed."""

    swarm_weight: float = 0.5
    other_weight: float = 0.5
    mmd_method: str = "auto"
    grid_spacing: float = 0.25


def _median_abs_diff(x: np.ndarray, rng: np.random.Generator, max_points: int) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    if len(x) > max_points:
        x = x[rng.choice(len(x), max_points, replace=False)]
    iu = np.triu_indices(len(x), 1)
    d = np.abs(x[:, None, :] - x[None, :, :])[iu]
    med = np.median(d, axis=0) if len(d) else np.ones(x.shape[1])
    # Degenerate data (a constant dimension) would give a zero bandwidth.
    return np.where(med > 1e-9, med, 1e-3)


def median_bandwidths(states: StateBatch, actions, *, rng: np.random.Generator,
                      factor: float = 1.0, robot_points: int = 500,
                      max_points: int = 1000) -> Bandwidths:
    """Median pairwise |delta| per dimension; robots from ``robot_points`` pooled robots."""
    pooled = states.swarm.flat()
    if len(pooled) > robot_points:
        pooled = pooled[rng.choice(len(pooled), robot_points, replace=False)]
    return Bandwidths(
        light=factor * _median_abs_diff(states.light, rng, max_points),
        robots=factor * _median_abs_diff(pooled, rng, robot_points),
        action=factor * _median_abs_diff(np.asarray(actions).reshape(-1, 2), rng, max_points),
    )


def swarm_distances(a: StateBatch, b: StateBatch, bw: Bandwidths, spec: KernelSpec = KernelSpec()) -> np.ndarray:
    """Squared MMD between the swarms of two state batches, (Ba, Bb)."""
    return mmd2_gram_fast(a.swarm, b.swarm, bw.robots, method=spec.mmd_method, spacing=spec.grid_spacing)


def other_distances(x, y, sigma) -> np.ndarray:
    """``sum_d ((x_d - y_d)/sigma_d)^2`` for all pairs, (len x, len y)."""
    xs = np.asarray(x, dtype=np.float64) / sigma
    ys = np.asarray(y, dtype=np.float64) / sigma
    d = (xs ** 2).sum(1)[:, None] + (ys ** 2).sum(1)[None, :] - 2.0 * xs @ ys.T
    return np.maximum(d, 0.0)


def state_kernel(a: StateBatch, b: StateBatch, bw: Bandwidths, spec: KernelSpec = KernelSpec(),
                 *, swarm_d2=None) -> np.ndarray:
    """State kernel matrix (Ba, Bb); pass ``swarm_d2`` to reuse swarm distances."""
    if swarm_d2 is None:
        swarm_d2 = swarm_distances(a, b, bw, spec)
    d = spec.other_weight * other_distances(a.light, b.light, bw.light) + spec.swarm_weight * swarm_d2
    return np.exp(-0.5 * d)


def state_action_kernel(a: StateBatch, actions_a, b: StateBatch, actions_b, bw: Bandwidths,
                        spec: KernelSpec = KernelSpec(), *, swarm_d2=None) -> np.ndarray:
    """State-action kernel matrix (Ba, Bb)."""
    if swarm_d2 is None:
        swarm_d2 = swarm_distances(a, b, bw, spec)
    other = other_distances(a.light, b.light, bw.light) + other_distances(actions_a, actions_b, bw.action)
    return np.exp(-0.5 * (spec.other_weight * other + spec.swarm_weight * swarm_d2))
