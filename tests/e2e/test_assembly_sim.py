"""End to end: the paper's curved wall from design to plan to a built wall in simulation.

Simulated KUKA over RSI (UDP), base camera rendered and estimated in its own process, gateway PID,
plan achiever; placement errors measured in the simulator's truth against the design.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.assembly.plan_format import Goto, Gripper
from sim.assembly import MOVED_BLOCK_T_BUILDING, AssemblySimulation, SimulationConfig

DESIGN = json.loads((Path(__file__).parents[2] / "examples" / "curved-wall.json").read_text())
MOVED = "block105"  # the sixth block: moved while the fifth is being placed


def built(store_dir: Path, **config) -> tuple[AssemblySimulation, object]:
    store_dir.mkdir(exist_ok=True)
    simulation = AssemblySimulation(DESIGN, SimulationConfig(**config), store_dir / "run.json")
    return simulation, simulation.run()


@pytest.mark.slow
def test_curved_wall_with_a_moved_block_and_a_crash(tmp_path):
    simulation, result = built(tmp_path, seed=1, move_block=MOVED, crash_after_step=100)
    print(json.dumps(result.summary()))
    assert result.status == "completed"
    assert result.blocks_planned == 24 and result.blocks_placed == 24
    assert result.max_position_error_mm <= 3.0
    assert result.max_yaw_error_deg <= 1.0
    assert simulation.controller.fault is None

    run = simulation.store.load()
    steps = simulation.steps
    # Every step completed exactly once, in order, across the crash after step 100 (index 99 .. 100).
    assert [r.step_index for r in run.records] == list(range(len(steps)))
    # The moved block was approached where it had been moved to, not where it was staged.
    first_pick = next(i for i, s in enumerate(steps) if isinstance(s, Goto) and s.frame == MOVED)
    used = np.asarray(run.records[first_pick].poses_used[MOVED]["T_base_frame"])
    T_building_frame = simulation.site.world.T_building_base @ used
    assert np.linalg.norm(T_building_frame[:2, 3] - MOVED_BLOCK_T_BUILDING[:2, 3]) < 0.005
    # Gripper commands alternate open/close as the plan says: none repeated out of order.
    grips = [r.command["closed"] for r in run.records if r.command["kind"] == "gripper"]
    assert grips == [s.closed for s in steps if isinstance(s, Gripper)]


@pytest.mark.slow
def test_a_run_killed_mid_way_resumes_to_the_same_wall(tmp_path):
    _, straight = built(tmp_path / "straight", seed=2, block_limit=2)
    crashed_sim, crashed = built(tmp_path / "crashed", seed=2, block_limit=2, crash_after_step=12)
    assert straight.blocks_placed == crashed.blocks_placed == 2
    assert crashed.status == "completed"
    # The same wall: the same staged blocks in the same places, within the vision noise of two runs.
    for a, b in zip(straight.per_block, crashed.per_block, strict=True):
        assert a["staged_block"] == b["staged_block"] and a["placed"] and b["placed"]
        assert a["position_error_mm"] <= 3.0 and b["position_error_mm"] <= 3.0
        assert np.linalg.norm(np.subtract(a["position_m"], b["position_m"])) < 0.003
    records = crashed_sim.store.load().records
    assert [r.step_index for r in records] == list(range(18))
