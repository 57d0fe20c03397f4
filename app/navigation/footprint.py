"""Where a rectangular robot fits on an occupancy grid: its poses (x, y, heading) free of the map, and which of
them it can reach from another.

A disc robot inflated by its inscribed radius passes a door a rectangle cannot pass at an angle, and a goal
point a circle fits may leave the rectangle's corners in the wall at the goal's heading. This answers both
for the real footprint, as the reachability that a goal is measured against:

- `footprint_meets_cells` is exact for a rectangle (grown by a margin) against square cells, by the
  separating axes of the two (the rectangle's two and the grid's two);
- `PoseSpace` is the grid's configuration space at `headings` headings evenly round the circle: for each
  heading the cells where the footprint's centre may stand (the map's occupied cells dilated by the turned
  rectangle, an FFT convolution per heading), and between each heading and the next the cells where the
  base can turn from one to the other on the spot (the union of the rectangles turned through that step).
  A differential drive turns in place and drives along its heading, so it can follow any path through these
  free poses (it is small-time locally controllable): two poses are mutually reachable when they are
  connected through them, moving a cell at a time (8-connected) at a heading or turning a step on a cell.
  Cells off the map are obstacles.
- that holds with room to spare all round; where the free poses at a heading are a strip across it (the
  base turned across a passage it cannot turn in), 8-connected cells let the footprint slide sideways
  along the passage, which a differential drive can do only by endless small back-and-forth turns. With
  `max_step_off_heading_deg` a step within a heading layer goes only to a neighbouring cell whose direction
  lies within that angle of the heading's line (forward or back): the moves a differential drive makes,
  with the grid's staircase (at 30 degrees or more every heading has such a neighbour).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage, signal
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from app.core.problems import InputError
from app.navigation.grid import OccupancyGrid

TURN_SAMPLES = 4  # rectangles sampled per heading step for the turn's swept area (the rest is a margin)


def footprint_meets_cells(
    offsets_xy: np.ndarray, yaw_rad: float, length_m: float, width_m: float, half_cell_m: float
) -> np.ndarray:
    """Whether the rectangle `length_m` x `width_m` centred at the origin, its length along `yaw_rad`, meets each
    axis-aligned square cell of half side `half_cell_m` centred at `offsets_xy` (N, 2): bool (N,)."""
    c, s = abs(math.cos(yaw_rad)), abs(math.sin(yaw_rad))
    a, b = length_m / 2, width_m / 2
    d = np.asarray(offsets_xy, dtype=float).reshape(-1, 2)
    along = d[:, 0] * math.cos(yaw_rad) + d[:, 1] * math.sin(yaw_rad)
    across = -d[:, 0] * math.sin(yaw_rad) + d[:, 1] * math.cos(yaw_rad)
    return (
        (np.abs(d[:, 0]) <= a * c + b * s + half_cell_m)
        & (np.abs(d[:, 1]) <= a * s + b * c + half_cell_m)
        & (np.abs(along) <= a + half_cell_m * (c + s))
        & (np.abs(across) <= b + half_cell_m * (c + s))
    )


def _reach_cells(length_m: float, width_m: float, margin_m: float, resolution_m: float) -> int:
    """Cells from the centre's cell that the grown footprint can meet, at any heading."""
    return math.ceil((math.hypot(length_m, width_m) / 2 + margin_m) / resolution_m) + 1


def footprint_kernel(
    length_m: float, width_m: float, resolution_m: float, yaws_rad: np.ndarray, margin_m: float
) -> np.ndarray:
    """Cells (2k+1, 2k+1), centred, that the footprint grown by `margin_m` meets at any of `yaws_rad` when its
    centre is on the middle cell's centre; row = y, column = x."""
    reach = _reach_cells(length_m, width_m, margin_m, resolution_m)
    jj, ii = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1))
    offsets = np.stack([jj.ravel(), ii.ravel()], 1) * resolution_m
    meets = np.zeros(len(offsets), dtype=bool)
    grown_l, grown_w = length_m + 2 * margin_m, width_m + 2 * margin_m
    for yaw in np.atleast_1d(yaws_rad):
        meets |= footprint_meets_cells(offsets, float(yaw), grown_l, grown_w, resolution_m / 2)
    return meets.reshape(jj.shape)


