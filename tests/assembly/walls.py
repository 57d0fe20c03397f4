"""Small designs for the assembly tests."""

from __future__ import annotations


def arc_wall(radius_m: float, sweep_deg: float, gap_m: float = 0.005, height_m: float = 0.06) -> dict:
    return {
        "name": f"arc r={radius_m}",
        "gap_m": gap_m,
        "guide": {"kind": "arc", "center_m": [0, 0], "radius_m": radius_m, "start_deg": 0, "end_deg": sweep_deg},
        "height_m": height_m,
    }
