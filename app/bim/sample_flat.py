"""A small flat written with IfcOpenShell's API: the demo site's second building and the import's known truth.

One storey at a non-zero elevation (3 m) so elevation bugs show; a 10 x 8 m outline of 300 mm outer walls,
100 mm inner walls (one at 30 degrees), four 0.9 m doors (two turned on their placement, one in the slanted
wall; the Scout 2.0, 0.70 m wide, passes them with the margin its lidar and a 5 cm map need), three windows,
switches, outlets and a distribution board, all with body geometry; openings void the walls and the doors and
windows fill them. The project length unit is the millimetre by default (feet on request), so the import's unit
handling is tested. GUIDs come from a seeded generator, so the file is the same every time.

`write_sample_flat` returns the truth the importer must find, in metres in the building frame: per component
GUID its class, name, `position` (footprint centre, midway through the depth, at the bottom), `normal`
(horizontal, out of the face a robot looks at, following `app.bim.components`' rules), width, height, depth
and host wall; per wall its centre line, thickness and height; the storey.
"""

from __future__ import annotations

import os
import random
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import ifcopenshell
import ifcopenshell.api.aggregate
import ifcopenshell.api.context
import ifcopenshell.api.feature
import ifcopenshell.api.geometry
import ifcopenshell.api.project
import ifcopenshell.api.root
import ifcopenshell.api.spatial
import ifcopenshell.api.type
import ifcopenshell.api.unit
import ifcopenshell.guid
import numpy as np

STOREY_NAME = "Flat"
STOREY_ELEVATION_M = 3.0
WALL_HEIGHT_M = 2.7
OUTER_M, INNER_M = 0.3, 0.1  # wall thicknesses
SEED = 20140601
TIME_STAMP = "2026-01-01T00:00:00"  # fixed, so the shipped file is reproducible byte for byte
LENGTH_UNITS = ("MILLIMETRE", "METRE", "FOOT")


@dataclass(frozen=True)
class _Wall:
    name: str
    start: tuple[float, float]
    end: tuple[float, float]
    thickness_m: float

    @property
    def direction(self) -> np.ndarray:
        d = np.subtract(self.end, self.start)
        return d / np.linalg.norm(d)

    @property
    def left(self) -> np.ndarray:
        """The normal to the left of the wall's direction."""
        return np.array([-self.direction[1], self.direction[0]])


_HALF = OUTER_M / 2
WALLS = (
    _Wall("South wall", (-_HALF, 0.0), (10.0 + _HALF, 0.0), OUTER_M),
    _Wall("East wall", (10.0, _HALF), (10.0, 8.0 - _HALF), OUTER_M),
    _Wall("North wall", (10.0 + _HALF, 8.0), (-_HALF, 8.0), OUTER_M),
    _Wall("West wall", (0.0, 8.0 - _HALF), (0.0, _HALF), OUTER_M),
    _Wall("Hall wall", (4.0, _HALF), (4.0, 8.0 - _HALF), INNER_M),
    _Wall("Bedroom wall", (4.0 + INNER_M / 2, 4.0), (10.0 - _HALF, 4.0), INNER_M),
    _Wall("Slanted wall", (_HALF, 6.5), (_HALF + 2.6 * np.cos(np.pi / 6), 6.5 + 2.6 * np.sin(np.pi / 6)), INNER_M),
)


@dataclass(frozen=True)
class _Item:
    """A component on a wall: `at_m` along the wall from its start, on the wall's `side` (+1 left, -1 right)."""

    ifc_class: str
    name: str
    wall: int
    at_m: float
    side: int
    width_m: float
    height_m: float
    depth_m: float
    bottom_m: float  # above the storey floor
    turned: bool = False  # placement turned 180 degrees: local +Y points away from the face, as Revit does


