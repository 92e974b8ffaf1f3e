"""The static board as the camera sees it without robots, parts or the lamp.

Room light, vignetting, glare, board smudges and the clutter at the board's
edges do not move; once known, ``frame / board`` is 1 on bare board, the
lamp's gain where the light spot falls, and well below 1 on robots and
shadows. The model lives at the detection resolution (and a coarser copy for
the light fit).

Where it comes from:
- ``learn(images)``: reference frames taken at start-up (best with the lamp
  off, as a lab does): their per-pixel median, with the robots found in them
  painted over from the surrounding board (cv2.inpaint), so robots standing
  still at start-up do not become part of the board.
- bootstrap: the first processed frame, the same way, when nothing was
  learned (a lamp that is on then is taken as board until it moves).
- ``update``: a slow running average over pixels that read as bare board
  (not near a tracked robot or part, not clipped), after dividing out the
  fitted lamp gain, so the model follows slow changes in room light. What
  was painted in at start-up is only a guess (it misses a glare peak under a
  robot, or the rim of a robot's shadow that reached past the mask, by a few
  per cent: as much as the lamp's gain on a spot's far flank); the first
  clean sight of such a pixel replaces it outright.
"""
from __future__ import annotations

import cv2
import numpy as np


# The room light's trend under a robot: the light-grid board blurred by a
# gaussian of 3 cells (OpenCV's kernel for float images: 2 * round(4 sigma) + 1 taps).
_SMOOTH_SIGMA = 3.0
_SMOOTH_RADIUS = int(round(4 * _SMOOTH_SIGMA))


