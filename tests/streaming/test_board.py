"""The live board keeps the latest event of each kind per robot, run and item; late old events lose."""

from __future__ import annotations

import json

import pytest

from app.core.broker import MemoryBroker
from app.live.board import LiveBoard, matches
from app.live.topics import publish_live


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
