"""Routes in a rectangle's pose space: every pose on them free for the real footprint, multi-point turns where
turning on the spot is impossible, none where the rectangle does not fit; and a tracker that drives them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.navigation.footprint import PoseSpace
from app.navigation.grid import OccupancyGrid
from app.navigation.lattice import HEADING_TOLERANCE_RAD, MAX_MOVE_CELLS, PoseLattice, move_vectors
from app.navigation.local import DriveLimits, arcs, wrap_rad
from app.navigation.track import PoseTracker

RES = 0.05
SCOUT_M = (0.93, 0.70)
MARGIN_M = 0.02
LIMITS = DriveLimits(1.5, 0.785, 1.0, 2.0, *SCOUT_M)


def junction(across_m: float = 0.95, down_m: float = 1.1) -> OccupancyGrid:
    """A passage `across_m` wide along x (y 0..across) meeting, at its east end, one `down_m` wide running south
    (x 4..4 + down): an L whose corner is too small to turn the Scout on the spot (its circle is 1.16 m)."""
    cells = round(0.1 / RES)
    cols, rows = round((4.0 + down_m) / RES) + 2 * cells, round((across_m + 4.0) / RES) + 2 * cells
    free = np.zeros((rows, cols), dtype=bool)
    top = rows - cells
    free[top - round(across_m / RES) : top, cells : cells + round((4.0 + down_m) / RES)] = True
    free[cells:top, cells + round(4.0 / RES) : cells + round((4.0 + down_m) / RES)] = True
    return OccupancyGrid(~free, RES, (-0.1, -4.1))


def test_each_heading_moves_along_its_own_direction_from_cell_centre_to_cell_centre():
    moves = move_vectors(36)
    angle = np.arctan2(moves[:, 0], moves[:, 1])
    error = np.abs(wrap_rad(angle - np.arange(36) * 2 * math.pi / 36))
    assert error.max() <= HEADING_TOLERANCE_RAD
    assert np.hypot(moves[:, 0], moves[:, 1]).max() <= MAX_MOVE_CELLS
    assert np.array_equal(moves[18:], -moves[:18])  # backing is the opposite heading's move
    assert moves[0].tolist() == [0, 1] and moves[9].tolist() == [1, 0]


def test_a_route_round_a_corner_too_tight_to_turn_in_turns_in_steps_on_free_poses_only():
    grid = junction()
    lattice = PoseLattice(grid, *SCOUT_M, margin_m=MARGIN_M)
    free = PoseSpace(grid, *SCOUT_M, margin_m=MARGIN_M)
    start, goal = np.array([1.0, 0.475, 0.0]), np.array([4.575, -3.0, -math.pi / 2])
    assert not free.pose_free(np.array([4.525, 0.475, -math.pi / 4]))  # no turning on the spot at the corner
    path = lattice.plan(start, goal)
    assert path is not None
    poses = np.column_stack([grid.centre_of(path.nodes[:, 1:]), lattice.yaws[path.nodes[:, 0]]])
    assert all(free.pose_free(pose) for pose in poses)
    assert np.linalg.norm(path.poses[0, :2] - start[:2]) < RES and np.linalg.norm(path.poses[-1, :2] - goal[:2]) < RES
    assert abs(wrap_rad(path.poses[-1, 2] - goal[2])) < math.radians(5)
    # the corner takes more than one turn on the spot, with driving between (forward or backing)
    turns = np.flatnonzero(path.kind == 0)
    assert len(turns) >= 2 and np.any(path.kind[turns[0] : turns[-1]] != 0)
    assert path.length_m >= 3.5 + 3.0 and path.turn_rad >= math.pi / 2 - 0.1


def test_a_start_on_the_goals_lattice_pose_is_a_route_without_legs():
    lattice = PoseLattice(junction(), *SCOUT_M, margin_m=MARGIN_M)
    path = lattice.plan(np.array([4.58, -3.01, math.pi / 2]), np.array([4.575, -3.03, math.pi / 2 + 0.01]))
    assert path is not None and len(path.kind) == 0 and path.length_m == 0.0
    assert np.allclose(path.poses, [[4.575, -3.025, math.pi / 2]])


def test_no_route_where_only_a_disc_fits_and_marked_obstacles_close_a_route():
    lattice = PoseLattice(junction(across_m=0.72), *SCOUT_M, margin_m=MARGIN_M)  # wider than the disc's 0.70
    assert lattice.plan(np.array([4.5, -3.0, math.pi / 2]), np.array([1.0, 0.36, 0.0])) is None
    lattice = PoseLattice(junction(), *SCOUT_M, margin_m=MARGIN_M)
    start, goal = np.array([4.575, -3.0, math.pi / 2]), np.array([4.575, -1.0, math.pi / 2])
    path = lattice.plan(start, goal)
    assert path is not None and path.kind.tolist() == [1] and lattice.still_free(path)
    across = lattice.grid.cell_of(np.stack([np.linspace(4.0, 5.1, 23), np.full(23, -2.0)], 1))
    lattice.update(across)
    assert not lattice.still_free(path)
    assert lattice.plan(start, goal) is None


def tracked(grid: OccupancyGrid, path, start: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, int]:
    """The ideal base driven by `PoseTracker` along `path` (no lidar points): its last pose and the cycles it
    took; every pose on the way checked free of the walls for the real rectangle."""
    tracker = PoseTracker(LIMITS)
    pose, velocity = start.copy(), np.zeros(2)
    free = PoseSpace(grid, *SCOUT_M, margin_m=0.0)
    for cycle in range(1200):
        command = tracker.command(pose, velocity, path, np.zeros((0, 2)), goal)
        if command.status == "reached":
            return pose, cycle
        assert command.status == "driving"
        velocity = np.array([command.v_mps, command.w_radps])
        pose = arcs(pose, velocity[:1], velocity[1:], np.array([0.1]))[0, 0]
        assert free.pose_free(pose)  # the real rectangle never meets a wall
    raise AssertionError("not reached in 120 s")


def test_the_tracker_drives_turns_forward_and_backing_legs_onto_the_goal():
    grid = junction()
    lattice = PoseLattice(grid, *SCOUT_M, margin_m=MARGIN_M)
    start, goal = np.array([1.0, 0.475, 0.0]), np.array([4.575, -3.0, -math.pi / 2 + 0.02])
    pose, _ = tracked(grid, lattice.plan(start, goal), start, goal)
    assert math.dist(pose[:2], goal[:2]) <= 0.05 and abs(wrap_rad(pose[2] - goal[2])) <= math.radians(2)


def room_with_a_box() -> OccupancyGrid:
    """A 6 x 4 m room (walls 0.1 m) with a 1 x 1 m box at x 2.5-3.5, y 1.5-2.5."""
    occupied = np.zeros((84, 124), dtype=bool)
    occupied[:2] = occupied[-2:] = occupied[:, :2] = occupied[:, -2:] = True
    occupied[32:52, 52:72] = True
    return OccupancyGrid(occupied, RES, (-0.1, -0.1))


def test_a_smoothed_route_has_few_long_legs_on_free_sweeps_and_is_driven_faster():
    grid = room_with_a_box()
    lattice = PoseLattice(grid, *SCOUT_M, margin_m=MARGIN_M)
    start, goal = np.array([0.8, 0.9, 0.0]), np.array([5.0, 3.0, 0.4])
    raw = lattice.plan(start, goal)
    smooth = lattice.smooth(raw)
    assert len(raw.kind) >= 7 and len(smooth.kind) <= len(raw.kind) // 2
    assert np.allclose(smooth.poses[[0, -1]], raw.poses[[0, -1]])
    assert smooth.length_m <= raw.length_m + 1e-9 and lattice.still_free(smooth)
    # every leg drives along its own heading or turns on the spot, and sweeps only free poses
    free = PoseSpace(grid, *SCOUT_M, margin_m=MARGIN_M)
    for a, b, kind in zip(smooth.poses[:-1], smooth.poses[1:], smooth.kind, strict=True):
        if kind == 0:
            assert np.allclose(a[:2], b[:2])
            poses = [np.array([*a[:2], yaw]) for yaw in np.linspace(a[2], a[2] + wrap_rad(b[2] - a[2]), 20)]
        else:
            along = (b[:2] - a[:2]) / np.linalg.norm(b[:2] - a[:2])
            assert np.isclose(a[2], b[2]) and np.allclose(kind * along, [math.cos(a[2]), math.sin(a[2])])
            poses = [np.array([*(a[:2] + t * (b[:2] - a[:2])), a[2]]) for t in np.linspace(0, 1, 40)]
        assert all(free.pose_free(pose) for pose in poses)
    _, cycles_raw = tracked(grid, raw, start, goal)
    pose_smooth, cycles_smooth = tracked(grid, smooth, start, goal)
    assert math.dist(pose_smooth[:2], goal[:2]) <= 0.05 and abs(wrap_rad(pose_smooth[2] - goal[2])) <= math.radians(2)
    assert cycles_smooth < 0.7 * cycles_raw


def test_a_smoothed_route_leaves_from_where_the_base_stands_and_a_new_obstacle_blocks_it():
    grid = room_with_a_box()
    lattice = PoseLattice(grid, *SCOUT_M, margin_m=MARGIN_M)
    start, goal = np.array([0.81, 0.93, 0.05]), np.array([5.0, 1.0, 0.0])
    smooth = lattice.smooth(lattice.plan(start, goal), start)
    assert np.allclose(smooth.poses[0], start) and smooth.kind.tolist()[:2] == [0, 1]
    assert lattice.still_free(smooth)
    lattice.update(lattice.grid.cell_of(np.stack([np.full(30, 4.0), np.linspace(0.0, 1.5, 30)], 1)))
    assert not lattice.still_free(smooth)


@pytest.mark.parametrize("blocked_at", [2.2])
def test_the_tracker_stops_for_an_obstacle_on_its_leg_and_asks_for_a_new_route(blocked_at):
    lattice = PoseLattice(junction(), *SCOUT_M, margin_m=MARGIN_M)
    start, goal = np.array([4.575, -3.0, math.pi / 2]), np.array([4.575, 0.0, math.pi / 2])
    path = lattice.plan(start, goal)
    wall = np.stack([np.linspace(4.0, 5.1, 23), np.full(23, -3.0 + blocked_at)], 1)
    tracker = PoseTracker(LIMITS)
    pose, velocity = start.copy(), np.zeros(2)
    for _ in range(300):
        command = tracker.command(pose, velocity, path, wall, goal)
        if command.status == "replan":
            break
        velocity = np.array([command.v_mps, command.w_radps])
        pose = arcs(pose, velocity[:1], velocity[1:], np.array([0.1]))[0, 0]
    assert command.status == "replan"
    front_m = -3.0 + blocked_at - (pose[1] + SCOUT_M[0] / 2)
    assert 0.0 < front_m < 0.5  # it came up to it, and stopped short
