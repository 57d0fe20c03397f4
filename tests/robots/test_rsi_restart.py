"""Restarting RSI is the operator's act: through the API (supervisors and admins, not viewers) it reaches the
simulated KR C4 over the broker; at ``insitu sim kuka`` the operator types ``restart``."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from app.core.broker import RedisBroker
from app.geometry.transforms import T_from_xyzabc
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from app.robots.arm.rsi import controller_topic, decode_robot_state, rsi_restart_message
from sim.kuka import ControllerConfig, SimulatedKukaController, obey_operator, obey_restarts
from sim.world import SimClock
from tests.conftest import require_service
from tests.robots.test_gateway_worker import REDIS_URL, ROOT, redis_up


@pytest.fixture
def stopped_controller():
    """A simulated controller whose RSI stopped after 3 late replies in a row."""
    q0 = KR_ARM.ik(T_from_xyzabc([1.5, 0.0, 0.8], [0.0, 0.0, 0.0]) @ np.linalg.inv(KR_GRIPPER.T_flange_tcp))
    controller = SimulatedKukaController(
        KR_ARM, KR_GRIPPER.T_flange_tcp, q0, ("127.0.0.1", 9), SimClock(1.0), ControllerConfig(max_late_replies=3)
    )
    for _ in range(3):
        controller.receive(None)
    assert controller.fault == "RSI stopped: 3 late replies in a row" and controller.late_replies == 3
    yield controller
    controller.close()


async def test_the_api_restarts_rsi_for_supervisors_only(app, client, tokens, stopped_controller):
    ctx = app.state.ctx
    subscribed = asyncio.Event()
    topic = controller_topic(ctx.settings.key_prefix, tokens.robot_id)
    follower = asyncio.create_task(obey_restarts(ctx.broker, topic, stopped_controller, subscribed))
    try:
        await asyncio.wait_for(subscribed.wait(), 5.0)
        url = f"/api/v1/robots/{tokens.robot_id}/rsi/restart"
        refused = await client.post(url, headers=tokens.header("viewer"))
        assert refused.status_code == 403
        missing = await client.post("/api/v1/robots/999999/rsi/restart", headers=tokens.header("supervisor"))
        assert missing.status_code == 404 and missing.headers["content-type"] == "application/problem+json"
        await asyncio.sleep(0.05)
        assert stopped_controller.fault is not None  # nothing but a supervisor's restart restarts it
        response = await client.post(url, headers=tokens.header("supervisor"))
        assert response.status_code == 200
        assert response.json() == {"robot_id": tokens.robot_id, "action": "rsi_restart"}
        for _ in range(500):
            if stopped_controller.fault is None:
                break
            await asyncio.sleep(0.01)
        assert stopped_controller.fault is None and stopped_controller.late_replies == 0
    finally:
        follower.cancel()
        await asyncio.gather(follower, return_exceptions=True)


def test_the_operator_restarts_rsi_at_the_simulator(stopped_controller):
    assert obey_operator(stopped_controller, "start\n") == "unknown operator command 'start': restart starts RSI again"
    assert stopped_controller.fault is not None
    said = obey_operator(stopped_controller, " restart\n")
    assert said == "RSI restarted after: RSI stopped: 3 late replies in a row"
    assert stopped_controller.fault is None and stopped_controller.late_in_a_row == 0


@pytest.mark.services
async def test_insitu_sim_kuka_stays_stopped_until_the_api_restart_reaches_it_over_redis(tmp_path):
    """``insitu sim kuka --robot-id N`` against a sensor that never answers: RSI stops after 100 late replies
    and sends nothing more, until the restart the API publishes reaches it over Redis."""
    require_service("Redis", redis_up())
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    prefix, robot_id = f"rsi-restart-test-{os.getpid()}:", 5
    env = {**os.environ, "INSITU_DATA_DIR": str(tmp_path), "INSITU_BROKER_URL": REDIS_URL, "INSITU_KEY_PREFIX": prefix}
    command = [sys.executable, "-m", "app.cli", "sim", "kuka", "--rsi-port", str(silent.getsockname()[1])]
    command += ["--time-scale", "8", "--robot-id", str(robot_id), "--seconds", "60"]
    process = subprocess.Popen(command, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    broker = RedisBroker(REDIS_URL)
    try:
        said = []
        while not any("RSI stopped" in line for line in said) or not any("obeyed" in line for line in said):
            said.append(await asyncio.to_thread(process.stdout.readline))
            assert said[-1], f"insitu sim kuka ended: {said}"
        assert f"insitu: RSI restarts of robot 5 obeyed from {prefix}controller.5.operator\n" in said
        assert "insitu: RSI stopped: 100 late replies in a row; type restart to start RSI again\n" in said
        silent.settimeout(0.5)
        with contextlib.suppress(TimeoutError):
            while True:  # what it sent before it stopped
                silent.recv(65536)
        await broker.publish(controller_topic(prefix, robot_id), rsi_restart_message(1))
        silent.settimeout(10.0)
        again = decode_robot_state(await asyncio.to_thread(silent.recv, 65536))
        assert again.late_replies == 0  # a new session
    finally:
        process.kill()
        process.wait(10)
        silent.close()
        await broker.close()
