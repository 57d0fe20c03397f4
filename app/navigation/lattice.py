"""Planning in a rectangular base's pose space: A* over heading layers, moving along the heading or turning
on the spot, so a route is one the real footprint can drive, reverse legs and multi-point turns included.

A disc route (`app.navigation.planner`) is right for a robot that can turn anywhere; a 0.93 x 0.70 m base
cannot turn in a 1 m passage, and at a junction of two such passages it must turn in steps, backing and
going on between them. `PoseLattice` is the configuration space of the footprint at `headings` headings:

- heading k is the direction of a short integer cell vector `d_k` (within `HEADING_TOLERANCE_RAD` of
  2 pi k / headings, the shortest such, at most `MAX_MOVE_CELLS` long), so a move along the heading goes
  from cell centre to cell centre exactly;
- `move_free[k]`: the cells from which the footprint (grown by `margin_m`) can translate by `d_k` at heading
  k meeting no occupied cell: the map correlated with the swept rectangle (an FFT per heading);
- `turn_free[k]`: the cells where it can turn on the spot from heading k to k + 1: the rectangles swept
  through that step (`app.navigation.footprint`'s kernels, as `PoseSpace` counts turns).

The search is libtcod's A* (`tcod.path.CustomGraph`, C) on a graph of `2 * headings` layers (two turns'
worth, so a route may turn through the seam at 0 rad either way) by rows by columns: per heading a forward
and a backward edge, active only on that heading's layers (a stride-0 condition array: no memory), and a
turn edge each way between layers. A move costs its length, backing `reverse_factor` times as much, a turn
step `turn_cost_cells` cells of driving, each times the cell's clearance penalty (the disc planner's: so the
route keeps to the middle where there is room). The route comes back as `PosePath`: its vertices (x, y, yaw)
where it starts or stops turning or changes direction, with whether each leg turns, drives or backs.
"""

from __future__ import annotations

import copy
import hashlib
import math
from dataclasses import dataclass

import numpy as np
from scipy import fft
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from app.core.problems import InputError
from app.navigation.costmap import clearance_m
from app.navigation.footprint import TURN_SAMPLES, footprint_meets_cells
from app.navigation.grid import OccupancyGrid

HEADING_TOLERANCE_RAD = math.radians(2.0)
MAX_MOVE_CELLS = 9
MOVE_SAMPLES_PER_CELL = 4  # translated rectangles sampled per cell of a move (the rest is a margin)


def move_vectors(headings: int) -> np.ndarray:
    """Per heading k (headings,), the shortest integer cell step (di, dj) (row = y, column = x) whose
    direction is within `HEADING_TOLERANCE_RAD` of 2 pi k / headings (the nearest one if none is)."""
    span = np.arange(-MAX_MOVE_CELLS, MAX_MOVE_CELLS + 1)
    di, dj = (a.ravel() for a in np.meshgrid(span, span, indexing="ij"))
    keep = (di != 0) | (dj != 0)
    di, dj = di[keep], dj[keep]
    length = np.hypot(di, dj)
    angle = np.arctan2(di, dj)
    out = np.empty((headings, 2), dtype=np.int64)
    for k in range(headings):
        error = np.abs((angle - 2 * math.pi * k / headings + math.pi) % (2 * math.pi) - math.pi)
        ok = (error <= HEADING_TOLERANCE_RAD) & (length <= MAX_MOVE_CELLS)
        best = np.flatnonzero(ok)[np.argmin(length[ok])] if ok.any() else int(np.argmin(error))
        out[k] = di[best], dj[best]
    return out


@dataclass(frozen=True)
class PosePath:
    """A route in pose space: vertices (K, 3) x_m, y_m, yaw_rad, from the start's lattice pose to the goal's;
    leg k goes from vertex k to k + 1 and `kind[k]` says how: 0 a turn on the spot, +1 forward, -1 backing."""

    poses: np.ndarray
    kind: np.ndarray
    nodes: np.ndarray  # (N, 3) heading, row, column of every lattice pose on the way
    vertex_nodes: np.ndarray  # (K,) which of `nodes` each vertex is
    length_m: float  # driven, forward and backing
    reverse_m: float  # of which backing
    turn_rad: float  # turned on the spot, in all


