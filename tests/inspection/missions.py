"""Helpers of the mission tests: the sample flat imported, a checklist of all its components, a mission, the
live events heard meanwhile."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from app.live.topics import live_topic
from tests.bim.test_api import INSPECTABLE, SAMPLE_FLAT, all_components, imported


async def sample_checklist(app, client, tokens, count: int | None = None, tasks=None) -> tuple[int, list[str]]:
    """A checklist of every door, window and wall-mounted item of the imported sample flat (its first ``count``
    of them, each inspected for ``tasks`` when given); its id and the GUIDs in order."""
    model_id = (await imported(app, client, tokens, SAMPLE_FLAT))["id"]
    guids = [c["guid"] for c in await all_components(client, tokens, model_id) if c["ifc_class"] in INSPECTABLE]
    guids = guids[:count]
    items = [{"guid": g} if tasks is None else {"guid": g, "inspect_for": list(tasks)} for g in guids]
    body = {"bim_model_id": model_id, "name": "the flat", "items": items}
    created = await client.post(
        f"/api/v1/sites/{tokens.site_id}/checklists", json=body, headers=tokens.header("supervisor")
    )
    assert created.status_code == 201, created.text
    return created.json()["id"], [i["guid"] for i in created.json()["items"]]


async def create_mission(client, tokens, checklist_id: int) -> dict:
    created = await client.post(
        f"/api/v1/sites/{tokens.site_id}/missions",
        json={"checklist_id": checklist_id, "robot_id": tokens.robot_id},
        headers=tokens.header("supervisor"),
    )
    assert created.status_code == 201, created.text
    return created.json()


@asynccontextmanager
async def heard_events(app) -> AsyncIterator[list[dict]]:
    """The live events published while the block runs, in a list filled meanwhile."""
    ctx = app.state.ctx
    heard: list[dict] = []
    async with ctx.broker.subscribe(live_topic(ctx.settings.key_prefix)) as messages:

        async def listen():
            async for event in messages:
                heard.append(event)

        listener = asyncio.create_task(listen())
        try:
            yield heard
        finally:
            await asyncio.sleep(0.05)
            listener.cancel()
