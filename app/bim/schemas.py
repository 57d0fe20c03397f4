"""API types of BIM models, their components and checklists, and the checklist files tools export.

A checklist file is JSON (the body of ``POST /sites/{id}/checklists``, or only its ``items``, or a list of GUIDs)
or CSV with the columns ``guid[,inspect_for]`` (a header row is optional; several tasks in one cell are
separated by ``;``, ``|`` or spaces).
"""

from __future__ import annotations

import csv
import io
import json
from datetime import datetime
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import Field, TypeAdapter, ValidationError

from app.bim.models import GUID_LENGTH
from app.core.problems import InputError, InputProblem
from app.core.schemas import ROW_ID_MAX, ApiModel, FiniteFloat, OrmModel


class InspectFor(StrEnum):
    """What to inspect a component for: the second paper's six tasks."""

    installation = "installation"
    materials = "materials"
    module_gap = "module_gap"
    wall_defects = "wall_defects"
    tile_defects = "tile_defects"
    ppe = "ppe"


Task = Annotated[InspectFor, Field(strict=False)]  # JSON carries the values
ModelStatus = Literal["queued", "importing", "imported", "failed"]
Guid = Annotated[str, Field(min_length=1, max_length=GUID_LENGTH)]


class BimModelOut(OrmModel):
    id: int
    site_id: int
    filename: str
    sha256: str
    size_bytes: int
    ifc_schema: str | None
    status: ModelStatus = Field(description="queued, importing (the job runs), imported, or failed (see error)")
    progress: float = Field(description="elements done / total of the import, 0..1")
    error: str | None = Field(description="why the import failed; retry with POST /bim/{model_id}/import")
    job_id: int | None
    summary: dict[str, Any] = Field(
        description='once imported: {"schema", "unit_scale_m", "storeys", "counts", "components", "warnings"}'
    )
    created_at: datetime
    imported_at: datetime | None


class BimComponentOut(OrmModel):
    """An element of the model in the building frame (metres); the measured fields are null for elements
    that are not doors, windows or wall-mounted items."""

    id: int
    guid: str
    ifc_class: str
    name: str
    type_name: str | None
    storey: str | None
    position: list[float] | None = Field(description="[x, y, z]: footprint centre at the bottom of the geometry")
    width_m: float | None
    height_m: float | None
    depth_m: float | None
    normal: list[float] | None = Field(description="[nx, ny, 0]: out of the face a robot looks at")
    host_guid: str | None
    obb: dict[str, Any] = Field(
        description='upright box: {"centre_m": [x, y, z], "R": 3x3 (columns: box axes), "half_extents_m"}'
    )
    footprint: list[list[list[float]]] = Field(description="polygons seen from above, each its outer ring [[x, y]...]")


class ComponentPage(OrmModel):
    total: int = Field(description="components matching the filters, all pages together")
    limit: int
    offset: int
    items: list[BimComponentOut]


class ChecklistItemIn(ApiModel):
    guid: Guid
    inspect_for: list[Task] = Field(
        default_factory=lambda: [InspectFor.installation], min_length=1, max_length=len(InspectFor)
    )


ChecklistItems = Annotated[list[ChecklistItemIn], Field(min_length=1, max_length=10_000)]
_checklist_items = TypeAdapter(ChecklistItems)


class ChecklistCreate(ApiModel):
    bim_model_id: int = Field(ge=1, le=ROW_ID_MAX)
    name: str = Field(min_length=1, max_length=200)
    items: ChecklistItems


class ChecklistItemOut(OrmModel):
    id: int
    component_id: int
    guid: str
    ifc_class: str
    name: str
    storey: str | None
    inspect_for: list[InspectFor]


class ChecklistSummary(OrmModel):
    id: int
    site_id: int
    bim_model_id: int
    name: str
    created_at: datetime


class ChecklistOut(ChecklistSummary):
    items: list[ChecklistItemOut]


