"""The achiever worker of the embedded default: a run created through the API, claimed and driven on the
simulated site of its plan's design, stored step by step in the database."""

from __future__ import annotations

import asyncio

import pytest

from sim.assembly import SimulationConfig
from tests.e2e.first_block import DESIGN, first_block_plan_text
from workers.achiever import RunLease, claim_run, run


async def test_claim_takes_interrupted_runs_first_then_the_oldest_pending(app, client, tokens):
    supervisor = tokens.header("supervisor")
    plan = await client.post("/api/v1/plans", json={"name": "p", "text": "Gripper 0\n"}, headers=supervisor)
    ids = [
        (await client.post("/api/v1/runs", json={"plan_id": plan.json()["id"]}, headers=supervisor)).json()["id"]
        for _ in range(3)
    ]
    sessions = app.state.sessionmaker
    assert await claim_run(sessions, RunLease("first")) == (ids[0], None)  # pending -> running
    # While its driver beats, a second worker gets the next pending run, never the first's.
    assert await claim_run(sessions, RunLease("second")) == (ids[1], None)
    # The drivers "die": once their heartbeat is stale, the oldest run they had is taken before any pending one.
    assert await claim_run(sessions, RunLease("third", stale_after_s=0.0)) == (ids[0], None)
    await client.post(f"/api/v1/runs/{ids[0]}/abort", headers=supervisor)
    await client.post(f"/api/v1/runs/{ids[1]}/abort", headers=supervisor)
    assert await claim_run(sessions, RunLease("third")) == (ids[2], None)


async def with_worker_until_over(app, client, headers, run_id: int, wall_s: float) -> dict:
    """Run the achiever worker until run ``run_id`` is over (or ``wall_s`` passed); the run as read then."""
    worker = asyncio.create_task(run(app.state.ctx))
    try:
        for _ in range(int(wall_s / 0.05)):
            state = (await client.get(f"/api/v1/runs/{run_id}", headers=headers)).json()
            if state["status"] not in ("pending", "running"):
                break
            await asyncio.sleep(0.05)
    finally:
        worker.cancel()
        await asyncio.gather(worker, return_exceptions=True)
    return state


async def test_a_plan_without_a_design_fails_its_run(app, client, tokens):
    supervisor = tokens.header("supervisor")
    plan = await client.post("/api/v1/plans", json={"name": "p", "text": "Gripper 0\n"}, headers=supervisor)
    run_id = (await client.post("/api/v1/runs", json={"plan_id": plan.json()["id"]}, headers=supervisor)).json()["id"]
    state = await with_worker_until_over(app, client, supervisor, run_id, wall_s=5.0)
    assert state["status"] == "failed" and "no wall design" in state["error"]


@pytest.mark.slow
async def test_a_run_created_through_the_api_builds_its_block(app, client, tokens):
    supervisor, viewer = tokens.header("supervisor"), tokens.header("viewer")
    design = await client.post("/api/v1/designs", json=DESIGN, headers=supervisor)
    assert design.status_code == 201, design.text
    body = {"name": "first block", "text": first_block_plan_text(), "wall_design_id": design.json()["id"]}
    plan = await client.post("/api/v1/plans", json=body, headers=supervisor)
    assert plan.status_code == 201, plan.text
    run_id = (await client.post("/api/v1/runs", json={"plan_id": plan.json()["id"]}, headers=supervisor)).json()["id"]
    final = await with_worker_until_over(app, client, viewer, run_id, wall_s=120.0)
    assert final["status"] == "completed" and final["last_completed_step"] == 8 and final["current_step"] is None
    steps = (await client.get(f"/api/v1/runs/{run_id}/steps", headers=viewer)).json()
    assert [s["step_index"] for s in steps] == list(range(9))
    assert "block100" in steps[1]["poses_used"] and "building" in steps[5]["poses_used"]
    assert 0.0 <= steps[1]["poses_used"]["block100"]["age_s"] <= SimulationConfig().max_pose_age_s
