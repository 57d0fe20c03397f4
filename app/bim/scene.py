"""The building as a 3D scene: one binary glTF 2.0 (GLB) for the dashboard's viewer and the simulator.

One node per element, named by its GUID, with ``extras`` ``{"ifc_class", "name", "storey"}`` so a viewer
can pick an element and find it in the BIM; one PBR material per IFC class (walls light grey, doors wood,
windows translucent blue glass, ...). Meshes are IfcOpenShell's triangulation as the import cached it.

glTF is Y-up (+Y up, +Z towards the viewer, right-handed); the building frame is Z-up. Vertices are written
as ``p_gltf = R_gltf_building @ p_building`` with ``R_gltf_building = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]``
(a quarter turn about x: building x stays x, building z becomes glTF y, building y becomes glTF -z), in
metres, so the file needs no node transform and every glTF viewer shows the building upright.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np
import trimesh

from app.bim.building import Building
from app.core.problems import InputError

R_GLTF_BUILDING = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Rotation from the Z-up building frame to glTF's Y-up frame."""

CLASS_COLOURS: dict[str, tuple[int, int, int, int]] = {
    "IfcWall": (225, 222, 215, 255),
    "IfcWallStandardCase": (225, 222, 215, 255),
    "IfcSlab": (170, 170, 165, 255),
    "IfcRoof": (150, 70, 60, 255),
    "IfcCovering": (200, 195, 185, 255),
    "IfcColumn": (190, 190, 190, 255),
    "IfcBeam": (160, 160, 170, 255),
    "IfcMember": (160, 130, 100, 255),
    "IfcPlate": (180, 190, 200, 255),
    "IfcDoor": (150, 105, 60, 255),
    "IfcDoorStandardCase": (150, 105, 60, 255),
    "IfcWindow": (120, 170, 220, 110),
    "IfcWindowStandardCase": (120, 170, 220, 110),
    "IfcStair": (180, 170, 150, 255),
    "IfcStairFlight": (180, 170, 150, 255),
    "IfcRailing": (90, 90, 95, 255),
    "IfcFurnishingElement": (120, 140, 110, 255),
    "IfcFooting": (140, 140, 135, 255),
    "IfcSwitchingDevice": (245, 245, 240, 255),
    "IfcOutlet": (245, 245, 240, 255),
    "IfcElectricDistributionBoard": (120, 125, 130, 255),
    "IfcSpace": (140, 200, 140, 40),
}
DEFAULT_COLOUR = (200, 200, 200, 255)


def building_glb(building: Building, *, classes: Collection[str] | None = None) -> bytes:
    """The building's elements (or only those of ``classes``, exact IFC class names) as GLB bytes."""
    wanted = set(classes) if classes is not None else None
    scene = trimesh.Scene()
    materials: dict[str, trimesh.visual.material.PBRMaterial] = {}
    for element in building.elements:
        if (wanted is not None and element.ifc_class not in wanted) or not len(element.faces):
            continue
        if element.ifc_class not in materials:
            rgba = CLASS_COLOURS.get(element.ifc_class, DEFAULT_COLOUR)
            materials[element.ifc_class] = trimesh.visual.material.PBRMaterial(
                name=element.ifc_class,
                baseColorFactor=rgba,
                metallicFactor=0.0,
                roughnessFactor=0.9,
                alphaMode="BLEND" if rgba[3] < 255 else "OPAQUE",
                doubleSided=True,
            )
        mesh = trimesh.Trimesh(element.vertices @ R_GLTF_BUILDING.T, element.faces, process=False)
        mesh.visual = trimesh.visual.TextureVisuals(material=materials[element.ifc_class])
        extras = {"ifc_class": element.ifc_class, "name": element.name, "storey": element.storey}
        scene.add_geometry(mesh, node_name=element.guid, geom_name=element.guid, metadata=extras)
    if not scene.geometry:
        raise InputError.at("Empty scene", "no element with geometry matches", "classes")
    return scene.export(file_type="glb")
