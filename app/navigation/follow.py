"""A pure closed-loop drive: plan on the map, follow with the local controller, in a world the map may lack.

The robot is an ideal unicycle (it does exactly the commanded (v, w) for a cycle, along the exact arc), its
lidar an ideal planar scanner ray-marched on the world's grid. That is all the physics: enough to test the
controller's decisions (reaching a pose, avoiding and escaping unmapped obstacles, replanning) without the
simulated Scout (`sim/`), which has its own drive model, odometry and lidar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.navigation.costmap import with_points
from app.navigation.grid import OccupancyGrid
from app.navigation.local import (
    Command,
    ControllerConfig,
    DriveLimits,
    LocalController,
    arcs,
    footprint_clearance_m,
    wrap_rad,
)
from app.navigation.planner import (
    DEFAULT_CLEARANCE_FALLOFF_M,
    DEFAULT_CLEARANCE_WEIGHT,
    NoPathError,
    PlanningMap,
)


@dataclass(frozen=True)
class FollowResult:
    """What became of one drive (times in simulated seconds)."""

    status: str  # reached, stalled, timeout, or "no path: <reason>"
    poses: np.ndarray  # (T, 3) x_m, y_m, yaw_rad per cycle
    time_s: float
    replans: int
    min_clearance_m: float  # footprint to the world's occupied cells
    position_error_m: float
    yaw_error_rad: float

    @property
    def reached(self) -> bool:
        return self.status == "reached"


def lidar_points(world: OccupancyGrid, pose_xyyaw: np.ndarray, *, rays: int = 180, range_m: float = 6.0) -> np.ndarray:
    """Building-frame hits (N, 2) of an ideal planar scanner at the pose: where each ray meets its first
    occupied cell, to a quarter of a cell (the first sample inside it, so marking it marks that cell)."""
    step_m = world.resolution_m / 4
    angles = pose_xyyaw[2] + np.linspace(-np.pi, np.pi, rays, endpoint=False)
    ranges = np.arange(step_m, range_m, step_m)
    xy = pose_xyyaw[:2] + ranges[None, :, None] * np.stack([np.cos(angles), np.sin(angles)], -1)[:, None, :]
    ij = world.cell_of(xy)
    inside = world.inside(ij)
    hit = np.zeros(inside.shape, dtype=bool)
    hit[inside] = world.occupied[ij[inside][:, 0], ij[inside][:, 1]]
    first = np.argmax(hit, axis=1)
    rows = np.flatnonzero(hit[np.arange(rays), first])
    return xy[rows, first[rows]]


def world_clearance_m(world: OccupancyGrid, pose_xyyaw: np.ndarray, limits: DriveLimits) -> float:
    """Distance from the footprint at the pose to the nearest occupied cell's face (about, to half a cell)."""
    reach = int(np.ceil((limits.circumscribed_radius_m + 1.0) / world.resolution_m))
    i, j = world.cell_of(pose_xyyaw[:2])
    i0, j0 = max(i - reach, 0), max(j - reach, 0)
    cells = np.argwhere(world.occupied[i0 : i + reach + 1, j0 : j + reach + 1]) + np.array([i0, j0])
    if len(cells) == 0:
        return math.inf
    distance = footprint_clearance_m(pose_xyyaw[None], world.centre_of(cells), limits)[0]
    return max(float(distance) - world.resolution_m / 2, 0.0)


def follow(
    map_grid: OccupancyGrid,
    world: OccupancyGrid,
    start_pose: np.ndarray,
    goal_pose: np.ndarray,
    limits: DriveLimits,
    *,
    route_radius_m: float,
    clearance_weight: float = DEFAULT_CLEARANCE_WEIGHT,
    clearance_falloff_m: float = DEFAULT_CLEARANCE_FALLOFF_M,
    config: ControllerConfig | None = None,
    max_time_s: float = 120.0,
    max_replans: int = 3,
) -> FollowResult:
    """Drive from `start_pose` to `goal_pose` (x, y, yaw): routes on `map_grid`, lidar and collisions in `world`.

    Routes keep `route_radius_m` from the walls and pay the clearance cost (`PlanningMap`). A replan marks
    every lidar hit seen so far on the map, so the new route avoids what blocked the old one.
    """

    def planning_map(grid: OccupancyGrid) -> PlanningMap:
        return PlanningMap(
            grid,
            robot_radius_m=route_radius_m,
            clearance_weight=clearance_weight,
            clearance_falloff_m=clearance_falloff_m,
        )

    config = config or ControllerConfig()
    controller = LocalController(limits, config)
    pose = np.asarray(start_pose, dtype=float)
    goal = np.asarray(goal_pose, dtype=float)
    velocity = np.zeros(2)
    seen = np.zeros((0, 2))
    poses, clearances, replans = [pose], [world_clearance_m(world, pose, limits)], 0
    try:
        path = planning_map(map_grid).plan(pose[:2], goal[:2])
        status = "timeout"
        for _ in range(round(max_time_s / config.period_s)):
            points = lidar_points(world, pose)
            seen = np.concatenate([seen, points])
            command: Command = controller.command(pose, velocity, path.points_xy, points, goal)
            if command.status in ("reached", "stalled"):
                status = command.status
                break
            if command.status == "replan":
                if replans == max_replans:
                    status = "stalled"
                    break
                replans += 1
                away = seen[np.linalg.norm(seen - pose[:2], axis=1) > route_radius_m + 0.1]  # not the start's cell
                replanning = planning_map(with_points(map_grid, away))
                path = replanning.plan(pose[:2], goal[:2], start_tolerance_m=route_radius_m)
            velocity = np.array([command.v_mps, command.w_radps])
            pose = arcs(pose, velocity[:1], velocity[1:], np.array([config.period_s]))[0, 0]
            poses.append(pose)
            clearances.append(world_clearance_m(world, pose, limits))
    except NoPathError as exc:
        status = f"no path: {exc.reason}"
    return FollowResult(
        status=status,
        poses=np.array(poses),
        time_s=(len(poses) - 1) * config.period_s,
        replans=replans,
        min_clearance_m=min(clearances),
        position_error_m=math.dist(pose[:2], goal[:2]),
        yaw_error_rad=abs(float(wrap_rad(goal[2] - pose[2]))),
    )
