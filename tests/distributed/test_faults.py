"""The distributed mode on the real PostgreSQL and Redis: a pose worker process and a detect worker process
killed while they hold a frame, a job worker process killed in the middle of a job, the database going away
and coming back, Redis going away, and two API servers (each with its own engine, Redis connections and live
board, as two processes would have) sharing robots, commands and dashboards."""

from __future__ import annotations

import asyncio
import base64
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import redis
from sqlalchemy import select
from websockets.asyncio.client import connect

from app.core.context import ServiceContext
from app.core.settings import Settings
from app.inspection.models import Detection
from app.jobs.models import Job
from app.jobs.service import enqueue
from app.streaming.frame_bus import create_frame_bus
from app.vision.bundles import calibration_rig
from app.vision.jobs import CALIBRATE_INTRINSICS
from app.vision.models import CameraRecord
from sim.render import Renderer
from sim.robot_client import WALL_TAG_SIZE_M, RobotClient
from tests.distributed.proxy import TcpProxy
from tests.pg import PG_PORT
from tests.streaming.ppe import PPE_CAMERA, direct_boxes, ppe_frames, seed_mission, with_detector
from tests.streaming.stack import CAMERA, mode_settings, seed, serve, service_context, stored_seqs
from tests.vision.conftest import FIREFLY as CALIBRATION_CAMERA
from tests.vision.conftest import render_rig_pngs

pytestmark = pytest.mark.services
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def distributed(tmp_path: Path, migrated_template: Path):
    with mode_settings(
        "distributed",
        tmp_path,
        migrated_template,
        frame_queue_per_robot=64,
        frame_redeliver_after_s=1.0,
        pose_processes=0,
        detect_processes=0,
    ) as settings:
        yield settings


@pytest.fixture(scope="module")
def frames() -> list[bytes]:
    from sim.robot_client import tag_wall_frames

    return [jpeg for jpeg, _ in tag_wall_frames(CAMERA, 4, seed=3)]


def _worker(settings: Settings, name: str = "pose") -> subprocess.Popen[bytes]:
    """``insitu worker NAME`` as a process of its own, on the deployment's PostgreSQL and Redis."""
    env = {
        **os.environ,
        "INSITU_DATABASE_URL": settings.database_url,
        "INSITU_BROKER_URL": settings.broker_url,
        "INSITU_KEY_PREFIX": settings.key_prefix,
        "INSITU_FRAME_REDELIVER_AFTER_S": str(settings.frame_redeliver_after_s),
        "INSITU_POSE_PROCESSES": str(settings.pose_processes),
        "INSITU_DETECT_PROCESSES": str(settings.detect_processes),
        "INSITU_DETECTOR_MIN_CONFIDENCE": str(settings.detector_min_confidence),
        "INSITU_JOB_STALE_AFTER_S": str(settings.job_stale_after_s),
        "INSITU_DATA_DIR": str(settings.data_dir),
        "INSITU_LOG_LEVEL": "WARNING",
    }
    if settings.detector_weights is not None:
        env["INSITU_DETECTOR_WEIGHTS"] = str(settings.detector_weights)
    return subprocess.Popen([sys.executable, "-m", "app.cli", "worker", name], cwd=ROOT, env=env)


def _stop(*processes: subprocess.Popen[bytes] | None) -> None:
    """End the worker processes still running."""
    for process in processes:
        if process is not None and process.poll() is None:
            process.send_signal(signal.SIGTERM)
            process.wait(10)


def _held_by(settings: Settings, robot_id: int, pid: int, stream: str = "pose") -> list[bytes]:
    """Entry ids of the robot's frames that the worker process ``pid`` has taken and not acknowledged."""
    client = redis.Redis.from_url(settings.broker_url)
    try:
        pending = client.xpending_range(f"{settings.key_prefix}frames:{stream}:{robot_id}", "workers", "-", "+", 100)
    except redis.ResponseError:
        return []
    finally:
        client.close()
    return [p["message_id"] for p in pending if f":{pid}:".encode() in p["consumer"]]


async def _hear(dashboard, heard: list[int]) -> None:
    """Keep the sequence number of every live event the dashboard hears (after its snapshot)."""
    assert json.loads(await dashboard.recv())["type"] == "snapshot"
    async for raw in dashboard:
        heard.append(json.loads(raw)["seq"])


