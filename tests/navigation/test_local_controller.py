"""The local controller in closed loop (ideal unicycle, ideal lidar): goal poses, unmapped obstacles, escapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.navigation.follow import follow
from app.navigation.grid import OccupancyGrid
from app.navigation.local import Command, DriveLimits, LocalController, arcs, footprint_clearance_m, wrap_rad
from app.robots.scout.drive import SCOUT_2
from app.robots.scout.gateway import drive_limits

RES = 0.05
LIMITS = DriveLimits(
    max_speed_mps=1.5,
    max_yaw_rate_radps=0.785,
    max_accel_mps2=1.0,
    max_yaw_accel_radps2=2.0,
    footprint_length_m=0.5,
    footprint_width_m=0.4,
)
ROUTE_RADIUS_M = 0.3


def room(width_m: float = 12.0, depth_m: float = 6.0) -> np.ndarray:
    """Occupied cells of a walled room (walls 0.1 m thick), origin at its lower-left corner."""
    occupied = np.zeros((round(depth_m / RES), round(width_m / RES)), dtype=bool)
    occupied[:2] = occupied[-2:] = True
    occupied[:, :2] = occupied[:, -2:] = True
    return occupied


def grid(occupied: np.ndarray) -> OccupancyGrid:
    return OccupancyGrid(occupied, RES, (0.0, 0.0))


def test_arcs_are_exact_circles_and_lines():
    poses = arcs(np.array([1.0, 2.0, 0.5]), np.array([1.0, 0.5]), np.array([0.0, 0.5]), np.array([2.0, math.pi / 0.5]))
    np.testing.assert_allclose(poses[0, 0], [1 + 2 * math.cos(0.5), 2 + 2 * math.sin(0.5), 0.5])
    # half a turn on a circle of radius v / w = 1: the diameter away, heading reversed
    np.testing.assert_allclose(poses[1, 1, :2], [1 - 2 * math.sin(0.5), 2 + 2 * math.cos(0.5)], atol=1e-12)
    assert poses[1, 1, 2] == pytest.approx(0.5 + math.pi)


def test_footprint_clearance_is_the_distance_to_the_rectangle():
    points = np.array([[1.0, 0.0], [0.0, 0.7], [0.5, 0.5], [0.1, 0.1]])
    pose = np.array([[0.0, 0.0, 0.0]])
    per_point = [footprint_clearance_m(pose, points[k : k + 1], LIMITS)[0] for k in range(4)]
    np.testing.assert_allclose(per_point, [0.75, 0.5, math.hypot(0.25, 0.3), 0.0], atol=1e-6)
    turned = footprint_clearance_m(np.array([[0.0, 0.0, math.pi / 2]]), points[:1], LIMITS)[0]
    assert turned == pytest.approx(0.8, abs=1e-6)
    # signed: a point inside counts minus its depth (0.1 m to the nearer side), one outside as before
    inside = footprint_clearance_m(pose, points[3:], LIMITS, signed=True)[0]
    assert inside == pytest.approx(-0.1, abs=1e-6)
    assert footprint_clearance_m(pose, points[:1], LIMITS, signed=True)[0] == pytest.approx(0.75, abs=1e-6)


@pytest.mark.parametrize(
    ("start", "goal"),
    [
        ((1.0, 1.0, 0.0), (10.0, 4.5, math.pi / 2)),
        ((10.5, 5.0, math.pi), (1.2, 1.0, -2.5)),
        ((2.0, 3.0, 0.0), (2.6, 3.2, math.pi)),  # short, and facing away at the end
    ],
)
def test_it_reaches_the_goal_pose_within_5_cm_and_2_degrees(start, goal):
    world = grid(room())
    result = follow(world, world, start, goal, LIMITS, route_radius_m=ROUTE_RADIUS_M)
    assert result.reached
    assert result.position_error_m <= 0.05
    assert math.degrees(result.yaw_error_rad) <= 2.0
    assert result.min_clearance_m > 0.0
    speeds = np.linalg.norm(np.diff(result.poses[:, :2], axis=0), axis=1) / 0.1
    assert speeds.max() <= LIMITS.max_speed_mps + 1e-9


def test_it_drives_around_an_unmapped_box_on_its_route():
    mapped = room()
    world = mapped.copy()
    world[50:70, 110:122] = True  # 0.6 m x 1.0 m at x 5.5-6.1, y 2.5-3.5: on the straight route at y = 3
    result = follow(grid(mapped), grid(world), (1.0, 3.0, 0.0), (11.0, 3.0, 0.0), LIMITS, route_radius_m=ROUTE_RADIUS_M)
    assert result.reached and result.position_error_m <= 0.05
    assert result.min_clearance_m > 0.02  # never touched it
    passed = result.poses[(result.poses[:, 0] > 5.5) & (result.poses[:, 0] < 6.1)]
    assert len(passed) and np.all(np.abs(passed[:, 1] - 3.0) > 0.5 + LIMITS.footprint_width_m / 2)


def test_a_blocked_lane_is_escaped_and_replanned_around():
    mapped = room()
    mapped[58:62, 60:180] = True  # a wall along y = 3 from x = 3 to 9: two lanes
    world = mapped.copy()
    world[2:58, 115:125] = True  # the lower lane blocked at x = 5.75-6.25, which the map does not know
    result = follow(grid(mapped), grid(world), (1.0, 1.5, 0.0), (11.0, 1.5, 0.0), LIMITS, route_radius_m=ROUTE_RADIUS_M)
    assert result.reached and result.position_error_m <= 0.05
    assert result.replans >= 1
    assert result.min_clearance_m > 0.02
    assert result.poses[:, 1].max() > 3.1  # it went by the upper lane


def test_with_no_way_at_all_it_reports_stalled():
    mapped = room()
    world = mapped.copy()
    world[:, 115:125] = True  # a wall across the whole room
    result = follow(grid(mapped), grid(world), (1.0, 3.0, 0.0), (11.0, 3.0, 0.0), LIMITS, route_radius_m=ROUTE_RADIUS_M)
    assert result.status in ("stalled", "no path: goal_unreachable")
    assert result.min_clearance_m > 0.02
    assert result.poses[:, 0].max() < 5.75


def test_a_reached_goal_stays_reached_and_commands_stop():
    controller = LocalController(LIMITS)
    goal = np.array([2.0, 2.0, 0.3])
    command = controller.command(goal, np.zeros(2), np.array([[1.0, 2.0], [2.0, 2.0]]), np.zeros((0, 2)), goal)
    assert command == Command(0.0, 0.0, "reached")


def test_the_scout_passes_a_door_5_cm_wider_each_side_without_touching_it():
    """A 0.70 m wide, 0.93 m long base through a 0.8 m door in a wall across the room, off the straight line."""
    scout = drive_limits(SCOUT_2)
    occupied = room()
    occupied[:, 118:122] = True  # a wall 0.2 m thick at x = 5.9-6.1
    occupied[52:68, 118:122] = False  # the door: y = 2.6-3.4
    world = grid(occupied)
    start, goal = (2.0, 1.5, 0.0), (10.0, 4.5, 0.0)
    result = follow(
        world, world, start, goal, scout, route_radius_m=0.36, clearance_weight=10.0, clearance_falloff_m=1.0
    )
    assert result.reached and result.position_error_m <= 0.05
    assert math.degrees(result.yaw_error_rad) <= 2.0
    assert result.min_clearance_m > 0.0  # never touched a jamb
    through = result.poses[(result.poses[:, 0] > 5.9) & (result.poses[:, 0] < 6.1)]
    assert len(through) and np.all(np.abs(through[:, 1] - 3.0) < 0.05)  # through the door, within its 5 cm


def test_the_scout_backs_out_of_a_passage_too_narrow_to_turn_round_in():
    """A dead end 1.0 m wide (the Scout turning in place sweeps 1.16 m), the goal behind it: it reverses out."""
    occupied = room(6.0, 4.0)
    occupied[28:30, 60:] = occupied[50:52, 60:] = True  # walls at y = 1.4-1.5 and 2.5-2.6 from x = 3.0 on
    world = grid(occupied)
    result = follow(
        world,
        world,
        (4.8, 2.0, 0.0),  # facing the dead end
        (1.8, 2.0, math.pi),
        drive_limits(SCOUT_2),
        route_radius_m=0.36,
        clearance_weight=10.0,
        clearance_falloff_m=1.0,
    )
    assert result.reached and result.position_error_m <= 0.05
    assert result.min_clearance_m > 0.0
    in_passage = result.poses[(result.poses[:, 0] > 3.2) & (result.poses[:, 0] < 4.6)]
    assert len(in_passage) and np.all(np.abs(wrap_rad(in_passage[:, 2])) < math.radians(20))  # backing, not turning