class PoseLattice:
    """The free poses of a `length_m` x `width_m` footprint (grown by `margin_m`) on `grid`, and the searches
    over them; build one per map and footprint, then `plan` each route (`update` marks new obstacles)."""

    def __init__(
        self,
        grid: OccupancyGrid,
        length_m: float,
        width_m: float,
        *,
        margin_m: float = 0.02,
        headings: int = 36,
        reverse_factor: float = 1.5,
        turn_cost_cells: float = 2.0,
        clearance_weight: float = 3.0,
        clearance_falloff_m: float = 0.5,
    ) -> None:
        if headings < 8 or length_m <= 0 or width_m <= 0 or margin_m < 0:
            raise InputError.at("invalid footprint", "length and width > 0, margin >= 0, headings >= 8", "headings")
        self.grid = grid
        self.length_m, self.width_m, self.margin_m = length_m, width_m, margin_m
        self.headings = headings
        self.moves = move_vectors(headings)
        self.yaws = np.arctan2(self.moves[:, 0], self.moves[:, 1])
        self.reverse_factor, self.turn_cost_cells = reverse_factor, turn_cost_cells
        self._kernels = [self._move_kernel(k) for k in range(headings)] + [
            self._turn_kernel(k) for k in range(headings)
        ]
        self.occupied = grid.occupied.copy()
        self.move_free = np.empty((headings, *grid.shape), dtype=bool)
        self.turn_free = np.empty((headings, *grid.shape), dtype=bool)
        hits = self._hits(self.occupied, pad_blocked=True)
        self.move_free[:], self.turn_free[:] = hits[:headings] < 0.5, hits[headings:] < 0.5
        inscribed_m = min(length_m, width_m) / 2
        margin = np.clip(clearance_m(grid) - inscribed_m, 0.0, clearance_falloff_m)
        penalty = ((clearance_falloff_m - margin) / clearance_falloff_m) ** 2
        self.cell_cost = 1.0 + clearance_weight * penalty
        self._edges: csr_matrix | None = None

    # ---- the configuration space ----------------------------------------------------------------------
    def _reach_cells(self, extra_m: float) -> int:
        res = self.grid.resolution_m
        return math.ceil((math.hypot(self.length_m, self.width_m) / 2 + self.margin_m + extra_m) / res) + 1

    def _offsets(self, reach: int) -> tuple[np.ndarray, tuple[int, int]]:
        jj, ii = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1))
        return np.stack([jj.ravel(), ii.ravel()], 1) * self.grid.resolution_m, jj.shape

    def _move_kernel(self, k: int) -> np.ndarray:
        """Cells (2r+1, 2r+1) the grown rectangle at heading k meets translating from the middle cell's centre
        by `d_k` (row = y, column = x)."""
        res = self.grid.resolution_m
        di, dj = self.moves[k]
        length_cells = math.hypot(di, dj)
        samples = max(math.ceil(length_cells * MOVE_SAMPLES_PER_CELL), 1)
        stray_m = length_cells * res / samples / 2  # between samples the rectangle strays this far from them
        reach = self._reach_cells(length_cells * res + stray_m)
        offsets, shape = self._offsets(reach)
        meets = np.zeros(len(offsets), dtype=bool)
        grow_m = 2 * (self.margin_m + stray_m)
        for t in np.linspace(0.0, 1.0, samples + 1):
            centre = np.array([dj, di]) * res * t
            meets |= footprint_meets_cells(
                offsets - centre, float(self.yaws[k]), self.length_m + grow_m, self.width_m + grow_m, res / 2
            )
        return meets.reshape(shape)

    def _turn_kernel(self, k: int) -> np.ndarray:
        """Cells the grown rectangle meets turning on the middle cell from heading k to heading k + 1."""
        res = self.grid.resolution_m
        step = float((self.yaws[(k + 1) % self.headings] - self.yaws[k]) % (2 * math.pi))
        stray_m = math.hypot(self.length_m, self.width_m) / 2 * (step / TURN_SAMPLES) / 2
        reach = self._reach_cells(stray_m)
        offsets, shape = self._offsets(reach)
        meets = np.zeros(len(offsets), dtype=bool)
        grow_m = 2 * (self.margin_m + stray_m)
        for yaw in self.yaws[k] + np.linspace(0.0, step, TURN_SAMPLES + 1):
            meets |= footprint_meets_cells(offsets, float(yaw), self.length_m + grow_m, self.width_m + grow_m, res / 2)
        return meets.reshape(shape)

    def _hits(self, blocked: np.ndarray, *, pad_blocked: bool) -> np.ndarray:
        """Per kernel (2 headings, *blocked.shape), how many blocked cells the kernel placed on each cell meets
        (a correlation, by FFT: the map's transform once); beyond `blocked`'s edge counts as blocked when
        `pad_blocked`, else as free."""
        pad = max(kernel.shape[0] for kernel in self._kernels) // 2
        padded = np.pad(blocked, pad, constant_values=pad_blocked).astype(np.float32)
        shape = [fft.next_fast_len(n + 2 * pad, real=True) for n in padded.shape]
        spectrum = fft.rfft2(padded, shape)
        rows, cols = blocked.shape
        out = np.empty((len(self._kernels), rows, cols), dtype=np.float32)
        for layer, kernel in enumerate(self._kernels):
            r = kernel.shape[0] // 2
            # correlation = convolution with the kernel flipped; the full result is offset by its half size
            full = fft.irfft2(spectrum * fft.rfft2(kernel[::-1, ::-1].astype(np.float32), shape), shape)
            out[layer] = full[pad + r : pad + r + rows, pad + r : pad + r + cols]
        return out

    def update(self, occupied_cells: np.ndarray) -> None:
        """Mark the cells (N, 2) (i, j) occupied, as obstacles the map lacked (lidar returns): the free poses near
        them are recomputed on a window round them."""
        cells = np.asarray(occupied_cells, dtype=np.int64).reshape(-1, 2)
        cells = cells[self.grid.inside(cells)]
        cells = cells[~self.occupied[cells[:, 0], cells[:, 1]]]
        if len(cells) == 0:
            return
        self.occupied[cells[:, 0], cells[:, 1]] = True
        reach = max(kernel.shape[0] for kernel in self._kernels) // 2
        rows, cols = self.grid.shape
        i0, j0 = np.maximum(cells.min(axis=0) - reach, 0)
        i1, j1 = np.minimum(cells.max(axis=0) + reach + 1, (rows, cols))
        new = np.zeros((i1 - i0, j1 - j0), dtype=bool)
        new[cells[:, 0] - i0, cells[:, 1] - j0] = True
        hit = self._hits(new, pad_blocked=False) > 0.5
        self.move_free[:, i0:i1, j0:j1] &= ~hit[: self.headings]
        self.turn_free[:, i0:i1, j0:j1] &= ~hit[self.headings :]
        self._edges = None

    def copy(self) -> PoseLattice:
        """A lattice of its own to `update` (the kernels and, until then, the edges shared)."""
        twin = copy.copy(self)
        twin.occupied, twin.move_free, twin.turn_free = (
            self.occupied.copy(),
            self.move_free.copy(),
            self.turn_free.copy(),
        )
        return twin

    def still_free(self, path: PosePath, from_node: int = 0) -> bool:
        """Whether every step of `path` from its node `from_node` on is still free (after `update`)."""
        h = self.headings
        nodes = path.nodes[from_node:]
        if len(nodes) < 2:
            return True
        a, b = nodes[:-1], nodes[1:]
        k, i, j = a[:, 0], a[:, 1], a[:, 2]
        turn = (b[:, 0] - k) % h  # 1: up a heading, h - 1: down one
        step = b[:, 1:] - a[:, 1:]
        forward = np.all(step == self.moves[k], axis=1)
        free = np.where(
            turn == 1,
            self.turn_free[k, i, j],
            np.where(
                turn == h - 1,
                self.turn_free[(k - 1) % h, i, j],
                np.where(forward, self.move_free[k, i, j], self.move_free[k, b[:, 1], b[:, 2]]),
            ),
        )
        return bool(free.all())

    # ---- search -----------------------------------------------------------------------------------------------
    def nearest_heading(self, yaw_rad: float) -> int:
        return int(np.argmin(np.abs((self.yaws - yaw_rad + math.pi) % (2 * math.pi) - math.pi)))

    def plan(self, start_pose: np.ndarray, goal_pose: np.ndarray, *, limit_m: float = math.inf) -> PosePath | None:
        """The cheapest route from the lattice pose nearest `start_pose` (x, y, yaw) to the one nearest
        `goal_pose`, or None when the free poses hold none. The search goes first as far as routes cost
        `limit_m` metres of driving far from walls (a short search on a large map), then, if none is that
        cheap, everywhere."""
        grid = self.grid
        start = grid.cell_of(np.asarray(start_pose, dtype=float)[:2])
        goal = grid.cell_of(np.asarray(goal_pose, dtype=float)[:2])
        if not (grid.inside(start) and grid.inside(goal)):
            return None
        rows, cols = grid.shape
        roots = self._roots(np.asarray(start_pose, dtype=float))
        if not len(roots):
            return None
        target = (self.nearest_heading(float(goal_pose[2])) * rows + goal[0]) * cols + goal[1]
        limit = limit_m / grid.resolution_m  # costs are in cells driven far from walls
        distance, previous, _ = dijkstra(
            self._graph(), indices=roots, return_predecessors=True, limit=limit, min_only=True
        )
        if not np.isfinite(distance[target]):
            if math.isfinite(limit_m):  # none as cheap: search it all
                return self.plan(start_pose, goal_pose)
            return None
        nodes = [int(target)]
        while previous[nodes[-1]] >= 0:
            nodes.append(int(previous[nodes[-1]]))
        layer, cell = np.divmod(np.array(nodes[::-1]), rows * cols)
        return self._pose_path(np.column_stack([layer, *np.divmod(cell, cols)]))

    def leaves(self, pose: np.ndarray) -> bool:
        """Whether a route can start from `pose` (x, y, yaw): a step leaves its lattice pose or one within a
        cell and a heading of it (see `plan`)."""
        return bool(len(self._roots(np.asarray(pose, dtype=float))))

    def _roots(self, pose: np.ndarray) -> np.ndarray:
        """Raveled nodes to start from: the lattice pose nearest `pose` when a step leaves it; else those within
        a cell and a heading of it that a step leaves (a base that has come closer than the margin to something,
        or stands between cells, starts from the nearest pose it can go on from); none when none is."""
        h, (rows, cols) = self.headings, self.grid.shape
        k = self.nearest_heading(float(pose[2]))
        i, j = self.grid.cell_of(pose[:2])
        candidates = [(k, i, j)] + [
            ((k + dk) % h, i + di, j + dj)
            for dk in (0, -1, 1)
            for di in (0, -1, 1)
            for dj in (0, -1, 1)
            if (dk, di, dj) != (0, 0, 0)
        ]
        leaving = []
        for kk, ii, jj in candidates:
            if not (0 <= ii < rows and 0 <= jj < cols):
                continue
            back_i, back_j = ii - self.moves[kk][0], jj - self.moves[kk][1]
            free = self.move_free[kk, ii, jj] or self.turn_free[kk, ii, jj] or self.turn_free[(kk - 1) % h, ii, jj]
            free = free or (0 <= back_i < rows and 0 <= back_j < cols and self.move_free[kk, back_i, back_j])
            if free:
                leaving.append((kk * rows + ii) * cols + jj)
                if len(leaving) == 1 and (kk, ii, jj) == candidates[0]:
                    break
        return np.array(leaving, dtype=np.int64)

    def _graph(self) -> csr_matrix:
        """The lattice's edges as a sparse matrix over nodes (heading, row, column), raveled: moves forward and
        back along each heading, turns a heading step either way; cached until `update`."""
        if self._edges is not None:
            return self._edges
        h, (rows, cols) = self.headings, self.grid.shape
        cost = self.cell_cost
        sources, targets, weights = [], [], []
        for k, (di, dj) in enumerate(self.moves):
            ii, jj = np.nonzero(self.move_free[k])
            ti, tj = ii + di, jj + dj
            inside = (ti >= 0) & (ti < rows) & (tj >= 0) & (tj < cols)
            ii, jj, ti, tj = ii[inside], jj[inside], ti[inside], tj[inside]
            here, there = (k * rows + ii) * cols + jj, (k * rows + ti) * cols + tj
            length = math.hypot(di, dj)
            sources += [here, there]
            targets += [there, here]
            weights += [length * cost[ti, tj], self.reverse_factor * length * cost[ii, jj]]
            ii, jj = np.nonzero(self.turn_free[k])
            here, turned = (k * rows + ii) * cols + jj, (((k + 1) % h) * rows + ii) * cols + jj
            sources += [here, turned]
            targets += [turned, here]
            weights += [self.turn_cost_cells * cost[ii, jj]] * 2
        n = h * rows * cols
        self._edges = csr_matrix(
            (np.concatenate(weights), (np.concatenate(sources), np.concatenate(targets))), shape=(n, n)
        )
        return self._edges

    def _pose_path(self, nodes: np.ndarray) -> PosePath:
        """The route's vertices where the kind of leg (turn, forward, back) or the heading changes."""
        layer, ij = nodes[:, 0], nodes[:, 1:]
        if len(nodes) == 1:  # the start's lattice pose is the goal's: no leg
            pose = np.array([[*self.grid.centre_of(ij[0]), self.yaws[layer[0]]]])
            return PosePath(pose, np.zeros(0, dtype=np.int64), nodes, np.zeros(1, dtype=np.int64), 0.0, 0.0, 0.0)
        xy = self.grid.centre_of(ij)
        steps = np.diff(ij, axis=0)
        heading = layer[:-1] % self.headings
        turned = np.diff(layer) != 0
        forward = np.all(steps == self.moves[heading], axis=1)
        kind = np.where(turned, 0, np.where(forward, 1, -1))
        # unwrapped yaw along the route: a layer step is the heading step between the two layers' headings
        step_rad = np.diff(np.unwrap(self.yaws[layer % self.headings]))
        yaw = float(self.yaws[layer[0] % self.headings]) + np.concatenate([[0.0], np.cumsum(step_rad)])
        change = np.flatnonzero(np.diff(kind) != 0) + 1
        keep = np.concatenate([[0], change, [len(nodes) - 1]])
        legs = np.linalg.norm(steps, axis=1) * self.grid.resolution_m
        return PosePath(
            poses=np.column_stack([xy[keep], yaw[keep]]),
            kind=kind[keep[:-1]],
            nodes=nodes,
            vertex_nodes=keep,
            length_m=float(legs.sum()),
            reverse_m=float(legs[kind == -1].sum()),
            turn_rad=float(np.abs(step_rad).sum()),
        )


_BUILT: dict[tuple, PoseLattice] = {}
_KEEP_BUILT = 4


def lattice_for(grid: OccupancyGrid, length_m: float, width_m: float, *, margin_m: float) -> PoseLattice:
    """A `PoseLattice` of its own for this map and footprint: the free poses and edges built once per map
    (the last few kept), copied for each caller (a gateway per goal marks its own obstacles)."""
    key = (
        hashlib.sha1(np.packbits(grid.occupied)).hexdigest(),
        grid.shape,
        grid.resolution_m,
        tuple(grid.origin_xy),
        length_m,
        width_m,
        margin_m,
    )
    if key not in _BUILT:
        while len(_BUILT) >= _KEEP_BUILT:
            _BUILT.pop(next(iter(_BUILT)))
        built = PoseLattice(grid, length_m, width_m, margin_m=margin_m)
        built._graph()
        _BUILT[key] = built
    return _BUILT[key].copy()
