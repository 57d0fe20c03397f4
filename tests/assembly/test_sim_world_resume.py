"""The simulated site is stored with its run: a restarted embedded achiever resumes the run on the same site,
the placed block where it lies and the arm where it stood, and goes on storing it at each completed step."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
from sqlalchemy import select, update

from app.assembly.design import parse_design
from app.assembly.layout import lay_out
from app.assembly.models import AssemblyRun
from app.assembly.plan_format import Gripper, emit
from app.assembly.sequence import assembly_sequence, generate_plan
from app.geometry.transforms import T_from_xyzabc, inv
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from sim.assembly import START_T_BASE_TCP, AssemblySimulation, SimulationConfig, first_blocks_steps
from sim.site_state import SimulatedSite, restore_site, site_snapshot
from workers.achiever import RunLease, claim_run, drive_on_simulated_site

DESIGN = json.loads((Path(__file__).parents[2] / "examples" / "curved-wall.json").read_text())
BLOCK = "block100"  # the first block of the curved wall's sequence


def mid_run_site(tmp_path: Path) -> tuple[AssemblySimulation, np.ndarray]:
    """A simulated site (not started) as it stands after the first block was placed: the block on the wall,
    another held in the gripper, the arm off its start pose; and the first block's wall pose."""
    simulation = AssemblySimulation(DESIGN, SimulationConfig(), tmp_path / "run.json")
    return simulation, put_mid_run(simulation)


def put_mid_run(simulation: SimulatedSite) -> np.ndarray:
    """Put a simulated site of the curved wall (not started) where :func:`mid_run_site` has it; the first
    block's wall pose."""
    world = simulation.site.world
    design = parse_design(DESIGN)
    layout = lay_out(design)
    T_wall = layout.T_building_block(int(assembly_sequence(layout)[0]))
    T_base_building = inv(world.T_building_base)
    world.gripper_switched(True, T_base_building @ world.blocks[BLOCK].T_building_block)  # grasped
    world.tool_moved(T_base_building @ T_wall)
    world.gripper_switched(False, T_base_building @ T_wall)  # released on the wall's footprint
    other = next(name for name in world.blocks if name != BLOCK)
    world.gripper_switched(True, T_base_building @ world.blocks[other].T_building_block)
    simulation.controller.q = KR_ARM.ik(
        START_T_BASE_TCP @ T_from_xyzabc([0.1, 0.05, 0.0], [0.0, 0.0, 0.0]) @ inv(KR_GRIPPER.T_flange_tcp)
    )
    simulation.controller.digital_outputs[1] = True
    return T_wall


def assert_same_mid_run_site(before: SimulatedSite, after: SimulatedSite, T_wall: np.ndarray) -> None:
    """``after`` is the site ``before`` is (:func:`put_mid_run`'s): every block, the arm, its command, the gripper."""
    stored, restored = before.site.world.block_poses(), after.site.world.block_poses()
    assert {n: s for n, (_, s) in restored.items()} == {n: s for n, (_, s) in stored.items()}
    assert restored[BLOCK][1] == "placed"
    assert np.linalg.norm(restored[BLOCK][0][:2, 3] - T_wall[:2, 3]) < 1e-9  # where it was released
    for name, (T, _) in stored.items():
        np.testing.assert_allclose(restored[name][0], T, atol=1e-12)
    np.testing.assert_allclose(after.controller.q, before.controller.q, atol=1e-12)
    np.testing.assert_allclose(after.controller.T_command, before.controller.T_base_tcp(), atol=1e-12)
    assert after.controller.digital_outputs[1] is True


