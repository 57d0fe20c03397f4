"""A job whose running kills every worker that claims it (each claim counted, no ``except`` reached) is given
up after ``MAX_ATTEMPTS`` claims: ``failed`` with why, never ``running`` for ever. Both modes: SQLite, and the
real PostgreSQL."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.core.settings import Settings
from app.jobs.models import Job
from app.jobs.service import MAX_ATTEMPTS, claim_next, enqueue
from app.vision.jobs import CALIBRATE_INTRINSICS
from tests.streaming.stack import MODES, mode_settings, service_context
from workers.jobs import give_up_abandoned

STALE_S = 0.05


async def _claim_after_its_worker_died(session, job_id: int) -> None:
    """Claim the job once its last worker's heartbeat is stale (that worker was killed holding it)."""
    deadline = asyncio.get_running_loop().time() + 10.0
    while (job := await claim_next(session, f"worker-{job_id}", STALE_S)) is None or job.id != job_id:
        assert asyncio.get_running_loop().time() < deadline, "the job was not claimed again"
        await asyncio.sleep(STALE_S)


@pytest.fixture(params=[pytest.param(m, marks=[pytest.mark.services] if m != "embedded" else []) for m in MODES])
def settings(request: pytest.FixtureRequest, tmp_path: Path, migrated_template: Path) -> Iterator[Settings]:
    with mode_settings(request.param, tmp_path, migrated_template) as settings:
        yield settings


async def test_a_job_that_kills_each_worker_is_failed_after_its_attempts(settings: Settings) -> None:
    async with service_context(settings) as ctx, ctx.sessionmaker() as session:
        job_id = (await enqueue(session, CALIBRATE_INTRINSICS, {})).id
        await session.commit()
        for attempt in range(MAX_ATTEMPTS):
            await _claim_after_its_worker_died(session, job_id)
            if attempt < MAX_ATTEMPTS - 1:  # a later worker may still finish it: not given up
                assert await give_up_abandoned(session, STALE_S / 1000) == 0
        assert await claim_next(session, "one-more", 0.0) is None  # no fourth claim
        fresh = await give_up_abandoned(session, 3600.0)  # its last worker may still be alive
        deadline = asyncio.get_running_loop().time() + 10.0
        while not (given_up := await give_up_abandoned(session, STALE_S)):  # until its heartbeat is stale
            assert asyncio.get_running_loop().time() < deadline, "the job was not given up"
            await asyncio.sleep(STALE_S)
        again = await give_up_abandoned(session, 0.0)
        job = await session.get(Job, job_id, populate_existing=True)
    assert (fresh, given_up, again) == (0, 1, 0)
    assert (job.status, job.attempts) == ("failed", MAX_ATTEMPTS)
    assert job.error == f"given up after {MAX_ATTEMPTS} attempts: its worker stopped while running it each time"
    assert job.finished_at is not None
