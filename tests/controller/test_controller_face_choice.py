"""How the movement policies choose a turning face, a policy and a push frame.

Every face push translates the part as well as turning it, and moving the
swarm to another face is a walk round the part: the choices are made so that
the swarm is not sent on a walk for every small change of the errors.
"""
import math

import numpy as np

import controller.movement as mv
from controller.movement import MovementPolicies, PushFrame
from controller.policy import GPPolicy
from controller.prior import PushPrior

TURN = {"w": 1.0, "part": "square", "n_robots": 15, "frame": "part"}


def _turner() -> MovementPolicies:
    return MovementPolicies([GPPolicy.prior(metadata=TURN, prior_mean=PushPrior(w=1.0))])


def _blob(centre, n=15, seed=0):
    return np.asarray(centre, float) + np.random.default_rng(seed).normal(0, 0.01, (n, 2))


def _spot(face: int, mirror: bool = False) -> np.ndarray:
    """Where the swarm gathers to push ``face`` of a part at the origin, heading 0."""
    return PushFrame(face * math.pi / 2, mirror).to_world(PushPrior(w=1.0).swarm_spot(15))


def test_first_face_is_the_one_the_swarm_is_nearest_to():
    for face in range(4):
        mp = _turner()
        robots = _blob(_spot(face) * 1.2)
        step = mp.act((0.0, 0.0, 0.0), (0.0, 0.0, 1.5), robots.mean(0), robots)
        assert mp._face == face
        np.testing.assert_allclose(step.frame.angle, face * math.pi / 2)


def test_turning_face_follows_the_swarm_and_keeps_the_position_error_in_check():
    mp = _turner()
    mp.position_tolerance = 0.03
    reselect = mv.FACE_RESELECT_FRACTION * 0.03
    robots = _blob(_spot(0) * 1.2)
    mp.act((0.0, 0.0, 0.0), (0.0, 0.0, 1.5), robots.mean(0), robots)
    assert mp._face == 0
    # A small position error against the push does not send the swarm round the part...
    small = (0.0, -0.5 * reselect)
    mp.act((0.0, 0.0, 0.0), (small[0], small[1], 1.5), robots.mean(0), robots)
    assert mp._face == 0
    # ... but once the swarm has slid round to another face, that one is pushed,
    robots2 = _blob(_spot(1) * 1.2)
    mp.act((0.0, 0.0, 0.0), (small[0], small[1], 1.5), robots2.mean(0), robots2)
    assert mp._face == 1
    # and beyond the reselect radius the face whose push closes the error wins, wherever the swarm is.
    far = (0.0, -1.5 * reselect)
    step = mp.act((0.0, 0.0, 0.0), (far[0], far[1], 1.5), robots2.mean(0), robots2)
    push = step.frame.to_world(np.array([0.0, 1.0]))
    assert np.dot(push, far) > 0.99 * np.linalg.norm(far)


def test_policy_choice_has_hysteresis_between_two_ws(monkeypatch):
    monkeypatch.setattr(mv, "W_HYSTERESIS", 0.15)
    meta = lambda w: {"w": w, "part": "square", "n_robots": 15, "frame": "part" if w == 1.0 else "world"}
    mp = MovementPolicies([GPPolicy.prior(metadata=meta(w), prior_mean=PushPrior(w=w)) for w in (0.5, 1.0)])
    robots = _blob((-0.2, 0.0))
    # w_des = 0.05 e / (|e_pos| + 0.05 e): pick e_pos for a wanted w_des at e_rot = 0.5 rad.
    e_pos_for = lambda w: 0.025 * (1 - w) / w
    mp.act((0, 0, 0), (e_pos_for(0.9), 0.0, 0.5), robots.mean(0), robots)
    assert mp.ws[mp._idx] == 1.0
    just_past = 0.75 - 0.25 * mv.W_HYSTERESIS
    mp.act((0, 0, 0), (e_pos_for(just_past), 0.0, 0.5), robots.mean(0), robots)
    assert mp.ws[mp._idx] == 1.0  # within the hysteresis: kept
    mp.act((0, 0, 0), (e_pos_for(0.55), 0.0, 0.5), robots.mean(0), robots)
    assert mp.ws[mp._idx] == 0.5


