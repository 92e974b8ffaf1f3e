"""The assembly controller: an assembly plan's waypoints, one push at a time.

For each waypoint in turn a pusher brings its part there: the hand-coded
pusher (``controller.baseline``: gather, approach, push, choosing between a
translating and a turning push by the paper's ``w_des``) or the learned
movement policies (``controller.movement``: the policy with the nearest
``w``, the world rotated so the push is +x and mirrored for clockwise turns),
with the hand-coded gather and approach around them. While approaching, the
light leads the swarm along an A* path (``controller.routing``) round every
part — placed ones included — to the staging point behind the part. After
each waypoint, every part already placed is checked; one knocked out of its
tolerance is pushed back before the plan goes on.

It reads an ``ArenaState`` and returns a ``LightCommand`` like every
controller; the time it sees is ``state.stamp``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from arena.geometry import wrap_angle
from arena.messages import ArenaState, LightCommand
from arena.shapes import outline_on_table, part_centroid, part_outline, part_radius

from .baseline import BaselineController, BaselineParams, Goal
from .movement import desired_w
from .plan import AssemblyPlan, Waypoint, pieces_at
from .routing import Grid, RoutingParams, carrot, sample_outline


@dataclass(frozen=True)
class AssemblyParams:
    # How far along the A* path ahead of the swarm the light leads (m).
    lead: float = 0.05
    # Replan at least this often (s), and whenever a part moved this much (m).
    replan_every: float = 10.0
    replan_move: float = 0.01
    # The pusher aims this fraction of a waypoint's tolerances, so that the
    # coast after the light moves on and the next part's push leave it inside.
    aim_factor: float = 0.6
    # A placed part is pushed back once it is this many tolerances off its place.
    slip_factor: float = 1.0
    # The final turn: within this fraction of the position tolerance a part
    # still off in heading is only turned (``Goal.turn_zone``), and it is
    # done once its heading is within the aimed tolerance anywhere there.
    turn_zone_factor: float = 0.85
    # A final-turn push is refused if it would move the part this far (m)
    # into touching another part, or its swarm would pass closer to one
    # than its own packed radius.
    shove: float = 0.006
    # The light leaves a finished push at once (``BaselineParams.release``),
    # for every push of the plan, the first of the next waypoint included.
    release: bool = True
    routing: RoutingParams = field(default_factory=RoutingParams)


@dataclass
class WaypointRecord:
    """What happened at one waypoint (times in s of ``state.stamp``)."""
    index: int
    part: int
    started: float
    reached: float | None = None
    replaced: bool = False        # a push back of a placed part that slipped


class AStarRouter:
    """``BaselineController.router``: the light leads the swarm along an A*
    path round all parts to the approach goal, replanned as things move."""

    def __init__(self, plan: AssemblyPlan, table: tuple[float, float], params: AssemblyParams):
        self.plan = plan
        self.table = table
        self.params = params
        self.path: list[np.ndarray] | None = None
        self._planned_at = -math.inf
        self._key: np.ndarray | None = None

    def obstacles(self, state: ArenaState) -> list[np.ndarray]:
        out = []
        for ps in state.parts:
            try:
                cfg = self.plan.part(ps.id)
            except StopIteration:
                continue
            out.extend(pieces_at(cfg, (ps.x, ps.y, ps.theta)))
        return out

    def __call__(self, state: ArenaState, centre, goal, spread: float) -> np.ndarray:
        p = self.params
        key = np.concatenate([np.asarray(goal, float)] + [[ps.x, ps.y, ps.theta] for ps in state.parts])
        moved = self._key is None or len(key) != len(self._key) or float(np.max(np.abs(key - self._key))) > p.replan_move
        if self.path is None or moved or state.stamp - self._planned_at >= p.replan_every:
            rp = RoutingParams(cell=p.routing.cell, q=p.routing.q, gain=p.routing.gain,
                               clearance=p.routing.clearance + 0.5 * max(spread, 0.0), d_min=p.routing.d_min)
            grid = Grid(self.table[0], self.table[1], self.obstacles(state), rp)
            self.path = grid.astar(centre, goal) or [np.asarray(centre, float), np.asarray(goal, float)]
            self.path[-1] = np.asarray(goal, float)
            self._planned_at = float(state.stamp)
            self._key = key
        return carrot(self.path, centre, p.lead)


PusherFactory = Callable[[Waypoint, BaselineController], object]


class AssemblyController:
    """Brings the plan's parts through their waypoints in order.

    Parameters
    ----------
    plan : AssemblyPlan
    table : (width, height) of the table (m), for the routing grid.
    robot_radius, light_radius, intensity : the arena's robot radius (m), the
        light radius (m) and intensity [0, 1] the pusher commands.
    bound : polygon the light may be aimed at (table frame, m).
    learned : None for the hand-coded pusher, or a function
        ``(waypoint, router) -> controller`` that wraps the hand-coded router
        round a learned mover (``deploy`` builds it from policy files).
    """

    def __init__(self, plan: AssemblyPlan, table: tuple[float, float], robot_radius: float = 0.0165,
                 light_radius: float = 0.2, intensity: float = 1.0, bound=None,
                 learned: PusherFactory | None = None, params: AssemblyParams | None = None,
                 baseline: BaselineParams | None = None):
        self.plan = plan
        self.table = (float(table[0]), float(table[1]))
        self.params = params or AssemblyParams()
        self.base_params = baseline or BaselineParams()
        self.robot_radius = robot_radius
        self.light_radius = light_radius
        self.intensity = intensity
        self.bound = bound
        self.learned = learned
        self.router = AStarRouter(plan, self.table, self.params)
        self.reset()

    # ------------------------------------------------------------ bookkeeping
    def reset(self) -> None:
        self.queue: list[tuple[Waypoint, bool]] = [(w, False) for w in self.plan.waypoints]
        self.k = 0
        self.records: list[WaypointRecord] = []
        self.placed: dict[int, Waypoint] = {}
        self.seq = 0
        self._last: LightCommand | None = None
        self._pusher = None
        self._pushing = False
        self._others_at = None
        self._router_ctrl: BaselineController | None = None

    @property
    def done(self) -> bool:
        return self.k >= len(self.queue)

    @property
    def waypoint(self) -> Waypoint | None:
        return None if self.done else self.queue[self.k][0]

    @property
    def phase(self) -> str:
        if self.done:
            return "done"
        inner = getattr(self._pusher, "phase", "start")
        return f"wp {self.k + 1}/{len(self.queue)} part {self.waypoint.part}: {inner}"

    def path(self) -> list[np.ndarray] | None:
        """The A* path the light is leading the swarm along, if approaching."""
        if self._router_ctrl is not None and self._router_ctrl.phase == "approach":
            return self.router.path
        return None

    @staticmethod
    def reached(state: ArenaState, w: Waypoint, factor: float = 1.0) -> bool:
        try:
            ps = state.part(w.part)
        except KeyError:
            return False
        return bool(math.hypot(w.x - ps.x, w.y - ps.y) <= factor * w.position_tolerance
                    and abs(float(wrap_angle(w.theta - ps.theta))) <= factor * w.angle_tolerance)

    def push_mode(self, state: ArenaState) -> tuple[str, float]:
        """How the current waypoint is being pushed: ``("translate" | "rotate",
        w_des)`` for the hand pusher (rotate above ``rotate_above``), or
        ``("policy w=...", w_des)`` for the learned one."""
        w = self.waypoint
        ps = state.part(w.part)
        wd = desired_w(np.array([w.x - ps.x, w.y - ps.y]), float(wrap_angle(w.theta - ps.theta)))
        if self.learned is not None and hasattr(self._pusher, "mover"):
            ws = self._pusher.mover.policies.ws
            return f"policy w={float(ws[int(np.argmin(np.abs(ws - wd)))]):g}", wd
        return ("rotate" if wd >= self.base_params.rotate_above else "translate"), wd

    def _start(self, state: ArenaState) -> None:
        w, replaced = self.queue[self.k]
        cfg = self.plan.part(w.part)
        bp = BaselineParams(**{**self.base_params.__dict__, "part_radius": part_radius(cfg),
                               "robot_radius": self.robot_radius, "light_radius": self.light_radius,
                               "intensity": self.intensity})
        bp = dataclasses.replace(bp, centroid=tuple(float(v) for v in part_centroid(cfg)),
                                 outline=tuple(tuple(float(v) for v in q) for q in part_outline(cfg)),
                                 release=self.params.release)
        a = self.params.aim_factor
        ctrl = BaselineController(Goal(w.part, w.x, w.y, w.theta, a * w.position_tolerance, a * w.angle_tolerance,
                                       turn_zone=self.params.turn_zone_factor * w.position_tolerance),
                                  bp, bound=self.bound, router=self.router, blocked=self._blocked,
                                  clearance=self._clearance)
        if self._last is not None and not (self.params.release and self._pushing):
            ctrl.follow_on(self._last)
        self.router.path = None
        self._router_ctrl = ctrl
        aimed = dataclasses.replace(w, position_tolerance=a * w.position_tolerance, angle_tolerance=a * w.angle_tolerance)
        self._pusher = ctrl if self.learned is None else self.learned(aimed, ctrl)
        self.records.append(WaypointRecord(self.k, w.part, float(state.stamp), replaced=replaced))

    def _others(self, state: ArenaState, moving: int) -> list[np.ndarray]:
        """The convex pieces (table frame) of every part but ``moving``, made once a state."""
        if self._others_at is not None and self._others_at[0] is state and self._others_at[1] == moving:
            return self._others_at[2]
        out = []
        for ps in state.parts:
            if ps.id == moving:
                continue
            try:
                out.extend(pieces_at(self.plan.part(ps.id), (ps.x, ps.y, ps.theta)))
            except StopIteration:
                continue
        self._others_at = (state, moving, out)
        return out

    def _clearance(self, state: ArenaState, points: np.ndarray) -> np.ndarray:
        """``BaselineController.clearance``: distance (m) from each point to
        the nearest part other than the one being pushed."""
        w = self.waypoint
        points = np.asarray(points, float).reshape(-1, 2)
        if w is None:
            return np.full(len(points), np.inf)
        return clearance(points, self._others(state, w.part))

    def _blocked(self, state: ArenaState, u: np.ndarray, corridor: np.ndarray, radius: float) -> bool:
        """``BaselineController.blocked`` for the final turn: the swarm's way in
        passes another part, or the push would press the part into one."""
        w = self.waypoint
        if w is None:
            return False
        others = self._others(state, w.part)
        if not others:
            return False
        if float(clearance(corridor, others).min()) < radius:
            return True
        ps = state.part(w.part)
        rim = sample_outline(outline_on_table(self.plan.part(w.part), ps.pose), 0.01)
        return float(clearance(rim + np.asarray(u, float) * self.params.shove, others).min()) <= 0.001

    def _settled(self, state: ArenaState) -> bool:
        """The hand pusher's final turn has brought the heading in, inside its zone."""
        c = self._router_ctrl
        return bool(c is not None and c.final_turn and c.at_goal(state))

    def _finish(self, state: ArenaState) -> None:
        w, _ = self.queue[self.k]
        self.records[-1].reached = float(state.stamp)
        # Only a part's last waypoint places it.
        if self.plan.final_waypoints()[w.part] == w:
            self.placed[w.part] = w
        self.k += 1
        self._pushing = getattr(self._router_ctrl, "phase", None) == "push"
        self._pusher = None
        # Any placed part knocked out of place goes back before the plan goes on.
        for pid, pw in self.placed.items():
            pending = any(q.part == pid for q, _ in self.queue[self.k:])
            if not pending and not self.reached(state, pw, self.params.slip_factor):
                self.queue.insert(self.k, (pw, True))

    # ------------------------------------------------------------ the decision
    def decide(self, state: ArenaState) -> LightCommand:
        if not state.stale:
            while not self.done and self._pusher is not None and (
                    self.reached(state, self.waypoint, self.params.aim_factor) or self._settled(state)):
                self._finish(state)
            if self.done:
                return self._emit(state, self._hold_xy(state), 0.0)
            if self._pusher is None:
                self._start(state)
                if self.reached(state, self.waypoint, self.params.aim_factor):
                    return self.decide(state)
        elif self._pusher is None:
            return self._emit(state, self._hold_xy(state), 0.0 if self._last is None else self._last.intensity)
        cmd = self._pusher.decide(state)
        return self._emit(state, (cmd.x, cmd.y), cmd.intensity, cmd.radius)

    def _hold_xy(self, state: ArenaState):
        if self._last is not None:
            return self._last.x, self._last.y
        if state.n_robots:
            return tuple(np.median(state.robot_xy, axis=0))
        return 0.0, 0.0

    def _emit(self, state: ArenaState, xy, intensity: float, radius: float | None = None) -> LightCommand:
        self.seq += 1
        cmd = LightCommand(float(state.stamp), self.seq, float(xy[0]), float(xy[1]), float(intensity),
                           self.light_radius if radius is None else float(radius))
        self._last = cmd
        return cmd


