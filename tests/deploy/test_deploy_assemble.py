import json

import numpy as np
import pytest

from arena.config import load_config
from controller.plan import plan_from_dict
from deploy.assemble import AssembleOptions, run_assembly
from deploy.commands.demo import DEFAULT_CONFIG

# Part 0 is pushed a little to the right, then part 1 is pushed left until it
# touches part 0 (5 mm apart in the plan): part 0 must stay in place.
SHORT = {
    "name": "short", "time_limit": 900, "swarm_x": -0.3, "swarm_y": -0.1,
    "parts": [{"id": 0, "shape": "square", "size": 0.1, "x": -0.1, "y": 0.0, "marker": 0},
              {"id": 1, "shape": "square", "size": 0.1, "x": 0.12, "y": 0.0, "marker": 1}],
    "waypoints": [{"part": 0, "x": -0.06, "y": 0.0, "position_tolerance": 0.02, "angle_tolerance_deg": 15},
                  {"part": 1, "x": 0.045, "y": 0.0, "position_tolerance": 0.02, "angle_tolerance_deg": 15}],
}


@pytest.mark.slow
def test_a_short_two_waypoint_plan_finishes_and_the_placed_part_stays_put(tmp_path):
    plan = plan_from_dict(SHORT, "short.toml")
    report = run_assembly(load_config(DEFAULT_CONFIG), plan,
                          AssembleOptions(out_dir=tmp_path, seed=1, state="truth", video=False, quiet=True))
    assert report["success"], report
    assert [w["part"] for w in report["waypoints"]][:2] == [0, 1]
    assert all(p["within_tolerance"] for p in report["parts"].values())
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["success"] and saved["time_s"] == report["time_s"]
    trace = np.loadtxt(tmp_path / "trace.csv", delimiter=",", skiprows=1)
    placed = report["waypoints"][0]["reached_s"]
    after = trace[trace[:, 0] >= placed]
    # While part 1 is pushed up against it, part 0 stays within its tolerance.
    e0 = np.hypot(after[:, 4] - (-0.06), after[:, 5] - 0.0)
    assert len(after) > 10 and e0.max() <= 0.02 * 1.5
    assert np.hypot(trace[-1, 7] - 0.045, trace[-1, 8]) <= 0.02


@pytest.mark.slow
def test_the_tracker_sees_every_part_of_an_assembled_layout_at_once():
    import math

    from controller.plan import load_plan
    from deploy.assemble import arena_for_plan
    from deploy.commands.assemble import resolve_plan
    from deploy.demo import twin_tracker
    from sim.camera import SyntheticCamera
    from sim.world import Twin

    plan = load_plan(resolve_plan("four-squares"))
    cfg = arena_for_plan(load_config(DEFAULT_CONFIG), plan)
    twin = Twin(cfg, seed=0)
    perception, _ = twin_tracker(cfg, twin, SyntheticCamera.from_config(cfg, seed=0))
    # The four squares pressed together into one, robots pushing at one edge.
    for pid, w in plan.final_waypoints().items():
        twin.place_part(pid, *w.pose)
    twin.place_robots(twin.free_spots(cfg.robots.count, (0.0, -0.17), 0.03))
    twin.set_light_target(0.0, -0.1, 1.0)
    for _ in range(3):
        sensed = perception.sense()
        twin.step(2)
    seen = {p.id: p for p in sensed.state.parts}
    assert set(seen) == {p.id for p in plan.parts}
    for p in sensed.truth.parts:
        assert math.hypot(seen[p.id].x - p.x, seen[p.id].y - p.y) < 0.003
        assert abs(seen[p.id].theta - p.theta) < math.radians(1.0)
