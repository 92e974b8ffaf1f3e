import json

import numpy as np
import pytest

from arena.config import load_config
from arena.messages import ArenaState, PartState
from controller.baseline import BaselineController, Goal
from deploy.commands.demo import DEFAULT_CONFIG
from deploy.demo import DemoOptions, run_demo


def test_demo_loop_reaches_goal_on_fixed_seed(tmp_path):
    cfg = load_config(DEFAULT_CONFIG)
    report = run_demo(cfg, DemoOptions(out_dir=tmp_path, video=False, quiet=True, state="truth"))
    assert report["success"], report
    assert report["final_position_error_mm"] <= cfg.goal.position_tolerance * 1000
    assert abs(report["final_heading_error_deg"]) <= np.degrees(cfg.goal.angle_tolerance)
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["success"] and saved["time_to_goal_s"] == report["time_to_goal_s"]
    trace = np.loadtxt(tmp_path / "trace.csv", delimiter=",", skiprows=1)
    assert trace.shape[1] == 6 and np.all(np.diff(trace[:, 0]) > 0)


def _state(robots, part=(0.0, 0.0, 0.0)):
    robots = np.asarray(robots, float)
    return ArenaState(10.0, 1, np.arange(len(robots)), robots, np.full(len(robots), np.nan),
                      (PartState(0, "square", *part),), None)


def test_baseline_gathers_then_routes_round_the_part_then_pushes():
    ctrl = BaselineController(Goal(0, 0.3, 0.0, 0.0))
    # A scattered swarm ahead of the part: gather first, where the swarm is.
    rng = np.random.default_rng(0)
    scattered = rng.normal([0.3, 0.0], 0.12, size=(15, 2))
    cmd = ctrl.decide(_state(scattered))
    assert ctrl.phase == "gather"
    assert np.linalg.norm([cmd.x - np.median(scattered[:, 0]), cmd.y - np.median(scattered[:, 1])]) < 1e-9
    # Gathered ahead of the part: the light leads round the part, never through it.
    packed = rng.normal([0.25, 0.0], 0.01, size=(15, 2))
    cmd = ctrl.decide(_state(packed))
    assert ctrl.phase == "approach"
    assert np.hypot(cmd.x, cmd.y) > 0.106 + 0.0165
    assert abs(cmd.y) > 0.01
    # Gathered behind the part: push, the light on the goal side of the part,
    # leading the swarm by no more than the push leash.
    ctrl2 = BaselineController(Goal(0, 0.3, 0.0, 0.0))
    behind = rng.normal([-0.24, 0.0], 0.01, size=(15, 2))
    ctrl2.decide(_state(behind))
    cmd = ctrl2.decide(_state(behind))
    lead = np.hypot(cmd.x - np.median(behind[:, 0]), cmd.y - np.median(behind[:, 1]))
    assert ctrl2.phase == "push" and cmd.x > -0.075 and abs(cmd.y) < 0.01
    assert lead == pytest.approx(ctrl2.params.push_leash)
    assert cmd.seq == 2


def test_baseline_offsets_light_to_turn_and_goes_dark_at_goal():
    ctrl = BaselineController(Goal(0, 0.3, 0.0, 0.3))
    behind = np.random.default_rng(1).normal([-0.24, -0.05], 0.01, size=(15, 2))
    for _ in range(2):
        cmd = ctrl.decide(_state(behind))
    # Counter-clockwise turn wanted: the light moves to the right of the push line.
    assert ctrl.phase == "push" and cmd.y < 0
    done = BaselineController(Goal(0, 0.0, 0.0, 0.0))
    cmd = done.decide(_state(behind))
    assert done.phase == "done" and cmd.intensity == 0.0


def test_baseline_holds_the_light_when_the_part_is_not_seen():
    ctrl = BaselineController(Goal(0, 0.3, 0.0, 0.0))
    robots = np.random.default_rng(2).normal([-0.24, 0.0], 0.01, size=(15, 2))
    first = ctrl.decide(_state(robots))
    unseen = ArenaState(11.0, 2, np.arange(15), robots, np.full(15, np.nan), (), None)
    held = ctrl.decide(unseen)
    assert (held.x, held.y, held.intensity) == (first.x, first.y, first.intensity)
    assert held.seq == first.seq + 1
    stale = ArenaState(12.0, 3, np.arange(15), robots + 0.1, np.full(15, np.nan),
                       (PartState(0, "square", 0.0, 0.0, 0.0),), None, stale=True)
    assert ctrl.decide(stale).x == first.x


@pytest.mark.slow
def test_demo_loop_on_the_tracker_reaches_goal(tmp_path):
    cfg = load_config(DEFAULT_CONFIG)
    report = run_demo(cfg, DemoOptions(out_dir=tmp_path, video=False, quiet=True, state="tracker",
                                       record=False))  # recording is tested on its own; here it would only cost time
    tr = report["tracking"]
    assert tr["frames_without_part"] == 0
    assert tr["median_robot_mm"] < 1.0 and tr["median_part_mm"] < 1.0
    assert report["light_final_state"] == "safe"
    # The robots pack behind the part and at the light, on the twin's real-robot look.
    assert tr["mean_robots_seen"] > 0.99 * cfg.robots.count, tr
    assert report["success"], report
