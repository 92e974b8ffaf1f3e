import math

import pytest

from arena.config import TableConfig
from arena.errors import ConfigError
from controller.plan import final_overlap, load_plan, penetration
from deploy.commands.assemble import PLAN_DIR

PART = """
[[parts]]
id = {id}
shape = "square"
size = 0.1
x = {x}
y = 0.0
marker = {id}
"""
WAYPOINT = """
[[waypoints]]
part = {part}
x = {x}
y = {y}
theta_deg = 0
"""


def _write(tmp_path, text):
    p = tmp_path / "plan.toml"
    p.write_text(text)
    return p


def test_shipped_plans_load_and_their_final_layouts_touch_without_overlap():
    plans = {p.stem: load_plan(p) for p in PLAN_DIR.glob("*.toml")}
    assert {"four-squares", "c-and-t", "l-and-l"} <= set(plans)
    assert len(plans["four-squares"].parts) == 4
    for plan in plans.values():
        assert final_overlap(plan) is None
        assert set(plan.final_waypoints()) <= {p.id for p in plan.parts}


def test_a_good_plan_reads_waypoints_in_order(tmp_path):
    text = PART.format(id=0, x=-0.2) + PART.format(id=1, x=0.2) + WAYPOINT.format(part=1, x=0.06, y=0.0) \
        + WAYPOINT.format(part=0, x=-0.05, y=0.0)
    plan = load_plan(_write(tmp_path, text))
    assert [w.part for w in plan.waypoints] == [1, 0]
    assert plan.waypoints[0].position_tolerance == 0.02
    assert plan.waypoints[0].angle_tolerance == pytest.approx(math.radians(8))


@pytest.mark.parametrize("text, key, words", [
    (PART.format(id=0, x=0.0) + WAYPOINT.format(part=3, x=0.0, y=0.0), "waypoints[0].part", "unknown part 3"),
    (PART.format(id=0, x=0.0) + WAYPOINT.format(part=0, x=0.58, y=0.0), "waypoints[0].x", "leaves the 1.2 x 0.9 m table"),
    (PART.format(id=0, x=-0.2) + PART.format(id=1, x=0.2) + WAYPOINT.format(part=0, x=0.0, y=0.0)
     + WAYPOINT.format(part=1, x=0.05, y=0.0), "waypoints", "parts 0 and 1 overlap by 50 mm"),
    (PART.format(id=0, x=0.0), "waypoints", "at least one"),
    (PART.format(id=0, x=0.0).replace("square", "hexagon") + WAYPOINT.format(part=0, x=0.0, y=0.0),
     "parts[0].shape", "must be one of"),
    (PART.format(id=0, x=0.0) + WAYPOINT.format(part=0, x=0.0, y=0.0) + "speed = 3\n", "waypoints[0].speed",
     "unknown key"),
])
def test_a_bad_plan_is_one_line_naming_file_and_key(tmp_path, text, key, words):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_plan(path, TableConfig())
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg and f"key '{key}'" in msg and words in msg, msg


def test_missing_plan_file(tmp_path):
    with pytest.raises(ConfigError, match="no such plan file"):
        load_plan(tmp_path / "none.toml")


def test_penetration_of_touching_apart_and_overlapping_squares():
    import numpy as np

    a = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert penetration(a, a + [1.0, 0.0]) == pytest.approx(0.0)
    assert penetration(a, a + [1.5, 0.2]) < 0
    assert penetration(a, a + [0.7, 0.5]) == pytest.approx(0.3)
