"""The gaussian spot's trimmed least-squares fit, compiled with numba.

``ln(g - 1) = c0 + c1 x + c2 y + c3 (x^2 + y^2)`` over a few thousand light
cells, weighted, refitted up to three times with the cells that disagree
dropped. As numpy array operations each refit is a dozen passes over the
cells and as many temporaries; compiled, it is one pass for the normal
equations and one for the residuals.

Also the spot's exponent ``-2 (d / r)^2`` over a float32 grid of table
points, in numpy's float32 steps (the distance rounded from its float64
root, as glibc's hypotf gives it), in one pass instead of eight.

Compiles on first use (a few seconds of CPU) and caches the machine code
next to this file; :mod:`vision.light` imports it on its first gaussian fit.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _solve(M, b, k):
    """Solve the k x k system M c = b by Gaussian elimination with partial
    pivoting (M and b are overwritten). Returns (c, ok): ok False when M is
    singular."""
    c = np.zeros(4)
    for col in range(k):
        piv = col
        big = abs(M[col, col])
        for r in range(col + 1, k):
            if abs(M[r, col]) > big:
                big = abs(M[r, col])
                piv = r
        if big == 0.0 or not math.isfinite(big):
            return c, False
        if piv != col:
            for j in range(k):
                M[col, j], M[piv, j] = M[piv, j], M[col, j]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, k):
            f = M[r, col] / M[col, col]
            for j in range(col, k):
                M[r, j] -= f * M[col, j]
            b[r] -= f * b[col]
    for r in range(k - 1, -1, -1):
        s = b[r]
        for j in range(r + 1, k):
            s -= M[r, j] * c[j]
        c[r] = s / M[r, r]
    return c, True


# Reassociation lets the sums over cells run in vector lanes (rounding of
# the last bits only); no other fast-math flag: NaN marks a free curvature.
@njit(cache=True, fastmath={"reassoc", "contract"}, error_model="numpy")
def gaussian_fit(p, e, wx, c3, iters):
    """Trimmed weighted least squares of ``ln e = c0 + c1 x + c2 y + c3 r2``
    in coordinates centred on the samples' e-weighted mean.

    Parameters
    ----------
    p : (N, 2) float64
        Sample positions, table metres.
    e : (N,) float64
        The lamp's excess gain there (> 0).
    wx : (N,) float64
        Extra sample weights (multiplying ``e^2``: var(ln e) ~ sigma^2 / e^2).
    c3 : float
        The held curvature ``-2 / radius^2`` in 1/m^2, NaN to fit it.
    iters : int
        Refits at most; after each, cells off by more than 0.05 and by more
        than 3 rms or 4.5 median weighted residuals are dropped.

    Returns
    -------
    status : int
        0 fitted; 1 the curvature came out non-negative (no spot); 2 fewer
        than three cells per parameter were left; 3 a singular system.
    c : (4,) float64
        c0, c1, c2 and the curvature (the held one when given), centred.
    o : (2,) float64
        The centre of the coordinates, table metres.
    n : int
        Cells kept after the last cut.
    rms : float
        Weighted rms residual of the last fit.
    """
    n = e.shape[0]
    k = 4 if math.isnan(c3) else 3
    se = 0.0
    ox = 0.0
    oy = 0.0
    for i in range(n):
        se += e[i]
        ox += e[i] * p[i, 0]
        oy += e[i] * p[i, 1]
    o = np.array([ox / se, oy / se])
    qx = np.empty(n)
    qy = np.empty(n)
    t = np.empty(n)
    w = np.empty(n)
    sq = np.empty(n)   # sqrt(w): the residuals' weights in the median test
    for i in range(n):
        qx[i] = p[i, 0] - o[0]
        qy[i] = p[i, 1] - o[1]
        t[i] = math.log(e[i])
        if k == 3:
            t[i] -= c3 * (qx[i] * qx[i] + qy[i] * qy[i])
        w[i] = e[i] * e[i] * wx[i]
        sq[i] = math.sqrt(w[i])
    keep = np.ones(n, np.bool_)
    nk = n
    z = np.empty(n)
    res = np.empty(n)
    c = np.zeros(4)
    rms = 0.0
    for _ in range(iters):
        # The normal equations, in scalars (the sums stay in registers).
        s0 = s1 = s2 = s11 = s12 = s22 = s3 = s13 = s23 = s33 = 0.0
        b0 = b1 = b2 = b3 = 0.0
        for i in range(n):
            if not keep[i]:
                continue
            wi = w[i]
            a1, a2 = qx[i], qy[i]
            a3 = a1 * a1 + a2 * a2
            wt = wi * t[i]
            w1, w2, w3 = wi * a1, wi * a2, wi * a3
            s0 += wi
            s1 += w1
            s2 += w2
            s11 += w1 * a1
            s12 += w1 * a2
            s22 += w2 * a2
            s3 += w3
            s13 += w1 * a3
            s23 += w2 * a3
            s33 += w3 * a3
            b0 += wt
            b1 += wt * a1
            b2 += wt * a2
            b3 += wt * a3
        M = np.array([[s0, s1, s2, s3], [s1, s11, s12, s13], [s2, s12, s22, s23], [s3, s13, s23, s33]])
        b = np.array([b0, b1, b2, b3])
        c, ok = _solve(M, b, k)
        if not ok:
            return 3, c, o, nk, rms
        cc3 = c[3] if k == 4 else c3
        c[3] = cc3
        if cc3 >= 0:
            return 1, c, o, nk, rms
        c0, c1, c2 = c[0], c[1], c[2]
        d3 = cc3 if k == 4 else 0.0   # a held curvature is in t already
        sw = 0.0
        swr = 0.0
        for i in range(n):
            if keep[i]:
                r_ = t[i] - (c0 + c1 * qx[i] + c2 * qy[i] + d3 * (qx[i] * qx[i] + qy[i] * qy[i]))
                res[i] = r_
                sw += w[i]
                swr += w[i] * r_ * r_
        rms = math.sqrt(swr / sw)
        s = 1.0 / math.sqrt(sw / nk)
        m = 0
        for i in range(n):
            if keep[i]:
                z[m] = abs(res[i]) * sq[i] * s
                m += 1
        med = np.median(z[:m])
        dropped = 0
        for i in range(n):
            if keep[i]:
                a = abs(res[i])
                if not (a < 0.05 or (a < 3.0 * rms and a * sq[i] * s < 4.5 * med)):
                    keep[i] = False
                    dropped += 1
        if dropped == 0:
            break
        nk -= dropped
        if nk < 3 * k:
            return 2, c, o, nk, rms
    return 0, c, o, nk, rms


@njit(cache=True, error_model="numpy")
def gaussian_exponent(xy, fx, fy, r):
    """``-2 (d / r)^2`` in float32 for table points ``xy`` (H, W, 2) float32,
    d their distance from (fx, fy), metres; ``r`` the 1/e^2 radius."""
    h, w = xy.shape[0], xy.shape[1]
    out = np.empty((h, w), np.float32)
    cx, cy, rr, m2 = np.float32(fx), np.float32(fy), np.float32(r), np.float32(-2.0)
    for i in range(h):
        for j in range(w):
            dx = np.float64(xy[i, j, 0] - cx)
            dy = np.float64(xy[i, j, 1] - cy)
            q = np.float32(math.sqrt(dx * dx + dy * dy)) / rr
            out[i, j] = (q * q) * m2
    return out
