"""IFC import against the models' own truth: the shared duplex (IFC2X3, Revit) and IfcOpenHouse (IFC4, mm),
and the sample flat the project writes itself (IFC4, mm or feet), whose generator returns what must be found.

Positions and normals of the shared models are checked against an independent computation: each element
triangulated on its own (`ifcopenshell.geom.create_shape`, not the import's iterator pass), its host wall's
direction from the wall's minimum rotated footprint rectangle, and the rooms (`IfcSpace`) for which side is in.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import ifcopenshell
import ifcopenshell.api.root
import ifcopenshell.geom
import ifcopenshell.util.element
import numpy as np
import pytest
import shapely

from app.bim.building import Building, Component
from app.bim.ifc import SHARED_IFC_DIR, read_ifc
from app.bim.sample_flat import write_sample_flat
from tests.bim.imported import imported
from tests.conftest import shared_data

DUPLEX = SHARED_IFC_DIR / "duplex.ifc"
OPEN_HOUSE = SHARED_IFC_DIR / "IfcOpenHouse_IFC4.ifc"

POSITION_TOL_M = 0.05
NORMAL_TOL_DEG = 5.0
REPO = Path(__file__).resolve().parents[2]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def _own_vertices(model: ifcopenshell.file, product: ifcopenshell.entity_instance) -> np.ndarray:
    """The product's world vertices in metres, triangulated alone (its parts' when it has no body itself)."""
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    products = [product] if product.Representation else ifcopenshell.util.element.get_decomposition(product)
    shapes = [ifcopenshell.geom.create_shape(settings, p) for p in products if p.Representation]
    return np.concatenate([np.asarray(s.geometry.verts).reshape(-1, 3) for s in shapes])


def _wall_direction(vertices: np.ndarray) -> np.ndarray:
    """The wall's long direction: the longer side of its minimum rotated footprint rectangle."""
    corners = np.asarray(shapely.MultiPoint(vertices[:, :2]).minimum_rotated_rectangle.exterior.coords)
    sides = np.diff(corners[:3], axis=0)
    side = sides[int(np.argmax(np.linalg.norm(sides, axis=1)))]
    return side / np.linalg.norm(side)


def _host(product: ifcopenshell.entity_instance) -> ifcopenshell.entity_instance | None:
    for fills in product.FillsVoids or ():
        return fills.RelatingOpeningElement.VoidsElements[0].RelatingBuildingElement
    return None


def _check_against_own_geometry(model: ifcopenshell.file, component: Component) -> None:
    """Position, size and normal of a door or window against its own mesh and its host wall's rectangle."""
    product = model.by_guid(component.guid)
    host = _host(product)
    assert host is not None and component.host_guid == host.GlobalId
    along = _wall_direction(_own_vertices(model, host))
    n = component.normal
    assert n[2] == 0.0 and np.linalg.norm(n) == pytest.approx(1.0)
    assert abs(np.degrees(np.arcsin(abs(float(n[:2] @ along))))) < NORMAL_TOL_DEG  # perpendicular to the wall
    vertices = _own_vertices(model, product)
    u, v = vertices[:, :2] @ along, vertices[:, :2] @ np.array([-along[1], along[0]])
    centre_xy = (u.min() + u.max()) / 2 * along + (v.min() + v.max()) / 2 * np.array([-along[1], along[0]])
    assert np.linalg.norm(component.position[:2] - centre_xy) < POSITION_TOL_M
    assert component.position[2] == pytest.approx(vertices[:, 2].min(), abs=POSITION_TOL_M)
    assert component.width_m == pytest.approx(np.ptp(u), abs=POSITION_TOL_M)
    assert component.height_m == pytest.approx(np.ptp(vertices[:, 2]), abs=POSITION_TOL_M)


def _component_counts(model: ifcopenshell.file, classes: tuple[str, ...]) -> Counter:
    """Products per class, counted by IfcOpenShell itself."""
    return Counter(p.is_a() for name in classes for p in model.by_type(name))


@pytest.fixture(scope="module")
def duplex() -> tuple[ifcopenshell.file, Building]:
    path = shared_data(DUPLEX, "the duplex model")
    return ifcopenshell.open(str(path)), imported(path)


@pytest.fixture(scope="module")
def open_house() -> tuple[ifcopenshell.file, Building]:
    path = shared_data(OPEN_HOUSE, "the IfcOpenHouse model")
    return ifcopenshell.open(str(path)), imported(path)


