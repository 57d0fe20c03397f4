"""Benchmark: milliseconds to plan a 75 m route on a 5 cm grid (Nav2's Smac Planner 2D README: 243 ms).

Floors: seeded 80 m x 40 m office storeys (`app.navigation.floorplan.office_floor`: corridor, rooms on
both sides, doors, furniture), 1600 x 800 cells of 5 cm. On each, routes from a room toward one end of the
floor to a room toward the other, across the corridor, kept when the route is 72 to 82 m long.
Robot: the Scout 2.0's half width and a hair (0.36 m inflation), the default clearance cost.

Timed per route (the median of `--repeat` runs, wall clock and this thread's CPU time):
- `plan`: `PlanningMap.plan`, what the gateway pays per goal: the two-level libtcod A* and the shortcut;
- `plan, single level`: the same A* over the whole 5 cm grid (coarse_factor=1), the baseline in this run;
- `prepare`: building the `PlanningMap` (clearance, inflation, components, cell costs), once per map.

    python -m bench.navigation --floors 10 --routes 3 --repeat 3
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from app.navigation.costmap import nearest_free
from app.navigation.floorplan import office_floor
from app.navigation.planner import NoPathError, PlanningMap

ROBOT_RADIUS_M = 0.36
ROUTE_M = (72.0, 82.0)


def timed(fn, repeat: int) -> tuple[object, float, float]:
    """`fn()`'s result and the median wall and CPU milliseconds over `repeat` calls."""
    wall, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.thread_time()
        result = fn()
        cpu.append((time.thread_time() - start_cpu) * 1e3)
        wall.append((time.perf_counter() - start) * 1e3)
    return result, float(np.median(wall)), float(np.median(cpu))


def routes_on(planning_map: PlanningMap, rng: np.random.Generator, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to `count` start/goal pairs in rooms toward opposite ends of the floor, across the corridor, whose
    route is `ROUTE_M` long (planned once here, untimed)."""
    pairs = []
    for _ in range(count * 40):
        if len(pairs) == count:
            break
        low, high = (rng.uniform(1.0, 14.0), rng.uniform(26.0, 39.0))[:: rng.choice([-1, 1])]
        start = nearest_free(planning_map.inflated, (rng.uniform(3.0, 10.0), low), 2.0)
        goal = nearest_free(planning_map.inflated, (rng.uniform(66.0, 74.0), high), 2.0)
        if start is None or goal is None:
            continue
        try:
            length_m = planning_map.plan(start, goal).length_m
        except NoPathError:
            continue
        if ROUTE_M[0] <= length_m <= ROUTE_M[1]:
            pairs.append((start, goal))
    return pairs


def percentiles(values: list[float]) -> dict[str, float]:
    return {"median_ms": round(float(np.median(values)), 1), "p95_ms": round(float(np.percentile(values, 95)), 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--floors", type=int, default=10)
    parser.add_argument("--routes", type=int, default=3, help="routes per floor")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per route (their median counts)")
    args = parser.parse_args()
    rows: dict[str, list[float]] = {
        "plan": [],
        "plan_cpu": [],
        "single": [],
        "single_cpu": [],
        "prepare": [],
        "prepare_cpu": [],
    }
    lengths, length_ratio, clearances = [], [], []
    for seed in range(args.floors):
        grid = office_floor(seed)
        rng = np.random.default_rng(seed)
        planning_map, prepare_ms, prepare_cpu_ms = timed(
            lambda grid=grid: PlanningMap(grid, robot_radius_m=ROBOT_RADIUS_M), 1
        )
        rows["prepare"].append(prepare_ms)
        rows["prepare_cpu"].append(prepare_cpu_ms)
        single_level = PlanningMap(grid, robot_radius_m=ROBOT_RADIUS_M, coarse_factor=1)
        for start, goal in routes_on(planning_map, rng, args.routes):
            path, wall_ms, cpu_ms = timed(lambda s=start, g=goal, m=planning_map: m.plan(s, g), args.repeat)
            baseline, single_ms, single_cpu_ms = timed(
                lambda s=start, g=goal, m=single_level: m.plan(s, g), args.repeat
            )
            rows["plan"].append(wall_ms)
            rows["plan_cpu"].append(cpu_ms)
            rows["single"].append(single_ms)
            rows["single_cpu"].append(single_cpu_ms)
            lengths.append(path.length_m)
            length_ratio.append(path.length_m / baseline.length_m)
            clearances.append(path.min_clearance_m)
    print(
        json.dumps(
            {
                "grid": "1600 x 800 cells of 0.05 m (80 m x 40 m)",
                "routes": len(lengths),
                "route_length_m": {"min": round(min(lengths), 1), "median": round(float(np.median(lengths)), 1)},
                "plan": percentiles(rows["plan"]),
                "plan_cpu": percentiles(rows["plan_cpu"]),
                "plan_single_level": percentiles(rows["single"]),
                "plan_single_level_cpu": percentiles(rows["single_cpu"]),
                "prepare_per_map": percentiles(rows["prepare"]),
                "prepare_per_map_cpu": percentiles(rows["prepare_cpu"]),
                "length_vs_single_level": {
                    "median": round(float(np.median(length_ratio)), 4),
                    "max": round(max(length_ratio), 4),
                },
                "min_clearance_m": round(min(clearances), 3),
                "nav2_smac_2d_reported_ms": 243,
            }
        )
    )


if __name__ == "__main__":
    main()
