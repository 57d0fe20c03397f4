"""The emergency stop as a latch: stored with who and when, obeyed by every gateway that starts while it holds
(after a gateway or API restart, after a SIGKILL), cleared only by a person's release."""

from __future__ import annotations

import asyncio
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from app.auth.service import Principal, Role, create_token
from app.core.settings import Settings
from app.main import create_app
from app.robots.estop_latch import record_event, stored_latch
from app.robots.gateway_bus import ESTOP, RELEASE, control_message, control_topic
from sim.assembly import START_T_BASE_TCP
from tests.conftest import require_service, site_with_robots
from tests.robots.test_gateway_worker import REDIS_URL, free_udp_port, redis_up
from workers.gateway import worker as gateway_worker
from workers.gateway.bus import BrokerGateway, apply_control, follow_control
from workers.gateway.control import ObeyedLatch
from workers.gateway.kuka import GatewayConfig, KukaRsiGateway

ROOT = Path(__file__).resolve().parents[2]
REFUSAL_WAIT_S = 10.0  # a gateway process just started answers its first command late on a loaded machine


async def wait_until(condition, wall_s: float, what: str) -> None:
    for _ in range(int(wall_s / 0.01)):
        if condition():
            return
        await asyncio.sleep(0.01)
    raise AssertionError(f"not within {wall_s} s: {what}")


@pytest.fixture
def gateway():
    """An RSI gateway with no controller: it takes or refuses commands, nothing moves."""
    rsi = KukaRsiGateway(GatewayConfig(port=0))
    yield rsi
    rsi.close()


async def move_refused(client: BrokerGateway, wait_s: float = REFUSAL_WAIT_S) -> bool:
    """Whether a move sent now is refused by the emergency stop within ``wait_s`` (the refusal comes back with
    the state message the command is answered with); a move still running then was taken by the gateway."""
    move = client.move_to(START_T_BASE_TCP, 0.1)
    deadline = time.monotonic() + wait_s
    while client.status(move) == "running" and time.monotonic() < deadline:
        await asyncio.sleep(0.01)
    return client.status(move) == "stopped" and "emergency stop is active" in client.errors.get(move, "")


TAKEN_WAIT_S = 0.5  # a released gateway's move is still running this long after it was sent: taken, not refused


def test_the_newest_latch_event_wins_in_whatever_order_it_arrives(gateway):
    latch = ObeyedLatch()
    apply_control(gateway, control_message(ESTOP, 7), latch)  # read from the database
    apply_control(gateway, control_message(RELEASE, 5), latch)  # an older release, heard late on the topic
    assert gateway.estopped and latch.event_id == 7
    apply_control(gateway, control_message(ESTOP, 7), latch)  # the same stop again from the topic
    apply_control(gateway, control_message(RELEASE, 8), latch)
    assert not gateway.estopped and latch.event_id == 8
    apply_control(gateway, control_message(ESTOP), latch)  # a message naming no event: obeyed as it comes
    assert gateway.estopped and latch.event_id == 8
    apply_control(gateway, {"action": RELEASE, "event_id": "9"}, latch)  # malformed: ignored
    assert gateway.estopped


async def test_a_stop_is_logged_with_who_and_when_and_holds_over_an_api_restart(settings, client, tokens, app):
    robot = tokens.robot_id
    stop = await client.post(f"/api/v1/robots/{robot}/estop", headers=tokens.header("supervisor"))
    assert stop.status_code == 200, stop.text
    assert stop.json()["estopped"] is True and stop.json()["action"] == ESTOP
    for role in ("viewer", "robot"):  # not theirs to release
        refused = await client.post(f"/api/v1/robots/{robot}/estop/release", headers=tokens.header(role))
        assert refused.status_code == 403

    restarted = create_app(settings)  # another (a restarted) API process on the same database
    async with restarted.router.lifespan_context(restarted):
        transport = httpx.ASGITransport(app=restarted)
        async with httpx.AsyncClient(transport=transport, base_url="http://insitu.test") as again:
            latch = (await again.get(f"/api/v1/robots/{robot}/estop", headers=tokens.header("viewer"))).json()
            assert latch["estopped"] is True
            [event] = latch["events"]
            assert (event["action"], event["token_name"], event["role"]) == (ESTOP, "supervisor", "supervisor")
            assert event["id"] == stop.json()["event_id"] and event["created_at"]
            release = await again.post(f"/api/v1/robots/{robot}/estop/release", headers=tokens.header("admin"))
            assert release.status_code == 200 and release.json()["estopped"] is False
            latch = (await again.get(f"/api/v1/robots/{robot}/estop", headers=tokens.header("viewer"))).json()
            assert latch["estopped"] is False
            assert [(e["action"], e["role"]) for e in latch["events"]] == [(RELEASE, "admin"), (ESTOP, "supervisor")]
            other = await again.get(f"/api/v1/robots/{tokens.other_robot_id}/estop", headers=tokens.header("admin"))
            assert other.json() == {"robot_id": tokens.other_robot_id, "estopped": False, "events": []}
            assert (await again.get("/api/v1/robots/999/estop", headers=tokens.header("admin"))).status_code == 404


