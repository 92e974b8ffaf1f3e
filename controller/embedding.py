"""Kernel mean embedding of a swarm and the squared MMD between swarms.

A swarm is an unordered set of robot positions; its state is the empirical
distribution of those points embedded in the RKHS of a Gaussian kernel
``k(x, y) = exp(-1/2 sum_d ((x_d - y_d) / sigma_d)^2)``.  Two swarms of any
sizes are compared by the squared distance of their embeddings (squared MMD).

Batches of swarms are padded arrays ``points (B, Nmax, 2)`` with ``counts (B,)``;
only the first ``counts[b]`` rows of swarm ``b`` are robots.  ``pad_swarms`` and
``swarms_from_offsets`` build them from lists or CSR-style flat arrays.

Exact Gram matrices cost O(B_a B_b n m).  ``GridEmbedding`` approximates them
in O(n) per swarm plus a dense product over grid cells: swarms are deposited
on a regular grid with linear (cloud-in-cell) weights and the kernel is taken
between grid nodes, with its bandwidth narrowed by the variance the tent-shaped
deposit adds, so the approximation stays a proper (PSD) MMD.  ``RFFEmbedding``
(random Fourier features) is kept for comparison; at equal cost it is far less
accurate (see ``kbarena bench policy``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = [
    "SwarmBatch",
    "pad_swarms",
    "swarms_from_offsets",
    "mean_embedding",
    "mmd2",
    "self_terms",
    "cross_terms",
    "mmd2_gram",
    "GridEmbedding",
    "RFFEmbedding",
    "SupportEmbedding",
    "mmd2_gram_fast",
]


@dataclass(frozen=True)
class SwarmBatch:
    """Padded batch of swarms: ``points (B, Nmax, 2)`` and ``counts (B,)``."""

    points: np.ndarray
    counts: np.ndarray

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        cnt = np.asarray(self.counts, dtype=np.int64)
        if pts.ndim != 3 or pts.shape[2] != 2:
            raise ValueError(f"swarm points must have shape (B, Nmax, 2), got {pts.shape}")
        if cnt.shape != (pts.shape[0],):
            raise ValueError(f"swarm counts must have shape ({pts.shape[0]},), got {cnt.shape}")
        if cnt.size and (cnt.min() < 1 or cnt.max() > pts.shape[1]):
            raise ValueError(f"swarm counts must lie in 1..{pts.shape[1]} (Nmax), got {cnt.min()}..{cnt.max()}")
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "counts", cnt)

    def __len__(self) -> int:
        return self.points.shape[0]

    @property
    def mask(self) -> np.ndarray:
        return np.arange(self.points.shape[1])[None, :] < self.counts[:, None]

    @property
    def weights(self) -> np.ndarray:
        """Per-robot embedding weight ``1/n`` (0 on padding), shape (B, Nmax)."""
        return self.mask / self.counts[:, None].astype(np.float64)

    def take(self, idx) -> "SwarmBatch":
        idx = np.asarray(idx)
        cnt = self.counts[idx]
        width = int(cnt.max()) if cnt.size else 1
        return SwarmBatch(self.points[idx, :width], cnt)

    def flat(self) -> np.ndarray:
        """All robot positions of the batch, (sum counts, 2)."""
        return self.points[self.mask]

    @staticmethod
    def concat(batches) -> "SwarmBatch":
        batches = list(batches)
        width = max(b.points.shape[1] for b in batches)
        pts = [np.pad(b.points, ((0, 0), (0, width - b.points.shape[1]), (0, 0))) for b in batches]
        return SwarmBatch(np.concatenate(pts), np.concatenate([b.counts for b in batches]))

    @staticmethod
    def single(points) -> "SwarmBatch":
        pts = np.asarray(points, dtype=np.float64)
        return SwarmBatch(pts[None], np.array([pts.shape[0]]))


def pad_swarms(swarms) -> SwarmBatch:
    """Batch a sequence of (n_i, 2) arrays of different sizes."""
    swarms = [np.asarray(s, dtype=np.float64).reshape(-1, 2) for s in swarms]
    counts = np.array([len(s) for s in swarms], dtype=np.int64)
    width = int(counts.max()) if counts.size else 1
    points = np.zeros((len(swarms), width, 2))
    for i, s in enumerate(swarms):
        points[i, : len(s)] = s
    return SwarmBatch(points, counts)


def swarms_from_offsets(flat_points, offsets) -> SwarmBatch:
    """Batch from CSR layout: swarm ``b`` is ``flat_points[offsets[b]:offsets[b+1]]``."""
    flat_points = np.asarray(flat_points, dtype=np.float64).reshape(-1, 2)
    offsets = np.asarray(offsets, dtype=np.int64)
    counts = np.diff(offsets)
    width = int(counts.max()) if counts.size else 1
    slot = np.arange(len(flat_points)) - np.repeat(offsets[:-1], counts)
    owner = np.repeat(np.arange(len(counts)), counts)
    points = np.zeros((len(counts), width, 2))
    points[owner, slot] = flat_points[offsets[0]:offsets[-1]]
    return SwarmBatch(points, counts)


def _scaled(points: np.ndarray, sigma) -> np.ndarray:
    sigma = np.asarray(sigma, dtype=np.float64).reshape(2)
    if np.any(~np.isfinite(sigma)) or np.any(sigma <= 0):
        raise ValueError(f"robot bandwidths must be positive and finite, got {sigma}")
    return points / sigma


def mean_embedding(swarm, x, sigma) -> np.ndarray:
    """Evaluate the empirical mean embedding ``mu(x) = 1/n sum_i k(b_i, x)``."""
    b = _scaled(np.asarray(swarm, dtype=np.float64).reshape(-1, 2), sigma)
    q = _scaled(np.asarray(x, dtype=np.float64).reshape(-1, 2), sigma)
    d2 = ((q[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return np.exp(-0.5 * d2).mean(axis=1)


def mmd2(a, b, sigma) -> float:
    """Exact squared MMD between two swarms (n, 2) and (m, 2)."""
    A = SwarmBatch.single(np.asarray(a, dtype=np.float64).reshape(-1, 2))
    B = SwarmBatch.single(np.asarray(b, dtype=np.float64).reshape(-1, 2))
    return float(mmd2_gram(A, B, sigma)[0, 0])


# Kernel blocks are formed about this many values at a time (float64, 1 MiB,
# a core's L2 cache), so the exponents, their exp and the sums stay in cache.
_BLOCK = 1 << 17
# Exponent of a padding slot: exp() of it is exactly 0, so padding needs no mask.
_FAR = -1e300


def _rows(x: np.ndarray, counts: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Scaled points (B, n, 2) as rows ``[x0, x1, -|x|^2/2, 1]`` (B*n, 4), about ``centre``."""
    B, n, _ = x.shape
    c = x - centre
    r = np.empty((B, n, 4))
    r[..., :2] = c
    r[..., 2] = -0.5 * np.einsum("bnd,bnd->bn", c, c)
    r[..., 3] = 1.0
    pad = np.arange(n)[None, :] >= counts[:, None]
    r[pad] = (0.0, 0.0, _FAR, 1.0)
    return r.reshape(B * n, 4)


