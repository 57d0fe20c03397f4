"""A building as insitu reads it from an IFC model: storeys, elements with their meshes, inspectable components.

These are the shared types of the BIM and navigation domains: the IFC import (`app.bim.ifc`) produces them,
maps, the 3D scene, goal points and the simulated site consume them. Everything is in the building frame
(the IFC model's world coordinates), in metres, whatever the file's own length unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Storey:
    """A building storey from the spatial structure; `elevation_m` is its floor level in the building frame."""

    guid: str
    name: str
    elevation_m: float


@dataclass
class Element:
    """One IFC product with geometry: its triangulated solid in the building frame."""

    guid: str
    ifc_class: str  # `is_a()`, e.g. IfcWallStandardCase
    name: str
    type_name: str | None
    storey: str | None  # storey name, from the spatial structure (IfcRelContainedInSpatialStructure, aggregation)
    vertices: np.ndarray  # (N, 3) float64, metres, building frame
    faces: np.ndarray  # (M, 3) int32 indices into vertices


@dataclass
class Component:
    """A door, window or wall-mounted item a robot can inspect, measured from its geometry.

    `position` is the centre of its footprint (midway through its depth) at the bottom of its geometry;
    `normal` is horizontal (nz = 0), pointing out of the face a robot looks at, derived from the geometry and
    the host wall rather than from one exporter's axis convention.
    """

    guid: str
    ifc_class: str
    name: str
    storey: str | None
    position: np.ndarray  # (3,) metres, building frame
    width_m: float
    height_m: float
    depth_m: float
    normal: np.ndarray  # (3,) unit vector, z = 0
    host_guid: str | None = None  # the wall it sits in or on, when known


def component_kind(ifc_class: str) -> str:
    """What a component of ``ifc_class`` is to a detector and to the simulated site: door, window, switch,
    outlet or board (every other wall-mounted device looks like a switch)."""
    if ifc_class.startswith("IfcDoor"):
        return "door"
    if ifc_class.startswith("IfcWindow"):
        return "window"
    return {"IfcOutlet": "outlet", "IfcElectricDistributionBoard": "board"}.get(ifc_class, "switch")


@dataclass
class Building:
    """Everything one import pass caches of an IFC model."""

    schema: str  # IFC2X3, IFC4, ...
    unit_scale_m: float  # metres per project length unit (0.3048 for feet, 0.001 for millimetres)
    storeys: list[Storey]
    elements: list[Element]
    components: list[Component]
    warnings: list[dict[str, Any]] = field(default_factory=list)  # per element: {"guid", "ifc_class", "message"}
