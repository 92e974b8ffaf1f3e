import math

import numpy as np
import pytest

from controller.routing import Grid, RoutingParams, carrot, path_length, potential, staging_point, step_cost

FREE = RoutingParams(cell=0.1, gain=0.0, clearance=0.0)


def _square(cx, cy, half):
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]])


def test_astar_finds_the_known_shortest_path_on_a_small_grid():
    # 10 x 6 cells of 0.1 m, no potential: from cell (0, 0) to (9, 3) the
    # shortest 8-connected path is 3 diagonal and 6 straight steps.
    grid = Grid(1.0, 0.6, [], FREE, walls=False)
    path = grid.astar(grid.centre((0, 0)), grid.centre((9, 3)))
    assert path_length(path) == pytest.approx(0.1 * (3 * math.sqrt(2) + 6))
    assert len(path) == 10
    assert np.allclose(path[0], grid.centre((0, 0))) and np.allclose(path[-1], grid.centre((9, 3)))


def test_astar_goes_round_a_part_and_never_through_it():
    part = _square(0.0, 0.0, 0.1)
    params = RoutingParams(cell=0.02, clearance=0.03)
    grid = Grid(1.2, 0.9, [part], params)
    start, goal = np.array([-0.3, 0.0]), np.array([0.3, 0.0])
    path = np.array(grid.astar(start, goal))
    # Every point keeps the clearance from the part's square (half 0.1 + 0.03).
    assert np.all(np.max(np.abs(path), axis=1) >= 0.1 + 0.03 - 1e-9)
    assert path_length(path) > 0.6 + 0.1
    assert np.allclose(path[-1], goal, atol=0.011)


def test_step_cost_rises_near_an_obstacle_as_the_reference_formula_says():
    pts = np.array([[0.0, 0.0]])
    q = 0.4
    for d in (0.05, 0.1, 0.2, 0.3):
        expect = 0.02 + 10 * 0.02 * (1 / d - 1 / q) ** 2
        assert step_cost([d + 0.02, 0.0], [d, 0.0], pts, q) == pytest.approx(expect)
    costs = [step_cost([d + 0.02, 0.0], [d, 0.0], pts, q) for d in (0.05, 0.1, 0.2, 0.3, 0.5)]
    assert all(a > b for a, b in zip(costs, costs[1:]))
    # Beyond q the step costs its length only; points add up.
    assert step_cost([0.5, 0.0], [0.52, 0.0], pts, q) == pytest.approx(0.02)
    two = np.array([[0.0, 0.0], [0.0, 0.2]])
    assert potential([[0.1, 0.1]], two, q)[0] == pytest.approx(2 * 10 * (1 / math.hypot(0.1, 0.1) - 1 / q) ** 2)


def test_the_path_keeps_off_the_walls_where_there_is_room():
    grid = Grid(1.2, 0.9, [], RoutingParams(cell=0.02))
    path = np.array(grid.astar([-0.5, -0.38], [0.5, -0.38]))
    # Along the bottom edge the potential of the wall pushes the path inwards.
    assert path[:, 1].max() > -0.36


def test_carrot_leads_along_the_path_and_staging_point_sits_behind():
    path = [np.array([0.0, 0.0]), np.array([0.1, 0.0]), np.array([0.1, 0.1])]
    assert np.allclose(carrot(path, [0.02, 0.01], 0.05), [0.07, 0.0])
    assert np.allclose(carrot(path, [0.09, 0.0], 0.05), [0.1, 0.04])
    assert np.allclose(carrot(path, [0.1, 0.09], 0.05), [0.1, 0.1])
    assert np.allclose(staging_point([0.0, 0.0], [0.3, 0.4], 0.15), [-0.09, -0.12])
