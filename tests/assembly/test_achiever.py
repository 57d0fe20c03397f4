"""The plan achiever's state machine with a fake pose source, gateway and clock (no processes)."""

from __future__ import annotations

import numpy as np
import pytest

from app.assembly.achiever import AchieverConfig, PlanAchiever, RunState, RunStatus, placed_blocks
from app.core.problems import ConflictError
from app.geometry.transforms import T_from_xyzabc
from tests.assembly.achiever_fakes import PAPER_PLAN, T_BASE_BLOCK0, T_BASE_BUILDING, Clock, Gateway, Poses, parse


def run_to_end(achiever: PlanAchiever, clock: Clock, poses: Poses | None = None, ticks: int = 200) -> None:
    for _ in range(ticks):
        clock.t += 0.1
        if poses is not None:  # the pose worker keeps seeing the markers
            for frame, p in list(poses.poses.items()):
                poses.see(frame, p.T_base_frame)
        if achiever.tick() != RunStatus.running:
            return


def make(plan=PAPER_PLAN, run=None, config=None):
    clock = Clock()
    poses = Poses(clock)
    gateway = Gateway()
    achiever = PlanAchiever(plan, run or RunState(), poses, gateway, clock, config or AchieverConfig())
    return achiever, poses, gateway, clock


def test_paper_plan_becomes_base_frame_commands_from_the_latest_poses():
    achiever, poses, gateway, clock = make()
    poses.see("block0", T_BASE_BLOCK0)
    poses.see("building", T_BASE_BUILDING)
    achiever.start()
    run_to_end(achiever, clock, poses)
    assert achiever.run.status == RunStatus.completed
    assert achiever.run.last_completed_step == 7
    kinds = [k for k, _ in gateway.sent]
    assert kinds == ["gripper", "move", "move", "gripper", "move", "move", "move", "gripper"]
    above = T_BASE_BLOCK0 @ T_from_xyzabc([0, 0, 0.5], [0, 0, 0])
    grasp = T_BASE_BLOCK0 @ T_from_xyzabc([-0.012, -0.010, -0.010], [0, 0, 0])
    lifted = grasp @ T_from_xyzabc([0, 0, 0.5], [0, 0, 0])
    place = T_BASE_BUILDING @ T_from_xyzabc([0.2, -0.3, 0.01905], [-63.92, 0, 0])
    assert np.allclose(gateway.sent[1][1], above)
    assert np.allclose(gateway.sent[2][1], grasp)
    assert np.allclose(gateway.sent[4][1], lifted)
    assert np.allclose(gateway.sent[6][1], place)
    assert [g for k, g in gateway.sent if k == "gripper"] == [False, True, False]
    # Each record says which pose the step used and how old it was.
    record = achiever.run.records[2]
    assert np.allclose(record.poses_used["block0"]["T_base_frame"], T_BASE_BLOCK0)
    assert 0.0 <= record.poses_used["block0"]["age_s"] <= 1.0
    assert achiever.run.records[0].poses_used == {}


def test_waits_until_the_pose_is_known_and_fresh():
    achiever, poses, gateway, clock = make(config=AchieverConfig(max_pose_age_s=0.5))
    achiever.start()
    achiever.tick()  # Gripper 0: needs no pose
    for _ in range(3):
        clock.t += 0.1
        achiever.tick()
    assert len(gateway.sent) == 1  # Goto block0 waits: no pose yet
    poses.see("block0", T_BASE_BLOCK0)
    clock.t += 1.0  # ... and now it is stale
    achiever.tick()
    assert len(gateway.sent) == 1
    poses.see("block0", T_BASE_BLOCK0)
    achiever.tick()
    assert len(gateway.sent) == 2 and gateway.sent[1][0] == "move"
    assert achiever.pose_wait_s == pytest.approx(1.0)  # from t = 0.3 (the tick after Gripper 0) to 1.3


def test_a_moved_block_is_approached_where_it_is_now():
    achiever, poses, gateway, clock = make(config=AchieverConfig(max_pose_age_s=5.0, pose_after_step_start=True))
    poses.see("block0", T_BASE_BLOCK0)
    achiever.start()
    achiever.tick()
    clock.t += 0.1
    achiever.tick()
    achiever.tick()  # Gripper 0 done
    clock.t += 0.1
    achiever.tick()  # Goto block0 starts waiting now: the pose seen at t = 0 is older, it does not count
    assert len(gateway.sent) == 1
    moved = T_from_xyzabc([0.9, -0.8, 0.01], [80.0, 0.0, 0.0])
    poses.see("block0", moved)
    achiever.tick()
    assert np.allclose(gateway.sent[1][1], moved @ T_from_xyzabc([0, 0, 0.5], [0, 0, 0]))


