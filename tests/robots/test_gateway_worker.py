"""The gateway as its own process on Redis: ``insitu worker gateway`` drives a simulated KUKA over RSI and
answers commands, the emergency stop and status over redis://; a command sent after it died counts as
stopped."""

from __future__ import annotations

import asyncio
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import redis

from app.core.broker import RedisBroker
from app.geometry.transforms import T_from_xyzabc, inv
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from app.robots.gateway_bus import ESTOP, RELEASE, commands_topic, control_message, control_topic
from sim.assembly import START_T_BASE_TCP
from sim.kuka import ControllerConfig, SimulatedKukaController
from sim.world import SimClock
from tests.conftest import require_service
from workers.gateway.bus import BrokerGateway

pytestmark = pytest.mark.services
ROOT = Path(__file__).resolve().parents[2]
REDIS_URL = "redis://127.0.0.1:6379/13"  # this test's own database
ROBOT_ID = 3


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def redis_up() -> bool:
    try:
        return bool(redis.Redis.from_url(REDIS_URL, socket_connect_timeout=1).ping())
    except redis.RedisError:
        return False


async def until_over(client: BrokerGateway, command_id: int, wall_s: float) -> str:
    for _ in range(int(wall_s / 0.02)):
        if client.status(command_id) != "running":
            break
        await asyncio.sleep(0.02)
    return client.status(command_id)


async def test_the_gateway_worker_process_drives_the_arm_over_redis(tmp_path: Path, migrated_template: Path):
    require_service("Redis", redis_up())
    shutil.copy(migrated_template, tmp_path / "insitu.sqlite3")
    port, prefix = free_udp_port(), f"gateway-test-{os.getpid()}:"
    env = {
        **os.environ,
        "INSITU_DATA_DIR": str(tmp_path),
        "INSITU_DATABASE_URL": "",
        "INSITU_BROKER_URL": REDIS_URL,
        "INSITU_KEY_PREFIX": prefix,
        "INSITU_GATEWAY_ROBOT_ID": str(ROBOT_ID),
        "INSITU_GATEWAY_RSI_PORT": str(port),
    }
    command = [sys.executable, "-m", "app.cli", "worker", "gateway"]
    worker = subprocess.Popen(command, cwd=ROOT, env=env)
    broker = RedisBroker(REDIS_URL)
    controller = None
    try:
        async with BrokerGateway(broker, prefix, ROBOT_ID, lost_after_s=1.0) as client:
            await client.wait_for_gateway(30.0)
            q0 = KR_ARM.ik(START_T_BASE_TCP @ inv(KR_GRIPPER.T_flange_tcp))
            controller = SimulatedKukaController(
                KR_ARM, KR_GRIPPER.T_flange_tcp, q0, ("127.0.0.1", port), SimClock(4.0), ControllerConfig()
            ).start()
            target = START_T_BASE_TCP @ T_from_xyzabc([0.1, 0.1, -0.1], [0.0, 0.0, 0.0])
            move = client.move_to(target, 0.5)
            assert await until_over(client, move, 20.0) == "done"
            assert np.linalg.norm(controller.T_base_tcp()[:3, 3] - target[:3, 3]) <= 0.0005

            await broker.publish(control_topic(prefix, ROBOT_ID), control_message(ESTOP))
            for _ in range(250):
                if client.estopped:
                    break
                await asyncio.sleep(0.02)
            refused = client.move_to(START_T_BASE_TCP)
            assert await until_over(client, refused, 5.0) == "stopped" and client.estopped
            await broker.publish(control_topic(prefix, ROBOT_ID), control_message(RELEASE))
            back = client.move_to(START_T_BASE_TCP, 0.5)
            assert await until_over(client, back, 20.0) == "done"

            worker.terminate()
            worker.wait(10)
            async with broker.subscribe(commands_topic(prefix, ROBOT_ID)) as published:
                lost = client.set_gripper(True)  # nobody hears it
                heard = await asyncio.wait_for(anext(aiter(published)), 10.0)  # out on the broker
            assert heard["command_id"] == lost
            assert client.status(lost) == "running"  # no gateway answered it
            worker = subprocess.Popen(command, cwd=ROOT, env=env)  # a new gateway does not know it
            assert await until_over(client, lost, 30.0) == "stopped"
            assert "does not know" in client.errors[lost]
            assert controller.fault is not None  # RSI stopped while no gateway answered: the operator restarts it
            controller.start()
            again = client.move_to(target, 0.5)
            assert await until_over(client, again, 20.0) == "done"
    finally:
        if controller is not None:
            controller.close()
        if worker.poll() is None:
            worker.kill()
            worker.wait(10)
        await broker.close()
