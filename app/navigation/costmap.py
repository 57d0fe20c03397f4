"""What the robot's footprint makes of an occupancy grid: clearance, inflation, reachability, nearest free cell.

A disc-shaped robot (radius `r`) collides where its centre is closer than `r` to an obstacle, so planning on
the grid *inflated* by `r` treats the robot as a point. Distances come from SciPy's exact Euclidean distance
transform; connectivity from `scipy.ndimage.label` (8-connected, as the planner moves).

`clearance_m` is the distance from a cell's centre to the nearest face of an occupied cell: the
centre-to-centre distance less half a cell (exact along the grid's axes, at most 0.21 cell optimistic on a
diagonal). It is 0 on occupied cells, and cells beyond the map's edge are not obstacles.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from app.core.problems import InputError
from app.navigation.grid import OccupancyGrid

EIGHT_CONNECTED = np.ones((3, 3), dtype=bool)


def clearance_m(grid: OccupancyGrid) -> np.ndarray:
    """Distance (m) from each cell's centre to the nearest occupied cell's face; 0 on occupied cells."""
    if not grid.occupied.any():
        return np.full(grid.shape, np.inf)
    centre_to_centre = ndimage.distance_transform_edt(~grid.occupied) * grid.resolution_m
    return np.where(grid.occupied, 0.0, np.maximum(centre_to_centre - grid.resolution_m / 2, 0.0))


def inflate(grid: OccupancyGrid, radius_m: float) -> OccupancyGrid:
    """The grid with every cell closer than `radius_m` to an obstacle occupied: where a disc robot's centre can't be."""
    if radius_m < 0:
        raise InputError.at("invalid robot radius", "must be >= 0", "radius_m")
    return OccupancyGrid(grid.occupied | (clearance_m(grid) < radius_m), grid.resolution_m, grid.origin_xy)


def free_cell_of(grid: OccupancyGrid, xy: np.ndarray) -> tuple[int, int] | None:
    """(i, j) of the free cell holding building-frame point `xy`, or None when it is occupied or off the map."""
    ij = grid.cell_of(np.asarray(xy, dtype=float)[:2])
    if not grid.inside(ij) or grid.occupied[ij[0], ij[1]]:
        return None
    return int(ij[0]), int(ij[1])


def component_labels(grid: OccupancyGrid) -> np.ndarray:
    """Label (1, 2, ...) of each free cell's 8-connected component; 0 on occupied cells."""
    labels, _ = ndimage.label(~grid.occupied, structure=EIGHT_CONNECTED)
    return labels


def reachable_from(grid: OccupancyGrid, start_xy: np.ndarray) -> np.ndarray:
    """Bool mask of the cells 8-connected to the free cell at `start_xy` on `grid` (already inflated).

    Raises `InputError` at `start_xy` when the start is off the map or in an occupied cell.
    """
    ij = free_cell_of(grid, start_xy)
    if ij is None:
        raise InputError.at("start not free", "outside the map or in an occupied (inflated) cell", "start_xy")
    labels = component_labels(grid)
    return labels == labels[ij]


def nearest_free(grid: OccupancyGrid, xy: np.ndarray, max_m: float) -> np.ndarray | None:
    """Centre (x, y) of the free cell nearest to `xy` within `max_m`, or None when there is none.

    Only the window of cells within `max_m` is searched, so this is cheap on a large map.
    """
    xy = np.asarray(xy, dtype=float)[:2]
    res = grid.resolution_m
    reach = int(np.ceil(max_m / res)) + 1
    ci, cj = grid.cell_of(xy)
    rows, cols = grid.shape
    i0, i1 = max(ci - reach, 0), min(ci + reach + 1, rows)
    j0, j1 = max(cj - reach, 0), min(cj + reach + 1, cols)
    if i0 >= i1 or j0 >= j1:
        return None
    ii, jj = np.mgrid[i0:i1, j0:j1]
    centres = grid.centre_of(np.stack([ii, jj], axis=-1))
    distance = np.linalg.norm(centres - xy, axis=-1)
    distance[grid.occupied[i0:i1, j0:j1] | (distance > max_m)] = np.inf
    best = np.unravel_index(np.argmin(distance), distance.shape)
    return None if not np.isfinite(distance[best]) else centres[best]


def with_points(grid: OccupancyGrid, points_xy: np.ndarray) -> OccupancyGrid:
    """The grid with the cells holding `points_xy` (N, 2) occupied: live obstacles (lidar hits) the map lacks."""
    occupied = grid.occupied.copy()
    ij = grid.cell_of(np.asarray(points_xy, dtype=float).reshape(-1, 2))
    ij = ij[grid.inside(ij)]
    occupied[ij[:, 0], ij[:, 1]] = True
    return OccupancyGrid(occupied, grid.resolution_m, grid.origin_xy)
