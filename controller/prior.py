"""A hand-made prior mean for the GP policy: where the light should go, with no learning.

The weighted sparse GP learns a residual on top of this field, so an untrained
policy already herds the swarm to the part and pushes, and AC-REPS improves on
it instead of starting from a light that does not move.  The field is
stateless (one decision from one state), in the policy frame: the part at the
origin, the push along +x, counter-clockwise turning.  Vectorised over a batch
of states; robots are the padded :class:`~controller.embedding.SwarmBatch`.

``w < 1`` (translation, with a turn for w > 0): the swarm is brought round the
part to a spot behind it, offset sideways in proportion to ``w`` (pushing with
the swarm right of the line of action turns the part counter-clockwise), and
once most robots are behind, the light goes ahead of the part so they push.
``w = 1`` (turn in place): the same, with the swarm pushing the part's -y face
along +y near its +x end; this needs the policy frame to follow the part's
heading (``frame = "part"`` in training, and in
:class:`controller.movement.MovementPolicies`).

Lengths are metres; the result is a light displacement per decision, its norm
capped at ``max_action``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from controller.kernels import StateBatch

__all__ = ["PushPrior", "prior_from_dict"]


@dataclass(frozen=True)
class PushPrior:
    w: float = 0.0
    # Circumscribed radius of the part (the 0.15 m square: 0.106 m) and a robot's radius.
    part_radius: float = 0.106
    robot_radius: float = 0.0165
    # Gap between the part and the swarm's edge where the swarm waits behind the part.
    standoff: float = 0.02
    # How far past the part centre the light sits while pushing.
    push_reach: float = 0.15
    # How far ahead of the swarm centre the light leads while routing.
    lead: float = 0.05
    # Largest sideways offset of the push line (fraction of the part radius), reached at w = 1.
    turn_fraction: float = 0.625
    # Robots within this angle of the push axis, seen from the part, count as behind it.
    behind_angle: float = math.radians(35.0)
    # Fraction of robots that must be behind the part before the push starts.
    behind_min: float = 0.6
    # While pushing, the light moves sideways against the swarm's offset from the
    # push line (per metre of offset), which draws the robots to the middle of the face.
    centre_gain: float = 2.0
    # Fraction of the field that is used (0 turns the prior off).
    gain: float = 1.0
    # 1: the swarm always goes round the part counter-clockwise (the way a w = 1
    # policy turns it), 0: on the side it is already on.  A swarm walking round
    # the part in contact drags it the way it walks; a slow, spread (phototaxis)
    # swarm walking clockwise turned the part back by 40-140 deg.
    route_ccw: float = 0.0
    max_action: float = 0.015

    def to_dict(self) -> dict:
        return {"kind": "push", **asdict(self)}

    # -------------------------------------------------------------------------
    def targets(self, states: StateBatch) -> np.ndarray:
        """Where the field wants the light, (B, 2), policy frame."""
        # Work in push-axis coordinates: the swarm pushes along +X.  For w = 1
        # that is the part's -y face pushed along +y, off-centre, which turns the
        # part counter-clockwise (the policy frame then follows the part's heading).
        rot = self.w >= 1.0
        light = _to_axis(states.light, rot)
        pts = _to_axis(states.swarm.points, rot)
        wts = states.swarm.weights  # 1/n on robots, 0 on padding
        centre = np.einsum("bn,bnd->bd", wts, pts)
        r_part = self.part_radius
        # Pushing with the swarm right of the line of action turns the part counter-clockwise.
        lateral = -self.w * self.turn_fraction * r_part
        face = r_part * (math.sqrt(0.5) if rot else 1.0)
        n = states.swarm.counts.astype(np.float64)
        packed = self.robot_radius * np.sqrt(n / 0.85)
        back = face + self.robot_radius + self.standoff + packed          # (B,)
        goal = np.stack([-back, np.full_like(back, lateral)], 1)
        # Fraction of robots behind the part, seen from the part centre.
        ang = np.arctan2(pts[..., 1] - lateral, -pts[..., 0])
        behind = ((np.abs(ang) < self.behind_angle) & (pts[..., 0] < -0.5 * face)) * wts
        frac = behind.sum(1)
        push = np.stack([np.full(len(light), self.push_reach),
                         lateral - self.centre_gain * (centre[:, 1] - lateral)], 1)
        route = self._route(centre, goal, packed)
        return _from_axis(np.where((frac >= self.behind_min)[:, None], push, route), rot)

    def swarm_spot(self, n_robots: int) -> np.ndarray:
        """Where the field gathers a swarm of ``n_robots`` before it pushes, (2,), policy frame (m)."""
        rot = self.w >= 1.0
        face = self.part_radius * (math.sqrt(0.5) if rot else 1.0)
        back = face + self.robot_radius + self.standoff + self.robot_radius * math.sqrt(n_robots / 0.85)
        return _from_axis(np.array([-back, -self.w * self.turn_fraction * self.part_radius]), rot)

    def _route(self, centre, goal, packed) -> np.ndarray:
        """A point ``lead`` ahead of the swarm on its way to ``goal``, round the part."""
        clear = self.part_radius + self.robot_radius + 1.3 * np.maximum(packed, 0.03) + 0.02
        to_goal = goal - centre
        d2 = np.maximum((to_goal ** 2).sum(1), 1e-12)
        t = np.clip(-(centre * to_goal).sum(1) / d2, 0.0, 1.0)
        closest = centre + t[:, None] * to_goal
        blocked = (np.linalg.norm(closest, axis=1) < clear) & (t > 0.0) & (t < 1.0)
        # Round the part on the side the swarm is already on.
        a_c = np.arctan2(centre[:, 1], centre[:, 0])
        a_g = np.arctan2(goal[:, 1], goal[:, 0])
        # A swarm right opposite its goal would flip sides from one step to the
        # next and stall; there it always goes counter-clockwise.
        side = np.sin(a_g - a_c)
        turn = np.where((side >= 0) | (np.cos(a_g - a_c) < -0.95) | (self.route_ccw > 0.5), 1.0, -1.0)
        r_c = np.maximum(np.linalg.norm(centre, axis=1), clear)
        a_w = a_c + turn * np.minimum(0.6, 3 * self.lead / r_c)
        around = clear[:, None] * np.stack([np.cos(a_w), np.sin(a_w)], 1)
        waypoint = np.where(blocked[:, None], around, goal)
        step = waypoint - centre
        ds = np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1e-12)
        return centre + step * np.minimum(1.0, self.lead / ds)

    def __call__(self, states: StateBatch) -> np.ndarray:
        """The prior mean action (B, 2), metres: towards the target, norm <= ``max_action``."""
        step = self.gain * (self.targets(states) - states.light)
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        return step * np.minimum(1.0, self.max_action / np.maximum(norm, 1e-12))


def _to_axis(v, rot: bool) -> np.ndarray:
    """Policy frame -> push-axis frame: a quarter turn clockwise for rotation."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 1], -v[..., 0]], -1) if rot else v


def _from_axis(v, rot: bool) -> np.ndarray:
    return np.stack([-v[..., 1], v[..., 0]], -1) if rot else v


_FIELDS = {f.name for f in fields(PushPrior)}


def prior_from_dict(d: dict) -> PushPrior:
    """Inverse of :meth:`PushPrior.to_dict`; raises ValueError naming a bad key or value."""
    if not isinstance(d, dict):
        raise ValueError(f"prior mean must be a table, got {type(d).__name__}")
    d = dict(d)
    kind = d.pop("kind", "push")
    if kind != "push":
        raise ValueError(f"prior mean kind must be 'push', got {kind!r}")
    bad = sorted(set(d) - _FIELDS)
    if bad:
        raise ValueError(f"unknown prior mean keys {bad}; known: {sorted(_FIELDS)}")
    out = {}
    for k, v in d.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"prior mean {k} must be a finite number, got {v!r}")
        out[k] = float(v)
    p = PushPrior(**out)
    if not 0.0 <= p.w <= 1.0:
        raise ValueError(f"prior mean w must lie in [0, 1], got {p.w}")
    if p.max_action <= 0 or p.part_radius <= 0:
        raise ValueError("prior mean max_action and part_radius must be positive")
    return p
