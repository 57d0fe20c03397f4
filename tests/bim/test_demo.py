"""The demo site's second building: the sample flat seeded once with a Scout, imported by the jobs worker."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import func, select

from app.bim.demo import DEMO_SCOUT, demo_building_line, seed_demo_building
from app.bim.models import BimModel
from app.robots.models import Robot
from tests.bim.test_api import run_jobs


async def test_the_sample_flat_and_a_scout_are_seeded_once_and_imported(app, client, tokens):
    data_dir = Path(app.state.settings.data_dir)
    demo = await seed_demo_building(app.state.sessionmaker, tokens.site_id, data_dir)
    assert await seed_demo_building(app.state.sessionmaker, tokens.site_id, data_dir) == demo
    async with app.state.sessionmaker() as session:
        assert await session.scalar(select(func.count()).select_from(BimModel)) == 1
        robot = await session.get(Robot, demo.robot_id)
    assert (robot.name, robot.kind, robot.site_id) == (DEMO_SCOUT, "scout", tokens.site_id)

    assert await run_jobs(app) == 1
    model = (await client.get(f"/api/v1/bim/{demo.bim_model_id}", headers=tokens.header("viewer"))).json()
    assert model["status"] == "imported", model["error"]
    doors = await client.get(
        f"/api/v1/bim/{demo.bim_model_id}/components", params={"ifc_class": "IfcDoor"}, headers=tokens.header("viewer")
    )
    assert doors.json()["total"] == 4
    assert f"/api/v1/bim/{demo.bim_model_id}" in demo_building_line(demo, "http://insitu.test")
