"""Queueing, claiming and running jobs on the database.

The jobs table is the queue: a worker claims a job with a conditional UPDATE (only one worker wins),
beats a heartbeat while it runs, and a job whose heartbeat went stale (its worker died) is claimed again by
another worker. Domain modules that define job kinds are imported by ``JOB_KIND_MODULES``.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
from datetime import timedelta
from typing import Any

from sqlalchemy import and_, or_, select, update
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from app.core.models import utcnow
from app.core.problems import InputError
from app.jobs.kinds import JOB_KINDS
from app.jobs.models import Job

log = logging.getLogger(__name__)

JOB_KIND_MODULES: list[str] = ["app.vision.jobs", "app.bim.jobs"]
STALE_AFTER_S = 15.0  # a running job whose heartbeat is older than this is taken over
MAX_ATTEMPTS = 3


def load_job_kinds() -> None:
    for module in JOB_KIND_MODULES:
        importlib.import_module(module)


async def enqueue(session: AsyncSession, kind: str, params: dict[str, Any]) -> Job:
    """Add a queued job (the caller commits)."""
    load_job_kinds()
    if kind not in JOB_KINDS:
        raise InputError.at("Unknown job kind", f"no job kind {kind!r}", "kind")
    job = Job(kind=kind, params=params)
    session.add(job)
    await session.flush()
    return job


async def claim_next(session: AsyncSession, worker: str, stale_after_s: float = STALE_AFTER_S) -> Job | None:
    """Take the oldest queued job, or one whose worker stopped beating; None when there is none."""
    now = utcnow()
    stale = now - timedelta(seconds=stale_after_s)
    claimable = or_(
        Job.status == "queued",
        and_(Job.status == "running", Job.heartbeat_at < stale, Job.attempts < MAX_ATTEMPTS),
    )
    candidate = await session.scalar(select(Job.id).where(claimable).order_by(Job.id).limit(1))
    if candidate is None:
        return None
    result = await session.execute(
        update(Job)
        .where(Job.id == candidate, claimable)
        .values(status="running", worker=worker, heartbeat_at=now, started_at=now, attempts=Job.attempts + 1)
    )
    await session.commit()
    if result.rowcount != 1:
        return None  # another worker was faster
    return await session.get(Job, candidate, populate_existing=True)


async def run_job(
    sessionmaker: async_sessionmaker[AsyncSession], job_id: int, worker: str, stale_after_s: float = STALE_AFTER_S
) -> None:
    """Run a claimed job to its end, recording progress, heartbeat and the result (or the error)."""
    async with sessionmaker() as session:
        job = await session.get(Job, job_id)
        if job is None:
            return
        kind, params = JOB_KINDS.get(job.kind), dict(job.params)
    progress = {"value": 0.0}

    async def beat() -> None:
        while True:
            await asyncio.sleep(stale_after_s / 4)  # several beats before anyone may take it over
            async with sessionmaker() as s:
                await s.execute(
                    update(Job)
                    .where(Job.id == job_id, Job.worker == worker)
                    .values(heartbeat_at=utcnow(), progress=progress["value"])
                )
                await s.commit()

    beating = asyncio.create_task(beat())
    try:
        if kind is None:
            raise RuntimeError(f"no job kind {job.kind!r} in this worker")
        result = await asyncio.to_thread(kind.run, params, lambda p: progress.__setitem__("value", float(p)))
        error = None
    except InputError as exc:
        result, error = None, str(exc)
    except Exception as exc:  # a failed job is recorded, never kills the worker
        log.exception("job %s failed", job_id)
        result, error = None, f"{type(exc).__name__}: {exc}"
    finally:
        beating.cancel()
    async with sessionmaker() as session:
        job = await session.get(Job, job_id)
        if job is None or job.worker != worker or job.status != "running":
            return  # taken over by another worker meanwhile: its result wins
        job.status = "failed" if error else "succeeded"
        job.error, job.result = error, result
        job.progress = 1.0 if not error else job.progress
        job.finished_at = utcnow()
        if result is not None and kind is not None and kind.store is not None:
            await kind.store(session, job, result)
        await session.commit()


async def work_forever(
    sessionmaker: async_sessionmaker[AsyncSession],
    worker: str,
    poll_s: float = 0.5,
    stale_after_s: float = STALE_AFTER_S,
) -> None:
    """The job worker's loop: claim, run, repeat; sleeps ``poll_s`` when the queue is empty."""
    load_job_kinds()
    while True:
        try:
            async with sessionmaker() as session:
                job = await claim_next(session, worker, stale_after_s)
        except Exception:  # database away: wait and try again
            log.warning("job worker %s cannot reach the database", worker, exc_info=True)
            await asyncio.sleep(poll_s * 4)
            continue
        if job is None:
            await asyncio.sleep(poll_s)
            continue
        await run_job(sessionmaker, job.id, worker, stale_after_s)
