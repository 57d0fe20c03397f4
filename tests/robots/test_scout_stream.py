"""The simulated Scout as a robot on the stream: a goal command given through the API drives it there, its
telemetry reaches the robot's row, and its rendered camera frames are acknowledged."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import httpx
import pytest

from app.bim.ifc import read_ifc
from app.bim.maps import occupancy_grid
from app.robots.scout.drive import Pose2D
from app.robots.scout.gateway import ScoutGateway
from sim.bim_world import bim_world
from sim.robot_client import RobotClient
from sim.scout import SimulatedScout
from sim.scout_stream import ScoutStream
from tests.streaming.stack import CAMERA, mode_settings, seed, serve

FLAT = Path(__file__).resolve().parents[2] / "examples" / "sample-flat.ifc"


async def _until(condition, wall_s: float) -> None:
    for _ in range(int(wall_s / 0.05)):
        if await condition():
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"not within {wall_s} s")


@pytest.mark.slow
async def test_a_goal_command_drives_the_streaming_scout_there(tmp_path, migrated_template) -> None:
    building = read_ifc(FLAT)
    grid = occupancy_grid(building, "Flat")
    start = Pose2D(2.0, 1.0, math.pi / 2)
    scout = SimulatedScout(grid, start, seed=1)
    gateway = ScoutGateway(scout, grid, start)
    with mode_settings("embedded", tmp_path, migrated_template) as settings:
        seeded = await seed(settings)
        robot_id, token = seeded.robot_ids[1], seeded.robot_tokens[1]  # the one with a registered camera
        with serve(settings, workers=False) as server:
            client = await RobotClient(server.url, robot_id, token, {"name": "scout-2-front"}).start()
            stream = ScoutStream(client, scout, gateway, camera=CAMERA, world=bim_world(building, "Flat"))
            running = asyncio.create_task(stream.run())
            admin = {"Authorization": f"Bearer {seeded.admin}"}
            async with httpx.AsyncClient(base_url=server.url, headers=admin) as http:
                goal = {"x_m": 2.0, "y_m": 4.5, "yaw_rad": math.pi / 2}
                posted = await http.post(f"/api/v1/robots/{robot_id}/commands", json={"command": "goal", "goal": goal})
                assert posted.status_code == 202, posted.text

                async def row_says_reached() -> bool:
                    state = (await http.get(f"/api/v1/robots/{robot_id}")).json()["state"]
                    return state.get("goal_status") == "reached"

                await _until(row_says_reached, 120.0)
                state = (await http.get(f"/api/v1/robots/{robot_id}")).json()["state"]
                command = (await http.get(f"/api/v1/robots/{robot_id}/commands")).json()[0]
            running.cancel()
            await asyncio.gather(running, return_exceptions=True)
            await client.close()
    assert command["status"] == "acked"
    assert math.dist((state["pose"]["x_m"], state["pose"]["y_m"]), (2.0, 4.5)) <= 0.05
    assert math.dist(scout.pose[:2], (2.0, 4.5)) <= 0.05  # the truth agrees
    assert 0.5 < state["frontal_range_m"] < 4.0  # facing +y from y 4.5: the wall or the slanted one ahead
    assert client.frames_sent >= 2 and client.record.acked  # rendered frames, queued by the server
