"""Global planner: optimal lengths against geometry, refusals with their reason, clearance, no collisions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.core.problems import InputError
from app.navigation.costmap import inflate, nearest_free
from app.navigation.floorplan import office_floor
from app.navigation.grid import OccupancyGrid
from app.navigation.planner import NoPathError, PlanningMap, plan_path

RES = 0.05
RADIUS_M = 0.3


def open_floor(size_m: float = 10.0) -> OccupancyGrid:
    n = round(size_m / RES)
    return OccupancyGrid(np.zeros((n, n), dtype=bool), RES, (0.0, 0.0))


def wall_floor() -> OccupancyGrid:
    """10 m x 10 m with a wall x in [5.0, 5.1], y in [0, 6] (cells 100..101, rows 0..119)."""
    grid = open_floor()
    grid.occupied[:120, 100:102] = True
    return grid


def tangent_and_arc_m(point: np.ndarray, corner: np.ndarray, radius_m: float, to_angle: float) -> float:
    """Shortest length from `point` around a disc at `corner` to the disc's point at angle `to_angle`."""
    d = np.linalg.norm(point - corner)
    towards = np.arctan2(*(point - corner)[::-1])
    tangent_angle = towards - np.arccos(radius_m / d)  # the tangent point on the side facing `to_angle`
    return float(np.sqrt(d**2 - radius_m**2) + radius_m * abs(np.angle(np.exp(1j * (to_angle - tangent_angle)))))


def segments_free(grid: OccupancyGrid, points_xy: np.ndarray, step_m: float) -> bool:
    for a, b in itertools.pairwise(points_xy):
        t = np.linspace(0.0, 1.0, max(int(np.linalg.norm(b - a) / step_m), 2))
        ij = grid.cell_of(a + (b - a) * t[:, None])
        if not grid.inside(ij).all() or grid.occupied[ij[:, 0], ij[:, 1]].any():
            return False
    return True


def test_open_floor_gives_the_straight_line():
    start, goal = np.array([1.03, 1.51]), np.array([8.87, 6.12])
    path = plan_path(open_floor(), start, goal, robot_radius_m=RADIUS_M)
    np.testing.assert_allclose(path.points_xy[[0, -1]], [start, goal])
    assert path.length_m == pytest.approx(np.linalg.norm(goal - start), rel=1e-6)
    assert len(path.points_xy) == 2
    assert np.isinf(path.min_clearance_m)


@pytest.mark.parametrize("coarse_factor", [1, 4])
def test_around_a_wall_the_length_is_the_tangent_route(coarse_factor: int):
    start, goal = np.array([2.0, 3.0]), np.array([8.0, 3.0])
    path = plan_path(
        wall_floor(), start, goal, robot_radius_m=RADIUS_M, clearance_weight=0.0, coarse_factor=coarse_factor
    )
    # Around the wall's two top corners (5.0, 6.0) and (5.1, 6.0), inflated to discs of the robot's radius.
    left = tangent_and_arc_m(start, np.array([5.0, 6.0]), RADIUS_M, np.pi / 2)
    right = tangent_and_arc_m(np.array([2.1, 3.0]), np.array([5.0, 6.0]), RADIUS_M, np.pi / 2)  # mirrored at x 5.05
    optimal_m = left + 0.1 + right
    assert optimal_m <= path.length_m <= 1.03 * optimal_m
    assert path.min_clearance_m >= RADIUS_M
    assert path.points_xy[:, 1].max() > 6.0 + RADIUS_M - RES
    assert len(path.points_xy) <= 12  # a few legs and the rounded corner, not a staircase of 180 cells


def test_the_clearance_weight_keeps_the_route_away_from_the_wall():
    start, goal = (2.0, 3.0), (8.0, 3.0)
    shortest = plan_path(wall_floor(), start, goal, robot_radius_m=RADIUS_M, clearance_weight=0.0)
    comfortable = plan_path(wall_floor(), start, goal, robot_radius_m=RADIUS_M, clearance_weight=5.0)
    assert shortest.min_clearance_m < RADIUS_M + 0.06
    assert comfortable.min_clearance_m > shortest.min_clearance_m + 0.15
    assert comfortable.length_m > shortest.length_m


@pytest.mark.parametrize(
    ("start", "goal", "reason", "field"),
    [
        ((5.05, 3.0), (8.0, 3.0), "start_in_collision", "start_xy"),
        ((5.3, 3.0), (8.0, 3.0), "start_in_collision", "start_xy"),  # free, but within the robot's radius
        ((2.0, 3.0), (4.9, 1.0), "goal_in_collision", "goal_xy"),
        ((-0.1, 3.0), (8.0, 3.0), "outside_map", "start_xy"),
        ((2.0, 3.0), (8.0, 10.5), "outside_map", "goal_xy"),
    ],
)
def test_refusals_say_why(start, goal, reason, field):
    with pytest.raises(NoPathError) as caught:
        plan_path(wall_floor(), start, goal, robot_radius_m=RADIUS_M)
    assert caught.value.reason == reason
    assert caught.value.problems[0].loc == (field,)
    assert isinstance(caught.value, InputError)


def test_a_goal_behind_a_closed_wall_is_unreachable():
    grid = wall_floor()
    grid.occupied[:, 100:102] = True
    with pytest.raises(NoPathError) as caught:
        plan_path(grid, (2.0, 3.0), (8.0, 3.0), robot_radius_m=RADIUS_M)
    assert caught.value.reason == "goal_unreachable"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_routes_across_an_office_floor_never_touch_an_inflated_cell(seed: int):
    grid = office_floor(seed, size_m=(40.0, 20.0))
    planning_map = PlanningMap(grid, robot_radius_m=RADIUS_M)
    single_level = PlanningMap(grid, robot_radius_m=RADIUS_M, coarse_factor=1)
    inflated = inflate(grid, RADIUS_M)
    rng = np.random.default_rng(seed)
    for _ in range(4):
        start = nearest_free(inflated, (rng.uniform(1, 8), rng.uniform(1, 19)), 3.0)
        goal = nearest_free(inflated, (rng.uniform(32, 39), rng.uniform(1, 19)), 3.0)
        path = planning_map.plan(start, goal)
        assert segments_free(inflated, path.points_xy, RES / 20)
        assert path.min_clearance_m >= RADIUS_M
        # the two-level search loses (almost) nothing against the search over the whole grid
        assert path.length_m <= 1.02 * single_level.plan(start, goal).length_m
        assert path.length_m >= np.linalg.norm(goal - start)
