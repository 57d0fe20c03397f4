"""Drives that stalled before: a passage 2.5 cm wider each side than the Scout (the duplex's Level 1 leaves
no more), a pallet whose faces lie on cell edges, and a goal only a disc could reach."""

from __future__ import annotations

import math

import numpy as np

from app.navigation.grid import OccupancyGrid
from app.navigation.lattice import PoseLattice
from app.robots.scout.drive import SCOUT_2, Pose2D
from app.robots.scout.gateway import GoalStatus, ScoutGateway, ScoutGatewayConfig
from sim.driving import drive
from sim.scout import Box, SimulatedScout, with_boxes

RES_M = 0.05


def rooms_joined_by_a_passage(width_m: float = 0.75, length_m: float = 1.0) -> OccupancyGrid:
    """Two 2.5 x 3 m rooms (x 0..2.5 and 2.5 + length..5 + length, y 0..3) joined by a passage `width_m` wide
    and `length_m` long along x, centred on y = 1.5."""
    cols, rows = round((5.0 + length_m) / RES_M) + 2, round(3.0 / RES_M) + 2
    occupied = np.zeros((rows, cols), dtype=bool)
    occupied[[0, -1], :] = True
    occupied[:, [0, -1]] = True
    wall = slice(round(2.5 / RES_M) + 1, round((2.5 + length_m) / RES_M) + 1)
    occupied[:, wall] = True
    door = slice(round((1.5 - width_m / 2) / RES_M) + 1, round((1.5 + width_m / 2) / RES_M) + 1)
    occupied[door, wall] = False
    return OccupancyGrid(occupied, RES_M, (-RES_M, -RES_M))


def corner_of_two_corridors(width_m: float = 0.8) -> OccupancyGrid:
    """An L of two corridors `width_m` wide, 3 m along x then 3 m along y: a disc of the Scout's half width
    turns its corner, the 0.93 x 0.70 m rectangle cannot (at most 2 sqrt(2) width - 2 x 0.70 = 0.86 m long)."""
    cells, span = round(width_m / RES_M), round(3.0 / RES_M)
    free = np.zeros((span + 2, span + 2), dtype=bool)
    free[1 : cells + 1, 1 : span + 1] = True
    free[1 : span + 1, span + 1 - cells : span + 1] = True
    return OccupancyGrid(~free, RES_M, (-RES_M, -RES_M))


def test_the_scout_drives_through_a_passage_2_5_cm_wider_each_side_within_5_cm_and_2_degrees() -> None:
    grid = rooms_joined_by_a_passage()
    start, goal = Pose2D(1.3, 1.5, 0.0), Pose2D(4.6, 1.9, math.radians(30.0))
    # the swept rectangle at the lattice's 2 cm margin finds no way through: the route it used to stall without
    lattice = PoseLattice(grid, SCOUT_2.length_m, SCOUT_2.width_m, margin_m=ScoutGatewayConfig().lattice_margin_m)
    assert lattice.plan(np.array(start), np.array(goal)) is None
    result = drive(grid, goal, start, seed=4)
    assert result.reached, result.reason
    assert result.final_pose_error_m <= 0.05 and result.final_yaw_error_deg <= 2.0
    assert result.contacts == 0 and result.min_clearance_m > 0.0
    assert result.path_length_m < 2.0 * math.dist(start[:2], goal[:2])


def test_a_pallet_with_its_faces_on_cell_edges_is_marked_in_its_own_cells_only() -> None:
    grid = rooms_joined_by_a_passage(width_m=1.5)
    pallet = Box(1.8, 0.85, 0.8, 0.6)  # x 1.4..2.2, y 0.55..1.15: cell edges
    world = with_boxes(grid, [pallet])
    start = Pose2D(0.6, 1.9, 0.0)
    scout = SimulatedScout(world, start, seed=5)
    gateway = ScoutGateway(scout, grid, start)
    goal_id = gateway.navigate(Pose2D(4.6, 1.5, 0.0))
    for _ in range(100):  # until beside the pallet, its north and west faces in view
        gateway.tick()
        scout.advance(gateway.config.control_period_s)
        if scout.pose.x_m >= pallet.x_m:
            break
    assert gateway.status(goal_id).status is not GoalStatus.failed
    in_pallet = world.occupied & ~grid.occupied
    (i0, j0), (i1, j1) = np.argwhere(in_pallet).min(axis=0), np.argwhere(in_pallet).max(axis=0)
    marked = gateway._unmapped
    assert marked[i1, j0 : j1 + 1].sum() >= 10 and marked[i0 : i1 + 1, j0].sum() >= 5  # its faces are seen
    # the returns off a face on a cell's edge fall half in front of it: pushed along the ray, and crossed by
    # more rays than hit them, those cells stay free (before: the whole row in front of the north face was marked)
    assert not marked[i1 + 1, j0 : j1 + 1].any() and not marked[i0 : i1 + 1, j0 - 1].any()
    assert (marked & ~in_pallet).sum() <= 2  # at most the cells beyond a face's ends, at its corners


def test_a_goal_a_disc_reaches_but_the_rectangle_cannot_fails_at_once_with_the_reason() -> None:
    grid = corner_of_two_corridors()
    result = drive(grid, Pose2D(2.6, 2.4, math.pi / 2), Pose2D(0.6, 0.4, 0.0), seed=6)
    assert not result.reached and result.reason == "no path: goal_unreachable"
    assert result.path_length_m == 0.0 and result.contacts == 0
