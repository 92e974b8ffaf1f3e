"""REPS policy improvement: sample weights under a KL bound (AC-REPS step 2)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.special import logsumexp

__all__ = ["RepsResult", "reps_weights", "kl_to_uniform"]


@dataclass(frozen=True)
class RepsResult:
    weights: np.ndarray  # (n,), sums to 1
    eta: float
    theta_v: np.ndarray
    kl: float
    accepted: bool


def kl_to_uniform(p: np.ndarray) -> float:
    p = np.asarray(p, dtype=np.float64)
    nz = p > 0
    return float(np.sum(p[nz] * np.log(p[nz] * len(p))))


def _dual(x, q, psi, psi_mean, eps):
    theta, eta = x[:-1], x[-1]
    adv = q - psi @ theta
    a_max = adv.max()
    z = (adv - a_max) / eta
    lse = logsumexp(z) - np.log(len(q))
    g = eta * eps + eta * lse + a_max + psi_mean @ theta
    p = np.exp(z - logsumexp(z))
    d_theta = psi_mean - p @ psi
    d_eta = eps + lse - p @ z
    return g, np.concatenate([d_theta, [d_eta]])


def reps_weights(q, psi, *, epsilon: float = 0.5, tolerance: float = 0.05,
                 eta_starts=(1.0, 10.0, 0.1, 100.0, 0.01), min_eta: float = 1e-8) -> RepsResult:
    """Weights ``p_i ~ exp((Q_i - V(s_i)) / eta)`` with KL(p || uniform) ~ epsilon.

    ``q`` (n,) Q-values of the samples; ``psi`` (n, k) state features of the
    value baseline ``V = psi @ theta_v``.  The dual is minimised with L-BFGS-B
    from several starting temperatures (scaled by the spread of ``q``); the
    first solution whose KL is within ``tolerance`` of ``epsilon`` is accepted.
    If none is, the weights fall back to uniform (no policy change).
    """
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    psi = np.asarray(psi, dtype=np.float64)
    n = len(q)
    if psi.shape[0] != n:
        raise ValueError(f"reps: {n} Q-values but {psi.shape[0]} feature rows")
    psi_mean = psi.mean(0)
    scale = max(float(np.std(q)), 1e-12)
    best = None
    for start in eta_starts:
        x0 = np.concatenate([np.zeros(psi.shape[1]), [start * scale]])
        bounds = [(None, None)] * psi.shape[1] + [(min_eta * scale, None)]
        res = minimize(_dual, x0, args=(q, psi, psi_mean, epsilon), jac=True,
                       method="L-BFGS-B", bounds=bounds, options={"maxiter": 500})
        theta, eta = res.x[:-1], float(res.x[-1])
        adv = q - psi @ theta
        z = (adv - adv.max()) / eta
        p = np.exp(z - logsumexp(z))
        kl = kl_to_uniform(p)
        if abs(kl - epsilon) < tolerance:
            return RepsResult(p, eta, theta, kl, True)
        if best is None:
            best = (theta, eta)
    return RepsResult(np.full(n, 1.0 / n), best[1], best[0], 0.0, False)
