"""Robots in the twin camera look as real ones do: coin cells darker and
brighter than the board, mixed LED colours, and a projected pattern option."""
import numpy as np

from arena.models import CameraModel
from sim.camera import SyntheticCamera
from sim.render_options import RenderOptions
from sim.render_robots import RobotLooks
from sim.scene import Scene


def _scene(n=40):
    g = np.stack(np.meshgrid(np.linspace(-0.25, 0.25, 8), np.linspace(-0.15, 0.15, 5)), -1).reshape(-1, 2)[:n]
    return Scene(time=0.0, robot_ids=np.arange(n), robot_xy=g, robot_heading=np.zeros(n),
                 robot_velocity=np.zeros((n, 2)), robot_led=np.tile([0.0, 1.0, 0.0], (n, 1)), robot_radius=0.0165,
                 parts=(), part_poses=np.zeros((0, 3)), part_velocity=np.zeros((0, 3)), light_xy=(0.0, 0.0),
                 light_radius=0.1, light_intensity=0.0, light_profile="gaussian")


def test_looks_are_fixed_by_id_and_vary_across_the_swarm():
    a, b = RobotLooks(3), RobotLooks(3)
    ids = np.arange(200)
    bat = a.battery(ids)
    assert np.array_equal(bat, b.battery(ids[::-1])[::-1])
    assert (bat < 0.78).mean() > 0.6 and (bat > 1.0).any()        # mostly darker than the board, some glossy
    led = a.led(ids, np.tile([0.0, 1.0, 0.0], (200, 1)))
    assert len({tuple(np.sign(c)) for c in led}) >= 4 and (led.max(1) == 0).any()
    same = RobotLooks(3, variation=False)
    assert np.ptp(same.battery(ids)) == 0


def test_rendered_cells_are_darker_and_brighter_than_the_board():
    model = CameraModel.overhead(0.7, 0.5, 700, 500, height_m=1.2, px_per_m=1000.0)
    cam = SyntheticCamera(model, RenderOptions.clean(robot_variation=True), seed=1)
    img, tr = cam.render(_scene())
    grey = img.mean(-1)
    board = np.median(grey)
    # The cell sits 1.5 mm behind the centre (heading 0: image -x).
    u = np.rint(tr.robot_top_px[:, 0] - 1.5).astype(int)
    v = np.rint(tr.robot_top_px[:, 1]).astype(int)
    cell = grey[v, u]
    assert (cell < 0.8 * board).sum() >= 10 and (cell > board).sum() >= 1


def test_a_projected_pattern_textures_the_board():
    model = CameraModel.overhead(0.7, 0.5, 350, 250, height_m=1.2, px_per_m=500.0)
    plain = SyntheticCamera(model, RenderOptions.clean(), seed=1).render(_scene(0))[0]
    for kind in ("specks", "stripes", "checker"):
        img = SyntheticCamera(model, RenderOptions.clean(pattern=kind, pattern_contrast=0.3), seed=1).render(_scene(0))[0]
        inner = (slice(40, 210), slice(40, 310))
        assert img[inner].std() > 3 * plain[inner].std() + 5, kind
