"""Goal points the Scout's rectangle can reach: a pocket a disc of its half width enters round an L-bend that
the 0.93 x 0.70 m base cannot turn through (corridors 0.8 m between walls, 0.75 m free on the 5 cm map: a
rectangle 0.72 m wide, grown by the margin, turns such a corner only if shorter than 2 (0.75 sqrt 2 - 0.72)
= 0.68 m)."""

from __future__ import annotations

import math

import numpy as np

from app.bim.building import Building, Component, Storey
from app.bim.goals import (
    BASE_CANNOT_REACH,
    BASE_MARGIN_M,
    TURN_CLEARANCE_M,
    base_pose_space,
    goal_points,
    start_components,
    storey_regions,
)
from app.bim.maps import occupancy_grid
from app.navigation.costmap import clearance_m, inflate, reachable_from
from app.robots.scout.drive import ScoutBody
from app.robots.scout.gateway import ScoutGatewayConfig
from tests.bim.imported import imported
from tests.bim.synthetic import box
from tests.bim.test_goals import CAMERA, EXAMPLE_CAMERA, SHARED_IFC
from tests.conftest import shared_data

START = (2.0, 2.0)
IN_POCKET = np.array([7.2, 5.625, 0.0])  # the base in the bend's east leg, on its centre line, facing x = 8


def l_pocket(wall_height_m: float) -> Building:
    """A switch at 1.1 m on the east end (x = 8) of a corridor y 5.2..6.0 (on the map's centre line of it)
    whose west end turns south into a corridor x 5.0..5.8 that opens onto a big floor; the corridors' walls
    `wall_height_m` tall."""
    h = wall_height_m
    elements = [
        box("west", (4.8, 3.0, 0.0), (5.0, 6.2, h)),  # the south leg's west wall, up to the top wall
        box("inner", (5.8, 3.0, 0.0), (6.0, 5.2, h)),  # the south leg's east wall, the bend's inner corner
        box("south", (5.8, 5.0, 0.0), (8.2, 5.2, h)),  # the east leg's south wall
        box("top", (4.8, 6.0, 0.0), (8.2, 6.2, h)),
        box("end", (8.0, 5.0, 0.0), (8.2, 6.2, 2.7)),  # the switch's wall
        box("switch", (7.98, 5.585, 1.1), (8.0, 5.665, 1.18), "IfcSwitchingDevice"),
        box("slab", (0.0, 0.0, -0.2), (10.0, 10.0, 0.0), "IfcSlab"),
    ]
    item = Component("switch", "IfcSwitchingDevice", "switch", "Ground", np.array([7.99, 5.625, 1.1]), 0.08, 0.08,
                     0.02, np.array([-1.0, 0.0, 0.0]), "end")  # fmt: skip
    return Building("IFC4", 1.0, [Storey("g", "Ground", 0.0)], elements, [item])


def plan(building: Building):
    grid = occupancy_grid(building, "Ground")
    return grid, goal_points(building, building.components, grid, CAMERA, start_xy=START, storey="Ground")


def test_the_margin_is_the_gateways_tight_one() -> None:
    assert ScoutGatewayConfig().tight_lattice_margin_m == BASE_MARGIN_M


def test_a_pocket_a_disc_reaches_but_the_base_cannot_turn_into_is_reported_for_the_base() -> None:
    building = l_pocket(wall_height_m=2.7)
    grid, goals = plan(building)
    # the disc check alone accepts the pose in the pocket: its centre is free and reached on the inflated map
    inflated = inflate(grid, CAMERA.footprint_radius_m)
    i, j = grid.cell_of(IN_POCKET[:2])
    assert reachable_from(inflated, np.array(START))[i, j]
    base = base_pose_space(grid, CAMERA)
    start = np.array([*START, 0.0])
    assert base.pose_free(IN_POCKET) and not base.reachable(start, IN_POCKET)  # the rectangle fits but cannot get in
    assert goals.goals == [] and goals.unreachable == [{"guid": "switch", "reason": BASE_CANNOT_REACH}]
    assert BASE_CANNOT_REACH.startswith("the Scout's base cannot get there: ")


def test_over_low_pocket_walls_the_goal_moves_back_out_of_the_pocket_to_where_the_base_gets() -> None:
    building = l_pocket(wall_height_m=0.3)  # the camera at 1 m sees the switch over them
    grid, goals = plan(building)
    (goal,) = goals.goals
    assert goals.unreachable == []
    pose = np.array(goal.pose)
    base = base_pose_space(grid, CAMERA)
    assert base.reachable(np.array([*START, 0.0]), pose)
    # the nearest poses before the switch are in the pocket, which the disc check alone accepts; this one is
    # outside it, over a low wall, facing the switch
    i, j = grid.cell_of(IN_POCKET[:2])
    assert reachable_from(inflate(grid, CAMERA.footprint_radius_m), np.array(START))[i, j]
    x, y = pose[:2]
    assert not (5.0 < x < 8.0 and 5.2 < y < 6.0) and not (5.0 < x < 5.8 and 3.0 < y < 6.0)
    assert abs((pose[2] - math.atan2(5.625 - y, 7.99 - x) + math.pi) % (2 * math.pi) - math.pi) < 0.2
    assert goal.coverage["switch"] >= CAMERA.min_coverage