async def test_a_restarted_gateway_comes_up_stopped_and_moves_only_once_released(app, client, tokens, monkeypatch):
    """The gateway worker in this process (cancelled: the in-process kill) on the API's memory broker."""
    robot, ctx = tokens.robot_id, app.state.ctx
    monkeypatch.setenv("INSITU_GATEWAY_ROBOT_ID", str(robot))
    monkeypatch.setenv("INSITU_GATEWAY_RSI_PORT", "0")
    assert (await client.post(f"/api/v1/robots/{robot}/estop", headers=tokens.header("supervisor"))).is_success
    for _incarnation in range(2):  # started after the stop; killed while stopped and started again
        worker = asyncio.create_task(gateway_worker.run(ctx))
        async with BrokerGateway(ctx.broker, ctx.settings.key_prefix, robot) as gateway_client:
            await gateway_client.wait_for_gateway(10.0)
            assert gateway_client.estopped  # from its very first state message
            assert await move_refused(gateway_client)
            if _incarnation == 1:
                release = await client.post(f"/api/v1/robots/{robot}/estop/release", headers=tokens.header("admin"))
                assert release.is_success
                await wait_until(lambda c=gateway_client: not c.estopped, 2.0, "the release obeyed")
                assert not await move_refused(gateway_client, TAKEN_WAIT_S)
        worker.cancel()
        await asyncio.gather(worker, return_exceptions=True)


async def test_a_stop_the_broker_lost_reaches_the_gateway_from_the_database(app, tokens, gateway):
    ctx, robot = app.state.ctx, tokens.robot_id
    listening = asyncio.Event()
    latch = stored_latch(ctx.sessionmaker, robot)
    follower = asyncio.create_task(
        follow_control(ctx.broker, "lost:", robot, gateway, listening, latch, recheck_s=0.05)
    )
    try:
        await asyncio.wait_for(listening.wait(), 5.0)
        assert not gateway.estopped
        async with ctx.sessionmaker() as session:  # stored, never published
            await record_event(session, robot, ESTOP, Principal(token_id=1, role=Role.admin))
            await session.commit()
        await wait_until(lambda: gateway.estopped, 2.0, "the stored stop obeyed")
        released, reset = [], gateway.reset_emergency_stop
        gateway.reset_emergency_stop = lambda: (released.append(True), reset())
        await ctx.broker.publish(control_topic("lost:", robot), control_message(RELEASE))  # logged nowhere
        await wait_until(lambda: bool(released), 2.0, "the release heard")
        await wait_until(lambda: gateway.estopped, 2.0, "the stored stop holds again")
    finally:
        follower.cancel()
        await asyncio.gather(follower, return_exceptions=True)


async def test_a_gateway_that_cannot_read_the_latch_comes_up_stopped(app, gateway):
    async def unreadable() -> dict:
        raise ConnectionError("database away")

    listening = asyncio.Event()
    follower = asyncio.create_task(follow_control(app.state.ctx.broker, "x:", 1, gateway, listening, unreadable))
    try:
        await asyncio.wait_for(listening.wait(), 5.0)
        assert gateway.estopped
        await app.state.ctx.broker.publish(control_topic("x:", 1), control_message(RELEASE, 1))
        await wait_until(lambda: not gateway.estopped, 2.0, "an explicit release obeyed")
    finally:
        follower.cancel()
        await asyncio.gather(follower, return_exceptions=True)


@pytest.mark.services
async def test_a_gateway_process_killed_while_stopped_comes_up_stopped(tmp_path: Path, migrated_template: Path):
    """``insitu worker gateway`` on Redis and the API on Redis, one SQLite database: the gateway process is
    SIGKILLed while its robot is stopped and started again."""
    require_service("Redis", redis_up())
    shutil.copy(migrated_template, tmp_path / "insitu.sqlite3")
    prefix = f"estop-latch-test-{os.getpid()}:"
    settings = Settings(data_dir=tmp_path, database_url="", broker_url=REDIS_URL, key_prefix=prefix)
    api = create_app(settings)
    async with api.router.lifespan_context(api):
        async with api.state.sessionmaker() as session:
            _, (robot,) = await site_with_robots(session, "kuka")
            secret, _ = await create_token(session, "supervisor", name="site supervisor")
            await session.commit()
        supervisor = {"Authorization": f"Bearer {secret}"}
        transport = httpx.ASGITransport(app=api)
        async with httpx.AsyncClient(transport=transport, base_url="http://insitu.test") as http:
            assert (await http.post(f"/api/v1/robots/{robot.id}/estop", headers=supervisor)).is_success
            env = {
                **os.environ,
                "INSITU_DATA_DIR": str(tmp_path),
                "INSITU_DATABASE_URL": "",
                "INSITU_BROKER_URL": REDIS_URL,
                "INSITU_KEY_PREFIX": prefix,
                "INSITU_GATEWAY_ROBOT_ID": str(robot.id),
                "INSITU_GATEWAY_RSI_PORT": str(free_udp_port()),
            }
            command = [sys.executable, "-m", "app.cli", "worker", "gateway"]
            process = subprocess.Popen(command, cwd=ROOT, env=env)
            try:
                async with BrokerGateway(api.state.broker, prefix, robot.id) as first:
                    await first.wait_for_gateway(30.0)
                    assert first.estopped
                process.send_signal(signal.SIGKILL)
                process.wait(10)
                process = subprocess.Popen(command, cwd=ROOT, env=env)
                async with BrokerGateway(api.state.broker, prefix, robot.id) as second:
                    await second.wait_for_gateway(30.0)
                    assert second.estopped and await move_refused(second)
                    assert (await http.post(f"/api/v1/robots/{robot.id}/estop/release", headers=supervisor)).is_success
                    await wait_until(lambda: not second.estopped, 2.0, "the release obeyed")
                    assert not await move_refused(second, TAKEN_WAIT_S)
            finally:
                if process.poll() is None:
                    process.kill()
                    process.wait(10)
