"""Outline fits along rays for many robots at once, compiled with numba.

Refitting every tracked robot on every frame is the tracker's inner loop:
for each robot, 32 rays of 19 samples each, the steepest dark-to-light step
on every ray, and a robust circle through those steps. As numpy array
operations over (robots, rays, samples) it costs tens of microseconds per
call whatever the number of robots, and several calls per fit; compiled, the
same arithmetic runs robot by robot in a few microseconds each, so a frame
with a thousand robots costs what a hundred did.

Samples are board-relative: the refinement image over the board model (at
the detection resolution, ``f`` times coarser), both read bilinearly with
their borders replicated. Touching neighbours may be painted out as bare
board (1): a sample at distance ``t`` along a ray, outside the robot's own
radius, reads 1 where the ray crosses a neighbour's disc.

The functions compile on first use (some twenty seconds of CPU) and cache
the machine code next to this file (``__pycache__``), so later processes
load it in about a second. Importing numba costs a second or two as well:
:mod:`vision.incremental` imports this module on its first refit, so
commands that never track do not pay for it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .robots import _ANG16, _RING_IN, _RING_OUT, RHO

RHO_BOARD = 1.2   # the samples from here out see the board beyond the robot
# Fused multiply-adds only: no fast-math assumption about NaN or infinity,
# which the painted spans use (a fifth off a refit's time, results within
# 1e-12 px).
_FMA = {"contract"}


@njit(cache=True, inline="always")
def _corners(h, w, x, y):
    """The pixel block a bilinear read at (x, y) uses, borders replicated:
    x0, y0, x1, y1 and the weights fx, fy."""
    x = min(max(x, 0.0), w - 1.0)
    y = min(max(y, 0.0), h - 1.0)
    x0 = int(x)
    y0 = int(y)
    return x0, y0, min(x0 + 1, w - 1), min(y0 + 1, h - 1), x - x0, y - y0


@njit(cache=True, inline="always")
def _within(h, w, x, y, reach):
    """Whether every bilinear read within ``reach`` px of (x, y) in an
    ``h`` x ``w`` image has its whole pixel block inside the image."""
    return x - reach >= 0.0 and y - reach >= 0.0 and x + reach < w - 1.0 and y + reach < h - 1.0


@njit(cache=True, inline="always")
def _free(ref, board, f, x, y, reach):
    """:func:`_within` for a board-relative read (:func:`_relative`): the
    refinement image and, unless ``f`` is 0, the board under it."""
    if not _within(ref.shape[0], ref.shape[1], x, y, reach):
        return False
    if f == 0.0:
        return True
    off = 0.5 * (f - 1.0)
    return _within(board.shape[0], board.shape[1], (x - off) / f, (y - off) / f, reach / f + 1e-6)


@njit(cache=True, inline="always")
def _bilinear_free(img, x, y):
    """:func:`_bilinear` where :func:`_within` holds: nothing to clamp
    (the same result; clamping every read was a third of a refit's time)."""
    # unsigned indices: no wrap-around test for negative ones on each read
    x0 = np.uint64(x)
    y0 = np.uint64(y)
    fx = x - np.float64(x0)
    fy = y - np.float64(y0)
    one = np.uint64(1)
    top = img[y0, x0] * (1.0 - fx) + img[y0, x0 + one] * fx
    bot = img[y0 + one, x0] * (1.0 - fx) + img[y0 + one, x0 + one] * fx
    return top * (1.0 - fy) + bot * fy


@njit(cache=True, inline="always")
def _relative_free(ref, board, f, x, y):
    """:func:`_relative` where :func:`_free` holds."""
    if f == 0.0:
        return _bilinear_free(ref, x, y)
    off = 0.5 * (f - 1.0)
    b = _bilinear_free(board, (x - off) / f, (y - off) / f)
    return _bilinear_free(ref, x, y) / max(b, 1e-3)


@njit(cache=True, inline="always")
def _ray_sample(ref, board, f, free, x0, y0, c, s, t, t_in, t_out):
    """The board-relative sample ``t`` px along (c, s) from (x0, y0): bare
    board (1) inside the painted span [t_in, t_out], else read clamped or,
    where :func:`_free` holds for the whole read, not."""
    if t_in <= t <= t_out:
        return 1.0
    if free:
        return _relative_free(ref, board, f, x0 + c * t, y0 + s * t)
    return _relative(ref, board, f, x0 + c * t, y0 + s * t)


@njit(cache=True, inline="always")
def _bilinear(img, x, y):
    x0, y0, x1, y1, fx, fy = _corners(img.shape[0], img.shape[1], x, y)
    top = img[y0, x0] * (1.0 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1.0 - fx) + img[y1, x1] * fx
    return top * (1.0 - fy) + bot * fy


@njit(cache=True, inline="always")
def _brightest_free(colour, x, y):
    """:func:`_brightest` where :func:`_within` holds."""
    x0 = np.uint64(x)
    y0 = np.uint64(y)
    fx = x - np.float64(x0)
    fy = y - np.float64(y0)
    one = np.uint64(1)
    best = -math.inf
    for ch in range(colour.shape[2]):
        top = colour[y0, x0, ch] * (1.0 - fx) + colour[y0, x0 + one, ch] * fx
        bot = colour[y0 + one, x0, ch] * (1.0 - fx) + colour[y0 + one, x0 + one, ch] * fx
        best = max(best, top * (1.0 - fy) + bot * fy)
    return best


@njit(cache=True, inline="always")
def _bilinear_channel(img, ch, x0, y0, x1, y1, fx, fy):
    top = img[y0, x0, ch] * (1.0 - fx) + img[y0, x1, ch] * fx
    bot = img[y1, x0, ch] * (1.0 - fx) + img[y1, x1, ch] * fx
    return top * (1.0 - fy) + bot * fy


@njit(cache=True, inline="always")
def _relative(ref, board, f, x, y):
    """Board-relative sample at (x, y): ``ref`` over ``board`` (``f`` times
    coarser), or ``ref`` itself when it is already relative (``f`` = 0)."""
    if f == 0.0:
        return _bilinear(ref, x, y)
    off = 0.5 * (f - 1.0)
    b = _bilinear(board, (x - off) / f, (y - off) / f)
    return _bilinear(ref, x, y) / max(b, 1e-3)


@njit(cache=True, inline="always")
def _painted_span(q, i, x, y, c, s, r2):
    """Where a ray from (x, y) along (c, s) runs through robot i's
    neighbours' discs: [t_in, t_out] (empty when t_in > t_out)."""
    t_in = math.inf
    t_out = -math.inf
    for m in range(q.shape[1]):
        dx = q[i, m, 0] - x
        dy = q[i, m, 1] - y
        along = dx * c + dy * s
        h2 = r2 - (dx * dx + dy * dy - along * along)
        if h2 > 0.0:
            h = math.sqrt(h2)
            # Only discs ahead: the ray's line runs on behind its start
            # through the neighbour opposite, which must not paint this side.
            if along + h > 0.0:
                t_in = min(t_in, along - h)
                t_out = max(t_out, along + h)
    return t_in, t_out


@njit(cache=True, inline="always")
def _fit_circle(e, use, ca, sa):
    """Weighted least squares of e_k = r + dx cos_k + dy sin_k (Cramer's
    rule on the 3 x 3 normal equations). Returns dx, dy, r, ok."""
    S1 = Sc = Ss = Scc = Scs = Sss = be = bc = bs = 0.0
    for k in range(e.shape[0]):
        if use[k]:
            c = ca[k]
            s = sa[k]
            S1 += 1.0
            Sc += c
            Ss += s
            Scc += c * c
            Scs += c * s
            Sss += s * s
            be += e[k]
            bc += e[k] * c
            bs += e[k] * s
    c00 = Scc * Sss - Scs * Scs
    c01 = Scs * Ss - Sc * Sss
    c02 = Sc * Scs - Scc * Ss
    det = S1 * c00 + Sc * c01 + Ss * c02
    if not det > 1e-6 * max(S1, 1.0) ** 3:
        return 0.0, 0.0, 0.0, False
    c11 = S1 * Sss - Ss * Ss
    c12 = Sc * Ss - S1 * Scs
    c22 = S1 * Scc - Sc * Sc
    r = (c00 * be + c01 * bc + c02 * bs) / det
    dx = (c01 * be + c11 * bc + c12 * bs) / det
    dy = (c02 * be + c12 * bc + c22 * bs) / det
    return dx, dy, r, True


@njit(cache=True, inline="always")
def _sample_rays(ref, board, f, q, i, x0, y0, r, r2, ca, sa, t0, step, P):
    """Board-relative samples P[k, j] at t0[k] + j * step px along ray k
    from (x0, y0); robot i's neighbours painted out, never inside its own
    radius ``r`` (a neighbour predicted too close must not wipe the robot
    out). Returns the mean of
    the samples from RHO_BOARD radii out (the board beyond the robot)."""
    tsum = 0.0
    tcnt = 0
    reach = 0.0
    for k in range(P.shape[0]):
        reach = max(reach, abs(t0[k]) + (P.shape[1] - 1) * step)
    free = _free(ref, board, f, x0, y0, reach)
    for k in range(P.shape[0]):
        t_in, t_out = _painted_span(q, i, x0, y0, ca[k], sa[k], r2)
        t_in = max(t_in, r)
        for j in range(P.shape[1]):
            t = t0[k] + j * step
            v = _ray_sample(ref, board, f, free, x0, y0, ca[k], sa[k], t, t_in, t_out)
            P[k, j] = v
            if t >= RHO_BOARD * r - 1e-9:
                tsum += v
                tcnt += 1
    return tsum / max(tcnt, 1)


@njit(cache=True, inline="always")
def _edge_steps(P, t0, step, cap, e, hgt):
    """The steepest dark-to-light step over two samples along each ray,
    with samples above ``cap`` clipped (a lit LED, glare, a glossy
    battery): distance e[k] px (sub-sample, by a parabola through the
    steps around it) and height hgt[k]."""
    J = P.shape[1]
    for k in range(P.shape[0]):
        best = -math.inf
        jb = 0
        for j in range(J - 2):
            d = min(P[k, j + 2], cap) - min(P[k, j], cap)
            if d > best:
                best = d
                jb = j
        jl = max(jb - 1, 0)
        jr = min(jb + 1, J - 3)
        dl = min(P[k, jl + 2], cap) - min(P[k, jl], cap)
        dr = min(P[k, jr + 2], cap) - min(P[k, jr], cap)
        den = dl - 2.0 * best + dr
        off = 0.5 * (dl - dr) / den if den < 0.0 else 0.0
        off = min(max(off, -0.5), 0.5)
        e[k] = t0[k] + (jb + 1 + off) * step
        hgt[k] = best


@njit(cache=True, inline="always")
def _robust_fit(e, hgt, ca, sa, r, tolerances, min_rays, valid, use):
    """The circle through the ray edges: rays whose step is weak (a
    touching neighbour, a shadow) left out, then refitted with only the
    rays within each tolerance of the last fit. Returns dx, dy, radius,
    ok, inlier count."""
    rays = e.shape[0]
    # Rays into a touching neighbour or its shadow show a weak step, or none.
    hmax = np.sort(hgt)[(3 * rays) // 4]
    for k in range(rays):
        valid[k] = hgt[k] > 0.35 * hmax
        use[k] = valid[k]
    for tol in tolerances:
        dx, dy, rr, ok = _fit_circle(e, use, ca, sa)
        rr = min(max(rr, 0.75 * r), 1.25 * r)
        band = max(tol * r, 0.6)
        for k in range(rays):
            use[k] = valid[k] and abs(e[k] - (rr + dx * ca[k] + dy * sa[k])) < band
    dx, dy, rr, ok = _fit_circle(e, use, ca, sa)
    n_in = 0
    for k in range(rays):
        n_in += use[k]
    lim = 0.75 * r
    ok = ok and n_in >= min_rays and abs(dx) < lim and abs(dy) < lim and abs(rr - r) < 0.25 * r
    return dx, dy, rr, ok, n_in


@njit(cache=True, error_model="numpy", fastmath=_FMA)
def _fit_outlines(ref, board, f, uv, radius, q, r_paint, rays, rho, min_rays, tolerances, tolerances2, reread_from):
    n = uv.shape[0]
    J = rho.shape[0]
    out = uv.copy()
    good = np.zeros(n, np.bool_)
    rfit = np.full(n, np.nan)
    inl = np.zeros(n)
    ca = np.empty(rays)
    sa = np.empty(rays)
    for k in range(rays):
        ca[k] = math.cos(k * 2.0 * math.pi / rays)
        sa[k] = math.sin(k * 2.0 * math.pi / rays)
    P = np.empty((rays, J))
    t0 = np.empty(rays)
    e = np.empty(rays)
    hgt = np.empty(rays)
    valid = np.zeros(rays, np.bool_)
    use = np.zeros(rays, np.bool_)
    r2 = r_paint * r_paint
    for i in range(n):
        x0 = uv[i, 0]
        y0 = uv[i, 1]
        r = radius[i]
        step = r * (rho[J - 1] - rho[0]) / (J - 1)
        t0[:] = r * rho[0]
        cap = 1.05 * max(_sample_rays(ref, board, f, q, i, x0, y0, r, r2, ca, sa, t0, step, P), 1.0)
        _edge_steps(P, t0, step, cap, e, hgt)
        dx, dy, rr, ok, n_in = _robust_fit(e, hgt, ca, sa, r, tolerances, min_rays, valid, use)
        alone = True
        for m in range(q.shape[1]):
            alone = alone and q[i, m, 0] > 1e8
        if ok and len(tolerances2) and (not alone or dx * dx + dy * dy > (reread_from * r) ** 2):
            # Read the edges once more from the new centre, as the full
            # search does (a centre off by d sees the outline d^2 / 4R too
            # close on average, which moves it where some rays are out).
            # A robot with no neighbour painted, from a start closer than
            # ``reread_from`` radii, is read once: that is under 0.03 px,
            # not worth half the fit's cost. Next to a painted neighbour the
            # paint starts no nearer than the start's own radius, so a ray
            # towards a neighbour the start leans on shows its edge too far
            # out: read once, the packed cluster is 0.70 mm rms, not 0.60.
            _sample_rays(ref, board, f, q, i, x0 + dx, y0 + dy, r, r2, ca, sa, t0, step, P)
            _edge_steps(P, t0, step, cap, e, hgt)
            dx2, dy2, rr, ok, n_in = _robust_fit(e, hgt, ca, sa, r, tolerances2, min_rays, valid, use)
            dx += dx2
            dy += dy2
        inl[i] = n_in / rays
        if ok:
            good[i] = True
            out[i, 0] = x0 + dx
            out[i, 1] = y0 + dy
            rfit[i] = rr
    return out, good, rfit, inl


def fit_outlines(ref: np.ndarray, board: np.ndarray, f: int, uv: np.ndarray, radius: np.ndarray,
                 neighbours: np.ndarray | None = None, r_paint: float = 0.0, rays: int = 32,
                 min_rays: int = 6, tolerances=(0.3, 0.15, 0.08), reread=(0.15, 0.08),
                 reread_from: float = 0.0):
    """One robust circle fit to the outer edge seen from ``uv``, per robot.

    Along each ray the edge is the steepest dark-to-light step of the
    board-relative samples (sub-sample, by a parabola through the steps
    around it); rays whose step is weak (under 0.35 of the upper quartile:
    a touching neighbour, a shadow) are left out, then the circle is
    refitted with only the rays within ``tolerances`` of it.

    Parameters
    ----------
    ref : (H, W) uint8 or float32
        Refinement image, grey; or board-relative already (``board`` None).
    board : (h, w) float32 or None
        Board model at the detection resolution (``f`` times coarser).
    f : int
        Refinement pixels per detection pixel.
    uv : (N, 2) float
        Starting centres, refinement px.
    radius : (N,) float
        Expected radii, refinement px.
    neighbours : (N, M, 2) float, optional
        Centres (refinement px) of each robot's neighbours, painted out as
        bare board; far away (1e9) where a robot has fewer than M.
    r_paint : float
        Radius of the painted discs, refinement px.
    rays : int
        Rays per robot.
    min_rays : int
        Fewest rays on the circle for a fit.
    tolerances : tuple of float
        Inlier bands of the reweighting passes, fractions of the radius.
    reread : tuple of float
        Inlier bands of the second reading, from the fitted centre; empty
        for one reading only.
    reread_from : float
        A robot with no neighbour painted is read a second time only where
        the first fit moved its centre more than this many radii from
        ``uv`` (0: always); one with neighbours always is.

    Returns
    -------
    uv : (N, 2) float
        Fitted centres (the start where the fit failed), refinement px.
    fitted : (N,) bool
    radius_fit : (N,) float
        Fitted radius, refinement px; NaN where not fitted.
    inliers : (N,) float
        Fraction of the rays whose edge lies on the fitted circle.
    """
    uv = np.ascontiguousarray(uv, np.float64).reshape(-1, 2)
    q = _neighbour_array(neighbours, len(uv))
    ref, board, f = _images(ref, board, f)
    return _fit_outlines(ref, board, f, uv, np.ascontiguousarray(radius, np.float64), q, float(r_paint),
                         int(rays), RHO, int(min_rays), np.asarray(tolerances, np.float64),
                         np.asarray(reread, np.float64), float(reread_from))


@njit(cache=True, inline="always")
def _ring_stat(inner, outer, a, b):
    """1 - median(inner) / max(upper quartile(outer), 1) over 16 angles."""
    a[:] = np.sort(inner)
    b[:] = np.sort(outer)
    ring = 0.5 * (a[7] + a[8])
    bd = max(b[11] + 0.25 * (b[12] - b[11]), 1.0)
    return 1.0 - ring / max(bd, 1e-3)


@njit(cache=True, error_model="numpy", fastmath=_FMA)
def _ring_contrast(ref, board, f, colour, use_colour, uv, radius, q, r_paint, ring_in, ring_out, angles):
    # use_colour (N,): which robots the colour check is made for
    n = uv.shape[0]
    A = angles.shape[0]
    out = np.zeros(n)
    inner = np.empty(A)
    outer = np.empty(A)
    cin = np.empty(A)
    cout = np.empty(A)
    a = np.empty(A)
    b = np.empty(A)
    ca = np.cos(angles)
    sa = np.sin(angles)
    r2 = r_paint * r_paint
    for i in range(n):
        x0 = uv[i, 0]
        y0 = uv[i, 1]
        r = radius[i]
        reach = r * max(ring_in.max(), ring_out.max())
        free = _free(ref, board, f, x0, y0, reach)
        cfree = _within(colour.shape[0], colour.shape[1], x0, y0, reach)
        for k in range(A):
            c = ca[k]
            s = sa[k]
            t_in, t_out = _painted_span(q, i, x0, y0, c, s, r2)
            t_in = max(t_in, r)
            lo = math.inf
            for j in range(ring_in.shape[0]):
                v = _ray_sample(ref, board, f, free, x0, y0, c, s, r * ring_in[j], t_in, t_out)
                lo = min(lo, v)
            hi = -math.inf
            for j in range(ring_out.shape[0]):
                v = _ray_sample(ref, board, f, free, x0, y0, c, s, r * ring_out[j], t_in, t_out)
                hi = max(hi, v)
            inner[k] = lo
            outer[k] = hi
            if use_colour[i]:
                lo = math.inf
                for j in range(ring_in.shape[0]):
                    t = r * ring_in[j]
                    x = x0 + c * t
                    y = y0 + s * t
                    lo = min(lo, _brightest_free(colour, x, y) if cfree else _brightest(colour, x, y))
                hi = -math.inf
                for j in range(ring_out.shape[0]):
                    t = r * ring_out[j]
                    x = x0 + c * t
                    y = y0 + s * t
                    hi = max(hi, _brightest_free(colour, x, y) if cfree else _brightest(colour, x, y))
                cin[k] = lo
                cout[k] = hi
        con = _ring_stat(inner, outer, a, b)
        if use_colour[i]:
            con = min(con, _ring_stat(cin, cout, a, b))
        out[i] = con
    return out


@njit(cache=True, inline="always")
def _brightest(colour, x, y):
    """The brightest channel of a colour image at (x, y), each read bilinearly."""
    x0, y0, x1, y1, fx, fy = _corners(colour.shape[0], colour.shape[1], x, y)
    best = -math.inf
    for ch in range(colour.shape[2]):
        best = max(best, _bilinear_channel(colour, ch, x0, y0, x1, y1, fx, fy))
    return best


def ring_contrast(ref: np.ndarray, board: np.ndarray, f: int, colour: np.ndarray | None, uv: np.ndarray,
                  radius: np.ndarray, neighbours: np.ndarray | None = None, r_paint: float = 0.0,
                  colour_for: np.ndarray | None = None) -> np.ndarray:
    """The PCB annulus against the board around it, the smaller of two
    contrasts: in the board-relative samples (neighbours painted out) and,
    with a colour image, in its brightest channel (the PCB is black in
    every channel; a drawn digit or a coloured mark is not). The statistics
    of :func:`vision.robots.ring_contrast` and
    :func:`vision.robots.black_contrast`.

    Parameters
    ----------
    ref, board, f, uv, radius, neighbours, r_paint
        As :func:`fit_outlines`.
    colour : (H, W, 3) uint8 or None
        The refinement image in colour.
    colour_for : (N,) bool, optional
        The robots the colour check is made for (default: all).

    Returns
    -------
    (N,) float
        Contrast, 0..1 (about 0.6-0.8 on a Kilobot, near 0 on bare board).
    """
    uv = np.ascontiguousarray(uv, np.float64).reshape(-1, 2)
    q = _neighbour_array(neighbours, len(uv))
    has_colour = colour is not None and colour.ndim == 3
    col = np.ascontiguousarray(colour) if has_colour else np.zeros((1, 1, 1), np.uint8)
    use_colour = np.full(len(uv), has_colour) if colour_for is None or not has_colour else \
        np.asarray(colour_for, np.bool_).reshape(len(uv))
    ref, board, f = _images(ref, board, f)
    return _ring_contrast(ref, board, f, col, use_colour, uv,
                          np.ascontiguousarray(radius, np.float64), q, float(r_paint), _RING_IN, _RING_OUT, _ANG16)


def _images(ref: np.ndarray, board: np.ndarray | None, f: int):
    """The kernels' image arguments: uint8 or float32 images (one compiled
    version each), and f = 0 for a ``ref`` that is board-relative already
    (``board`` None)."""
    ref = np.ascontiguousarray(ref)
    if ref.dtype not in (np.uint8, np.float32):
        ref = ref.astype(np.float32)
    if board is None:
        return ref, np.ones((1, 1), np.float32), 0.0
    return ref, np.ascontiguousarray(board, np.float32), float(f)


def _neighbour_array(neighbours, n: int) -> np.ndarray:
    if neighbours is None or np.asarray(neighbours).size == 0:
        return np.zeros((n, 0, 2))
    return np.ascontiguousarray(neighbours, np.float64)


@njit(cache=True, error_model="numpy", fastmath=_FMA)
def _led_directions(colour, uv, radius, offset, min_level, samples):
    n = uv.shape[0]
    out = np.full((n, 2), np.nan)
    ca = np.empty(samples)
    sa = np.empty(samples)
    for k in range(samples):
        ca[k] = math.cos(k * 2.0 * math.pi / samples)
        sa[k] = math.sin(k * 2.0 * math.pi / samples)
    chroma = np.empty(samples)
    bright = np.empty(samples)
    level = np.empty(samples)
    h, w = colour.shape[0], colour.shape[1]
    for i in range(n):
        r = offset * radius[i]
        for k in range(samples):
            x0, y0, x1, y1, fx, fy = _corners(h, w, uv[i, 0] + r * ca[k], uv[i, 1] + r * sa[k])
            hi = -math.inf
            lo = math.inf
            for ch in range(colour.shape[2]):
                # Whole grey levels, as the camera delivers them.
                v = math.floor(_bilinear_channel(colour, ch, x0, y0, x1, y1, fx, fy) + 0.5)
                hi = max(hi, v)
                lo = min(lo, v)
            chroma[k] = hi - lo
            bright[k] = hi
        # The LED covers a few of the samples: the median is the ring's own level.
        mc = np.median(chroma)
        mb = np.median(bright)
        kb = 0
        for k in range(samples):
            level[k] = max(chroma[k] - mc, bright[k] - mb - 20.0)
            if level[k] > level[kb]:
                kb = k
        peak = level[kb]
        if peak < min_level:
            continue
        # Circular mean of the samples around the peak (the LED spans a few samples).
        vx = 0.0
        vy = 0.0
        for d in range(-3, 4):
            k = (kb + d) % samples
            wk = max(level[k] - 0.4 * peak, 0.0)
            vx += wk * ca[k]
            vy += wk * sa[k]
        norm = math.hypot(vx, vy)
        if norm > 0.0:
            out[i, 0] = vx / norm
            out[i, 1] = vy / norm
    return out


def led_directions(colour: np.ndarray, uv: np.ndarray, radius: np.ndarray, offset: float, min_level: float,
                   samples: int = 32) -> np.ndarray:
    """Unit vectors (N, 2) from each centre towards its lit LED, NaN where
    none is lit: the samples on the circle of ``offset`` radii where the
    chroma (a coloured LED) or the brightness (a white one) stands out most
    above the circle's median, by at least ``min_level`` grey levels
    (:func:`vision.robots.led_directions`)."""
    uv = np.ascontiguousarray(uv, np.float64).reshape(-1, 2)
    return _led_directions(np.ascontiguousarray(colour), uv, np.ascontiguousarray(radius, np.float64),
                           float(offset), float(min_level), int(samples))
