"""Routes for BIM models (IFC upload and import, components, maps, the 3D scene) and checklists.

An upload is stored by sha256 and imported by the ``bim_import`` job (progress on ``GET /bim/{model_id}`` and
``GET /jobs/{id}``); a failed import is retried with ``POST /bim/{model_id}/import``. Maps and the scene are
derived from the import's cached ``Building`` on first request and kept beside it.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import os
import re
import tempfile
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any, Literal

import ifcopenshell
from fastapi import APIRouter, Depends, File, Form, Query, Request, Response, UploadFile
from fastapi.responses import FileResponse
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from app.bim.building import Building
from app.bim.cache import load_building
from app.bim.goals import ViewingCamera, default_start, goal_points, items_to_inspect
from app.bim.maps import MAP_VERSION, map_png, occupancy_grid, write_ros_map
from app.bim.models import BimModel, Checklist
from app.bim.scene import building_glb
from app.bim.schemas import (
    BimModelOut,
    ChecklistCreate,
    ChecklistOut,
    ChecklistSummary,
    ComponentPage,
    GoalPlanOut,
    GoalRequest,
    checklist_items_from_file,
)
from app.bim.service import (
    building_dir,
    checklist_out,
    component_page,
    create_checklist,
    create_model,
    find_model,
    model_dir,
    model_out,
    models_out,
    requeue_import,
    store_ifc_file,
)
from app.core.auth import READ, WRITE
from app.core.database import SessionDep, get_or_404
from app.core.errors import Problem
from app.core.problems import ConflictError, InputError
from app.core.schemas import ROW_ID_MAX, RowId
from app.sites.models import Site

router = APIRouter(prefix="/api/v1", tags=["bim"])
IFC_UPLOAD = {"x-body-limit": "ifc"}
NOT_IMPORTED = {409: {"description": "The model is not imported (yet, or its import failed)"}}
MAP_MEDIA = {"png": "image/png", "pgm": "image/x-portable-graymap", "yaml": "application/yaml"}


def _data_dir(request: Request) -> Path:
    return Path(request.app.state.settings.data_dir)


@router.post(
    "/sites/{site_id}/bim",
    status_code=201,
    response_model=BimModelOut,
    dependencies=[Depends(WRITE)],
    openapi_extra=IFC_UPLOAD,
    responses={200: {"model": BimModelOut, "description": "The site has this file already: its model"}},
)
async def upload_model(
    site_id: RowId,
    request: Request,
    response: Response,
    session: SessionDep,
    file: Annotated[UploadFile, File(description="IFC-SPF file (IFC2X3, IFC4); limit INSITU_MAX_IFC_BYTES")],
) -> BimModelOut:
    """Store the file by sha256 and queue its import (201), or answer the site's model of the same file (200)."""
    await get_or_404(session, Site, site_id, "site")
    data_dir = _data_dir(request)
    sha256, size_bytes = await asyncio.to_thread(store_ifc_file, file.file, data_dir)
    model = await find_model(session, site_id, sha256)
    if model is None:
        model = await create_model(session, site_id, file.filename or "model.ifc", sha256, size_bytes, data_dir)
        try:
            await session.commit()
            return await model_out(session, model)
        except IntegrityError:  # the same file, uploaded at the same moment by another request
            await session.rollback()
            model = await find_model(session, site_id, sha256)
            if model is None:
                raise
    response.status_code = 200
    return await model_out(session, model)


@router.get("/sites/{site_id}/bim", response_model=list[BimModelOut], dependencies=[Depends(READ)])
async def list_models(site_id: RowId, session: SessionDep) -> list[BimModelOut]:
    await get_or_404(session, Site, site_id, "site")
    models = await session.scalars(select(BimModel).where(BimModel.site_id == site_id).order_by(BimModel.id))
    return await models_out(session, list(models))


@router.get("/bim/{model_id}", response_model=BimModelOut, dependencies=[Depends(READ)])
async def read_model(model_id: RowId, session: SessionDep) -> BimModelOut:
    """The model with its import's status, progress (elements done / total) and, once imported, its summary."""
    return await model_out(session, await get_or_404(session, BimModel, model_id, "bim model"))


@router.post("/bim/{model_id}/import", status_code=202, response_model=BimModelOut, dependencies=[Depends(WRITE)])
async def retry_import(model_id: RowId, request: Request, session: SessionDep) -> BimModelOut:
    """Queue a failed import again (409 while it is queued or running, or once imported)."""
    model = await get_or_404(session, BimModel, model_id, "bim model")
    await requeue_import(session, model, _data_dir(request))
    await session.commit()
    return await model_out(session, model)


async def _imported(session: SessionDep, model_id: int) -> BimModel:
    model = await get_or_404(session, BimModel, model_id, "bim model")
    if model.imported_at is None:
        status = (await model_out(session, model)).status
        raise ConflictError(f"bim model {model_id} is not imported ({status})")
    return model