class PoseSpace:
    """The poses of a `length_m` x `width_m` footprint (grown by `margin_m` all round) free of `grid`, at
    `headings` headings `2 pi k / headings`, and their connected components.

    `free[2k]` are the cells free at heading k, `free[2k + 1]` those where the base can turn from heading k to
    k + 1 on the spot; `labels` (same shape) numbers the connected components, 0 where not free. Within a
    heading, a step goes to any of the 8 neighbouring cells, or, with `max_step_off_heading_deg`, only to those
    whose direction is within that angle of the heading's line (see the module).
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        length_m: float,
        width_m: float,
        *,
        margin_m: float = 0.0,
        headings: int = 36,
        max_step_off_heading_deg: float | None = None,
    ) -> None:
        if headings < 4 or length_m <= 0 or width_m <= 0 or margin_m < 0:
            raise InputError.at("invalid footprint", "length and width > 0, margin >= 0, headings >= 4", "headings")
        if max_step_off_heading_deg is not None and not 30.0 <= max_step_off_heading_deg <= 90.0:
            raise InputError.at("invalid step", "between 30 and 90 degrees", "max_step_off_heading_deg")
        self.max_step_off_heading_deg = max_step_off_heading_deg
        self.grid = grid
        self.length_m, self.width_m, self.margin_m = length_m, width_m, margin_m
        self.headings = headings
        step = 2 * math.pi / headings
        # between turn samples the rectangle's points stray at most R * (half a sample step) from the samples
        stray_m = math.hypot(length_m, width_m) / 2 * (step / TURN_SAMPLES) / 2
        kernels = []
        for k in range(headings):
            yaw = k * step
            kernels.append(footprint_kernel(length_m, width_m, grid.resolution_m, np.array([yaw]), margin_m))
            turning = yaw + np.linspace(0.0, step, TURN_SAMPLES + 1)
            kernels.append(footprint_kernel(length_m, width_m, grid.resolution_m, turning, margin_m + stray_m))
        pad = max(kernel.shape[0] for kernel in kernels) // 2
        blocked = np.pad(grid.occupied, pad, constant_values=True).astype(np.float32)
        self.free = np.empty((2 * headings, *grid.shape), dtype=bool)
        for layer, kernel in enumerate(kernels):
            # the kernel is symmetric (a rectangle turned by pi is itself), so convolution is correlation
            hits = signal.fftconvolve(blocked, kernel.astype(np.float32), mode="same")[pad:-pad, pad:-pad]
            self.free[layer] = hits < 0.5
        self.labels = self._components() if max_step_off_heading_deg is None else self._drivable_components()

    def _drivable_components(self) -> np.ndarray:
        """Component labels with steps within a layer only to neighbours along the heading's line (within
        `max_step_off_heading_deg`), and a turn step from a layer to the next on the same cell, round the circle:
        the connected components of that graph over the free poses (SciPy, compiled)."""
        layers, (rows, cols) = 2 * self.headings, self.grid.shape
        index = np.arange(layers * rows * cols).reshape(layers, rows, cols)
        limit_rad = math.radians(float(self.max_step_off_heading_deg))
        sources, targets = [], []
        for layer in range(layers):
            here = self.free[layer]
            for di, dj in ((0, 1), (1, 1), (1, 0), (1, -1)):  # each undirected neighbour step once
                off_line = abs(
                    (math.atan2(di, dj) - math.pi * layer / self.headings + math.pi / 2) % math.pi - math.pi / 2
                )
                if layer % 2 or off_line > limit_rad + 1e-9:
                    continue
                a = here[: rows - di, max(0, -dj) : cols - max(0, dj)]
                b = here[di:, max(0, dj) : cols - max(0, -dj) or None]
                ii, jj = np.nonzero(a & b)
                jj = jj + max(0, -dj)
                sources.append(index[layer, ii, jj])
                targets.append(index[layer, ii + di, jj + dj])
            above = (layer + 1) % layers  # heading k's turn layer joins heading k and heading k + 1
            ii, jj = np.nonzero(here & self.free[above])
            sources.append(index[layer, ii, jj])
            targets.append(index[above, ii, jj])
        source, target = np.concatenate(sources), np.concatenate(targets)
        n = layers * rows * cols
        graph = coo_matrix((np.ones(len(source), dtype=np.int8), (source, target)), shape=(n, n))
        _, labels = connected_components(graph, directed=False)
        labels = (labels + 1).reshape(layers, rows, cols)
        return np.where(self.free, labels, 0)

    def _components(self) -> np.ndarray:
        """Component labels: 8-connected within a layer, a layer to the next on the same cell, round the circle."""
        structure = np.zeros((3, 3, 3), dtype=bool)
        structure[1] = True
        structure[0, 1, 1] = structure[2, 1, 1] = True
        labels, count = ndimage.label(self.free, structure=structure)
        last, first = labels[-1], labels[0]  # the turn from the last heading to heading 0
        joined = (last > 0) & (first > 0)
        pairs = np.unique(np.stack([last[joined], first[joined]], 1), axis=0)
        if len(pairs) == 0:
            return labels
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(count + 1, count + 1))
        _, merged = connected_components(graph, directed=False)
        merged[0] = -1
        return np.where(labels > 0, merged[labels] + 1, 0)

    def pose_free(self, pose_xyyaw: np.ndarray) -> bool:
        """Whether the footprint (grown by the margin) at exactly this pose meets no occupied cell (nor the
        map's edge)."""
        return self._turn_free(pose_xyyaw, np.asarray(pose_xyyaw, dtype=float)[2:3], 0.0)

    def label_at(self, pose_xyyaw: np.ndarray) -> int:
        """The component of the pose: that of its cell at the nearest of the headings, when the base can turn
        from there to the pose's own heading on the spot; 0 when it cannot, or the pose is off the map."""
        x, y, yaw = map(float, pose_xyyaw[:3])
        step = 2 * math.pi / self.headings
        k = round(yaw / step)
        turn = np.linspace(k * step, yaw, TURN_SAMPLES + 1)
        stray_m = math.hypot(self.length_m, self.width_m) / 2 * abs(yaw - k * step) / TURN_SAMPLES / 2
        ij = self.grid.cell_of(np.array([x, y]))
        if not self.grid.inside(ij) or not self._turn_free(pose_xyyaw, turn, stray_m):
            return 0
        return int(self.labels[2 * (k % self.headings), ij[0], ij[1]])

    def reachable(self, start_pose: np.ndarray, goal_pose: np.ndarray) -> bool:
        """Whether the base can drive from `start_pose` to `goal_pose` (x, y, yaw) without its grown footprint
        meeting the map: both poses free, and connected through the free poses."""
        start = self.label_at(start_pose)
        return start > 0 and start == self.label_at(goal_pose)

    def _turn_free(self, pose_xyyaw: np.ndarray, yaws_rad: np.ndarray, stray_m: float) -> bool:
        """Whether the footprint grown by the margin and `stray_m`, at the pose's position and each of
        `yaws_rad`, meets no occupied cell (nor the map's edge)."""
        x, y = map(float, pose_xyyaw[:2])
        grid = self.grid
        reach = _reach_cells(self.length_m, self.width_m, self.margin_m + stray_m, grid.resolution_m)
        ci, cj = grid.cell_of(np.array([x, y]))
        ii, jj = np.mgrid[ci - reach : ci + reach + 1, cj - reach : cj + reach + 1]
        ij = np.stack([ii.ravel(), jj.ravel()], 1)
        inside = grid.inside(ij)
        blocked = ~inside
        blocked[inside] = grid.occupied[ij[inside, 0], ij[inside, 1]]
        offsets = grid.centre_of(ij[blocked]) - np.array([x, y])
        grow_m = 2 * (self.margin_m + stray_m)
        return not any(
            footprint_meets_cells(
                offsets, float(yaw), self.length_m + grow_m, self.width_m + grow_m, grid.resolution_m / 2
            ).any()
            for yaw in yaws_rad
        )
