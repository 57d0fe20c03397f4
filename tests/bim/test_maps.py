"""Occupancy maps against analytic footprints, and the ROS map_server files they are written to."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import shapely
import trimesh
import yaml
from scipy.ndimage import binary_dilation
from shapely.geometry import Polygon
from shapely.geometry import box as rectangle

from app.bim.building import Building, Element, Storey
from app.bim.maps import (
    DOOR_CLASSES,
    ROBOT_HEIGHT_M,
    map_png,
    occupancy_grid,
    read_ros_map,
    stairwells,
    standing_in,
    write_ros_map,
)
from app.cli import main
from app.core.problems import InputError
from app.navigation.grid import OccupancyGrid
from tests.bim.imported import imported
from tests.bim.synthetic import box, wall_with_door
from tests.conftest import require_service


def expected_cells(grid: OccupancyGrid, footprint: Polygon) -> tuple[np.ndarray, np.ndarray]:
    """Cells whose centre lies in the footprint, and cells whose square overlaps it at all. Only the cells
    within one cell of the footprint's bounds are tested: no other can overlap it."""
    inside, touched = np.zeros(grid.shape, bool), np.zeros(grid.shape, bool)
    if footprint.is_empty:
        return inside, touched
    ox, oy = grid.origin_xy
    r = grid.resolution_m
    x0, y0, x1, y1 = footprint.bounds
    low = np.floor((np.array([y0, x0]) - (oy, ox)) / r).astype(int) - 1
    high = np.floor((np.array([y1, x1]) - (oy, ox)) / r).astype(int) + 2
    (i0, j0), (i1, j1) = np.maximum(low, 0), np.minimum(high, grid.shape)
    i, j = np.mgrid[i0:i1, j0:j1]
    cells = shapely.box(ox + j * r, oy + i * r, ox + (j + 1) * r, oy + (i + 1) * r)
    centres = shapely.points(ox + (j + 0.5) * r, oy + (i + 0.5) * r)
    inside[i0:i1, j0:j1] = shapely.contains(footprint, centres)
    touched[i0:i1, j0:j1] = shapely.area(shapely.intersection(cells, footprint)) > 0
    return inside, touched


def assert_within_one_cell(grid: OccupancyGrid, expected: tuple[np.ndarray, np.ndarray]) -> None:
    """Every cell whose centre is in the footprint is occupied, and every occupied cell is at most one cell
    from one that the footprint overlaps."""
    inside, touched = expected
    missing = inside & ~grid.occupied
    assert not missing.any(), f"{missing.sum()} cells of the footprint are free"
    stray = grid.occupied & ~binary_dilation(touched, np.ones((3, 3), bool))
    assert not stray.any(), f"{stray.sum()} occupied cells lie beyond one cell of the footprint"


def one_storey(*elements: Element) -> Building:
    return Building("IFC4", 1.0, [Storey("g", "Ground", 0.0), Storey("u", "Upper", 3.0)], list(elements), [])


def test_a_box_wall_gives_its_footprint_cells() -> None:
    grid = occupancy_grid(one_storey(box("w", (1.0, 0.0, 0.0), (1.2, 3.0, 2.7))), "Ground", resolution_m=0.05)
    assert grid.origin_xy == pytest.approx((0.5, -0.5))  # extent - 0.5 m margin, on multiples of 5 cm
    assert_within_one_cell(grid, expected_cells(grid, rectangle(1.0, 0.0, 1.2, 3.0)))
    # Across the wall: 4 cells of 5 cm (the face at 1.2 m lies on a cell edge and may mark one more).
    assert 4 <= grid.occupied[30].sum() <= 5


