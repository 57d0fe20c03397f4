"""The live board keeps the latest event of each kind per robot, run and item; late old events lose. Assembly
runs tell their progress live and on the board, in both modes."""

from __future__ import annotations

import asyncio
import json

import httpx
import pytest
from websockets.asyncio.client import connect

from app.core.broker import MemoryBroker
from app.live.board import LiveBoard, matches
from app.live.topics import publish_live
from tests.e2e.first_block import DESIGN, first_block_plan_text
from tests.streaming.stack import seed, serve
from tests.streaming.test_stream_integration import _ws


def test_latest_event_per_robot_wins_by_sequence_then_time() -> None:
    board = LiveBoard()
    assert board.apply({"type": "tag_poses", "robot_id": 1, "seq": 5, "body": {"n": 5}})
    assert not board.apply({"type": "tag_poses", "robot_id": 1, "seq": 4, "body": {"n": 4}})  # late, older
    assert board.apply({"type": "robot_pose", "robot_id": 1, "x_m": 1.0, "t_s": 10.0})
    assert not board.apply({"type": "robot_pose", "robot_id": 1, "x_m": 0.0, "t_s": 9.0})
    assert board.apply({"type": "robot_pose", "robot_id": 2, "x_m": 2.0, "t_s": 11.0})
    assert not board.apply({"type": "robot_pose", "x_m": 2.0})  # about no robot
    assert not board.apply({"type": "weather", "robot_id": 1})
    assert board.version == 3
    one = board.robot(1)
    assert (one["tag_poses"]["body"], one["pose"]["x_m"], one["detection"]) == ({"n": 5}, 1.0, None)
    assert [r["robot_id"] for r in board.snapshot()["robots"]] == [1, 2]


def test_runs_and_items_are_kept_per_id() -> None:
    board = LiveBoard()
    board.apply({"type": "run_progress", "run_id": 2, "last_completed_step": 3, "t_s": 1.0})
    board.apply({"type": "run_progress", "run_id": 2, "last_completed_step": 4, "t_s": 2.0})
    board.apply({"type": "item_status", "mission_id": 1, "checklist_item_id": 8, "status": "verified", "t_s": 1.0})
    board.apply({"type": "item_status", "mission_id": 1, "checklist_item_id": 9, "status": "pending", "t_s": 1.0})
    snapshot = board.snapshot()
    assert [r["last_completed_step"] for r in snapshot["runs"]] == [4]
    assert [(i["checklist_item_id"], i["status"]) for i in snapshot["items"]] == [(8, "verified"), (9, "pending")]
    assert json.loads(json.dumps(snapshot)) == snapshot


def test_subscriber_filters() -> None:
    event = {"type": "tag_poses", "robot_id": 3}
    assert matches(event, None, None) and matches(event, {"tag_poses"}, 3)
    assert not matches(event, {"robot_pose"}, None) and not matches(event, None, 4)


async def test_publish_live_stamps_and_checks_the_type() -> None:
    broker = MemoryBroker()
    async with broker.subscribe("p:live") as events:
        await publish_live(broker, "p:", {"type": "run_progress", "run_id": 1})
        event = await anext(aiter(events))
    assert event["run_id"] == 1 and event["t_s"] > 0
    with pytest.raises(ValueError):
        await publish_live(broker, "p:", {"type": "gossip"})


async def _run_progress(socket, until_status: set[str], timeout_s: float) -> list[dict]:
    """run_progress events from a live WebSocket (after its snapshot) until one has a status of ``until_status``."""
    assert json.loads(await socket.recv())["type"] == "snapshot"
    seen: list[dict] = []
    async with asyncio.timeout(timeout_s):
        while not seen or seen[-1]["status"] not in until_status:
            seen.append(json.loads(await socket.recv()))
    return seen


async def _plan(http: httpx.AsyncClient, text: str, design: dict | None = None) -> int:
    body = {"name": "first block", "text": text}
    if design is not None:
        created = await http.post("/api/v1/designs", json=design)
        assert created.status_code == 201, created.text
        body["wall_design_id"] = created.json()["id"]
    plan = await http.post("/api/v1/plans", json=body)
    assert plan.status_code == 201, plan.text
    return plan.json()["id"]


@pytest.mark.slow
async def test_a_run_on_the_simulated_site_is_seen_live_and_on_the_board(deployment) -> None:
    seeded = await seed(deployment)
    with serve(deployment) as server:  # the achiever worker inside drives the run on a simulated site
        async with (
            httpx.AsyncClient(base_url=server.url, headers={"Authorization": f"Bearer {seeded.admin}"}) as http,
            connect(_ws(server.url, f"/api/v1/live/ws?types=run_progress&token={seeded.viewer}")) as socket,
        ):
            plan_id = await _plan(http, first_block_plan_text(), DESIGN)  # 9 steps: pick, place, retreat
            arm = {"site_id": seeded.site_id, "name": "kuka", "kind": "kuka"}  # a run needs an arm
            arm_id = (await http.post("/api/v1/robots", json=arm)).json()["id"]
            run = await http.post("/api/v1/runs", json={"plan_id": plan_id, "robot_id": arm_id})
            run_id = run.json()["id"]
            seen = await _run_progress(socket, {"completed", "failed"}, 120.0)
            board = (await http.get("/api/v1/live")).json()
    assert [e["change"] for e in seen] == ["started", *["step_done"] * 9, "completed"]
    assert [e["last_completed_step"] for e in seen] == [-1, *range(9), 8]
    assert seen[-1]["blocks_placed"] == 1 and seen[-1]["status"] == "completed" and seen[-1]["error"] is None
    assert seen[-1]["step"] == {"index": 8, "text": first_block_plan_text().splitlines()[-1]}
    assert {(e["run_id"], e["robot_id"], e["step_count"]) for e in seen} == {(run_id, arm_id, 9)}
    assert board["runs"] == [seen[-1]]


async def test_pause_resume_abort_are_seen_live_and_on_the_board(deployment) -> None:
    seeded = await seed(deployment)
    with serve(deployment, workers=False) as server:  # no achiever: only the API changes the run
        async with (
            httpx.AsyncClient(base_url=server.url, headers={"Authorization": f"Bearer {seeded.admin}"}) as http,
            connect(_ws(server.url, f"/api/v1/live/ws?types=run_progress&token={seeded.viewer}")) as socket,
        ):
            plan_id = await _plan(http, "Gripper 0\nGripper 1\nGripper 0\n")
            run_id = (await http.post("/api/v1/runs", json={"plan_id": plan_id})).json()["id"]
            for action in ("pause", "resume", "abort"):
                assert (await http.post(f"/api/v1/runs/{run_id}/{action}")).status_code == 200
            seen = await _run_progress(socket, {"aborted"}, 10.0)
            board = (await http.get("/api/v1/live")).json()
    assert [(e["change"], e["status"]) for e in seen] == [
        ("paused", "paused"),
        ("resumed", "running"),
        ("aborted", "aborted"),
    ]
    assert {(e["run_id"], e["step_count"], e["last_completed_step"]) for e in seen} == {(run_id, 3, -1)}
    assert board["runs"] == [seen[-1]]
