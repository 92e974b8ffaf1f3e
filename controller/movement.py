"""Applying the learned translation/rotation policies to a push in any direction.

Policies are learned for pushing along +x and turning counter-clockwise.  For
a part at pose (x, y, theta) and a target pose, the world is rotated so that
the push direction (towards the target position) is +x, and mirrored in y when
the part has to turn clockwise; the action comes back through the inverse of
the same map.  The policy is the one whose ``w`` is nearest to

    w_des = |0.05 e_rot| / (|e_pos| + |0.05 e_rot| + 1e-8).

With no position error the push frame is aligned with the part itself.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from arena.geometry import rot2, wrap_angle
from controller.policy import GPPolicy

__all__ = ["desired_w", "PushFrame", "MovementStep", "MovementPolicies"]

ROT_WEIGHT = 0.05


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

    def select(self, e_pos, e_rot) -> tuple[int, float]:
        w = desired_w(e_pos, e_rot)
        return int(np.argmin(np.abs(self.ws - w))), w

    def act(self, part_pose, target_pose, light_xy, robots_xy, rng: np.random.Generator | None = None
            ) -> MovementStep:
        """One decision in the table frame; ``rng`` None takes the mean action."""
        part_pose = np.asarray(part_pose, dtype=np.float64).reshape(3)
        target_pose = np.asarray(target_pose, dtype=np.float64).reshape(3)
        e_pos = target_pose[:2] - part_pose[:2]
        e_rot = float(wrap_angle(target_pose[2] - part_pose[2]))
        idx, w = self.select(e_pos, e_rot)
        frame = PushFrame.for_errors(e_pos, e_rot, part_pose[2])
        light = np.asarray(light_xy, dtype=np.float64).reshape(2)
        robots = np.asarray(robots_xy, dtype=np.float64).reshape(-1, 2)
        a_local = self.policies[idx].act(frame.to_policy(light - part_pose[:2]),
                                         frame.to_policy(robots - part_pose[:2]), rng)
        action = frame.to_world(a_local)
        return MovementStep(action, light + action, w, float(self.ws[idx]), idx, frame)
