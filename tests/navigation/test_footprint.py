"""A rectangle's free poses on a grid: exact against cells, at a goal's heading, through doors, round the circle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.core.problems import InputError
from app.navigation.footprint import PoseSpace, footprint_meets_cells
from app.navigation.grid import OccupancyGrid
from app.navigation.lattice import PoseLattice

RES = 0.05
SCOUT_M = (0.93, 0.70)


def test_a_rectangle_meets_the_cells_it_overlaps_and_no_others():
    half = RES / 2
    # 1.0 x 0.5 along x: its end face at x = 0.5, a cell's face at 0.5 when its centre is at 0.525
    at = np.array([[0.52, 0.0], [0.53, 0.0], [0.0, 0.27], [0.0, 0.28]])
    assert footprint_meets_cells(at, 0.0, 1.0, 0.5, half).tolist() == [True, False, True, False]
    turned = footprint_meets_cells(at[:, ::-1], math.pi / 2, 1.0, 0.5, half)
    assert turned.tolist() == [True, False, True, False]
    # at 45 degrees a corner reaches (0.5, 0.25) turned: (0.177, 0.530); the cells off the corner stay clear
    corner = np.array([0.5 * math.cos(math.pi / 4) - 0.25 * math.sin(math.pi / 4), 0.75 * math.sin(math.pi / 4)])
    above = np.array([np.add(corner, [0, 0.02]), np.add(corner, [0, 0.04])])
    diagonal = footprint_meets_cells(above, math.pi / 4, 1.0, 0.5, half)
    assert diagonal.tolist() == [True, False]


def two_rooms(door_cells: int) -> OccupancyGrid:
    """Two 3 x 3 m rooms (x 0-3 and 3.1-6.1, y 0-3) inside 0.1 m walls; the wall between them (x 3.0-3.1) has a
    door `door_cells` cells wide centred on the cells' centre at y = 1.475."""
    occupied = np.zeros((64, 126), dtype=bool)
    occupied[:2] = occupied[-2:] = occupied[:, :2] = occupied[:, -2:] = True
    occupied[:, 62:64] = True
    occupied[31 - door_cells // 2 : 31 - door_cells // 2 + door_cells, 62:64] = False
    return OccupancyGrid(occupied, RES, (-0.1, -0.1))


@pytest.mark.parametrize(("door_cells", "passes"), [(17, True), (14, False)])
def test_the_rectangle_passes_a_door_only_as_wide_as_it_and_its_margin(door_cells, passes):
    """0.85 m: 2.5 cm to spare each side of the 0.70 m base grown by 2.5 cm; 0.70 m: none."""
    space = PoseSpace(two_rooms(door_cells), *SCOUT_M, margin_m=0.025)
    start, goal = np.array([1.5, 1.5, 0.0]), np.array([4.6, 1.5, math.pi / 2])
    assert space.reachable(start, goal) is passes


def test_a_goal_the_circle_fits_but_the_rectangle_does_not_at_its_heading_is_unreachable():
    space = PoseSpace(two_rooms(18), *SCOUT_M, margin_m=0.025)
    start = np.array([1.5, 1.5, 0.0])
    # 0.42 m from the room's south wall: the base along the wall fits (0.35 + 0.025), across it does not (0.465)
    along, across = np.array([1.5, 0.42, math.pi]), np.array([1.5, 0.42, -math.pi / 2])
    assert space.pose_free(along) and not space.pose_free(across)
    assert space.reachable(start, along) and not space.reachable(start, across)


def test_headings_join_round_the_circle_and_cells_off_the_map_are_walls():
    open_floor = OccupancyGrid(np.zeros((40, 40), dtype=bool), RES, (0.0, 0.0))
    space = PoseSpace(open_floor, *SCOUT_M, headings=8)
    centre = np.array([1.0, 1.0, 0.0])
    assert space.reachable(centre, np.array([1.0, 1.0, -3.0]))
    assert not space.pose_free(np.array([0.3, 1.0, 0.0]))  # 0.465 m of the base past the edge at x = 0
    assert len(np.unique(space.labels[space.labels > 0])) == 1


def strip(height_m: float, length_m: float = 4.0) -> OccupancyGrid:
    """A closed passage `height_m` tall (y 0..height) and `length_m` long along x, inside 0.1 m walls."""
    rows, cols = round(height_m / RES) + 4, round(length_m / RES) + 4
    occupied = np.ones((rows, cols), dtype=bool)
    occupied[2:-2, 2:-2] = False
    return OccupancyGrid(occupied, RES, (-0.1, -0.1))


def test_a_base_turned_across_a_passage_it_cannot_turn_in_does_not_slide_along_it_when_steps_follow_the_heading():
    """0.99 m: the 0.93 m base fits across it (3 cm a side) but cannot turn (its circle is 1.16 m, in any
    position), so across it, it can only go back and forth across the passage, never along it; 8-connected
    steps let it slide sideways along it, a crab's move."""
    passage = strip(0.99)
    start, goal = np.array([1.0, 0.495, math.pi / 2]), np.array([3.0, 0.495, math.pi / 2])
    sliding = PoseSpace(passage, *SCOUT_M, margin_m=0.0)
    driving = PoseSpace(passage, *SCOUT_M, margin_m=0.0, max_step_off_heading_deg=35.0)
    assert sliding.pose_free(start) and sliding.pose_free(goal)
    assert sliding.reachable(start, goal)
    assert not driving.reachable(start, goal)
    assert PoseLattice(passage, *SCOUT_M, margin_m=0.0).plan(start, goal) is None  # nor has the pose lattice a route
    # along the passage, at its heading, it drives (and backs) anywhere
    along = np.array([1.0, 0.495, 0.0]), np.array([3.0, 0.495, math.pi])
    assert not driving.reachable(along[0], along[1])  # turning round needs the circle too
    assert driving.reachable(along[0], np.array([3.0, 0.495, 0.0]))


def test_drivable_steps_keep_every_route_a_base_can_drive():
    """Through the 0.85 m door of the two rooms and round the circle, the drivable steps join what 8-connected
    ones join; a step limit under 30 degrees would leave headings with no neighbour along them."""
    rooms = two_rooms(17)
    space = PoseSpace(rooms, *SCOUT_M, margin_m=0.025, max_step_off_heading_deg=30.0)
    assert space.reachable(np.array([1.5, 1.5, 0.0]), np.array([4.6, 1.5, math.pi / 2]))
    assert space.reachable(np.array([1.5, 1.5, 0.0]), np.array([1.5, 1.5, math.radians(135)]))
    with pytest.raises(InputError):
        PoseSpace(rooms, *SCOUT_M, max_step_off_heading_deg=20.0)
