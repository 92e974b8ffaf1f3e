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

from arena.geometry import at_goal, se2_apply, wrap_angle
from arena.messages import ArenaState, LightCommand
from arena.shapes import outline_on_table, part_centroid, part_outline, part_radius

from .baseline import BaselineController, BaselineParams, Goal, followers, packed_radius, way_in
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
    # A final turn with no face clear of the other parts counts as arrived
    # once its part is within this fraction of the waypoint's own tolerances
    # (``Goal.cornered_tolerance``; None: never): in a corner of the block a
    # turn only shoves the neighbours, or walks the swarm through them.
    cornered_factor: float | None = 0.85
    # A final-turn push is refused if it would move the part this far (m)
    # into touching another part, or its swarm would pass closer to one
    # than its own packed radius.
    shove: float = 0.006
    # The light leaves a finished push at once (``BaselineParams.release``),
    # for every push of the plan, the first of the next waypoint included.
    release: bool = True
    # Without ``release``, a push that stops with its part within this many
    # position tolerances of its waypoint still releases the light
    # (``BaselineParams.release_within``; 0: never), and with
    # ``release_on_arrival`` so does the hand-over to the next waypoint once
    # a part has arrived: left to crawl back from over the part, the light
    # draws direct robots on and they push the part 3-4 cm past its place.
    release_within: float = 0.0
    release_on_arrival: bool = False
    # A translating push's light stays within this many metres past where its
    # part's rear face will be once in place (``BaselineParams.stop_margin``;
    # None: the full ``push_leash``).
    stop_margin: float | None = None
    # An approach refused its way in ``BaselineParams.stall_refusals`` times
    # lets its waypoint wait behind the next one (``_check_refused``) rather
    # than push through whatever part is in the way.
    defer_refused: bool = False
    # A final turn with every face's push pressing its part into another
    # pushes one the swarm reaches clear of the others
    # (``BaselineParams.press_fallback``) rather than the face it is behind.
    press_fallback: bool = False
    # A part keeps sliding after its push stops -- phototaxis Kilobots take
    # about 2 s to turn away from it -- by about this many seconds (s) of its
    # speed: a push ends once the part, at its speed over the last
    # ``speed_window`` (s), would come to rest within the aimed tolerance
    # (0: once it is there).
    coast_time: float = 0.0
    speed_window: float = 1.0
    # After the last waypoint the light holds the swarm this long (s) and
    # the placed parts are checked again once they have come to rest.
    settle_time: float = 10.0
    # How often (s) the way in for the current push is checked for a placed
    # part that has been shoved into it (``_blocker``).
    block_check: float = 2.0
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
            path = grid.astar(centre, goal)
            if path is None:
                path = [np.asarray(centre, float), np.asarray(goal, float)]
            elif not grid.blocked[grid.index(goal)]:
                path[-1] = np.asarray(goal, float)
            # else the goal lies inside another part or its band (the staging
            # point behind a part pressed against a neighbour): the path ends
            # at the nearest free cell, and the light never leads the swarm
            # on into that part.
            self.path = path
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
        plain = BaselineParams()
        for name in ("release", "release_within", "stop_margin", "press_fallback"):
            if getattr(self.base_params, name) != getattr(plain, name):
                raise ValueError(f"BaselineParams.{name} is set per push by the assembly controller: "
                                 f"give it as AssemblyParams.{name}")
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
        self._release_next = False
        self._others_at = None
        self._router_ctrl: BaselineController | None = None
        self._track: list[tuple[float, float, float]] = []
        self._through_at: float | None = None
        self._settled_all = False
        self._blocked_at = -math.inf
        self._deferred: set[tuple[Waypoint, bool]] = set()
        # The push home of a part in the way (``_check_blocked``), and the
        # parts whose push home ended as it began (``_blocker`` skips them
        # until the next waypoint is reached).
        self._home_item: tuple[Waypoint, bool] | None = None
        self._no_block: set[int] = set()

    @property
    def done(self) -> bool:
        return self.k >= len(self.queue) and self._settled_all

    @property
    def waypoint(self) -> Waypoint | None:
        return None if self.k >= len(self.queue) else self.queue[self.k][0]

    @property
    def phase(self) -> str:
        if self.done:
            return "done"
        if self.k >= len(self.queue):
            return "settling"
        inner = getattr(self._pusher, "phase", "start")
        return f"wp {self.k + 1}/{len(self.queue)} part {self.waypoint.part}: {inner}"

    def path(self) -> list[np.ndarray] | None:
        """The A* path the light is leading the swarm along, if approaching."""
        if self._router_ctrl is not None and self._router_ctrl.phase == "approach":
            return self.router.path
        return None

    @staticmethod
    def reached(state: ArenaState, w: Waypoint, factor: float = 1.0, ahead=(0.0, 0.0)) -> bool:
        """Whether ``w``'s part is within ``factor`` of its tolerances, or
        would be once moved by ``ahead`` (m, table frame)."""
        try:
            ps = state.part(w.part)
        except KeyError:
            return False
        return at_goal((ps.x + ahead[0], ps.y + ahead[1], ps.theta), (w.x, w.y, w.theta),
                       factor * w.position_tolerance, factor * w.angle_tolerance)

    def _coast(self, state: ArenaState) -> tuple[float, float]:
        """Where (m, table frame) the current waypoint's part would slide on
        to if its push stopped now: ``coast_time`` of its recent velocity."""
        p = self.params
        w = self.waypoint
        if p.coast_time <= 0 or w is None:
            return 0.0, 0.0
        try:
            ps = state.part(w.part)
        except KeyError:
            return 0.0, 0.0
        t = float(state.stamp)
        if self._track and not 0.0 < t - self._track[-1][0] <= p.speed_window:
            self._track.clear()
        self._track.append((t, ps.x, ps.y))
        while len(self._track) > 2 and self._track[1][0] <= t - p.speed_window:
            self._track.pop(0)
        t0, x0, y0 = self._track[0]
        if t - t0 < 0.5 * p.speed_window:
            return 0.0, 0.0
        k = p.coast_time / (t - t0)
        return k * (ps.x - x0), k * (ps.y - y0)

    def _arrived(self, state: ArenaState) -> bool:
        w = self.waypoint
        return self.reached(state, w, self.params.aim_factor) or self.passed(state, w) or (
            self._pushing_now() and self.reached(state, w, self.params.aim_factor, self._coast(state)))

    def _next_of(self, w: Waypoint) -> Waypoint | None:
        """The waypoint after ``w`` of the same part in the plan (None: ``w``
        is that part's last)."""
        try:
            i = self.plan.waypoints.index(w)
        except ValueError:
            return None
        return next((q for q in self.plan.waypoints[i + 1:] if q.part == w.part), None)

    def via_target(self, state: ArenaState, w: Waypoint) -> tuple[float, float]:
        """Where (table m) ``w``'s part is to be brought: ``w``'s position,
        or for a via point (not the part's last waypoint) that the part has
        gone beyond towards its next waypoint, the nearest point of the way
        on (the segment from ``w`` to that one). A push that carried the
        part past a via point need not bring it back -- from where the next
        waypoint lies, where the swarm has no room: a T slid 2 cm past the
        point where it is turned, towards the mouth of the C it goes into,
        was pushed back from inside the mouth, the Kilobots shoving the C
        off its place again and again. Only its heading is still to be
        brought in, by a turn where it is."""
        nxt = self._next_of(w)
        try:
            ps = state.part(w.part)
        except KeyError:
            return w.x, w.y
        if nxt is None:
            return w.x, w.y
        ab = np.array([nxt.x - w.x, nxt.y - w.y])
        length = float(np.linalg.norm(ab))
        if length < 1e-9:
            return w.x, w.y
        along = float(np.clip((np.array([ps.x - w.x, ps.y - w.y]) @ ab) / length, 0.0, length))
        return w.x + ab[0] / length * along, w.y + ab[1] / length * along

    def passed(self, state: ArenaState, w: Waypoint) -> bool:
        """Whether ``w``'s part, ``w`` being a via point, has gone past it
        towards its next waypoint and is within the aimed tolerances of that
        way on (``via_target``) and of ``w``'s heading."""
        if self._next_of(w) is None:
            return False
        try:
            ps = state.part(w.part)
        except KeyError:
            return False
        x, y = self.via_target(state, w)
        if (x, y) == (w.x, w.y):
            return False
        f = self.params.aim_factor
        return at_goal(ps.pose, (x, y, w.theta), f * w.position_tolerance, f * w.angle_tolerance)

    def _steer_via(self, state: ArenaState) -> None:
        """The pushers of a via point aim at ``via_target``: a part gone past
        it along the way on is turned where it is, not pushed back."""
        w = self.waypoint
        rc = self._router_ctrl
        if w is None or rc is None or self._next_of(w) is None:
            return
        x, y = self.via_target(state, w)
        # The hand pusher (and the learned pusher's router and final turn)
        # aim at it; so does the learned mover.
        if (rc.goal.x, rc.goal.y) != (x, y):
            rc.goal = dataclasses.replace(rc.goal, x=float(x), y=float(y))
        mover = getattr(self._pusher, "mover", None)
        if mover is not None:
            mover.goal[:2] = (x, y)

    def _pushing_now(self) -> bool:
        return getattr(self._router_ctrl, "phase", None) == "push"

    def _releasing(self) -> bool:
        """Whether the push being left now hands the next one the light
        released (``BaselineController.releases``) rather than still moving."""
        return self._pushing_now() and self._router_ctrl.releases()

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

    def _way_in_clearance(self, state: ArenaState, w: Waypoint) -> float:
        """How close (m) a translating push of ``w``'s part straight at ``w``
        brings its swarm to another part on the way in: from the staging
        point behind the part to the face it meets."""
        return float(clearance(self._way_in(state, w), self._others(state, w.part)).min())

    def _way_in(self, state: ArenaState, w: Waypoint) -> np.ndarray:
        """The swarm's way in (12 points, table m) for ``_way_in_clearance``."""
        cfg = self.plan.part(w.part)
        ps = state.part(w.part)
        com = se2_apply(ps.pose, part_centroid(cfg))
        # The way the part is pushed: its pose from here to the waypoint (an
        # L's centre of mass is not its pose's origin).
        d = np.array([w.x - ps.x, w.y - ps.y])
        u = d / max(float(np.linalg.norm(d)), 1e-9)
        rim = outline_on_table(cfg, ps.pose) - com
        front = float((rim @ u).min())
        reach = part_radius(cfg) + self.robot_radius + self.base_params.standoff \
            + packed_radius(self.robot_radius, state.n_robots)
        return way_in(com, u, reach, front - self.robot_radius, n=12)

    def _blocker(self, state: ArenaState, w: Waypoint) -> int | None:
        """The placed part that stands in the way of pushing ``w``'s part
        straight at ``w`` (closer to the way in than a robot's radius), when
        that part is off its place and can itself be pushed back clear of
        the others; else None. A part shoved on into a neighbour can only
        be brought back from that neighbour's side: pushing the neighbour
        home first brings both back."""
        way = self._way_in(state, w)
        worst, worst_d = None, self.robot_radius
        for ps in state.parts:
            if ps.id == w.part or ps.id not in self.placed or ps.id in self._no_block:
                continue
            d = float(clearance(way, pieces_at(self.plan.part(ps.id), ps.pose)).min())
            if d < worst_d:
                worst, worst_d = ps.id, d
        if worst is None:
            return None
        home = self.placed[worst]
        if self.reached(state, home, self.params.aim_factor) or any(q.part == worst for q, _ in self.queue[self.k:]):
            return None
        return worst if self._way_in_clearance(state, home) >= self.robot_radius else None

    def _check_blocked(self, state: ArenaState) -> bool:
        """Every ``block_check`` s while the current part is off its waypoint:
        a placed part in the way (``_blocker``) is pushed home first."""
        t = float(state.stamp)
        if t - self._blocked_at < self.params.block_check:
            return False
        self._blocked_at = t
        w = self.waypoint
        try:
            if self.reached(state, w, self.params.aim_factor) or self._router_ctrl.final_turn:
                return False
            pid = self._blocker(state, w)
        except KeyError:
            return False
        if pid is None:
            return False
        self._home_item = (self.placed[pid], True)
        self.queue.insert(self.k, self._home_item)
        self._pusher = None
        self._release_next = self._releasing()
        return True

    def _check_refused(self, state: ArenaState) -> bool:
        """An approach refused ``stall_refusals`` times for want of a clear
        way in would next push regardless, through whatever part is in the
        way (a square pushed back towards the block from beyond it drives
        the swarm through its neighbours). Instead: a part already within
        its tolerance counts as arrived; else its waypoint waits behind the
        next one of another part (once, until some waypoint is reached:
        pushing that part changes the way in); only with nothing else to do
        does it push regardless. True if the waypoint counted as arrived."""
        rc = self._router_ctrl
        if not self.params.defer_refused or rc is None or rc.phase != "approach" \
                or rc.refused < rc.params.stall_refusals:
            return False
        item = self.queue[self.k]
        try:
            if self.reached(state, item[0], self.params.slip_factor):
                self._finish(state)
                return True
        except KeyError:
            return False
        later = [j for j in range(self.k + 1, len(self.queue)) if self.queue[j][0].part != item[0].part]
        if item in self._deferred or not later:
            return False
        self._deferred.add(item)
        self.queue.insert(later[0], self.queue.pop(self.k))
        self._pusher = None
        self._release_next = False
        return False

    def _next_push_back(self, state: ArenaState) -> None:
        """Of the push-backs due now, the one whose swarm can come in clear of
        the other parts goes first: a part shoved into a neighbour can only
        be pushed back from that neighbour's side, and pushing the neighbour
        back first (from its free side) often brings both home."""
        end = self.k
        while end < len(self.queue) and self.queue[end][1]:
            end += 1
        if end - self.k < 2:
            return
        try:
            room = [self._way_in_clearance(state, q) for q, _ in self.queue[self.k:end]]
        except KeyError:
            return
        best = self.k + int(np.argmax(room))
        self.queue.insert(self.k, self.queue.pop(best))

    def _start(self, state: ArenaState) -> None:
        self._next_push_back(state)
        w, replaced = self.queue[self.k]
        cfg = self.plan.part(w.part)
        bp = BaselineParams(**{**self.base_params.__dict__, "part_radius": part_radius(cfg),
                               "robot_radius": self.robot_radius, "light_radius": self.light_radius,
                               "intensity": self.intensity})
        bp = dataclasses.replace(bp, centroid=tuple(float(v) for v in part_centroid(cfg)),
                                 outline=tuple(tuple(float(v) for v in q) for q in part_outline(cfg)),
                                 release=self.params.release,
                                 release_within=self.params.release_within * w.position_tolerance or None,
                                 stop_margin=self.params.stop_margin, press_fallback=self.params.press_fallback)
        a = self.params.aim_factor
        f = self.params.cornered_factor
        ctrl = BaselineController(Goal(w.part, w.x, w.y, w.theta, a * w.position_tolerance, a * w.angle_tolerance,
                                       turn_zone=self.params.turn_zone_factor * w.position_tolerance,
                                       cornered_tolerance=None if f is None else (f * w.position_tolerance,
                                                                                  f * w.angle_tolerance)),
                                  bp, bound=self.bound, router=self.router, blocked=self._blocked,
                                  clearance=self._clearance)
        if self._last is not None and not self._release_next:
            ctrl.follow_on(self._last)
        self.router.path = None
        self._track = []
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

    def _blocked(self, state: ArenaState, u: np.ndarray, corridor: np.ndarray, radius: float,
                 press: bool = True) -> bool:
        """``BaselineController.blocked`` for the final turn: the swarm's way in
        passes another part, or (``press``) the push would press the part into one."""
        w = self.waypoint
        if w is None:
            return False
        others = self._others(state, w.part)
        if not others:
            return False
        if float(clearance(corridor, others).min()) < radius:
            return True
        if not press:
            return False
        ps = state.part(w.part)
        rim = sample_outline(outline_on_table(self.plan.part(w.part), ps.pose), 0.01)
        return float(clearance(rim + np.asarray(u, float) * self.params.shove, others).min()) <= 0.001

    def _settled(self, state: ArenaState) -> bool:
        """The hand pusher's final turn has brought the heading in, inside its zone."""
        c = self._router_ctrl
        return bool(c is not None and c.final_turn and c.at_goal(state))

    def _finish(self, state: ArenaState) -> None:
        item = self.queue[self.k]
        w = item[0]
        self.records[-1].reached = float(state.stamp)
        if item is self._home_item:
            # A part in the way whose push home ends as it starts (near enough
            # its place to count as arrived -- a cornered final turn -- though
            # off its aimed tolerance) would be found in the way again at the
            # next check, and the push it blocks restarted every
            # ``block_check`` s without end.
            if float(state.stamp) - self.records[-1].started < self.params.block_check:
                self._no_block.add(w.part)
            self._home_item = None
        else:
            self._no_block.clear()
        self._deferred.clear()
        # Only a part's last waypoint places it.
        if self.plan.final_waypoints()[w.part] == w:
            self.placed[w.part] = w
        self.k += 1
        # The part has arrived: with ``release`` or ``release_on_arrival`` the
        # light leaves its push at once rather than crawl back over the part.
        self._release_next = self._pushing_now() and (self.params.release or self.params.release_on_arrival)
        self._pusher = None
        # The part just brought in may still be sliding: it is checked at the
        # next waypoint or once everything has settled.
        self._check_placed(state, skip=w.part)

    def _check_placed(self, state: ArenaState, skip: int | None = None) -> None:
        """Any placed part knocked out of place goes back before the plan goes on."""
        for pid, pw in self.placed.items():
            pending = any(q.part == pid for q, _ in self.queue[self.k:])
            if pid != skip and not pending and not self.reached(state, pw, self.params.slip_factor):
                self.queue.insert(self.k, (pw, True))

    def _in_place(self, state: ArenaState) -> bool:
        """Whether every waypoint of the plan has been reached, only push-backs
        are left, and every part is within its tolerance (``slip_factor``, as
        ``_check_placed`` judges it). A push-back aims at the aimed fraction
        of the tolerance; in a block of squares its push shoves the
        neighbours out in turn, so it is not kept on once every part is in."""
        rest = self.queue[self.k:]
        if not rest or not all(replaced for _, replaced in rest):
            return False
        final = self.plan.final_waypoints()
        try:
            return set(self.placed) == set(final) and all(
                self.reached(state, w, self.params.slip_factor) for w in final.values())
        except KeyError:
            return False

    # ------------------------------------------------------------ the decision
    def decide(self, state: ArenaState) -> LightCommand:
        if not state.stale:
            if self._in_place(state):
                # Every part in: the push-backs left are dropped, and the
                # parts are checked again once they have settled.
                del self.queue[self.k:]
                self._pusher = None
                self._home_item = None
            while self.k < len(self.queue) and self._pusher is not None and (
                    self._arrived(state) or self._settled(state)):
                self._finish(state)
            if self.done:
                return self._emit(state, self._hold_xy(state), 0.0)
            if self.k >= len(self.queue):
                # Every waypoint reached: hold the swarm where it is, away from
                # the parts, until they have stopped; then check them all.
                if self._through_at is None:
                    self._through_at = float(state.stamp)
                if float(state.stamp) - self._through_at < self.params.settle_time:
                    return self._emit(state, self._swarm_xy(state), self.intensity)
                self._check_placed(state)
                if self.k >= len(self.queue):
                    self._settled_all = True
                    return self._emit(state, self._hold_xy(state), 0.0)
                self._through_at = None
            if self._pusher is not None:
                self._check_blocked(state)
            if self._pusher is not None and self._check_refused(state):
                return self.decide(state)
            if self._pusher is None:
                self._start(state)
                if self.reached(state, self.waypoint, self.params.aim_factor) or self.passed(state, self.waypoint):
                    return self.decide(state)
        elif self._pusher is None:
            return self._emit(state, self._hold_xy(state), 0.0 if self._last is None else self._last.intensity)
        if not state.stale:
            self._steer_via(state)
        cmd = self._pusher.decide(state)
        return self._emit(state, (cmd.x, cmd.y), cmd.intensity, cmd.radius)

    def _swarm_xy(self, state: ArenaState):
        """The swarm's median (the robots near the light, as the pushers
        count it): a light there stops robots pressing on a part soonest."""
        if not state.n_robots:
            return self._hold_xy(state)
        light = None if state.light is None else (state.light.x, state.light.y)
        bp = self.base_params
        xy = followers(state.robot_xy, light, bp.follow_radius or self.light_radius, bp.follow_min)
        return tuple(np.median(xy, axis=0))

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
    ``polygons`` (P, M, 2: every piece with the same number of corners, as
    the rectangles of ``arena.shapes`` are); 0 for a point inside one.

    ``arena.geometry.nearest_on_edges`` (with ``points_in_polygon``) gives
    the same for one polygon at a time; this takes all pieces in one pass
    (2.5-5x faster for the 3-12 pieces and 8-56 points of a decision), as it
    runs several times per decision."""
    points = np.asarray(points, float).reshape(-1, 2)
    if not polygons:
        return np.full(len(points), np.inf)
    if len({len(p) for p in polygons}) > 1:
        raise ValueError("clearance: every piece must have the same number of corners")
    # Nearest point on each edge, and inside a convex polygon when on the
    # inner side of all its edges.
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
