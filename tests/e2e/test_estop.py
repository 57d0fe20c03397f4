"""The emergency stop through the API: it reaches the simulated site's gateway over the broker, holds the
arm, pauses the run (told live); after the release a resumed run sends the interrupted step again and goes on."""

from __future__ import annotations

import asyncio
import contextlib
from types import SimpleNamespace

import numpy as np
import pytest

from app.core.broker import MemoryBroker
from app.core.problems import ConflictError
from tests.assembly.test_achiever_runs import live_events
from tests.e2e.first_block import claimed_first_block_run, first_move_under_way, wait_for
from workers.achiever import drive_on_simulated_site, obey_emergency_stop
from workers.gateway.kuka import GatewayConfig, KukaRsiGateway


@pytest.fixture
async def told(app):
    """The run_progress events dashboards are told during the test."""
    async with live_events(app) as seen:
        yield seen


async def test_estop_holds_the_arm_and_pauses_the_run_and_release_lets_it_go_on(app, client, tokens, told):
    run = await claimed_first_block_run(app, client, tokens, "estop test")
    run_id, arm_id, supervisor = run.run_id, run.arm_id, run.supervisor
    sites = []
    driver = asyncio.create_task(drive_on_simulated_site(app.state.ctx, run_id, run.design_json, on_start=sites.append))

    async def run_state() -> dict:
        return (await client.get(f"/api/v1/runs/{run_id}", headers=supervisor)).json()

    try:
        await first_move_under_way(client, run, sites)
        controller = sites[0].controller
        stop = await client.post(f"/api/v1/robots/{arm_id}/estop", headers=supervisor)
        assert stop.status_code == 200, stop.text
        assert stop.json()["paused_runs"] == [run_id]
        assert (await run_state())["status"] == "paused"

        async def still() -> bool:
            return float(np.linalg.norm(controller.qd)) < 1e-9

        await wait_for(still, 2.0, "the arm braked")
        held = controller.T_base_tcp()[:3, 3].copy()
        drift = []
        for _ in range(50):  # one wall second (8 simulated seconds)
            await asyncio.sleep(0.02)
            drift.append(float(np.linalg.norm(controller.T_base_tcp()[:3, 3] - held)))
        assert max(drift) < 0.0005
        state = await run_state()
        assert state["status"] == "paused" and state["last_completed_step"] == 0

        # Resumed while the stop holds, the run sends the step again; the gateway refuses it: paused again.
        assert (await client.post(f"/api/v1/runs/{run_id}/resume", headers=supervisor)).status_code == 200

        async def refused() -> bool:
            state = await run_state()
            return state["status"] == "paused" and "emergency stop is active" in (state["error"] or "")

        await wait_for(refused, 5.0, "the step refused while the stop holds")
        release = await client.post(f"/api/v1/robots/{arm_id}/estop/release", headers=supervisor)
        assert release.status_code == 200 and release.json()["action"] == "release"
        await wait_for(lambda: asyncio.sleep(0, not sites[0].gateway.estopped), 10.0, "the gateway released")
        assert (await run_state())["status"] == "paused"  # the release, heard, restarts nothing by itself
        resumed = await client.post(f"/api/v1/runs/{run_id}/resume", headers=supervisor)
        assert resumed.status_code == 200, resumed.text

        async def went_on() -> bool:
            return (await run_state())["last_completed_step"] >= 2

        await wait_for(went_on, 60.0, "the interrupted step and the next one completed")
        assert (await run_state())["status"] == "running"
        steps = (await client.get(f"/api/v1/runs/{run_id}/steps", headers=supervisor)).json()
        assert [s["step_index"] for s in steps[:3]] == [0, 1, 2]
    finally:
        driver.cancel()
        await asyncio.gather(driver, return_exceptions=True)
    changes = [(e["change"], e["error"]) for e in told]
    first_resume = [c for c, _ in changes].index("resumed")
    assert changes[0] == ("started", None) and ("step_done", None) in changes[:first_resume]
    assert ("paused", "emergency stop") in changes[:first_resume]  # the API's (the achiever's own may be there too)
    refused = [e for c, e in changes[first_resume:] if c == "paused"]
    assert len(refused) == 1 and "emergency stop is active" in refused[0]
    assert [c for c, _ in changes].count("resumed") == 2 and changes[-1][0] == "step_done"


async def test_estop_of_an_unknown_robot_is_404(client, tokens):
    response = await client.post("/api/v1/robots/999/estop", headers=tokens.header("admin"))
    assert response.status_code == 404


class BrokerWithoutSubscriptions(MemoryBroker):
    """A broker that cannot subscribe (Redis gone)."""

    @contextlib.asynccontextmanager
    async def subscribe(self, topic: str):
        raise ConnectionError("broker unreachable")
        yield


async def test_without_its_emergency_stop_channel_the_simulated_gateway_stops():
    gateway = KukaRsiGateway(GatewayConfig())
    try:
        settings = SimpleNamespace(key_prefix="t:")
        ctx = SimpleNamespace(broker=BrokerWithoutSubscriptions(), settings=settings, sessionmaker=None)
        task = await obey_emergency_stop(ctx, 1, gateway)
        await asyncio.gather(task, return_exceptions=True)
        assert gateway.estopped
        with pytest.raises(ConflictError):
            gateway.set_gripper(True)
    finally:
        gateway.close()