class GoalRequest(ApiModel):
    """Where the robot should stand to inspect components: the items by GUID (or a checklist's, or every
    component of ``storey``) and the robot's camera."""

    items: list[Guid] | None = Field(None, min_length=1, max_length=500, description="component GUIDs")
    checklist_id: int | None = Field(None, ge=1, le=ROW_ID_MAX, description="instead of items: a checklist's")
    storey: str | None = Field(None, min_length=1, max_length=200, description="default: the first item's storey")
    camera: dict[str, Any] = Field(
        description="camera JSON (K, dist, width, height) and optionally height_m, forward_m, scaling_factor, "
        "sharing_radius_m, footprint_radius_m, footprint_length_m, footprint_width_m, min_height_px, min_coverage, "
        "opening_min_coverage (a door's or window's share seen past the side of its opening), "
        "partial_min_share (the share of a door or window a goal seeing only part of it must see; 0: none), "
        "tilt_min_deg, tilt_max_deg (the PTZ's tilt range, degrees, positive looking down), "
        "detector_input_px, detector_min_input_px (the detector's input size and the least item height there "
        "goals prefer; 0: no preference) (the Scout's and the installation model's by default)"
    )
    start_xy_m: list[FiniteFloat] | None = Field(
        None,
        min_length=2,
        max_length=2,
        description="the robot's start [x, y] in the building frame; default: on the storey's main floor",
    )
    resolution_m: FiniteFloat = Field(0.05, ge=0.02, le=0.5, description="the map's cell size")
    travel: Literal["path", "straight"] = Field("path", description="order the goals by planned paths or lines")


class GoalPlanOut(OrmModel):
    storey: str
    start_xy_m: list[float]
    goals: list[dict[str, Any]] = Field(description='in visit order: {"pose": [x, y, yaw], "items", "coverage", ...}')
    unreachable: list[dict[str, str]] = Field(description='items no pose serves: {"guid", "reason"}')
    travel_m: float
    paper_goals: list[dict[str, Any]] = Field(description="the paper's own goals (eqs. 1-5), put to the same checks")


def _split_tasks(cell: str) -> list[str]:
    return [t for t in cell.replace(";", " ").replace("|", " ").replace(",", " ").split() if t]


def _csv_items(text: str) -> list[dict[str, Any]]:
    rows = [(n, row) for n, row in enumerate(csv.reader(io.StringIO(text)), start=1) if any(c.strip() for c in row)]
    if rows and rows[0][1][0].strip().lower() == "guid":
        rows = rows[1:]
    items: list[dict[str, Any]] = []
    for line, row in rows:
        if len(row) > 2:
            raise InputError(
                "Invalid checklist file", [InputProblem("at most two columns: guid, inspect_for", line=line, column=3)]
            )
        item: dict[str, Any] = {"guid": row[0].strip()}
        if len(row) == 2 and row[1].strip():
            item["inspect_for"] = _split_tasks(row[1])
        items.append(item)
    return items


def checklist_items_from_file(data: bytes) -> list[ChecklistItemIn]:
    """The items of an uploaded checklist file (JSON or CSV, told apart by content); InputError at ``file``."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError.at("Invalid checklist file", "not UTF-8 text", "body", "file") from exc
    if not text.strip():
        raise InputError.at("Invalid checklist file", "the file is empty", "body", "file")
    if text.lstrip()[:1] in "[{":
        try:
            parsed = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(
                "Invalid checklist file",
                [InputProblem(f"not JSON: {exc.msg}", ("body", "file"), exc.lineno, exc.colno)],
            ) from exc
        raw = parsed.get("items") if isinstance(parsed, dict) else parsed
        if not isinstance(raw, list):
            raise InputError.at("Invalid checklist file", "expected a list of items or GUIDs", "body", "file")
        items = [{"guid": entry} if isinstance(entry, str) else entry for entry in raw]
    else:
        items = _csv_items(text)
    try:
        return _checklist_items.validate_python(items)
    except ValidationError as exc:
        problems = [InputProblem(e["msg"], ("body", "file", "items", *e["loc"])) for e in exc.errors()]
        raise InputError("Invalid checklist file", problems) from exc
