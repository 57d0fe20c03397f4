"""Database work of the BIM domain: IFC files stored by sha256, models and their import jobs, components,
checklists.

Files lie under ``<data dir>/bim/<sha256>/``: the upload as ``model.ifc``, the import's cached ``Building``,
and what is derived from it (the 3D scene, maps). The same file on two sites is stored once and is two models.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Sequence
from datetime import timedelta
from pathlib import Path
from typing import Any, BinaryIO

from sqlalchemy import delete, func, insert, or_, select
from sqlalchemy.ext.asyncio import AsyncSession

from app.bim.models import BimComponent, BimModel, Checklist, ChecklistItem
from app.bim.schemas import (
    BimModelOut,
    ChecklistCreate,
    ChecklistItemOut,
    ChecklistOut,
    ChecklistSummary,
    ComponentPage,
)
from app.core.models import utcnow
from app.core.problems import ConflictError, InputError, InputProblem
from app.jobs.models import Job
from app.jobs.service import MAX_ATTEMPTS, STALE_AFTER_S, enqueue

BIM_IMPORT = "bim_import"
IFC_MAGIC = b"ISO-10303-21;"  # first statement of an IFC-SPF (STEP) file
_COPY_CHUNK = 1 << 20
_JOB_STATUS = {"queued": "queued", "running": "importing", "failed": "failed", "succeeded": "imported"}


def model_dir(data_dir: Path, sha256: str) -> Path:
    return data_dir / "bim" / sha256


def ifc_path(data_dir: Path, sha256: str) -> Path:
    return model_dir(data_dir, sha256) / "model.ifc"


def building_dir(data_dir: Path, sha256: str) -> Path:
    """Where the import caches the model's ``Building`` (``app.bim.ifc.save_building``)."""
    return model_dir(data_dir, sha256) / "building"


def store_ifc_file(source: BinaryIO, data_dir: Path) -> tuple[str, int]:
    """Copy an uploaded IFC file under the data dir by its sha256, streamed; its (sha256, size in bytes).

    An empty upload or one that is not IFC-SPF is refused at the ``file`` field and leaves nothing behind.
    """
    incoming = data_dir / "bim" / "incoming"
    incoming.mkdir(parents=True, exist_ok=True)
    digest, size, head = hashlib.sha256(), 0, b""
    with tempfile.NamedTemporaryFile(dir=incoming, delete=False) as out:
        temporary = Path(out.name)
        while chunk := source.read(_COPY_CHUNK):
            if len(head) < 1024:
                head += chunk[:1024]
            digest.update(chunk)
            size += len(chunk)
            out.write(chunk)
    try:
        if size == 0:
            raise InputError.at("Invalid IFC upload", "the file is empty", "body", "file")
        if not head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(IFC_MAGIC):
            raise InputError.at("Invalid IFC upload", "not an IFC-SPF file (no ISO-10303-21 header)", "body", "file")
        sha256 = digest.hexdigest()
        target = ifc_path(data_dir, sha256)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(temporary, target)  # the same bytes, should they be there already
        return sha256, size
    finally:
        temporary.unlink(missing_ok=True)


def import_params(model: BimModel, data_dir: Path) -> dict[str, Any]:
    """The ``bim_import`` job's parameters: absolute paths (the data dir is shared by API and job workers)."""
    return {
        "bim_model_id": model.id,
        "ifc_path": str(ifc_path(data_dir, model.sha256).resolve()),
        "building_dir": str(building_dir(data_dir, model.sha256).resolve()),
    }


async def find_model(session: AsyncSession, site_id: int, sha256: str) -> BimModel | None:
    return await session.scalar(select(BimModel).where(BimModel.site_id == site_id, BimModel.sha256 == sha256))


async def create_model(
    session: AsyncSession, site_id: int, filename: str, sha256: str, size_bytes: int, data_dir: Path
) -> BimModel:
    """A new model of a stored file with its queued import job (the caller commits)."""
    model = BimModel(site_id=site_id, filename=filename[:500], sha256=sha256, size_bytes=size_bytes, summary={})
    session.add(model)
    await session.flush()
    model.job_id = (await enqueue(session, BIM_IMPORT, import_params(model, data_dir))).id
    return model


async def requeue_import(session: AsyncSession, model: BimModel, data_dir: Path) -> BimModel:
    """Queue the import of a model whose import failed again (the caller commits); ConflictError otherwise."""
    status = (await model_out(session, model)).status
    if status != "failed":
        raise ConflictError(f"bim model {model.id} is {status}; only a failed import is retried")
    model.job_id = (await enqueue(session, BIM_IMPORT, import_params(model, data_dir))).id
    return model


def _abandoned(job: Job) -> bool:
    """A running job no worker will take over any more: its heartbeat is stale after its last attempt."""
    if job.status != "running" or job.attempts < MAX_ATTEMPTS or job.heartbeat_at is None:
        return False
    return job.heartbeat_at < utcnow() - timedelta(seconds=2 * STALE_AFTER_S)


