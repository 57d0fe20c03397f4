"""Frames of a robot on a running inspection mission reach the detect worker: each frame's detections are
stored once, equal to what the detector finds in that frame (Ultralytics on the weights; the worker runs their
ONNX export), sent to the robot (``detect`` results) and to the dashboards (``detection`` events); frames of
several robots waiting together run in one batch. Both modes (embedded: SQLite + in-process queues;
distributed: PostgreSQL + Redis)."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

import cv2
import httpx
import numpy as np
import pytest
from sqlalchemy import select, update
from websockets.asyncio.client import connect

import workers.detect
from app.core.transport import QueuedFrame
from app.detection.detector import IMAGE_SIZE_PX, SHIPPED_WEIGHTS
from app.detection.onnx_detector import cached_export
from app.inspection.models import Detection, InspectionMission
from app.live.topics import robot_topic
from app.robots.models import FrameResult
from app.streaming.frame_bus import FRAMES_QUEUED
from sim.robot_client import RobotClient
from tests.streaming.ppe import PPE_CAMERA, assert_same_boxes, direct_boxes, ppe_frames, seed_mission, with_detector
from tests.streaming.stack import serve, service_context
from workers.detect import Batcher, DetectWorker


async def _until(predicate, timeout_s: float = 30.0) -> None:
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not predicate():
        assert asyncio.get_running_loop().time() < deadline, "condition not met in time"
        await asyncio.sleep(0.02)


@pytest.fixture(scope="module")
def frames() -> list[bytes]:
    return ppe_frames(3)


@pytest.fixture(scope="module", autouse=True)
def exported_weights() -> None:
    """The shipped weights' ONNX export, which the worker runs, made (once, cached) before a worker waits for
    it: copies of the weights share it."""
    cached_export(SHIPPED_WEIGHTS, IMAGE_SIZE_PX)


async def stored_detections(settings, robot_id: int) -> list[Detection]:
    async with service_context(settings) as ctx, ctx.sessionmaker() as session:
        query = select(Detection).where(Detection.robot_id == robot_id).order_by(Detection.frame_seq, Detection.id)
        return list(await session.scalars(query))


async def test_mission_frames_are_detected_stored_once_and_pushed(deployment, frames, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr("app.streaming.stream_views.MISSION_CHECK_S", 0.0)  # the mission's start is seen at once
    settings = with_detector(deployment, tmp_path, frames, detect_processes=1)  # as deployed: a detector process
    seeded, mission_id = await seed_mission(settings, "pending")
    robot_id = seeded.robot_ids[0]
    detect_queued = FRAMES_QUEUED.labels("detect")._value.get()
    results: list[dict[str, Any]] = []
    garbage = b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 8 + b"IEND\xaeB`\x82"  # PNG outside, not inside
    with serve(settings) as server:
        dashboard = await connect(
            server.url.replace("http", "ws", 1) + f"/api/v1/live/ws?types=detection&token={seeded.viewer}"
        )
        assert json.loads(await dashboard.recv())["type"] == "snapshot"
        robot = RobotClient(server.url, robot_id, seeded.robot_tokens[0], PPE_CAMERA, on_result=results.append)
        await robot.start()
        before = await robot.send_frame(frames[0])  # the mission has not started: pose only
        await _until(lambda: any(r["seq"] == before for r in results))
        queued_before_start = FRAMES_QUEUED.labels("detect")._value.get() - detect_queued
        async with service_context(settings) as ctx, ctx.sessionmaker() as session:
            await session.execute(
                update(InspectionMission).where(InspectionMission.id == mission_id).values(status="running")
            )
            await session.commit()
        sent = [await robot.send_frame(jpeg) for jpeg in frames]
        corrupt = await robot.send_frame(garbage)
        await _until(lambda: {r["seq"] for r in results if r["kind"] == "detect"} == set(sent), 60)
        await _until(lambda: sum(e.get("seq") == corrupt for e in robot.record.errors) == 2)
        seen_live = [json.loads(await asyncio.wait_for(dashboard.recv(), 10)) for _ in sent]
        async with httpx.AsyncClient(base_url=server.url) as http:
            board = await http.get("/api/v1/live", headers={"Authorization": f"Bearer {seeded.viewer}"})
        await robot.close()
        await dashboard.close()
    stored = await stored_detections(settings, robot_id)
    detect_results = {r["seq"]: r["body"] for r in results if r["kind"] == "detect"}
    live = {e["seq"]: e for e in seen_live}
    assert queued_before_start == 0 and before not in detect_results
    assert sorted(live) == sent and sum(r["kind"] == "detect" for r in results) == len(sent)  # each once
    assert [(e["code"], e["seq"]) for e in robot.record.errors] == [("corrupt-image", corrupt)] * 2  # pose, detect
    assert {d.frame_seq for d in stored} <= set(sent)
    for seq, jpeg in zip(sent, frames, strict=True):
        rows = [d for d in stored if d.frame_seq == seq]
        expected = direct_boxes(settings, jpeg)
        assert_same_boxes(
            [{"class_name": d.class_name, "confidence": d.confidence, "box_px": d.box_px} for d in rows], expected
        )
        assert [d.dedupe_key for d in rows] == [f"{mission_id}:{robot_id}:{seq}:{i}" for i in range(len(rows))]
        assert {(d.mission_id, d.position_building_m, d.checklist_item_id) for d in rows} <= {(mission_id, None, None)}
        assert detect_results[seq]["mission_id"] == mission_id
        assert_same_boxes(detect_results[seq]["boxes"], expected)
        assert (live[seq]["robot_id"], live[seq]["mission_id"]) == (robot_id, mission_id)
        assert live[seq]["boxes"] == detect_results[seq]["boxes"]
    [live_robot] = board.json()["robots"]
    assert live_robot["detection"]["seq"] == sent[-1]
    assert live_robot["detection"]["boxes"] == detect_results[sent[-1]]["boxes"]


async def _handled_twice(settings, robot_id: int, mission_id: int, image: bytes) -> dict[str, Any]:
    """A frame handled twice by one worker, as after a worker that died between storing its detections and
    acknowledging it; the one result the robot heard (there must be only one)."""
    async with service_context(settings) as ctx:
        meta = {"seq": 7, "captured_at_s": 1.5, "received_at_s": time.time(), "mission_id": mission_id}
        await ctx.frame_bus.put(QueuedFrame("detect", robot_id, meta, image))
        [frame] = await ctx.frame_bus.take("detect", "test")
        worker = DetectWorker(ctx, "test")
        try:
            async with ctx.broker.subscribe(robot_topic(settings.key_prefix, robot_id)) as messages:
                await worker.handle(frame)
                await worker.handle(frame)  # delivered again
                heard = await asyncio.wait_for(anext(messages), 5)
                with pytest.raises(TimeoutError):
                    await asyncio.wait_for(anext(messages), 0.5)
        finally:
            worker.pool.shutdown()
        assert await ctx.frame_bus.reclaim("detect", "test", idle_s=0.0) == []  # acknowledged
        async with ctx.sessionmaker() as session:
            results = list(await session.scalars(select(FrameResult).where(FrameResult.robot_id == robot_id)))
    assert [(r.frame_seq, r.kind, r.body) for r in results] == [(7, "detect", heard["body"])]
    return heard


async def test_a_redelivered_frame_stores_and_announces_its_detections_once(deployment, frames, tmp_path) -> None:
    settings = with_detector(deployment, tmp_path, frames[:1], detect_processes=0)
    seeded, mission_id = await seed_mission(settings, "running")
    robot_id = seeded.robot_ids[0]
    heard = await _handled_twice(settings, robot_id, mission_id, frames[0])
    rows = await stored_detections(settings, robot_id)
    expected = direct_boxes(settings, frames[0])
    assert len(expected) > 0
    assert [d.dedupe_key for d in rows] == [f"{mission_id}:{robot_id}:7:{i}" for i in range(len(expected))]
    assert (heard["kind"], heard["seq"], heard["body"]["mission_id"]) == ("detect", 7, mission_id)
    assert_same_boxes(heard["body"]["boxes"], expected)


async def test_a_redelivered_frame_with_nothing_found_is_announced_once(deployment, frames, tmp_path) -> None:
    """A grey frame, with a threshold no box of it reaches: an empty result, stored and sent once."""
    settings = with_detector(deployment, tmp_path, frames[:1], detect_processes=0, detector_min_confidence=0.99)
    seeded, mission_id = await seed_mission(settings, "running")
    blank = cv2.imencode(".jpg", np.full((PPE_CAMERA["height"], PPE_CAMERA["width"], 3), 128, np.uint8))[1]
    heard = await _handled_twice(settings, seeded.robot_ids[0], mission_id, blank.tobytes())
    assert heard["body"]["boxes"] == [] and await stored_detections(settings, seeded.robot_ids[0]) == []


async def test_frames_of_several_robots_waiting_together_run_in_batches(
    deployment, frames, tmp_path, monkeypatch
) -> None:
    """Four frames of two robots handed to the worker at once, batches of at most three: two inferences (three
    frames, then one), and each frame's stored boxes are what the detector finds in it alone."""
    settings = with_detector(deployment, tmp_path, frames, detect_processes=0)
    seeded, mission_id = await seed_mission(settings, "running")
    batches: list[int] = []
    detect = workers.detect.detect
    monkeypatch.setattr(workers.detect, "detect", lambda *args: batches.append(len(args[-1])) or detect(*args))
    sent = [(seeded.robot_ids[i % 2], 10 + i, frames[i % len(frames)]) for i in range(4)]
    async with service_context(settings) as ctx:
        for robot_id, seq, jpeg in sent:
            meta = {"seq": seq, "captured_at_s": 1.0, "received_at_s": time.time(), "mission_id": mission_id}
            await ctx.frame_bus.put(QueuedFrame("detect", robot_id, meta, jpeg))
        taken = await ctx.frame_bus.take("detect", "test", count=4)
        worker = DetectWorker(ctx, "test", batch_frames=3)
        try:
            await asyncio.gather(*(worker.handle(frame) for frame in taken))
        finally:
            worker.pool.shutdown()
        assert await ctx.frame_bus.reclaim("detect", "test", idle_s=0.0) == []  # all acknowledged
    assert len(taken) == 4 and batches == [3, 1]
    for robot_id in seeded.robot_ids:
        stored = await stored_detections(settings, robot_id)
        for _, seq, jpeg in (s for s in sent if s[0] == robot_id):
            rows = [d for d in stored if d.frame_seq == seq]
            found = [{"class_name": d.class_name, "confidence": d.confidence, "box_px": d.box_px} for d in rows]
            assert_same_boxes(found, direct_boxes(settings, jpeg))
        assert len(stored) > 0


