"""Stored runs: the runs API (create, read, pause/resume/abort) and the achiever worker resuming from the
database after a crash, with a fake pose source and gateway; their run_progress live events."""

from __future__ import annotations

import asyncio
import contextlib

import numpy as np
import pytest

from app.assembly.models import AssemblyRun, AssemblyStepRecord
from app.assembly.plan_format import emit_instruction
from app.assembly.progress import publisher
from app.assembly.runs import after_action, current_step, instruction, progress_event
from app.core.problems import ConflictError
from tests.assembly.achiever_fakes import (
    PAPER_PLAN,
    PAPER_PLAN_TEXT,
    T_BASE_BLOCK0,
    T_BASE_BUILDING,
    Clock,
    Gateway,
    Poses,
)
from workers.achiever import RunDriver


def test_transitions():
    assert after_action("running", "pause") == "paused"
    assert after_action("paused", "resume") == "running"
    assert after_action("pending", "abort") == "aborted"
    for status, action in [("completed", "pause"), ("running", "resume"), ("aborted", "abort"), ("failed", "resume")]:
        with pytest.raises(ConflictError):
            after_action(status, action)
    assert current_step("running", 3, 8) == 4
    assert current_step("completed", 7, 8) is None
    assert instruction("goto", "block0", [1, 2, 3, 4, 5, 6]).frame == "block0"
    assert instruction("gripper", None, [1]).closed is True


def test_progress_events_count_blocks_and_name_the_last_step():
    none_yet = progress_event(3, 1, "started", "running", PAPER_PLAN, -1)
    assert (none_yet["step"], none_yet["blocks_placed"], none_yet["step_count"]) == (None, 0, 8)
    carrying = progress_event(3, 1, "step_done", "running", PAPER_PLAN, 6)
    assert carrying["step"] == {"index": 6, "text": "Goto building 200.00 -300.00 19.05 -63.92 0.00 0.00"}
    assert carrying["blocks_placed"] == 0  # block0 is still in the gripper
    placed = progress_event(3, 1, "completed", "completed", PAPER_PLAN, 7)
    assert (placed["blocks_placed"], placed["step"]["text"], placed["run_id"]) == (1, "Gripper 0", 3)
    with pytest.raises(ValueError):
        progress_event(3, 1, "exploded", "failed", PAPER_PLAN, 7)


async def make_run(client, tokens) -> int:
    plan = await client.post(
        "/api/v1/plans", json={"name": "paper", "text": PAPER_PLAN_TEXT}, headers=tokens.header("supervisor")
    )
    assert plan.status_code == 201, plan.text
    run = await client.post("/api/v1/runs", json={"plan_id": plan.json()["id"]}, headers=tokens.header("supervisor"))
    assert run.status_code == 201, run.text
    body = run.json()
    assert body["status"] == "pending" and body["step_count"] == 8 and body["current_step"] == 0
    return body["id"]


async def test_runs_api_pause_resume_abort(client, tokens):
    run_id = await make_run(client, tokens)
    supervisor, viewer = tokens.header("supervisor"), tokens.header("viewer")
    assert (await client.post(f"/api/v1/runs/{run_id}/resume", headers=supervisor)).status_code == 409
    paused = await client.post(f"/api/v1/runs/{run_id}/pause", headers=supervisor)
    assert paused.status_code == 200 and paused.json()["status"] == "paused"
    resumed = await client.post(f"/api/v1/runs/{run_id}/resume", headers=supervisor)
    assert resumed.json()["status"] == "running"
    aborted = await client.post(f"/api/v1/runs/{run_id}/abort", headers=supervisor)
    assert aborted.json()["status"] == "aborted" and aborted.json()["current_step"] is None
    again = await client.post(f"/api/v1/runs/{run_id}/abort", headers=supervisor)
    assert again.status_code == 409 and again.headers["content-type"] == "application/problem+json"
    listed = await client.get("/api/v1/runs", headers=viewer)
    assert [r["id"] for r in listed.json()] == [run_id]
    assert (await client.get("/api/v1/runs/999", headers=viewer)).status_code == 404
    missing_plan = await client.post("/api/v1/runs", json={"plan_id": 999}, headers=supervisor)
    assert missing_plan.status_code == 404


def fakes() -> tuple[Clock, Poses, Gateway]:
    clock = Clock()
    poses = Poses(clock)
    poses.see("block0", T_BASE_BLOCK0)
    poses.see("building", T_BASE_BUILDING)
    return clock, poses, Gateway()


async def drive_until(driver: RunDriver, clock: Clock, poses: Poses, stop_after_records: int | None = None):
    """Drive with the clock ticking and the markers in view; cancel once enough steps are stored."""

    async def world() -> None:
        while True:
            clock.t += 0.05
            for frame, p in list(poses.poses.items()):
                poses.see(frame, p.T_base_frame)
            await asyncio.sleep(0.001)

    ticking = asyncio.create_task(world())
    task = asyncio.create_task(driver.drive(tick_s=0.001, poll_s=0.01))
    try:
        if stop_after_records is None:
            return await asyncio.wait_for(task, 20)
        while not task.done():
            async with driver.sessionmaker() as session:
                run = await session.get(AssemblyRun, driver.run_id)
                if run.last_completed_step + 1 >= stop_after_records:
                    break
            await asyncio.sleep(0.002)
        task.cancel()  # the worker process dies here
        return None
    finally:
        ticking.cancel()


