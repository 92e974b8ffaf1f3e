"""Applying the learned translation/rotation policies to a push in any direction.

Policies are learned for pushing along +x and turning counter-clockwise.  For
a part at pose (x, y, theta) and a target pose, the world is rotated so that
the push direction (towards the target position) is +x, and mirrored in y when
the part has to turn clockwise; the action comes back through the inverse of
the same map.  The policy is the one whose ``w`` is nearest to

    w_des = |0.05 e_rot| / (|e_pos| + |0.05 e_rot| + 1e-8).

With no position error the push frame is aligned with the part itself.
Turning policies (w = 1, learned with the state in the part's frame) get a
frame on the part's heading, turned by quarter turns so that their push also
closes the position error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from arena.geometry import at_goal as pose_at_goal
from arena.geometry import rot2, wrap_angle
from arena.messages import ArenaState, LightCommand
from controller.policy import GPPolicy, load_policy
from controller.prior import PushPrior

__all__ = ["desired_w", "PushFrame", "MovementStep", "MovementPolicies", "load_movement_policies",
           "PolicyController"]

ROT_WEIGHT = 0.05
# A turning policy pushes the face the swarm is nearest to while the position
# error is within this fraction of the goal's position tolerance (or within
# FACE_RESELECT metres when the tolerance is not known); beyond it, the face
# whose push closes the position error.
FACE_RESELECT_FRACTION = 0.67
FACE_RESELECT = 0.02
# The swarm must be this much nearer (rad, seen from the part) to another
# face's spot before that face is pushed instead.
FACE_NEAREST = 0.3
# With a prior that walks the swarm round the part one way only, a spot this
# far behind the swarm (rad) still counts as near (it steps back to it).
FACE_BEHIND = 0.5
# With the one-way walk, beyond the reselect radius a face counts as closing
# the position error when its push has at least this cosine with the error
# (1: only the face that closes it best).
FACE_CLOSING_COS = 0.3
# With the heading within this fraction of the goal's angle tolerance and the
# position out of reach, a turning policy whose field walks one way round the
# part may push either end of a face (turn a little either way) to close the
# position error; 0: off (the end always follows the sign of the heading error).
HEADING_DONE = 1.0
# Hysteresis of the choice of policy by w_des.
W_HYSTERESIS = 0.0
# Within this many position tolerances of the goal, a heading still out of
# tolerance is turned by the turning policy (largest w) alone; 0: off.  The
# default of a set (``MovementPolicies.in_place``); the demo sets 3.
IN_PLACE = 0.0
# Largest turn of a world-axes push frame per decision (rad); 0: none.
FRAME_TURN_RATE = 0.0


def desired_w(e_pos, e_rot) -> float:
    e = abs(ROT_WEIGHT * float(e_rot))
    return e / (float(np.linalg.norm(e_pos)) + e + 1e-8)


@dataclass(frozen=True)
class PushFrame:
    """The map world -> policy frame: rotate by -angle, then mirror y if ``mirror``."""

    angle: float
    mirror: bool

    @staticmethod
    def for_errors(e_pos, e_rot, part_theta: float) -> "PushFrame":
        e_pos = np.asarray(e_pos, dtype=np.float64)
        angle = float(np.arctan2(e_pos[1], e_pos[0])) if np.linalg.norm(e_pos) > 1e-9 else float(part_theta)
        return PushFrame(angle, bool(e_rot < 0))

    def to_policy(self, vectors) -> np.ndarray:
        v = np.asarray(vectors, dtype=np.float64) @ rot2(self.angle)  # row-vector form of R(-angle) v
        if self.mirror:
            v = v * np.array([1.0, -1.0])
        return v

    def to_world(self, vectors) -> np.ndarray:
        v = np.asarray(vectors, dtype=np.float64)
        if self.mirror:
            v = v * np.array([1.0, -1.0])
        return v @ rot2(self.angle).T


@dataclass(frozen=True)
class MovementStep:
    action: np.ndarray     # light displacement (2,), table frame, metres
    light_target: np.ndarray  # light + action, table frame
    w_desired: float
    w_used: float
    policy_index: int
    frame: PushFrame


class MovementPolicies:
    """A set of movement policies with different ``w``; picks and applies one."""

    def __init__(self, policies: Sequence[GPPolicy]):
        if not policies:
            raise ValueError("MovementPolicies needs at least one policy")
        ws = []
        for i, p in enumerate(policies):
            if p.w is None:
                raise ValueError(f"policy {i} has no 'w' in its metadata")
            ws.append(float(p.w))
        self.policies = list(policies)
        self.ws = np.array(ws)
        # Which face a turning policy pushes (quarter turns of the frame), kept
        # while the position error is too small to choose by.
        self._face: int | None = None
        # The (end, face) pushed while only the position is off (index into 8 frames).
        self._end_face: int | None = None
        # The goal's tolerances (m, rad), when known (PolicyController sets them).
        self.position_tolerance: float | None = None
        self.angle_tolerance: float | None = None
        # Within this many position tolerances only the turner turns (None: IN_PLACE).
        self.in_place: float | None = None
        self._idx: int | None = None          # the policy in use
        self._frame: PushFrame | None = None  # the last push frame of a world-axes policy

    def reset(self) -> None:
        """Forget the face, policy and frame in use (a new push)."""
        self._face = None
        self._end_face = None
        self._idx = None
        self._frame = None

    def _turn_frame(self, policy: GPPolicy, e_pos, e_rot, part_theta: float, swarm_rel) -> PushFrame:
        """A frame on the part's heading for a turning policy: one of its four quarter turns.

        Each quarter turn pushes another face (policy +y turned into the world),
        near the end that turns the part the wanted way.  Every push translates
        the part as well as turning it, and moving the swarm to another face is
        a walk round the part that turns nothing.  So while the position error
        is small the policy pushes the face the swarm is nearest to (as the
        hand-coded pusher does), and once the error leaves that radius the face
        whose push closes it.
        """
        spot = _swarm_spot(policy, len(swarm_rel))
        centre = np.mean(swarm_rel, axis=0)
        a_swarm = math.atan2(centre[1], centre[0])
        tol = self.position_tolerance
        reselect = FACE_RESELECT if tol is None else FACE_RESELECT_FRACTION * tol
        e_norm = float(np.linalg.norm(e_pos))
        ang_tol = self.angle_tolerance
        if (HEADING_DONE > 0 and ang_tol is not None and e_norm > reselect and _routes_ccw(policy)
                and abs(float(e_rot)) <= HEADING_DONE * ang_tol):
            # The heading is done and only the position is off: either end of a
            # face will do (a push near one end turns the part a little one way,
            # near the other end the other way), so of the eight (face, end)
            # pushes that close the error, the one the swarm reaches first.
            # For a one-way walker, choosing the end by the sign of a near-zero
            # heading error flipped the way round the part with every push and
            # sent the swarm on walks of 100-200 s.  (The direct turner, which
            # walks either way, lost with it: 16 of 20 seeds against 19.)
            frames = [PushFrame(part_theta + k * math.pi / 2, m) for m in (False, True) for k in range(4)]
            gap = self._walk_gaps(policy, frames, spot, a_swarm)
            along = np.array([float(np.dot(f.to_world(np.array([0.0, 1.0])), e_pos)) for f in frames])
            ok = along >= min(FACE_CLOSING_COS * e_norm, float(along.max()))
            pick = int(np.argmin(np.where(ok, gap, np.inf)))
            keep = self._end_face
            if keep is not None and ok[keep] and gap[keep] <= gap[pick] + FACE_NEAREST:
                pick = keep
            self._end_face = pick
            self._face = pick % 4
            return frames[pick]
        self._end_face = None
        mirror = bool(e_rot < 0)
        frames = [PushFrame(part_theta + k * math.pi / 2, mirror) for k in range(4)]
        gap = self._walk_gaps(policy, frames, spot, a_swarm)
        if e_norm > reselect:
            along = np.array([float(np.dot(f.to_world(np.array([0.0, 1.0])), e_pos)) for f in frames])
            if _routes_ccw(policy) and FACE_CLOSING_COS < 1.0:
                # Of the faces whose push closes the error, the first one the
                # one-way walk reaches.
                ok = along >= min(FACE_CLOSING_COS * e_norm, float(along.max()))
                self._face = int(np.argmin(np.where(ok, gap, np.inf)))
            else:
                self._face = int(np.argmax(along))
        else:
            best = int(np.argmin(gap))
            if self._face is None or gap[best] < gap[self._face] - FACE_NEAREST:
                self._face = best
        return frames[self._face]

    @staticmethod
    def _walk_gaps(policy: GPPolicy, frames, spot, a_swarm: float) -> np.ndarray:
        """How far (rad, seen from the part) the swarm walks to each frame's gathering spot."""
        delta = np.array([float(wrap_angle(math.atan2(*f.to_world(spot)[::-1]) - a_swarm)) for f in frames])
        if not _routes_ccw(policy):
            return np.abs(delta)
        # The swarm only goes round the part the way the part turns (policy
        # frame counter-clockwise, clockwise when mirrored): a spot behind it is
        # nearly a full circle away, unless it is only just behind.
        ahead = np.array([-d if f.mirror else d for d, f in zip(delta, frames)])
        return np.where(ahead >= -FACE_BEHIND, np.abs(ahead), 2 * math.pi + ahead)

    def select(self, e_pos, e_rot) -> tuple[int, float]:
        """The policy whose ``w`` is nearest to w_des; the one in use is kept
        until another is nearer by ``W_HYSTERESIS`` (w_des hovering halfway
        between two would otherwise swap frames, and the swarm's spot, each step)."""
        w = desired_w(e_pos, e_rot)
        gap = np.abs(self.ws - w)
        idx = int(np.argmin(gap))
        if self._idx is not None and idx != self._idx and gap[idx] + W_HYSTERESIS > gap[self._idx]:
            idx = self._idx
        in_place = IN_PLACE if self.in_place is None else self.in_place
        if (in_place > 0 and self.position_tolerance is not None and self.angle_tolerance is not None
                and float(np.linalg.norm(e_pos)) <= in_place * self.position_tolerance
                and abs(float(e_rot)) > self.angle_tolerance):
            # Close to the goal position only the turner turns: a translating
            # policy pushes the part off the spot it has to turn on.
            idx = int(np.argmax(self.ws))
        self._idx = idx
        return idx, w

    def _push_frame(self, e_pos, e_rot, part_theta: float) -> PushFrame:
        """The push frame of a policy in world axes: +x along the position error.

        The frame turns towards a new direction of the error by at most
        ``FRAME_TURN_RATE`` per decision: close to the goal the error's direction
        swings with every small move of the part, and each swing would send the
        swarm on a walk round the part to a new spot behind it."""
        target = PushFrame.for_errors(e_pos, e_rot, part_theta)
        prev = self._frame
        if prev is not None and FRAME_TURN_RATE > 0 and prev.mirror == target.mirror:
            d = float(wrap_angle(target.angle - prev.angle))
            target = PushFrame(prev.angle + float(np.clip(d, -FRAME_TURN_RATE, FRAME_TURN_RATE)), target.mirror)
        return target

    def act(self, part_pose, target_pose, light_xy, robots_xy, rng: np.random.Generator | None = None
            ) -> MovementStep:
        """One decision in the table frame; ``rng`` None takes the mean action."""
        part_pose = np.asarray(part_pose, dtype=np.float64).reshape(3)
        target_pose = np.asarray(target_pose, dtype=np.float64).reshape(3)
        e_pos = target_pose[:2] - part_pose[:2]
        e_rot = float(wrap_angle(target_pose[2] - part_pose[2]))
        idx, w = self.select(e_pos, e_rot)
        light = np.asarray(light_xy, dtype=np.float64).reshape(2)
        robots = np.asarray(robots_xy, dtype=np.float64).reshape(-1, 2)
        if _turns_in_part_frame(self.policies[idx]):
            frame = self._turn_frame(self.policies[idx], e_pos, e_rot, float(part_pose[2]), robots - part_pose[:2])
        else:
            frame = self._frame = self._push_frame(e_pos, e_rot, float(part_pose[2]))
        a_local = self.policies[idx].act(frame.to_policy(light - part_pose[:2]),
                                         frame.to_policy(robots - part_pose[:2]), rng)
        action = frame.to_world(a_local)
        return MovementStep(action, light + action, w, float(self.ws[idx]), idx, frame)


