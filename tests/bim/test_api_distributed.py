"""The IFC import in the distributed mode: PostgreSQL and Redis, the API and the job run as separate steps."""

from __future__ import annotations

import asyncio
from pathlib import Path

import httpx
import pytest

from app.auth.service import create_token
from app.main import create_app
from app.sites.models import Site
from tests.bim.test_api import OPEN_HOUSE, counts_in_file, run_jobs
from tests.conftest import shared_data
from tests.streaming.stack import mode_settings


async def _import_twice(settings) -> None:
    app = create_app(settings)
    async with app.router.lifespan_context(app):
        async with app.state.sessionmaker() as session:
            site = Site(name="distributed site")
            session.add(site)
            secret, _ = await create_token(session, "supervisor", name="supervisor")
            await session.commit()
        headers = {"Authorization": f"Bearer {secret}"}
        transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://insitu.test") as client:
            files = {"file": (OPEN_HOUSE.name, OPEN_HOUSE.read_bytes(), "application/octet-stream")}
            first = await client.post(f"/api/v1/sites/{site.id}/bim", files=files, headers=headers)
            again = await client.post(f"/api/v1/sites/{site.id}/bim", files=files, headers=headers)
            assert (first.status_code, again.status_code) == (201, 200) and first.json()["id"] == again.json()["id"]
            assert await run_jobs(app) == 1
            model = (await client.get(f"/api/v1/bim/{first.json()['id']}", headers=headers)).json()
            assert model["status"] == "imported", model["error"]
            assert model["summary"]["components"] == counts_in_file(OPEN_HOUSE)
            page = (await client.get(f"/api/v1/bim/{model['id']}/components", headers=headers)).json()
            assert page["total"] == model["summary"]["elements"] == len(page["items"])
            door = next(c for c in page["items"] if c["ifc_class"] == "IfcDoor")
            body = {"bim_model_id": model["id"], "name": "front door", "items": [{"guid": door["guid"]}]}
            checklist = await client.post(f"/api/v1/sites/{site.id}/checklists", json=body, headers=headers)
            assert checklist.status_code == 201 and checklist.json()["items"][0]["component_id"] == door["id"]


@pytest.mark.services
def test_import_and_checklist_on_postgresql(tmp_path: Path, migrated_template: Path) -> None:
    shared_data(OPEN_HOUSE, "the IfcOpenHouse model")
    with mode_settings("distributed", tmp_path, migrated_template) as settings:
        asyncio.run(_import_twice(settings))
