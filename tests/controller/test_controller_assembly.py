import dataclasses
import math

import numpy as np

from arena.config import load_config
from arena.messages import ArenaState, LightObs, PartState
from controller.assembly import AssemblyController, AssemblyParams
from controller.plan import plan_from_dict
from deploy.assemble import arena_for_plan, assembly_controller
from deploy.commands.demo import DEFAULT_CONFIG


def _plan():
    parts = [{"id": 0, "shape": "square", "size": 0.1, "x": -0.2, "y": 0.0, "marker": 0},
             {"id": 1, "shape": "square", "size": 0.1, "x": 0.2, "y": 0.0, "marker": 1}]
    wps = [{"part": 0, "x": -0.05, "y": 0.0}, {"part": 1, "x": 0.055, "y": 0.0}]
    return plan_from_dict({"parts": parts, "waypoints": wps}, "t.toml")


def _state(t, poses, robots=((-0.4, -0.2),), light=(-0.4, -0.2)):
    robots = np.asarray(robots, float)
    parts = tuple(PartState(i, "square", *p) for i, p in enumerate(poses))
    return ArenaState(t, int(t), np.arange(len(robots)), robots, np.full(len(robots), np.nan), parts,
                      LightObs(light[0], light[1], 0.2, 1.0))


def _swarm(centre, n=15, seed=0):
    return np.random.default_rng(seed).normal(centre, 0.01, (n, 2))