def test_a_simulated_site_restored_from_its_json_is_the_same_site(tmp_path):
    before, T_wall = mid_run_site(tmp_path)
    after = AssemblySimulation(DESIGN, SimulationConfig(), tmp_path / "again.json")
    try:
        fresh = after.site.world.block_poses()
        assert fresh[BLOCK][1] == "staged"
        restore_site(after, json.loads(json.dumps(site_snapshot(before))))
        assert_same_mid_run_site(before, after, T_wall)
        # The held block keeps its grasp: moved with the tool, it lands where the original's does.
        T_tool = START_T_BASE_TCP @ T_from_xyzabc([0.0, 0.2, 0.1], [20.0, 0.0, 0.0])
        for simulation in (before, after):
            simulation.site.world.tool_moved(T_tool)
        held = before.site.world.held
        assert held is not None and after.site.world.held == held
        np.testing.assert_allclose(
            after.site.world.block_poses()[held][0], before.site.world.block_poses()[held][0], atol=1e-12
        )
    finally:
        before.close()
        after.close()


async def test_a_restarted_achiever_resumes_the_run_on_the_stored_site(app, client, tokens, tmp_path):
    """The run's plan is the first block's; the stored run has placed it (steps 0-7 done), as a process that
    died after them would have left it. The restarted process does the last step on that site."""
    supervisor = tokens.header("supervisor")
    design = parse_design(DESIGN)
    plan = generate_plan(design, lay_out(design))
    steps = first_blocks_steps(plan, 1)
    released = max(i for i, s in enumerate(steps) if isinstance(s, Gripper) and not s.closed)
    assert released == len(steps) - 2  # then only the move away from the wall is left
    design_id = (await client.post("/api/v1/designs", json=DESIGN, headers=supervisor)).json()["id"]
    body = {"name": "first block", "text": emit(type(plan)(tuple(steps))), "wall_design_id": design_id}
    plan_id = (await client.post("/api/v1/plans", json=body, headers=supervisor)).json()["id"]
    arm = {"site_id": tokens.site_id, "name": "kuka", "kind": "kuka"}
    arm_id = (await client.post("/api/v1/robots", json=arm, headers=supervisor)).json()["id"]
    run_id = (
        await client.post("/api/v1/runs", json={"plan_id": plan_id, "robot_id": arm_id}, headers=supervisor)
    ).json()["id"]
    claimed_id, design_json = await claim_run(app.state.sessionmaker, RunLease("resume test"))
    assert claimed_id == run_id

    site, T_wall = mid_run_site(tmp_path)
    site.site.world.gripper_switched(False, site.controller.T_base_tcp())  # nothing held: the block is placed
    site.controller.digital_outputs[1] = False
    stored = site_snapshot(site)
    site.close()
    async with app.state.sessionmaker() as session:
        await session.execute(
            update(AssemblyRun).where(AssemblyRun.id == run_id).values(last_completed_step=released, sim_world=stored)
        )
        await session.commit()

    started = []
    status = await asyncio.wait_for(
        drive_on_simulated_site(
            app.state.ctx,
            run_id,
            design_json,
            on_start=lambda s: started.append((s.site.world.block_poses()[BLOCK], s.controller.q.copy())),
        ),
        60.0,
    )
    (T_block, state), q = started[0]
    assert (
        state == "placed"
        and np.linalg.norm(T_block[:3, 3] - np.array(stored["world"]["blocks"][BLOCK]["T_building_block"])[:3, 3])
        < 1e-9
    )
    np.testing.assert_allclose(q, stored["q_rad"], atol=1e-12)
    assert str(status) == "completed"

    async with app.state.sessionmaker() as session:
        last, world = (
            await session.execute(
                select(AssemblyRun.last_completed_step, AssemblyRun.sim_world).where(AssemblyRun.id == run_id)
            )
        ).one()
    assert last == len(steps) - 1
    after = world["world"]["blocks"][BLOCK]
    assert after["state"] == "placed"
    assert np.linalg.norm(np.array(after["T_building_block"])[:2, 3] - T_wall[:2, 3]) < 1e-6  # left where it lay
    T_tcp = KR_ARM.fk(np.array(world["q_rad"])) @ KR_GRIPPER.T_flange_tcp  # the arm after the move away
    T_site_tcp = site.site.world.T_building_base @ T_tcp
    assert abs(T_site_tcp[2, 3] - 0.31) < 0.005  # 300 mm above the released block's plan height of 10 mm
