"""Frames the workers cannot finish, in both modes: one whose handling keeps failing becomes a dead letter the
robot hears of, without holding up the frames behind it; a result stored but not published (the publish
failed after the commit) is announced from the store when the frame is delivered again."""

from __future__ import annotations

import asyncio
import json

import pytest
from redis.exceptions import ConnectionError as RedisConnectionError
from sqlalchemy import select
from websockets.asyncio.client import connect

import workers.pose
from app.core.broker import MemoryBroker, RedisBroker
from app.robots.models import DeadLetter
from sim.robot_client import WALL_TAG_SIZE_M, RobotClient
from tests.streaming.stack import CAMERA, seed, serve, service_context, stored_seqs

POISON_SEQ = 1


async def _until(predicate, timeout_s: float = 60.0) -> None:
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not predicate():
        assert asyncio.get_running_loop().time() < deadline, "condition not met in time"
        await asyncio.sleep(0.02)


async def _dead_letters(settings) -> list[DeadLetter]:
    async with service_context(settings) as ctx, ctx.sessionmaker() as session:
        return list(await session.scalars(select(DeadLetter)))


async def test_a_frame_that_keeps_failing_is_a_dead_letter_and_holds_up_nothing(
    deployment, wall_frames, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = deployment.model_copy(update={"frame_redeliver_after_s": 1.0, "frame_max_attempts": 3})
    seeded = await seed(settings)
    robot_id = seeded.robot_ids[0]
    attempts: list[int] = []
    store = workers.pose.insert_frame_result

    async def store_failing_for_the_poison(session, frame, body, frame_path=None):
        if frame.seq == POISON_SEQ:
            attempts.append(frame.seq)
            raise ValueError("this frame breaks every store")
        return await store(session, frame, body, frame_path)

    monkeypatch.setattr(workers.pose, "insert_frame_result", store_failing_for_the_poison)
    with serve(settings) as server:
        robot = await RobotClient(
            server.url, robot_id, seeded.robot_tokens[0], CAMERA.to_json(), WALL_TAG_SIZE_M
        ).start()
        sent = [await robot.send_frame(jpeg) for jpeg, _ in wall_frames[:4]]
        await _until(lambda: len(robot.record.results) == 3 and robot.record.errors)
        later = await robot.send_frame(wall_frames[4][0])  # the stream goes on after the dead letter too
        await _until(lambda: later in robot.record.results)
        await robot.close()
    assert sent == [0, 1, 2, 3]
    assert sorted(robot.record.results) == [0, 2, 3, later]
    [error] = robot.record.errors
    assert (error["code"], error["seq"], error["kind"]) == ("frame-failed", POISON_SEQ, "pose")
    assert "after 3 attempts" in error["detail"] and "this frame breaks every store" in error["detail"]
    assert attempts == [POISON_SEQ] * 3  # tried three times, then never again
    [letter] = await _dead_letters(settings)
    assert (letter.robot_id, letter.stream, letter.frame_seq, letter.attempts) == (robot_id, "pose", POISON_SEQ, 3)
    assert letter.error == "ValueError: this frame breaks every store"
    assert letter.meta["seq"] == POISON_SEQ and letter.meta["camera"]["width"] == CAMERA.width
    assert await stored_seqs(settings, robot_id) == [0, 2, 3, later]


async def test_a_result_whose_publish_failed_after_the_commit_is_announced_from_the_store(
    deployment, wall_frames, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = deployment.model_copy(update={"frame_redeliver_after_s": 1.0})
    seeded = await seed(settings)
    robot_id = seeded.robot_ids[0]
    broker = MemoryBroker if settings.broker_url.startswith("memory://") else RedisBroker
    publish = broker.publish
    failed: list[int] = []

    async def publish_failing_once(self, topic: str, message: dict) -> None:
        if message.get("type") == "result" and not failed:
            failed.append(message["seq"])
            raise RedisConnectionError("the broker went away after the commit")
        await publish(self, topic, message)

    monkeypatch.setattr(broker, "publish", publish_failing_once)
    with serve(settings) as server:
        ws_url = server.url.replace("http", "ws", 1) + f"/api/v1/live/ws?types=tag_poses&token={seeded.viewer}"
        async with connect(ws_url) as dashboard:
            assert json.loads(await dashboard.recv())["type"] == "snapshot"
            robot = await RobotClient(
                server.url, robot_id, seeded.robot_tokens[0], CAMERA.to_json(), WALL_TAG_SIZE_M
            ).start()
            sent = [await robot.send_frame(jpeg) for jpeg, _ in wall_frames[:3]]
            await _until(lambda: len(robot.record.results) == len(sent))
            heard = [json.loads(await asyncio.wait_for(dashboard.recv(), 30))["seq"] for _ in sent]
            await robot.close()
    assert len(failed) == 1 and failed[0] in sent  # one publish failed, after its result was stored
    assert sorted(robot.record.results) == sent  # and the robot heard every result all the same
    assert sorted(heard) == sent  # so did the dashboard
    assert await stored_seqs(settings, robot_id) == sent  # each stored once
