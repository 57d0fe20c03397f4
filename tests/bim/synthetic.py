"""Synthetic buildings made of box elements, whose footprints and faces are known exactly."""

from __future__ import annotations

import numpy as np

from app.bim.building import Building, Component, Element, Storey

# The 12 outward-facing triangles of a box whose corners are indexed x + 2 y + 4 z (0: low, 1: high).
BOX_FACES = np.array(
    [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6],
     [1, 3, 5], [3, 7, 5]],
    np.int32,
)  # fmt: skip


def box(guid: str, lo, hi, ifc_class: str = "IfcWall", storey: str | None = "Ground") -> Element:
    """An axis-aligned box element from corner ``lo`` to corner ``hi`` (metres, building frame)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])])
    return Element(guid, ifc_class, guid, None, storey, corners, BOX_FACES.copy())


def wall_with_door(y0: float = 3.0, door_x: tuple[float, float] = (2.0, 2.9), door_height_m: float = 2.1) -> Building:
    """One storey: a 6 m wall 0.2 m thick along x (y from ``y0`` to ``y0`` + 0.2, 2.7 m high) with a door
    opening cut through it (three boxes around the opening), the door leaf in the opening, a switch beside
    it on the wall's -y face at 1.1 m, and a floor slab."""
    x0, x1 = door_x
    t = 0.2
    elements = [
        box("wall-left", (0.0, y0, 0.0), (x0, y0 + t, 2.7)),
        box("wall-right", (x1, y0, 0.0), (6.0, y0 + t, 2.7)),
        box("wall-head", (x0, y0, door_height_m), (x1, y0 + t, 2.7)),
        box("door", (x0, y0 + 0.07, 0.0), (x1, y0 + 0.13, door_height_m), "IfcDoor"),
        box("switch", (3.2, y0 - 0.02, 1.05), (3.28, y0, 1.13), "IfcSwitchingDevice"),
        box("slab", (-0.5, -0.5, -0.2), (6.5, y0 + 2.0, 0.0), "IfcSlab"),
    ]
    components = [
        Component("door", "IfcDoor", "door", "Ground", np.array([(x0 + x1) / 2, y0 + t / 2, 0.0]), x1 - x0,
                  door_height_m, t, np.array([0.0, -1.0, 0.0]), "wall-left"),
        Component("switch", "IfcSwitchingDevice", "switch", "Ground", np.array([3.24, y0 - 0.01, 1.05]), 0.08,
                  0.08, 0.02, np.array([0.0, -1.0, 0.0]), "wall-right"),
    ]  # fmt: skip
    return Building("IFC4", 1.0, [Storey("g", "Ground", 0.0), Storey("u", "Upper", 3.0)], elements, components)