def _with_subtypes(schema: str, ifc_class: str) -> list[str]:
    """``ifc_class`` and every IFC class deriving from it in ``schema`` (IfcWall: IfcWallStandardCase too)."""
    try:
        declaration = ifcopenshell.ifcopenshell_wrapper.schema_by_name(schema).declaration_by_name(ifc_class)
    except RuntimeError as exc:
        raise InputError.at("Invalid filter", f"{schema} has no class {ifc_class!r}", "query", "ifc_class") from exc
    names, pending = [], [declaration]
    while pending:
        current = pending.pop()
        names.append(current.name())
        pending.extend(current.subtypes() if hasattr(current, "subtypes") else ())
    return names


@router.get(
    "/bim/{model_id}/components", response_model=ComponentPage, dependencies=[Depends(READ)], responses=NOT_IMPORTED
)
async def list_components(
    model_id: RowId,
    session: SessionDep,
    storey: Annotated[str | None, Query(max_length=200, description="storey name")] = None,
    ifc_class: Annotated[
        str | None, Query(max_length=80, pattern=r"^Ifc\w+$", description="IFC class, subclasses included")
    ] = None,
    q: Annotated[str | None, Query(max_length=200, description="part of the name, GUID or type name")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=ROW_ID_MAX)] = 0,
) -> ComponentPage:
    """A page of the model's components (elements with geometry) in id order, with the total that match."""
    model = await _imported(session, model_id)
    classes = _with_subtypes(model.ifc_schema or "IFC4", ifc_class) if ifc_class else None
    return await component_page(session, model_id, storey=storey, ifc_classes=classes, q=q, limit=limit, offset=offset)


@functools.lru_cache(maxsize=4)
def _cached_building(directory: str, mtime_ns: int) -> Building:
    return load_building(directory)


def _building(model: BimModel, data_dir: Path) -> Building:
    directory = building_dir(data_dir, model.sha256)
    try:
        return _cached_building(str(directory), directory.stat().st_mtime_ns)
    except FileNotFoundError as exc:
        raise ConflictError(f"bim model {model.id} has no cached building; retry its import") from exc


def _write_aside(path: Path, data: bytes) -> None:
    """Write ``path`` whole (aside, then moved in), so a concurrent reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=".part-")
    with os.fdopen(handle, "wb") as out:
        out.write(data)
    os.replace(temporary, path)


@contextlib.contextmanager
def _located(*prefix: str) -> Iterator[None]:
    """Bad input found by a pure module, placed under ``prefix`` in the request (``body``, ``camera``)."""
    try:
        yield
    except InputError as exc:
        problems = [replace(p, loc=(*prefix, *p.loc)) for p in exc.problems]
        raise InputError(exc.title, problems) from exc


def _map_name(storey: str, resolution_m: float, doors: str) -> str:
    slug = re.sub(r"[^A-Za-z0-9]+", "-", storey).strip("-").lower()[:40] or "storey"
    return f"{slug}-{resolution_m:g}m-doors-{doors}"


def _render_map(building: Building, storey: str, resolution_m: float, doors: str, folder: Path, name: str) -> None:
    grid = occupancy_grid(building, storey, resolution_m=resolution_m, doors=doors)  # type: ignore[arg-type]
    with tempfile.TemporaryDirectory(dir=folder.parent) as staging:
        pgm, yml = write_ros_map(grid, staging, name)
        _write_aside(folder / f"{name}.png", map_png(grid))
        for written in (pgm, yml):
            os.replace(written, folder / written.name)


@router.get(
    "/bim/{model_id}/maps/{storey}",
    response_class=FileResponse,
    dependencies=[Depends(READ)],
    responses={200: {"content": {media: {} for media in MAP_MEDIA.values()}, "description": "The map file"}}
    | NOT_IMPORTED,
)
async def read_map(
    model_id: RowId,
    storey: str,
    request: Request,
    session: SessionDep,
    resolution: Annotated[float, Query(ge=0.02, le=1.0, description="metres per cell")] = 0.05,
    doors: Annotated[Literal["open", "closed"], Query()] = "open",
    format: Annotated[Literal["png", "pgm", "yaml"], Query()] = "png",
) -> FileResponse:
    """The storey's occupancy map (ROS ``map_server``: PGM + YAML whose ``image`` is the PGM's file name, as
    this route names it for download; PNG for viewing), its origin in the building frame."""
    model = await _imported(session, model_id)
    storeys = {s["name"]: s["name"] for s in model.summary.get("storeys", [])}
    storeys |= {s["guid"]: s["name"] for s in model.summary.get("storeys", [])}
    if storey not in storeys:
        known = ", ".join(repr(s["name"]) for s in model.summary.get("storeys", [])) or "none"
        raise Problem(404, "Not Found", f"bim model {model_id} has no storey {storey!r}; it has {known}")
    name = _map_name(storeys[storey], resolution, doors)
    folder = model_dir(_data_dir(request), model.sha256) / f"maps-v{MAP_VERSION}"  # older rules' maps stay unread
    path = folder / f"{name}.{format}"
    if not path.exists():
        building = await asyncio.to_thread(_building, model, _data_dir(request))
        folder.mkdir(parents=True, exist_ok=True)
        with _located("path"):  # a storey without any physical element has no map
            await asyncio.to_thread(_render_map, building, storeys[storey], resolution, doors, folder, name)
    return FileResponse(path, media_type=MAP_MEDIA[format], filename=path.name)


def _scene(model: BimModel, data_dir: Path) -> Path:
    path = model_dir(data_dir, model.sha256) / "scene.glb"
    if not path.exists():
        _write_aside(path, building_glb(_building(model, data_dir)))
    return path


@router.get(
    "/bim/{model_id}/scene.glb",
    response_class=FileResponse,
    dependencies=[Depends(READ)],
    responses={200: {"content": {"model/gltf-binary": {}}, "description": "The model as a glTF 2.0 binary scene"}}
    | NOT_IMPORTED,
)
async def read_scene(model_id: RowId, request: Request, session: SessionDep) -> FileResponse:
    """Every element's triangulated solid in the building frame (metres, z up), for the simulator and dashboard."""
    model = await _imported(session, model_id)
    path = await asyncio.to_thread(_scene, model, _data_dir(request))
    return FileResponse(path, media_type="model/gltf-binary", filename=f"bim-{model_id}.glb")