def test_push_frame_turns_by_at_most_the_turn_rate_per_decision(monkeypatch):
    monkeypatch.setattr(mv, "FRAME_TURN_RATE", 0.05)
    meta = {"w": 0.0, "part": "square", "n_robots": 15, "frame": "world"}
    mp = MovementPolicies([GPPolicy.prior(metadata=meta, prior_mean=PushPrior(w=0.0))])
    robots = _blob((-0.2, 0.0))
    first = mp.act((0, 0, 0), (0.05, 0.0, 0.0), robots.mean(0), robots).frame
    assert first.angle == 0.0
    # The goal jumps behind the part: the frame swings round step by step, not at once.
    angles = [mp.act((0, 0, 0), (-0.05, 0.001, 0.0), robots.mean(0), robots).frame.angle for _ in range(5)]
    steps = np.abs(np.diff([first.angle] + angles))
    np.testing.assert_allclose(steps, mv.FRAME_TURN_RATE, rtol=1e-9)
    mp.reset()
    assert mp.act((0, 0, 0), (-0.05, 0.001, 0.0), robots.mean(0), robots).frame.angle > 3.0


def test_close_to_the_goal_only_the_turner_turns(monkeypatch):
    monkeypatch.setattr(mv, "IN_PLACE", 2.0)
    meta = lambda w: {"w": w, "part": "square", "n_robots": 15, "frame": "part" if w == 1.0 else "world"}
    mp = MovementPolicies([GPPolicy.prior(metadata=meta(w), prior_mean=PushPrior(w=w)) for w in (0.0, 0.5, 1.0)])
    mp.position_tolerance, mp.angle_tolerance = 0.02, math.radians(8.0)
    robots = _blob((-0.2, 0.0))
    # 0.03 m off and 20 deg to turn: w_des is 0.37, but within two tolerances the turner turns.
    mp.act((0, 0, 0), (0.03, 0.0, math.radians(20.0)), robots.mean(0), robots)
    assert mp.ws[mp._idx] == 1.0
    # With the heading in tolerance, the position is closed by translation.
    mp.act((0, 0, 0), (0.03, 0.0, math.radians(5.0)), robots.mean(0), robots)
    assert mp.ws[mp._idx] == 0.0
    # Far from the goal, the paper's w_des chooses.
    mp.act((0, 0, 0), (0.3, 0.0, math.radians(20.0)), robots.mean(0), robots)
    assert mp.ws[mp._idx] == 0.0


def test_a_one_way_router_walks_round_the_part_the_way_it_turns():
    ccw = PushPrior(w=1.0, turn_fraction=0.35, route_ccw=1.0)
    both = PushPrior(w=1.0, turn_fraction=0.35)
    spot = ccw.swarm_spot(15)
    a_spot = math.atan2(spot[1], spot[0])
    # A swarm a little counter-clockwise of its spot, out of the push, beyond the part.
    a = a_spot + 1.2
    robots = _blob(0.2 * np.array([math.cos(a), math.sin(a)]))
    light = robots.mean(0)
    from controller.embedding import SwarmBatch
    from controller.kernels import StateBatch
    s = StateBatch(light.reshape(1, 2), SwarmBatch.single(robots))
    def moved_by(prior):  # angle the light moves round the part (rad, + counter-clockwise)
        t = prior.targets(s)[0]
        return math.remainder(math.atan2(t[1], t[0]) - math.atan2(light[1], light[0]), 2 * math.pi)
    assert moved_by(both) < 0.0 < moved_by(ccw)
    # The face choice counts the walk the same way: 0.7 rad counter-clockwise of
    # face 0's spot, face 0 is nearly a full circle away for the one-way router.
    one_way = MovementPolicies([GPPolicy.prior(metadata=TURN, prior_mean=ccw)])
    nearest = MovementPolicies([GPPolicy.prior(metadata=TURN, prior_mean=both)])
    at = PushFrame(0.0, False).to_world(spot)
    b = math.atan2(at[1], at[0]) + 0.7
    robots = _blob(np.linalg.norm(at) * np.array([math.cos(b), math.sin(b)]))
    for mp in (one_way, nearest):
        mp.act((0.0, 0.0, 0.0), (0.0, 0.0, 1.5), robots.mean(0), robots)
    assert nearest._face == 0 and one_way._face == 1