def test_a_rotated_wall_and_a_round_column_give_their_footprints() -> None:
    angle = np.radians(30.0)
    R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    wall = box("w", (0.0, -0.1, 0.0), (4.0, 0.1, 2.7))
    wall.vertices = wall.vertices @ R.T + [1.0, 2.0, 0.0]
    # A 16-sided column, fan-triangulated top and bottom: a closed mesh that is not a box.
    n = 16
    ring = np.c_[0.3 * np.cos(np.arange(n) * 2 * np.pi / n) + 5.0, 0.3 * np.sin(np.arange(n) * 2 * np.pi / n) + 1.0]
    vertices = np.r_[np.c_[ring, np.zeros(n)], np.c_[ring, np.full(n, 2.7)]]
    k = np.arange(n)
    sides = np.r_[np.c_[k, (k + 1) % n, n + k], np.c_[(k + 1) % n, n + (k + 1) % n, n + k]]
    caps = np.r_[np.c_[np.zeros(n - 2), k[2:], k[1:-1]], np.c_[np.full(n - 2, n), n + k[1:-1], n + k[2:]]]
    column = Element("c", "IfcColumn", "c", None, "Ground", vertices, np.r_[sides, caps].astype(np.int32))
    grid = occupancy_grid(one_storey(wall, column), "Ground", resolution_m=0.05)
    wall_footprint = Polygon(wall.vertices[[0, 1, 3, 2], :2])
    assert_within_one_cell(grid, expected_cells(grid, wall_footprint.union(Polygon(ring))))


def test_the_band_keeps_low_obstacles_and_drops_what_the_robot_passes_under() -> None:
    building = one_storey(
        box("kerb", (1.0, 1.0, 0.0), (2.0, 1.5, 0.1)),  # 10 cm high: in the map
        box("beam", (0.0, 3.0, ROBOT_HEIGHT_M + 0.2), (4.0, 3.3, 2.7), "IfcBeam"),  # above the robot
        box("table", (3.0, 0.5, 0.7), (3.6, 1.1, 0.75), "IfcFurnishingElement"),  # a top in the band
        box("finish", (0.0, 0.0, 0.0), (4.0, 4.0, 0.03), "IfcCovering"),  # below the band
        box("upstairs", (0.0, 2.0, 3.0), (4.0, 2.2, 5.7), storey="Upper"),
        box("unplaced", (0.5, 2.5, 0.0), (0.8, 2.8, 1.0), storey=None),  # no storey, reaches the band
        box("roof-thing", (2.5, 2.5, 4.0), (2.8, 2.8, 5.0), storey=None),  # no storey, above it
        box("space", (0.0, 0.0, 0.0), (4.0, 4.0, 2.7), "IfcSpace"),
        box("hole", (0.0, 0.0, 0.0), (4.0, 4.0, 2.7), "IfcOpeningElement"),
    )
    grid = occupancy_grid(building, "Ground", resolution_m=0.05)
    footprint = shapely.union_all(
        [rectangle(1.0, 1.0, 2.0, 1.5), rectangle(3.0, 0.5, 3.6, 1.1), rectangle(0.5, 2.5, 0.8, 2.8)]
    )
    assert_within_one_cell(grid, expected_cells(grid, footprint))
    upper = occupancy_grid(building, "Upper", resolution_m=0.05)
    upstairs = shapely.union_all([rectangle(0.0, 2.0, 4.0, 2.2), rectangle(2.5, 2.5, 2.8, 2.8)])
    assert_within_one_cell(upper, expected_cells(upper, upstairs))


