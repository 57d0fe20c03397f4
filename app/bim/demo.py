"""The demo site's second building: the sample flat (``examples/sample-flat.ifc``) and a simulated Scout.

``make run`` seeds the first paper's wall for the KUKA (``app.assembly.demo``); this adds what the second paper
needs on the same ``demo`` site: the sample flat stored and queued for import exactly as ``POST
/api/v1/sites/{id}/bim`` would (the embedded jobs worker imports it), and a robot ``scout`` of kind ``scout``.
It is idempotent: the same file on the site is one model, the robot is found by name.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from app.bim.service import create_model, find_model, store_ifc_file
from app.core.context import ServiceContext
from app.core.settings import Settings
from app.robots.models import Robot
from app.sites.models import Site
from app.streaming.frame_bus import create_frame_bus

DEMO_BUILDING_PATH = Path(__file__).resolve().parents[2] / "examples" / "sample-flat.ifc"
DEMO_SCOUT = "scout"


@dataclass(frozen=True)
class DemoBuilding:
    bim_model_id: int
    robot_id: int


def _store(data_dir: Path) -> tuple[str, int]:
    with DEMO_BUILDING_PATH.open("rb") as source:
        return store_ifc_file(source, data_dir)


async def seed_demo_building(
    sessionmaker: async_sessionmaker[AsyncSession], site_id: int, data_dir: Path
) -> DemoBuilding:
    """Store the sample flat as a BIM model of ``site_id`` (import queued) and its Scout, unless they exist."""
    sha256, size_bytes = await asyncio.to_thread(_store, data_dir)
    async with sessionmaker() as session:
        model = await find_model(session, site_id, sha256)
        if model is None:
            model = await create_model(session, site_id, DEMO_BUILDING_PATH.name, sha256, size_bytes, data_dir)
        robot = await session.scalar(select(Robot).where(Robot.name == DEMO_SCOUT))
        if robot is None:
            robot = Robot(site_id=site_id, name=DEMO_SCOUT, kind="scout")
            session.add(robot)
            await session.flush()
        demo = DemoBuilding(model.id, robot.id)
        await session.commit()
        return demo


def demo_building_line(demo: DemoBuilding, base_url: str) -> str:
    """The line ``insitu serve --embedded`` prints about the demo building."""
    return (
        f"insitu: demo building  {DEMO_BUILDING_PATH.name} as BIM model {demo.bim_model_id} "
        f"({base_url}/api/v1/bim/{demo.bim_model_id}), Scout robot {demo.robot_id}"
    )


async def announce_demo_building(settings: Settings, site_name: str, base_url: str) -> str:
    """Seed the demo building on the site named ``site_name`` (seeded before) and return its line."""
    ctx = ServiceContext.open(settings, create_frame_bus)
    try:
        async with ctx.sessionmaker() as session:
            site_id = await session.scalar(select(Site.id).where(Site.name == site_name))
        if site_id is None:
            raise LookupError(f"no site named {site_name!r} to seed the demo building on")
        return demo_building_line(await seed_demo_building(ctx.sessionmaker, site_id, settings.data_dir), base_url)
    finally:
        await ctx.close()