def test_a_one_way_walker_can_take_the_first_face_that_closes_the_error(monkeypatch):
    prior = PushPrior(w=1.0, turn_fraction=0.35, route_ccw=1.0)
    spot = prior.swarm_spot(15)
    at = PushFrame(0.0, False).to_world(spot)
    robots = _blob(at * 1.1)                      # at face 0's spot
    err = np.array([0.03, 0.05])                  # face 0 pushes +y, face 1 -x, face 3 +x
    for cos, want in ((1.0, 0), (0.5, 0), (0.0, 0)):
        monkeypatch.setattr(mv, "FACE_CLOSING_COS", cos)
        mp = MovementPolicies([GPPolicy.prior(metadata=TURN, prior_mean=prior)])
        mp.position_tolerance = 0.03
        mp.act((0.0, 0.0, 0.0), (err[0], err[1], 1.5), robots.mean(0), robots)
        assert mp._face == want
    # An error along +x: the best face (3, pushing +x) is three quarters of the
    # one-way walk away; with a loose cosine the walker takes face 2 (half way
    # round, pushing -y), which still closes the error a little.
    err = np.array([0.05, -0.01])
    picks = {}
    for cos in (1.0, 0.0):
        monkeypatch.setattr(mv, "FACE_CLOSING_COS", cos)
        mp = MovementPolicies([GPPolicy.prior(metadata=TURN, prior_mean=prior)])
        mp.position_tolerance = 0.03
        step = mp.act((0.0, 0.0, 0.0), (err[0], err[1], 1.5), robots.mean(0), robots)
        picks[cos] = (mp._face, float(np.dot(step.frame.to_world(np.array([0.0, 1.0])), err)))
    assert picks[1.0][0] == 3 and picks[0.0][0] == 2
    assert all(along > 0.0 for _, along in picks.values())


def test_the_demo_set_hands_the_heading_near_the_goal_to_the_turner():
    from arena.config import load_config
    from deploy.commands.demo import DEFAULT_CONFIG
    from deploy.demo import DEMO_IN_PLACE, policy_controller_for

    assert mv.IN_PLACE == 0.0  # other users of a policy set keep the paper's choice by w_des
    cfg = load_config(str(DEFAULT_CONFIG))
    ctrl = policy_controller_for(cfg)
    mp = ctrl.policies
    assert sorted(mp.ws.tolist()) == [0.0, 1.0] and mp.in_place == DEMO_IN_PLACE == 3.0
    robots = _blob((-0.2, 0.0))
    tol = cfg.goal.position_tolerance
    # 2.5 tolerances off and 20 deg to turn: w_des is 0.26 (the push), but the demo turns in place.
    mp.act((0, 0, 0), (2.5 * tol, 0.0, math.radians(20.0)), robots.mean(0), robots)
    assert mp.ws[mp._idx] == 1.0
    mp.act((0, 0, 0), (3.5 * tol, 0.0, math.radians(20.0)), robots.mean(0), robots)
    assert mp.ws[mp._idx] == 0.0


def test_with_the_heading_done_the_turner_closes_the_position_from_the_end_the_swarm_is_at(monkeypatch):
    prior = PushPrior(w=1.0, turn_fraction=0.35, route_ccw=1.0)
    at = PushFrame(0.0, True).to_world(prior.swarm_spot(15))   # the swarm at face 0's other end
    robots = _blob(at * 1.1)
    push = PushFrame(0.0, True).to_world(np.array([0.0, 1.0]))
    err = 0.05 * push                                          # the position error along that push
    theta_goal = math.radians(3.0)                             # heading within its 10 deg tolerance
    frames = {}
    for done in (1.0, 0.0):
        monkeypatch.setattr(mv, "HEADING_DONE", done)
        mp = MovementPolicies([GPPolicy.prior(metadata=TURN, prior_mean=prior)])
        mp.position_tolerance, mp.angle_tolerance = 0.03, math.radians(10.0)
        frames[done] = mp.act((0.0, 0.0, 0.0), (err[0], err[1], theta_goal), robots.mean(0), robots).frame
    # With the heading done, the push from where the swarm stands (turning the
    # part 3 deg the "wrong" way is within tolerance) ...
    assert frames[1.0].mirror and frames[1.0].angle == 0.0
    assert np.dot(frames[1.0].to_world(np.array([0.0, 1.0])), err) > 0.99 * np.linalg.norm(err)
    # ... where the sign of the heading error alone picks the other end, a walk round the part.
    assert not frames[0.0].mirror
    # Out of the heading tolerance the end follows the heading error again.
    monkeypatch.setattr(mv, "HEADING_DONE", 1.0)
    mp = MovementPolicies([GPPolicy.prior(metadata=TURN, prior_mean=prior)])
    mp.position_tolerance, mp.angle_tolerance = 0.03, math.radians(10.0)
    assert not mp.act((0.0, 0.0, 0.0), (err[0], err[1], math.radians(30.0)), robots.mean(0), robots).frame.mirror