def _describe(model: BimModel, job: Job | None) -> BimModelOut:
    if model.imported_at is not None:
        status, progress, error = "imported", 1.0, None
    elif job is None:
        status, progress, error = "failed", 0.0, "its import job is gone; retry the import"
    elif _abandoned(job):
        status, progress, error = (
            "failed",
            job.progress,
            f"its import stopped with its worker ({job.attempts} attempts)",
        )
    else:
        status, progress, error = _JOB_STATUS.get(job.status, "queued"), job.progress, job.error
        if status == "imported":  # the job finished but the model's rows are not there (deleted meanwhile)
            status, error = "failed", "the import finished without storing the model; retry the import"
    fields = {k: getattr(model, k) for k in BimModelOut.model_fields if hasattr(model, k)}
    return BimModelOut(**fields | {"status": status, "progress": progress, "error": error})


async def models_out(session: AsyncSession, models: Sequence[BimModel]) -> list[BimModelOut]:
    """The models as the API shows them, with status, progress and error from their latest import job."""
    job_ids = {m.job_id for m in models if m.job_id is not None}
    jobs = {j.id: j for j in await session.scalars(select(Job).where(Job.id.in_(job_ids)))} if job_ids else {}
    return [_describe(m, jobs.get(m.job_id) if m.job_id is not None else None) for m in models]


async def model_out(session: AsyncSession, model: BimModel) -> BimModelOut:
    return (await models_out(session, [model]))[0]


async def store_import(
    session: AsyncSession, model_id: int, summary: dict[str, Any], components: list[dict[str, Any]]
) -> bool:
    """Replace a model's components and summary with an import's, in the caller's transaction; False when the
    model was deleted meanwhile."""
    model = await session.get(BimModel, model_id)
    if model is None:
        return False
    await session.execute(delete(BimComponent).where(BimComponent.bim_model_id == model_id))
    if components:
        await session.execute(insert(BimComponent), [{"bim_model_id": model_id, **row} for row in components])
    model.summary, model.ifc_schema, model.imported_at = summary, summary.get("schema"), utcnow()
    return True


async def component_page(
    session: AsyncSession,
    model_id: int,
    *,
    storey: str | None,
    ifc_classes: Sequence[str] | None,
    q: str | None,
    limit: int,
    offset: int,
) -> ComponentPage:
    """One page of a model's components (by id) matching the filters, and how many match in all."""
    where = [BimComponent.bim_model_id == model_id]
    if storey is not None:
        where.append(BimComponent.storey == storey)
    if ifc_classes is not None:
        where.append(BimComponent.ifc_class.in_(ifc_classes))
    if q:
        where.append(
            or_(
                BimComponent.name.icontains(q, autoescape=True),
                BimComponent.guid.icontains(q, autoescape=True),
                BimComponent.type_name.icontains(q, autoescape=True),
            )
        )
    total = await session.scalar(select(func.count()).select_from(BimComponent).where(*where))
    rows = await session.scalars(
        select(BimComponent).where(*where).order_by(BimComponent.id).limit(limit).offset(offset)
    )
    return ComponentPage.model_validate(
        {"total": total or 0, "limit": limit, "offset": offset, "items": list(rows)}, from_attributes=True
    )


async def create_checklist(
    session: AsyncSession, site_id: int, body: ChecklistCreate, loc: tuple[str | int, ...] = ("body",)
) -> Checklist:
    """Store a checklist of an imported model of the site (the caller commits).

    Every GUID must name a component of the model, once: otherwise an InputError lists each bad item at
    ``loc + ("items", index, "guid")``.
    """
    model = await session.get(BimModel, body.bim_model_id)
    if model is None or model.site_id != site_id:
        raise InputError.at(
            "Invalid checklist", f"site {site_id} has no bim model {body.bim_model_id}", *loc, "bim_model_id"
        )
    if model.imported_at is None:
        raise ConflictError(f"bim model {model.id} is not imported yet")
    guids = {item.guid for item in body.items}
    found = dict(
        (
            await session.execute(
                select(BimComponent.guid, BimComponent.id).where(
                    BimComponent.bim_model_id == model.id, BimComponent.guid.in_(guids)
                )
            )
        ).all()
    )
    problems, seen = [], set()
    for index, item in enumerate(body.items):
        if item.guid not in found:
            problems.append(
                InputProblem(f"no component {item.guid!r} in bim model {model.id}", (*loc, "items", index, "guid"))
            )
        elif item.guid in seen:
            problems.append(InputProblem(f"component {item.guid!r} is listed twice", (*loc, "items", index, "guid")))
        seen.add(item.guid)
    if problems:
        raise InputError("Invalid checklist", problems)
    checklist = Checklist(site_id=site_id, bim_model_id=model.id, name=body.name)
    session.add(checklist)
    await session.flush()
    session.add_all(
        ChecklistItem(
            checklist_id=checklist.id,
            component_id=found[item.guid],
            inspect_for=list(dict.fromkeys(t.value for t in item.inspect_for)),
        )
        for item in body.items
    )
    return checklist


async def checklist_out(session: AsyncSession, checklist: Checklist) -> ChecklistOut:
    """A checklist with its items in the order they were posted, each with its component's GUID and class."""
    rows = await session.execute(
        select(ChecklistItem, BimComponent)
        .join(BimComponent, BimComponent.id == ChecklistItem.component_id)
        .where(ChecklistItem.checklist_id == checklist.id)
        .order_by(ChecklistItem.id)
    )
    items = [
        ChecklistItemOut(
            id=item.id,
            component_id=component.id,
            inspect_for=item.inspect_for,
            **{name: getattr(component, name) for name in ("guid", "ifc_class", "name", "storey")},
        )
        for item, component in rows
    ]
    return ChecklistOut(**ChecklistSummary.model_validate(checklist).model_dump(), items=items)
