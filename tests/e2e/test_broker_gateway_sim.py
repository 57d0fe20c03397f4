"""The plan achiever through the broker gateway: a block of the curved wall built on the simulated site
with every command, completion and pose report going over the (memory) broker, as they would between the
achiever and the gateway process."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from app.assembly.achiever import AchieverConfig, PlanAchiever, RunState, RunStatus
from app.core.broker import MemoryBroker
from sim.assembly import AssemblySimulation, SimulationConfig
from workers.gateway.bus import BrokerGateway, GatewayService

DESIGN = json.loads((Path(__file__).parents[2] / "examples" / "curved-wall.json").read_text())


async def test_a_block_is_placed_through_the_broker_gateway(tmp_path: Path):
    config = SimulationConfig(block_limit=1)
    simulation = await asyncio.to_thread(AssemblySimulation, DESIGN, config, tmp_path / "run.json")
    await asyncio.to_thread(simulation.start)
    broker = MemoryBroker()
    service = asyncio.create_task(GatewayService(broker, "demo:", 1, simulation.gateway).serve())
    try:
        async with BrokerGateway(broker, "demo:", 1) as gateway:
            await gateway.wait_for_gateway(5.0)
            achiever = PlanAchiever(
                simulation.steps,
                RunState(),
                simulation.poses,
                gateway,
                simulation.clock.now_s,
                AchieverConfig(max_pose_age_s=config.max_pose_age_s),
            )
            achiever.start()
            for _ in range(60_000):  # at most a minute
                if achiever.tick() != RunStatus.running:
                    break
                await asyncio.sleep(0.001)
    finally:
        service.cancel()
        await asyncio.gather(service, return_exceptions=True)
        await asyncio.to_thread(simulation.close)
    assert achiever.run.status == RunStatus.completed, achiever.run.error
    assert achiever.run.last_completed_step == 8
    result = simulation.result(0.0, str(achiever.run.status))
    assert result.blocks_placed == result.blocks_planned == 1
    assert result.max_position_error_mm <= 3.0 and result.max_yaw_error_deg <= 1.0
