"""The import's cache (save/load), the plan shapes of its elements, and `insitu bim components --json`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.bim.building import Building
from app.bim.ifc import element_footprint, element_obb, load_building, read_ifc, save_building
from app.bim.sample_flat import OUTER_M, STOREY_ELEVATION_M, WALL_HEIGHT_M, write_sample_flat
from app.cli import main


@pytest.fixture(scope="module")
def flat(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, Building]:
    path = tmp_path_factory.mktemp("flat") / "flat.ifc"
    truth = write_sample_flat(path)
    return path, truth, read_ifc(path)


def test_cache_round_trip_is_exact(tmp_path: Path, flat: tuple[Path, dict, Building]) -> None:
    _, _, building = flat
    save_building(building, tmp_path / "cache")
    loaded = load_building(tmp_path / "cache")
    assert (loaded.schema, loaded.unit_scale_m, loaded.storeys) == (
        building.schema,
        building.unit_scale_m,
        building.storeys,
    )
    assert len(loaded.elements) == len(building.elements) == 22
    for a, b in zip(loaded.elements, building.elements, strict=True):
        assert (a.guid, a.ifc_class, a.name, a.type_name, a.storey) == (
            b.guid,
            b.ifc_class,
            b.name,
            b.type_name,
            b.storey,
        )
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
    for a, b in zip(loaded.components, building.components, strict=True):
        assert (a.guid, a.host_guid, a.width_m, a.depth_m) == (b.guid, b.host_guid, b.width_m, b.depth_m)
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.normal, b.normal)
    save_building(building, tmp_path / "cache")  # replacing a cache leaves no temporary files behind
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["building.json", "meshes.npz"]
    with pytest.raises(FileNotFoundError):
        load_building(tmp_path / "none")


def test_wall_boxes_and_footprints_are_the_walls_drawn(flat: tuple[Path, dict, Building]) -> None:
    _, truth, building = flat
    for element in building.elements:
        if element.guid not in truth["walls"]:
            continue
        wall = truth["walls"][element.guid]
        length = float(np.linalg.norm(np.subtract(wall["end"], wall["start"])))
        box = element_obb(element)
        assert len(box) == 1
        assert sorted(2 * box.half_extents_m[0]) == pytest.approx(sorted([length, wall["thickness"], WALL_HEIGHT_M]))
        centre = [*np.add(wall["start"], wall["end"]) / 2, STOREY_ELEVATION_M + WALL_HEIGHT_M / 2]
        np.testing.assert_allclose(box.centres_m[0], centre, atol=1e-6)
        assert box.R[0, :, 2] == pytest.approx([0, 0, 1])  # upright
        footprint = element_footprint(element)
        assert footprint.area == pytest.approx(length * wall["thickness"], rel=1e-6)
        assert footprint.is_valid
    slab = next(e for e in building.elements if e.ifc_class == "IfcSlab")
    assert element_footprint(slab).area == pytest.approx((10 + OUTER_M) * (8 + OUTER_M))


def test_cli_components_json_is_the_documented_shape(flat: tuple[Path, dict, Building], capsys) -> None:
    path, truth, _ = flat
    assert main(["bim", "components", str(path), "--classes", "IfcDoor,IfcWindow", "--json", "--progress"]) == 0
    out, err = capsys.readouterr()
    document = json.loads(out)
    assert list(document) == ["schema", "unit_scale_m", "storeys", "components"]
    assert (document["schema"], document["unit_scale_m"]) == ("IFC4", 0.001)
    assert document["storeys"] == [{"guid": truth["storeys"][0]["guid"], "name": "Flat", "elevation_m": 3.0}]
    assert len(document["components"]) == 7 and "14/14 elements" in err  # doors, windows and the walls they orient by
    for item in document["components"]:
        assert list(item) == ["guid", "ifc_class", "name", "storey", "position", "width", "height", "depth", "normal"]
        expected = truth["components"][item["guid"]]
        assert item["ifc_class"] in ("IfcDoor", "IfcWindow") and item["ifc_class"] == expected["ifc_class"]
        np.testing.assert_allclose(item["position"], expected["position"], atol=1e-6)
        np.testing.assert_allclose(item["normal"], expected["normal"], atol=1e-6)
        assert item["normal"][2] == 0.0
        assert (item["width"], item["height"], item["depth"]) == pytest.approx(
            (expected["width"], expected["height"], expected["depth"])
        )
