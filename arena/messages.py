"""Messages that flow around the loop, in SI units and the table frame.

Every message carries ``stamp`` (capture time, seconds, of the frame it derives
from, or the sender's clock for commands) and ``seq`` (a sequence number the
receiver uses to tell fresh from stale). Robots are held as arrays so that a
thousand of them cost no Python loop; ``robot_heading`` is NaN where unknown.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SCHEMA_VERSION = 1

LIGHT_STATES = ("armed", "safe", "fault", "estop")
LINK_STATES = ("up", "down", "reconnecting")


@dataclass(frozen=True)
class PartState:
    """A part's pose. ``seen`` is False when this frame did not show the part
    and the pose is the last one seen, ``age`` seconds ago."""
    id: int
    shape: str
    x: float
    y: float
    theta: float
    # not part of equality: the same pose is the same pose, seen or remembered
    seen: bool = field(default=True, compare=False)
    age: float = field(default=0.0, compare=False)

    @property
    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta])


@dataclass(frozen=True)
class LightObs:
    """The light as measured on the table (or as the twin knows it)."""
    x: float
    y: float
    radius: float
    intensity: float


def _empty_ids():
    return np.zeros(0, dtype=np.int64)


def _empty_xy():
    return np.zeros((0, 2), dtype=float)


def _empty_heading():
    return np.zeros(0, dtype=float)


@dataclass(frozen=True, eq=False)
class ArenaState:
    stamp: float
    seq: int
    robot_ids: np.ndarray = field(default_factory=_empty_ids)
    robot_xy: np.ndarray = field(default_factory=_empty_xy)
    robot_heading: np.ndarray = field(default_factory=_empty_heading)
    parts: tuple[PartState, ...] = ()
    light: LightObs | None = None
    stale: bool = False

    def __post_init__(self):
        ids = np.asarray(self.robot_ids, dtype=np.int64).reshape(-1)
        xy = np.asarray(self.robot_xy, dtype=float).reshape(-1, 2)
        hd = np.asarray(self.robot_heading, dtype=float).reshape(-1)
        if not (len(ids) == len(xy) == len(hd)):
            raise ValueError(f"robot arrays disagree in length: ids {len(ids)}, xy {len(xy)}, heading {len(hd)}")
        object.__setattr__(self, "robot_ids", ids)
        object.__setattr__(self, "robot_xy", xy)
        object.__setattr__(self, "robot_heading", hd)
        object.__setattr__(self, "parts", tuple(self.parts))

    @property
    def n_robots(self) -> int:
        return len(self.robot_ids)

    def part(self, part_id: int) -> PartState:
        for p in self.parts:
            if p.id == part_id:
                return p
        raise KeyError(f"no part with id {part_id} in state (have {[p.id for p in self.parts]})")

    def __eq__(self, other):
        if not isinstance(other, ArenaState):
            return NotImplemented
        return (
            self.stamp == other.stamp
            and self.seq == other.seq
            and np.array_equal(self.robot_ids, other.robot_ids)
            and np.array_equal(self.robot_xy, other.robot_xy)
            and np.array_equal(self.robot_heading, other.robot_heading, equal_nan=True)
            and self.parts == other.parts
            and self.light == other.light
            and self.stale == other.stale
        )


@dataclass(frozen=True)
class LightCommand:
    """Where the light should be: a target in table metres, intensity in [0, 1].

    ``stamp`` is the capture time of the state it was decided on (the light node
    refuses stamps outside its freshness window), ``seq`` counts per ``source``
    (the commanding process's name), and ``stale`` says the state was stale:
    the light never lights on such a command."""
    stamp: float
    seq: int
    x: float
    y: float
    intensity: float = 1.0
    radius: float = 0.2
    source: str = ""
    stale: bool = False


@dataclass(frozen=True)
class LightOutput:
    """What the light shows now, after the safety filter: sent by a light node
    whose backend is the twin, refreshed every tick so the twin's side can go
    dark on its own when the node stops."""
    stamp: float
    seq: int
    x: float
    y: float
    intensity: float
    radius: float


@dataclass(frozen=True)
class LightStatus:
    stamp: float
    seq: int
    state: str
    target_x: float | None
    target_y: float | None
    clamped: bool
    command_age: float | None
    link: str
    backend: str
    detail: str = ""


@dataclass(frozen=True)
class Heartbeat:
    stamp: float
    seq: int
    node: str


@dataclass(frozen=True)
class EStop:
    """engaged=True latches the light safe; engaged=False is the explicit reset,
    which the light takes only with a fresh stamp and an operator's name in
    ``source`` (counted by ``seq`` per operator)."""
    stamp: float
    seq: int
    engaged: bool
    source: str = ""
