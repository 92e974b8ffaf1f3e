import numpy as np

from arena.config import load_config
from arena.messages import ArenaState, LightObs, PartState
from deploy.commands.demo import DEFAULT_CONFIG
from controller.movement import PolicyController
from controller.routed import RoutedPolicyController
from deploy.demo import baseline_for, policy_controller_for


def _state(robots, stamp, light=(-0.2, 0.0)):
    robots = np.asarray(robots, float)
    return ArenaState(stamp, 1, np.arange(len(robots)), robots, np.full(len(robots), np.nan),
                      (PartState(0, "square", 0.0, 0.0, 0.0),), LightObs(*light, 0.2, 1.0))


def test_demo_policies_move_the_light_on_their_own():
    cfg = load_config(DEFAULT_CONFIG)
    ctrl = policy_controller_for(cfg)
    # The demo's set: the w = 0 pusher and the w = 1 turner.
    assert isinstance(ctrl, PolicyController) and len(ctrl.policies.policies) == 2
    scattered = np.random.default_rng(0).normal([-0.3, 0.2], 0.05, size=(15, 2))
    cmd = ctrl.decide(_state(scattered, 0.0, light=tuple(np.mean(scattered, 0))))
    step = ctrl.last_step
    # Far from the goal: the translation policy, and a real move (not a random walk of 2 mm).
    assert step.w_used == 0.0 and np.linalg.norm(step.action) > 0.01
    assert np.allclose([cmd.x, cmd.y], step.light_target)


def test_router_gathers_then_the_learned_policy_pushes():
    cfg = load_config(DEFAULT_CONFIG)
    ctrl = RoutedPolicyController(baseline_for(cfg), policy_controller_for(cfg))
    rng = np.random.default_rng(0)
    scattered = rng.normal([-0.3, 0.2], 0.12, size=(15, 2))
    first = ctrl.decide(_state(scattered, 0.0))
    assert ctrl.phase == "gather"
    assert np.allclose([first.x, first.y], np.median(scattered, axis=0))
    # Gathered where the router wants the swarm before a push (behind the part,
    # offset to the right for the counter-clockwise turn): the policy moves the light.
    g = np.array([cfg.goal.x, cfg.goal.y])
    u = g / np.linalg.norm(g)
    n = np.array([-u[1], u[0]])
    p = ctrl.router.params
    packed = p.robot_radius * np.sqrt(15 / 0.85)
    spot = -u * (p.part_radius + p.robot_radius + p.standoff + packed) - n * p.turn_max_fraction * p.part_radius
    behind = rng.normal(spot, 0.005, size=(15, 2))
    seqs = []
    for k in range(3):
        cmd = ctrl.decide(_state(behind, 1.0 + k, light=tuple(-u * 0.2)))
        seqs.append(cmd.seq)
    assert ctrl.phase == "policy"
    step = ctrl.mover.last_step
    assert step is not None and np.allclose([cmd.x, cmd.y], step.light_target)
    assert seqs == sorted(seqs) and len(set(seqs)) == 3 and seqs[0] > first.seq
