"""The direct model's compiled step loop moves every body exactly as the
numpy loop does: same poses, velocities and headings to the bit, single
twins and batches, whatever the light does."""
from dataclasses import replace

import numpy as np
import pytest

from arena.config import config_from_dict
from sim.batch import TwinBatch
from sim.world import Twin


def _cfg(n=15, motion="target", **robots):
    return config_from_dict({"robots": {"count": n, "model": "direct", **robots}, "parts": [{"shape": "square"}],
                             "light": {"motion": motion, "x": -0.2, "y": 0.05, "radius": 0.12}})


def _bodies(twin: Twin) -> np.ndarray:
    snap = twin.snapshot()
    return np.concatenate([snap.robots, snap.ctrls, snap.parts])


def _drive(twin, steps=8):
    for k in range(steps):
        twin.set_light_target(0.25 * np.cos(0.7 * k), 0.25 * np.sin(0.7 * k))
        twin.step(10)


@pytest.mark.parametrize("motion,robots", [
    ("target", {}),
    ("step", {}),
    ("target", {"light_radius_only": True}),              # robots outside the light stand still
    ("target", {"max_speed": 1e-6}),                       # slower than the heading threshold
])
def test_compiled_steps_are_the_numpy_loop_bit_for_bit(motion, robots):
    cfg = _cfg(motion=motion, **robots)
    fast, plain = Twin(cfg, seed=3), Twin(cfg, seed=3)
    plain.compiled = False
    fast._direct.solver_clock = True
    start = fast.robot_xy()
    _drive(fast)
    _drive(plain)
    assert fast._direct.solver_ns > 0                      # the compiled loop ran
    np.testing.assert_array_equal(_bodies(fast), _bodies(plain))
    np.testing.assert_array_equal(fast.robot_heading(), plain.robot_heading())
    assert fast.light.state == plain.light.state and fast.time == plain.time
    assert np.abs(fast.robot_xy() - start).max() > 1e-3 * (robots.get("max_speed", 0.01) / 0.01)


def test_compiled_steps_continue_after_a_snapshot_and_a_placed_part():
    cfg = _cfg()
    fast, plain = Twin(cfg, seed=8), Twin(cfg, seed=8)
    plain.compiled = False
    for t in (fast, plain):
        _drive(t, 3)
        snap = t.snapshot()
        t.place_part(0, 0.05, -0.02, 0.3)
        _drive(t, 3)
        t.restore(snap)
        _drive(t, 3)
    np.testing.assert_array_equal(_bodies(fast), _bodies(plain))


def test_compiled_batch_is_the_numpy_batch_with_arenas_on_their_own_clocks():
    cfg = _cfg(light_radius_only=True)
    fast, plain = TwinBatch(cfg, 3, seed=2), TwinBatch(cfg, 3, seed=2)
    plain.compiled = False
    for b in (fast, plain):
        late = Twin(cfg, seed=40)
        late.step(7)                                        # an arena 0.7 s ahead of the others
        b.swap(1, late)
        b.light.radius_k[2] = 0.3
    rng = np.random.default_rng(0)
    for _ in range(6):
        d = rng.uniform(-0.02, 0.02, (3, 2))
        for b in (fast, plain):
            b.light.move(d)
            b.step(10)
    (ra, pa), (rb, pb) = fast.poses(), plain.poses()
    np.testing.assert_array_equal(ra, rb)
    np.testing.assert_array_equal(pa, pb)
    np.testing.assert_array_equal(fast.robot_heading(), plain.robot_heading())
    np.testing.assert_array_equal(fast.light.xy, plain.light.xy)
    np.testing.assert_array_equal(fast.time(), plain.time())
    for j in range(3):
        np.testing.assert_array_equal(_bodies(fast.twin(j)), _bodies(plain.twin(j)))


def test_solver_clock_counts_only_what_the_solver_takes():
    twin = Twin(_cfg(n=40), seed=1)
    twin._direct.solver_clock = True
    _drive(twin, 4)
    first = twin._direct.solver_ns
    assert first > 0
    twin._direct.solver_clock = False
    _drive(twin, 4)
    assert twin._direct.solver_ns == first                 # off: not counted
    twin._direct.solver_clock = True
    assert twin._direct.solver_ns == 0                     # on again: counted from zero


def test_the_other_models_keep_the_numpy_loop():
    cfg = replace(_cfg(), robots=replace(_cfg().robots, model="phototaxis"))
    twin = Twin(cfg, seed=0)
    twin._direct.solver_clock = True
    twin.step(5)
    assert twin._direct.solver_ns == 0 and twin.time == pytest.approx(0.5)