class _ExactCross:
    """Exact kernel sums against a fixed batch of swarms ``y`` (scaled points).

    ``sums(x, counts)`` is ``sum_{p, q} exp(-|x_ip - y_jq|^2 / 2)`` over the robots
    of every pair (i, j).  The exponent of a whole block of pairs is one matrix
    product, ``[x, -|x|^2/2, 1] . [y, 1, -|y|^2/2]``, taken in float64 (the
    expansion loses about ``|x|^2`` ulps, which float32 could not afford), then
    one exp and two sums; the columns are laid out robot-major so that the sum
    over a support swarm's robots adds contiguous rows.
    """

    def __init__(self, y: np.ndarray, counts: np.ndarray):
        S, m, _ = y.shape
        self.S, self.m = S, m
        mask = np.arange(m)[None, :] < counts[:, None]
        self.centre = y[mask].mean(axis=0) if mask.any() else np.zeros(2)
        c = y - self.centre
        cols = np.empty((S, m, 4))
        cols[..., :2] = c
        cols[..., 2] = 1.0
        cols[..., 3] = -0.5 * np.einsum("bnd,bnd->bn", c, c)
        cols[~mask] = (0.0, 0.0, 1.0, _FAR)
        # Column groups of whole swarms, each (4, m * group) robot-major.
        # (a query swarm is assumed about as large as a support swarm)
        self.group = min(S, max(1, _BLOCK // (m * max(m, 16))))
        self.blocks = [np.ascontiguousarray(cols[j:j + self.group].transpose(2, 1, 0).reshape(4, -1))
                       for j in range(0, S, self.group)]

    def sums(self, x: np.ndarray, counts: np.ndarray) -> np.ndarray:
        B, n, _ = x.shape
        rows = _rows(x, counts, self.centre)
        m, g = self.m, self.group
        out = np.empty((B, self.S))
        per = max(1, _BLOCK // max(1, n * m * g))  # query swarms a block
        buf = np.empty(min(B, per) * n * m * g)
        ones = np.ones(n)
        for jb, cols in enumerate(self.blocks):
            j0 = jb * g
            gj = cols.shape[1] // m
            for i0 in range(0, B, per):
                r = min(per, B - i0)
                e = buf[: r * n * m * gj].reshape(r * n, m * gj)
                np.matmul(rows[i0 * n:(i0 + r) * n], cols, out=e)
                np.exp(e, out=e)
                # over the query robots (a matrix-vector product), then the support robots
                k = np.matmul(ones, e.reshape(r, n, m * gj))
                out[i0:i0 + r, j0:j0 + gj] = k.reshape(r, m, gj).sum(axis=1)
        return out


def self_terms(batch: SwarmBatch, sigma) -> np.ndarray:
    """``1/n^2 sum_{p,q} k(b_p, b_q)`` for every swarm of the batch, (B,)."""
    x = _scaled(batch.points, sigma)
    B, n, _ = x.shape
    if B == 0:
        return np.zeros(0)
    centre = x[batch.mask].mean(axis=0)
    rows = _rows(x, batch.counts, centre).reshape(B, n, 4)
    cols = rows[..., [0, 1, 3, 2]].transpose(0, 2, 1)  # [x, 1, -|x|^2/2] per swarm
    out = np.empty(B)
    per = max(1, _BLOCK // max(1, n * n))
    for i0 in range(0, B, per):
        e = np.matmul(rows[i0:i0 + per], cols[i0:i0 + per])
        np.exp(e, out=e)
        out[i0:i0 + per] = e.sum(axis=(1, 2))
    return out / batch.counts.astype(np.float64) ** 2


def cross_terms(a: SwarmBatch, b: SwarmBatch, sigma) -> np.ndarray:
    """``1/(n m) sum_{p,q} k(a_p, b_q)`` for all pairs, (Ba, Bb)."""
    sums = _ExactCross(_scaled(b.points, sigma), b.counts).sums(_scaled(a.points, sigma), a.counts)
    return sums / (a.counts[:, None].astype(np.float64) * b.counts[None, :])


def mmd2_gram(a: SwarmBatch, b: SwarmBatch, sigma, *, self_a=None, self_b=None) -> np.ndarray:
    """Exact squared-MMD matrix between two batches of swarms, (Ba, Bb)."""
    sa = self_terms(a, sigma) if self_a is None else self_a
    sb = self_terms(b, sigma) if self_b is None else self_b
    d = sa[:, None] + sb[None, :] - 2.0 * cross_terms(a, b, sigma)
    return np.maximum(d, 0.0)


class GridEmbedding:
    """Fast approximate embeddings on a regular grid (cloud-in-cell deposit).

    ``spacing`` is the grid step as a fraction of the robot bandwidth.  The grid
    covers ``lo``..``hi`` (metres, part frame) plus a margin; robots outside it are
    clamped to its border, so choose the box to cover the robots you expect.
    """

    def __init__(self, sigma, lo, hi, *, spacing: float = 0.25, margin_sigmas: float = 1.0):
        self.sigma = np.asarray(sigma, dtype=np.float64).reshape(2)
        if spacing <= 0 or spacing > 1:
            raise ValueError(f"grid spacing must be in (0, 1] bandwidths, got {spacing}")
        self.h = spacing
        lo_s = np.asarray(lo, dtype=np.float64) / self.sigma - margin_sigmas
        hi_s = np.asarray(hi, dtype=np.float64) / self.sigma + margin_sigmas
        self.shape = tuple(int(v) for v in np.ceil((hi_s - lo_s) / spacing).astype(int) + 2)
        self.origin = lo_s
        # The linear deposit smears each point with a tent of variance h^2/6 per
        # axis; with both swarms deposited the kernel seen is widened by h^2/3,
        # so the node kernel is narrowed by that much and rescaled to unit peak.
        var = 1.0 - spacing ** 2 / 3.0
        amp = 1.0 / np.sqrt(var)
        self._axis_kernels = []
        for n in self.shape:
            d = (np.arange(n)[:, None] - np.arange(n)[None, :]) * spacing
            self._axis_kernels.append(amp * np.exp(-0.5 * d ** 2 / var))

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    def deposit(self, batch: SwarmBatch) -> sp.csr_matrix:
        """Sparse (B, cells) histogram with embedding weights ``1/n``."""
        x = _scaled(batch.points, self.sigma)[batch.mask]
        w = batch.weights[batch.mask]
        owner = np.repeat(np.arange(len(batch)), batch.counts)
        g = (x - self.origin) / self.h
        g[:, 0] = np.clip(g[:, 0], 0.0, self.shape[0] - 1.000001)
        g[:, 1] = np.clip(g[:, 1], 0.0, self.shape[1] - 1.000001)
        i0 = np.floor(g).astype(np.int64)
        f = g - i0
        ny = self.shape[1]
        base = i0[:, 0] * ny + i0[:, 1]
        cols = np.concatenate([base, base + ny, base + 1, base + ny + 1])
        wts = np.concatenate([
            (1 - f[:, 0]) * (1 - f[:, 1]),
            f[:, 0] * (1 - f[:, 1]),
            (1 - f[:, 0]) * f[:, 1],
            f[:, 0] * f[:, 1],
        ]) * np.tile(w, 4)
        rows = np.tile(owner, 4)
        return sp.csr_matrix((wts, (rows, cols)), shape=(len(batch), self.n_cells))

    def blur(self, hist) -> np.ndarray:
        """Apply the node kernel to deposited histograms: dense (B, cells)."""
        h = hist.toarray() if sp.issparse(hist) else np.asarray(hist)
        kx, ky = self._axis_kernels
        h = h.reshape(-1, *self.shape)
        out = np.einsum("ij,bjk->bik", kx, h)
        out = out @ ky.T
        return out.reshape(h.shape[0], -1)

    def gram(self, a: SwarmBatch, b: SwarmBatch) -> np.ndarray:
        """Approximate squared-MMD matrix (Ba, Bb)."""
        ha = self.deposit(a)
        hb = self.deposit(b)
        bb = self.blur(hb)
        cross = np.asarray(ha @ bb.T)
        sb = np.einsum("bc,bc->b", hb.toarray(), bb)
        sa = self.self_terms(ha)
        return np.maximum(sa[:, None] + sb[None, :] - 2.0 * cross, 0.0)

    def self_terms(self, hist) -> np.ndarray:
        blurred = self.blur(hist)
        dense = hist.toarray() if sp.issparse(hist) else np.asarray(hist)
        return np.einsum("bc,bc->b", dense, blurred)


class RFFEmbedding:
    """Random Fourier features of the Gaussian kernel: mean embeddings in R^D."""

    def __init__(self, sigma, n_features: int = 1024, seed: int = 0):
        if n_features < 2 or n_features % 2:
            raise ValueError(f"n_features must be an even number >= 2, got {n_features}")
        self.sigma = np.asarray(sigma, dtype=np.float64).reshape(2)
        rng = np.random.default_rng(seed)
        self.freqs = rng.standard_normal((2, n_features // 2))

    def embed(self, batch: SwarmBatch) -> np.ndarray:
        x = _scaled(batch.points, self.sigma)
        proj = x @ self.freqs
        w = batch.weights[..., None]
        z = np.concatenate([(np.cos(proj) * w).sum(1), (np.sin(proj) * w).sum(1)], axis=1)
        return z / np.sqrt(self.freqs.shape[1])

    def gram(self, a: SwarmBatch, b: SwarmBatch) -> np.ndarray:
        za, zb = self.embed(a), self.embed(b)
        d = (za ** 2).sum(1)[:, None] + (zb ** 2).sum(1)[None, :] - 2.0 * za @ zb.T
        return np.maximum(d, 0.0)


# Above this many kernel evaluations an MMD Gram matrix is taken on the grid.
AUTO_EXACT_LIMIT = 20_000_000
# A grid larger than this many cells is not worth it; fall back to exact.
MAX_GRID_CELLS = 250_000
# Self terms of swarms up to this size are summed exactly (B n^2 is cheap).
EXACT_SELF_MAX = 64


def _bbox(*batches: SwarmBatch):
    pts = np.concatenate([b.flat() for b in batches])
    return pts.min(0), pts.max(0)


def _grid_fits(sigma, lo, hi, spacing) -> bool:
    cells = np.prod(np.ceil((np.asarray(hi) - lo) / np.asarray(sigma) / spacing) + 4)
    return bool(cells <= MAX_GRID_CELLS)


def mmd2_gram_fast(a: SwarmBatch, b: SwarmBatch, sigma, *, method: str = "auto",
                   spacing: float = 0.25, self_a=None, self_b=None) -> np.ndarray:
    """Squared-MMD matrix by ``method`` in {"exact", "grid", "auto"}.

    "auto" takes the exact sum while it is cheap and the grid beyond
    ``AUTO_EXACT_LIMIT`` kernel evaluations.  Known exact self terms may be passed
    in; they are used by both methods.
    """
    if method not in ("exact", "grid", "auto"):
        raise ValueError(f"mmd method must be one of exact, grid, auto; got {method!r}")
    sigma = np.asarray(sigma, dtype=np.float64).reshape(2)
    if method == "auto":
        work = float(a.counts.sum()) * float(b.counts.sum())
        lo, hi = _bbox(a, b)
        big = max(a.points.shape[1], b.points.shape[1]) > EXACT_SELF_MAX
        method = "grid" if big and work > AUTO_EXACT_LIMIT and _grid_fits(sigma, lo, hi, spacing) else "exact"
    if method == "exact":
        return mmd2_gram(a, b, sigma, self_a=self_a, self_b=self_b)
    lo, hi = _bbox(a, b)
    grid = GridEmbedding(sigma, lo, hi, spacing=spacing)
    ha, hb = grid.deposit(a), grid.deposit(b)
    bb = grid.blur(hb)
    cross = np.asarray(ha @ bb.T)
    if self_a is None:
        self_a = self_terms(a, sigma) if a.points.shape[1] <= EXACT_SELF_MAX else grid.self_terms(ha)
    if self_b is None:
        self_b = (self_terms(b, sigma) if b.points.shape[1] <= EXACT_SELF_MAX
                  else np.einsum("bc,bc->b", hb.toarray(), bb))
    sa, sb = self_a, self_b
    return np.maximum(sa[:, None] + sb[None, :] - 2.0 * cross, 0.0)


class SupportEmbedding:
    """A fixed set of support swarms, ready to be compared with new swarms fast.

    Used for every policy decision: ``mmd2(query)`` gives the squared MMD between
    one swarm and each support swarm.  Small queries are summed exactly; queries
    of ``grid_min_robots`` or more robots use the grid (support swarms are
    deposited and blurred once, the query is deposited in O(n)).
    """

    def __init__(self, support: SwarmBatch, sigma, *, spacing: float = 0.25,
                 margin_sigmas: float = 5.0, grid_min_robots: int = 64):
        self.sigma = np.asarray(sigma, dtype=np.float64).reshape(2)
        self.support = support
        self.spacing = spacing
        self.grid_min_robots = grid_min_robots
        self.self_support = self_terms(support, self.sigma)
        self._cross = _ExactCross(_scaled(support.points, self.sigma), support.counts)
        self._S = len(support)
        self._counts = support.counts.astype(np.float64)
        lo, hi = _bbox(support)
        # Robots farther than the margin from every support robot add less than
        # exp(-margin^2/2) to a cross term, so they are simply left out.
        self.grid = GridEmbedding(self.sigma, lo, hi, spacing=spacing, margin_sigmas=margin_sigmas)
        self._blurred = self.grid.blur(self.grid.deposit(support)).T.copy()  # (cells, S)
        self._grid_lo = self.grid.origin
        self._grid_hi = self.grid.origin + (np.array(self.grid.shape) - 1) * spacing
        self._self_grids: dict = {}

    def mmd2(self, query) -> np.ndarray:
        q = np.asarray(query, dtype=np.float64).reshape(-1, 2)
        if len(q) < self.grid_min_robots:
            return self._exact(q)
        return self._gridded(q)

    def _exact(self, q: np.ndarray) -> np.ndarray:
        x = (q / self.sigma)[None]
        n = np.array([len(q)])
        cross = self._cross.sums(x, n)[0] / (len(q) * self._counts)
        self_q = self_terms(SwarmBatch.single(q), self.sigma)[0]
        return np.maximum(self_q + self.self_support - 2.0 * cross, 0.0)

    def gram(self, batch: SwarmBatch, *, self_query=None) -> np.ndarray:
        """Exact squared MMD between every swarm of ``batch`` and each support swarm, (B, S)."""
        sq = self_terms(batch, self.sigma) if self_query is None else self_query
        cross = self._cross.sums(_scaled(batch.points, self.sigma), batch.counts)
        cross /= batch.counts[:, None].astype(np.float64) * self._counts[None, :]
        return np.maximum(sq[:, None] + self.self_support[None, :] - 2.0 * cross, 0.0)

    def _gridded(self, q: np.ndarray) -> np.ndarray:
        x = q / self.sigma
        n = len(q)
        inside = np.all((x >= self._grid_lo) & (x <= self._grid_hi), axis=1)
        cross = np.zeros(self._S)
        if inside.any():
            g = (x[inside] - self._grid_lo) / self.spacing
            ny = self.grid.shape[1]
            i0 = np.minimum(np.floor(g).astype(np.int64), np.array(self.grid.shape) - 2)
            f = g - i0
            base = i0[:, 0] * ny + i0[:, 1]
            cells = np.concatenate([base, base + ny, base + 1, base + ny + 1])
            wts = np.concatenate([(1 - f[:, 0]) * (1 - f[:, 1]), f[:, 0] * (1 - f[:, 1]),
                                  (1 - f[:, 0]) * f[:, 1], f[:, 0] * f[:, 1]])
            uniq, inv = np.unique(cells, return_inverse=True)
            h = np.bincount(inv, weights=wts) / n
            cross = h @ self._blurred[uniq]
        return np.maximum(self._self_query(q) + self.self_support - 2.0 * cross, 0.0)

    def _self_query(self, q: np.ndarray) -> float:
        lo, hi = q.min(0), q.max(0)
        if not _grid_fits(self.sigma, lo, hi, self.spacing):
            return float(self_terms(SwarmBatch.single(q), self.sigma)[0])
        grid = GridEmbedding(self.sigma, lo, hi, spacing=self.spacing, margin_sigmas=0.0)
        return float(grid.self_terms(grid.deposit(SwarmBatch.single(q)))[0])
