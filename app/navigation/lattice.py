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
from app.navigation.local import wrap_rad

HEADING_TOLERANCE_RAD = math.radians(2.0)
MAX_MOVE_CELLS = 9
MOVE_SAMPLES_PER_CELL = 4  # translated rectangles sampled per cell of a move (the rest is a margin)
MAX_SHORTCUT_LEGS = 60  # legs of the lattice's route one straight leg of `PoseLattice.smooth` may replace
MAX_TURN_LEG_RAD = 0.75 * math.pi  # longer turns on the spot are split (each is turned the shorter way)
TURN_SAMPLE_RAD = 0.02  # between sampled yaws of a turn the rectangle's corners stray 6 mm at most
ANGLE_EPS_RAD = 1e-3  # turns smaller than this are left out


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
    lattice_leg: np.ndarray | None = None  # (K - 1,) bool: the leg is the lattice's own (None: all are)


class _Legs:
    """A route being put together leg by leg (`PoseLattice.smooth`): vertices, kinds, which legs are the
    lattice's own, and each vertex's lattice node (index into the route's nodes; -1 for a new vertex)."""

    def __init__(self, start: np.ndarray, source: int) -> None:
        self.poses, self.sources = [np.asarray(start, dtype=float)], [source]
        self.kinds: list[int] = []
        self.lattice: list[bool] = []

    def add(self, end: np.ndarray, kind: int, *, lattice: bool = False, source: int = -1) -> None:
        """A leg to `end`; a turn smaller than `ANGLE_EPS_RAD` is left out (its end's node kept)."""
        if kind == 0 and abs(float(end[2] - self.poses[-1][2])) <= ANGLE_EPS_RAD:
            self.sources[-1] = source if source >= 0 else self.sources[-1]
            return
        self.poses.append(np.asarray(end, dtype=float))
        self.kinds.append(int(kind))
        self.lattice.append(lattice)
        self.sources.append(source)

    def pop(self) -> None:
        """Drop the last leg."""
        self.poses.pop()
        self.sources.pop()
        self.kinds.pop()
        self.lattice.pop()

    def split_turns(self) -> _Legs:
        """The same legs, each turn over `MAX_TURN_LEG_RAD` split into equal turns."""
        out = _Legs(self.poses[0], self.sources[0])
        for leg, kind in enumerate(self.kinds):
            a, b = self.poses[leg], self.poses[leg + 1]
            pieces = math.ceil(abs(b[2] - a[2]) / MAX_TURN_LEG_RAD) if kind == 0 else 1
            for t in np.linspace(0.0, 1.0, pieces + 1)[1:-1]:
                out.add(np.array([*a[:2], a[2] + t * (b[2] - a[2])]), 0)
            out.add(b, kind, lattice=self.lattice[leg] and pieces == 1, source=self.sources[leg + 1])
        return out

    def path(self, nodes: np.ndarray) -> PosePath:
        poses, kinds = np.array(self.poses), np.array(self.kinds, dtype=np.int64)
        lengths = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
        return PosePath(
            poses=poses,
            kind=kinds,
            nodes=nodes,
            vertex_nodes=np.array(self.sources, dtype=np.int64),
            length_m=float(lengths.sum()),
            reverse_m=float(lengths[kinds == -1].sum()),
            turn_rad=float(np.abs(np.diff(poses[:, 2]))[kinds == 0].sum()),
            lattice_leg=np.array(self.lattice, dtype=bool),
        )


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

    def still_free(self, path: PosePath, from_leg: int = 0) -> bool:
        """Whether every leg of `path` from leg `from_leg` on is still free (after `update`): a leg the lattice
        planned, step by step on its free poses; a leg `smooth` made, by its swept rectangles."""
        for leg in range(from_leg, len(path.kind)):
            a, b = int(path.vertex_nodes[leg]), int(path.vertex_nodes[leg + 1])
            free = (
                self._steps_free(path.nodes[a : b + 1])
                if path.lattice_leg is None or path.lattice_leg[leg]
                else self._leg_free(path.poses[leg], path.poses[leg + 1], int(path.kind[leg]))
            )
            if not free:
                return False
        return True

    def _steps_free(self, nodes: np.ndarray) -> bool:
        """Whether every lattice step between consecutive `nodes` (N, 3) is free."""
        h = self.headings
        if len(nodes) < 2:
            return True
        a, b = nodes[:-1], nodes[1:]
        k, i, j = a[:, 0], a[:, 1], a[:, 2]
        turn = (b[:, 0] - k) % h  # 1: up a heading, h - 1: down one
        step = b[:, 1:] - a[:, 1:]
        forward = np.all(step == self.moves[k % h], axis=1)
        free = np.where(
            turn == 1,
            self.turn_free[k % h, i, j],
            np.where(
                turn == h - 1,
                self.turn_free[(k - 1) % h, i, j],
                np.where(forward, self.move_free[k % h, i, j], self.move_free[k % h, b[:, 1], b[:, 2]]),
            ),
        )
        return bool(free.all())

    # ---- smoothing ---------------------------------------------------------------------------------------------
    def smooth(self, path: PosePath, start_pose: np.ndarray | None = None) -> PosePath:
        """The route with stretches of it (no change between forward and backing) replaced by one straight leg
        where the footprint's sweep along it, and the turns on the spot onto it and back to the route's heading
        at its end, are free (grown by the margin): fewer legs, fewer stops. From each vertex the farthest such
        stretch is taken, when it has more legs than the new ones; then turns on the spot that follow one
        another are joined where the joined turn is free, and turns over `MAX_TURN_LEG_RAD` split (the tracker
        turns each leg the shorter way). With `start_pose` (x, y, yaw: where the base is, up to a cell and a
        heading off the route's first pose), the first straight leg starts there if it can, so the base turns
        where it stands, not where the lattice's pose is."""
        poses, kinds, sources = path.poses, path.kind, path.vertex_nodes
        legs = _Legs(poses[0], int(sources[0]))
        i = 0
        if start_pose is not None and len(kinds):
            here = np.asarray(start_pose, dtype=float)
            here = np.array([*here[:2], poses[0, 2] + float(wrap_rad(here[2] - poses[0, 2]))])
            ahead, steps = np.vstack([here, poses]), np.concatenate([[0], kinds])
            # any straight leg from where the base is beats an unchecked step to the lattice's pose; a base
            # closer to a wall than the margin (backed off, or stopped by the guard) leaves at no margin
            shortcut = self._shortcut(ahead, steps, 0, fewer=False) or self._shortcut(
                ahead, steps, 0, fewer=False, margin_m=0.0
            )
            if shortcut is not None:
                j, yaw, direction = shortcut
                legs = _Legs(here, -1)
                self._add_shortcut(legs, here, poses[j - 1], int(sources[j - 1]), yaw, direction)
                i = j - 1
        while i < len(kinds):
            shortcut = self._shortcut(poses, kinds, i)
            if shortcut is None:
                legs.add(poses[i + 1], int(kinds[i]), lattice=True, source=int(sources[i + 1]))
                i += 1
                continue
            j, yaw, direction = shortcut
            self._add_shortcut(legs, poses[i], poses[j], int(sources[j]), yaw, direction)
            i = j
        joined = _Legs(legs.poses[0], legs.sources[0])
        for leg, kind in enumerate(legs.kinds):
            end = legs.poses[leg + 1]
            if kind == 0 and joined.kinds and joined.kinds[-1] == 0:
                start = joined.poses[-2]
                turned = np.array([*end[:2], start[2] + float(wrap_rad(end[2] - start[2]))])
                if self._leg_free(start, turned, 0):
                    joined.pop()
                    joined.add(turned, 0, source=legs.sources[leg + 1])
                    continue
            joined.add(end, kind, lattice=legs.lattice[leg], source=legs.sources[leg + 1])
        return joined.split_turns().path(path.nodes)

    @staticmethod
    def _add_shortcut(legs: _Legs, a: np.ndarray, b: np.ndarray, source: int, yaw: float, direction: int) -> None:
        """Turn at `a` to `yaw`, straight to `b`'s position, turn to `b`'s heading (node `source`)."""
        legs.add(np.array([*a[:2], yaw]), 0)
        legs.add(np.array([*b[:2], yaw]), direction)
        legs.add(np.array([*b[:2], yaw + float(wrap_rad(b[2] - yaw))]), 0, source=source)

    def _shortcut(
        self, poses: np.ndarray, kinds: np.ndarray, i: int, *, fewer: bool = True, margin_m: float | None = None
    ) -> tuple[int, float, int] | None:
        """The farthest vertex j (with `fewer`: more legs from vertex i than the new ones) that one straight leg
        from vertex i reaches, turns included, free (grown by `margin_m`, default the lattice's); with that
        leg's yaw and direction (+1 forward, -1 backing)."""
        for j in range(min(len(kinds), i + MAX_SHORTCUT_LEGS), i + 1, -1):
            moving = kinds[i:j][kinds[i:j] != 0]
            if len(moving) == 0 or np.any(moving != moving[0]):
                continue
            offset = poses[j, :2] - poses[i, :2]
            if float(np.linalg.norm(offset)) < 1e-6:
                continue
            direction = int(moving[0])
            yaw_raw = math.atan2(offset[1], offset[0]) + (0.0 if direction > 0 else math.pi)
            yaw = float(poses[i, 2] + wrap_rad(yaw_raw - poses[i, 2]))
            turn_in, turn_out = abs(yaw - poses[i, 2]), abs(float(wrap_rad(poses[j, 2] - yaw)))
            if fewer and 1 + (turn_in > ANGLE_EPS_RAD) + (turn_out > ANGLE_EPS_RAD) >= j - i:
                continue
            along, end = (
                np.array([*poses[j, :2], yaw]),
                np.array([*poses[j, :2], yaw + float(wrap_rad(poses[j, 2] - yaw))]),
            )
            if (
                self._leg_free(np.array([*poses[i, :2], yaw]), along, direction, margin_m)
                and self._leg_free(poses[i], np.array([*poses[i, :2], yaw]), 0, margin_m)
                and self._leg_free(along, end, 0, margin_m)
            ):
                return j, yaw, direction
        return None

    def _leg_free(self, a: np.ndarray, b: np.ndarray, kind: int, margin_m: float | None = None) -> bool:
        """Whether the footprint grown by `margin_m` (default: the lattice's) sweeps no occupied cell (nor off
        the map) from pose `a` to pose `b`: along the line between them (kind +-1, at its direction: the sweep
        is one long rectangle) or turning on the spot at `a` from a's yaw to b's (the shorter way; sampled, each
        sample grown by how far the rectangle strays between samples)."""
        grow_m = 2 * (self.margin_m if margin_m is None else margin_m)
        if kind != 0:
            offset = b[:2] - a[:2]
            length_m = float(np.linalg.norm(offset))
            yaw = math.atan2(offset[1], offset[0]) if length_m > 1e-9 else float(a[2])
            centre = (a[:2] + b[:2]) / 2
            return self._rectangles_free(
                centre[None], np.array([yaw]), self.length_m + length_m + grow_m, self.width_m + grow_m
            )
        turn = float(wrap_rad(b[2] - a[2]))
        samples = max(math.ceil(abs(turn) / TURN_SAMPLE_RAD), 1)
        stray_m = math.hypot(self.length_m, self.width_m) / 2 * abs(turn) / samples / 2
        yaws = a[2] + np.linspace(0.0, turn, samples + 1)
        grow_m += 2 * stray_m
        centres = np.repeat(a[None, :2], len(yaws), axis=0)
        return self._rectangles_free(centres, yaws, self.length_m + grow_m, self.width_m + grow_m)

    def _rectangles_free(
        self, centres_xy: np.ndarray, yaws: list | np.ndarray, length_m: float, width_m: float
    ) -> bool:
        """Whether rectangles `length_m` x `width_m` at `centres_xy` (S, 2) turned to `yaws` (S,) meet no occupied
        cell and stay on the map."""
        grid, res = self.grid, self.grid.resolution_m
        reach_m = math.hypot(length_m, width_m) / 2 + res
        lo = grid.cell_of(centres_xy.min(axis=0) - reach_m)
        hi = grid.cell_of(centres_xy.max(axis=0) + reach_m)
        rows, cols = grid.shape
        inside = lo[0] >= 0 and lo[1] >= 0 and hi[0] < rows and hi[1] < cols
        lo, hi = np.maximum(lo, 0), np.minimum(hi, (rows - 1, cols - 1))
        window = np.zeros((hi[0] - lo[0] + 1, hi[1] - lo[1] + 1), dtype=bool)
        window[:] = self.occupied[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1]
        if not inside:  # off the map is blocked: the window's edge cells where it was clipped
            window[0, :] |= lo[0] == 0
            window[-1, :] |= hi[0] == rows - 1
            window[:, 0] |= lo[1] == 0
            window[:, -1] |= hi[1] == cols - 1
        cells = np.argwhere(window) + lo
        if not len(cells):
            return True
        centres = grid.centre_of(cells)
        return not any(
            footprint_meets_cells(centres - centre, float(yaw), length_m, width_m, res / 2).any()
            for centre, yaw in zip(centres_xy, yaws, strict=True)
        )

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
