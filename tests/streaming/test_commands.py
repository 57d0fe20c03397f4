"""Robot commands are stored until the robot's stream carries them, acknowledged by the robot, sent again
after a reconnection until acknowledged, never sent once expired, and sent once by one of several senders.

Every test but the last two runs in both modes (embedded: SQLite + in-process broker; distributed: PostgreSQL
+ Redis); the next to last runs two API servers on the real PostgreSQL and Redis, and the last asks
``commands.waiting`` directly (SQLite) what a stream opening sends again.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.core.models import utcnow
from app.core.server_thread import ServerThread
from app.core.settings import Settings
from app.streaming import commands
from sim.robot_client import RobotClient
from tests.conftest import site_with_robots
from tests.streaming.stack import CAMERA, Seeded, mode_settings, seed, serve, service_context
from tests.streaming.test_stream_integration import _until

CAMERA_REF = {"name": "scout-2-front"}  # the camera registered for the second seeded robot
GOAL = {"command": "goal", "goal": {"x_m": 3.0, "y_m": -1.0, "yaw_rad": 1.57}}
VELOCITY = {"command": "velocity", "linear_m_s": 0.3, "angular_rad_s": 0.0}
STOP = {"command": "stop"}


def _sent(body: dict[str, Any]) -> dict[str, Any]:
    """A command body as the robot hears it (and as it is stored)."""
    return {"type": "command", **body}


@dataclass
class Api:
    """A running API with an admin's HTTP client; ``robot_id`` is the seeded robot with a registered camera."""

    seeded: Seeded
    server: ServerThread
    http: httpx.AsyncClient

    @property
    def robot_id(self) -> int:
        return self.seeded.robot_ids[1]

    def robot(self, **options: Any) -> RobotClient:
        return RobotClient(self.server.url, self.robot_id, self.seeded.robot_tokens[1], CAMERA_REF, **options)

    async def post(self, body: dict[str, Any], robot_id: int | None = None, **extra: Any) -> dict[str, Any]:
        response = await self.http.post(f"/api/v1/robots/{robot_id or self.robot_id}/commands", json={**body, **extra})
        assert response.status_code == 202, response.text
        return response.json()

    async def commands(self, robot_id: int | None = None) -> dict[int, dict[str, Any]]:
        response = await self.http.get(f"/api/v1/robots/{robot_id or self.robot_id}/commands")
        assert response.status_code == 200, response.text
        return {c["id"]: c for c in response.json()}

    async def until(self, ids: list[int], status: str) -> dict[int, dict[str, Any]]:
        """The robot's commands once every one of ``ids`` has ``status``."""
        deadline = asyncio.get_running_loop().time() + 20.0
        while True:
            commands = await self.commands()
            if all(commands[i]["status"] == status for i in ids):
                return commands
            assert asyncio.get_running_loop().time() < deadline, f"not all {status}: {commands}"
            await asyncio.sleep(0.05)


@asynccontextmanager
async def running(settings: Settings, seeded: Seeded, port: int | None = None) -> AsyncIterator[Api]:
    with serve(settings, port=port, workers=False) as server:
        admin = {"Authorization": f"Bearer {seeded.admin}"}
        async with httpx.AsyncClient(base_url=server.url, headers=admin) as http:
            yield Api(seeded, server, http)


def _seconds(command: dict[str, Any], start: str, end: str) -> float:
    return (datetime.fromisoformat(command[end]) - datetime.fromisoformat(command[start])).total_seconds()


