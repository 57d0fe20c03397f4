"""What the end-to-end tests of a run on the simulated site share: a claimed run of the example wall's first
block (design, plan, arm and run posted through the API, the run claimed as the achiever worker does), and
waiting for a condition the simulated site reaches in its own time."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.assembly.design import parse_design
from app.assembly.layout import lay_out
from app.assembly.plan_format import emit
from app.assembly.sequence import generate_plan
from sim.assembly import first_blocks_steps
from workers.achiever import RunLease, claim_run

DESIGN = json.loads((Path(__file__).parents[2] / "examples" / "curved-wall.json").read_text())


def first_block_plan_text() -> str:
    """The example wall's plan cut to its first block: pick, place, retreat (9 steps)."""
    design = parse_design(DESIGN)
    plan = generate_plan(design, lay_out(design))
    return emit(type(plan)(tuple(first_blocks_steps(plan, 1))))


async def wait_for(condition: Callable[[], Awaitable[bool]], wall_s: float, what: str) -> None:
    """Poll ``condition`` every 10 ms; fail saying ``what`` was not reached within ``wall_s``."""
    for _ in range(int(wall_s / 0.01)):
        if await condition():
            return
        await asyncio.sleep(0.01)
    raise AssertionError(f"not within {wall_s} s: {what}")


@dataclass(frozen=True)
class FirstBlockRun:
    run_id: int
    arm_id: int
    design_json: dict
    supervisor: dict[str, str]  # the supervisor's auth header, who posted it


async def claimed_first_block_run(app, client, tokens, holder: str) -> FirstBlockRun:
    """The example wall's first block as a run of a new arm, posted by a supervisor and claimed by ``holder``."""
    supervisor = tokens.header("supervisor")
    plan_text = first_block_plan_text()
    design_id = (await client.post("/api/v1/designs", json=DESIGN, headers=supervisor)).json()["id"]
    body = {"name": "first block", "text": plan_text, "wall_design_id": design_id}
    plan_id = (await client.post("/api/v1/plans", json=body, headers=supervisor)).json()["id"]
    arm = {"site_id": tokens.site_id, "name": "kuka", "kind": "kuka"}  # a run needs an arm
    arm_id = (await client.post("/api/v1/robots", json=arm, headers=supervisor)).json()["id"]
    run = await client.post("/api/v1/runs", json={"plan_id": plan_id, "robot_id": arm_id}, headers=supervisor)
    claimed_id, design_json = await claim_run(app.state.sessionmaker, RunLease(holder))
    assert claimed_id == run.json()["id"]
    return FirstBlockRun(claimed_id, arm_id, design_json, supervisor)


async def first_move_under_way(client, run: FirstBlockRun, sites: list) -> None:
    """Wait for the simulated site to be up and its arm moving on step 1 (the approach of block100)."""
    await wait_for(lambda: asyncio.sleep(0, bool(sites)), 30.0, "the simulated site is up")
    controller = sites[0].controller

    async def moving() -> bool:
        state = (await client.get(f"/api/v1/runs/{run.run_id}", headers=run.supervisor)).json()
        return state["last_completed_step"] == 0 and float(np.linalg.norm(controller.qd)) > 0.05

    await wait_for(moving, 30.0, "the first move under way")