def _swarm_spot(policy: GPPolicy, n_robots: int) -> np.ndarray:
    """Where a turning policy gathers the swarm before it pushes, policy frame (m)."""
    prior = policy.prior_mean
    if prior is None:
        prior = PushPrior(w=1.0)
    return prior.swarm_spot(max(1, n_robots))


def _routes_ccw(policy: GPPolicy) -> bool:
    """A prior mean that walks the swarm round the part only the way it turns it."""
    return policy.prior_mean is not None and policy.prior_mean.route_ccw > 0.5


def _turns_in_part_frame(policy: GPPolicy) -> bool:
    """Policies learned with the state in the part's own frame (the w = 1 turners)."""
    return policy.metadata.get("frame") == "part"


def load_movement_policies(paths) -> MovementPolicies:
    """Load policy files (e.g. square_w0.npz, square_w05.npz, square_w1.npz) as one set."""
    return MovementPolicies([load_policy(p) for p in paths])


class PolicyController:
    """Drives the light with learned movement policies to bring one part to a goal pose.

    ``decide(state)`` reads an ``ArenaState`` and returns a ``LightCommand``, like
    the hand-coded baseline. The policies were learned with one light
    displacement per ``decision_period`` seconds of arena time, so a new
    displacement is taken only that often (by ``state.stamp``); in between the
    last target is repeated. The displacement is applied to the light as seen in
    the state, or to the last target when the light is not seen.
    """

    def __init__(self, policies: MovementPolicies, part: int, goal_xy, goal_theta: float, *,
                 position_tolerance: float = 0.02, angle_tolerance: float = math.radians(10.0),
                 decision_period: float = 1.0, intensity: float = 1.0, radius: float = 0.2,
                 rng: np.random.Generator | None = None, in_place: float | None = None):
        self.policies = policies
        policies.position_tolerance = float(position_tolerance)
        policies.angle_tolerance = float(angle_tolerance)
        if in_place is not None:
            policies.in_place = float(in_place)
        self.part = int(part)
        self.goal = np.array([float(goal_xy[0]), float(goal_xy[1]), float(goal_theta)])
        self.position_tolerance = float(position_tolerance)
        self.angle_tolerance = float(angle_tolerance)
        self.decision_period = float(decision_period)
        self.intensity = float(intensity)
        self.radius = float(radius)
        self.rng = rng  # None: mean action
        self.last_step: MovementStep | None = None
        self._target: np.ndarray | None = None
        self._next_decision = -math.inf
        self.seq = 0

    def reset(self) -> None:
        self.restart()
        self.policies.reset()
        self.last_step = None
        self.seq = 0

    def restart(self) -> None:
        """Start the next push from the light as seen, at once."""
        self._target = None
        self._next_decision = -math.inf

    def at_goal(self, pose) -> bool:
        return pose_at_goal(pose, self.goal, self.position_tolerance, self.angle_tolerance)

    def _command(self, state: ArenaState, xy, intensity: float) -> LightCommand:
        self.seq += 1
        return LightCommand(stamp=state.stamp, seq=self.seq, x=float(xy[0]), y=float(xy[1]),
                            intensity=intensity, radius=self.radius)

    def decide(self, state: ArenaState) -> LightCommand:
        seen = next((p for p in state.parts if p.id == self.part), None)
        light = None if state.light is None else np.array([state.light.x, state.light.y])
        here = self._target if self._target is not None else light
        if state.stale:  # never a lit command on a stale state
            return replace(self._command(state, here if here is not None else (0.0, 0.0), 0.0), stale=True)
        if seen is None or state.n_robots == 0:
            if here is None:
                return self._command(state, (0.0, 0.0), 0.0)
            return self._command(state, here, self.intensity if self._target is not None else 0.0)
        pose = np.array([seen.x, seen.y, seen.theta])
        if self.at_goal(pose):
            return self._command(state, here if here is not None else pose[:2], 0.0)
        if state.stamp + 1e-9 < self._next_decision and self._target is not None:
            return self._command(state, self._target, self.intensity)
        base = light if light is not None else here
        if base is None:
            base = np.median(state.robot_xy, axis=0)
        step = self.policies.act(pose, self.goal, base, state.robot_xy, self.rng)
        self.last_step = step
        self._target = step.light_target
        self._next_decision = state.stamp + self.decision_period
        return self._command(state, self._target, self.intensity)
