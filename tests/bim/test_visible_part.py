"""The part of a component's face a camera sees: a door behind a guard rail, seen over it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.bim.building import Component
from app.bim.visibility import Occluders, seen_extent, views_of, visible_part
from app.robots.scout.drive import Pose2D
from tests.bim.synthetic import box
from tests.inspection.wall_site import CAMERA, T_building_camera

# A 0.9 x 2.1 m door facing -x at x = 5 m, a 1.1 m guard rail 1 m before it, the camera 1 m up at x = 1.75 m:
# the rail's top hides the door below z = 1.0 + 0.1 * 3.25 / 2.25 = 1.144 m (54.5 % of its height).
DOOR = Component("door", "IfcDoor", "door", "L1", np.array([5.0, 0.0, 0.0]), 0.9, 2.1, 0.05, np.array([-1.0, 0, 0]))
RAIL = box("rail", (3.95, -1.0, 0.0), (4.0, 1.0, 1.1), "IfcRailing")
EYE = T_building_camera(Pose2D(1.5, 0.0, 0.0))


def test_a_door_over_a_guard_rail_is_seen_in_its_upper_part_full_width():
    part = visible_part(DOOR, EYE, CAMERA, Occluders([RAIL]))
    # rows of the 20 x 20 samples from 11 up (centres from 57.5 % of the height) are seen, each row whole
    assert part.right_m == pytest.approx((-0.45, 0.45))
    assert part.up_m == pytest.approx((2.1 * 0.05, 1.05))
    assert part.share == pytest.approx(0.45)
    assert not part.is_whole(DOOR)
    assert part.centre_m == pytest.approx((0.0, (0.105 + 1.05) / 2))
    # the goal planner's 5 x 5 samples see 2 rows of 5 of it
    assert views_of(DOOR, EYE, CAMERA, Occluders([RAIL])).coverage[0] == pytest.approx(0.4)


def test_unoccluded_the_whole_face_and_from_behind_nothing():
    whole = visible_part(DOOR, EYE, CAMERA, None)
    assert whole.right_m == pytest.approx((-0.45, 0.45)) and whole.up_m == pytest.approx((-1.05, 1.05))
    assert whole.share == 1.0 and whole.is_whole(DOOR)
    behind = T_building_camera(Pose2D(7.0, 0.0, np.pi))
    assert visible_part(DOOR, behind, CAMERA, None) is None


def test_an_opening_narrower_than_the_door_hides_its_edges():
    # The BIM sizes the door with its casing (0.9 x 2.1 m, 0.25 m deep) in a 0.2 m wall's 0.8 x 2.0 m opening
    # (as duplex's 1.02 m doors in 0.86 m openings): from 3.25 m the wall's edges at x = 4.9 hide the leaf,
    # midway at x = 5, beyond |y| = 0.4 * 3.25 / 3.15 = 0.413 m and above z = 1 + 3.25 / 3.15 = 2.032 m.
    door = dataclasses.replace(DOOR, depth_m=0.25)
    wall = Occluders(
        [
            box("left", (4.9, -3.0, 0.0), (5.1, -0.4, 2.7)),
            box("right", (4.9, 0.4, 0.0), (5.1, 3.0, 2.7)),
            box("lintel", (4.9, -0.4, 2.0), (5.1, 0.4, 2.7)),
        ]
    )
    assert wall.cut_for(door)
    part = visible_part(door, EYE, CAMERA, wall)
    assert part.right_m == pytest.approx((-0.405, 0.405))  # 18 of the 20 columns (0.045 m each)
    assert part.up_m == pytest.approx((-1.05, 1.995 - 1.05))  # 19 of the 20 rows (0.105 m each)
    # the goal planner's coverage counts the wall within the door's volume as the door's own
    assert views_of(door, EYE, CAMERA, wall).coverage[0] == 1.0
    # an uncut wall is the door's own volume: the door counts as seen whole
    uncut = Occluders([box("wall", (4.9, -3.0, 0.0), (5.1, 3.0, 2.7))])
    assert not uncut.cut_for(door)
    assert visible_part(door, EYE, CAMERA, uncut).is_whole(door)


def test_seen_extent_bounds_the_seen_cells_whole():
    seen = np.zeros((4, 5), bool)
    seen[1, 2] = seen[2, 3] = True
    assert seen_extent(seen) == (0.4, 0.8, 0.25, 0.75)
    assert seen_extent(np.zeros((3, 3), bool)) is None
    # a column with under half the fullest column's samples seen (rays slipping through a wall) does not count
    seen = np.ones((10, 10), bool)
    seen[:, 0] = False
    seen[[2, 6], 0] = True
    assert seen_extent(seen) == (0.1, 1.0, 0.0, 1.0)
