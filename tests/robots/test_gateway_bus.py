"""The gateway over the broker: the achiever's BrokerGateway drives a simulated KUKA through GatewayService.

One process, the memory broker, the simulated controller and the RSI gateway over UDP on loopback with a
scaled clock; the redis:// variant across a real ``insitu worker gateway`` process is in
``tests/robots/test_gateway_worker.py``.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from app.core.broker import MemoryBroker
from app.geometry.transforms import T_from_xyzabc, rotation_angle_rad
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from app.robots.gateway_bus import ESTOP, RELEASE, control_message, control_topic
from sim.kuka import ControllerConfig, SimulatedKukaController
from sim.world import SimClock
from workers.gateway.bus import BrokerGateway, GatewayService
from workers.gateway.kuka import GatewayConfig, KukaRsiGateway

PREFIX = "test:"
ROBOT_ID = 7
T_START = T_from_xyzabc([1.5, 0.0, 0.8], [0.0, 0.0, 0.0])  # gripper straight down, 1.5 m out


@pytest.fixture
def arm():
    """A simulated KR 120 at 8x time and its RSI gateway, both running."""
    gateway = KukaRsiGateway(GatewayConfig(cycle_s=0.012)).start()
    q0 = KR_ARM.ik(T_START @ np.linalg.inv(KR_GRIPPER.T_flange_tcp))
    controller = SimulatedKukaController(
        KR_ARM, KR_GRIPPER.T_flange_tcp, q0, gateway.address, SimClock(8.0), ControllerConfig(cycle_s=0.012)
    ).start()
    yield controller, gateway
    controller.close()
    gateway.close()


@pytest.fixture
async def bus(arm):
    """The arm's gateway served on a memory broker, and the achiever's client of it, connected."""
    broker = MemoryBroker()
    service = asyncio.create_task(GatewayService(broker, PREFIX, ROBOT_ID, arm[1]).serve())
    async with BrokerGateway(broker, PREFIX, ROBOT_ID) as client:
        await client.wait_for_gateway(5.0)
        yield broker, client
    service.cancel()
    await asyncio.gather(service, return_exceptions=True)


async def wait_until(condition, wall_s: float = 10.0) -> None:
    for _ in range(int(wall_s / 0.005)):
        if condition():
            return
        await asyncio.sleep(0.005)
    raise AssertionError(f"not within {wall_s} s")


async def until_over(client: BrokerGateway, command_id: int, wall_s: float = 20.0) -> str:
    for _ in range(int(wall_s / 0.01)):
        if client.status(command_id) != "running":
            break
        await asyncio.sleep(0.01)
    return client.status(command_id)


async def test_commands_over_the_broker_move_the_arm_and_report_completion(arm, bus):
    controller, _ = arm
    _, client = bus
    target = T_from_xyzabc([1.3, 0.2, 0.6], [20.0, 0.0, 0.0])
    move = client.move_to(target, 0.5)
    assert client.status(move) == "running"
    assert await until_over(client, move) == "done"
    actual = controller.T_base_tcp()
    assert np.linalg.norm(actual[:3, 3] - target[:3, 3]) <= 0.0005
    assert math.degrees(rotation_angle_rad(actual[:3, :3], target[:3, :3])) <= 0.1
    await wait_until(lambda: np.allclose(client.T_base_tcp, actual, atol=0.002))  # a heartbeat carries the pose

    close = client.set_gripper(True)
    assert await until_over(client, close) == "done" and controller.digital_outputs[1] is True

    outside = client.move_to(T_from_xyzabc([3.5, 0.0, 0.5], [0.0, 0.0, 0.0]))
    assert await until_over(client, outside) == "stopped"
    assert "outside the workspace" in client.errors[outside]
    with pytest.raises(KeyError):
        client.status(12345)


async def test_emergency_stop_on_the_control_topic_holds_the_arm_until_released(arm, bus):
    controller, _ = arm
    broker, client = bus
    long_move = client.move_to(T_from_xyzabc([1.5, -0.8, 0.3], [0.0, 0.0, 0.0]), 0.4)
    await wait_until(lambda: np.linalg.norm(controller.qd) > 0.05)  # under way
    await broker.publish(control_topic(PREFIX, ROBOT_ID), control_message(ESTOP))
    assert await until_over(client, long_move, 2.0) == "stopped"
    await wait_until(lambda: np.linalg.norm(controller.qd) < 1e-9, 2.0)  # brakes within its acceleration bound
    held = controller.T_base_tcp()
    for _ in range(50):  # one wall second: 8 simulated seconds
        await asyncio.sleep(0.02)
        assert np.linalg.norm(controller.T_base_tcp()[:3, 3] - held[:3, 3]) < 0.0005
    assert client.estopped
    refused = client.move_to(T_START)
    assert await until_over(client, refused) == "stopped"
    assert "emergency stop" in client.errors[refused]

    await broker.publish(control_topic(PREFIX, ROBOT_ID), control_message(RELEASE))
    await wait_until(lambda: not client.estopped)  # told by the next status
    again = client.move_to(T_START)
    assert await until_over(client, again) == "done"


def test_a_command_the_gateway_does_not_know_counts_as_stopped_after_a_while():
    client = BrokerGateway(MemoryBroker(), PREFIX, ROBOT_ID, lost_after_s=0.0)
    known, lost = client.set_gripper(True), client.set_gripper(False)
    assert known < lost  # increasing ids
    client.take_state({"commands": {str(known): "running"}, "estopped": False, "T_base_tcp": None})
    assert client.status(known) == "running" and client.status(lost) == "stopped"
    assert "does not know" in client.errors[lost]
    client.take_state({"commands": {str(known): "done"}, "estopped": True, "T_base_tcp": None})
    assert client.status(known) == "done" and client.estopped


def test_the_gateway_executes_a_command_id_once_and_records_why_it_refused_one(arm):
    _, gateway = arm
    service = GatewayService(MemoryBroker(), PREFIX, ROBOT_ID, gateway)
    service.execute({"command_id": 1, "kind": "gripper", "closed": True})
    service.execute({"command_id": 1, "kind": "gripper", "closed": False})  # a repeat: ignored
    service.execute({"command_id": 2, "kind": "wave"})
    service.execute({"kind": "gripper", "closed": True})  # no id: ignored
    state = service.state()
    assert list(state["commands"]) == ["1", "2"]
    assert state["commands"]["2"] == "stopped" and "unknown kind" in state["errors"]["2"]
    with pytest.raises(KeyError):  # the repeat made no second gateway command
        gateway.status(2)


def test_a_long_lived_client_keeps_only_its_latest_finished_commands():
    client = BrokerGateway(MemoryBroker(), PREFIX, ROBOT_ID, lost_after_s=0.0, keep_finished=3)
    sent = [client.set_gripper(i % 2 == 0) for i in range(1000)]
    running = client.move_to(T_START)
    state = {"commands": {str(i): "done" for i in sent} | {str(running): "running"}, "errors": {str(sent[-1]): "why"}}
    client.take_state({**state, "estopped": False, "T_base_tcp": None})
    assert [client.status(i) for i in sent[-3:]] == ["done"] * 3 and client.errors == {sent[-1]: "why"}
    assert client.status(running) == "running"  # never dropped while it runs
    assert (len(client._status), len(client._sent_at_s)) == (4, 1)
    with pytest.raises(KeyError):
        client.status(sent[-4])
    client.take_state({"commands": {}, "estopped": False, "T_base_tcp": None})  # it aged out: lost
    assert client.status(running) == "stopped" and sent[-3] not in client._status and len(client._status) == 3
