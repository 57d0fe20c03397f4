"""The occupancy grid every navigation step shares: cells of a storey's plan that block a robot.

Cell `[i, j]` covers x in `[origin_x + j*res, origin_x + (j+1)*res)` and y in `[origin_y + i*res, ...)`:
row 0 is the lowest y, as in the building frame, so no hand alignment is needed. The ROS `map_server`
image is the same grid flipped (its first row is the highest y); `app.bim.maps` writes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class OccupancyGrid:
    occupied: np.ndarray  # (rows, cols) bool
    resolution_m: float
    origin_xy: tuple[float, float]  # building-frame position of the lower-left corner of cell [0, 0]

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape  # type: ignore[return-value]

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Integer (i, j) of the cell(s) holding building-frame point(s) `xy` (..., 2); may lie outside."""
        xy = np.asarray(xy, dtype=float)
        ox, oy = self.origin_xy
        j = np.floor((xy[..., 0] - ox) / self.resolution_m).astype(np.int64)
        i = np.floor((xy[..., 1] - oy) / self.resolution_m).astype(np.int64)
        return np.stack([i, j], axis=-1)

    def centre_of(self, ij: np.ndarray) -> np.ndarray:
        """Building-frame (x, y) of the centre of cell(s) `ij` (..., 2)."""
        ij = np.asarray(ij, dtype=float)
        ox, oy = self.origin_xy
        return np.stack([ox + (ij[..., 1] + 0.5) * self.resolution_m, oy + (ij[..., 0] + 0.5) * self.resolution_m], -1)

    def inside(self, ij: np.ndarray) -> np.ndarray:
        ij = np.asarray(ij)
        rows, cols = self.shape
        return (ij[..., 0] >= 0) & (ij[..., 0] < rows) & (ij[..., 1] >= 0) & (ij[..., 1] < cols)