async def test_a_worker_killed_holding_a_frame_loses_and_duplicates_nothing(distributed, frames) -> None:
    seeded = await seed(distributed)
    robot_id = seeded.robot_ids[0]
    count = 24
    first = _worker(distributed)
    second = None
    heard: list[int] = []
    try:
        with serve(distributed, workers=False) as server:
            live = server.url.replace("http", "ws", 1) + f"/api/v1/live/ws?types=tag_poses&token={seeded.viewer}"
            dashboard = await connect(live)
            hearing = asyncio.create_task(_hear(dashboard, heard))
            robot = await RobotClient(
                server.url, robot_id, seeded.robot_tokens[0], CAMERA.to_json(), WALL_TAG_SIZE_M
            ).start()
            for i in range(count):
                await robot.send_frame(frames[i % len(frames)])
            deadline = time.monotonic() + 60
            while not (held := _held_by(distributed, robot_id, first.pid)):
                assert time.monotonic() < deadline, "the first worker never took a frame"
                await asyncio.sleep(0.003)
            first.send_signal(signal.SIGKILL)
            first.wait(10)
            stored_at_kill = await stored_seqs(distributed, robot_id)
            second = _worker(distributed)
            deadline = time.monotonic() + 60
            while len(await stored_seqs(distributed, robot_id)) < count or len(robot.record.results) < count:
                assert time.monotonic() < deadline, "frames were lost"
                await asyncio.sleep(0.2)
            await asyncio.sleep(1.5)  # a redelivery after this point would show as a duplicate below
            await robot.close()
            hearing.cancel()
            await dashboard.close()
    finally:
        _stop(first, second)
    assert held, "the kill did not find the worker holding a frame"
    assert len(stored_at_kill) < count
    assert await stored_seqs(distributed, robot_id) == list(range(count))  # each frame once, none lost
    assert sorted(robot.record.results) == list(range(count))  # the robot heard every result
    assert sorted(set(heard)) == list(range(count))  # and so did the dashboard (at least once each)
    assert _held_by(distributed, robot_id, first.pid) == []  # what the dead worker held was taken over


def _stream_length(settings: Settings, stream: str, robot_id: int) -> int:
    """Frames of the robot in the stream: waiting, or held by a worker (an acknowledged one is deleted)."""
    client = redis.Redis.from_url(settings.broker_url)
    try:
        return client.xlen(f"{settings.key_prefix}frames:{stream}:{robot_id}")
    finally:
        client.close()


async def _detections_per_frame(settings: Settings, mission_id: int, robot_id: int, seqs: list[int]) -> list[int]:
    """How many detections are stored for each frame, counted by the frame's dedupe key prefix."""
    async with service_context(settings) as ctx, ctx.sessionmaker() as session:
        keys = list(await session.scalars(select(Detection.dedupe_key).where(Detection.mission_id == mission_id)))
    return [sum(key.startswith(f"{mission_id}:{robot_id}:{seq}:") for key in keys) for seq in seqs]


async def test_a_detect_worker_killed_mid_work_loses_and_duplicates_no_detection(distributed, tmp_path) -> None:
    jpegs = ppe_frames(8)
    settings = with_detector(distributed, tmp_path, jpegs)  # on a thread, as in the fixture
    seeded, mission_id = await seed_mission(settings, "running")
    robot_id = seeded.robot_ids[0]
    expected = [len(direct_boxes(settings, jpeg)) for jpeg in jpegs]
    first, second = _worker(settings, "detect"), None
    heard: list[int] = []
    try:
        with serve(settings, workers=False) as server:
            live = server.url.replace("http", "ws", 1) + f"/api/v1/live/ws?types=detection&token={seeded.viewer}"
            dashboard = await connect(live)
            hearing = asyncio.create_task(_hear(dashboard, heard))
            robot = await RobotClient(server.url, robot_id, seeded.robot_tokens[0], PPE_CAMERA).start()
            # Two frames first: once they are done the worker is up and warm, and takes the next ones as they come
            # (frames already waiting when it starts are taken in one batch: held, then all finished at once).
            sent = [await robot.send_frame(jpeg) for jpeg in jpegs[:2]]
            deadline = time.monotonic() + 60
            while len(robot.record.results) < 2 or _stream_length(settings, "detect", robot_id) > 0:
                assert time.monotonic() < deadline and first.poll() is None, "the first worker finished no frame"
                await asyncio.sleep(0.01)

            async def holding() -> tuple[list[bytes], int]:  # watched while the other frames are sent
                deadline = time.monotonic() + 60
                while True:
                    held = _held_by(settings, robot_id, first.pid, "detect")
                    finished = len(jpegs) - _stream_length(settings, "detect", robot_id)
                    if held and 2 <= finished < len(jpegs):
                        return held, finished
                    assert time.monotonic() < deadline and first.poll() is None, "the first worker never got that far"
                    await asyncio.sleep(0.002)

            watch = asyncio.create_task(holding())  # kill it holding a frame, after it finished some
            for jpeg in jpegs[2:]:
                sent.append(await robot.send_frame(jpeg))
                await asyncio.sleep(0.02)  # a robot's frames come apart: each can be seen held
            held, finished = await watch
            first.send_signal(signal.SIGKILL)
            first.wait(10)
            second = _worker(settings, "detect")
            deadline = time.monotonic() + 60
            while _stream_length(settings, "detect", robot_id) > 0 or len(robot.record.results) < len(sent):
                assert time.monotonic() < deadline, "frames were lost"
                await asyncio.sleep(0.2)
            await robot.close()
            hearing.cancel()
            await dashboard.close()
    finally:
        _stop(first, second)
    assert sum(expected) > 0, "the detector found nothing: the counts below would prove nothing"
    assert held and 2 <= finished < len(sent)  # killed mid-work
    assert await _detections_per_frame(settings, mission_id, robot_id, sent) == expected  # each once, none lost
    assert sorted(robot.record.results) == sent  # the robot heard every frame's boxes
    assert [len(robot.record.results[seq]["body"]["boxes"]) for seq in sent] == expected
    assert sorted(set(heard)) == sent  # and so did the dashboard
    assert _held_by(settings, robot_id, first.pid, "detect") == []  # what the dead worker held was taken over


