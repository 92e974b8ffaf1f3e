"""Least-squares temporal-difference learning of a linear Q (or V) function."""
from __future__ import annotations

import numpy as np

__all__ = ["lstd"]


def lstd(phi, phi_next, rewards, gamma: float, *, terminal=None, ridge: float = 1e-6,
         projection_ridge: float = 1e-8) -> np.ndarray:
    """Weights ``theta`` with ``phi @ theta`` ~ r + gamma * phi_next @ theta.

    ``phi`` (n, k) features of the visited (s, a); ``phi_next`` (n, k) expected
    features of the successor (e.g. averaged over actions of the current
    policy); ``terminal`` (n,) marks transitions with no successor value.  The
    LSTD system ``A theta = b`` with ``A = phi^T (phi - gamma phi')/n + ridge I``
    is not symmetric, so it is solved as regularised least squares
    ``(A^T A + projection_ridge I) theta = A^T b``, which stays well posed when
    features are nearly collinear (kernel features often are).
    """
    phi = np.asarray(phi, dtype=np.float64)
    phi_next = np.asarray(phi_next, dtype=np.float64)
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    n, k = phi.shape
    if phi_next.shape != (n, k) or r.shape != (n,):
        raise ValueError(f"lstd: phi {phi.shape}, phi_next {phi_next.shape}, rewards {r.shape} disagree")
    if not 0 <= gamma < 1:
        raise ValueError(f"lstd: gamma must be in [0, 1), got {gamma}")
    if terminal is not None:
        phi_next = phi_next * (~np.asarray(terminal, dtype=bool))[:, None]
    A = phi.T @ (phi - gamma * phi_next) / n + ridge * np.eye(k)
    b = phi.T @ r / n
    return np.linalg.solve(A.T @ A + projection_ridge * np.eye(k), A.T @ b)