async def test_the_batcher_runs_frames_that_wait_together_and_a_failed_batch_fails_its_frames() -> None:
    """A frame at an idle detector runs at once; the five arriving meanwhile go three, then two; a batch whose
    run fails (its detector process died) fails each of its frames' handlers, and the next batch still runs."""
    runs: list[list[bytes]] = []
    first_running = asyncio.Event()
    go_on = asyncio.Event()

    async def run(images: list[bytes]) -> list[dict[str, Any]]:
        runs.append(images)
        first_running.set()
        await go_on.wait()
        if b"poison" in images:
            raise RuntimeError("the detector process died")
        return [{"boxes": [], "image": image} for image in images]

    batcher = Batcher(run, size=3, runners=1)
    first = asyncio.create_task(batcher.submit(b"a"))
    await first_running.wait()
    later = [asyncio.create_task(batcher.submit(image)) for image in (b"b", b"poison", b"c", b"d", b"e")]
    await asyncio.sleep(0)  # they are waiting now
    go_on.set()
    results = await asyncio.gather(first, *later, return_exceptions=True)
    assert runs == [[b"a"], [b"b", b"poison", b"c"], [b"d", b"e"]]
    assert results[0] == {"boxes": [], "image": b"a"}
    assert all(isinstance(r, RuntimeError) for r in results[1:4])
    assert [r["image"] for r in results[4:]] == [b"d", b"e"]
    assert batcher.running == 0 and batcher.waiting == []

    runs.clear()  # the poison frame delivered again runs alone: the frames beside it are not charged with it
    go_on.clear()
    first = asyncio.create_task(batcher.submit(b"a"))
    await asyncio.sleep(0)
    later = [asyncio.create_task(batcher.submit(image, alone=image == b"poison")) for image in (b"b", b"poison", b"c")]
    await asyncio.sleep(0)
    go_on.set()
    results = await asyncio.gather(first, *later, return_exceptions=True)
    assert runs == [[b"a"], [b"b"], [b"poison"], [b"c"]]
    assert [isinstance(r, RuntimeError) for r in results] == [False, False, True, False]