async def test_database_down_answers_503_and_recovers_by_itself(distributed) -> None:
    seeded = await seed(distributed)
    with TcpProxy(PG_PORT) as proxy:
        proxied = distributed.model_copy(
            update={"database_url": distributed.database_url.replace(f":{PG_PORT}/", f":{proxy.port}/")}
        )
        with serve(proxied, workers=False) as server:
            async with httpx.AsyncClient(
                base_url=server.url, headers={"Authorization": f"Bearer {seeded.admin}"}
            ) as http:
                assert (await http.get("/api/v1/robots")).status_code == 200
                proxy.down()
                down = await http.get("/api/v1/robots")
                again = await http.get(f"/api/v1/robots/{seeded.robot_ids[0]}")
                ready = await http.get("/readyz")
                stream_url = server.url.replace("http", "ws", 1) + f"/api/v1/robots/{seeded.robot_ids[0]}/stream"
                async with connect(
                    stream_url, additional_headers={"Authorization": f"Bearer {seeded.robot_tokens[0]}"}
                ) as ws:
                    stream_error = json.loads(await ws.recv())
                    await ws.wait_closed()
                proxy.up()
                deadline = time.monotonic() + 15
                while (back := await http.get("/api/v1/robots")).status_code != 200:
                    assert time.monotonic() < deadline, back.text
                    await asyncio.sleep(0.2)
                assert (await http.get("/readyz")).status_code == 200
    for response in (down, again):
        assert response.status_code == 503
        assert response.headers["content-type"] == "application/problem+json"
        assert response.headers["retry-after"] == str(distributed.db_retry_after_s)
    assert ready.status_code == 503 and ready.json()["checks"] == {"database": False, "broker": True}
    assert len(back.json()) == 2
    assert (stream_error["code"], ws.close_code) == ("unavailable", 1013)


async def test_redis_down_shows_in_readyz_refuses_frames_and_spares_the_embedded_mode(
    distributed, frames, tmp_path: Path, migrated_template: Path
) -> None:
    seeded = await seed(distributed)
    robot_id = seeded.robot_ids[0]
    (tmp_path / "embedded").mkdir()
    with TcpProxy(6379) as proxy, mode_settings("embedded", tmp_path / "embedded", migrated_template) as embedded:
        embedded_seeded = await seed(embedded)
        proxied = distributed.model_copy(
            update={"broker_url": distributed.broker_url.replace(":6379/", f":{proxy.port}/")}
        )
        with serve(proxied) as server, serve(embedded) as embedded_server:
            async with httpx.AsyncClient(base_url=server.url) as http:
                robot = await RobotClient(
                    server.url, robot_id, seeded.robot_tokens[0], CAMERA.to_json(), WALL_TAG_SIZE_M
                ).start()
                proxy.down()
                ready = await http.get("/readyz")
                embedded_ready = await http.get(embedded_server.url + "/readyz")
                embedded_robot = await RobotClient(
                    embedded_server.url, embedded_seeded.robot_ids[0], embedded_seeded.robot_tokens[0], CAMERA.to_json()
                ).start()
                embedded_seq = await embedded_robot.send_frame(frames[0])
                refused = await robot.send_frame(frames[0])
                await _wait_for(lambda: any(e.get("seq") == refused for e in robot.record.errors))
                # the embedded server's first result waits for its estimator processes to start (slow on a loaded host)
                await _wait_for(lambda: embedded_seq in embedded_robot.record.results, 60.0)
                await embedded_robot.close()
                proxy.up()
                deadline = time.monotonic() + 15
                while (await http.get("/readyz")).status_code != 200:
                    assert time.monotonic() < deadline
                    await asyncio.sleep(0.2)
                accepted = await robot.send_frame(frames[1])
                deadline = time.monotonic() + 20
                while await stored_seqs(distributed, robot_id) != [accepted]:
                    assert time.monotonic() < deadline, "streaming did not come back with Redis"
                    await asyncio.sleep(0.2)
                await robot.close()
    assert ready.status_code == 503 and ready.json()["checks"] == {"database": True, "broker": False}
    assert embedded_ready.status_code == 200
    assert [e["code"] for e in robot.record.errors if e.get("seq") == refused] == ["unavailable"]
    assert refused not in robot.record.acked and accepted in robot.record.acked  # refused, never falsely acked


