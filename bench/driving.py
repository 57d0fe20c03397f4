"""Benchmark: the simulated Scout 2.0 driven to random reachable goals on real storeys, past random pallets.

For each storey (the sample flat, millimetres in the file; the duplex's Level 1, feet) ``--goals`` drives
from the storey's BIM map, seeded: a start indoors where the Scout can turn in place and a goal pose indoors
at least 2 m away, at a random heading, that its rectangle (0.93 x 0.70 m, grown by 2.5 cm) can reach through
the world's free poses with the pallet in place, driving along its heading, and one pallet (1.2 x 0.8 m) the
map lacks, dropped on the planned route between them. A drive succeeds when the gateway reports it reached and
the truth agrees (within 5 cm and 2 degrees). The map (and the simulated world) is closed outside the
building's outer walls.

    python -m bench.driving [--goals 25] [--seed 0] [--storeys flat,duplex] [--route-radius M] [--drives 1,3]

Prints each drive on stderr as it ends, then one JSON line per storey and one for all on stdout: success
rate, the failures' reasons, and the median and worst time, driven length over the planned route, least
clearance and final errors; plus the wall time per simulated second (the drives run on simulated time as
fast as the host goes). The baseline each drive's time is read against is the planned route at the
Scout's top speed, from the same run. ``--drives``: drive only these of each storey's drives (numbered from 0
as printed; the others are drawn, not driven, so each is the same drive as in the whole run).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from app.bim.ifc import read_ifc
from app.bim.maps import occupancy_grid
from app.navigation.costmap import inflate
from app.navigation.footprint import PoseSpace
from app.navigation.grid import OccupancyGrid
from app.navigation.planner import PlanningMap
from app.robots.scout.drive import SCOUT_2, Pose2D
from app.robots.scout.gateway import ScoutGatewayConfig
from sim.driving import DriveResult, drive
from sim.scout import Box, with_boxes

REPO = Path(__file__).resolve().parents[1]
STOREYS = {
    "flat": (REPO / "examples" / "sample-flat.ifc", "Flat"),
    "duplex": (REPO.parent / "shared" / "data" / "ifc" / "duplex.ifc", "Level 1"),
}
PALLET_M = (1.2, 0.8)
MIN_GOAL_DISTANCE_M = 2.0
REACH_MARGIN_M = 0.025
"""A goal counts as reachable when the Scout's rectangle grown by this (half a map cell: the map's own
rounding) gets there from the start through the world's free poses (`app.navigation.footprint.PoseSpace`)."""
STEP_OFF_HEADING_DEG = 35.0
"""...moving within a heading only to neighbouring cells within this angle of the heading's line: the moves a
differential drive makes (8-connected steps let the base slide sideways along a passage it stands across and
cannot turn in: duplex drive 10 until this was set, which no pose route at any margin or at 144 headings
reaches)."""


def _free_cell(rng: np.random.Generator, grid: OccupancyGrid, mask: np.ndarray) -> np.ndarray:
    cells = np.argwhere(mask)
    return grid.centre_of(cells[rng.integers(len(cells))])


def indoors(grid: OccupancyGrid) -> np.ndarray:
    """Cells inside the building: walls in at least three of the four axis directions (a cell in line with
    one door still counts; the strip of the map's margin round the outer walls does not)."""
    occupied = grid.occupied
    blocked = [
        np.maximum.accumulate(occupied, axis=1),  # something at or to the west
        np.maximum.accumulate(occupied[:, ::-1], axis=1)[:, ::-1],  # to the east
        np.maximum.accumulate(occupied, axis=0),  # to the south
        np.maximum.accumulate(occupied[::-1], axis=0)[::-1],  # to the north
    ]
    return np.sum(blocked, axis=0) >= 3


def indoors_only(grid: OccupancyGrid) -> OccupancyGrid:
    """The map with the margin outside the building closed: else routes leave by one outer door and come
    back by another along a strip half a metre wide at the map's edge."""
    return OccupancyGrid(grid.occupied | ~indoors(grid), grid.resolution_m, grid.origin_xy)


def pose_space(grid: OccupancyGrid) -> PoseSpace:
    """The Scout's free poses on `grid`, as the goals' reachability counts them."""
    return PoseSpace(
        grid, SCOUT_2.length_m, SCOUT_2.width_m, margin_m=REACH_MARGIN_M, max_step_off_heading_deg=STEP_OFF_HEADING_DEG
    )


