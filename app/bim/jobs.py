"""The IFC import job (``bim_import``): a stored IFC file in, the model's summary and components out.

Parameters: ``bim_model_id``, ``ifc_path`` and ``building_dir`` (absolute, under the shared data dir). The run
reads the file in one pass of the geometry iterator (progress: elements done / total), caches the ``Building``
in ``building_dir`` for maps, the scene and goal points, and returns the summary and one row per element. The
store writes them in the transaction that marks the job done, so a model is imported whole or not at all; the
rows travel in the result to the store only and are not kept on the job.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np
from sqlalchemy.ext.asyncio import AsyncSession

from app.bim.building import Building, Component, Element
from app.bim.cache import save_building
from app.bim.ifc import read_ifc
from app.bim.models import CLASS_LENGTH, GUID_LENGTH, NAME_LENGTH, STOREY_LENGTH
from app.bim.plan_shapes import element_footprint, element_obb
from app.bim.service import BIM_IMPORT, store_import
from app.jobs.kinds import JobKind, Progress, register_job_kind
from app.jobs.models import Job

MAX_WARNINGS = 200  # warnings kept in the summary; the count says how many there were
FOOTPRINT_TOLERANCE_M = 0.001  # footprints are simplified to this (the union of triangles has many corners)


def _cut(text: str | None, length: int) -> str | None:
    return None if text is None else text[:length]


def _obb(element: Element) -> dict[str, Any]:
    box = element_obb(element)
    return {
        "centre_m": box.centres_m[0].round(4).tolist(),
        "R": box.R[0].round(6).tolist(),
        "half_extents_m": box.half_extents_m[0].round(4).tolist(),
    }


def _footprint(element: Element) -> list[list[list[float]]]:
    """The footprint's polygons, each its outer ring (metres, to the millimetre)."""
    footprint = element_footprint(element).simplify(FOOTPRINT_TOLERANCE_M)
    polygons = getattr(footprint, "geoms", [footprint])
    return [np.asarray(p.exterior.coords).round(4).tolist() for p in polygons if not p.is_empty]


def component_row(element: Element, component: Component | None) -> dict[str, Any]:
    """The ``bim_components`` row of one element (and its measurements when it is a component)."""
    row: dict[str, Any] = {
        "guid": element.guid[:GUID_LENGTH],
        "ifc_class": element.ifc_class[:CLASS_LENGTH],
        "name": element.name[:NAME_LENGTH],
        "type_name": _cut(element.type_name, NAME_LENGTH),
        "storey": _cut(element.storey, STOREY_LENGTH),
        "obb": _obb(element),
        "footprint": _footprint(element),
        "position": None,
        "width_m": None,
        "height_m": None,
        "depth_m": None,
        "normal": None,
        "host_guid": None,
    }
    if component is not None:
        row |= {
            "position": component.position.tolist(),
            "width_m": component.width_m,
            "height_m": component.height_m,
            "depth_m": component.depth_m,
            "normal": component.normal.tolist(),
            "host_guid": _cut(component.host_guid, GUID_LENGTH),
        }
    return row


def summary_of(building: Building, rows: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "schema": building.schema,
        "unit_scale_m": building.unit_scale_m,
        "storeys": [{"guid": s.guid, "name": s.name, "elevation_m": s.elevation_m} for s in building.storeys],
        "elements": len(rows),
        "counts": dict(sorted(Counter(r["ifc_class"] for r in rows).items())),
        "components": dict(sorted(Counter(c.ifc_class for c in building.components).items())),
        "warnings": building.warnings[:MAX_WARNINGS],
        "warnings_total": len(building.warnings),
    }


def _finite(element: Element) -> bool:
    return len(element.vertices) > 0 and bool(np.isfinite(element.vertices).all())


def rows_of(building: Building) -> list[dict[str, Any]]:
    """One row per element with usable geometry, once per GUID (a hostile file may repeat one)."""
    components = {c.guid: c for c in building.components}
    rows: dict[str, dict[str, Any]] = {}
    for element in building.elements:
        guid = element.guid[:GUID_LENGTH]
        if guid in rows or not _finite(element):
            building.warnings.append(
                {
                    "guid": element.guid,
                    "ifc_class": element.ifc_class,
                    "message": "repeated GUID or no usable geometry; left out",
                }
            )
            continue
        rows[guid] = component_row(element, components.get(element.guid))
    return list(rows.values())


def run_import(params: dict[str, Any], progress: Progress) -> dict[str, Any]:
    """Read the IFC file, cache its Building, and build the rows (CPU work, no database)."""
    building = read_ifc(params["ifc_path"], progress=lambda done, total: progress(0.95 * done / max(total, 1)))
    rows = rows_of(building)
    save_building(building, params["building_dir"])  # whole or not at all: files written aside, then moved in
    return {"bim_model_id": params["bim_model_id"], "summary": summary_of(building, rows), "components": rows}


async def store_model(session: AsyncSession, job: Job, result: dict[str, Any]) -> None:
    """The summary and every component, in the job's finishing transaction; the job keeps the summary only."""
    await store_import(session, result["bim_model_id"], result["summary"], result["components"])
    job.result = {"bim_model_id": result["bim_model_id"], "summary": result["summary"]}


register_job_kind(JobKind(BIM_IMPORT, run_import, store_model))
