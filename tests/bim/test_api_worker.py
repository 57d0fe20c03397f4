"""The import run by the jobs worker itself (``insitu worker jobs``, here beside the API in one process): its
progress on ``GET /bim/{model_id}`` climbs from 0 to 1 while the model reads ``importing``."""

from __future__ import annotations

import asyncio

import pytest

from app.core.settings import Settings
from tests.bim.test_api import DUPLEX, upload
from tests.conftest import shared_data
from workers import load_worker

BEAT_S = 0.05  # the worker writes the job's progress with each heartbeat, every stale_after_s / 4


@pytest.fixture
def settings(settings: Settings) -> Settings:
    return settings.model_copy(update={"job_stale_after_s": 4 * BEAT_S})


async def test_the_jobs_worker_imports_duplex_with_visible_progress(app, client, tokens) -> None:
    model = (await upload(client, tokens, shared_data(DUPLEX, "the duplex model"))).json()
    worker = asyncio.create_task(load_worker("jobs")(app.state.ctx))
    seen: list[tuple[str, float]] = []
    try:
        async with asyncio.timeout(300):
            while not seen or seen[-1][0] not in ("imported", "failed"):
                await asyncio.sleep(BEAT_S)
                body = (await client.get(f"/api/v1/bim/{model['id']}", headers=tokens.header("viewer"))).json()
                seen.append((body["status"], body["progress"]))
    finally:
        worker.cancel()
        await asyncio.gather(worker, return_exceptions=True)
    statuses = list(dict.fromkeys(status for status, _ in seen))
    assert statuses[-1] == "imported" and set(statuses) <= {"queued", "importing", "imported"}, body["error"]
    progress = [p for _, p in seen]
    assert progress == sorted(progress) and progress[-1] == 1.0, seen
    assert any(0 < p < 1 for status, p in seen if status == "importing"), seen
