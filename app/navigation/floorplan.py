"""Seeded synthetic storeys: outer walls, a corridor with rooms on both sides, doors, furniture.

Benchmarks and tests need many floors with known structure and no IFC file: an office-like storey with a
corridor along x, rooms on both sides (walls every 4-9 m, one door each into the corridor, some doors also
into the next room) and boxes of furniture in the rooms. Every room is reachable through its door by a
robot narrower than `door_width_m` less the walls' inflation.
"""

from __future__ import annotations

import numpy as np

from app.navigation.grid import OccupancyGrid


def office_floor(
    seed: int,
    *,
    size_m: tuple[float, float] = (80.0, 40.0),
    resolution_m: float = 0.05,
    corridor_width_m: float = 2.4,
    door_width_m: float = 1.0,
    wall_m: float = 0.2,
) -> OccupancyGrid:
    """An office-like storey of `size_m` (x, y) with its origin at (0, 0); the same seed, the same floor."""
    rng = np.random.default_rng(seed)
    width_m, depth_m = size_m
    rows, cols = round(depth_m / resolution_m), round(width_m / resolution_m)
    occupied = np.zeros((rows, cols), dtype=bool)

    def cells(m: float) -> int:
        return round(m / resolution_m)

    def box(x0: float, y0: float, x1: float, y1: float, value: bool = True) -> None:
        occupied[max(cells(y0), 0) : cells(y1), max(cells(x0), 0) : cells(x1)] = value

    box(0, 0, width_m, wall_m)
    box(0, depth_m - wall_m, width_m, depth_m)
    box(0, 0, wall_m, depth_m)
    box(width_m - wall_m, 0, width_m, depth_m)
    corridor_y = rng.uniform(0.35, 0.65) * depth_m
    low_y, high_y = corridor_y - corridor_width_m / 2, corridor_y + corridor_width_m / 2
    box(0, low_y - wall_m, width_m, low_y)
    box(0, high_y, width_m, high_y + wall_m)
    for y0, y1, corridor_side in ((0.0, low_y - wall_m, "top"), (high_y + wall_m, depth_m, "bottom")):
        x = 0.0
        while x < width_m - 1.0:
            room_x1 = min(x + rng.uniform(4.0, 9.0), width_m)
            if width_m - room_x1 < 4.0:
                room_x1 = width_m
            else:
                box(room_x1, y0, room_x1 + wall_m, y1)
                if rng.random() < 0.4:  # a door into the next room
                    door_y = rng.uniform(y0 + 0.5, y1 - door_width_m - 0.5)
                    box(room_x1, door_y, room_x1 + wall_m, door_y + door_width_m, value=False)
            door_x = rng.uniform(x + 0.6, room_x1 - door_width_m - 0.6)
            door_y0, door_y1 = (y1, y1 + wall_m) if corridor_side == "top" else (y0 - wall_m, y0)
            box(door_x, door_y0, door_x + door_width_m, door_y1, value=False)
            for _ in range(rng.integers(0, 4)):  # furniture, kept off the door and the walls
                fx, fy = rng.uniform(x + 1.0, room_x1 - 2.0), rng.uniform(y0 + 1.2, y1 - 2.0)
                if abs(fx - door_x) > 2.0:
                    box(fx, fy, fx + rng.uniform(0.5, 1.5), fy + rng.uniform(0.5, 1.2))
            x = room_x1 + wall_m
    return OccupancyGrid(occupied, resolution_m, (0.0, 0.0))
