"""Hand-coded light controller: push one part to a goal pose.

The light is a point attractor for the swarm. The controller gathers the swarm
behind the part (on the side away from where the part must go), then pushes
with the light a little past the part, offset sideways to turn it, and
regathers when the swarm spreads or slips round to the front. This is the
gather-then-push scheme of global-input Kilobot work, with a detour around the
part so that the swarm never walks into the part on its way behind it.

It reads an ``ArenaState`` and returns a ``LightCommand``; it knows nothing of
where the state comes from.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from arena.geometry import at_goal as pose_at_goal
from arena.geometry import clamp_to_polygon, wrap_angle
from arena.messages import ArenaState, LightCommand

PHASES = ("gather", "approach", "push", "done")


def packed_radius(robot_radius: float, n_robots: int) -> float:
    """Radius (m) of a disc holding ``n_robots`` robots of ``robot_radius``
    (m) packed at a density of 0.85."""
    return robot_radius * math.sqrt(max(n_robots, 1) / 0.85)


def followers(xy: np.ndarray, light, radius: float, min_fraction: float) -> np.ndarray:
    """The robots (N, 2) within ``radius`` (m) of the ``light`` (x, y; None:
    unknown), or all of them when fewer than 3 or ``min_fraction`` of them
    are: robots that lost a faint light do not drag the swarm's position away."""
    if light is None:
        return xy
    near = np.linalg.norm(xy - np.asarray(light, float)[:2], axis=1) <= radius
    return xy[near] if near.sum() >= max(3, min_fraction * len(xy)) else xy


def way_in(com, u, back: float, on: float, lateral: float = 0.0, n: int = 8) -> np.ndarray:
    """A swarm's way in to push along unit ``u``: ``n`` points (table m) from
    ``back`` (m) behind the centre of mass ``com`` to ``on`` (m) along ``u``
    from it (negative: short of it), offset ``lateral`` (m) along ``u``
    turned +90 degrees."""
    u = np.asarray(u, float)
    side = np.array([-u[1], u[0]]) * lateral
    start = np.asarray(com, float) - u * back + side
    end = np.asarray(com, float) + u * on + side
    return start + np.linspace(0.0, 1.0, n)[:, None] * (end - start)


@dataclass(frozen=True)
class Goal:
    part: int
    x: float
    y: float
    theta: float
    position_tolerance: float = 0.02
    angle_tolerance: float = math.radians(10.0)
    # The final turn (m; None: none): a part this close to its goal position
    # but still off in heading is only turned, by a push at one end of a face
    # whose approach is clear of other parts, and counts as arrived once its
    # heading is within tolerance anywhere in this zone. Near other parts a
    # translating push would shove them; a turning one at the free end need not.
    turn_zone: float | None = None
    # A final turn with no face whose push is clear of the other parts (a
    # square set in a corner of the block, every push pressing it into a
    # neighbour or its way in running through one) counts as arrived once
    # the part is within these tolerances (m, rad; None: never): there the
    # turn can only shove the neighbours, and a part inside its waypoint's
    # own tolerance needs no more.
    cornered_tolerance: tuple[float, float] | None = None


