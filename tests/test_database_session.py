"""A session's commit runs to its end when its task is cancelled meanwhile (a robot's stream ends while one of
its tasks commits): the row is either not written or written whole, and the pool logs no failed reset."""

from __future__ import annotations

import asyncio
import logging

import pytest
from sqlalchemy import func, select

from app.core.database import create_engine, create_sessionmaker, run_to_completion
from app.core.settings import Settings
from app.sites.models import Site


async def test_a_commit_cancelled_at_any_point_is_whole_and_the_pool_stays_quiet(
    settings: Settings, caplog: pytest.LogCaptureFixture
) -> None:
    engine = create_engine(settings)
    sessionmaker = create_sessionmaker(engine)

    async def add(name: str) -> None:
        async with sessionmaker() as session:
            session.add(Site(name=name))
            await session.commit()

    caplog.set_level(logging.ERROR, logger="sqlalchemy.pool")
    finished: list[str] = []
    cancelled = 0
    try:
        # cancel after 0, 1, 2, ... loop turns: before, during and after the commit; at least 120, and on until a
        # commit has finished (a loaded machine's SQLite thread takes more turns), 5000 at most
        for steps in range(5000):
            if steps >= 120 and finished:
                break
            name = f"site {steps}"
            task = asyncio.create_task(add(name))
            for _ in range(steps):
                await asyncio.sleep(0)
            task.cancel()
            try:
                await task
                finished.append(name)
            except asyncio.CancelledError:
                cancelled += 1
        async with sessionmaker() as session:
            stored = set(await session.scalars(select(Site.name)))
            assert await session.scalar(select(func.count()).select_from(Site)) == len(stored)
    finally:
        await engine.dispose()
    assert cancelled > 0 and finished
    assert set(finished) <= stored  # and a cancelled task's commit may have finished too, never half of it
    assert [r.getMessage() for r in caplog.records] == []


async def test_run_to_completion_finishes_the_work_and_then_raises_the_cancellation() -> None:
    done: list[str] = []

    async def work() -> str:
        await asyncio.sleep(0.05)
        done.append("work")
        return "result"

    caller = asyncio.create_task(run_to_completion(work()))
    await asyncio.sleep(0.01)
    caller.cancel()
    with pytest.raises(asyncio.CancelledError):
        await caller
    assert done == ["work"]
    assert await run_to_completion(work()) == "result"
