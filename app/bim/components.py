"""Doors, windows and wall-mounted items measured from their triangulated geometry and their host wall.

Exporters disagree on a door's local axes (Revit flips +Y, windows again), so nothing here reads a placement.
The face normal's axis is the host wall's (the wall a door or window fills an opening of, or for a wall-mounted
item the nearest wall): the area-weighted mean direction of the wall's vertical faces. Its sign says which face
a robot looks at: an item on a wall faces away from it; a door or window in an outer wall faces into the
building; a door in an inner wall faces the side its leaf sits on; what is still undecided takes the normal
with nx > 0 (or ny > 0), so the answer never depends on the exporter.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import ifcopenshell
import ifcopenshell.util.element
import numpy as np
import shapely

from app.bim.building import Component, Element
from app.bim.coincident import coincident_warnings

WALL_CLASS = "IfcWall"  # IfcWallStandardCase and IfcWallElementedCase are subclasses
OPENING_FILLERS = ("IfcDoor", "IfcWindow")
COMPONENT_CLASSES = (
    *OPENING_FILLERS,
    "IfcFlowTerminal",  # outlets, lights, terminals of every system
    "IfcDistributionControlElement",  # sensors, actuators, alarms, controllers
    "IfcSwitchingDevice",  # IFC4
    "IfcElectricDistributionBoard",  # IFC4
    "IfcElectricDistributionPoint",  # IFC2X3
)
# IFC2X3 has no switch or board class: they are IfcFlowControllers typed by these.
IFC2X3_CONTROLLER_TYPES = ("IfcSwitchingDeviceType", "IfcElectricDistributionPointType")
VERTICAL_FACE_NZ = 0.1  # |nz| below this: a triangle belongs to a vertical face
PROBE_M = 1.0  # how far to each side of an outer-wall door the building's inside is probed
FLUSH_M = 0.01  # offsets from a wall's mid-plane smaller than this do not decide a side
# What IfcOpenShell's Python side raises on a wrongly typed or missing reference of a hostile file.
MALFORMED = (AttributeError, TypeError, ValueError, IndexError, KeyError, RuntimeError)


@dataclass(frozen=True)
class WallFrame:
    """A wall's box: its face normal axis, centre and half extents along (wall, normal, z), metres."""

    guid: str
    normal_xy: np.ndarray  # (2,) unit, one of its two face normals
    centre_m: np.ndarray  # (3,)
    half_extents_m: np.ndarray  # (3,)


def is_component(product: ifcopenshell.entity_instance) -> bool:
    """Whether a product is a door, window or wall-mounted item to inspect (IFC2X3 and IFC4 classes)."""
    if any(product.is_a(name) for name in COMPONENT_CLASSES):
        return True
    if product.is_a("IfcFlowController"):
        element_type = ifcopenshell.util.element.get_type(product)
        return element_type is not None and any(element_type.is_a(name) for name in IFC2X3_CONTROLLER_TYPES)
    return False