@dataclass(frozen=True)
class BaselineParams:
    # Half-size of the part's footprint (circumscribed radius) and the robot radius.
    part_radius: float = 0.106
    robot_radius: float = 0.0165
    # How far ahead of the swarm the light leads while routing: close enough that
    # robots heading straight for it trace the light's own path.
    lead: float = 0.04
    # Where the light sits while pushing: this far beyond the part centre, far
    # enough that robots behind the part all push along nearly the same line.
    push_reach: float = 0.15
    # Lateral offset of the light per radian of heading error, capped as a
    # fraction of the part radius (about 5/8 of the half-length turns best).
    turn_gain: float = 0.25
    turn_max_fraction: float = 0.625
    # Above this translation/rotation ratio (the paper's w_des) push for rotation.
    rotate_above: float = 0.4
    # Swarm spread (80th percentile distance to the median) as multiples of the
    # radius of the swarm packed into a disc: gathered below ``spread_ok``,
    # scattered above ``spread_max``.
    spread_ok: float = 1.05
    spread_max: float = 1.8
    # Fraction of robots that must stay behind the part while pushing.
    behind_min: float = 0.5
    # Largest angle between the swarm->part line and the push direction.
    misalign_max: float = math.radians(40.0)
    # Standoff behind the part where the swarm gathers before a push.
    standoff: float = 0.05
    arrive: float = 0.03
    # Seconds without 5 mm of progress after which an approach counts as
    # arrived: a wall or another part can keep the swarm from the ideal spot.
    stall_seconds: float = 15.0
    intensity: float = 1.0
    light_radius: float = 0.2
    # Centre of mass in the part frame (m): pushes are aimed through it, and
    # a push's turning sense is judged about it (L, T and C have it off the
    # frame origin).
    centroid: tuple[float, float] = (0.0, 0.0)
    # The part's outline in its frame (m; None: a disc of ``part_radius``): a
    # push offset sideways to turn the part is kept this far inside the
    # outline's extent across the push (``edge_margin``, m), so that the swarm
    # still meets the part — the end of an L's or a T's 5 cm bar is much
    # narrower than the part radius.
    outline: tuple[tuple[float, float], ...] | None = None
    edge_margin: float = 0.02
    # The swarm is the robots within this distance of the light (m; None: the
    # light radius): robots that lost a faint light do not drag the swarm
    # position away. Below ``follow_min`` of the robots, all of them count.
    follow_radius: float | None = None
    follow_min: float = 0.4
    # While pushing, the light is at most this far ahead of the swarm (m), so
    # that robots whose sensors need the bright part of the spot keep it.
    push_leash: float = 0.2
    # Fastest the commanded light moves (m/s): a phototaxis Kilobot zigzags
    # towards the light at well under its 1 cm/s and loses a faster one.
    light_speed: float = 0.008
    # Among other parts (``clearance`` given): a translating push whose swarm
    # would come within this fraction of its packed radius of another part
    # on its way in is moved to a clear line -- without the turning offset,
    # or swung by up to ``clear_swing`` -- so that the swarm does not push a
    # neighbour along with the part (a square's side flush with a placed
    # square's top, say).
    clear_fraction: float = 0.5
    clear_swing: float = math.radians(45.0)
    # When a push stops (the part arrived, or the swarm fell out of line or
    # spread), the light goes straight to its new target by the swarm
    # instead of crawling back at ``light_speed``: left where it was, over
    # or past the part, it draws the robots on and they push the part on by
    # a centimetre or two -- past its place, or into a placed neighbour.
    release: bool = False
    # A push that stops with its part this close to its goal (m) releases
    # the light even without ``release`` (None: never): there the robots'
    # push on takes the part past its place and into its neighbours --
    # direct robots, following a light that crawls back from over the part,
    # push it on by 3-4 cm in the next 5 s.
    release_within: float | None = None
    # Among other parts (``clearance`` given): an approach that stalls short
    # of its staging point counts as arrived only if the swarm's straight
    # way to the part keeps ``stall_clear`` of its packed radius from every
    # other part -- else the push would drive it through a placed neighbour
    # (the staging point of a part pressed against another lies beyond
    # that one). After ``stall_refusals`` refusals it pushes regardless.
    stall_clear: float = 0.25
    stall_refusals: int = 4
    # A translating push's light is at most this far (m) beyond where the
    # part's rear face will be once the part is at its goal (None:
    # ``push_leash`` throughout): the robots pressing on that face run out
    # of light there instead of carrying the part past its place into a
    # neighbour (a robot's radius and a little more).
    stop_margin: float | None = None
    # A final turn whose every face is ``blocked`` pushes the best face whose
    # only fault is pressing the part into another (``blocked`` with
    # ``press=False`` clear) before falling back on the face the swarm is
    # behind, whose way in may run through the other parts.
    press_fallback: bool = False