async def _wait_for(predicate, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not met in time"
        await asyncio.sleep(0.02)


async def test_two_api_servers_share_robots_commands_and_dashboards(distributed, frames) -> None:
    seeded = await seed(distributed)
    robot_id = seeded.robot_ids[0]
    admin = {"Authorization": f"Bearer {seeded.admin}"}
    with serve(distributed) as first, serve(distributed, workers=False) as second:
        robot = await RobotClient(
            first.url, robot_id, seeded.robot_tokens[0], CAMERA.to_json(), WALL_TAG_SIZE_M
        ).start()
        async with connect(
            second.url.replace("http", "ws", 1) + f"/api/v1/live/ws?types=tag_poses&token={seeded.viewer}"
        ) as dashboard:
            assert json.loads(await dashboard.recv())["type"] == "snapshot"
            seq = await robot.send_frame(frames[0])
            event = json.loads(await asyncio.wait_for(dashboard.recv(), 20))
        async with httpx.AsyncClient(base_url=second.url, headers=admin) as http:
            sent = await http.post(f"/api/v1/robots/{robot_id}/commands", json={"command": "stop"})
            await _wait_for(lambda: robot.record.commands != [])
            board = (await http.get("/api/v1/live")).json()
        await robot.close()
    assert (event["robot_id"], event["seq"]) == (robot_id, seq)
    assert sent.status_code == 202 and robot.record.commands == [{"type": "command", "command": "stop"}]
    assert board["robots"][0]["tag_poses"]["seq"] == seq


async def _job_row(settings: Settings, job_id: int):
    ctx = ServiceContext.open(settings, create_frame_bus)
    try:
        async with ctx.sessionmaker() as session:
            job = await session.get(Job, job_id)
            camera = await session.get(CameraRecord, job.params["camera_id"])
            return job, camera
    finally:
        await ctx.close()


@pytest.fixture
def jobs_deployment(tmp_path: Path, migrated_template: Path):
    with mode_settings("distributed", tmp_path, migrated_template, job_stale_after_s=2.0) as settings:
        yield settings


async def test_a_job_worker_killed_mid_job_leaves_the_job_to_another_that_completes_it_once(jobs_deployment) -> None:
    settings = jobs_deployment
    ctx = ServiceContext.open(settings, create_frame_bus)
    try:
        async with ctx.sessionmaker() as session:
            camera = CameraRecord(name="boom", **CALIBRATION_CAMERA.to_json())
            session.add(camera)
            await session.flush()
            images = [
                {"name": f"{i}-{name}", "data_base64": base64.b64encode(png).decode()}
                for i in range(3)  # the rig's views three times over: long enough to be killed in
                for name, png in render_rig_pngs(Renderer(CALIBRATION_CAMERA))
            ]
            params = {"camera_id": camera.id, "method": "rig", "rig": calibration_rig().to_json(), "images": images}
            job_id = (await enqueue(session, CALIBRATE_INTRINSICS, params)).id
            await session.commit()
    finally:
        await ctx.close()
    first, second = _worker(settings, "jobs"), None
    try:
        deadline = time.monotonic() + 60
        while (job := (await _job_row(settings, job_id))[0]).status != "running":
            assert job.status == "queued" and time.monotonic() < deadline, job.status
            await asyncio.sleep(0.02)
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        killed_in, _ = await _job_row(settings, job_id)
        second = _worker(settings, "jobs")
        deadline = time.monotonic() + 90
        while (job := (await _job_row(settings, job_id))[0]).status in ("queued", "running"):
            assert time.monotonic() < deadline, "the job was not taken over"
            await asyncio.sleep(0.2)
        job, stored = await _job_row(settings, job_id)
    finally:
        _stop(first, second)
    assert killed_in.status == "running" and f":{first.pid}:" in killed_in.worker, "killed before it held the job"
    assert job.status == "succeeded", job.error
    assert job.attempts == 2 and f":{second.pid}:" in job.worker  # taken over once, finished by the second
    assert stored.intrinsics_report["job_id"] == job_id and len(stored.intrinsics_report["images_used"]) == 15
    assert abs(stored.K[0][0] / CALIBRATION_CAMERA.fx - 1) < 0.005
