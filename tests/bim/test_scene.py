"""The building as GLB: loads back in trimesh with one named node per element, its extras and its bounds."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh

from app.bim.scene import R_GLTF_BUILDING, building_glb
from app.core.problems import InputError
from tests.bim.synthetic import wall_with_door


def gltf_json(glb: bytes) -> dict:
    """The JSON chunk of a GLB file (glTF 2.0 binary container: 12-byte header, then chunks)."""
    magic, version, _ = struct.unpack_from("<4sII", glb, 0)
    assert (magic, version) == (b"glTF", 2)
    length, kind = struct.unpack_from("<I4s", glb, 12)
    assert kind == b"JSON"
    return json.loads(glb[20 : 20 + length])


def test_the_glb_holds_every_element_as_a_named_node_with_its_bounds() -> None:
    building = wall_with_door()
    glb = building_glb(building)
    scene = trimesh.load(io.BytesIO(glb), file_type="glb")
    assert sorted(scene.graph.nodes_geometry) == sorted(e.guid for e in building.elements)
    for element in building.elements:
        mesh = scene.geometry[scene.graph[element.guid][1]]
        # Z-up building frame to Y-up glTF: building (x, y, z) is glTF (x, z, -y).
        x, y, z = element.vertices.T
        expected = np.c_[x, z, -y]
        assert np.allclose(np.sort(mesh.bounds, axis=0), np.sort([expected.min(0), expected.max(0)], axis=0))
    every = np.concatenate([e.vertices for e in building.elements]) @ R_GLTF_BUILDING.T
    assert np.allclose(scene.bounds, [every.min(0), every.max(0)])
    assert scene.bounds[1][1] == pytest.approx(2.7)  # the walls' top is glTF's +y


def test_nodes_carry_class_name_and_storey_and_classes_filter() -> None:
    building = wall_with_door()
    tree = gltf_json(building_glb(building))
    nodes = {n["name"]: n for n in tree["nodes"] if "mesh" in n}
    assert nodes["door"]["extras"] == {"ifc_class": "IfcDoor", "name": "door", "storey": "Ground"}
    colours = {m["name"]: m["pbrMetallicRoughness"]["baseColorFactor"] for m in tree["materials"]}
    assert colours["IfcDoor"] != colours["IfcWall"] and len(colours) == 4  # wall, door, switch, slab
    only = gltf_json(building_glb(building, classes={"IfcDoor", "IfcSwitchingDevice"}))
    assert sorted(n["name"] for n in only["nodes"] if "mesh" in n) == ["door", "switch"]
    with pytest.raises(InputError):
        building_glb(building, classes={"IfcRoof"})


def test_the_sample_flat_loads_back_with_every_element_and_its_extent() -> None:
    from app.bim.ifc import read_ifc

    building = read_ifc(Path(__file__).resolve().parents[2] / "examples" / "sample-flat.ifc")
    solid = [e for e in building.elements if len(e.faces)]
    scene = trimesh.load(io.BytesIO(building_glb(building)), file_type="glb")
    assert len(scene.graph.nodes_geometry) == len(solid)
    every = np.concatenate([e.vertices for e in solid]) @ R_GLTF_BUILDING.T
    assert np.allclose(scene.bounds, [every.min(0), every.max(0)], atol=1e-6)
    tree = gltf_json(building_glb(building))
    assert {n["extras"]["ifc_class"] for n in tree["nodes"] if "mesh" in n} == {e.ifc_class for e in solid}