def test_resume_starts_at_the_first_step_not_completed():
    first, poses, _gateway, clock = make()
    poses.see("block0", T_BASE_BLOCK0)
    poses.see("building", T_BASE_BUILDING)
    first.start()
    while first.run.last_completed_step < 3:  # up to and including Gripper 1
        clock.t += 0.1
        poses.see("block0", T_BASE_BLOCK0)
        first.tick()
    stored = RunState(first.run.status, first.run.last_completed_step, list(first.run.records))
    # The process dies; a new achiever (and a new gateway) picks the stored run up.
    second, poses2, gateway2, clock2 = make(run=stored)
    poses2.see("building", T_BASE_BUILDING)
    second.start()
    run_to_end(second, clock2, poses2)
    assert second.run.status == RunStatus.completed
    assert [k for k, _ in gateway2.sent] == ["move", "move", "move", "gripper"]  # Shift, 2 Gotos, Gripper 0
    grasp = T_BASE_BLOCK0 @ T_from_xyzabc([-0.012, -0.010, -0.010], [0, 0, 0])
    assert np.allclose(gateway2.sent[0][1], grasp @ T_from_xyzabc([0, 0, 0.5], [0, 0, 0]))


def test_a_gripper_step_in_flight_at_a_crash_is_sent_again_with_the_same_state():
    first, poses, gateway, clock = make()
    poses.see("block0", T_BASE_BLOCK0)
    first.start()
    while not (gateway.sent and gateway.sent[-1] == ("gripper", True)):
        clock.t += 0.1
        poses.see("block0", T_BASE_BLOCK0)
        first.tick()
    assert first.run.last_completed_step == 2  # Gripper 1 sent, not yet completed
    stored = RunState(RunStatus.running, 2, list(first.run.records))
    second, _, gateway2, _ = make(run=stored)
    second.start()
    second.tick()
    assert gateway2.sent == [("gripper", True)]  # closes again (no-op), never opens first


def test_a_block_already_placed_is_never_picked_again():
    twice = PAPER_PLAN + PAPER_PLAN
    assert placed_blocks(twice, 7) == {"block0"}
    assert placed_blocks(twice, 6) == set()
    achiever, poses, gateway, clock = make(plan=twice)
    poses.see("block0", T_BASE_BLOCK0)
    poses.see("building", T_BASE_BUILDING)
    achiever.start()
    run_to_end(achiever, clock, poses)
    assert achiever.run.status == RunStatus.failed
    assert "block0 is already placed" in achiever.run.error
    assert achiever.run.last_completed_step == 8  # the second Gripper 0 ran; its Goto block0 did not
    assert len(gateway.sent) == 9


def test_pause_resume_abort():
    achiever, poses, gateway, clock = make()
    poses.see("block0", T_BASE_BLOCK0)
    with pytest.raises(ConflictError):
        achiever.pause()
    achiever.start()
    achiever.tick()  # Gripper 0 in flight
    achiever.pause()
    for _ in range(5):
        clock.t += 0.1
        achiever.tick()
    assert achiever.run.last_completed_step == 0  # the step in flight finished and was recorded ...
    assert len(gateway.sent) == 1  # ... and nothing new was sent
    achiever.start()
    clock.t += 0.1
    poses.see("block0", T_BASE_BLOCK0)
    achiever.tick()
    assert len(gateway.sent) == 2
    achiever.abort()
    assert achiever.tick() == RunStatus.aborted
    with pytest.raises(ConflictError):
        achiever.start()


def test_a_command_stopped_by_the_gateway_pauses_the_run_and_resume_sends_it_again():
    achiever, _poses, gateway, _clock = make()
    achiever.start()
    achiever.tick()
    gateway.stop_next = True  # emergency stop on the gateway
    achiever.tick()
    assert achiever.run.status == RunStatus.paused and "stopped" in achiever.run.error
    assert achiever.run.last_completed_step == -1
    achiever.start()
    achiever.tick()
    assert gateway.sent == [("gripper", False), ("gripper", False)]


def test_a_refused_command_fails_the_run():
    far = parse("Goto building 9000 0 0 0 0 0")
    achiever, poses, gateway, _clock = make(plan=far)
    poses.see("building", T_BASE_BUILDING)
    achiever.start()
    assert achiever.tick() == RunStatus.failed
    assert "outside the workspace" in achiever.run.error
    assert gateway.sent == []


def test_shift_without_a_move_before_it_fails():
    achiever, _, _, _ = make(plan=parse("Shift 0 0 100 0 0 0"))
    achiever.start()
    assert achiever.tick() == RunStatus.failed
    assert "needs a Goto before it" in achiever.run.error


def test_shift_moves_along_the_axes_of_the_last_goto_frame():
    plan = parse("Goto block0 0 0 100 0 0 0\nShift 100 0 0 0 0 0\nShift 0 0 0 90 0 0")
    achiever, poses, gateway, clock = make(plan=plan)
    T_frame = T_from_xyzabc([1.0, -0.5, 0.0], [90.0, 0.0, 0.0])  # frame x = base y
    poses.see("block0", T_frame)
    achiever.start()
    run_to_end(achiever, clock, poses)
    assert achiever.run.status == RunStatus.completed
    start, shifted, turned = (T for _, T in gateway.sent)
    assert np.allclose(shifted[:3, 3] - start[:3, 3], [0.0, 0.1, 0.0])
    assert np.allclose(turned[:3, 3], shifted[:3, 3])  # turned about the tool point
    assert np.allclose(turned[:3, :3], T_from_xyzabc([0, 0, 0], [180.0, 0, 0])[:3, :3])
