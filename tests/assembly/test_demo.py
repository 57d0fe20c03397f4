"""The demo ``make run`` offers: seeded once (site, arm, the paper's curved wall, its generated plan),
kept as it is on every later start, and announced with the curl line that starts it."""

from __future__ import annotations

import json
import shlex

from sqlalchemy import func, select

from app.assembly.demo import DEMO_DESIGN_PATH, DEMO_PLAN, demo_line, seed_demo
from app.assembly.models import Plan, PlanStep, WallDesign
from app.assembly.wall import build_wall, plan_text
from app.robots.models import Robot
from app.sites.models import Site


async def count(session, model) -> int:
    return int(await session.scalar(select(func.count()).select_from(model)))


async def test_the_demo_is_seeded_once_with_the_curved_walls_generated_plan(app, client, tokens):
    sessionmaker = app.state.sessionmaker
    async with sessionmaker() as session:
        before = {m: await count(session, m) for m in (Site, Robot, WallDesign, Plan, PlanStep)}
    demo = await seed_demo(sessionmaker)
    assert await seed_demo(sessionmaker) == demo  # idempotent: the second start finds it all
    async with sessionmaker() as session:
        after = {m: await count(session, m) for m in (Site, Robot, WallDesign, Plan, PlanStep)}
        robot = await session.get(Robot, demo.robot_id)
        design = await session.get(WallDesign, demo.design_id)
        plan = await session.get(Plan, demo.plan_id)
    # One site, one arm, one design, one plan of 24 blocks x 9 steps more than before, whatever was there.
    assert {m.__name__: after[m] - before[m] for m in after} == {
        "Site": 1,
        "Robot": 1,
        "WallDesign": 1,
        "Plan": 1,
        "PlanStep": 216,
    }
    assert (robot.name, robot.kind, robot.site_id) == ("kuka", "kuka", demo.site_id)
    assert design.courses == 3 and len(design.layout["blocks"]) == 24 and design.layout["collisions"] == []
    assert plan.text == plan_text(build_wall(json.loads(DEMO_DESIGN_PATH.read_text())))
    assert (plan.source, plan.wall_design_id, demo.step_count) == ("generated", demo.design_id, 216)

    plans = (await client.get("/api/v1/plans", headers=tokens.header("viewer"))).json()
    assert [(p["id"], p["step_count"]) for p in plans if p["name"] == DEMO_PLAN] == [(demo.plan_id, 216)]


async def test_the_demo_line_is_a_curl_that_starts_the_run(app, client, tokens):
    demo = await seed_demo(app.state.sessionmaker)
    line = demo_line(demo, "http://insitu.test", tokens["supervisor"])
    assert "Build the demo wall" in line
    words = shlex.split(line[line.index("curl") : line.index("  (or")])
    assert words[:3] == ["curl", "-X", "POST"] and words[-1] == "http://insitu.test/api/v1/runs"
    header = words[words.index("-H") + 1]
    body = json.loads(words[words.index("-d") + 1])
    response = await client.post("/api/v1/runs", json=body, headers={header.split(": ")[0]: header.split(": ", 1)[1]})
    assert response.status_code == 201, response.text
    run = response.json()
    assert (run["plan_id"], run["robot_id"], run["status"], run["step_count"]) == (
        demo.plan_id,
        demo.robot_id,
        "pending",
        216,
    )
