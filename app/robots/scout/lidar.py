"""A planar lidar ray-cast against an occupancy grid: the Scout's RS-LiDAR-16 cut to one horizontal ring.

The paper's Scout carries a RoboSense RS-LiDAR-16 (360 degrees, +-2 cm). Navigation needs one horizontal
ring of it: ``beam_count`` rays evenly around the base, from its mounting point, each returning the
distance to the first occupied cell it enters (exactly where it crosses into that cell, not where a
sample happened to land), Gaussian range noise of ``range_sigma_m`` added, and no return (``inf``)
closer than ``range_min_m`` or beyond ``range_max_m``. Ray 0 points straight ahead: its range is the
frontal distance ``D`` the inspection uses. All rays march together through the grid in NumPy (:class:`RayCaster`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import Pose2D


@dataclass(frozen=True)
class PlanarLidar:
    """``beam_count`` rays over 360 degrees, ray 0 along the base's x axis, counter-clockwise;
    ``mount_x_m``: the sensor's offset ahead of the base centre; ranges in ``[range_min_m, range_max_m]``."""

    beam_count: int = 360
    range_min_m: float = 0.2
    range_max_m: float = 30.0
    range_sigma_m: float = 0.02
    mount_x_m: float = 0.0

    @property
    def angles_rad(self) -> np.ndarray:
        """Each ray's direction in the base frame (radians, ray 0 = 0 = straight ahead)."""
        return np.arange(self.beam_count) * (2.0 * math.pi / self.beam_count)

    @property
    def angle_increment_rad(self) -> float:
        return 2.0 * math.pi / self.beam_count

    def origin_xy(self, pose: Pose2D) -> np.ndarray:
        """Where the sensor is, in the pose's frame."""
        heading = np.array([math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)])
        return np.array([pose.x_m, pose.y_m]) + self.mount_x_m * heading

    def scan(self, caster: RayCaster, pose: Pose2D, rng: np.random.Generator | None = None) -> np.ndarray:
        """Ranges (metres; ``inf``: no return) of every ray from ``pose`` in the frame of ``caster``'s
        grid; with ``rng``, with range noise."""
        ranges = caster.cast(self.origin_xy(pose), pose.yaw_rad + self.angles_rad, self.range_max_m)
        if rng is not None:
            hit = np.isfinite(ranges)
            ranges[hit] += rng.normal(0.0, self.range_sigma_m, int(hit.sum()))
        ranges[(ranges < self.range_min_m) | (ranges > self.range_max_m)] = np.inf  # no return
        return ranges

    def points_xy(self, pose: Pose2D, ranges: np.ndarray) -> np.ndarray:
        """The returns of a scan taken at ``pose`` as points (N x 2) in the pose's frame."""
        hit = np.isfinite(ranges)
        angles = pose.yaw_rad + self.angles_rad[hit]
        return self.origin_xy(pose) + ranges[hit, None] * np.stack([np.cos(angles), np.sin(angles)], 1)


def frontal_range_m(ranges: np.ndarray) -> float:
    """The range ``D`` straight ahead (ray 0), ``inf`` when nothing is in range."""
    return float(ranges[0])


class RayCaster:
    """An occupancy grid made ready for casting rays. Its distance field lets a ray leap across free space
    (sphere tracing); near obstacles the ray walks from cell to cell (the grid traversal of Amanatides and
    Woo), so it stops exactly where it enters the first occupied cell, and a whole ring costs tens of
    vectorised steps rather than one per cell."""

    def __init__(self, grid: OccupancyGrid) -> None:
        self.grid = grid
        # metres from each cell's centre to the nearest occupied cell's centre (0 on occupied cells)
        self.clearance_m = distance_transform_edt(~grid.occupied) * grid.resolution_m
        self._clearance_cells = (self.clearance_m / grid.resolution_m).ravel()

    def cast(self, origin_xy: np.ndarray, angles_rad: np.ndarray, range_max_m: float) -> np.ndarray:
        """Distance from ``origin_xy`` along each direction to the first occupied cell (``inf`` when
        none within ``range_max_m``, or when the ray leaves the grid: a grid is convex, so a ray that
        leaves it never comes back). A ray starting in an occupied cell returns 0."""
        grid, res = self.grid, self.grid.resolution_m
        rows, cols = grid.shape
        # in cell units: the origin's place in the grid, and each ray's direction
        x0, y0 = (origin_xy[0] - grid.origin_xy[0]) / res, (origin_xy[1] - grid.origin_xy[1]) / res
        dx, dy = np.cos(angles_rad), np.sin(angles_rad)
        with np.errstate(divide="ignore"):
            inv_dx = np.where(np.abs(dx) < 1e-12, np.inf, 1.0 / dx)
            inv_dy = np.where(np.abs(dy) < 1e-12, np.inf, 1.0 / dy)
        step_x, step_y = (dx > 0).astype(float), (dy > 0).astype(float)
        t_max = range_max_m / res
        t = np.zeros(len(angles_rad))
        ranges = np.full(len(angles_rad), np.inf)
        rays = np.arange(len(angles_rad))
        while rays.size:
            tr = t[rays]
            fx, fy = x0 + dx[rays] * (tr + 1e-9), y0 + dy[rays] * (tr + 1e-9)  # just past a crossed boundary
            j, i = np.floor(fx), np.floor(fy)
            inside = (j >= 0) & (j < cols) & (i >= 0) & (i < rows) & (tr <= t_max)
            cell = np.where(inside, i * cols + j, 0).astype(np.int64)
            clearance = np.where(inside, self._clearance_cells[cell], 0.0)
            hit = inside & (clearance == 0.0)
            ranges[rays[hit]] = tr[hit] * res
            # Free within (clearance - half a cell diagonal) of any point of this cell: leap that far
            # when it is worth it, else on to where the ray leaves the cell.
            with np.errstate(invalid="ignore"):  # inf * 0 on a ray parallel to an axis
                exit_x = np.where(np.isinf(inv_dx[rays]), np.inf, (j + step_x[rays] - x0) * inv_dx[rays])
                exit_y = np.where(np.isinf(inv_dy[rays]), np.inf, (i + step_y[rays] - y0) * inv_dy[rays])
            leap = clearance - 1.5
            t[rays] = np.where(leap > 1.0, tr + leap, np.maximum(np.minimum(exit_x, exit_y), tr))
            rays = rays[inside & ~hit]
        ranges[ranges > range_max_m] = np.inf
        return ranges