def room_past_the_bend() -> Building:
    """`l_pocket` with its east end opened into a 2.8 x 4 m room (x 8.2..11, y 4..8) where the base can turn,
    a switch on the room's east wall facing back west, and another on the big floor (on a pillar's east face at
    x = 1.4, facing east): a disc of the base's half width gets into the room round the bend, the rectangle
    does not."""
    building = l_pocket(wall_height_m=2.7)
    building.elements = [e for e in building.elements if e.guid not in ("end", "switch", "slab")] + [
        box("room-south", (8.0, 3.8, 0.0), (11.2, 4.0, 2.7)),
        box("room-north", (8.0, 8.0, 0.0), (11.2, 8.2, 2.7)),
        box("room-east", (11.0, 3.8, 0.0), (11.2, 8.2, 2.7)),
        box("room-west-a", (8.0, 3.8, 0.0), (8.2, 5.2, 2.7)),
        box("room-west-b", (8.0, 6.0, 0.0), (8.2, 8.2, 2.7)),
        box("pillar", (1.0, 1.0, 0.0), (1.4, 1.4, 2.7)),
        box("slab", (0.0, 0.0, -0.2), (12.0, 10.0, 0.0), "IfcSlab"),
    ]
    room = Component("room", "IfcSwitchingDevice", "room", "Ground", np.array([10.99, 6.5, 1.1]), 0.08, 0.08, 0.02,
                     np.array([-1.0, 0.0, 0.0]), "room-east")  # fmt: skip
    floor = Component("floor", "IfcSwitchingDevice", "floor", "Ground", np.array([1.41, 1.2, 1.1]), 0.08, 0.08, 0.02,
                      np.array([1.0, 0.0, 0.0]), "pillar")  # fmt: skip
    building.components = [floor, room]
    return building


def test_a_room_only_a_disc_reaches_is_a_region_of_its_own_where_the_base_is_set_down() -> None:
    building = room_past_the_bend()
    grid = occupancy_grid(building, "Ground")
    inflated = inflate(grid, CAMERA.footprint_radius_m)
    assert reachable_from(inflated, np.array(START))[tuple(grid.cell_of(np.array([9.6, 6.0])))]  # one disc region
    (floor_start, floor_items), (room_start, room_items) = storey_regions(grid, CAMERA, building.components)
    assert [c.guid for c in floor_items] == ["floor"] and [c.guid for c in room_items] == ["room"]
    assert 8.2 < room_start[0] < 11.0 and 4.0 < room_start[1] < 8.0
    base = base_pose_space(grid, CAMERA)
    i, j = grid.cell_of(room_start)
    assert (base.labels[:, i, j] > 0).all()  # the base turns on the spot where it is set down
    assert not set(start_components(base, room_start)) & set(start_components(base, floor_start))
    room = building.components[1]
    from_floor = goal_points(building, [room], grid, CAMERA, start_xy=floor_start, storey="Ground")
    assert from_floor.unreachable == [{"guid": "room", "reason": BASE_CANNOT_REACH}]
    (goal,) = goal_points(building, [room], grid, CAMERA, start_xy=room_start, storey="Ground").goals
    assert goal.items == ["room"] and base.label_at(np.array(goal.pose)) in start_components(base, room_start)
    assert goal.coverage["room"] >= CAMERA.min_coverage


def test_duplex_a_door_before_a_landing_the_start_touches_at_one_cell_is_a_leg_of_its_own() -> None:
    """Duplex, Level 2's west flat: before the 0.91 m door ...$i (a tall cabinet 0.4 m before its other face)
    lies a landing the rectangle reaches only when set down there; of the 80 cells along its normals, 45 hold a
    pose of the landing's part, 2 one of the start's. It goes to the landing's part (it stayed with the start
    while one such cell sufficed, where no goal sees it), whose start serves it: the camera tilted, a part of it in
    view (`partial_min_share`; 58 % of its face with this camera, 50 % with the simulated Scout's). Each part's
    start is where the base turns on the spot: the east flat's 1.02 m door ...PL and the door ...ac beside it
    (25 and 10 of their cells before them in the landing's part, 6 and 0 in the start's) are a part of their
    own since the map holds the stairwells and their guard rails (`app.bim.maps.stairwells`); the west flat's
    ...R4 (6 in the start's, 9 in the room behind it, which cannot frame it) stays with the start
    (`PART_FACTOR`)."""
    building = imported(shared_data(SHARED_IFC / "duplex.ifc", "an IFC model"))
    grid = occupancy_grid(building, "Level 2")
    camera = EXAMPLE_CAMERA
    regions = storey_regions(grid, camera, [c for c in building.components if c.storey == "Level 2"])
    parts = {tuple(sorted(c.guid[-3:] for c in items)): start for start, items in regions}
    assert sorted(len(guids) for guids in parts) == [1, 2, 11, 12]
    assert ("pac", "vPL") in parts and any("vR4" in guids and "SFK" in guids for guids in parts)
    base = base_pose_space(grid, camera)
    roomy = clearance_m(grid) >= ScoutBody().circumscribed_radius_m + TURN_CLEARANCE_M
    for start in parts.values():
        i, j = grid.cell_of(start)
        assert (base.labels[:, i, j] > 0).all() and roomy[i, j]  # the base turns on the spot where it is set down
    ((start, (door,)),) = [(s, items) for s, items in regions if len(items) == 1]
    assert door.guid == "1aj$VJZFn2TxepZUBcKp$i" and np.linalg.norm(start - [3.23, -8.08]) < 0.1
    (goal,) = goal_points(building, [door], grid, camera, start_xy=start, storey="Level 2").goals
    assert base.label_at(np.array(goal.pose)) in start_components(base, start)
    assert camera.partial_min_share <= goal.coverage[door.guid] < camera.opening_min_coverage and goal.tilt_rad != 0