_DOOR = {"width_m": 0.9, "height_m": 2.1, "depth_m": 0.05, "bottom_m": 0.0}
_WINDOW = {"width_m": 1.2, "height_m": 1.2, "depth_m": 0.08, "bottom_m": 0.9}
_SWITCH = {"width_m": 0.08, "height_m": 0.08, "depth_m": 0.04, "bottom_m": 1.05}
_OUTLET = {"width_m": 0.08, "height_m": 0.08, "depth_m": 0.04, "bottom_m": 0.25}
ITEMS = (
    _Item("IfcDoor", "Entrance door", 0, 2.15, +1, **_DOOR),
    _Item("IfcDoor", "Hall door", 4, 1.85, -1, **_DOOR, turned=True),
    _Item("IfcDoor", "Bedroom door", 5, 2.95, -1, **_DOOR, turned=True),
    _Item("IfcDoor", "Study door", 6, 1.3, -1, **_DOOR),
    _Item("IfcWindow", "Kitchen window", 0, 7.15, +1, **_WINDOW),
    _Item("IfcWindow", "Living window", 1, 1.85, +1, **_WINDOW, turned=True),
    _Item("IfcWindow", "Bedroom window", 2, 3.15, +1, **_WINDOW),
    _Item("IfcSwitchingDevice", "Hall switch", 4, 1.05, -1, **_SWITCH),
    _Item("IfcSwitchingDevice", "Entrance switch", 0, 2.95, +1, **_SWITCH),
    _Item("IfcSwitchingDevice", "Bedroom switch", 5, 2.15, -1, **_SWITCH),
    _Item("IfcOutlet", "Living outlet", 3, 4.85, +1, **_OUTLET),
    _Item("IfcOutlet", "Bedroom outlet", 1, 5.85, +1, **_OUTLET),
    _Item("IfcOutlet", "Hall outlet", 4, 5.85, +1, **_OUTLET),
    _Item("IfcElectricDistributionBoard", "Distribution board", 2, 5.15, +1, 0.4, 0.6, 0.12, 1.4),
)
_TYPES = {
    "IfcDoor": "IfcDoorType",
    "IfcWindow": "IfcWindowType",
    "IfcSwitchingDevice": "IfcSwitchingDeviceType",
    "IfcOutlet": "IfcOutletType",
    "IfcElectricDistributionBoard": "IfcElectricDistributionBoardType",
}


def _matrix(origin_xy: np.ndarray, x_axis_xy: np.ndarray, z_m: float) -> np.ndarray:
    """A placement in metres: local x along `x_axis_xy`, z up, origin at (origin_xy, z_m)."""
    matrix = np.eye(4)
    matrix[:2, 0] = x_axis_xy
    matrix[:2, 1] = [-x_axis_xy[1], x_axis_xy[0]]
    matrix[:2, 3] = origin_xy
    matrix[2, 3] = z_m
    return matrix


class _Writer:
    """Entities of one model, with boxes given in metres and written in the project's length unit."""

    def __init__(self, length_unit: str) -> None:
        if length_unit not in LENGTH_UNITS:
            raise ValueError(f"length_unit must be one of {LENGTH_UNITS}")
        self.model = ifcopenshell.api.project.create_file(version="IFC4")
        self.project = ifcopenshell.api.root.create_entity(self.model, ifc_class="IfcProject", name="Sample flat")
        if length_unit == "FOOT":
            unit = ifcopenshell.api.unit.add_conversion_based_unit(self.model, name="foot")
            self.scale = 0.3048
        else:
            prefix = "MILLI" if length_unit == "MILLIMETRE" else None
            unit = ifcopenshell.api.unit.add_si_unit(self.model, unit_type="LENGTHUNIT", prefix=prefix)
            self.scale = 0.001 if prefix else 1.0
        ifcopenshell.api.unit.assign_unit(self.model, units=[unit])
        model3d = ifcopenshell.api.context.add_context(self.model, context_type="Model")
        self.body = ifcopenshell.api.context.add_context(
            self.model, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW", parent=model3d
        )

    def entity(self, ifc_class: str, name: str, matrix: np.ndarray | None = None) -> ifcopenshell.entity_instance:
        entity = ifcopenshell.api.root.create_entity(self.model, ifc_class=ifc_class, name=name)
        ifcopenshell.api.geometry.edit_object_placement(
            self.model, product=entity, matrix=matrix if matrix is not None else np.eye(4)
        )
        return entity

    def box(
        self, product: ifcopenshell.entity_instance, x_m: float, y_m: float, z_m: float, y_shift_m: float = 0.0
    ) -> None:
        """A body: x_m by y_m centred on the local origin (shifted by y_shift_m along y), from z = 0 up z_m."""
        m = self.model
        s = 1.0 / self.scale
        position = m.createIfcAxis2Placement2D(m.createIfcCartesianPoint((0.0, y_shift_m * s)))
        profile = m.createIfcRectangleProfileDef("AREA", None, position, x_m * s, y_m * s)
        solid = m.createIfcExtrudedAreaSolid(
            profile,
            m.createIfcAxis2Placement3D(m.createIfcCartesianPoint((0.0, 0.0, 0.0))),
            m.createIfcDirection((0.0, 0.0, 1.0)),
            z_m * s,
        )
        representation = m.createIfcShapeRepresentation(self.body, "Body", "SweptSolid", [solid])
        ifcopenshell.api.geometry.assign_representation(m, product=product, representation=representation)


