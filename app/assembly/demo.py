"""The demo ``make run`` offers: the paper's curved wall, designed and planned, ready for the simulated KUKA.

:func:`seed_demo` makes sure the embedded database holds a ``demo`` site, its ``kuka`` arm, the curved wall
of ``examples/curved-wall.json`` (about 1.5 m, 3 courses of 170 x 70 x 20 mm blocks) as a design, and the
plan generated from it, exactly as ``POST /api/v1/designs`` and ``POST /api/v1/designs/{id}/plan`` would
store them. It is idempotent: what exists (found by name) is kept. A run of that plan on that robot is
then built by the embedded achiever worker; :func:`demo_line` tells the user how to start one.
"""

from __future__ import annotations

import asyncio
import json
import shlex
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from app.assembly.models import Plan
from app.assembly.views import design_row, plan_step_count, store_plan
from app.assembly.wall import build_wall, plan_text
from app.core.context import ServiceContext
from app.core.settings import Settings
from app.robots.models import Robot
from app.sites.models import Site
from app.streaming.frame_bus import create_frame_bus

DEMO_SITE = "demo"
DEMO_ROBOT = "kuka"
DEMO_PLAN = "demo: the paper's curved wall"
"""The plan's name; the dashboard's "Build the demo wall" button finds the plan by it."""
DEMO_DESIGN_PATH = Path(__file__).resolve().parents[2] / "examples" / "curved-wall.json"


@dataclass(frozen=True)
class Demo:
    """The stored demo: ids of its site, arm, design and plan, and the plan's step count."""

    site_id: int
    robot_id: int
    design_id: int
    plan_id: int
    step_count: int


async def seed_demo(sessionmaker: async_sessionmaker[AsyncSession]) -> Demo:
    """Store what the demo needs unless it is there (see the module docstring)."""
    async with sessionmaker() as session:
        site = await session.scalar(select(Site).where(Site.name == DEMO_SITE))
        if site is None:
            site = Site(name=DEMO_SITE, description="The first paper's curved wall, built by the simulated KUKA")
            session.add(site)
            await session.flush()
        robot = await session.scalar(select(Robot).where(Robot.name == DEMO_ROBOT))
        if robot is None:
            robot = Robot(site_id=site.id, name=DEMO_ROBOT, kind="kuka")
            session.add(robot)
            await session.flush()
        plan = await session.scalar(select(Plan).where(Plan.name == DEMO_PLAN).order_by(Plan.id).limit(1))
        if plan is not None and plan.wall_design_id is not None:
            steps = await plan_step_count(session, plan.id)
            await session.commit()
            return Demo(site.id, robot.id, plan.wall_design_id, plan.id, steps)
        raw = json.loads(DEMO_DESIGN_PATH.read_text())
        wall = await asyncio.to_thread(build_wall, raw)
        design = design_row(wall, raw, site.id)
        session.add(design)
        await session.flush()
        text = await asyncio.to_thread(plan_text, wall)
        stored = await store_plan(session, DEMO_PLAN, "generated", text, design.id)  # commits it all
        return Demo(site.id, robot.id, design.id, stored.id, stored.step_count)


def demo_line(demo: Demo, base_url: str, token: str) -> str:
    """The line ``insitu serve --embedded`` prints: the curl that starts the demo run, and the button."""
    body = json.dumps({"plan_id": demo.plan_id, "robot_id": demo.robot_id})
    curl = (
        f"curl -X POST -H {shlex.quote('Authorization: Bearer ' + token)} "
        f"-H 'Content-Type: application/json' -d {shlex.quote(body)} {base_url}/api/v1/runs"
    )
    return f'insitu: demo wall  {curl}  (or press "Build the demo wall" on the dashboard)'


async def announce_demo(settings: Settings, base_url: str, token: str) -> str:
    """Seed the demo in the configured database and return :func:`demo_line`."""
    ctx = ServiceContext.open(settings, create_frame_bus)
    try:
        return demo_line(await seed_demo(ctx.sessionmaker), base_url, token)
    finally:
        await ctx.close()
