"""The Scout driven headless to one goal on a storey: the simulated robot, its gateway, and what happened.

:func:`drive` puts a :class:`~sim.scout.SimulatedScout` in the world (the storey's map plus the obstacles
the map lacks), gives its :class:`~app.robots.scout.gateway.ScoutGateway` the map alone, and runs both in
lockstep on simulated time (a control cycle, then the robot's physics until the next one) as fast as the
host allows, until the gateway reports the goal reached or failed. :class:`DriveResult` is measured in
the simulation's truth: the distance the base really drove, the least clearance between its footprint
and the world, its final pose against the goal. ``insitu sim drive`` and ``bench.driving`` use it.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass

import numpy as np

from app.core.problems import InputError
from app.navigation.costmap import clearance_m, inflate, reachable_from
from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import SCOUT_2, Pose2D, wrap_angle_rad
from app.robots.scout.gateway import GoalStatus, ScoutGateway, ScoutGatewayConfig
from sim.scout import Box, SimulatedScout, with_boxes

ROOMY_M = 1.0
"""A default start this far from every wall, where the storey has such room."""


@dataclass
class DriveResult:
    """One drive, measured in the simulation's truth (metres, seconds, degrees)."""

    reached: bool
    reason: str | None
    path_length_m: float  # driven, along the true path
    planned_length_m: float | None  # the gateway's last global route
    time_s: float  # simulated, from the goal to its outcome
    min_clearance_m: float  # footprint to the world (map and unmapped obstacles)
    final_pose_error_m: float
    final_yaw_error_deg: float
    contacts: int  # physics steps the bumper stopped
    replans: int
    start: tuple[float, float, float]  # x_m, y_m, yaw_rad

    def summary(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def default_start(grid: OccupancyGrid, goal_xy: np.ndarray | None = None, route_radius_m: float = 0.0) -> Pose2D:
    """A start near the middle of ``grid``, in room to move: among the cells from which a robot of
    ``route_radius_m`` can reach ``goal_xy`` (when one is given), those at least a metre from every wall
    (or as far as any is, and never so close that the Scout could not turn in place), the one nearest the
    grid's centre; heading +x."""
    clearance = clearance_m(grid)
    usable = clearance >= SCOUT_2.circumscribed_radius_m + 0.05
    if goal_xy is not None:
        with contextlib.suppress(InputError):  # a goal in collision: the drive fails with the planner's reason
            usable &= reachable_from(inflate(grid, route_radius_m), goal_xy)
    if not usable.any():
        raise InputError.at("No start", "no free cell where the Scout can turn in place", "from")
    roomy = usable & (clearance >= min(ROOMY_M, float(clearance[usable].max())))
    candidates = np.argwhere(roomy)
    centre = np.array(grid.shape) / 2.0
    i, j = candidates[np.argmin(np.linalg.norm(candidates - centre, axis=1))]
    x, y = grid.centre_of(np.array([i, j]))
    return Pose2D(float(x), float(y), 0.0)


def drive(
    grid: OccupancyGrid,
    goal: Pose2D,
    start: Pose2D | None = None,
    obstacles: list[Box] | None = None,
    seed: int = 0,
    config: ScoutGatewayConfig | None = None,
) -> DriveResult:
    """Drive the simulated Scout from ``start`` (default: :func:`default_start` in the world) to ``goal``
    on ``grid``, with ``obstacles`` in the world that the map lacks."""
    config = config or ScoutGatewayConfig()
    world = with_boxes(grid, obstacles or [])
    start = start or default_start(world, np.array(goal[:2]), config.route_radius_m)
    scout = SimulatedScout(world, start, seed=seed)
    gateway = ScoutGateway(scout, grid, start, config)
    outcome = gateway.run_goal(goal, scout.advance)
    pose = scout.pose
    return DriveResult(
        reached=outcome.status is GoalStatus.reached,
        reason=outcome.reason,
        path_length_m=scout.truth.distance_m,
        planned_length_m=None if outcome.path is None else outcome.path.length_m,
        time_s=(outcome.finished_s or gateway.time_s) - outcome.started_s,
        min_clearance_m=scout.truth.min_clearance_m,
        final_pose_error_m=math.dist(pose[:2], goal[:2]),
        final_yaw_error_deg=math.degrees(abs(wrap_angle_rad(goal.yaw_rad - pose.yaw_rad))),
        contacts=scout.truth.contacts,
        replans=outcome.replans,
        start=tuple(start),
    )