def _item_truth(
    item: _Item, wall: _Wall, centre_xy: np.ndarray, normal_xy: np.ndarray, floor_m: float
) -> dict[str, Any]:
    return {
        "ifc_class": item.ifc_class,
        "name": item.name,
        "storey": STOREY_NAME,
        "position": [float(centre_xy[0]), float(centre_xy[1]), floor_m + item.bottom_m],
        "normal": [float(normal_xy[0]), float(normal_xy[1]), 0.0],
        "width": item.width_m,
        "height": item.height_m,
        "depth": item.depth_m,
        "host": wall.name,
    }


def _round_placements(model: ifcopenshell.file) -> None:
    """Points to 1e-9 and directions to 1e-12 of the unit: the relative placements IfcOpenShell computes carry
    rounding noise that differs between CPUs (-8.9e-13 mm or 0 for one point), and the file must be the same
    byte for byte wherever it is written (``examples/sample-flat.ifc``)."""
    for point in model.by_type("IfcCartesianPoint"):
        point.Coordinates = tuple(round(c, 9) + 0.0 for c in point.Coordinates)  # + 0.0: no -0.0
    for direction in model.by_type("IfcDirection"):
        direction.DirectionRatios = tuple(round(c, 12) + 0.0 for c in direction.DirectionRatios)