def _plan_goals(building: Building, body: GoalRequest, guids: list[str] | None) -> dict[str, Any]:
    with _located("body", "camera"):
        camera = ViewingCamera.from_json(body.camera)
    with _located("body"):
        storey, components = items_to_inspect(building, guids, body.storey)
        grid = occupancy_grid(building, storey, resolution_m=body.resolution_m)
        start = body.start_xy_m or default_start(grid, camera, components)
        plan = goal_points(building, components, grid, camera, start_xy=start, storey=storey, travel=body.travel)
    return {"storey": storey, "start_xy_m": [float(v) for v in start], **plan.to_json()}


@router.post("/bim/{model_id}/goals", response_model=GoalPlanOut, dependencies=[Depends(READ)])
async def plan_goals(model_id: RowId, body: GoalRequest, request: Request, session: SessionDep) -> dict[str, Any]:
    """Goal points (second paper, eqs. 1-5 and Algorithm 1, then checked on the map and by ray casts): where
    the robot stands to see each item, in the order that travels least; stores nothing."""
    model = await _imported(session, model_id)
    guids = body.items
    if body.checklist_id is not None:
        if guids is not None:
            raise InputError.at("Invalid goal request", "give items or a checklist, not both", "body", "checklist_id")
        checklist = await session.get(Checklist, body.checklist_id)
        if checklist is None or checklist.bim_model_id != model_id:
            msg = f"bim model {model_id} has no checklist {body.checklist_id}"
            raise InputError.at("Invalid goal request", msg, "body", "checklist_id")
        guids = [item.guid for item in (await checklist_out(session, checklist)).items]
    building = await asyncio.to_thread(_building, model, _data_dir(request))
    return await asyncio.to_thread(_plan_goals, building, body, guids)


@router.post("/sites/{site_id}/checklists", status_code=201, response_model=ChecklistOut, dependencies=[Depends(WRITE)])
async def post_checklist(site_id: RowId, body: ChecklistCreate, session: SessionDep) -> ChecklistOut:
    """A checklist of components of an imported model of the site, by GUID, with what to inspect each for."""
    await get_or_404(session, Site, site_id, "site")
    checklist = await create_checklist(session, site_id, body)
    await session.commit()
    return await checklist_out(session, checklist)


@router.post(
    "/sites/{site_id}/checklists/file", status_code=201, response_model=ChecklistOut, dependencies=[Depends(WRITE)]
)
async def post_checklist_file(
    site_id: RowId,
    session: SessionDep,
    file: Annotated[UploadFile, File(description="JSON (items or GUIDs) or CSV (guid[,inspect_for])")],
    bim_model_id: Annotated[int, Form(ge=1, le=ROW_ID_MAX)],
    name: Annotated[str | None, Form(min_length=1, max_length=200, description="default: the file's name")] = None,
) -> ChecklistOut:
    """The same checklist from a file that a BIM tool exported (GUID lists)."""
    await get_or_404(session, Site, site_id, "site")
    items = checklist_items_from_file(await file.read())
    body = ChecklistCreate(bim_model_id=bim_model_id, name=name or (file.filename or "checklist")[:200], items=items)
    checklist = await create_checklist(session, site_id, body, loc=("body", "file"))
    await session.commit()
    return await checklist_out(session, checklist)


@router.get("/sites/{site_id}/checklists", response_model=list[ChecklistSummary], dependencies=[Depends(READ)])
async def list_checklists(site_id: RowId, session: SessionDep) -> list[Checklist]:
    await get_or_404(session, Site, site_id, "site")
    return list(await session.scalars(select(Checklist).where(Checklist.site_id == site_id).order_by(Checklist.id)))


@router.get("/checklists/{checklist_id}", response_model=ChecklistOut, dependencies=[Depends(READ)])
async def read_checklist(checklist_id: RowId, session: SessionDep) -> ChecklistOut:
    return await checklist_out(session, await get_or_404(session, Checklist, checklist_id, "checklist"))
