"""The running board update's per-pixel blend, compiled.

One pass over a band of the detection image: the lamp divided out, the
bare-board test, the blend. The arithmetic is numpy's, in the same float32
and float64 steps, so the board comes out bit for bit as the array version
gives it, without its dozen temporaries. Compiles on first use and caches
next to this file.
"""
from __future__ import annotations

import numpy as np
from numba import njit


# error_model="numpy": a division is a plain IEEE division (no zero check), as in numpy.
@njit(cache=True, error_model="numpy")
def blend_band(board, grey, gain, exclude, guess, has_guess, rate):
    """Blend bare-board pixels of ``grey`` into ``board`` in place.

    Parameters
    ----------
    board : (h, w) float32
        The board model's rows, grey levels; updated in place.
    grey : (h, w) float32
        This frame's detection grey of those rows.
    gain : (h, w) float32
        The fitted lamp gain at each pixel.
    exclude : (h, w) uint8
        Non-zero near robots and parts.
    guess : (h, w) bool
        Painted-in pixels (read when ``has_guess``); cleared where blended.
    has_guess : bool
        Whether ``guess`` holds the painted-in pixels.
    rate : float32
        Blend factor for pixels that are not a guess (a guess is replaced).
    """
    h, w = board.shape
    one = np.float32(1.0)
    lim = np.float32(0.12)
    # Straight-line arithmetic and unconditional stores: the loops vectorise.
    if has_guess:
        for i in range(h):
            for j in range(w):
                g = grey[i, j]
                e = g / gain[i, j]
                b = board[i, j]
                off = np.float64(abs(e / b - one))
                gs = guess[i, j]
                # A guess may be far off: its limit is wider (compared in
                # float64, as numpy compares against an array of limits).
                ok = (off < (0.5 if gs else 0.12)) & (g < 245) & (exclude[i, j] == 0)
                r = one if gs else rate
                board[i, j] = b + r * (e - b) if ok else b
                guess[i, j] = gs & (not ok)
    else:
        for i in range(h):
            for j in range(w):
                g = grey[i, j]
                e = g / gain[i, j]
                b = board[i, j]
                ok = (abs(e / b - one) < lim) & (g < 245) & (exclude[i, j] == 0)
                board[i, j] = b + rate * (e - b) if ok else b