def write_sample_flat(
    path: str | os.PathLike[str], *, length_unit: str = "MILLIMETRE", seed: int = SEED
) -> dict[str, Any]:
    """Write the flat as IFC4 to `path` and return its truth (see the module docstring), GUIDs as written."""
    w = _Writer(length_unit)
    site = w.entity("IfcSite", "Site")
    building = w.entity("IfcBuilding", "Sample flat")
    storey = w.entity("IfcBuildingStorey", STOREY_NAME, _matrix(np.zeros(2), np.array([1.0, 0.0]), STOREY_ELEVATION_M))
    storey.Elevation = STOREY_ELEVATION_M / w.scale
    ifcopenshell.api.aggregate.assign_object(w.model, products=[site], relating_object=w.project)
    ifcopenshell.api.aggregate.assign_object(w.model, products=[building], relating_object=site)
    ifcopenshell.api.aggregate.assign_object(w.model, products=[storey], relating_object=building)
    floor = w.entity(
        "IfcSlab", "Floor slab", _matrix(np.array([5.0, 4.0]), np.array([1.0, 0.0]), STOREY_ELEVATION_M - 0.2)
    )
    w.box(floor, 10.0 + OUTER_M, 8.0 + OUTER_M, 0.2)
    contained = [floor]

    walls, wall_truth = [], {}
    for spec in WALLS:
        length = float(np.linalg.norm(np.subtract(spec.end, spec.start)))
        mid = (np.asarray(spec.start) + np.asarray(spec.end)) / 2
        wall = w.entity("IfcWall", spec.name, _matrix(mid, spec.direction, STOREY_ELEVATION_M))
        w.box(wall, length, spec.thickness_m, WALL_HEIGHT_M)
        walls.append(wall)
        wall_truth[wall] = {
            "name": spec.name,
            "start": list(spec.start),
            "end": list(spec.end),
            "thickness": spec.thickness_m,
            "height": WALL_HEIGHT_M,
            "bottom": STOREY_ELEVATION_M,
        }
    contained += walls

    types: dict[str, ifcopenshell.entity_instance] = {}
    item_truth = {}
    for item in ITEMS:
        spec, wall = WALLS[item.wall], walls[item.wall]
        normal_xy = item.side * spec.left
        on_line = np.asarray(spec.start) + item.at_m * spec.direction
        if item.ifc_class in ("IfcDoor", "IfcWindow"):
            # Doors sit flush with the face they open to; windows in the middle of the wall.
            shift = (spec.thickness_m - item.depth_m) / 2 if item.ifc_class == "IfcDoor" else 0.0
            opening = w.entity(
                "IfcOpeningElement",
                f"Opening for {item.name}",
                _matrix(on_line, spec.direction, STOREY_ELEVATION_M + item.bottom_m),
            )
            w.box(opening, item.width_m, spec.thickness_m + 0.1, item.height_m)
            ifcopenshell.api.feature.add_feature(w.model, feature=opening, element=wall)
        else:
            shift = (spec.thickness_m + item.depth_m) / 2  # on the face
        centre = on_line + shift * normal_xy
        # Local +Y is the face normal, or its opposite for a turned item (an exporter's convention, not truth).
        x_axis = np.array([normal_xy[1], -normal_xy[0]]) * (-1 if item.turned else 1)
        product = w.entity(item.ifc_class, item.name, _matrix(centre, x_axis, STOREY_ELEVATION_M + item.bottom_m))
        w.box(product, item.width_m, item.depth_m, item.height_m)
        if item.ifc_class in ("IfcDoor", "IfcWindow"):
            ifcopenshell.api.feature.add_filling(w.model, opening=opening, element=product)
        if item.ifc_class not in types:
            types[item.ifc_class] = ifcopenshell.api.root.create_entity(
                w.model, ifc_class=_TYPES[item.ifc_class], name=f"Sample {item.ifc_class[3:]} type"
            )
        ifcopenshell.api.type.assign_type(w.model, related_objects=[product], relating_type=types[item.ifc_class])
        contained.append(product)
        item_truth[product] = _item_truth(item, spec, centre, normal_xy, STOREY_ELEVATION_M)
    # One product at a time, then the list set in this order: assign_container walks a set of products, whose
    # order (so the new placements' ids and the list's order) varies with the process's memory.
    for product in contained:
        ifcopenshell.api.spatial.assign_container(w.model, products=[product], relating_structure=storey)
    storey.ContainsElements[0].RelatedElements = contained

    rng = random.Random(seed)
    for root in sorted(w.model.by_type("IfcRoot"), key=lambda e: e.id()):
        root.GlobalId = ifcopenshell.guid.compress(uuid.UUID(int=rng.getrandbits(128)).hex)
    _round_placements(w.model)
    w.model.header.file_name.time_stamp = TIME_STAMP
    w.model.header.file_name.name = Path(path).name
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    w.model.write(str(path))
    return {
        "unit_scale_m": w.scale,
        "storeys": [{"guid": storey.GlobalId, "name": STOREY_NAME, "elevation_m": STOREY_ELEVATION_M}],
        "components": {p.GlobalId: truth for p, truth in item_truth.items()},
        "walls": {wall.GlobalId: truth for wall, truth in wall_truth.items()},
    }


if __name__ == "__main__":
    write_sample_flat(Path(__file__).resolve().parents[2] / "examples" / "sample-flat.ifc")
