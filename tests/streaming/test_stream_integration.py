"""Robots stream frames through the real protocol and get their tag poses back; dashboards see them live.

Every test runs in both modes (embedded: SQLite + in-process queues; distributed: PostgreSQL + Redis).
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import select
from websockets.asyncio.client import connect

from app.inspection.models import InspectionMission
from app.robots.models import FrameResult, Robot
from app.streaming import protocol
from app.streaming.frame_bus import FRAMES_QUEUED
from sim.robot_client import WALL_TAG_SIZE_M, RobotClient, wall_tag_poses
from tests.streaming.stack import CAMERA, seed, serve, service_context, stored_seqs

HELLO_CAMERA = CAMERA.to_json()


async def _until(predicate, timeout_s: float = 20.0) -> None:
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not predicate():
        if asyncio.get_running_loop().time() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.02)


def _ws(url: str, path: str) -> str:
    return url.replace("http", "ws", 1) + path


async def test_frames_come_back_as_true_tag_poses_stored_once(deployment, wall_frames) -> None:
    deployment = deployment.model_copy(update={"pose_processes": 1})  # as deployed: an estimator process
    seeded = await seed(deployment)
    robot_id = seeded.robot_ids[0]
    with serve(deployment) as server:
        dashboard = await connect(_ws(server.url, f"/api/v1/live/ws?types=tag_poses&token={seeded.viewer}"))
        snapshot = json.loads(await dashboard.recv())
        assert snapshot["type"] == "snapshot"
        robot = await RobotClient(server.url, robot_id, seeded.robot_tokens[0], HELLO_CAMERA, WALL_TAG_SIZE_M).start()
        assert robot.record.welcomes[0]["last_acked_seq"] == -1
        for jpeg, _ in wall_frames:
            await robot.send_frame(jpeg, {"odometry": {"x_m": 1.0, "y_m": 2.0, "yaw_rad": 0.5}})
        await _until(lambda: len(robot.record.results) == len(wall_frames))
        seen_live = [json.loads(await asyncio.wait_for(dashboard.recv(), 10)) for _ in wall_frames]
        async with httpx.AsyncClient(base_url=server.url) as http:
            board = await http.get("/api/v1/live", headers={"Authorization": f"Bearer {seeded.viewer}"})
            one = await http.get(
                f"/api/v1/live/robots/{robot_id}", headers={"Authorization": f"Bearer {seeded.viewer}"}
            )
        await robot.close()
        await dashboard.close()
    T_world_tag = wall_tag_poses()
    for seq, (_, T_camera_world) in enumerate(wall_frames):
        tags = robot.record.results[seq]["body"]["tags"]
        assert sorted(t["id"] for t in tags) == sorted(T_world_tag)
        for tag in tags:
            truth = T_camera_world @ T_world_tag[tag["id"]]
            assert np.linalg.norm(np.asarray(tag["T_camera_tag"])[:3, 3] - truth[:3, 3]) < 0.002
    assert await stored_seqs(deployment, robot_id) == list(range(len(wall_frames)))
    assert sorted(e["seq"] for e in seen_live) == list(range(len(wall_frames)))
    assert {e["robot_id"] for e in seen_live} == {robot_id}
    assert board.status_code == 200
    [live_robot] = board.json()["robots"]
    assert live_robot["tag_poses"]["seq"] == len(wall_frames) - 1
    assert one.json()["tag_poses"]["seq"] == len(wall_frames) - 1


async def test_bad_messages_get_errors_and_the_stream_goes_on(deployment, wall_frames) -> None:
    settings = deployment.model_copy(update={"max_frame_bytes": 400_000})
    seeded = await seed(settings)
    jpeg = wall_frames[0][0]
    with serve(settings) as server:
        robot = await RobotClient(server.url, seeded.robot_ids[0], seeded.robot_tokens[0], HELLO_CAMERA).start()
        other = await RobotClient(
            server.url, seeded.robot_ids[1], seeded.robot_tokens[1], {"name": "scout-2-front"}
        ).start()
        await robot.send_raw(protocol.encode_frame(100, 0.0, jpeg[: len(jpeg) // 2]))  # truncated JPEG
        await robot.send_raw(protocol.encode_frame(101, 0.0, jpeg + b"\0" * 500_000))  # too large
        await robot.send_raw(json.dumps({"type": "teleport"}))
        await robot.send_raw(protocol.encode_frame(102, 0.0, jpeg, {"robot_id": seeded.robot_ids[1]}))
        await robot.send_raw("{not json")
        garbage = b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 8 + b"IEND\xaeB`\x82"  # PNG outside, not inside
        await robot.send_raw(protocol.encode_frame(103, 0.0, garbage))
        await _until(lambda: len(robot.record.errors) == 6)
        robot.next_seq = 104
        good = await robot.send_frame(jpeg)
        other_seq = await other.send_frame(jpeg)
        await _until(lambda: good in robot.record.results and other_seq in other.record.results)
        await robot.close()
        await other.close()
    codes = {(e["code"], e.get("seq")) for e in robot.record.errors}
    assert codes == {
        ("corrupt-image", 100),
        ("oversized-frame", None),
        ("unknown-type", None),
        ("wrong-robot", 102),
        ("bad-json", None),
        ("corrupt-image", 103),
    }
    assert await stored_seqs(deployment, seeded.robot_ids[0]) == [good]
    assert await stored_seqs(deployment, seeded.robot_ids[1]) == [other_seq]


async def test_only_the_robots_own_token_may_stream(deployment) -> None:
    seeded = await seed(deployment)
    robot_id = seeded.robot_ids[0]
    path = f"/api/v1/robots/{robot_id}/stream"
    cases = [(None, 4401), (seeded.viewer, 4403), (seeded.admin, 4403), (seeded.robot_tokens[1], 4403)]
    with serve(deployment, workers=False) as server:
        for token, code in cases:
            headers = {"Authorization": f"Bearer {token}"} if token else {}
            async with connect(_ws(server.url, path), additional_headers=headers) as socket:
                error = json.loads(await socket.recv())
                await socket.wait_closed()
            assert error["type"] == "error"
            assert socket.close_code == code, token
        async with connect(_ws(server.url, f"/api/v1/live/ws?token={seeded.robot_tokens[0]}")) as socket:
            assert json.loads(await socket.recv())["code"] == "forbidden"
            await socket.wait_closed()
        assert socket.close_code == 4403


async def test_commands_and_telemetry_cross_the_stream(deployment) -> None:
    seeded = await seed(deployment)
    robot_id = seeded.robot_ids[1]
    admin = {"Authorization": f"Bearer {seeded.admin}"}
    with serve(deployment, workers=False) as server:
        robot = await RobotClient(server.url, robot_id, seeded.robot_tokens[1], {"name": "scout-2-front"}).start()
        async with httpx.AsyncClient(base_url=server.url, headers=admin) as http:
            sent = await http.post(
                f"/api/v1/robots/{robot_id}/commands",
                json={"command": "goal", "goal": {"x_m": 3.0, "y_m": -1.0, "yaw_rad": 1.57}},
            )
            invalid = await http.post(f"/api/v1/robots/{robot_id}/commands", json={"command": "fly"})
            await _until(lambda: len(robot.record.commands) == 1)
            url = f"/api/v1/live/events?types=robot_pose&robot_id={robot_id}"
            not_streaming = await http.get(url)
            async with http.stream("GET", url, headers={"Accept": "text/event-stream"}) as sse:
                lines = sse.aiter_lines()
                assert (await anext(lines)).startswith("event: snapshot")
                await robot.send_telemetry({"x_m": 4.0, "y_m": 5.0, "yaw_rad": 0.25}, battery_pct=80.0)
                event = None
                async for line in lines:
                    if line.startswith("data:"):
                        event = json.loads(line[5:])
                        if event.get("type") == "robot_pose":
                            break
            await robot.close()
    assert sent.status_code == 202
    assert not_streaming.status_code == 406
    assert invalid.status_code == 422
    assert robot.record.commands == [
        {"type": "command", "command": "goal", "goal": {"x_m": 3.0, "y_m": -1.0, "yaw_rad": 1.57}}
    ]
    assert event is not None and (event["x_m"], event["y_m"], event["battery_pct"]) == (4.0, 5.0, 80.0)
    async with service_context(deployment) as ctx, ctx.sessionmaker() as session:
        state = (await session.get(Robot, robot_id)).state
    assert (state["pose"], state["battery_pct"], state["capabilities"]) == (
        {"x_m": 4.0, "y_m": 5.0, "yaw_rad": 0.25},
        80.0,
        ["frames", "telemetry"],
    )


async def test_a_restarted_api_resumes_the_stream_after_the_last_ack(deployment, wall_frames) -> None:
    seeded = await seed(deployment)
    robot_id = seeded.robot_ids[0]
    frames = [jpeg for jpeg, _ in wall_frames]
    with serve(deployment) as server:
        port = server.port
        robot = await RobotClient(server.url, robot_id, seeded.robot_tokens[0], HELLO_CAMERA).start()
        for jpeg in frames[:3]:
            await robot.send_frame(jpeg)
        await _until(lambda: len(robot.record.results) == 3)
    await _until(lambda: not robot.connected, 10)
    for jpeg in frames[3:]:  # while the API is away: kept until acknowledged
        await robot.send_frame(jpeg)
    assert sorted(robot.unacked) == [3, 4, 5]
    with serve(deployment, port=port):
        await robot.wait_connected(15)
        await _until(lambda: len(robot.record.results) == len(frames))
        await robot.close()
    assert [w["last_acked_seq"] for w in robot.record.welcomes] == [-1, 2]
    assert robot.unacked == {}
    assert await stored_seqs(deployment, robot_id) == list(range(len(frames)))


@pytest.mark.parametrize("path", ["/healthz", "/readyz"])
async def test_health_in_both_modes(deployment, path: str) -> None:
    with serve(deployment, workers=False) as server:
        async with httpx.AsyncClient(base_url=server.url) as http:
            response = await http.get(path)
    assert response.status_code == 200


async def test_a_silent_robot_is_dropped_and_a_pinging_one_kept(deployment, monkeypatch) -> None:
    monkeypatch.setattr("app.streaming.stream_views.HEARTBEAT_S", 0.2)
    seeded = await seed(deployment)
    robot_id = seeded.robot_ids[1]
    hello = {"type": "hello", "v": 1, "robot_id": robot_id, "camera": {"name": "scout-2-front"}}
    with serve(deployment, workers=False) as server:
        pinging = await RobotClient(server.url, robot_id, seeded.robot_tokens[1], {"name": "scout-2-front"}).start()
        headers = {"Authorization": f"Bearer {seeded.robot_tokens[1]}"}
        async with connect(_ws(server.url, f"/api/v1/robots/{robot_id}/stream"), additional_headers=headers) as silent:
            await silent.send(json.dumps(hello))
            assert json.loads(await silent.recv())["type"] == "welcome"
            error = json.loads(await asyncio.wait_for(silent.recv(), 5))
            await silent.wait_closed()
        still_connected = pinging.connected
        await pinging.close()
    assert (error["code"], silent.close_code) == ("heartbeat-timeout", 1008)
    assert still_connected and len(pinging.record.welcomes) == 1


async def test_a_running_mission_routes_frames_to_detection_and_keeps_them_as_evidence(deployment, wall_frames) -> None:
    seeded = await seed(deployment)
    robot_id = seeded.robot_ids[0]
    async with service_context(deployment) as ctx, ctx.sessionmaker() as session:
        session.add(InspectionMission(site_id=seeded.site_id, robot_id=robot_id, name="level 2", status="running"))
        await session.commit()
    detect_before = FRAMES_QUEUED.labels("detect")._value.get()
    heard: list[dict] = []
    with serve(deployment) as server:
        robot = RobotClient(server.url, robot_id, seeded.robot_tokens[0], HELLO_CAMERA, on_result=heard.append)
        await robot.start()
        sent = [await robot.send_frame(jpeg) for jpeg, _ in wall_frames[:2]]
        expected = {(seq, kind) for seq in sent for kind in ("pose", "detect")}
        await _until(lambda: {(r["seq"], r["kind"]) for r in heard} == expected)
        await robot.close()
    assert FRAMES_QUEUED.labels("detect")._value.get() - detect_before == 2
    async with service_context(deployment) as ctx, ctx.sessionmaker() as session:
        stored = sorted((r.frame_seq, r.kind, r.frame_path) for r in await session.scalars(select(FrameResult)))
    assert [(seq, kind) for seq, kind, _ in stored] == sorted(expected)
    paths = [path for _, kind, path in stored if kind == "pose"]  # the pose worker keeps the frame as evidence
    assert [Path(p).read_bytes() for p in paths] == [jpeg for jpeg, _ in wall_frames[:2]]