def test_elements_of_other_storeys_that_stand_in_the_band_are_in_its_map() -> None:
    """An IFC holds an element in the storey it starts on: a wall of the storey below that rises through the
    band, and what the storey above hangs down into it, are obstacles all the same, and so is the stairwell
    of a flight that comes up to the floor; a wall or a slab that stays out of the band is not."""
    storeys = [Storey("g", "Ground", 0.0), Storey("u", "Upper", 3.0), Storey("r", "Roof", 6.0)]
    elements = [
        box("upper-wall", (0.0, 0.0, 3.0), (0.2, 4.0, 5.7), storey="Upper"),
        box("rising", (1.0, 0.0, 0.0), (1.2, 3.0, 6.0)),  # Ground's, up to the roof
        box("stopping", (2.0, 0.0, 0.0), (2.2, 3.0, 2.9)),  # Ground's, under Upper's floor
        box("flight", (3.0, 0.0, 0.0), (4.0, 3.0, 2.85), "IfcStairFlight"),  # Ground's, a riser under Upper's floor
        box("hanging", (0.5, 3.5, 3.6), (4.0, 3.7, 6.0), "IfcBeam", "Roof"),  # down into Upper's band
        box("overhead", (0.5, 2.0, 4.2), (4.0, 2.2, 6.0), "IfcBeam", "Roof"),  # over the robot
        box("landing", (4.5, 0.0, 3.5), (5.5, 1.0, 3.6), "IfcSlab", "Roof"),  # a slab in Upper's band
        box("upper-floor", (0.0, 0.0, 2.8), (5.5, 4.0, 3.0), "IfcSlab", "Upper"),  # under it
    ]
    building = Building("IFC4", 1.0, storeys, elements, [])
    upper = occupancy_grid(building, "Upper", resolution_m=0.05)
    counted = shapely.union_all(
        [
            rectangle(0.0, 0.0, 0.2, 4.0),
            rectangle(1.0, 0.0, 1.2, 3.0),
            rectangle(0.5, 3.5, 4.0, 3.7),
            rectangle(4.5, 0.0, 5.5, 1.0),
            rectangle(3.0, 0.0, 4.0, 3.0),
        ]
    )
    assert_within_one_cell(upper, expected_cells(upper, counted))
    assert [e.guid for e in stairwells(building, "Upper")] == ["flight"] and not stairwells(building, "Ground")
    assert [e.guid for e in standing_in(building, "Upper", (0.05, ROBOT_HEIGHT_M))] == [
        "upper-wall",
        "rising",
        "hanging",
        "landing",
        "upper-floor",
    ]
    # The storey's own elements are taken as before: the Ground map holds its walls and the flight's lower
    # steps, and nothing of the storeys above.
    ground = occupancy_grid(building, "Ground", resolution_m=0.05)
    own = shapely.union_all(
        [rectangle(1.0, 0.0, 1.2, 3.0), rectangle(2.0, 0.0, 2.2, 3.0), rectangle(3.0, 0.0, 4.0, 3.0)]
    )
    assert_within_one_cell(ground, expected_cells(ground, own))


def test_open_doors_leave_the_opening_free_and_closed_ones_fill_it() -> None:
    building = wall_with_door(y0=3.0, door_x=(2.0, 2.9))
    opened = occupancy_grid(building, "Ground", resolution_m=0.05)
    closed = occupancy_grid(building, "Ground", resolution_m=0.05, doors="closed")
    (row, c0), (_, c1) = opened.cell_of(np.array([[1.5, 3.1], [3.5, 3.1]]))  # across the wall, around the door
    assert (~opened.occupied[row, c0:c1]).sum() * 0.05 == pytest.approx(0.9, abs=0.051)  # the door's width
    assert closed.occupied[row, c0:c1].all()
    walls_and_leaf = [rectangle(0.0, 3.0, 2.0, 3.2), rectangle(2.9, 3.0, 6.0, 3.2), rectangle(2.0, 3.07, 2.9, 3.13)]
    assert_within_one_cell(closed, expected_cells(closed, shapely.union_all(walls_and_leaf)))
    assert_within_one_cell(opened, expected_cells(opened, shapely.union_all(walls_and_leaf[:2])))


def test_an_unknown_storey_is_named_with_the_known_ones() -> None:
    with pytest.raises(InputError) as caught:
        occupancy_grid(wall_with_door(), "Roof")
    assert "'Roof'" in str(caught.value) and "'Ground'" in str(caught.value) and "'Upper'" in str(caught.value)
    assert caught.value.problems[0].loc == ("storey",)
    with pytest.raises(InputError):
        occupancy_grid(wall_with_door(), "Ground", resolution_m=0.0)