async def test_a_command_to_an_offline_robot_is_delivered_when_it_connects_and_acked(deployment) -> None:
    seeded = await seed(deployment)
    async with running(deployment, seeded) as api:
        goal = await api.post(GOAL)
        velocity = await api.post(VELOCITY, expires_in_s=90)
        before = await api.commands()
        robot = await api.robot().start()
        await _until(lambda: len(robot.record.commands) == 2)
        after = await api.until([goal["id"], velocity["id"]], "acked")
        url = f"/api/v1/robots/{api.robot_id}/commands"
        newest = (await api.http.get(url, params={"limit": 1})).json()
        viewer = await api.http.get(url, headers={"Authorization": f"Bearer {seeded.viewer}"})
        await robot.close()
    assert (goal["status"], goal["body"], goal["sent_at"], goal["acked_at"]) == ("queued", _sent(GOAL), None, None)
    assert _seconds(goal, "created_at", "expires_at") == 30.0  # the default, from one clock reading
    assert _seconds(velocity, "created_at", "expires_at") == 90.0
    assert [before[i]["status"] for i in (goal["id"], velocity["id"])] == ["queued", "queued"]
    assert robot.record.commands == [_sent(GOAL), _sent(VELOCITY)]
    assert robot.record.command_ids == [goal["id"], velocity["id"]]  # in the order given, each once
    for command in after.values():
        assert command["sent_at"] is not None and command["acked_at"] >= command["sent_at"]
    assert [c["id"] for c in newest] == [velocity["id"]]  # newest first
    assert viewer.status_code == 200 and [c["id"] for c in viewer.json()] == [velocity["id"], goal["id"]]


async def test_an_expired_command_is_never_sent_and_shows_expired(deployment) -> None:
    async with running(deployment, await seed(deployment)) as api:
        stale = await api.post(GOAL, expires_in_s=1)
        url = f"/api/v1/robots/{api.robot_id}/commands"
        bounds = [await api.http.post(url, json={**GOAL, "expires_in_s": s}) for s in (0.5, 3601)]
        await api.until([stale["id"]], "expired")  # listed as expired once its second is over
        fresh = await api.post(VELOCITY)
        robot = await api.robot().start()
        after = await api.until([fresh["id"]], "acked")
        await robot.close()
    assert [r.status_code for r in bounds] == [422, 422]
    assert all(r.json()["errors"][0]["loc"][-1] == "expires_in_s" for r in bounds)
    assert robot.record.command_ids == [fresh["id"]]
    assert (after[stale["id"]]["status"], after[stale["id"]]["sent_at"]) == ("expired", None)


async def test_a_stop_voids_earlier_commands_and_goes_first(deployment) -> None:
    async with running(deployment, await seed(deployment)) as api:
        goal = await api.post(GOAL, expires_in_s=600)
        stop = await api.post(STOP)
        velocity = await api.post(VELOCITY)
        robot = await api.robot().start()
        after = await api.until([stop["id"], velocity["id"]], "acked")
        await robot.close()
    assert robot.record.command_ids == [stop["id"], velocity["id"]]
    assert (after[goal["id"]]["status"], after[goal["id"]]["sent_at"]) == ("expired", None)


async def test_a_command_to_a_connected_robot_arrives_and_is_acked(deployment) -> None:
    async with running(deployment, await seed(deployment)) as api:
        robot = await api.robot().start()
        stop = await api.post(STOP)
        await _until(lambda: robot.record.command_ids == [stop["id"]])
        after = await api.until([stop["id"]], "acked")
        await robot.close()
    assert robot.record.commands == [_sent(STOP)]
    assert after[stop["id"]]["acked_at"] is not None


async def test_a_command_not_acked_is_sent_again_after_the_robot_reconnects(deployment) -> None:
    seeded = await seed(deployment)
    async with running(deployment, seeded) as api:
        port = api.server.port
        robot = await api.robot(ack_commands=False).start()
        goal = await api.post(GOAL)
        await _until(lambda: robot.record.command_ids == [goal["id"]])
        unacked = (await api.commands())[goal["id"]]
    await _until(lambda: not robot.connected, 10)
    robot.ack_commands = True
    async with running(deployment, seeded, port) as api:  # the API restarted: the robot reconnects
        await robot.wait_connected(15)
        await _until(lambda: len(robot.record.command_ids) == 2)
        after = await api.until([goal["id"]], "acked")
        await robot.close()
    assert unacked["status"] == "sent" and unacked["acked_at"] is None
    assert robot.record.command_ids == [goal["id"], goal["id"]]  # sent twice: at least once
    assert robot.record.commands == [_sent(GOAL)]  # acted on once: the robot keeps each id once
    assert after[goal["id"]]["sent_at"] > unacked["sent_at"]