async def test_worker_stores_every_step_and_resumes_after_a_crash(app, client, tokens):
    run_id = await make_run(client, tokens)
    clock, poses, gateway = fakes()
    first = RunDriver(app.state.sessionmaker, run_id, poses, gateway, clock)
    await drive_until(first, clock, poses, stop_after_records=4)  # crash after Gripper 1 (or a bit later)
    state = (await client.get(f"/api/v1/runs/{run_id}", headers=tokens.header("viewer"))).json()
    done_before = state["last_completed_step"] + 1
    assert 4 <= done_before < 8 and state["status"] == "running"

    clock2, poses2, gateway2 = fakes()
    second = RunDriver(app.state.sessionmaker, run_id, poses2, gateway2, clock2)
    assert await drive_until(second, clock2, poses2) == "completed"
    # The new worker started at the first step not completed: nothing before it was sent again.
    assert len(gateway2.sent) == 8 - done_before
    steps = (await client.get(f"/api/v1/runs/{run_id}/steps", headers=tokens.header("viewer"))).json()
    assert [s["step_index"] for s in steps] == list(range(8))
    assert [s["command"]["closed"] for s in steps if s["command"]["kind"] == "gripper"] == [False, True, False]
    assert np.allclose(steps[1]["poses_used"]["block0"]["T_base_frame"], T_BASE_BLOCK0)
    final = (await client.get(f"/api/v1/runs/{run_id}", headers=tokens.header("viewer"))).json()
    assert final["status"] == "completed" and final["last_completed_step"] == 7


@contextlib.asynccontextmanager
async def live_events(app):
    """The run_progress events the app's live feed hands its SSE and WebSocket subscribers, as they come."""
    seen: list[dict] = []

    async def collect() -> None:
        async with app.state.live.events() as events:
            subscribed.set()
            async for event in events:
                if event["type"] == "run_progress":
                    seen.append(event)

    subscribed = asyncio.Event()
    task = asyncio.create_task(collect())
    await subscribed.wait()
    try:
        yield seen
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def until(predicate, timeout_s: float = 5.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(0.005)


async def test_a_driven_run_tells_dashboards_each_step_and_the_end(app, client, tokens):
    run_id = await make_run(client, tokens)
    clock, poses, gateway = fakes()
    driver = RunDriver(app.state.sessionmaker, run_id, poses, gateway, clock, publish=publisher(app.state.ctx))
    async with live_events(app) as seen:
        assert await drive_until(driver, clock, poses) == "completed"
        await until(lambda: len(seen) == 10)
    assert [e["change"] for e in seen] == ["started", *["step_done"] * 8, "completed"]
    assert [e["last_completed_step"] for e in seen] == [-1, *range(8), 7]
    assert [e["blocks_placed"] for e in seen] == [0] * 8 + [1, 1]  # placed when the gripper opens at step 8
    assert [e["step"]["text"] for e in seen[1:-1]] == [emit_instruction(step) for step in PAPER_PLAN]
    assert {(e["run_id"], e["step_count"], e["error"]) for e in seen} == {(run_id, 8, None)}
    assert seen[-1]["status"] == "completed"
    board = (await client.get("/api/v1/live", headers=tokens.header("viewer"))).json()
    assert board["runs"] == [seen[-1]]  # polling sees what subscribers saw last


async def test_pause_resume_abort_are_told_to_dashboards(app, client, tokens):
    run_id, other_id = await make_run(client, tokens), await make_run(client, tokens)
    supervisor = tokens.header("supervisor")
    async with live_events(app) as heard:
        for action in ("pause", "resume", "abort"):
            assert (await client.post(f"/api/v1/runs/{run_id}/{action}", headers=supervisor)).status_code == 200
        assert (await client.post(f"/api/v1/runs/{run_id}/abort", headers=supervisor)).status_code == 409
        # The feed keeps order: once the other run's pause is heard, whatever the refusal told came before it.
        assert (await client.post(f"/api/v1/runs/{other_id}/pause", headers=supervisor)).status_code == 200
        await until(lambda: any(e["run_id"] == other_id for e in heard))
    seen = [e for e in heard if e["run_id"] == run_id]  # a refused action tells nothing
    assert [(e["change"], e["status"]) for e in seen] == [
        ("paused", "paused"),
        ("resumed", "running"),
        ("aborted", "aborted"),
    ]
    assert {(e["run_id"], e["step_count"], e["blocks_placed"], e["step"]) for e in seen} == {(run_id, 8, 0, None)}
    board = (await client.get("/api/v1/live", headers=tokens.header("viewer"))).json()
    assert [run for run in board["runs"] if run["run_id"] == run_id] == [seen[-1]]


async def test_worker_follows_pause_and_abort_from_the_api(app, client, tokens):
    run_id = await make_run(client, tokens)
    clock, poses, gateway = fakes()
    driver = RunDriver(app.state.sessionmaker, run_id, poses, gateway, clock)
    supervisor = tokens.header("supervisor")
    assert (await client.post(f"/api/v1/runs/{run_id}/pause", headers=supervisor)).status_code == 200
    requested = driver._requested_status
    polls: list[object] = []

    async def polled() -> object:  # the driver reads the status the API set
        polls.append(status := await requested())
        return status

    driver._requested_status = polled  # type: ignore[method-assign]
    task = asyncio.create_task(driver.drive(tick_s=0.001, poll_s=0.005))
    await until(lambda: len(polls) >= 20, 30.0)  # it has seen "paused" many ticks over
    assert len(gateway.sent) <= 1  # paused from the start: at most the first step went out
    assert (await client.post(f"/api/v1/runs/{run_id}/abort", headers=supervisor)).status_code == 200
    assert await asyncio.wait_for(task, 5) == "aborted"
    async with app.state.sessionmaker() as session:
        run = await session.get(AssemblyRun, run_id)
        assert run.status == "aborted"
        assert run.last_completed_step <= 0
        records = (await session.scalars(AssemblyStepRecord.__table__.select())).all()
        assert len(records) == run.last_completed_step + 1
