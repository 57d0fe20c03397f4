"""The embedded achiever's simulated site obeys the operator's RSI restart: once its controller stopped RSI
(here on the sensor's Stop), the arm stays where it is and the move in flight waits, whatever the achiever
does, until a supervisor restarts RSI through the API; then the run goes on and the block is placed."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from app.robots.arm.rsi import Correction
from sim.assembly import SimulationConfig
from tests.e2e.first_block import claimed_first_block_run, first_move_under_way, wait_for
from workers.achiever import drive_on_simulated_site


@pytest.mark.slow
async def test_the_simulated_site_stays_stopped_until_the_api_restarts_rsi(app, client, tokens):
    run = await claimed_first_block_run(app, client, tokens, "rsi restart test")
    run_id, arm_id, supervisor = run.run_id, run.arm_id, run.supervisor
    sites = []
    config = SimulationConfig(block_limit=1)
    driver = asyncio.create_task(
        drive_on_simulated_site(app.state.ctx, run_id, run.design_json, config, on_start=sites.append)
    )

    async def run_state() -> dict:
        return (await client.get(f"/api/v1/runs/{run_id}", headers=supervisor)).json()

    try:
        await first_move_under_way(client, run, sites)
        controller = sites[0].controller
        controller.receive(Correction(0, stop=True))  # the sensor's Stop, as a KR C4 hears it
        assert controller.fault == "RSI stopped by the sensor"
        held, cycles = controller.T_base_tcp()[:3, 3].copy(), controller.cycles
        await asyncio.sleep(1.0)  # eight simulated seconds: a KR C4 never restarts RSI by itself
        assert controller.fault == "RSI stopped by the sensor" and controller.cycles == cycles
        assert float(np.linalg.norm(controller.T_base_tcp()[:3, 3] - held)) == 0.0
        state = await run_state()
        assert state["status"] == "running" and state["last_completed_step"] == 0  # the move waits

        url = f"/api/v1/robots/{arm_id}/rsi/restart"
        assert (await client.post(url, headers=tokens.header("viewer"))).status_code == 403
        await asyncio.sleep(0.2)
        assert controller.fault is not None  # a viewer restarts nothing
        restarted = await client.post(url, headers=supervisor)
        assert restarted.status_code == 200, restarted.text
        await wait_for(lambda: asyncio.sleep(0, controller.fault is None), 5.0, "RSI restarted")
        assert controller.late_replies == 0  # a new session

        async def over() -> bool:
            return (await run_state())["status"] not in ("pending", "running")

        await wait_for(over, 90.0, "the run over")
        final = await run_state()
        result = sites[0].result(0.0, final["status"])
    finally:
        driver.cancel()
        await asyncio.gather(driver, return_exceptions=True)
    assert final["status"] == "completed" and final["last_completed_step"] == 8, final
    assert result.blocks_placed == result.blocks_planned == 1
    assert result.max_position_error_mm <= 3.0 and result.max_yaw_error_deg <= 1.0
