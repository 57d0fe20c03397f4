"""Walls a user designs on the simulator's site: default staging area, marker board, camera view, reasons.

Pure functions only (no simulator processes): the site geometry, the default staging area, the plan check
of arc walls on that site, the achiever's pose timeout and why a stopped move stopped.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.assembly.achiever import AchieverConfig, PlanAchiever, RunState, RunStatus
from app.assembly.plan_check import check_plan
from app.assembly.sequence import TRANSFER_MIN_M, generate_plan, staged_poses, waypoints_around_base
from app.assembly.site import (
    DEFAULT_SITE,
    WALL_ROOM_M,
    default_staging,
    site_for_wall,
    staging_reasons,
    unseen_reasons,
)
from app.assembly.wall import build_wall, simulate
from app.core.problems import InputError
from app.geometry.capsules import point_box_distance_m
from app.geometry.transforms import T_from_xyzabc, apply, inv, make_T
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from sim.assembly import explain_stopped_move
from sim.scene import site_for_design
from tests.assembly.achiever_fakes import T_BASE_BLOCK0, Clock, Gateway, Poses, parse


def arc(radius_m: float, start_deg: float, end_deg: float, courses: int) -> dict:
    """An arc wall about the building origin as a new user designs it: the paper's blocks, 10 mm joints,
    no staging area."""
    guide = {"kind": "arc", "center_m": [0, 0], "radius_m": radius_m, "start_deg": start_deg, "end_deg": end_deg}
    return {"name": "arc", "gap_m": 0.01, "guide": guide, "height_m": 0.02 * courses}


def test_a_wall_over_the_marker_board_is_reported_per_block_with_its_pose():
    wall = build_wall(arc(1.2, 20, 40, 2))  # over the default marker board's corner
    plan = generate_plan(wall.design, wall.layout)
    staged = {s.frame: T for s, T in staged_poses(wall.design, wall.layout)}
    report = check_plan(plan, DEFAULT_SITE.T_building_base, staged, obstacles=DEFAULT_SITE.obstacles())
    hits = [f for f in report.failures if "the building marker's board" in f.detail]
    assert hits and {f.reason for f in report.failures} == {"collision"}
    first = hits[0]
    step = plan.steps[first.index]
    assert first.block == f"block{first.block.removeprefix('block')}" and first.block in staged
    np.testing.assert_allclose(first.pose_mm_deg[:3], step.xyz_mm, atol=0.01)  # the place, building frame
    assert first.detail.startswith(f"carried {first.block} reaches into the building marker's board by ")
    # The simulator lays the marker where the wall leaves it room, and the plan check assumes the same.
    site = site_for_wall(wall.layout.boxes())
    assert np.linalg.norm(site.T_building_marker[:2, 3] - DEFAULT_SITE.T_building_marker[:2, 3]) > 0.05
    np.testing.assert_allclose(site_for_design(wall.design).T_building_marker, site.T_building_marker)
    result = simulate(plan, None, wall)
    assert result["ok"], result["failures"][:3]
    assert "the simulator's default staging area for" in result["site"]


def test_the_default_staging_area_is_sized_seen_reachable_and_clear_of_the_wall():
    wall = build_wall(arc(1.2, -45, 45, 4))  # the wall: 40 blocks, a quarter circle
    n = len(wall.layout)
    assert n == 40
    site = site_for_wall(wall.layout.boxes())
    T = np.array(default_staging(n, wall.design.block, (wall.layout.names, wall.layout.boxes()), 0.3, site))
    assert len(T) == n and not any(unseen_reasons(site, T))
    # Clear of the wall: no corner of a staged block's footprint within WALL_ROOM_M of a wall block.
    corners = np.array([[x, y, -0.01] for x in (-0.085, 0.085) for y in (-0.035, 0.035)])
    points = np.concatenate([apply(T_i, corners) for T_i in T])
    boxes = wall.layout.boxes()
    pairs = np.stack(np.meshgrid(np.arange(len(points)), np.arange(len(boxes)), indexing="ij"), -1).reshape(-1, 2)
    distance = point_box_distance_m(points[pairs[:, 0]], boxes.take(pairs[:, 1]))
    assert distance.min() >= WALL_ROOM_M - 1e-9
    # Within reach: the tool above each block and down on it, gripper straight down.
    T_base_building = inv(site.T_building_base)
    for T_i in T[::7]:
        for z in (0.3, 0.0):
            T_flange = T_base_building @ T_i @ make_T(t=(0, 0, z)) @ inv(KR_GRIPPER.T_flange_tcp)
            assert KR_ARM.ik(T_flange) is not None
    # The simulator stages the blocks exactly there.
    world = site_for_design(wall.design).world.block_poses()
    np.testing.assert_allclose(world["block0"][0][:3, 3], T[0][:3, 3] - [0, 0, 0.01], atol=1e-12)


def test_a_wall_needing_more_blocks_than_the_site_holds_is_refused_with_the_reason():
    wall = build_wall(arc(1.2, -45, 45, 1))
    with pytest.raises(InputError) as exc:
        default_staging(400, wall.design.block, (wall.layout.names, wall.layout.boxes()), 0.3)
    (problem,) = exc.value.problems
    assert problem.loc == ("staging",)
    assert "has room for" in problem.msg and "of the 400 blocks" in problem.msg


def test_staged_blocks_the_camera_cannot_see_are_reported_before_the_arm_moves():
    # The explicit staging area: 5 rows of 8, 0.25 m and 0.12 m apart, from (0.6, -1.0).
    rows = [(0.6 + 0.25 * i, -1.0 - 0.12 * j) for i in range(5) for j in range(8)]
    design = arc(1.2, -45, 45, 2)  # 20 blocks: staged blocks 0 to 19 are used
    design["staging"] = {"blocks": [{"marker_id": k, "position_m": [x, y, 0.02]} for k, (x, y) in enumerate(rows)]}
    wall = build_wall(design)
    plan = generate_plan(wall.design, wall.layout)
    T = np.array([T_from_xyzabc([x, y, 0.02], [0, 0, 0]) for x, y in rows])
    site = site_for_wall(wall.layout.boxes())
    reasons = staging_reasons(site, T, wall.design.block, (wall.layout.names, wall.layout.boxes()), 0.3)
    unseen = [k for k, r in enumerate(reasons) if "outside the base camera's view" in r]
    assert unseen == [6, 7, 14, 15, 22, 23, 30, 31, 38, 39]  # the 7th and 8th of every row
    report = simulate(plan, None, wall)
    staging = [f for f in report["failures"] if f["reason"] == "staging"]
    assert [f["block"] for f in staging] == [f"block{k}" for k in unseen if k < 20]
    assert report["failures"][: len(staging)] == staging  # up front
    first = plan.steps[staging[0]["index"]]
    assert first.frame == "block6" and staging[0]["pose_mm_deg"][:2] == [600.0, -1720.0]


def test_a_step_waiting_too_long_for_a_pose_pauses_the_run_and_says_which():
    clock, gateway = Clock(), Gateway()
    poses = Poses(clock)
    plan = parse("Gripper 0\nGoto block3 0 0 300 0 0 0\n")
    achiever = PlanAchiever(plan, RunState(), poses, gateway, clock, AchieverConfig(pose_timeout_s=5.0))
    achiever.start()
    while achiever.tick() == RunStatus.running and clock.t < 20:
        clock.t += 0.5
    assert achiever.run.status == RunStatus.paused
    assert achiever.run.error == "step 2: block3 not seen for 5.0 s (never seen)"
    assert 5.0 <= clock.t <= 6.5
    poses.see("block3", T_BASE_BLOCK0)
    clock.t += 4.0  # seen, then lost: the pose is 4 s old when the resumed step gives up
    achiever.config = AchieverConfig(max_pose_age_s=1.0, pose_timeout_s=5.0)
    achiever.start()
    while achiever.tick() == RunStatus.running and clock.t < 40:
        clock.t += 0.5
    assert achiever.run.error.startswith("step 2: block3 not seen for 5.0 s (last seen 9.")


def test_a_stopped_move_says_why():
    T_reach = T_from_xyzabc([1.2, 0.0, 0.3], [0, 0, 0])  # gripper down in front of the robot
    q = KR_ARM.ik(T_reach @ inv(KR_GRIPPER.T_flange_tcp))
    far = {"kind": "move", "T_base_tcp": T_from_xyzabc([3.5, 0.0, 0.3], [0, 0, 0]).tolist()}
    assert explain_stopped_move(far, q, T_reach, None).startswith("unreachable pose: out of reach: the wrist")
    near = {"kind": "move", "T_base_tcp": T_from_xyzabc([1.2, 0.01, 0.3], [0, 0, 0]).tolist()}
    assert explain_stopped_move(near, q, T_reach, None) == "the tool stopped 10.0 mm and 0.00 deg from the target"
    at_limit = q.copy()
    at_limit[4] = KR_ARM.joint_limits_rad[4, 1]
    assert explain_stopped_move(near, at_limit, T_reach, None).startswith("joint limit: A5 at 130.0 deg (limit 130)")
    fault = "RSI stopped: 100 late replies in a row"
    assert explain_stopped_move(near, q, T_reach, fault) == fault


def test_a_carry_that_would_pass_by_the_robots_axis_goes_round_it():
    base = np.array([0.02, -0.015])
    start, end = np.array([0.6, -1.0, 0.32]), np.array([0.5, 0.87, 0.38])  # 1.15 m and 1.0 m out
    via = waypoints_around_base(start, end, base)
    path = [start[:2] - base, *(p - base for p in via), end[:2] - base]
    assert len(via) == 4  # 121 deg round: five legs of at most 30 deg
    for a, b in itertools.pairwise(path):  # every straight leg stays 1 m from the axis
        t = np.clip(-np.dot(a, b - a) / np.dot(b - a, b - a), 0, 1)
        assert np.linalg.norm(a + t * (b - a)) >= TRANSFER_MIN_M
    assert waypoints_around_base(start, np.array([1.5, -0.3, 0.3]), base) == []
    # The quarter arc at 1 m: carries from the staging area to its far end go round.
    wall = build_wall(arc(1.0, 0, 90, 2))
    plan = generate_plan(wall.design, wall.layout)
    assert len(plan.steps) > 9 * len(wall.layout)
    assert simulate(plan, None, wall)["ok"]