@dataclass
class BaselineController:
    goal: Goal
    params: BaselineParams = field(default_factory=BaselineParams)
    bound: tuple[tuple[float, float], ...] | None = None
    # Where the light goes to bring the swarm at ``centre`` to ``goal`` while
    # approaching: router(state, centre, goal, spread) -> light target (m).
    # None: straight, with a detour round the goal part only.
    router: Callable | None = None
    # Whether a push along unit ``u`` by a swarm of ``radius`` (m) moving along
    # ``corridor`` (K, 2) would strike or (with ``press``) shove another part:
    # blocked(state, u, corridor, radius, press=True) -> bool. None: nothing
    # else is there.
    blocked: Callable | None = None
    # Distance (m) from each of ``points`` (N, 2) to the nearest other part:
    # clearance(state, points) -> (N,). None: nothing else is there.
    clearance: Callable | None = None
    phase: str = "gather"
    seq: int = 0
    _detour_side: float = 0.0
    _gather_at: np.ndarray | None = None
    _best: float = math.inf
    _best_at: float | None = None
    _last: tuple | None = None
    _last_stamp: float | None = None
    final_turn: bool = False
    _box: tuple | None = None
    _released: bool = False
    # Distance (m) of the part from its goal at the last decision.
    _goal_dist: float = math.inf
    _shape: tuple | None = None
    # Stalled approaches refused for want of a clear way in, this push.
    refused: int = 0
    # The last final-turn push found no face clear of the other parts.
    cornered: bool = False

    def reset(self):
        self._enter("gather")
        self.seq = 0
        self._last = None
        self._last_stamp = None

    # --- what the controller sees -------------------------------------------------
    def errors(self, state: ArenaState) -> tuple[np.ndarray, float]:
        part = state.part(self.goal.part)
        e_pos = np.array([self.goal.x - part.x, self.goal.y - part.y])
        e_rot = float(wrap_angle(self.goal.theta - part.theta))
        return e_pos, e_rot

    def at_goal(self, state: ArenaState) -> bool:
        g = self.goal
        pose = state.part(g.part).pose
        if pose_at_goal(pose, (g.x, g.y, g.theta), g.position_tolerance, g.angle_tolerance):
            return True
        if self.final_turn and self.cornered and g.cornered_tolerance is not None \
                and pose_at_goal(pose, (g.x, g.y, g.theta), *g.cornered_tolerance):
            return True
        return bool(self.final_turn and g.turn_zone is not None
                    and pose_at_goal(pose, (g.x, g.y, g.theta), g.turn_zone, g.angle_tolerance))

    def centre_of_mass(self, part) -> np.ndarray:
        cx, cy = self.params.centroid
        c, s = math.cos(part.theta), math.sin(part.theta)
        return np.array([part.x + c * cx - s * cy, part.y + s * cx + c * cy])

    def lateral_span(self, part, u) -> tuple[float, float]:
        """How far (m) the swarm's line of push along unit ``u`` may be offset
        sideways (along ``u`` turned +90°) from the centre of mass and still
        meet the part, ``edge_margin`` inside its extent; ``(-inf, inf)``
        without an outline."""
        p = self.params
        if p.outline is None:
            return -math.inf, math.inf
        c, s = math.cos(part.theta), math.sin(part.theta)
        # ``u`` turned +90° and into the part frame.
        n_local = np.array([c * -u[1] + s * u[0], -s * -u[1] + c * u[0]])
        across = (np.asarray(p.outline, float) - np.asarray(p.centroid, float)) @ n_local
        lo, hi = float(across.min()) + p.edge_margin, float(across.max()) - p.edge_margin
        return (min(lo, 0.0), max(hi, 0.0))

    def contact_depth(self, part, u, lateral: float) -> float | None:
        """Where (m along unit ``u``, from the centre of mass) a swarm pushing
        along ``u`` at ``lateral`` (m, along ``u`` turned +90°) first meets
        the part's outline: negative, the face it meets being behind the
        centre of mass. None without an outline or if the line misses it."""
        p = self.params
        if p.outline is None:
            return None
        poly, e, centroid = self._outline_arrays()
        c, s = math.cos(part.theta), math.sin(part.theta)
        u_l = np.array([c * u[0] + s * u[1], -s * u[0] + c * u[1]])
        a = centroid + np.array([-u_l[1], u_l[0]]) * lateral
        w = poly - a
        # a + t u = poly + r e  ->  t (u x e) = w x e,  r (u x e) = w x u
        den = u_l[0] * e[:, 1] - u_l[1] * e[:, 0]
        ok = np.abs(den) > 1e-12
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0])[ok] / den[ok]
        r = (w[:, 0] * u_l[1] - w[:, 1] * u_l[0])[ok] / den[ok]
        t = t[(r >= 0.0) & (r <= 1.0)]
        return float(t.min()) if len(t) else None

    def _outline_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The outline (M, 2), its edge vectors and the centroid as arrays, made once."""
        if self._shape is None:
            poly = np.asarray(self.params.outline, float)
            self._shape = (poly, np.roll(poly, -1, axis=0) - poly, np.asarray(self.params.centroid, float))
        return self._shape

    def front(self, part, u) -> float:
        """The part's rearmost point along unit ``u`` (m from the centre of
        mass; negative); ``-part_radius`` without an outline."""
        p = self.params
        if p.outline is None:
            return -p.part_radius
        c, s = math.cos(part.theta), math.sin(part.theta)
        u_l = np.array([c * u[0] + s * u[1], -s * u[0] + c * u[1]])
        return float(((np.asarray(p.outline, float) - np.asarray(p.centroid, float)) @ u_l).min())

    def _lateral(self, part, u, lateral: float) -> float:
        lo, hi = self.lateral_span(part, u)
        return float(np.clip(lateral, lo, hi))

    def _update_final_turn(self, e_pos: np.ndarray, e_rot: float) -> None:
        g = self.goal
        if g.turn_zone is None:
            return
        dist = float(np.linalg.norm(e_pos))
        if dist <= g.turn_zone and abs(e_rot) > g.angle_tolerance:
            self.final_turn = True
        elif dist > 1.25 * g.turn_zone:
            self.final_turn = False
            self.cornered = False

    def _push_direction(self, state: ArenaState, e_pos: np.ndarray, e_rot: float, swarm=None):
        """Direction to push and the signed lateral offset of the light.

        Mostly translation: push along the position error, the light offset
        sideways in proportion to the heading error. Mostly rotation (the
        paper's w_des above ``rotate_above``): push one face of the part near
        its end, choosing the face whose push also closes the position error.
        """
        p = self.params
        part = state.part(self.goal.part)
        dist = float(np.linalg.norm(e_pos))
        cap = p.turn_max_fraction * p.part_radius
        if self.final_turn and swarm is not None:
            return self._final_turn_push(state, part, e_pos, e_rot, swarm, cap)
        w_des = abs(0.05 * e_rot) / (dist + abs(0.05 * e_rot) + 1e-8)
        if w_des < p.rotate_above and dist > self.goal.position_tolerance:
            # Pushing along u with the swarm offset to the right of the line of
            # action turns the part counter-clockwise.
            u = e_pos / dist
            lateral = self._lateral(part, u, float(-np.clip(p.turn_gain * e_rot, -cap, cap)))
            if self.clearance is not None and swarm is not None:
                u, lateral = self._clear_line(state, part, u, lateral)
            return u, lateral, False
        normals = part.theta + np.arange(4) * (math.pi / 2)
        faces = np.stack([np.cos(normals), np.sin(normals)], 1)
        if dist <= 2.0 * self.goal.position_tolerance and swarm is not None:
            # In place, only turning: push the face the swarm is already behind
            # rather than walk it round (maybe past other parts) to another.
            u = faces[int(np.argmax(faces @ (np.array([part.x, part.y]) - swarm)))]
        else:
            u = faces[int(np.argmax(faces @ e_pos))] if dist > 1e-3 else faces[0]
        return u, self._lateral(part, u, float(-math.copysign(cap, e_rot))), True

    def _final_turn_push(self, state: ArenaState, part, e_pos: np.ndarray, e_rot: float, swarm, cap: float):
        """The final turn: of the four faces, pushed at the end that turns the
        part the right way, the one whose approach is clear of other parts,
        preferring a face whose end is far from the centre of mass (a
        bar's narrow end turns the part little), the face the swarm is already
        behind and a push that also closes what is left of the position error."""
        p = self.params
        com = self.centre_of_mass(part)
        want = float(-math.copysign(cap, e_rot))
        packed = self._packed(state)
        to_part = com - np.asarray(swarm, float)
        to_part = to_part / max(float(np.linalg.norm(to_part)), 1e-9)
        normals = part.theta + np.arange(4) * (math.pi / 2)
        faces = np.stack([np.cos(normals), np.sin(normals)], 1)
        zone = max(self.goal.turn_zone or self.goal.position_tolerance, 1e-6)
        # Per face (score, u, lateral): among those clear of other parts, and
        # among those whose only fault is pressing the part into one.
        clear, pressing = [], []
        for u in faces:
            lateral = self._lateral(part, u, want)
            corridor, depth = self._corridor(state, part, com, u, lateral)
            score = float(u @ to_part) + 3.0 * float(u @ e_pos) / zone + 2.0 * abs(lateral) / max(cap, 1e-9)
            if depth is not None:
                # A face sunk in a crook (an L's inner corner) takes the swarm
                # in between two bars, where it jams and pushes both.
                score -= 3.0 * (depth - self.front(part, u)) / p.part_radius
            if self.blocked is None or not self.blocked(state, u, corridor, packed):
                clear.append((score, u, lateral))
            elif p.press_fallback and not self.blocked(state, u, corridor, packed, press=False):
                pressing.append((score, u, lateral))
        self.cornered = not clear
        # A part set in a corner of other parts (a square in the block) has
        # every face press into a neighbour: push one the swarm can reach
        # clear of them rather than walk it through them to the face it is
        # behind.
        for options in (clear, pressing):
            if options:
                _, best, best_lateral = max(options, key=lambda o: o[0])
                return best, best_lateral, True
        best = faces[int(np.argmax(faces @ to_part))]
        return best, self._lateral(part, best, want), True

    def _packed(self, state: ArenaState) -> float:
        """Radius (m) of the swarm packed into a disc."""
        return packed_radius(self.params.robot_radius, state.n_robots)

    def _corridor(self, state: ArenaState, part, com, u, lateral: float) -> tuple[np.ndarray, float | None]:
        """The swarm's way in (8 points, table m) for a push along unit ``u``
        at ``lateral``: from its standoff behind the part to where that push
        line meets the part; and that contact's depth (``contact_depth``)."""
        p = self.params
        reach = p.part_radius + p.robot_radius + p.standoff + self._packed(state)
        depth = self.contact_depth(part, u, lateral)
        return way_in(com, u, reach, -0.5 * p.part_radius if depth is None else depth, lateral), depth

    def _clear_line(self, state: ArenaState, part, u, lateral: float) -> tuple[np.ndarray, float]:
        """A translating push among other parts: along ``u`` at ``lateral``
        if the swarm's way in keeps ``clear_fraction`` of its packed radius
        from every other part; else the same line without the turning
        offset, else ``u`` swung by 15° steps up to ``clear_swing`` either
        way (still closing the position error); if none is, the first that
        keeps half that clearance, or at least misses the other parts;
        ``u`` and ``lateral`` as they were if every line runs into one."""
        p = self.params
        com = self.centre_of_mass(part)
        radius = p.clear_fraction * self._packed(state)
        first = self._corridor(state, part, com, u, lateral)[0]
        clear = self.clearance(state, first)
        if float(clear.min()) >= radius:
            return u, lateral
        candidates = [(u, 0.0)]
        for a in np.arange(1, int(p.clear_swing / math.radians(15.0) + 1e-9) + 1) * math.radians(15.0):
            for sign in (1.0, -1.0):
                c, s = math.cos(sign * a), math.sin(sign * a)
                candidates.append((np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]]), 0.0))
        corridors = np.stack([self._corridor(state, part, com, v, lat)[0] for v, lat in candidates])
        least = np.concatenate([[float(clear.min())],
                                self.clearance(state, corridors.reshape(-1, 2)).reshape(len(candidates), -1).min(1)])
        candidates.insert(0, (u, lateral))
        # None clear: the first that keeps half that, or at least stays out of the others.
        for r in (radius, 0.5 * radius, 1e-3):
            ok = np.flatnonzero(least >= r)
            if len(ok):
                return candidates[int(ok[0])]
        return u, lateral

    def _way_clear(self, state: ArenaState, centre, part, com, u, lateral: float) -> bool:
        """Whether the swarm's straight way from ``centre`` to the face a push
        along ``u`` at ``lateral`` meets keeps ``stall_clear`` of its packed
        radius from every other part (always, without ``clearance``, or once
        ``stall_refusals`` stalled approaches have been refused)."""
        p = self.params
        if self.clearance is None or self.refused >= p.stall_refusals:
            return True
        depth = self.contact_depth(part, u, lateral)
        n = np.array([-u[1], u[0]])
        contact = com + u * ((-0.5 * p.part_radius if depth is None else depth) - p.robot_radius) + n * lateral
        way = np.asarray(centre, float) + np.linspace(0.0, 1.0, 12)[:, None] * (contact - np.asarray(centre, float))
        return float(self.clearance(state, way).min()) >= p.stall_clear * self._packed(state)

    def _way_in(self, state: ArenaState, centre, part, com, u, lateral: float) -> bool:
        """Whether a stalled approach may push from where the swarm is
        (``_way_clear``); a refusal starts the stall clock again."""
        if self._way_clear(state, centre, part, com, u, lateral):
            return True
        self.refused += 1
        self._best, self._best_at = math.inf, None
        return False

    def _enter(self, phase: str, centre=None):
        if self.phase == "push" and phase != "push" and self.releases():
            self._released = True
        self.phase = phase
        self._detour_side = 0.0
        self._gather_at = None if centre is None else np.array(centre, float)
        self._best = math.inf
        self._best_at = None

    def releases(self) -> bool:
        """Whether a push stopping now sends the light straight to its next
        target (``release``, or the part within ``release_within`` of its goal)."""
        p = self.params
        return p.release or (p.release_within is not None and self._goal_dist <= p.release_within)

    def _stalled(self, distance: float, now: float) -> bool:
        if distance < self._best - 0.005 or self._best_at is None:
            self._best = min(distance, self._best)
            self._best_at = now
        return now - self._best_at >= self.params.stall_seconds

    # --- the decision ---------------------------------------------------------------
    def decide(self, state: ArenaState) -> LightCommand:
        """One light command for this state.

        A state in which the goal part is not seen holds the light where it
        was (a fresh command, so the light stays armed); a stale state holds it
        there dark, and the command says the state was stale."""
        p = self.params
        if state.stale:
            # never a lit command on a stale state: dark where the light was, marked stale
            cmd = self._hold(state)
            return replace(cmd, intensity=0.0, stale=True)
        if all(ps.id != self.goal.part for ps in state.parts):
            return self._hold(state)
        part = state.part(self.goal.part)
        c_part = self.centre_of_mass(part)
        e_pos, e_rot = self.errors(state)
        self._goal_dist = float(np.linalg.norm(e_pos))
        self._update_final_turn(e_pos, e_rot)
        if self.at_goal(state):
            self._enter("done")
            return self._command(state, c_part, intensity=0.0)
        xy = state.robot_xy
        if len(xy) == 0:
            return self._command(state, c_part, intensity=0.0)
        if self.phase == "done":
            self._enter("gather")

        xy = self._followers(state, xy)
        centre = np.median(xy, axis=0)
        packed = packed_radius(p.robot_radius, len(xy))
        spread = float(np.percentile(np.linalg.norm(xy - centre, axis=1), 80)) / packed
        u, lateral, rotating = self._push_direction(state, e_pos, e_rot, centre)
        n = np.array([-u[1], u[0]])
        behind_point = c_part - u * (p.part_radius + p.robot_radius + p.standoff + packed) + n * lateral
        depth = self.contact_depth(part, u, lateral)
        if depth is None:
            frac_behind = float(np.mean((xy - c_part) @ u < -0.5 * p.part_radius))
            to_part = c_part - centre
        else:
            # With the outline known: behind the face the push line meets
            # (the square's -0.5 part radius is 0.2 part radius in front of
            # its face), and aligned with that line rather than with the
            # centre of mass, from which an offset push on a narrow face or
            # into an L's crook is far off.
            frac_behind = float(np.mean((xy - c_part) @ u < depth + 0.2 * p.part_radius))
            to_part = c_part + n * lateral - centre
        misalign = abs(math.atan2(float(u[0] * to_part[1] - u[1] * to_part[0]), float(np.dot(u, to_part))))

        if self.phase == "push":
            if spread > p.spread_max or frac_behind < p.behind_min:
                self._enter("gather", centre)
            elif misalign > p.misalign_max:
                self._enter("approach")
        if self.phase == "gather":
            if spread <= p.spread_ok:
                self._enter("approach")
            else:
                if self._gather_at is None:
                    self._gather_at = centre
                return self._command(state, self._gather_at)
        if self.phase == "approach":
            if self.bound is not None:
                behind_point = self._clamp(behind_point)
            gap = float(np.linalg.norm(centre - behind_point))
            if gap < p.arrive or (self._stalled(gap, state.stamp) and self._way_in(state, centre, part, c_part, u, lateral)):
                self._enter("push")
            else:
                if self.router is not None:
                    return self._command(state, self.router(state, centre, behind_point, spread * packed))
                return self._command(state, self._route(centre, behind_point, c_part, spread * packed))
        # push: the light leads the swarm by ``push_leash`` (no further than
        # the robots can follow), along the line from the swarm through the
        # part (through its face when turning), swung sideways to turn it:
        # robots slide along the face towards the side the light is on.
        base = u if rotating else (c_part - centre) / max(float(np.linalg.norm(c_part - centre)), 1e-9)
        beta = math.atan2(lateral, float(np.linalg.norm(c_part - centre)) + p.push_reach)
        c, s = math.cos(beta), math.sin(beta)
        f = np.array([c * base[0] - s * base[1], s * base[0] + c * base[1]])
        return self._command(state, centre + f * self._leash(part, c_part, centre, f, e_pos, rotating))

    def _leash(self, part, c_part, centre, f, e_pos, rotating: bool) -> float:
        """How far (m) ahead of the swarm's centre along ``f`` the light sits
        while pushing: ``push_leash``, or for a translating push with
        ``stop_margin`` no further than ``stop_margin`` past where the face
        the swarm pushes will be once the part has come the rest of the way."""
        p = self.params
        if p.stop_margin is None or rotating:
            return p.push_leash
        # From the swarm's centre to the face its line along f meets (an L's
        # or a C's rearmost point may lie beside that line, short of the face
        # the robots push), and on by what is left to go.
        n = np.array([-f[1], f[0]])
        depth = self.contact_depth(part, f, float((centre - c_part) @ n))
        to_face = float((c_part - centre) @ f) + (self.front(part, f) if depth is None else depth)
        return float(np.clip(to_face + max(float(e_pos @ f), 0.0) + p.stop_margin, 0.0, p.push_leash))

    def _clamp(self, point) -> np.ndarray:
        """``point`` moved into ``bound`` if outside it."""
        if self._box is None:
            poly = np.asarray(self.bound, float)
            lo, hi = poly.min(0), poly.max(0)
            # An axis-aligned rectangle (the table, usually) clamps by clipping.
            rect = len(poly) == 4 and bool(np.all(np.isclose(poly, lo) | np.isclose(poly, hi)))
            self._box = (lo, hi) if rect else ()
        if self._box:
            return np.clip(point, self._box[0], self._box[1])
        return clamp_to_polygon(np.asarray(point, float)[None], np.asarray(self.bound))[0][0]

    def _followers(self, state: ArenaState, xy: np.ndarray) -> np.ndarray:
        """The robots near the light, or all of them when too few are."""
        p = self.params
        light = (state.light.x, state.light.y) if state.light is not None else (
            self._last[:2] if self._last is not None else None)
        return followers(xy, light, p.follow_radius or p.light_radius, p.follow_min)

    def _route(self, centre, goal, c_part, spread) -> np.ndarray:
        """Light position leading the swarm towards ``goal`` around the part."""
        p = self.params
        clear = p.part_radius + p.robot_radius + 1.3 * max(spread, 0.03) + 0.03
        to_goal = goal - centre
        d = float(np.linalg.norm(to_goal))
        if d < 1e-9:
            return goal
        # Does the straight line from the swarm to its goal pass the part too closely?
        t = float(np.clip(np.dot(c_part - centre, to_goal) / d**2, 0.0, 1.0))
        closest = centre + t * to_goal
        waypoint = goal
        if np.linalg.norm(closest - c_part) < clear and 0.0 < t < 1.0:
            r = centre - c_part
            r_norm = float(np.linalg.norm(r))
            if self._detour_side == 0.0:
                cross = r[0] * to_goal[1] - r[1] * to_goal[0]
                self._detour_side = 1.0 if cross >= 0 else -1.0
            # Walk round the part on a circle of radius `clear`, a step ahead of the swarm.
            ang = math.atan2(r[1], r[0]) + self._detour_side * min(0.6, p.lead * 3 / max(r_norm, clear))
            waypoint = c_part + clear * np.array([math.cos(ang), math.sin(ang)])
        else:
            self._detour_side = 0.0
        step = waypoint - centre
        ds = float(np.linalg.norm(step))
        return centre + step * min(1.0, p.lead / ds) if ds > 1e-9 else waypoint

    def follow_on(self, cmd: LightCommand) -> None:
        """Continue from the light command another controller gave last, so
        the light keeps its speed limit across the hand-over."""
        self._last = (float(cmd.x), float(cmd.y), float(cmd.intensity))
        self._last_stamp = float(cmd.stamp)

    def _hold(self, state: ArenaState) -> LightCommand:
        if self._last is not None:
            return self._command(state, self._last[:2], intensity=self._last[2])
        if state.n_robots:
            return self._command(state, np.median(state.robot_xy, axis=0))
        return self._command(state, (0.0, 0.0), intensity=0.0)

    def _command(self, state: ArenaState, target, intensity: float | None = None) -> LightCommand:
        target = np.asarray(target, float)
        released, self._released = self._released, False
        if self._last is not None and self._last[2] > 0 and self._last_stamp is not None and not released:
            step = target - np.array(self._last[:2])
            cap = self.params.light_speed * max(float(state.stamp) - self._last_stamp, 0.0)
            d = float(np.linalg.norm(step))
            if d > cap:
                target = np.array(self._last[:2]) + step * (cap / d)
        if self.bound is not None:
            target = self._clamp(target)
        self.seq += 1
        intensity = self.params.intensity if intensity is None else intensity
        self._last = (float(target[0]), float(target[1]), intensity)
        self._last_stamp = float(state.stamp)
        return LightCommand(stamp=float(state.stamp), seq=self.seq, x=float(target[0]), y=float(target[1]),
                            intensity=intensity, radius=self.params.light_radius)

