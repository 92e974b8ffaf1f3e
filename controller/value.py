"""The value functions learned alongside a policy: the LSTD critic and V from REPS.

Both are linear in kernel features centred at the same stored samples
(``centres`` states and ``centre_actions``):

    Q(s, a) = phi(s, a) . theta_q      (LSTD; state-action kernel)
    V(s)    = psi(s)    . theta_v      (the REPS dual's state-value baseline)

They are kept in the policy file so value plots (the paper's Fig. 2) need no
retraining.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.kernels import Bandwidths, KernelSpec, StateBatch, other_distances, swarm_distances

__all__ = ["ValueFunction"]


@dataclass(frozen=True)
class ValueFunction:
    centres: StateBatch
    centre_actions: np.ndarray   # (K, 2) metres
    theta_q: np.ndarray          # (K,)
    theta_v: np.ndarray          # (K,)
    bandwidths: Bandwidths
    kernel: KernelSpec

    def __len__(self) -> int:
        return len(self.centres)

    def _parts(self, states: StateBatch):
        d_sw = swarm_distances(states, self.centres, self.bandwidths, self.kernel)
        d_light = other_distances(states.light, self.centres.light, self.bandwidths.light)
        return d_light, d_sw

    def v(self, states: StateBatch) -> np.ndarray:
        """V(s) from REPS for each state, (B,)."""
        d_light, d_sw = self._parts(states)
        psi = np.exp(-0.5 * (self.kernel.other_weight * d_light + self.kernel.swarm_weight * d_sw))
        return psi @ self.theta_v

    def q(self, states: StateBatch, actions) -> np.ndarray:
        """Q(s, a) from the LSTD critic for paired states and actions, (B,)."""
        d_light, d_sw = self._parts(states)
        d_act = other_distances(np.asarray(actions, dtype=np.float64).reshape(-1, 2), self.centre_actions,
                                self.bandwidths.action)
        phi = np.exp(-0.5 * (self.kernel.other_weight * (d_light + d_act) + self.kernel.swarm_weight * d_sw))
        return phi @ self.theta_q

    # -- file arrays -------------------------------------------------------------
    def to_arrays(self) -> dict:
        return {"value_light": self.centres.light, "value_points": self.centres.swarm.points,
                "value_counts": self.centres.swarm.counts, "value_actions": self.centre_actions,
                "value_theta_q": self.theta_q, "value_theta_v": self.theta_v}

    ARRAY_KEYS = ("value_light", "value_points", "value_counts", "value_actions", "value_theta_q",
                  "value_theta_v")