def test_duplex_counts_units_and_storeys(duplex: tuple[ifcopenshell.file, Building]) -> None:
    model, building = duplex
    assert building.schema == "IFC2X3"
    assert building.unit_scale_m == 1.0  # the file's IfcUnitAssignment says METRE (not feet, whatever was said)
    assert Counter(c.ifc_class for c in building.components) == _component_counts(model, ("IfcDoor", "IfcWindow"))
    assert Counter(c.ifc_class for c in building.components) == {"IfcDoor": 14, "IfcWindow": 24}
    walls = [e for e in building.elements if model.by_guid(e.guid).is_a("IfcWall")]
    assert len(walls) == len(model.by_type("IfcWall")) == 57  # 56 of them IfcWallStandardCase
    assert {e.ifc_class for e in walls} == {"IfcWall", "IfcWallStandardCase"}
    assert [(s.name, s.elevation_m) for s in building.storeys] == [
        ("T/FDN", pytest.approx(-1.25)),
        ("Level 1", pytest.approx(0.0)),
        ("Level 2", pytest.approx(3.1)),
        ("Roof", pytest.approx(6.0)),
    ]
    for element in building.elements[::10]:  # storeys from the spatial structure
        container = ifcopenshell.util.element.get_container(model.by_guid(element.guid))
        if container is not None and container.is_a("IfcBuildingStorey"):
            assert element.storey == container.Name
    assert building.warnings == []


def test_duplex_doors_and_windows_match_their_own_geometry(duplex: tuple[ifcopenshell.file, Building]) -> None:
    model, building = duplex
    in_walls = [c for c in building.components if _host(model.by_guid(c.guid)).is_a("IfcWall")]
    assert len(in_walls) == 36  # the two skylights fill openings of the roof
    for component in in_walls:
        _check_against_own_geometry(model, component)


def test_duplex_outer_doors_and_windows_face_into_the_rooms(duplex: tuple[ifcopenshell.file, Building]) -> None:
    model, building = duplex
    rooms = {}
    for element in building.elements:
        if element.ifc_class == "IfcSpace":
            footprint = shapely.MultiPoint(element.vertices[:, :2]).convex_hull
            rooms[element.storey] = rooms.get(element.storey, shapely.Polygon()).union(footprint)
    checked = 0
    for c in building.components:
        if not _host(model.by_guid(c.guid)).is_a("IfcWall") or c.storey not in rooms:
            continue
        ahead, behind = c.position[:2] + 0.6 * c.normal[:2], c.position[:2] - 0.6 * c.normal[:2]
        assert rooms[c.storey].contains(shapely.Point(ahead)), c.guid
        checked += not rooms[c.storey].contains(shapely.Point(behind))  # an outer wall: behind is outdoors
    assert checked >= 20


def test_open_house_millimetres(open_house: tuple[ifcopenshell.file, Building]) -> None:
    model, building = open_house
    assert building.schema == "IFC4" and building.unit_scale_m == pytest.approx(0.001)
    assert Counter(c.ifc_class for c in building.components) == _component_counts(model, ("IfcDoor", "IfcWindow"))
    assert Counter(c.ifc_class for c in building.components) == {"IfcDoor": 1, "IfcWindow": 5}
    door = next(c for c in building.components if c.ifc_class == "IfcDoor")
    _check_against_own_geometry(model, door)
    # The door is in the east wall (x from 4.64 to 5 m) of a house spanning x -5 .. 5 m: it faces -x, inward.
    np.testing.assert_allclose(door.position, [4.8, 1.6, 0.0], atol=0.01)
    assert _angle_deg(door.normal, np.array([-1.0, 0.0, 0.0])) < NORMAL_TOL_DEG
    assert (door.width_m, door.height_m) == (pytest.approx(1.0, abs=0.01), pytest.approx(2.2, abs=0.01))
    storey = model.by_type("IfcBuildingStorey")[0]
    assert [s.guid for s in building.storeys] == [storey.GlobalId] and door.storey == storey.GlobalId  # no Name
    for window in (c for c in building.components if c.ifc_class == "IfcWindow"):  # members and plates, no body
        vertices = _own_vertices(model, model.by_guid(window.guid))
        assert window.position[2] == pytest.approx(vertices[:, 2].min(), abs=0.01)
        assert window.height_m == pytest.approx(np.ptp(vertices[:, 2]), abs=0.01)
        # In the south (y = 0) or west (x = -4.82) wall of a house around (0, 2.5): axis-aligned, facing in.
        assert np.abs(window.normal).max() > np.cos(np.radians(NORMAL_TOL_DEG))
        assert window.normal[:2] @ (np.array([0.0, 2.5]) - window.position[:2]) > 0


