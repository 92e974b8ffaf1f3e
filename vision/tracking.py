"""Multi-target tracking of Kilobots in table metres.

A constant-velocity Kalman filter per track, vectorised over all tracks;
detections are assigned to predicted positions by ``linear_sum_assignment`` on
gated squared distances. Unambiguous pairs (one candidate each way) skip the
solver, so a thousand well-separated robots cost almost nothing.

Track life: tentative (seen, not yet trusted) -> confirmed -> lost (not seen
for ``max_coast`` frames; no longer reported) -> recovered when a detection
turns up near where it was lost, with its old identity, or deleted after
``lost_timeout`` seconds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from .config import TrackConfig

TENTATIVE, CONFIRMED, LOST = 0, 1, 2
_BIG = 1e12


@dataclass(frozen=True, eq=False)
class TrackOutput:
    ids: np.ndarray        # (M,) int64, reported tracks
    xy: np.ndarray         # (M, 2)
    heading: np.ndarray    # (M,), NaN unknown
    detected: np.ndarray   # (M,) bool: matched a detection this frame (False = coasting)


def _gated_pairs(a: np.ndarray, b: np.ndarray, gate: float):
    """Index pairs (i, j) and squared distances with |a_i - b_j| <= gate."""
    if len(a) == 0 or len(b) == 0:
        e = np.zeros(0, np.int64)
        return e, e, np.zeros(0)
    # Kilobots are 33 mm across: a gate holds a few detections at most, so
    # the nearest k answer it, unless the k-th is inside the gate too.
    k = min(4, len(b))
    d, j = cKDTree(b).query(a, k=k, distance_upper_bound=gate)
    d, j = d.reshape(len(a), k), j.reshape(len(a), k)
    if k < len(b) and np.isfinite(d[:, -1]).any():
        sm = cKDTree(a).sparse_distance_matrix(cKDTree(b), gate, output_type="coo_matrix")
        return sm.row.astype(np.int64), sm.col.astype(np.int64), sm.data ** 2
    r, c = np.nonzero(np.isfinite(d))
    return r.astype(np.int64), j[r, c].astype(np.int64), d[r, c] ** 2


def assign(rows: np.ndarray, cols: np.ndarray, cost: np.ndarray, n_rows: int, n_cols: int):
    """Minimum-cost matching over the given candidate pairs (sparse input).

    Returns matched (row, col) index arrays.
    """
    if len(rows) == 0:
        e = np.zeros(0, np.int64)
        return e, e
    rc = np.bincount(rows, minlength=n_rows)
    cc = np.bincount(cols, minlength=n_cols)
    simple = (rc[rows] == 1) & (cc[cols] == 1)
    mr, mc = [rows[simple]], [cols[simple]]
    hard = ~simple
    if hard.any():
        hr, hc, hcost = rows[hard], cols[hard], cost[hard]
        ur, ir = np.unique(hr, return_inverse=True)
        uc, ic = np.unique(hc, return_inverse=True)
        C = np.full((len(ur), len(uc)), _BIG)
        C[ir, ic] = hcost
        r, c = linear_sum_assignment(C)
        ok = C[r, c] < _BIG
        mr.append(ur[r[ok]])
        mc.append(uc[c[ok]])
    return np.concatenate(mr), np.concatenate(mc)


class Tracker:
    """Kalman + Hungarian tracker; ``update(stamp, xy, heading)`` once per frame."""

    def __init__(self, config: TrackConfig | None = None):
        self.cfg = config or TrackConfig()
        self.reset()

    def reset(self):
        self.x = np.zeros((0, 4))
        self.P = np.zeros((0, 4, 4))
        self.ids = np.zeros(0, np.int64)
        self.status = np.zeros(0, np.int8)
        self.hits = np.zeros(0, np.int64)
        self.misses = np.zeros(0, np.int64)
        self.last_seen = np.zeros(0)
        self.heading = np.zeros(0)
        self.next_id = 0
        self.stamp: float | None = None
        self.recoveries = 0

    @property
    def n_tracks(self) -> int:
        return len(self.ids)

    def _predict(self, dt: float):
        if dt <= 0 or len(self.x) == 0:
            return
        moving = self.status != LOST
        every = bool(moving.all())
        x, P = (self.x, self.P) if every else (self.x[moving], self.P[moving])
        x[:, :2] += dt * x[:, 2:]
        q = self.cfg.accel_noise ** 2
        # F P F^T + Q in 2x2 blocks, F = [[I, dt I], [0, I]] (white acceleration).
        A, B, C, D = P[:, :2, :2], P[:, :2, 2:], P[:, 2:, :2], P[:, 2:, 2:]
        I2 = np.eye(2)
        A += dt * (B + C) + dt * dt * D + (q * dt ** 4 / 4) * I2
        B += dt * D + (q * dt ** 3 / 2) * I2
        C += dt * D + (q * dt ** 3 / 2) * I2
        D += (q * dt ** 2) * I2
        if not every:
            self.x[moving], self.P[moving] = x, P

    def _correct(self, idx: np.ndarray, z: np.ndarray):
        if len(idx) == 0:
            return
        x, P = self.x[idx], self.P[idx]
        S = P[:, :2, :2] + np.eye(2) * self.cfg.meas_noise ** 2
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        Si = np.stack([np.stack([S[:, 1, 1], -S[:, 0, 1]], -1), np.stack([-S[:, 1, 0], S[:, 0, 0]], -1)], -2)
        K = P[:, :, :2] @ (Si / det[:, None, None])
        x += np.einsum("nij,nj->ni", K, z - x[:, :2])
        P = P - K @ P[:, :2, :]
        self.x[idx], self.P[idx] = x, P

    def _spawn(self, z: np.ndarray, heading: np.ndarray, stamp: float, status: int):
        n = len(z)
        if n == 0:
            return
        x = np.zeros((n, 4))
        x[:, :2] = z
        P = np.zeros((n, 4, 4))
        r2 = self.cfg.meas_noise ** 2
        P[:, 0, 0] = P[:, 1, 1] = r2
        # Kilobots crawl at ~1 cm/s: the initial velocity spread reflects that.
        P[:, 2, 2] = P[:, 3, 3] = 0.01 ** 2
        self.x = np.concatenate([self.x, x])
        self.P = np.concatenate([self.P, P])
        self.ids = np.concatenate([self.ids, np.arange(self.next_id, self.next_id + n)])
        self.next_id += n
        self.status = np.concatenate([self.status, np.full(n, status, np.int8)])
        self.hits = np.concatenate([self.hits, np.ones(n, np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(n, np.int64)])
        self.last_seen = np.concatenate([self.last_seen, np.full(n, stamp)])
        self.heading = np.concatenate([self.heading, heading])

    def predicted(self, stamp: float):
        """Where the tracks are expected at ``stamp``, without changing them.

        Returns
        -------
        live : (M, 2) float
            Table metres of the tracks still followed (tentative and
            confirmed, coasting ones too), constant-velocity prediction.
        lost : (L, 2) float
            Table metres where the lost tracks were last seen.
        """
        dt = 0.0 if self.stamp is None else max(0.0, stamp - self.stamp)
        on = self.status != LOST
        live = self.x[on, :2] + dt * self.x[on, 2:]
        return live, self.x[~on, :2].copy()

    def update(self, stamp: float, xy, heading=None) -> TrackOutput:
        xy = np.asarray(xy, float).reshape(-1, 2)
        heading = np.full(len(xy), np.nan) if heading is None else np.asarray(heading, float).reshape(-1)
        c = self.cfg
        first = self.stamp is None or len(self.ids) == 0 and self.next_id == 0
        dt = 0.0 if self.stamp is None else max(0.0, stamp - self.stamp)
        self.stamp = stamp
        self._predict(dt)

        n_det = len(xy)
        det_used = np.zeros(n_det, bool)
        matched_tracks = []
        matched_dets = []
        # Stage 1: live tracks against their predictions.
        live = np.flatnonzero(self.status != LOST)
        if len(live):
            r, cidx, d2 = _gated_pairs(self.x[live, :2], xy, c.gate)
            mr, mc = assign(r, cidx, d2, len(live), n_det)
            matched_tracks.append(live[mr])
            matched_dets.append(mc)
            det_used[mc] = True
        # Stage 2: lost tracks against what is left, near where they vanished.
        lost = np.flatnonzero(self.status == LOST)
        free = np.flatnonzero(~det_used)
        recovered = np.zeros(0, np.int64)
        if len(lost) and len(free):
            r, cidx, d2 = _gated_pairs(self.x[lost, :2], xy[free], c.recover_gate)
            mr, mc = assign(r, cidx, d2, len(lost), len(free))
            recovered = lost[mr]
            matched_tracks.append(recovered)
            matched_dets.append(free[mc])
            det_used[free[mc]] = True
            # A lost track's velocity is meaningless after a gap.
            self.x[recovered, 2:] = 0.0
            self.P[recovered, 2, 2] = self.P[recovered, 3, 3] = 0.01 ** 2
            self.recoveries += len(recovered)
        mt = np.concatenate(matched_tracks) if matched_tracks else np.zeros(0, np.int64)
        md = np.concatenate(matched_dets) if matched_dets else np.zeros(0, np.int64)
        self._correct(mt, xy[md])

        seen = np.zeros(len(self.ids), bool)
        seen[mt] = True
        self.hits[mt] += 1
        self.misses[mt] = 0
        self.misses[~seen] += 1
        self.last_seen[mt] = stamp
        self.status[recovered] = CONFIRMED
        self.status[(self.status == TENTATIVE) & (self.hits >= c.confirm_hits)] = CONFIRMED

        # Heading: the LED where seen, else the direction of motion, else unknown.
        hd = np.full(len(self.ids), np.nan)
        hd[mt] = heading[md]
        v = self.x[:, 2:]
        speed = np.hypot(v[:, 0], v[:, 1])
        moving = np.isnan(hd) & (speed >= max(c.min_heading_speed, 1e-9)) & (self.hits >= 3)
        hd[moving] = np.arctan2(v[moving, 1], v[moving, 0])
        self.heading = hd

        # Retire: tentative tracks that missed, confirmed ones gone too long.
        drop = (self.status == TENTATIVE) & (self.misses >= 2)
        self.status[(self.status == CONFIRMED) & (self.misses > c.max_coast)] = LOST
        drop |= (self.status == LOST) & (stamp - self.last_seen > c.lost_timeout)
        if drop.any():
            keep = ~drop
            for name in ("x", "P", "ids", "status", "hits", "misses", "last_seen", "heading"):
                setattr(self, name, getattr(self, name)[keep])
            seen = seen[keep]

        new = np.flatnonzero(~det_used)
        # With no history at all every robot in view is taken as real at once.
        self._spawn(xy[new], heading[new], stamp, CONFIRMED if first else TENTATIVE)
        seen = np.concatenate([seen, np.ones(len(new), bool)])
        return self.output(seen)

    def output(self, seen=None) -> TrackOutput:
        rep = self.status == CONFIRMED
        seen = np.zeros(len(self.ids), bool) if seen is None else seen
        order = np.argsort(self.ids[rep], kind="stable")
        return TrackOutput(self.ids[rep][order], self.x[rep, :2][order].copy(),
                           self.heading[rep][order].copy(), seen[rep][order])