def _frame_along(vertices: np.ndarray, normal_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mid point, min and max of `vertices` along (wall direction, normal, z)."""
    along = np.array([-normal_xy[1], normal_xy[0]])
    coords = np.column_stack([vertices[:, :2] @ along, vertices[:, :2] @ normal_xy, vertices[:, 2]])
    low, high = coords.min(axis=0), coords.max(axis=0)
    return (low + high) / 2, low, high


def wall_frame(wall: Element) -> WallFrame | None:
    """The wall's face normal axis from its vertical triangles (area-weighted, angles doubled so opposite faces
    agree and a reveal or end face, at right angles, counts against); None for a wall with no vertical face."""
    triangles = wall.vertices[wall.faces]
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    vertical = (area2 > 1e-12) & (np.abs(cross[:, 2]) < VERTICAL_FACE_NZ * np.maximum(area2, 1e-12))
    if not vertical.any():
        return None
    angle2 = 2 * np.arctan2(cross[vertical, 1], cross[vertical, 0])
    weight = area2[vertical]
    phi = 0.5 * np.arctan2(weight @ np.sin(angle2), weight @ np.cos(angle2))
    normal_xy = np.array([np.cos(phi), np.sin(phi)])
    mid, low, high = _frame_along(wall.vertices, normal_xy)
    along = np.array([-normal_xy[1], normal_xy[0]])
    centre = np.array([*(mid[0] * along + mid[1] * normal_xy), mid[2]])
    return WallFrame(wall.guid, normal_xy, centre, (high - low) / 2)


def _box_distances_m(point: np.ndarray, normals: np.ndarray, centres: np.ndarray, halves: np.ndarray) -> np.ndarray:
    """Distance from a point to each of W wall boxes (normals (W, 2), centres (W, 3), half extents (W, 3)), m."""
    d = point - centres
    local = np.column_stack(
        [d[:, 1] * normals[:, 0] - d[:, 0] * normals[:, 1], np.einsum("ij,ij->i", d[:, :2], normals), d[:, 2]]
    )
    return np.linalg.norm(np.maximum(np.abs(local) - halves, 0.0), axis=1)


def _host_wall(product: ifcopenshell.entity_instance) -> ifcopenshell.entity_instance | None:
    """The element whose opening this door or window fills (IfcRelFillsElement -> opening -> IfcRelVoidsElement)."""
    for fills in getattr(product, "FillsVoids", None) or ():
        for voids in fills.RelatingOpeningElement.VoidsElements or ():
            return voids.RelatingBuildingElement
    return None


def _canonical(normal_xy: np.ndarray) -> np.ndarray:
    """The normal with nx > 0, or ny > 0 when it is along y."""
    if normal_xy[0] < -1e-9 or (abs(normal_xy[0]) <= 1e-9 and normal_xy[1] < 0):
        return -normal_xy
    return normal_xy


class _Orienter:
    """Host walls and the building's plan outline, computed once per import for every component."""

    def __init__(self, meshes: Mapping[int, Element], walls: Iterable[int]) -> None:
        self._meshes = meshes
        self._frames: dict[int, WallFrame | None] = {}
        wall_ids = [key for key in walls if key in meshes]
        self._walls = [f for key in wall_ids if (f := self.frame(key)) is not None]
        self._normals = np.array([w.normal_xy for w in self._walls]).reshape(-1, 2)
        self._centres = np.array([w.centre_m for w in self._walls]).reshape(-1, 3)
        self._halves = np.array([w.half_extents_m for w in self._walls]).reshape(-1, 3)
        points = [meshes[key].vertices[:, :2] for key in wall_ids]
        self._outline = shapely.MultiPoint(np.concatenate(points)).convex_hull if points else None

    def frame(self, key: int) -> WallFrame | None:
        if key not in self._frames:
            self._frames[key] = wall_frame(self._meshes[key])
        return self._frames[key]

    def nearest_wall(self, point: np.ndarray) -> WallFrame | None:
        if not self._walls:
            return None
        return self._walls[int(np.argmin(_box_distances_m(point, self._normals, self._centres, self._halves)))]

    def inside(self, points_xy: np.ndarray) -> np.ndarray:
        if self._outline is None:
            return np.zeros(len(points_xy), dtype=bool)
        return shapely.contains_xy(self._outline, points_xy[:, 0], points_xy[:, 1])

    def normal(self, vertices: np.ndarray, wall: WallFrame, fills_opening: bool) -> np.ndarray:
        """The sign of the wall's normal axis that points out of the face a robot looks at."""
        normal_xy = wall.normal_xy
        mid, _, _ = _frame_along(vertices, normal_xy)
        offset = mid[1] - float(wall.centre_m[:2] @ normal_xy)
        along = np.array([-normal_xy[1], normal_xy[0]])
        centre_xy = mid[0] * along + mid[1] * normal_xy
        inside = self.inside(np.array([centre_xy + PROBE_M * normal_xy, centre_xy - PROBE_M * normal_xy]))
        by_outline = (1.0 if inside[0] else -1.0) if inside[0] != inside[1] else 0.0
        by_offset = float(np.sign(offset)) if abs(offset) > FLUSH_M else 0.0
        rules = (by_outline, by_offset) if fills_opening else (by_offset, by_outline)
        sign = next((s for s in rules if s != 0.0), 0.0)
        return sign * normal_xy if sign else _canonical(normal_xy)


