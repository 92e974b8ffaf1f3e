"""Weighted sparse Gaussian process on precomputed kernel matrices (AC-REPS step 3).

The kernel ``k`` has unit peak; the GP prior is ``prior_variance * k``.  The
mean is a kernel expansion over support states Z whose coefficients come from
weighted regularised least squares over all samples (subset of regressors):

    alpha = (noise K_zz + K_zx W K_xz)^-1 K_zx W Y,   mean(s) = k*(s) alpha

with ``k* = prior_variance * k(s, Z)`` and ``W`` the sample weights scaled to a
maximum of one.  The exploration standard deviation is
``sqrt(prior_variance - k*^T K_zz^-1 k* + noise)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular

__all__ = ["SparseGP", "fit_weighted_sparse_gp"]


@dataclass(frozen=True)
class SparseGP:
    alpha: np.ndarray        # (S, out)
    chol_zz: np.ndarray      # (S, S) lower Cholesky factor of prior_variance * k(Z, Z) + jitter
    prior_variance: float
    noise_variance: float

    def mean(self, k_sz) -> np.ndarray:
        """Mean for unit-peak kernel rows ``k(s, Z)`` (B, S) -> (B, out)."""
        return (self.prior_variance * np.asarray(k_sz)) @ self.alpha

    def std(self, k_sz) -> np.ndarray:
        k = self.prior_variance * np.atleast_2d(k_sz)
        if self.chol_zz.size == 0:
            return np.full(k.shape[0], np.sqrt(self.prior_variance + self.noise_variance))
        v = solve_triangular(self.chol_zz, k.T, lower=True, check_finite=False)
        var = self.prior_variance - (v ** 2).sum(0) + self.noise_variance
        return np.sqrt(np.maximum(var, self.noise_variance))


def _cholesky_growing(make, base: float, what: str, tries: int = 30):
    """Cholesky of ``make(noise)``, doubling ``noise`` until it is positive definite."""
    noise = base
    for _ in range(tries):
        try:
            return cho_factor(make(noise), lower=True), noise
        except np.linalg.LinAlgError:
            noise *= 2.0
    raise np.linalg.LinAlgError(f"{what} stays singular after doubling the noise {tries} times")


def fit_weighted_sparse_gp(k_xz, k_zz, targets, weights, *, prior_variance: float = 0.1,
                           noise_variance: float = 0.05) -> SparseGP:
    """Fit on unit-peak kernels ``k_xz`` (n, S), ``k_zz`` (S, S), targets (n, out), weights (n,)."""
    k_xz = prior_variance * np.asarray(k_xz, dtype=np.float64)
    k_zz = prior_variance * np.asarray(k_zz, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    y = y.reshape(len(y), -1)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    n, S = k_xz.shape
    if k_zz.shape != (S, S) or y.shape[0] != n or w.shape != (n,):
        raise ValueError(f"gp: k_xz {k_xz.shape}, k_zz {k_zz.shape}, targets {y.shape}, weights {w.shape} disagree")
    if np.any(w < 0) or not np.any(w > 0):
        raise ValueError("gp: weights must be non-negative and not all zero")
    w = w / w.max()
    kw = k_xz * w[:, None]
    gram = k_xz.T @ kw
    eye = np.eye(S)
    # Neighbouring states of one episode are nearly identical, so K_zz is often
    # numerically singular; a small diagonal term that grows with the noise keeps
    # the doubling loop able to succeed.
    scale = max(float(np.mean(np.diag(gram))), float(np.mean(np.diag(k_zz))), 1e-300)
    (c, low), _ = _cholesky_growing(lambda s: s * k_zz + gram + s * 1e-6 * scale * eye, noise_variance,
                                    "weighted GP system")
    alpha = cho_solve((c, low), kw.T @ y)
    (cz, _), _ = _cholesky_growing(lambda s: k_zz + s * 1e-6 * eye, 1.0, "support kernel matrix")
    return SparseGP(alpha=alpha, chol_zz=np.tril(cz), prior_variance=prior_variance,
                    noise_variance=noise_variance)