def halve(img: np.ndarray, times: int = 1) -> np.ndarray:
    """Downscale by 2**times; each halving averages 2 x 2 blocks exactly
    (INTER_LINEAR at exactly one half samples the block centre)."""
    for _ in range(times):
        h, w = img.shape[:2]
        img = cv2.resize(img, (w // 2, h // 2), interpolation=cv2.INTER_LINEAR)
    return img


class BackgroundModel:
    def __init__(self, det_shape: tuple[int, int], light_halvings: int, rate: float = 0.05):
        self.det_shape = det_shape            # (h, w) of the detection image
        self.light_halvings = light_halvings  # detection image -> light grid
        self.rate = rate
        self.board: np.ndarray | None = None  # float32 (h, w), grey levels
        self.light_board: np.ndarray | None = None
        self.smooth_board: np.ndarray | None = None  # light grid, blurred: the room light's trend
        self.source = "none"                  # "learned", "bootstrap" or "none"
        # Pixels painted in from the board around them (under robots and
        # parts at start-up): a guess that misses the room light's curvature
        # (a glare peak, the rim of a shadow), replaced at first clean sight.
        self.guess: np.ndarray | None = None
        self.light_guess: np.ndarray | None = None   # light grid: the painted-in share of each cell
        self.version = 0                      # counts changes of the model (set, updates)
        self.updates = 0

    @property
    def ready(self) -> bool:
        return self.board is not None

    def set(self, board: np.ndarray, source: str, guess: np.ndarray | None = None):
        board = np.asarray(board, np.float32)
        if board.shape != self.det_shape:
            raise ValueError(f"background is {board.shape}, detection image is {self.det_shape}")
        self.board = np.maximum(board, 1.0)
        if guess is not None and np.shape(guess) != self.det_shape:
            raise ValueError(f"painted-in mask is {np.shape(guess)}, detection image is {self.det_shape}")
        self.guess = None if guess is None else np.asarray(guess, bool).copy()
        self._derive()
        self.source = source
        # The compiled blend loads now (milliseconds from its cache), not on
        # the running loop's first update.
        from .blend import blend_band
        one = np.ones((1, 1), np.float32)
        blend_band(one.copy(), one, one, np.zeros((1, 1), np.uint8), np.zeros((1, 1), bool), True, np.float32(0.0))

    def _derive(self, rows: slice | None = None):
        """The light-grid copies of the board, whole or (``rows``: the
        detection rows that changed) only where those rows reach."""
        self.version += 1
        s = 2 ** self.light_halvings
        # Halvings of an odd height resample rather than average blocks:
        # then every cell moves a little and the whole copy is redone.
        if rows is None or self.light_board is None or self.det_shape[0] % s:
            self.light_board = halve(self.board, self.light_halvings)
            self.smooth_board = cv2.GaussianBlur(self.light_board, (0, 0), _SMOOTH_SIGMA)
            self.light_guess = None if self.guess is None else halve(self.guess.astype(np.float32),
                                                                     self.light_halvings)
            return
        # Each light cell is the mean of its own block of detection pixels,
        # each smoothed cell reads the light cells within the blur's reach:
        # only those are redone, on slices wide enough that every kept row
        # sees what it sees in the whole image (or the same image border).
        lh = self.light_board.shape[0]
        r0, r1, _ = rows.indices(self.det_shape[0])
        a, b = r0 // s, min(-(-r1 // s), lh)
        if a >= b:
            return
        self.light_board[a:b] = halve(self.board[a * s:b * s], self.light_halvings)
        if self.light_guess is not None:
            self.light_guess[a:b] = halve(self.guess[a * s:b * s].astype(np.float32), self.light_halvings)
        reach = _SMOOTH_RADIUS
        o0, o1 = max(a - reach, 0), min(b + reach, lh)
        i0, i1 = max(o0 - reach, 0), min(o1 + reach, lh)
        self.smooth_board[o0:o1] = cv2.GaussianBlur(self.light_board[i0:i1], (0, 0), _SMOOTH_SIGMA)[o0 - i0:o1 - i0]

    @staticmethod
    def from_images(greys: list[np.ndarray], object_mask: np.ndarray | None) -> np.ndarray:
        """Median of detection-scale grey frames with ``object_mask`` (uint8,
        non-zero over robots and parts) filled in from the board around it."""
        stack = np.stack([np.asarray(g, np.uint8) for g in greys])
        med = stack[0] if len(stack) == 1 else np.median(stack, axis=0).astype(np.uint8)
        if object_mask is not None and object_mask.any():
            med = cv2.inpaint(med, object_mask.astype(np.uint8), 3, cv2.INPAINT_TELEA)
        return med.astype(np.float32)

    def normalise(self, grey_det: np.ndarray) -> np.ndarray:
        """grey / board at the detection resolution (float32)."""
        return cv2.divide(grey_det, self.board, dtype=cv2.CV_32F)

    def update(self, grey_det: np.ndarray, gain_det: np.ndarray | float, exclude: np.ndarray | None,
               rows: slice = slice(None)):
        """Blend bare-board pixels of this frame (or of its ``rows``) into the model.

        ``grey_det``: the detection-scale grey of those rows; ``gain_det``:
        the fitted lamp gain at each of its pixels (or a scalar); ``exclude``:
        uint8/bool, non-zero near robots and parts."""
        from .blend import blend_band   # compiled: numba loads with the first update
        g = np.ascontiguousarray(grey_det, np.float32)
        gain = np.ascontiguousarray(np.broadcast_to(np.float32(gain_det), g.shape) if np.ndim(gain_det) == 0
                                    else gain_det, np.float32)
        b = self.board[rows]
        ex = np.zeros(g.shape, np.uint8) if exclude is None else np.ascontiguousarray(np.asarray(exclude) != 0).view(np.uint8)
        gs = None if self.guess is None else self.guess[rows]
        # A painted-in guess can be far off (a pattern, a speck, a glare peak
        # under a robot at start-up): it is replaced at its first clean sight
        # even then, or a bright speck stays a "lamp" for good.
        blend_band(b, g, gain, ex, np.zeros((1, 1), bool) if gs is None else gs, gs is not None, np.float32(self.rate))
        self._derive(rows)
        self.updates += 1
