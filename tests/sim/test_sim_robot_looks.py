"""Robots in the twin camera look as real ones do (figures measured on the real
images in shared/reference/real): cells darker and brighter than the board, a
PCB band at a third of the board's grey, LEDs of several colours that saturate
the sensor and spill past the outline, some off, robots from 8 to 40 px in
radius, and a projected pattern over board and robots alike."""
import numpy as np
import pytest

from arena.models import CameraModel
from sim import render_robots as rr
from sim.camera import SyntheticCamera
from sim.render_options import RenderOptions
from sim.render_robots import RobotLooks
from sim.scene import Scene


def _scene(n=40, led=(0.0, 1.0, 0.0), heading=0.0, xy=None):
    g = np.stack(np.meshgrid(np.linspace(-0.25, 0.25, 8), np.linspace(-0.15, 0.15, 5)), -1).reshape(-1, 2)[:n]
    g = g if xy is None else np.asarray(xy, float)
    return Scene(time=0.0, robot_ids=np.arange(n), robot_xy=g, robot_heading=np.full(n, heading),
                 robot_velocity=np.zeros((n, 2)), robot_led=np.tile(led, (n, 1)), robot_radius=0.0165,
                 parts=(), part_poses=np.zeros((0, 3)), part_velocity=np.zeros((0, 3)), light_xy=(0.0, 0.0),
                 light_radius=0.1, light_intensity=0.0, light_profile="gaussian")


def _rings(grey, tr, lo, hi):
    """Median grey per robot over radii lo..hi (robot radii) around its top."""
    yy, xx = np.mgrid[0:grey.shape[0], 0:grey.shape[1]]
    out = []
    for (u, v), r in zip(tr.robot_top_px, tr.robot_radius_px):
        d = np.hypot(xx - u, yy - v) / r
        out.append(np.median(grey[(d >= lo) & (d < hi)]))
    return np.array(out)


@pytest.fixture(scope="module")
def varied():
    model = CameraModel.overhead(0.7, 0.5, 700, 500, height_m=1.2, px_per_m=1000.0)
    cam = SyntheticCamera(model, RenderOptions.clean(robot_variation=True), seed=1)
    return cam.render(_scene())


def test_looks_are_fixed_by_id_and_vary_across_the_swarm():
    a, b = RobotLooks(3), RobotLooks(3)
    ids = np.arange(200)
    bat = a.battery(ids)
    assert np.array_equal(bat, b.battery(ids[::-1])[::-1])
    assert (bat < 0.78).mean() > 0.6 and (bat > 1.0).any()        # mostly darker than the board, some glossy
    led = a.led(ids, np.tile([0.0, 1.0, 0.0], (200, 1)))
    assert len({tuple(np.sign(c)) for c in led}) >= 4 and (led.max(1) == 0).any()
    assert np.ptp(led.max(1)[led.max(1) > 0]) > 0.8                # LEDs of several brightnesses
    same = RobotLooks(3, variation=False)
    assert np.ptp(same.battery(ids)) == 0 and np.ptp(same.body(ids)) == 0


def test_rendered_cells_are_darker_and_brighter_than_the_board(varied):
    img, tr = varied
    grey = img.mean(-1)
    board = np.median(grey)
    cell = _rings(grey, tr, 0.1, 0.55)   # the strap crosses it; the median is the cell's
    assert (cell < 0.8 * board).sum() >= 20 and (cell > board).sum() >= 1


def test_the_pcb_band_is_as_dark_as_on_real_robots(varied):
    img, tr = varied
    grey = img.mean(-1)
    band = _rings(grey, tr, 0.78, 0.94) / np.median(grey)
    # Real robots: 0.29-0.43 of the board there; never black, never board-bright.
    assert 0.15 < np.median(band) < 0.5 and band.max() < 0.6


def test_led_saturates_white_at_the_core_and_spills_past_the_outline():
    model = CameraModel.overhead(0.7, 0.5, 700, 500, height_m=1.2, px_per_m=1000.0)
    cam = SyntheticCamera(model, RenderOptions.clean(), seed=1)
    img, tr = cam.render(_scene(8, led=(0.0, 1.0, 0.0)))
    for (u, v), r in zip(tr.robot_led_px, tr.robot_radius_px):
        u, v = int(round(u)), int(round(v))
        assert img[v, u].min() >= 250                        # white where it saturates
        # Heading 0 is image +x: past the rim the board is tinted green.
        out = img[v, int(round(u + 0.3 * r))].astype(int)
        assert out[1] >= 250 and out[1] - out[0] > 20, out
    assert np.hypot(*(tr.robot_led_px[0] - tr.robot_top_px[0])) > 0.8 * tr.robot_radius_px[0]


