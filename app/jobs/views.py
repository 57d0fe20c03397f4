"""Routes to follow background jobs (progress, result, error)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query
from sqlalchemy import select

from app.core.auth import READ
from app.core.database import SessionDep, get_or_404
from app.core.schemas import RowId
from app.jobs.models import Job
from app.jobs.schemas import JobOut

router = APIRouter(prefix="/api/v1/jobs", tags=["jobs"], dependencies=[Depends(READ)])


@router.get("", response_model=list[JobOut])
async def list_jobs(
    session: SessionDep,
    status: Annotated[str | None, Query(max_length=20)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[Job]:
    query = select(Job).order_by(Job.id.desc()).limit(limit)
    if status is not None:
        query = query.where(Job.status == status)
    return list(await session.scalars(query))


@router.get("/{job_id}", response_model=JobOut)
async def read_job(job_id: RowId, session: SessionDep) -> Job:
    return await get_or_404(session, Job, job_id, "job")