def _own_axis(vertices: np.ndarray) -> np.ndarray:
    """Without any wall: the normal of the longer side of the item's minimum rotated footprint rectangle."""
    rectangle = shapely.MultiPoint(vertices[:, :2]).minimum_rotated_rectangle
    if not isinstance(rectangle, shapely.Polygon):  # a point or a segment in plan
        return np.array([1.0, 0.0])
    corners = np.asarray(rectangle.exterior.coords)
    sides = np.diff(corners[:3], axis=0)
    longer = sides[int(np.argmax(np.linalg.norm(sides, axis=1)))]
    return _canonical(np.array([-longer[1], longer[0]]) / np.linalg.norm(longer))


def _component_mesh(product: ifcopenshell.entity_instance, meshes: Mapping[int, Element]) -> np.ndarray | None:
    """A component's vertices: its own, or those of its parts (IFC4 windows are often members and plates)."""
    if product.id() in meshes:
        return meshes[product.id()].vertices
    parts = [meshes[p.id()].vertices for p in ifcopenshell.util.element.get_decomposition(product) if p.id() in meshes]
    return np.concatenate(parts) if parts else None


def element_warning(product: ifcopenshell.entity_instance, message: str) -> dict[str, Any]:
    """One entry of `Building.warnings`: an element left out or not measured, and why."""
    return {"guid": str(product.GlobalId), "ifc_class": product.is_a(), "message": message}


def _measure(
    product: ifcopenshell.entity_instance,
    meshes: Mapping[int, Element],
    orienter: _Orienter,
    storey_of: Callable[[ifcopenshell.entity_instance], str | None],
) -> Component | None:
    """One component from its mesh and host wall; None when it has no geometry."""
    vertices = _component_mesh(product, meshes)
    if vertices is None or len(vertices) == 0:
        return None
    fills_opening = any(product.is_a(name) for name in OPENING_FILLERS)
    host = _host_wall(product) if fills_opening else None
    wall = orienter.frame(host.id()) if host is not None and host.id() in meshes else None
    if wall is None:
        wall = orienter.nearest_wall((vertices.min(axis=0) + vertices.max(axis=0)) / 2)
    normal_xy = orienter.normal(vertices, wall, fills_opening) if wall is not None else _own_axis(vertices)
    mid, low, high = _frame_along(vertices, normal_xy)
    along = np.array([-normal_xy[1], normal_xy[0]])
    size = high - low
    return Component(
        guid=product.GlobalId,
        ifc_class=product.is_a(),
        name=str(product.Name or ""),
        storey=storey_of(product),
        position=np.array([*(mid[0] * along + mid[1] * normal_xy), low[2]]),
        width_m=float(size[0]),
        height_m=float(size[2]),
        depth_m=float(size[1]),
        normal=np.array([normal_xy[0], normal_xy[1], 0.0]),
        host_guid=wall.guid if wall is not None else None,
    )


def measure_components(
    model: ifcopenshell.file,
    candidates: Iterable[ifcopenshell.entity_instance],
    meshes: Mapping[int, Element],
    storey_of: Callable[[ifcopenshell.entity_instance], str | None],
) -> tuple[list[Component], list[dict[str, Any]]]:
    """Components of the candidate products whose geometry was built, and a warning for each that has none
    and for each the BIM holds more than once at one place (:func:`app.bim.coincident.coincident_warnings`)."""
    orienter = _Orienter(meshes, (w.id() for w in model.by_type(WALL_CLASS)))
    components: list[Component] = []
    warnings: list[dict[str, Any]] = []
    for product in candidates:
        try:
            component = _measure(product, meshes, orienter, storey_of)
        except MALFORMED as exc:
            warnings.append(element_warning(product, f"its host or decomposition is malformed: {exc}"))
            continue
        if component is None:
            warnings.append(element_warning(product, "no geometry to measure"))
        else:
            components.append(component)
    return components, warnings + coincident_warnings(components)


def component_json(component: Component) -> dict[str, Any]:
    """A component as the CLI and the API print it (metres, building frame; rounded to micrometres)."""

    def rounded(values: np.ndarray) -> list[float]:
        return [round(float(v), 6) + 0.0 for v in values]  # + 0.0 turns -0.0 into 0.0

    return {
        "guid": component.guid,
        "ifc_class": component.ifc_class,
        "name": component.name,
        "storey": component.storey,
        "position": rounded(component.position),
        "width": round(component.width_m, 6),
        "height": round(component.height_m, 6),
        "depth": round(component.depth_m, 6),
        "normal": rounded(component.normal),
    }
