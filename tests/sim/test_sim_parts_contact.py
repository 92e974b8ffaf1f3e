import numpy as np

from arena.config import config_from_dict
from controller.plan import penetration, pieces_at
from sim.world import Twin


def _two_squares(gap, n=12, light_x=0.5):
    parts = [{"id": 0, "shape": "square", "size": 0.1, "x": 0.0, "y": 0.0},
             {"id": 1, "shape": "square", "size": 0.1, "x": 0.1 + gap, "y": 0.0}]
    cfg = config_from_dict({"robots": {"count": n, "model": "direct", "light_radius_only": True},
                            "parts": parts, "light": {"x": light_x, "y": 0.0, "radius": 0.8}})
    t = Twin(cfg, seed=1)
    t.place_robots(t.free_spots(n, (-0.1, 0.0), 0.0), heading=np.zeros(n))
    return t, cfg


def test_a_part_pushed_into_another_shoves_it_and_they_never_interpenetrate():
    t, cfg = _two_squares(gap=0.02)
    deepest = 0.0
    for _ in range(40):
        t.advance(0.5)
        a, b = (pieces_at(p, q)[0] for p, q in zip(cfg.parts, t.part_poses()))
        deepest = max(deepest, penetration(a, b))
    p0, p1 = t.part_poses()
    assert p0[0] > 0.05 and p1[0] > 0.12 + 0.03      # both moved: contact carried the push across
    assert deepest < 0.002                           # touching, not overlapping (mm of solver slop)


def test_a_resting_part_holds_a_neighbour_pushed_against_it_only_with_friction():
    # Fewer robots than it takes to move two squares: the pushed one stops at
    # its neighbour, pressed against it, and the neighbour barely moves.
    t, cfg = _two_squares(gap=0.01, n=3)
    t.advance(30.0)
    p0, p1 = t.part_poses()
    a, b = (pieces_at(p, q)[0] for p, q in zip(cfg.parts, (p0, p1)))
    assert abs(penetration(a, b)) < 0.003            # pressed together
    assert p1[0] - 0.11 < 0.01