def clearance(points: np.ndarray, polygons: list[np.ndarray]) -> np.ndarray:
    """Distance (m) from each point (N, 2) to the nearest of convex
    ``polygons``; 0 for a point inside one."""
    points = np.asarray(points, float).reshape(-1, 2)
    if not polygons:
        return np.full(len(points), np.inf)
    if len({len(p) for p in polygons}) > 1:
        return np.min([clearance(points, [p]) for p in polygons], axis=0)
    # All pieces at once (they are rectangles): nearest point on each edge,
    # and inside a convex polygon when on the inner side of all its edges.
    a = np.asarray(polygons, float)                                   # (P, M, 2)
    ab = np.roll(a, -1, axis=1) - a
    ap = points[None, :, None, :] - a[:, None]                         # (P, N, M, 2)
    t = np.clip(np.einsum("pnmk,pmk->pnm", ap, ab) / np.einsum("pmk,pmk->pm", ab, ab)[:, None], 0.0, 1.0)
    d2 = np.sum((ap - t[..., None] * ab[:, None]) ** 2, axis=-1).min(axis=2)          # (P, N)
    cross = ab[:, None, :, 0] * ap[..., 1] - ab[:, None, :, 1] * ap[..., 0]          # (P, N, M)
    inside = np.all(cross >= 0.0, axis=2) | np.all(cross <= 0.0, axis=2)
    d = np.sqrt(d2)
    d[inside] = 0.0
    return d.min(axis=0)