def test_a_written_map_reads_back_identical_and_loads_as_ros_does(tmp_path) -> None:
    grid = occupancy_grid(wall_with_door(), "Ground", resolution_m=0.05)
    pgm, yml = write_ros_map(grid, tmp_path / "maps", "ground")
    spec = yaml.safe_load(yml.read_text())
    assert spec == {
        "image": "ground.pgm",
        "resolution": 0.05,
        "origin": [grid.origin_xy[0], grid.origin_xy[1], 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "mode": "trinary",
    }
    assert pgm.read_bytes().startswith(b"P5\n")
    image = cv2.imread(str(pgm), cv2.IMREAD_UNCHANGED)
    assert image.shape == grid.shape and set(np.unique(image)) == {0, 254}
    # map_server's first image row is the highest y: the wall (y 3.0-3.2) is near the top, the slab's edge
    # at y = -0.5 is the bottom, so the wall's row counted from the top is (top - 3.1) / resolution.
    top_y = grid.origin_xy[1] + grid.shape[0] * 0.05
    assert image[int((top_y - 3.1) / 0.05), int((1.0 - grid.origin_xy[0]) / 0.05)] == 0
    back = read_ros_map(yml)
    assert back.origin_xy == grid.origin_xy and back.resolution_m == grid.resolution_m
    assert np.array_equal(back.occupied, grid.occupied)
    assert np.array_equal(cv2.imdecode(np.frombuffer(map_png(grid), np.uint8), cv2.IMREAD_UNCHANGED), image)


def test_any_map_server_map_reads_by_its_thresholds(tmp_path) -> None:
    # A negated map with unknown cells, as a SLAM tool might save it: p = v / 255 with negate 1.
    image = np.array([[255, 0, 128], [200, 10, 166]], np.uint8)
    cv2.imwrite(str(tmp_path / "slam.png"), image)
    (tmp_path / "slam.yaml").write_text(
        "image: slam.png\nresolution: 0.1\norigin: [-1.0, 2.0, 0.0]\nnegate: 1\noccupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
    )
    grid = read_ros_map(tmp_path / "slam.yaml")
    # Row 0 of the grid is the image's last row; occupied where v / 255 > 0.65 (v >= 166).
    assert grid.occupied.tolist() == [[True, False, True], [True, False, False]]
    assert grid.origin_xy == (-1.0, 2.0) and grid.resolution_m == 0.1
    (tmp_path / "turned.yaml").write_text("image: slam.png\nresolution: 0.1\norigin: [0.0, 0.0, 0.5]\n")
    with pytest.raises(InputError):
        read_ros_map(tmp_path / "turned.yaml")


SHARED_IFC = Path(__file__).resolve().parents[3] / "shared" / "data" / "ifc"
MODELS = {
    "duplex": SHARED_IFC / "duplex.ifc",  # feet
    "open-house": SHARED_IFC / "IfcOpenHouse_IFC4.ifc",  # metres
    "sample-flat": Path(__file__).resolve().parents[2] / "examples" / "sample-flat.ifc",  # millimetres
}
WALLS = ("IfcWall", "IfcWallStandardCase")


@pytest.fixture(scope="module", params=sorted(MODELS))
def model(request: pytest.FixtureRequest) -> Building:
    path = MODELS[request.param]
    require_service(f"IFC model {path}", path.is_file())
    return imported(path)


def section_polygon(element: Element, height_m: float) -> shapely.Geometry:
    """The element's cross-section at one height, from its own mesh (trimesh's plane cut, polygonized)."""
    mesh = trimesh.Trimesh(element.vertices, element.faces, process=False)
    segments = trimesh.intersections.mesh_plane(mesh, [0.0, 0.0, 1.0], [0.0, 0.0, height_m])
    # Snapped to a micrometre: the ends of neighbouring segments then meet exactly and close their rings.
    noded = shapely.node(shapely.set_precision(shapely.multilinestrings(segments[:, :, :2]), 1e-6))
    return shapely.union_all(shapely.get_parts(shapely.polygonize(shapely.get_parts(noded))))


def test_walls_of_real_models_are_where_their_own_meshes_are(model: Building) -> None:
    checked = 0
    for storey in model.storeys:
        walls = [e for e in model.elements if e.storey == storey.name and e.ifc_class in WALLS]
        if not walls:
            continue
        grid = occupancy_grid(model, storey.name)
        for wall in walls:
            section = section_polygon(wall, storey.elevation_m + 0.5)  # inside the band
            if section.is_empty:
                continue  # a wall that starts higher (a parapet) or ends lower
            inside, touched = expected_cells(grid, section)
            assert grid.occupied[inside].all(), f"wall {wall.guid} on {storey.name}: cells of its section are free"
            assert touched.sum() > 0
            checked += 1
    assert checked >= 4


def test_duplex_level_2_holds_the_level_1_walls_and_railings_that_rise_into_it() -> None:
    """Duplex's Level 1 holds two partition walls up to the roof (one the host of Level 2 door ...SFK) and the
    stairs' four railings up to Level 2 + 1.1 m: on Level 2's map their sections are occupied (before, the
    map took a storey's own elements only: 11 % and 7 % of the walls' cells, where Level 2's own elements
    cross them, and none of the guard rails'); so are the stairwells between those rails and the outer walls."""
    require_service(f"IFC model {MODELS['duplex']}", MODELS["duplex"].is_file())
    duplex = imported(MODELS["duplex"])
    level = next(s for s in duplex.storeys if s.name == "Level 2")
    risen = [e for e in standing_in(duplex, level.name, (0.05, ROBOT_HEIGHT_M)) if e.storey != level.name]
    assert (
        sorted((e.ifc_class, e.storey) for e in risen)
        == [("IfcRailing", "Level 1")] * 4 + [("IfcWallStandardCase", "Level 1")] * 2
    )
    door = next(c for c in duplex.components if c.guid == "1hOSvn6df7F8_7GcBWlSFK")
    assert door.storey == level.name and door.host_guid in {e.guid for e in risen}
    grid = occupancy_grid(duplex, level.name)
    for element in risen:
        inside, touched = expected_cells(grid, section_polygon(element, level.elevation_m + 0.5))
        assert grid.occupied[inside].all() and grid.occupied[touched].mean() > 0.95, element.guid
    # The stairwells beside the guard rails: the two Level 1 flights end 5 cm under Level 2's floor.
    wells = stairwells(duplex, level.name)
    assert sorted((e.ifc_class, e.storey) for e in wells) == [("IfcStairFlight", "Level 1")] * 2
    for flight in wells:
        inside, _ = expected_cells(grid, shapely.MultiPoint(flight.vertices[:, :2]).convex_hull)
        assert inside.sum() > 1000 and grid.occupied[inside].all(), flight.guid


def test_open_doors_of_real_models_leave_a_gap_as_wide_as_the_door(model: Building) -> None:
    doors = [c for c in model.components if c.ifc_class in DOOR_CLASSES and c.storey]
    assert doors
    grids = {name: occupancy_grid(model, name) for name in {d.storey for d in doors}}
    for door in doors:
        grid = grids[door.storey]
        # Along the door's line through the wall, 1 cm steps: the free run around the door's centre.
        along = np.array([-door.normal[1], door.normal[0]])
        steps = np.arange(-300, 301) * 0.01
        cells = np.clip(grid.cell_of(door.position[:2] + steps[:, None] * along), 0, np.array(grid.shape) - 1)
        free = ~grid.occupied[cells[:, 0], cells[:, 1]]
        assert free[300], f"door {door.guid} on {door.storey} is blocked"
        blocked = np.flatnonzero(~free)
        left, right = blocked[blocked < 300], blocked[blocked > 300]
        run_m = ((right.min() if len(right) else 601) - (left.max() if len(left) else -1) - 1) * 0.01
        # The clear opening: the leaf's width, a little less than the door's overall width (frame, casing).
        assert run_m >= 0.7 * door.width_m, f"door {door.guid}: {run_m:.2f} m free of {door.width_m:.2f} m"
    closed = {name: occupancy_grid(model, name, doors="closed") for name in grids}
    assert sum(g.occupied.sum() for g in closed.values()) > sum(g.occupied.sum() for g in grids.values())


def test_the_map_command_writes_a_ros_map_of_a_storey(tmp_path, capsys) -> None:
    flat = MODELS["sample-flat"]
    assert (
        main(["bim", "map", str(flat), "--storey", "Flat", "--resolution", "0.1", "-o", str(tmp_path), "--json"]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    grid = read_ros_map(out["yaml"])
    assert (out["rows"], out["cols"]) == grid.shape and out["resolution_m"] == grid.resolution_m == 0.1
    assert Path(out["pgm"]).is_file() and grid.occupied.any()
    assert main(["bim", "map", str(flat), "--storey", "Attic", "-o", str(tmp_path / "no")]) == 2
    assert "'Attic'" in capsys.readouterr().err and not (tmp_path / "no").exists()