async def test_a_bad_command_ack_gets_an_error_and_the_session_goes_on(deployment) -> None:
    seeded = await seed(deployment)
    other_id = seeded.robot_ids[0]
    async with running(deployment, seeded) as api:
        robot = await api.robot().start()
        other = await RobotClient(
            api.server.url, other_id, seeded.robot_tokens[0], CAMERA.to_json(), ack_commands=False
        ).start()
        others = await api.post(GOAL, robot_id=other_id)
        await _until(lambda: other.record.command_ids == [others["id"]])  # sent to the other robot
        await robot.send_raw(json.dumps({"type": "command_ack", "id": others["id"]}))
        await robot.send_raw(json.dumps({"type": "command_ack", "id": others["id"] + 1000}))
        await robot.send_raw(json.dumps({"type": "command_ack", "id": "first"}))
        await _until(lambda: len(robot.record.errors) == 3)
        stop = await api.post(STOP)
        await api.until([stop["id"]], "acked")
        other_after = (await api.commands(other_id))[others["id"]]
        still_connected = robot.connected
        await robot.close()
        await other.close()
    assert [e["code"] for e in robot.record.errors] == ["unknown-command", "unknown-command", "invalid-message"]
    assert other_after["status"] == "sent"  # another robot's ack does not count
    assert still_connected and len(robot.record.welcomes) == 1
    assert robot.record.command_ids == [stop["id"]]


@pytest.fixture
def distributed(tmp_path: Path, migrated_template: Path):
    with mode_settings("distributed", tmp_path, migrated_template) as settings:
        yield settings


@pytest.mark.services
async def test_two_api_servers_deliver_each_command_once(distributed) -> None:
    """Commands given on one API server while the robot is offline reach it once on the other; commands
    given while the robot holds a stream on each server (a stale connection and a new one: both servers
    hear every command) go down exactly one of them."""
    seeded = await seed(distributed)
    async with running(distributed, seeded) as first, running(distributed, seeded) as second:
        queued = [(await second.post(body))["id"] for body in (GOAL, VELOCITY, GOAL)]
        robot = await first.robot().start()
        await second.until(queued, "acked")
        stale = await second.robot().start()
        live = [(await first.post(body))["id"] for body in (VELOCITY, GOAL, VELOCITY, GOAL)]
        await second.until(live, "acked")
        # A stream sends in the order the broker told it: once each stream has sent a later command, any
        # second delivery of the earlier ones would have come down before it.
        markers: list[int] = []
        while not all(set(markers) & set(client.record.command_ids) for client in (robot, stale)):
            assert len(markers) < 40, "one stream never won a command"
            markers.append((await first.post(VELOCITY))["id"])
            await second.until(markers, "acked")
        await robot.close()
        await stale.close()
    assert robot.record.command_ids[:3] == queued
    assert sorted(robot.record.command_ids[3:] + stale.record.command_ids) == live + markers


async def test_a_stream_opening_resends_what_was_sent_before_it_not_what_another_stream_sent_since(settings):
    """``commands.waiting``: a command sent and not acknowledged before the stream opened went down a stream
    that dropped, and is sent again; one sent after it opened went down another stream still open (a stale
    connection on another API process), and is not."""
    async with service_context(settings) as ctx, ctx.sessionmaker() as session:
        _, (robot,) = await site_with_robots(session, "scout")
        await session.commit()
        dropped = await commands.store(session, robot.id, GOAL, 60.0)
        assert await commands.claim(session, dropped.id, commands.QUEUED, None)
        opened_at = utcnow()
        elsewhere = await commands.store(session, robot.id, VELOCITY, 60.0)
        assert await commands.claim(session, elsewhere.id, commands.QUEUED, None)
        queued = await commands.store(session, robot.id, GOAL, 60.0)
        resent = [c.id for c in await commands.waiting(session, robot.id, opened_at)]
        everything = [c.id for c in await commands.waiting(session, robot.id)]
    assert resent == [dropped.id, queued.id]
    assert everything == [dropped.id, elsewhere.id, queued.id]
