import math

import numpy as np

from arena.config import load_config
from arena.messages import ArenaState, LightObs, PartState
from controller.assembly import AssemblyController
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
    ctrl.decide(_state(30.0, [(-0.05, 0.0, 0.0), (0.05, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert ctrl.done and ctrl.phase == "done"
    assert [r.part for r in ctrl.records] == [0, 1, 0]
    last = ctrl.decide(_state(31.0, [(-0.05, 0.0, 0.0), (0.05, 0.0, 0.0)], swarm, swarm.mean(0)))
    assert last.intensity == 0.0 and last.seq == 5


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
