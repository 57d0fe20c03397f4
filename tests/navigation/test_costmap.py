"""Clearance, inflation, reachability and nearest free cell against analytic distances and known rooms."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.problems import InputError
from app.navigation.costmap import clearance_m, inflate, nearest_free, reachable_from
from app.navigation.grid import OccupancyGrid

RES = 0.05


def grid_of(occupied: np.ndarray, origin_xy: tuple[float, float] = (0.0, 0.0)) -> OccupancyGrid:
    return OccupancyGrid(occupied, RES, origin_xy)


def single_cell(rows: int = 41, cols: int = 41) -> tuple[OccupancyGrid, np.ndarray]:
    occupied = np.zeros((rows, cols), dtype=bool)
    occupied[rows // 2, cols // 2] = True
    ii, jj = np.mgrid[:rows, :cols]
    centre_to_centre_m = np.hypot(ii - rows // 2, jj - cols // 2) * RES
    return grid_of(occupied), centre_to_centre_m


def test_clearance_of_a_wall_is_the_distance_to_its_face():
    occupied = np.zeros((20, 30), dtype=bool)
    occupied[:, 10] = True
    clearance = clearance_m(grid_of(occupied))
    j = np.arange(30)
    expected = np.where(j == 10, 0.0, (np.abs(j - 10) - 0.5) * RES)
    np.testing.assert_allclose(clearance, np.broadcast_to(expected, (20, 30)), atol=1e-12)


def test_clearance_of_one_cell_is_the_radial_distance_less_half_a_cell():
    grid, centre_to_centre_m = single_cell()
    expected = np.where(centre_to_centre_m == 0, 0.0, centre_to_centre_m - RES / 2)
    np.testing.assert_allclose(clearance_m(grid), expected, atol=1e-12)


def test_an_empty_grid_is_clear_everywhere():
    assert np.isinf(clearance_m(grid_of(np.zeros((5, 5), dtype=bool)))).all()


@pytest.mark.parametrize("radius_m", [0.0, 0.12, 0.3, 0.51])
def test_inflation_occupies_exactly_the_cells_within_the_radius(radius_m: float):
    grid, centre_to_centre_m = single_cell()
    inflated = inflate(grid, radius_m)
    expected = (centre_to_centre_m - RES / 2 < radius_m) | grid.occupied
    np.testing.assert_array_equal(inflated.occupied, expected)
    assert inflated.resolution_m == grid.resolution_m and inflated.origin_xy == grid.origin_xy
    # the disc's area in cells grows as pi (r + res/2)^2
    if radius_m >= 0.3:
        area_cells = np.pi * ((radius_m + RES / 2) / RES) ** 2
        assert inflated.occupied.sum() == pytest.approx(area_cells, rel=0.08)


def test_a_negative_radius_is_refused():
    grid, _ = single_cell()
    with pytest.raises(InputError, match="radius"):
        inflate(grid, -0.1)


def two_rooms(door_open: bool) -> OccupancyGrid:
    """A 4 m x 2 m floor (origin at (1, -1)) split at x = 3 m by a wall with a door 0.5 m wide."""
    occupied = np.zeros((40, 80), dtype=bool)
    occupied[:, 40:42] = True
    if door_open:
        occupied[15:25, 40:42] = False
    return grid_of(occupied, (1.0, -1.0))


def test_reachability_stops_at_a_closed_door_and_passes_an_open_one():
    closed = reachable_from(two_rooms(door_open=False), (1.5, 0.0))
    assert closed.sum() == 40 * 40 and closed[:, :40].all()
    opened = reachable_from(two_rooms(door_open=True), (1.5, 0.0))
    assert opened.sum() == 40 * 78 + 10 * 2
    inflated = inflate(two_rooms(door_open=True), 0.3)  # the door is narrower than the robot
    assert not reachable_from(inflated, (1.5, 0.0))[:, 42:].any()


@pytest.mark.parametrize("start_xy", [(3.02, -0.8), (0.5, 0.0)])
def test_reachability_from_an_occupied_or_outside_start_is_refused(start_xy):
    with pytest.raises(InputError) as caught:
        reachable_from(two_rooms(door_open=True), start_xy)
    assert caught.value.problems[0].loc == ("start_xy",)


def test_nearest_free_cell_of_a_point_in_a_wall():
    grid = two_rooms(door_open=False)  # wall cells 40, 41: x in [3.0, 3.1)
    np.testing.assert_allclose(nearest_free(grid, (3.02, 0.01), 0.5), (2.975, 0.025))
    np.testing.assert_allclose(nearest_free(grid, (3.08, 0.01), 0.5), (3.125, 0.025))
    free_xy = (2.01, 0.51)
    np.testing.assert_allclose(nearest_free(grid, free_xy, 0.5), (2.025, 0.525))
    assert nearest_free(grid, (3.05, 0.0), 0.01) is None
    assert nearest_free(grid, (30.0, 0.0), 1.0) is None