def draw_case(rng: np.random.Generator, planning: PlanningMap, mapped: PoseSpace) -> tuple[Pose2D, Pose2D, Box]:
    """A start indoors where the Scout can turn in place, a goal pose indoors that its rectangle can reach
    from there with the pallet in place, and the pallet on the route between; `mapped`: the free poses of
    `planning`'s grid, a first test before the world's."""
    grid = planning.grid
    turn_radius_m = SCOUT_2.circumscribed_radius_m + 0.05
    largest = planning.labels == np.bincount(planning.labels.ravel())[1:].argmax() + 1
    largest &= indoors(grid)
    while True:
        start_xy = _free_cell(rng, grid, (planning.clearance_m >= turn_radius_m) & largest)
        goal_xy = _free_cell(rng, grid, largest)
        if math.dist(start_xy, goal_xy) < MIN_GOAL_DISTANCE_M:
            continue
        route = planning.plan(start_xy, goal_xy).points_xy
        # the pallet: somewhere along the middle of the route, a little off it, turned to either axis
        k = rng.uniform(0.3, 0.7) * (len(route) - 1)
        i = int(k)
        point = route[i] + (k - i) * (route[min(i + 1, len(route) - 1)] - route[i]) + rng.normal(0.0, 0.3, 2)
        width, depth = PALLET_M if rng.random() < 0.5 else PALLET_M[::-1]
        pallet = Box(float(point[0]), float(point[1]), width, depth, "pallet")
        world = with_boxes(grid, [pallet])
        si, sj = grid.cell_of(start_xy)
        if inflate(world, turn_radius_m).occupied[si, sj]:
            continue
        start = np.array([start_xy[0], start_xy[1], 0.0])
        goal = np.array([goal_xy[0], goal_xy[1], rng.uniform(-math.pi, math.pi)])
        if mapped.reachable(start, goal) and pose_space(world).reachable(start, goal):
            return Pose2D(*map(float, start)), Pose2D(*map(float, goal)), pallet


def summarise(name: str, results: list[DriveResult], wall_s: float) -> dict:
    ok = [r for r in results if r.reached and r.final_pose_error_m <= 0.05 and r.final_yaw_error_deg <= 2.0]
    driven = [r for r in results if r.planned_length_m]
    ratio = [r.path_length_m / r.planned_length_m for r in ok if r.planned_length_m]
    over_ideal = [r.time_s / (r.planned_length_m / SCOUT_2.max_linear_speed_m_s) for r in ok if r.planned_length_m]
    sim_s = sum(r.time_s for r in results)

    def stats(values: list[float]) -> dict:
        return {"median": round(float(np.median(values)), 3), "worst": round(float(max(values)), 3)} if values else {}

    return {
        "storey": name,
        "goals": len(results),
        "reached": len(ok),
        "success_rate": round(len(ok) / max(1, len(results)), 3),
        "failures": dict(Counter(r.reason or "pose error" for r in results if r not in ok)),
        "time_s": stats([r.time_s for r in ok]),
        "time_over_top_speed_route": stats(over_ideal),
        "driven_over_planned": stats(ratio),
        "planned_length_m": stats([r.planned_length_m for r in driven]),
        "min_clearance_m": {"least": round(min((r.min_clearance_m for r in results), default=math.nan), 3)},
        "contacts": sum(r.contacts for r in results),
        "final_pose_error_m": stats([r.final_pose_error_m for r in ok]),
        "final_yaw_error_deg": stats([r.final_yaw_error_deg for r in ok]),
        "wall_s_per_sim_s": round(wall_s / max(sim_s, 1e-9), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--goals", type=int, default=25, help="drives per storey (50 in all on the two)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--storeys", default=",".join(STOREYS), help="comma-separated: " + ", ".join(STOREYS))
    parser.add_argument("--route-radius", type=float, help="the gateway's route radius, m (default: its own)")
    parser.add_argument("--drives", help="comma-separated drive numbers to run, of --goals (default: all)")
    args = parser.parse_args()
    only = None if args.drives is None else {int(k) for k in args.drives.split(",")}
    config = ScoutGatewayConfig() if args.route_radius is None else ScoutGatewayConfig(route_radius_m=args.route_radius)
    everything: list[DriveResult] = []
    wall_total_s = 0.0
    for name in args.storeys.split(","):
        path, storey = STOREYS[name]
        grid = indoors_only(occupancy_grid(read_ifc(path), storey))
        planning = PlanningMap(grid, robot_radius_m=config.route_radius_m)
        mapped = pose_space(grid)
        rng = np.random.default_rng([args.seed, len(name)])
        results = []
        t0 = time.perf_counter()
        for k in range(args.goals):
            start, goal, pallet = draw_case(rng, planning, mapped)
            if only is not None and k not in only:
                continue
            result = drive(grid, goal, start, [pallet], seed=args.seed * 1000 + k, config=config)
            results.append(result)
            print(json.dumps({"storey": name, "drive": k, **result.summary()}), file=sys.stderr, flush=True)
        wall_s = time.perf_counter() - t0
        wall_total_s += wall_s
        everything += results
        print(json.dumps(summarise(name, results, wall_s)), flush=True)
    print(json.dumps(summarise("all", everything, wall_total_s)))


if __name__ == "__main__":
    main()
