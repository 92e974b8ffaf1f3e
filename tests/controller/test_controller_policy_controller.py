"""PolicyController: ArenaState in, LightCommand out, one decision per period."""
import math
from pathlib import Path

import numpy as np

from arena.messages import ArenaState, LightObs, PartState
from controller.movement import PolicyController, load_movement_policies

POLICIES = Path(__file__).resolve().parents[2] / "deploy" / "policies"


def _state(t, part=(0.0, 0.0, 0.0), light=(-0.15, 0.0), n=15, stale=False, with_part=True, seed=0):
    rng = np.random.default_rng(seed)
    xy = np.asarray(light) + rng.normal(0, 0.03, (n, 2))
    parts = (PartState(0, "square", *part),) if with_part else ()
    return ArenaState(stamp=t, seq=int(t * 10), robot_ids=np.arange(n), robot_xy=xy,
                      robot_heading=np.zeros(n), parts=parts, light=LightObs(*light, 0.2, 1.0), stale=stale)


def _controller(**kw):
    mp = load_movement_policies([POLICIES / "square_w0.npz"])
    return PolicyController(mp, 0, (0.3, 0.0), 0.0, angle_tolerance=math.pi, **kw)


def test_decides_once_per_period_and_moves_by_at_most_a_step():
    c = _controller(decision_period=1.0)
    s = _state(0.0)
    first = c.decide(s)
    step = np.hypot(first.x - s.light.x, first.y - s.light.y)
    assert 0.0 < step <= 0.015 + 1e-12 and first.intensity == 1.0
    again = c.decide(_state(0.5, light=(first.x, first.y)))
    assert (again.x, again.y) == (first.x, first.y)  # within the period: same target
    later = c.decide(_state(1.0, light=(first.x, first.y)))
    assert np.hypot(later.x - first.x, later.y - first.y) <= 0.015 + 1e-12
    assert later.seq > again.seq > first.seq


def test_holds_without_a_part_and_darkens_at_the_goal():
    c = _controller()
    held = c.decide(_state(0.0, with_part=False))
    assert held.intensity == 0.0  # nothing commanded yet: stay dark
    cmd = c.decide(_state(1.0))
    lost = c.decide(_state(2.0, stale=True))
    # a stale state holds the light where it was, dark, and says so
    assert (lost.x, lost.y, lost.intensity, lost.stale) == (cmd.x, cmd.y, 0.0, True)
    done = c.decide(_state(3.0, part=(0.29, 0.0, 0.0)))
    assert done.intensity == 0.0


def test_mean_action_is_deterministic():
    a = _controller().decide(_state(0.0, seed=3))
    b = _controller().decide(_state(0.0, seed=3))
    assert (a.x, a.y) == (b.x, b.y)
