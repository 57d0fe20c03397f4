"""A building's import cache: one folder per model with its meshes (npz) and everything else (json).

Maps, the 3D scene and goal points load this instead of parsing the IFC file again. `save_building` writes
both files under temporary names and renames them into place, the json last, so a folder either holds a whole
cache or none (`load_building` then raises FileNotFoundError).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from app.bim.building import Building, Component, Element, Storey

FORMAT = "insitu-building/1"
MESHES, SUMMARY = "meshes.npz", "building.json"


def _component_fields(component: Component) -> dict[str, Any]:
    fields = asdict(component)
    fields["position"] = component.position.tolist()
    fields["normal"] = component.normal.tolist()
    return fields


def save_building(building: Building, directory: str | os.PathLike[str]) -> None:
    """Write the cache of `building` into `directory` (created if missing), replacing any cache there."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    elements = building.elements
    vertex_counts = [len(e.vertices) for e in elements]
    face_counts = [len(e.faces) for e in elements]
    with (directory / f".{MESHES}.tmp").open("wb") as handle:
        np.savez_compressed(
            handle,
            vertices=np.concatenate([e.vertices for e in elements]) if elements else np.zeros((0, 3)),
            faces=np.concatenate([e.faces for e in elements]).astype(np.int32)
            if elements
            else np.zeros((0, 3), np.int32),
            vertex_counts=np.asarray(vertex_counts, dtype=np.int64),
            face_counts=np.asarray(face_counts, dtype=np.int64),
        )
    summary = {
        "format": FORMAT,
        "schema": building.schema,
        "unit_scale_m": building.unit_scale_m,
        "storeys": [asdict(s) for s in building.storeys],
        "elements": [
            {"guid": e.guid, "ifc_class": e.ifc_class, "name": e.name, "type_name": e.type_name, "storey": e.storey}
            for e in elements
        ],
        "components": [_component_fields(c) for c in building.components],
        "warnings": building.warnings,
    }
    (directory / f".{SUMMARY}.tmp").write_text(json.dumps(summary))
    (directory / SUMMARY).unlink(missing_ok=True)  # no moment where a new json describes old meshes
    os.replace(directory / f".{MESHES}.tmp", directory / MESHES)
    os.replace(directory / f".{SUMMARY}.tmp", directory / SUMMARY)


def load_building(directory: str | os.PathLike[str]) -> Building:
    """Read a cache written by `save_building`."""
    directory = Path(directory)
    summary = json.loads((directory / SUMMARY).read_text())
    if summary.get("format") != FORMAT:
        raise FileNotFoundError(f"{directory / SUMMARY}: not an {FORMAT} cache")
    with np.load(directory / MESHES) as meshes:
        vertices = np.split(meshes["vertices"], np.cumsum(meshes["vertex_counts"])[:-1])
        faces = np.split(meshes["faces"], np.cumsum(meshes["face_counts"])[:-1])
    elements = [
        Element(vertices=v, faces=f, **fields)
        for fields, v, f in zip(summary["elements"], vertices, faces, strict=True)
    ]
    components = [
        Component(**{**fields, "position": np.asarray(fields["position"]), "normal": np.asarray(fields["normal"])})
        for fields in summary["components"]
    ]
    return Building(
        schema=summary["schema"],
        unit_scale_m=summary["unit_scale_m"],
        storeys=[Storey(**s) for s in summary["storeys"]],
        elements=elements,
        components=components,
        warnings=summary["warnings"],
    )