def _check_sample_flat(building: Building, truth: dict) -> None:
    assert building.schema == "IFC4" and building.unit_scale_m == pytest.approx(truth["unit_scale_m"])
    assert [(s.guid, s.name, s.elevation_m) for s in building.storeys] == [
        (s["guid"], s["name"], pytest.approx(s["elevation_m"])) for s in truth["storeys"]
    ]
    assert {c.guid for c in building.components} == set(truth["components"])
    names = {guid: w["name"] for guid, w in truth["walls"].items()}
    for c in building.components:
        expected = truth["components"][c.guid]
        assert (c.ifc_class, c.name, c.storey) == (expected["ifc_class"], expected["name"], expected["storey"])
        assert np.linalg.norm(c.position - expected["position"]) < POSITION_TOL_M, expected["name"]
        assert _angle_deg(c.normal, np.array(expected["normal"])) < NORMAL_TOL_DEG, expected["name"]
        assert c.normal[2] == 0.0
        sizes = (c.width_m, c.height_m, c.depth_m)
        assert sizes == pytest.approx((expected["width"], expected["height"], expected["depth"]), abs=0.01)
        assert names[c.host_guid] == expected["host"]


def test_sample_flat_in_millimetres_matches_its_truth(tmp_path: Path) -> None:
    truth = write_sample_flat(tmp_path / "flat.ifc")
    building = read_ifc(tmp_path / "flat.ifc")
    _check_sample_flat(building, truth)
    assert Counter(c.ifc_class for c in building.components) == {
        "IfcDoor": 4, "IfcWindow": 3, "IfcSwitchingDevice": 3, "IfcOutlet": 3, "IfcElectricDistributionBoard": 1,
    }  # fmt: skip
    slanted = next(c for c in building.components if c.name == "Study door")
    assert _angle_deg(slanted.normal, np.array([np.cos(np.radians(-60)), np.sin(np.radians(-60)), 0])) < 0.1
    assert building.warnings == []
    assert all(e.storey == "Flat" for e in building.elements)


def test_sample_flat_in_feet_gives_the_same_metres(tmp_path: Path) -> None:
    truth = write_sample_flat(tmp_path / "flat-ft.ifc", length_unit="FOOT")
    assert truth["unit_scale_m"] == pytest.approx(0.3048)
    _check_sample_flat(read_ifc(tmp_path / "flat-ft.ifc"), truth)


def test_shipped_sample_flat_is_the_generators_output(tmp_path: Path) -> None:
    truth = write_sample_flat(tmp_path / "sample-flat.ifc")
    _check_sample_flat(read_ifc(REPO / "examples" / "sample-flat.ifc"), truth)


def test_classes_limit_elements_and_components_but_not_their_orientation(tmp_path: Path) -> None:
    truth = write_sample_flat(tmp_path / "flat.ifc")
    calls: list[tuple[int, int]] = []
    doors = read_ifc(tmp_path / "flat.ifc", classes=["IfcDoor"], progress=lambda d, t: calls.append((d, t)))
    assert {e.ifc_class for e in doors.elements} == {c.ifc_class for c in doors.components} == {"IfcDoor"}
    assert len(doors.components) == 4
    _check_sample_flat(doors, {**truth, "components": {g: t for g, t in truth["components"].items()
                                                       if t["ifc_class"] == "IfcDoor"}})  # fmt: skip
    done = [d for d, _ in calls]
    assert done == sorted(done) and calls[-1][0] == calls[-1][1] == 4 + 7  # doors and the walls they orient by
    flow = read_ifc(tmp_path / "flat.ifc", classes=["IfcFlowController"])  # switches and the board, IFC4
    assert Counter(c.ifc_class for c in flow.components) == {"IfcSwitchingDevice": 3, "IfcElectricDistributionBoard": 1}


def test_items_without_any_wall_take_their_own_footprints_axis(tmp_path: Path) -> None:
    truth = write_sample_flat(tmp_path / "flat.ifc")
    model = ifcopenshell.open(str(tmp_path / "flat.ifc"))
    for wall in model.by_type("IfcWall"):
        ifcopenshell.api.root.remove_product(model, product=wall)
    model.write(str(tmp_path / "no-walls.ifc"))
    building = read_ifc(tmp_path / "no-walls.ifc")
    assert len(building.components) == 14 and building.warnings == []
    for c in building.components:
        expected = truth["components"][c.guid]
        assert c.host_guid is None and c.normal[2] == 0.0
        assert abs(c.normal @ expected["normal"]) > np.cos(np.radians(NORMAL_TOL_DEG))  # the axis; no wall, no side
        assert np.linalg.norm(c.position - expected["position"]) < POSITION_TOL_M


def test_elements_come_in_the_files_order_whatever_the_threads(tmp_path: Path) -> None:
    write_sample_flat(tmp_path / "flat.ifc")
    model = ifcopenshell.open(str(tmp_path / "flat.ifc"))
    in_file = [p.GlobalId for p in sorted(model.by_type("IfcProduct"), key=lambda p: p.id())]
    for threads in (1, 2):
        guids = [e.guid for e in read_ifc(tmp_path / "flat.ifc", threads=threads).elements]
        assert guids == [g for g in in_file if g in set(guids)]
