"""The frame queue a deployment gets by default (INSITU_FRAME_QUEUE_PER_ROBOT=1), through the API: a robot's
frames that arrive while no worker takes them are each acknowledged, and each new one replaces the one waiting
(counted as dropped), so a worker that comes back starts from the newest frame. In both modes."""

from __future__ import annotations

import asyncio
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.core.settings import Settings
from app.streaming.frame_bus import FRAMES_DROPPED, FRAMES_QUEUED
from sim.robot_client import RobotClient
from tests.streaming.stack import CAMERA, mode_settings, seed, serve, service_context

FRAMES = 4


@pytest.fixture(params=["embedded", pytest.param("distributed", marks=pytest.mark.services)])
def default_deployment(request, tmp_path: Path, migrated_template: Path):
    with mode_settings(request.param, tmp_path, migrated_template) as settings:
        yield settings


async def test_the_default_queue_keeps_the_newest_frame_of_each_robot(default_deployment: Settings) -> None:
    assert default_deployment.frame_queue_per_robot == Settings().frame_queue_per_robot == 1
    seeded = await seed(default_deployment)
    robot_id = seeded.robot_ids[0]
    jpeg = cv2.imencode(".jpg", np.full((48, 64), 128, np.uint8))[1].tobytes()
    queued, dropped = FRAMES_QUEUED.labels("pose")._value.get(), FRAMES_DROPPED.labels("pose")._value.get()
    with serve(default_deployment, workers=False) as server:  # no pose worker takes them
        robot = await RobotClient(server.url, robot_id, seeded.robot_tokens[0], CAMERA.to_json()).start()
        try:
            seqs = [await robot.send_frame(jpeg) for _ in range(FRAMES)]
            async with asyncio.timeout(20):
                while robot.unacked:  # every frame acknowledged: none is lost to the robot
                    await asyncio.sleep(0.01)
        finally:
            await robot.close()
    assert FRAMES_QUEUED.labels("pose")._value.get() - queued == FRAMES
    assert FRAMES_DROPPED.labels("pose")._value.get() - dropped == FRAMES - 1
    if default_deployment.is_sqlite:
        return  # the in-process queue went with the server; the counters above are its account
    async with service_context(default_deployment) as ctx:  # Redis keeps what waits: the newest frame only
        waiting = await ctx.frame_bus.take("pose", "test", block_s=1.0, count=FRAMES)
    assert [(frame.robot_id, frame.meta["seq"]) for frame in waiting] == [(robot_id, seqs[-1])]
