"""Benchmark: running-bond layout and collision/support check of a 10,000-block wall on one core.

The wall is a wavy, slightly leaning bicubic NURBS surface about 35 m long and 1 m high: 50 courses of
the paper's 170 x 70 x 20 mm blocks, 200 or 199 blocks a course. Target: layout plus check under 2 s.

    python -m bench.layout [--repeat 5]

Prints one JSON line: block count, collisions, unsupported blocks and the best wall-clock times (s).
Run it with one thread (``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1``) for the one-core figure.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from app.assembly.collisions import check_layout
from app.assembly.design import parse_design
from app.assembly.layout import lay_out

LENGTH_M = 35.0
HEIGHT_M = 1.0


def wavy_wall(n_u: int = 60) -> dict:
    """A wall along x that waves 0.3 m in y (wavelength 7 m) and leans out by up to 5 cm at the top."""
    x = np.linspace(0.0, LENGTH_M, n_u)
    zs = np.linspace(0.0, HEIGHT_M, 4)
    grid = [
        [[float(xi), float(0.3 * np.sin(2 * np.pi * xi / 7.0) + 0.05 * z * np.cos(xi / 5.0)), float(z)] for z in zs]
        for xi in x
    ]
    inner_u = list(np.linspace(0, 1, n_u - 2)[1:-1])
    return {
        "name": "benchmark wavy wall",
        "gap_m": 0.005,
        "surface": {
            "degree_u": 3,
            "degree_v": 3,
            "control_points_m": grid,
            "knots_u": [0.0] * 4 + [float(k) for k in inner_u] + [1.0] * 4,
            "knots_v": [0.0] * 4 + [1.0] * 4,
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    design = parse_design(wavy_wall())
    best_layout = best_check = float("inf")
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        layout = lay_out(design)
        t1 = time.perf_counter()
        check = check_layout(layout)
        t2 = time.perf_counter()
        best_layout, best_check = min(best_layout, t1 - t0), min(best_check, t2 - t1)
    print(
        json.dumps(
            {
                "blocks": len(layout),
                "courses": layout.courses,
                "collisions": len(check.collisions),
                "unsupported": len(check.unsupported),
                "layout_s": round(best_layout, 4),
                "check_s": round(best_check, 4),
                "total_s": round(best_layout + best_check, 4),
            }
        )
    )


if __name__ == "__main__":
    main()