def _settling():
    """The two-part plan with both parts pushed into place: the controller
    holds the swarm while the parts settle. Returns (controller, swarm)."""
    ctrl = AssemblyController(_plan(), (1.2, 0.9))
    swarm = _swarm([-0.4, 0.0])
    ctrl.decide(_state(0.0, [(-0.2, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
    ctrl.decide(_state(10.0, [(-0.05, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
    ctrl.decide(_state(20.0, [(-0.05, 0.0, 0.0), (0.055, 0.0, 0.0)], swarm, swarm.mean(0)))
    return ctrl, swarm


def _via_plan():
    """Part 0 placed first; part 1 turned at a via point (0.2, 0) and then
    slid on to (0.06, 0) beside it."""
    parts = [{"id": 0, "shape": "square", "size": 0.1, "x": -0.05, "y": 0.0, "marker": 0},
             {"id": 1, "shape": "square", "size": 0.1, "x": 0.35, "y": 0.1, "marker": 1}]
    wps = [{"part": 0, "x": -0.05, "y": 0.0},
           {"part": 1, "x": 0.2, "y": 0.0, "theta_deg": 0, "angle_tolerance_deg": 6},
           {"part": 1, "x": 0.06, "y": 0.0}]
    return plan_from_dict({"parts": parts, "waypoints": wps}, "t.toml")


def test_w_des_picks_the_expected_policy_for_hand_and_learned_pushers():
    plan = _plan()
    cfg = arena_for_plan(load_config(DEFAULT_CONFIG), plan)
    swarm = _swarm([-0.4, -0.2])
    cases = [((-0.2, 0.0, 0.0), "translate", "policy w=0"),          # all translation: w_des = 0
             ((-0.1, 0.0, 0.3), "translate", "policy w=0"),          # w_des = 0.015 / 0.065 = 0.23
             ((-0.075, 0.0, 0.5), "rotate", "policy w=0.5"),         # |e| = 0.025, 0.05 * 0.5 = 0.025: w_des = 0.5
             ((-0.0505, 0.0, -0.5), "rotate", "policy w=1")]         # nearly all rotation, clockwise
    for pose, hand_mode, learned_mode in cases:
        for pusher, expect in (("hand", hand_mode), ("learned", learned_mode)):
            ctrl = assembly_controller(cfg, plan, pusher)
            state = _state(0.0, [pose, (0.2, 0.0, 0.0)], swarm, swarm.mean(0))
            ctrl.decide(state)
            mode, w = ctrl.push_mode(state)
            assert mode == expect, (pose, pusher, mode, w)


def test_waypoints_in_order_and_a_knocked_part_is_pushed_back():
    plan = _plan()
    ctrl = AssemblyController(plan, (1.2, 0.9))
    swarm = _swarm([-0.4, 0.0])
    ctrl.decide(_state(0.0, [(-0.2, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.waypoint.part == 0 and ctrl.k == 0
    # Part 0 reaches its place: on to part 1.
    ctrl.decide(_state(10.0, [(-0.052, 0.001, 0.01), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.k == 1 and ctrl.waypoint.part == 1 and 0 in ctrl.placed
    # Part 1 arrives but has shoved part 0 out of its tolerance: part 0 goes back.
    cmd = ctrl.decide(_state(20.0, [(-0.09, 0.0, 0.0), (0.05, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.waypoint.part == 0 and ctrl.records[-1].replaced and cmd.intensity > 0
    # Every waypoint reached: the light holds the swarm at its median while
    # the parts come to rest, then every placed part is checked once more.
    hold = ctrl.decide(_state(30.0, [(-0.05, 0.0, 0.0), (0.05, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert not ctrl.done and ctrl.phase == "settling" and ctrl.waypoint is None
    assert hold.intensity > 0 and math.hypot(hold.x - np.median(swarm[:, 0]), hold.y - np.median(swarm[:, 1])) < 1e-9
    assert [r.part for r in ctrl.records] == [0, 1, 0]
    last = ctrl.decide(_state(41.0, [(-0.05, 0.0, 0.0), (0.05, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.done and ctrl.phase == "done"
    assert last.intensity == 0.0 and last.seq == 5


def test_a_part_that_slid_out_of_place_while_settling_is_pushed_back():
    ctrl, swarm = _settling()
    assert ctrl.phase == "settling"
    # Part 1 slid on into part 0, which it shoved 2 cm out of its place.
    ctrl.decide(_state(31.0, [(-0.07, 0.0, 0.0), (0.035, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert not ctrl.done and ctrl.waypoint.part == 0 and ctrl.records[-1].replaced


def test_a_push_back_is_dropped_once_every_part_is_within_its_tolerance():
    # Every waypoint reached, then part 0 slid 3 cm out of its place: it is
    # pushed back. Once it is back inside its 20 mm tolerance (16 mm off: not
    # yet inside the 12 mm the push aims at) with part 1 in too, the push
    # back ends, the parts settle and are checked, and the plan is done.
    ctrl, swarm = _settling()
    assert ctrl.phase == "settling"
    ctrl.decide(_state(31.0, [(-0.08, 0.0, 0.0), (0.055, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.waypoint.part == 0 and ctrl.records[-1].replaced
    back = [(-0.066, 0.0, 0.0), (0.055, 0.0, 0.0)]
    assert not ctrl.reached(_state(32.0, back), ctrl.placed[0], ctrl.params.aim_factor)
    ctrl.decide(_state(32.0, back, swarm, swarm.mean(0)))
    assert ctrl.phase == "settling" and ctrl.waypoint is None
    assert ctrl.records[-1].replaced and ctrl.records[-1].reached is None
    ctrl.decide(_state(43.0, back, swarm, swarm.mean(0)))
    assert ctrl.done
    # Not while a waypoint of the plan is still to come: part 1 is pushed in
    # first, and part 0's push-back goes on.
    ctrl = AssemblyController(_plan(), (1.2, 0.9))
    ctrl.decide(_state(0.0, [(-0.2, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
    ctrl.decide(_state(10.0, [(-0.05, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
    ctrl.queue.insert(ctrl.k, (ctrl.placed[0], True))
    ctrl._pusher = None
    ctrl.decide(_state(11.0, [(-0.066, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.waypoint.part == 0 and [w.part for w, _ in ctrl.queue[ctrl.k:]] == [0, 1]


def test_approach_leads_the_light_along_an_astar_path_round_the_other_part():
    plan = _plan()
    ctrl = AssemblyController(plan, (1.2, 0.9))
    # The swarm sits right of part 1 and must get behind part 0 (its left).
    swarm = _swarm([0.4, 0.0])
    for t in (0.0, 0.2):
        cmd = ctrl.decide(_state(t, [(-0.2, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
    path = ctrl.path()
    assert path is not None and ctrl._router_ctrl.phase == "approach"
    path = np.asarray(path)
    # The path passes part 1 (at x = 0.2) above or below it, clear of its square.
    near = np.abs(path[:, 0] - 0.2) < 0.05
    assert near.any() and np.all(np.abs(path[near, 1]) > 0.05 + 0.03)
    assert math.hypot(cmd.x - swarm.mean(0)[0], cmd.y - swarm.mean(0)[1]) < 0.1


def _placed_pair_plan():
    # Part 0 is already in its place; part 1 goes right beside it.
    parts = [{"id": 0, "shape": "square", "size": 0.1, "x": -0.065, "y": 0.0, "marker": 0},
             {"id": 1, "shape": "square", "size": 0.1, "x": 0.3, "y": 0.0, "marker": 1}]
    wps = [{"part": 0, "x": -0.065, "y": 0.0}, {"part": 1, "x": 0.055, "y": 0.0}]
    return plan_from_dict({"parts": parts, "waypoints": wps}, "t.toml")


def test_final_turn_pushes_a_face_whose_approach_is_clear_of_the_placed_part():
    from controller.assembly import clearance
    from controller.plan import pieces_at

    plan = _placed_pair_plan()
    ctrl = AssemblyController(plan, (1.2, 0.9))
    # Part 1 sits on its place, 15 degrees anticlockwise of its heading; the
    # swarm is up and to the left, behind part 0 as seen along +x.
    swarm = _swarm([-0.2, 0.1])
    state = _state(0.0, [(-0.065, 0.0, 0.0), (0.055, 0.0, math.radians(15))], swarm, swarm.mean(0))
    ctrl.decide(state)
    assert ctrl.k == 1 and ctrl.waypoint.part == 1
    push = ctrl._router_ctrl
    assert push.final_turn
    e_pos, e_rot = push.errors(state)
    u, lateral, rotating = push._push_direction(state, e_pos, e_rot, swarm.mean(0))
    assert rotating
    # Pushing +x (the face the swarm is nearest behind) would bring the swarm
    # through part 0: the push is from above instead (-y).
    assert u @ np.array([0.0, -1.0]) > 0.9, u
    # The push turns the part clockwise: a force along u applied at n * lateral
    # from the centre has a negative moment.
    n = np.array([-u[1], u[0]])
    arm = n * lateral
    assert arm[0] * u[1] - arm[1] * u[0] < 0
    p = push.params
    packed = p.robot_radius * math.sqrt(len(swarm) / 0.85)
    start = np.array([0.055, 0.0]) - u * (p.part_radius + p.robot_radius + p.standoff + packed) + arm
    other = pieces_at(plan.part(0), (-0.065, 0.0, 0.0))
    assert clearance(start[None], other)[0] > packed
    # Without the placed part in the way the nearest face is chosen.
    free = dataclasses.replace(push, blocked=None)
    u2, _, _ = free._push_direction(state, e_pos, e_rot, swarm.mean(0))
    assert u2 @ np.array([1.0, 0.0]) > 0.9, u2


def test_a_final_turn_ends_inside_its_zone_once_the_heading_is_in():
    plan = _placed_pair_plan()
    swarm = _swarm([0.3, 0.0])
    turned = _state(0.0, [(-0.065, 0.0, 0.0), (0.055, 0.0, math.radians(15))], swarm, swarm.mean(0))
    # 14 mm off: outside the aimed 0.6 x 20 mm, inside the 0.85 x 20 mm zone.
    near = _state(5.0, [(-0.065, 0.0, 0.0), (0.069, 0.0, 0.02)], swarm, swarm.mean(0))
    ctrl = AssemblyController(plan, (1.2, 0.9))
    ctrl.decide(turned)
    assert ctrl.k == 1 and ctrl._router_ctrl.final_turn
    ctrl.decide(near)
    assert ctrl.waypoint is None and ctrl.phase == "settling"
    # A part that arrives there by translation, heading never off, is still
    # pushed on to the aimed tolerance.
    fresh = AssemblyController(plan, (1.2, 0.9))
    fresh.decide(near)
    assert fresh.k == 1 and fresh.waypoint is not None and not fresh.done


def test_the_learned_pusher_hands_the_final_turn_to_the_hand_coded_one():
    plan = _placed_pair_plan()
    cfg = arena_for_plan(load_config(DEFAULT_CONFIG), plan)
    ctrl = assembly_controller(cfg, plan, "learned")
    # The swarm already sits above part 1, where the final turn pushes from.
    swarm = _swarm([0.055 + 0.05, 0.22], seed=1)
    # Held there past the approach's stall time: the push starts.
    for k in range(100):
        state = _state(0.2 * k, [(-0.065, 0.0, 0.0), (0.055, 0.0, math.radians(15))], swarm, swarm.mean(0))
        cmd = ctrl.decide(state)
    pusher = ctrl._pusher
    assert pusher.router.final_turn and pusher.router.phase == "push" and pusher.phase == "final turn"
    assert pusher.mover.last_step is None
    assert cmd.intensity > 0 and cmd.seq == 100


def test_the_rectangle_clamp_is_the_polygon_clamp():
    from arena.geometry import clamp_to_polygon
    from controller.baseline import BaselineController, Goal

    table = ((-0.6, -0.45), (0.6, -0.45), (0.6, 0.45), (-0.6, 0.45))
    skew = ((-0.6, -0.45), (0.6, -0.3), (0.5, 0.45), (-0.6, 0.45))
    pts = np.random.default_rng(0).uniform(-1.0, 1.0, (200, 2))
    for bound in (table, skew):
        ctrl = BaselineController(Goal(0, 0.0, 0.0, 0.0), bound=bound)
        want = clamp_to_polygon(pts, np.asarray(bound))[0]
        got = np.array([ctrl._clamp(p) for p in pts])
        assert np.allclose(got, want, atol=1e-12)
    assert ctrl._box == ()


def _lone_l_turn(theta_deg, swarm_centre):
    """The l-and-l plan's first L on its place, ``theta_deg`` off its heading,
    the other L far away: the hand pusher's final-turn push."""
    from controller.plan import load_plan
    from deploy.commands.assemble import resolve_plan

    plan = load_plan(resolve_plan("l-and-l"))
    ctrl = AssemblyController(plan, (1.2, 0.9))
    swarm = _swarm(swarm_centre)
    state = _state(0.0, [(-0.05, 0.0, math.radians(theta_deg)), (0.3, 0.05, math.pi)], swarm, swarm.mean(0))
    ctrl.decide(state)
    push = ctrl._router_ctrl
    assert ctrl.k == 0 and push.final_turn
    e_pos, e_rot = push.errors(state)
    return push, state, push._push_direction(state, e_pos, e_rot, swarm.mean(0))


def test_a_turning_push_on_an_l_meets_the_part_and_keeps_out_of_its_crook():
    # The L's bar is 5 cm wide, its centre of mass 2.4 cm off each bar's
    # inside: the part radius's 7.9 cm lateral offset would miss the bar's
    # end altogether, and the crook between the bars is where a swarm jams.
    for theta, swarm_centre in ((-17.0, (-0.13, 0.2)), (-22.0, (0.0, -0.3)), (15.0, (-0.3, 0.0)), (-20.0, (0.3, 0.0))):
        push, state, (u, lateral, rotating) = _lone_l_turn(theta, swarm_centre)
        part = state.part(0)
        assert rotating
        depth = push.contact_depth(part, u, lateral)
        assert depth is not None, (theta, u, lateral)
        # It meets the outermost face, not one sunk in the crook.
        assert depth <= push.front(part, u) + 0.005, (theta, u, lateral, depth)
        # And it turns the part towards its heading: the moment of a push
        # along u at n * lateral from the centre of mass has e_rot's sign.
        n = np.array([-u[1], u[0]])
        arm = n * lateral
        moment = arm[0] * u[1] - arm[1] * u[0]
        assert np.sign(moment) == np.sign(-theta) and abs(lateral) > 0.04, (theta, u, lateral)


def test_lateral_span_and_contact_depth_on_an_l_outline():
    from arena.messages import PartState
    from controller.baseline import BaselineController, BaselineParams, Goal

    outline = ((-0.07, -0.105), (0.07, -0.105), (0.07, -0.055), (-0.02, -0.055), (-0.02, 0.105), (-0.07, 0.105))
    c = BaselineController(Goal(0, 0.0, 0.0, 0.0), BaselineParams(outline=outline, centroid=(-0.024, -0.024),
                                                                  edge_margin=0.02))
    part = PartState(0, "L", 0.0, 0.0, 0.0)
    down, left = np.array([0.0, -1.0]), np.array([-1.0, 0.0])
    # Pushing down onto the bar's end: across is +x, the L spans x -0.07 .. 0.07.
    assert np.allclose(c.lateral_span(part, down), (-0.07 + 0.024 + 0.02, 0.07 + 0.024 - 0.02))
    assert c.contact_depth(part, down, -0.079) is None          # beside the bar
    assert math.isclose(c.contact_depth(part, down, 0.0), -0.129)
    # Pushing left: across is -y; low down it meets the foot's end, higher up
    # the bar's inside face in the crook.
    assert math.isclose(c.contact_depth(part, left, 0.079), -0.094)
    assert math.isclose(c.contact_depth(part, left, -0.05), -0.004)
    assert math.isclose(c.front(part, left), -0.094)
    # Turned a quarter round, pushing down is pushing left in the part frame.
    turned = PartState(0, "L", 0.0, 0.0, math.pi / 2)
    assert math.isclose(c.contact_depth(turned, down, 0.079), -0.094)
    # No outline: the old disc, unlimited.
    disc = BaselineController(Goal(0, 0.0, 0.0, 0.0))
    assert disc.lateral_span(part, down) == (-math.inf, math.inf) and disc.contact_depth(part, down, 0.0) is None


def test_a_translating_push_keeps_its_swarm_off_a_placed_neighbour():
    # Part 1 sits on top of the placed part 0, 15 mm right of its place and
    # turned 8 degrees anticlockwise. The turning offset would set the swarm
    # at the low end of part 1's right face, level with part 0's top, where
    # it pushes part 0 along too: the push goes on the face's middle instead.
    parts = [{"id": 0, "shape": "square", "size": 0.1, "x": 0.05, "y": 0.0, "marker": 0},
             {"id": 1, "shape": "square", "size": 0.1, "x": 0.3, "y": 0.3, "marker": 1}]
    wps = [{"part": 0, "x": 0.05, "y": 0.0},
           {"part": 1, "x": 0.05, "y": 0.105, "position_tolerance": 0.015, "angle_tolerance_deg": 10}]
    plan = plan_from_dict({"parts": parts, "waypoints": wps}, "t.toml")
    ctrl = AssemblyController(plan, (1.2, 0.9))
    swarm = _swarm([0.3, 0.105])
    state = _state(0.0, [(0.05, 0.0, 0.0), (0.065, 0.105, math.radians(8))], swarm, swarm.mean(0))
    ctrl.decide(state)
    assert ctrl.k == 1 and ctrl.waypoint.part == 1
    push = ctrl._router_ctrl
    assert not push.final_turn
    e_pos, e_rot = push.errors(state)
    free = dataclasses.replace(push, clearance=None)
    u0, lateral0, rotating0 = free._push_direction(state, e_pos, e_rot, swarm.mean(0))
    assert not rotating0 and u0 @ np.array([-1.0, 0.0]) > 0.99 and lateral0 > 0.02
    u, lateral, rotating = push._push_direction(state, e_pos, e_rot, swarm.mean(0))
    assert not rotating and u @ np.array([-1.0, 0.0]) > 0.99 and lateral == 0.0
    # Both lines' contact with part 1's right face, against part 0's top (y = 0.05).
    n = np.array([-u[1], u[0]])
    assert (np.array([0.065, 0.105]) + n * lateral0)[1] - 0.05 < 0.5 * push._packed(state)
    assert (np.array([0.065, 0.105]) + n * lateral)[1] - 0.05 > 0.5 * push._packed(state)


def test_the_light_leaves_a_stopped_push_at_once_instead_of_crawling_back():
    from controller.baseline import BaselineController, BaselineParams, Goal

    def run(release):
        ctrl = BaselineController(Goal(0, 0.3, 0.0, 0.0), BaselineParams(part_radius=0.0707, release=release))
        swarm = _swarm([-0.2, 0.0])
        parts = [(0.0, 0.0, 0.0)]
        ctrl.phase = "push"
        pushing = ctrl.decide(_state(0.0, parts, swarm, swarm.mean(0)))
        # The swarm slips round to the part's side: out of line, the push stops.
        beside = _swarm([0.0, -0.2])
        cmd = ctrl.decide(_state(0.2, parts, beside, (pushing.x, pushing.y)))
        assert ctrl.phase == "approach"
        return pushing, cmd, ctrl

    pushing, crawl, _ = run(False)
    assert math.hypot(crawl.x - pushing.x, crawl.y - pushing.y) <= 0.008 * 0.2 + 1e-9
    pushing, jump, ctrl = run(True)
    # Straight to where the approach wants it, by the swarm; the speed limit holds again after.
    assert math.hypot(jump.x - pushing.x, jump.y - pushing.y) > 0.1
    assert math.hypot(jump.x - 0.0, jump.y + 0.2) < 0.1
    beside = _swarm([0.0, -0.2])
    nxt = ctrl.decide(_state(0.4, [(0.0, 0.0, 0.0)], beside, (jump.x, jump.y)))
    assert math.hypot(nxt.x - jump.x, nxt.y - jump.y) <= 0.008 * 0.2 + 1e-9


def _shoved_pair(part0_x, part1_x):
    """The placed-pair plan with part 0 placed and part 1 on its waypoint; both at ``x`` (m)."""
    plan = _placed_pair_plan()
    ctrl = AssemblyController(plan, (1.2, 0.9))
    swarm = _swarm([0.3, 0.2])
    ctrl.decide(_state(0.0, [(-0.065, 0.0, 0.0), (0.3, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.k == 1 and 0 in ctrl.placed
    return ctrl, _state(1.0, [(part0_x, 0.0, 0.0), (part1_x, 0.0, 0.0)], swarm, swarm.mean(0))


def test_a_placed_part_shoved_into_the_way_of_the_next_push_goes_home_first():
    # Part 1 was pushed on past its place into part 0, which it shoved 15 mm
    # left: part 1 can only come back from part 0's side, so part 0 (free
    # behind) is pushed home first, and part 1 with it.
    ctrl, shoved = _shoved_pair(-0.08, 0.04)
    ctrl.decide(shoved)
    assert ctrl.waypoint.part == 0 and ctrl.records[-1].replaced
    assert [w.part for w, _ in ctrl.queue[ctrl.k:]] == [0, 1]
    # Part 0 within its aimed tolerance: nothing to push home, part 1 goes on.
    ctrl, shoved = _shoved_pair(-0.07, 0.04)
    ctrl.decide(shoved)
    assert ctrl.waypoint.part == 1 and [w.part for w, _ in ctrl.queue[ctrl.k:]] == [1]


def test_push_backs_start_with_the_part_that_can_be_reached_clear_of_the_others():
    # Both squares slid left together; part 1 can only be pushed back from
    # part 0's side, part 0 from its free left: part 0 goes back first.
    plan = _placed_pair_plan()
    ctrl = AssemblyController(plan, (1.2, 0.9))
    swarm = _swarm([-0.4, 0.2])
    ctrl.decide(_state(0.0, [(-0.065, 0.0, 0.0), (0.055, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.phase == "settling"
    slid = _state(11.0, [(-0.095, 0.0, 0.0), (0.025, 0.0, 0.0)], swarm, swarm.mean(0))
    ctrl.decide(slid)
    assert [w.part for w, _ in ctrl.queue[ctrl.k:]] == [0, 1] and ctrl.waypoint.part == 0
    assert all(replaced for _, replaced in ctrl.queue[ctrl.k:])
    assert ctrl._way_in_clearance(slid, ctrl.queue[ctrl.k + 1][0]) == 0.0
    assert ctrl._way_in_clearance(slid, ctrl.queue[ctrl.k][0]) > 0.1


def test_a_push_ends_once_the_part_would_slide_into_its_place():
    from controller.assembly import AssemblyParams

    plan = _plan()
    swarm = _swarm([-0.4, 0.0])

    def run(coast_time):
        ctrl = AssemblyController(plan, (1.2, 0.9), params=AssemblyParams(coast_time=coast_time))
        ctrl.decide(_state(0.0, [(-0.2, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
        ctrl._router_ctrl.phase = "push"
        # Part 0 comes in along +x at 6 mm/s, from 24 mm short of its place to 18 mm.
        for k in range(6):
            ctrl.decide(_state(0.2 * (k + 1), [(-0.074 + 0.0012 * k, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
            ctrl._router_ctrl.phase = "push"
        return ctrl

    # Sliding 12 mm on in 2 s would bring it inside the aimed 12 mm.
    assert run(2.0).k == 1
    assert run(0.0).k == 0


def test_a_stalled_approach_does_not_push_through_another_part():
    from controller.assembly import clearance
    from controller.baseline import BaselineController, BaselineParams, Goal

    # The swarm is stuck at (-0.35, 0), short of its staging point; a placed
    # square sits between it and the part it is to push along +x.
    other = [np.array([[-0.2, -0.04], [-0.12, -0.04], [-0.12, 0.04], [-0.2, 0.04]])]
    swarm = _swarm([-0.35, 0.0])

    def run(clear):
        ctrl = BaselineController(Goal(0, 0.3, 0.0, 0.0), BaselineParams(part_radius=0.0707),
                                  clearance=(lambda state, pts: clearance(pts, other)) if clear else None)
        ctrl.phase = "approach"
        for k in range(400):
            ctrl.decide(_state(0.2 * k, [(0.0, 0.0, 0.0)], swarm, swarm.mean(0)))
            if ctrl.phase == "push":
                return 0.2 * k, ctrl.refused
        return None, ctrl.refused

    # Without the other part known: the stall counts as arrival after 15 s.
    t, refused = run(False)
    assert 15.0 <= t < 16.0 and refused == 0
    # With it: refused four times (15 s each), then it pushes regardless.
    t, refused = run(True)
    assert 75.0 <= t < 77.0 and refused == 4
    # Stalled above the part, its way down to the part's back face clear:
    # the push starts at the first stall.
    swarm = _swarm([-0.05, 0.25])
    t, refused = run(True)
    assert 15.0 <= t < 16.0 and refused == 0


def test_a_push_stopping_near_its_goal_releases_the_light_without_release():
    from controller.baseline import BaselineController, BaselineParams, Goal

    def run(goal_x):
        ctrl = BaselineController(Goal(0, goal_x, 0.0, 0.0, position_tolerance=0.01),
                                  BaselineParams(part_radius=0.0707, release=False, release_within=0.03))
        swarm = _swarm([-0.2, 0.0])
        ctrl.phase = "push"
        pushing = ctrl.decide(_state(0.0, [(0.0, 0.0, 0.0)], swarm, swarm.mean(0)))
        beside = _swarm([0.0, -0.2])
        cmd = ctrl.decide(_state(0.2, [(0.0, 0.0, 0.0)], beside, (pushing.x, pushing.y)))
        assert ctrl.phase == "approach"
        return math.hypot(cmd.x - pushing.x, cmd.y - pushing.y)

    # 2 cm from its goal: the light leaves at once; 30 cm away it crawls back.
    assert run(0.02) > 0.1
    assert run(0.3) <= 0.008 * 0.2 + 1e-9


def test_a_translating_push_keeps_its_light_short_of_carrying_the_part_past_its_goal():
    from controller.baseline import BaselineController, BaselineParams, Goal

    def light_x(goal_x, margin):
        ctrl = BaselineController(Goal(0, goal_x, 0.0, 0.0), BaselineParams(part_radius=0.0707, stop_margin=margin))
        ctrl.phase = "push"
        swarm = _swarm([-0.2, 0.0])
        return ctrl.decide(_state(0.0, [(0.0, 0.0, 0.0)], swarm, swarm.mean(0))).x, float(np.median(swarm[:, 0]))

    # 3 cm to go: the light no further than 2 cm past where the part's rear
    # face (now at -0.0707) will be, the robots pressing on it stop there.
    x, centre = light_x(0.03, 0.02)
    assert centre < x <= -0.0707 + 0.03 + 0.02 + 1e-9
    # Far from the goal, or without the margin: the full leash (0.2 m).
    assert light_x(0.5, 0.02)[0] - centre > 0.19
    assert light_x(0.03, None)[0] - centre > 0.19


def test_the_release_is_given_to_the_assembly_controller_not_its_baseline():
    import pytest

    from controller.baseline import BaselineParams

    with pytest.raises(ValueError, match="AssemblyParams.release"):
        AssemblyController(_plan(), (1.2, 0.9), baseline=BaselineParams(release=True))
    AssemblyController(_plan(), (1.2, 0.9), baseline=BaselineParams(stall_seconds=10.0))


def test_a_push_refused_its_way_in_waits_behind_another_part_instead_of_pushing_through():
    plan = _plan()
    ctrl = AssemblyController(plan, (1.2, 0.9), params=AssemblyParams(defer_refused=True))
    swarm = _swarm([-0.4, -0.2])
    poses = [(-0.2, 0.0, 0.0), (0.2, 0.0, 0.0)]

    def refuse(t):
        ctrl._router_ctrl.phase = "approach"
        ctrl._router_ctrl.refused = ctrl._router_ctrl.params.stall_refusals
        ctrl.decide(_state(t, poses, swarm, swarm.mean(0)))
        return [w.part for w, _ in ctrl.queue[ctrl.k:]]

    ctrl.decide(_state(0.0, poses, swarm, swarm.mean(0)))
    assert ctrl.waypoint.part == 0
    # Part 0 waits behind part 1; part 1 refused too waits behind part 0;
    # part 0, already passed over once, then pushes regardless.
    assert refuse(1.0) == [1, 0]
    assert refuse(2.0) == [0, 1]
    assert refuse(3.0) == [0, 1] and ctrl._router_ctrl.refused == ctrl._router_ctrl.params.stall_refusals
    # Already within its (full) tolerance, 15 mm of 20: it counts as arrived.
    poses[0] = (-0.065, 0.0, 0.0)
    assert refuse(4.0) == [1] and ctrl.records[-1].part == 1 and ctrl.records[-2].reached == 4.0


def test_a_final_turn_in_a_corner_of_placed_parts_pushes_a_face_the_swarm_can_reach():
    # Part 1 goes into the corner right of part 0 and above part 2, 10 degrees
    # off its heading: every face's push presses it into a neighbour.
    parts = [{"id": 0, "shape": "square", "size": 0.1, "x": -0.05, "y": 0.0, "marker": 0},
             {"id": 1, "shape": "square", "size": 0.1, "x": 0.06, "y": 0.0, "marker": 1},
             {"id": 2, "shape": "square", "size": 0.1, "x": 0.06, "y": -0.11, "marker": 2}]
    wps = [{"part": 0, "x": -0.05, "y": 0.0}, {"part": 2, "x": 0.06, "y": -0.11}, {"part": 1, "x": 0.06, "y": 0.0}]
    plan = plan_from_dict({"parts": parts, "waypoints": wps}, "t.toml")
    ctrl = AssemblyController(plan, (1.2, 0.9), params=AssemblyParams(press_fallback=True))
    # The swarm is below and left of the block: the face it is behind is part 1's bottom, under part 2.
    swarm = _swarm([-0.1, -0.25])
    state = _state(0.0, [(-0.05, 0.0, 0.0), (0.06, 0.0, math.radians(10)), (0.06, -0.11, 0.0)], swarm, swarm.mean(0))
    ctrl.decide(state)
    assert ctrl.waypoint.part == 1 and ctrl._router_ctrl.final_turn
    push = ctrl._router_ctrl
    e_pos, e_rot = push.errors(state)
    u, _, rotating = push._push_direction(state, e_pos, e_rot, swarm.mean(0))
    # Pushed down from above or left from the right, where the swarm comes in clear of parts 0 and 2.
    assert rotating and (u @ [0.0, -1.0] > 0.9 or u @ [-1.0, 0.0] > 0.9), u
    # Without the fallback: the face the swarm is behind, its way in through part 2.
    plain = AssemblyController(plan, (1.2, 0.9))
    plain.decide(state)
    u, _, _ = plain._router_ctrl._push_direction(state, e_pos, e_rot, swarm.mean(0))
    assert u @ [0.0, 1.0] > 0.9, u


def test_clearance_of_all_pieces_at_once_is_the_nearest_edge_of_each():
    import pytest

    from arena.geometry import nearest_on_edges, points_in_polygon
    from controller.assembly import clearance

    rng = np.random.default_rng(3)
    square = np.array([[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]])
    pieces = [square * [1.0, 0.4] + rng.uniform(-0.3, 0.3, 2) for _ in range(4)]
    points = rng.uniform(-0.4, 0.4, (200, 2))
    each = []
    for poly in pieces:
        d = nearest_on_edges(points, poly)[1]
        d[points_in_polygon(points, poly)] = 0.0
        each.append(d)
    assert np.allclose(clearance(points, pieces), np.min(each, axis=0))
    with pytest.raises(ValueError, match="corners"):
        clearance(points, [square, square[:3]])


def test_with_release_on_arrival_the_light_leaves_a_part_that_has_arrived_at_once():
    def step(on):
        ctrl = AssemblyController(_plan(), (1.2, 0.9), params=AssemblyParams(release=False, release_on_arrival=on))
        swarm = _swarm([-0.4, 0.0])
        first = ctrl.decide(_state(0.0, [(-0.2, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, swarm.mean(0)))
        ctrl._router_ctrl.phase = "push"
        # Part 0 has arrived: part 1's push starts, from where the light was or not.
        nxt = ctrl.decide(_state(0.2, [(-0.05, 0.0, 0.0), (0.2, 0.0, 0.0)], swarm, (first.x, first.y)))
        assert ctrl.waypoint.part == 1
        return math.hypot(nxt.x - first.x, nxt.y - first.y)

    assert step(False) <= 0.008 * 0.2 + 1e-9
    assert step(True) > 0.01


def test_a_cornered_final_turn_counts_as_arrived_inside_the_waypoints_own_tolerance():
    # The corner plan: part 1 right of part 0 and above part 2, every face's
    # push pressing it into a neighbour or its way in running through one.
    parts = [{"id": 0, "shape": "square", "size": 0.1, "x": -0.05, "y": 0.0, "marker": 0},
             {"id": 1, "shape": "square", "size": 0.1, "x": 0.06, "y": 0.0, "marker": 1},
             {"id": 2, "shape": "square", "size": 0.1, "x": 0.06, "y": -0.11, "marker": 2}]
    wps = [{"part": 0, "x": -0.05, "y": 0.0}, {"part": 2, "x": 0.06, "y": -0.11}, {"part": 1, "x": 0.06, "y": 0.0}]
    for w in wps:
        w.update(position_tolerance=0.015, angle_tolerance_deg=10.0)
    plan = plan_from_dict({"parts": parts, "waypoints": wps}, "t.toml")
    swarm = _swarm([-0.1, -0.25])

    def at(deg):
        return _state(0.0, [(-0.05, 0.0, 0.0), (0.06, 0.0, math.radians(deg)), (0.06, -0.11, 0.0)],
                      swarm, swarm.mean(0))

    def turn(ctrl, deg):
        ctrl.decide(at(deg))
        assert ctrl.waypoint.part == 1 and ctrl._router_ctrl.final_turn
        ctrl.decide(at(deg))
        return ctrl

    # 8 degrees off: outside the aimed 6, inside 0.85 of the waypoint's 10.
    ctrl = turn(AssemblyController(plan, (1.2, 0.9)), 8.0)
    assert ctrl.phase == "settling" and ctrl._router_ctrl is not None and ctrl._router_ctrl.cornered
    # 9 degrees off, beyond 0.85 of 10: it goes on turning.
    ctrl = turn(AssemblyController(plan, (1.2, 0.9)), 9.0)
    assert ctrl.waypoint is not None and ctrl.waypoint.part == 1
    # Without the rule, 8 degrees goes on turning too.
    ctrl = turn(AssemblyController(plan, (1.2, 0.9), params=AssemblyParams(cornered_factor=None)), 8.0)
    assert ctrl.waypoint is not None and ctrl.waypoint.part == 1
    # A final turn with a clear face is not cornered: it turns to the aimed 6 degrees.
    pair = _placed_pair_plan()
    plan2 = dataclasses.replace(pair, waypoints=tuple(dataclasses.replace(w, angle_tolerance=math.radians(10.0))
                                                     for w in pair.waypoints))
    ctrl = AssemblyController(plan2, (1.2, 0.9))
    state = _state(0.0, [(-0.065, 0.0, 0.0), (0.055, 0.0, math.radians(8))], swarm, swarm.mean(0))
    ctrl.decide(state)
    ctrl.decide(state)
    assert ctrl.waypoint is not None and ctrl.waypoint.part == 1 and not ctrl._router_ctrl.cornered


def test_the_light_never_leads_the_swarm_into_a_part_its_staging_point_lies_in():
    from controller.assembly import AStarRouter, clearance
    from controller.plan import pieces_at

    plan = _plan()
    router = AStarRouter(plan, (1.2, 0.9), AssemblyParams())
    # A staging point inside part 1 (at x = 0.2): the path ends short of it,
    # outside the part's blocked band, and the light stays out of the part.
    state = _state(0.0, [(-0.2, 0.0, 0.0), (0.2, 0.0, 0.0)])
    centre = np.array([0.45, 0.3])
    piece = pieces_at(plan.part(1), (0.2, 0.0, 0.0))
    band = AssemblyParams().routing.clearance
    router(state, centre, (0.2, 0.0), 0.0)
    end = np.asarray(router.path[-1])
    assert clearance(end[None], piece)[0] >= band - 1e-9
    # Led along the path from where it is, the light never enters the part.
    pos = centre.copy()
    for _ in range(100):
        pos = router(state, pos, (0.2, 0.0), 0.0)
        assert clearance(np.asarray(pos)[None], piece)[0] > 0.0
    # A free goal is still the path's very end.
    router(state, centre, (0.35, 0.2), 0.0)
    assert np.allclose(router.path[-1], (0.35, 0.2))


def test_a_part_in_the_way_whose_push_home_ends_at_once_is_not_pushed_home_again_and_again():
    # Part 0, placed, was shoved 15 mm left and 6 degrees round, part 1 pressed
    # against it: part 0 is in part 1's way in and off its aimed place, so it
    # is pushed home first; but its push home is a final turn with every face
    # blocked (60 robots: no corridor clears part 1) inside 0.85 of its
    # tolerances, which ends as it starts. Found in the way again 2 s later,
    # it used to be pushed home every 2 s and part 1's push never went on.
    plan = _placed_pair_plan()
    ctrl = AssemblyController(plan, (1.2, 0.9))
    swarm = _swarm([-0.35, 0.0], n=60)
    ctrl.decide(_state(0.0, [(-0.065, 0.0, 0.0), (0.3, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.k == 1 and 0 in ctrl.placed
    shoved = [(-0.08, 0.0, math.radians(6.0)), (0.023, 0.0, 0.0)]
    for k in range(1, 60):
        ctrl.decide(_state(0.2 * k, shoved, swarm, swarm.mean(0)))
    homes = [r for r in ctrl.records if r.part == 0 and r.replaced]
    assert len(homes) == 1 and homes[0].reached is not None
    assert ctrl.waypoint.part == 1 and 0 in ctrl._no_block


def test_a_part_carried_past_a_via_waypoint_towards_its_next_one_has_passed_it():
    # Part 1 is turned at a via point (0.2, 0) and then slid on to (0.06, 0):
    # a push that carries it 2 cm past the via point, towards its next
    # waypoint, does not bring it back (from where that waypoint lies, beside
    # part 0) but goes on to the next waypoint.
    plan = _via_plan()
    ctrl = AssemblyController(plan, (1.2, 0.9))
    swarm = _swarm([0.45, 0.1])
    c0 = (-0.05, 0.0, 0.0)
    ctrl.decide(_state(0.0, [c0, (0.35, 0.1, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.k == 1 and ctrl.waypoint == plan.waypoints[1]
    via = plan.waypoints[1]
    # 2 cm short of the via point (on the far side from the next one), or
    # past it but off in heading, or past it but off the line: not passed.
    for pose in ((0.22, 0.0, 0.0), (0.18, 0.0, math.radians(5.0)), (0.18, 0.02, 0.0)):
        assert not ctrl.passed(_state(1.0, [c0, pose], swarm, swarm.mean(0)), via), pose
        ctrl.decide(_state(1.0, [c0, pose], swarm, swarm.mean(0)))
        assert ctrl.k == 1, pose
    # Past it by 2 cm (outside its position tolerance's aimed 12 mm) along
    # the way on, heading in: passed, and the next waypoint is pushed.
    state = _state(2.0, [c0, (0.18, 0.005, math.radians(2.0))], swarm, swarm.mean(0))
    assert not ctrl.reached(state, via, ctrl.params.aim_factor) and ctrl.passed(state, via)
    ctrl.decide(state)
    assert ctrl.k == 2 and ctrl.waypoint == plan.waypoints[2]
    assert [r.reached for r in ctrl.records] == [0.0, 2.0, None]
    # A part's last waypoint is never passed, only reached.
    assert not ctrl.passed(_state(3.0, [c0, (0.03, 0.0, 0.0)], swarm, swarm.mean(0)), plan.waypoints[2])


def test_a_part_past_a_via_waypoint_but_off_in_heading_is_turned_where_it_is():
    # As above, but the part came 2 cm past the via point still 15 degrees
    # off: the pusher aims at the nearest point of the way on, so the part
    # is turned there (the final turn) rather than pushed 2 cm back.
    plan = _via_plan()
    c0 = (-0.05, 0.0, 0.0)
    swarm = _swarm([0.45, 0.1])
    for pusher in ("hand", "learned"):
        cfg = arena_for_plan(load_config(DEFAULT_CONFIG), plan)
        ctrl = assembly_controller(cfg, plan, pusher)
        ctrl.decide(_state(0.0, [c0, (0.35, 0.1, 0.0)], swarm, swarm.mean(0)))
        assert ctrl.k == 1
        via = plan.waypoints[1]
        state = _state(1.0, [c0, (0.18, 0.005, math.radians(15.0))], swarm, swarm.mean(0))
        assert ctrl.via_target(state, via) == (0.18, 0.0)
        ctrl.decide(state)
        rc = ctrl._router_ctrl
        assert ctrl.k == 1 and (rc.goal.x, rc.goal.y) == (0.18, 0.0), pusher
        assert rc.final_turn, pusher
        if pusher == "learned":
            assert tuple(ctrl._pusher.mover.goal[:2]) == (0.18, 0.0)
        # Short of the via point the pusher aims at the via point itself.
        state = _state(2.0, [c0, (0.25, 0.0, math.radians(15.0))], swarm, swarm.mean(0))
        assert ctrl.via_target(state, via) == (0.2, 0.0)
        ctrl.decide(state)
        assert (ctrl._router_ctrl.goal.x, ctrl._router_ctrl.goal.y) == (0.2, 0.0) and not ctrl._router_ctrl.final_turn
