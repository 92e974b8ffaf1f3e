"""The direct model's lean command gives the plain formula's numbers to the
bit, step after step: velocity (light - robot) / 1 s capped at max_speed,
heading along the last motion."""
from dataclasses import replace

import numpy as np
import pytest

from arena.config import config_from_dict
from sim.kilobots import DirectModel


class _Light:
    def __init__(self, pos, radius=0.2):
        self.pos, self.radius = np.asarray(pos, dtype=float), radius


def _plain(cfg, xy, light, direction):
    """The formula as plain expressions: (velocity, new direction)."""
    d = light.pos - xy
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    scale = np.minimum(1.0, cfg.max_speed / np.maximum(dist, 1e-12))
    if cfg.light_radius_only:
        scale[dist > light.radius] = 0.0
    v = d * scale[:, None]
    moving = dist * scale > 1e-6
    return v, np.where(moving[:, None], v, direction)


@pytest.mark.parametrize("max_speed,radius_only", [(0.01, False), (0.01, True), (0.0, False), (1e-13, False)])
def test_command_is_the_plain_formula_bit_for_bit(max_speed, radius_only):
    base = config_from_dict({"robots": {"count": 9}}).robots
    cfg = replace(base, max_speed=max_speed, light_radius_only=radius_only)
    rng = np.random.default_rng(3)
    model = DirectModel(cfg, 9, rng)
    direction = model.dir.copy()
    light = _Light([0.05, -0.02])
    for step in range(6):
        xy = light.pos + rng.normal(0.0, 0.15, (9, 2))
        xy[0] = light.pos                             # one robot on the light: it keeps its heading
        if step % 2:
            xy[1] = light.pos + 1e-7                  # one within 2e-6 m: the masked path
        want_v, direction = _plain(cfg, xy, light, direction)
        v = model.command(0.1 * step, xy, light, 0.1)
        assert np.array_equal(v, want_v)
        assert np.array_equal(model.dir, direction)
        assert np.array_equal(model.get_state()["dir"], direction)


def test_every_robot_moving_swaps_buffers_without_losing_the_heading():
    cfg = config_from_dict({"robots": {"count": 4}}).robots
    model = DirectModel(cfg, 4, np.random.default_rng(0))
    light = _Light([0.0, 0.0])
    xy = np.array([[0.3, 0.0], [0.0, 0.3], [-0.3, 0.0], [0.0, -0.3]])
    first = model.command(0.0, xy, light, 0.1).copy()
    second = model.command(0.1, xy * 0.5, light, 0.1)
    assert np.array_equal(second, first)                   # capped at max_speed, same directions
    assert np.allclose(model.heading, [np.pi, -np.pi / 2, 0.0, np.pi / 2])
    model.set_state({"dir": np.tile([1.0, 0.0], (4, 1))})   # a restored state is never written through
    st = model.get_state()["dir"]
    model.command(0.2, xy[:, ::-1] * 2.0, light, 0.1)
    assert np.array_equal(st, np.tile([1.0, 0.0], (4, 1)))
