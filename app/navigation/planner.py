"""Global planning for a disc robot on a storey's occupancy grid: 8-connected A*, then a drivable polyline.

Cost of a move = its length x (1 + clearance_weight x penalty of the cell entered), where the penalty rises
from 0 at `clearance_falloff_m` beyond the robot's radius to 1 at the inflated obstacle's edge:
`((falloff - (clearance - radius)) / falloff)^2`. The search is libtcod's A* (`tcod.path`, C; integer cell
costs, octile moves 70 / 99, admissible heuristic), run in two levels so a 75 m route on a 5 cm grid stays
well under a tenth of a second: first on a grid `coarse_factor` times coarser (a coarse cell is free if any
of its cells is, costing the cheapest of them, so it never loses a route), then on the fine grid within
`band_m` of that coarse route (falling back to the whole grid if the band holds no route). The cell path is
then shortcut into straight segments that never come closer to obstacles than the cells they replace did
(once beyond the falloff zone any clearance will do), so the robot gets a few long legs, not a staircase.
docs/navigation.md says why libtcod and what the benchmark shows.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import tcod.path
from scipy import ndimage

from app.core.problems import InputError, InputProblem
from app.navigation.costmap import EIGHT_CONNECTED, clearance_m, component_labels, inflate, nearest_free
from app.navigation.grid import OccupancyGrid

DEFAULT_CLEARANCE_WEIGHT = 3.0
DEFAULT_CLEARANCE_FALLOFF_M = 0.5
COST_SCALE = 10  # integer cost of a cell far from obstacles; the penalty is resolved to 1/COST_SCALE
CARDINAL, DIAGONAL = 70, 99  # integer step lengths, ratio 1.4143 (sqrt 2 = 1.4142)
SAMPLES_PER_CELL = 4  # segment checks sample this many points per cell length


class NoPathError(InputError):
    """No route between the start and the goal; `reason` is one of start_in_collision, goal_in_collision,
    goal_unreachable, outside_map, and `loc` names the offending input (`start_xy` or `goal_xy`)."""

    def __init__(self, reason: str, msg: str, field: str) -> None:
        super().__init__("no path", [InputProblem(msg, (field,))])
        self.reason = reason


@dataclass(frozen=True)
class Path:
    """A drivable route: its vertices in the building frame (K, 2), from the start to the goal."""

    points_xy: np.ndarray
    length_m: float
    min_clearance_m: float  # smallest distance from the route to an obstacle of the (uninflated) map


class PlanningMap:
    """A grid prepared for planning one robot: clearance, inflation, connectivity and cell costs, built once.

    Build one per map and robot and call `plan` for each route; `plan_path` does both for one route.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        *,
        robot_radius_m: float,
        clearance_weight: float = DEFAULT_CLEARANCE_WEIGHT,
        clearance_falloff_m: float = DEFAULT_CLEARANCE_FALLOFF_M,
        coarse_factor: int = 4,
        band_m: float = 0.6,
    ) -> None:
        if robot_radius_m < 0:
            raise InputError.at("invalid robot radius", "must be >= 0", "robot_radius_m")
        if clearance_weight < 0 or clearance_falloff_m <= 0:
            raise InputError.at("invalid clearance cost", "weight >= 0 and falloff > 0", "clearance_weight")
        if coarse_factor < 1:
            raise InputError.at("invalid coarse factor", "must be >= 1", "coarse_factor")
        self.grid = grid
        self.robot_radius_m = robot_radius_m
        self.clearance_falloff_m = clearance_falloff_m
        self.coarse_factor = coarse_factor
        self.band_cells = max(int(np.ceil(band_m / (grid.resolution_m * coarse_factor))), 1)
        self.clearance_m = clearance_m(grid)  # twice (inflate computes it too): 30 ms once per map
        self.inflated = inflate(grid, robot_radius_m)
        self.labels = component_labels(self.inflated)
        margin = np.clip(self.clearance_m - robot_radius_m, 0.0, clearance_falloff_m)
        penalty = ((clearance_falloff_m - margin) / clearance_falloff_m) ** 2
        cost = np.rint(COST_SCALE * (1.0 + clearance_weight * penalty))
        self.cell_cost = np.where(self.inflated.occupied, 0, cost).astype(np.int32)
        self.coarse_cost = _coarsened(self.cell_cost, coarse_factor) if coarse_factor > 1 else None

    def plan(self, start_xy: np.ndarray, goal_xy: np.ndarray, *, start_tolerance_m: float = 0.0) -> Path:
        """The route from `start_xy` to `goal_xy` (building frame, m); raises `NoPathError` with the reason.

        A start in collision is refused unless a free cell lies within `start_tolerance_m`: a robot that
        has come closer to an obstacle than the inflation (backing off, or the obstacle new) then leaves
        it straight for that cell, the route's first leg.
        """
        start_xy = np.asarray(start_xy, dtype=float)[:2]
        goal_xy = np.asarray(goal_xy, dtype=float)[:2]
        goal = self._free_cell(goal_xy, "goal")
        try:
            start = self._free_cell(start_xy, "start")
            way_out: list[np.ndarray] = []
        except NoPathError as refusal:
            near = nearest_free(self.inflated, start_xy, start_tolerance_m) if start_tolerance_m > 0 else None
            if refusal.reason != "start_in_collision" or near is None:
                raise
            start, way_out = self._free_cell(near, "start"), [start_xy]
        if self.labels[start] != self.labels[goal]:
            raise NoPathError("goal_unreachable", "no collision-free route joins the start to the goal", "goal_xy")
        cells = self._cells_between(start, goal)
        points = self.grid.centre_of(cells)
        points[-1] = goal_xy
        if not way_out:
            points[0] = start_xy
        vertices = np.concatenate(
            [np.reshape(way_out, (-1, 2)), self._shortcut(points, self.clearance_m[cells[:, 0], cells[:, 1]])]
        )
        samples = _sampled(vertices, self.grid.resolution_m / SAMPLES_PER_CELL)
        ij = self.grid.cell_of(samples)
        return Path(
            points_xy=vertices,
            length_m=float(np.linalg.norm(np.diff(vertices, axis=0), axis=1).sum()),
            min_clearance_m=float(self.clearance_m[ij[:, 0], ij[:, 1]].min()),
        )

    def _free_cell(self, xy: np.ndarray, what: str) -> tuple[int, int]:
        ij = self.grid.cell_of(xy)
        if not self.grid.inside(ij):
            raise NoPathError("outside_map", f"the {what} lies outside the map", f"{what}_xy")
        if self.inflated.occupied[ij[0], ij[1]]:
            raise NoPathError(
                f"{what}_in_collision",
                f"the {what} is closer than the robot's radius to an obstacle",
                f"{what}_xy",
            )
        return int(ij[0]), int(ij[1])

    def _cells_between(self, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
        """Cells (N, 2) of the cheapest 8-connected route, searched within the band of the coarse route."""
        if self.coarse_cost is not None:
            f = self.coarse_factor
            coarse = _astar(self.coarse_cost, (start[0] // f, start[1] // f), (goal[0] // f, goal[1] // f))
            if coarse is not None:
                band = np.zeros(self.coarse_cost.shape, dtype=bool)
                band[coarse[:, 0], coarse[:, 1]] = True
                band = ndimage.binary_dilation(band, EIGHT_CONNECTED, iterations=self.band_cells)
                ci, cj = np.nonzero(band)
                i0, i1, j0, j1 = ci.min() * f, (ci.max() + 1) * f, cj.min() * f, (cj.max() + 1) * f
                fine_band = band[i0 // f : i1 // f, j0 // f : j1 // f].repeat(f, axis=0).repeat(f, axis=1)
                window = self.cell_cost[i0:i1, j0:j1]  # the band's bounding box: libtcod's arrays are that big
                cost = np.where(fine_band[: window.shape[0], : window.shape[1]], window, 0)
                cells = _astar(cost, (start[0] - i0, start[1] - j0), (goal[0] - i0, goal[1] - j0))
                if cells is not None:
                    return cells + np.array([i0, j0])
        cells = _astar(self.cell_cost, start, goal)
        assert cells is not None, "start and goal share a component, so a route exists"
        return cells

    def _shortcut(self, points: np.ndarray, clearance: np.ndarray) -> np.ndarray:
        """Vertices of straight legs replacing the cell path, each keeping the clearance of the cells it skips.

        A leg from vertex a to vertex b is taken when every point sampled along it is free and at least
        min(clearance of the cells from a to b, radius + falloff) from obstacles; from each vertex the longest
        such leg to a later turning point is taken (found by bisection over the turning points).
        """
        steps = np.diff(points, axis=0)
        turns = np.flatnonzero(np.any(np.abs(np.diff(np.sign(np.round(steps, 9)), axis=0)) > 0, axis=1)) + 1
        corners = np.unique(np.concatenate([[0], turns, [len(points) - 1]]))
        comfortable_m = self.robot_radius_m + self.clearance_falloff_m

        def clear(a: int, b: int) -> bool:
            need_m = min(clearance[corners[a] : corners[b] + 1].min(), comfortable_m)
            return self._leg_clear(points[corners[a]], points[corners[b]], need_m)

        kept = [0]
        while kept[-1] < len(corners) - 1:
            a = kept[-1]
            lo, hi = a + 1, len(corners) - 1  # the leg to lo is always clear (a straight run of path cells)
            while lo < hi:
                mid = (lo + hi + 1) // 2
                lo, hi = (mid, hi) if clear(a, mid) else (lo, mid - 1)
            kept.append(lo)
        return points[corners[kept]]

    def _leg_clear(self, a_xy: np.ndarray, b_xy: np.ndarray, need_m: float) -> bool:
        samples = _sampled(np.stack([a_xy, b_xy]), self.grid.resolution_m / SAMPLES_PER_CELL)
        ij = self.grid.cell_of(samples)
        if not self.grid.inside(ij).all():
            return False
        at = self.clearance_m[ij[:, 0], ij[:, 1]]
        return bool(np.all(at >= need_m) and not self.inflated.occupied[ij[:, 0], ij[:, 1]].any())


def plan_path(
    grid: OccupancyGrid,
    start_xy: np.ndarray,
    goal_xy: np.ndarray,
    *,
    robot_radius_m: float,
    clearance_weight: float = DEFAULT_CLEARANCE_WEIGHT,
    clearance_falloff_m: float = DEFAULT_CLEARANCE_FALLOFF_M,
    coarse_factor: int = 4,
) -> Path:
    """One route on `grid` (uninflated) for a disc robot of `robot_radius_m`; see `PlanningMap`."""
    planning_map = PlanningMap(
        grid,
        robot_radius_m=robot_radius_m,
        clearance_weight=clearance_weight,
        clearance_falloff_m=clearance_falloff_m,
        coarse_factor=coarse_factor,
    )
    return planning_map.plan(start_xy, goal_xy)


def _astar(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray | None:
    """Cells (N, 2) of libtcod's A* route over integer `cost` (0 = blocked), or None when there is none."""
    graph = tcod.path.SimpleGraph(cost=cost, cardinal=CARDINAL, diagonal=DIAGONAL, greed=COST_SCALE)
    pathfinder = tcod.path.Pathfinder(graph)
    pathfinder.add_root(start)
    cells = pathfinder.path_to(goal)
    return cells if tuple(cells[0]) == start else None


def _coarsened(cost: np.ndarray, factor: int) -> np.ndarray:
    """Cost grid `factor` times coarser: a block costs its cheapest free cell, and is blocked only if all are."""
    rows, cols = cost.shape
    big = np.iinfo(np.int32).max
    padded = np.full((-(-rows // factor) * factor, -(-cols // factor) * factor), big, dtype=np.int32)
    padded[:rows, :cols] = np.where(cost > 0, cost, big)
    blocks = padded.reshape(padded.shape[0] // factor, factor, padded.shape[1] // factor, factor).min(axis=(1, 3))
    return np.where(blocks == big, 0, blocks).astype(np.int32)


def _sampled(vertices: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points along the polyline `vertices` (K, 2) no farther apart than `spacing_m`, both ends included."""
    out = [vertices[:1]]
    for a, b in itertools.pairwise(vertices):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing_m)), 1)
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)