@pytest.mark.parametrize("radius_px", [8.0, 40.0])
def test_robots_from_8_to_40_px_keep_their_outline_where_truth_says(radius_px):
    ppm = radius_px / 0.0165 * (1.5 - 0.034) / 1.5
    w = h = int(0.3 * ppm)
    cam = SyntheticCamera(CameraModel.overhead(0.3, 0.3, w, h, height_m=1.5, px_per_m=ppm),
                          RenderOptions.clean(table_width=0.3, table_height=0.3, robot_variation=True, headings=8,
                                              subpixel=2), seed=2)
    img, tr = cam.render(_scene(4, led=(0.0, 0.0, 0.0), xy=[(-0.06, 0.04), (0.06, 0.04), (-0.06, -0.04),
                                                             (0.06, -0.04)]))
    np.testing.assert_allclose(tr.robot_radius_px, radius_px, rtol=0.01)
    grey = img.mean(-1)
    yy, xx = np.mgrid[0:h, 0:w]
    for (u, v), r in zip(tr.robot_top_px, tr.robot_radius_px):
        d = np.hypot(xx - u, yy - v)
        # Board outside, a darker ring inside the outline, whatever the cell.
        assert np.median(grey[(d > 1.15 * r) & (d < 1.4 * r)]) > 0.9 * np.median(grey)
        assert np.median(grey[(d > 0.8 * r) & (d < 0.93 * r)]) < 0.55 * np.median(grey)


def test_a_projected_pattern_textures_the_board_and_the_robots():
    model = CameraModel.overhead(0.7, 0.5, 350, 250, height_m=1.2, px_per_m=500.0)
    plain = SyntheticCamera(model, RenderOptions.clean(), seed=1).render(_scene(0))[0]
    inner = (slice(40, 210), slice(40, 310))
    for kind in ("specks", "stripes", "checker"):
        img = SyntheticCamera(model, RenderOptions.clean(pattern=kind, pattern_contrast=0.3), seed=1).render(_scene(0))[0]
        assert img[inner].std() > 3 * plain[inner].std() + 5, kind
    # Stripes 0.1 m wide: a robot in a bright stripe is brighter than the same robot in a dark one.
    opts = RenderOptions.clean(pattern="stripes", pattern_contrast=0.3, pattern_scale=0.2)
    cam = SyntheticCamera(model, opts, seed=1)
    img, tr = cam.render(_scene(2, led=(0.0, 0.0, 0.0), xy=[(0.05, 0.0), (-0.05, 0.0)]))
    cell = _rings(img.mean(-1), tr, 0.1, 0.55)
    assert cell[0] / cell[1] == pytest.approx(1.3 / 0.7, rel=0.1)


def test_sprite_layers_keep_clip_and_highlight_out_of_the_cell():
    # The cell sprite leaves the clip and the specular spot to the body: where the body
    # draws them, the cell's coverage is low.
    g = np.linspace(-0.012, 0.012, 97)
    X, Y = np.meshgrid(g, g)
    cell = rr._battery_layers(X, Y, 0.0165, 1e-4).astype(np.float32)
    body = rr._robot_layers(X, Y, 0.0165, 1e-4).astype(np.float32)
    along = np.abs(X - rr.BATTERY_C[0] - 0.0008)
    inner = np.hypot(X, Y) < 0.008
    assert cell[..., 3][(along < 0.5 * rr.CLIP_HALF_WIDTH) & inner].max() < 0.05
    assert cell[..., 3][(along > 1.5 * rr.CLIP_HALF_WIDTH) & inner].min() > 0.99
    lit_cell = rr._battery_light(cell.copy(), X, Y, X, Y, 0.0165, 1e-4)
    lit_body = rr._body_light(body.copy(), X, Y, X, Y, 0.0165, 1e-4)
    spot = np.unravel_index(np.argmax(lit_body[..., :3].sum(-1)), X.shape)
    assert lit_body[spot][:3].min() > 1.0                  # a highlight above the board's white
    assert lit_cell[spot][3] < 0.2                         # ... that the cell leaves uncovered
