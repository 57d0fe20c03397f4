"""Plan generation, the plan text format (round trips, errors by line and column) and plan simulation."""

from __future__ import annotations

import numpy as np
import pytest

from app.assembly.design import PAPER_BLOCK_SIZE, parse_design
from app.assembly.layout import lay_out
from app.assembly.plan_check import check_plan
from app.assembly.plan_format import Blank, Comment, Goto, Gripper, Shift, emit, parse, shifted_pose
from app.assembly.sequence import assembly_sequence, generate_plan
from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc, euler_zyx_deg_to_R, inv, make_T

from .achiever_fakes import PAPER_PLAN_TEXT  # the first paper's plan segment, section 3.3.2


def errors(text: str) -> list[tuple[int, int, str]]:
    with pytest.raises(InputError) as exc:
        parse(text)
    return [(p.line, p.column, p.msg) for p in exc.value.problems]


@pytest.fixture
def paper_plan(paper_wall):
    design = parse_design(paper_wall)
    layout = lay_out(design)
    staged = {s.frame: T_from_xyzabc(s.position_m, (s.yaw_deg, 0, 0)) for s in design.staging}
    return design, layout, generate_plan(design, layout), staged


def test_the_papers_plan_segment_parses_to_its_values():
    steps = parse(PAPER_PLAN_TEXT).steps
    assert [type(s) for s in steps] == [Gripper, Goto, Goto, Gripper, Shift, Goto, Goto, Gripper]
    assert steps[0] == Gripper(False, line=1) and steps[3].closed
    assert steps[2].frame == "block0" and steps[2].xyz_mm == (-12.0, -10.0, -10.0)
    assert steps[6].xyz_mm == (200.0, -300.0, 19.05) and steps[6].abc_deg == (-63.92, 0.0, 0.0)
    assert steps[4].xyz_mm == (0.0, 0.0, 500.0) and steps[6].line == 7


def test_generated_plan_round_trips_and_has_nine_steps_per_block(paper_plan):
    _, layout, plan, _ = paper_plan
    text = emit(plan)
    assert emit(parse(text)) == text
    assert len(plan.steps) == 9 * len(layout)
    first = text.splitlines()[:10]
    assert first[0] == "# c0b0 from block100"
    assert first[2] == "Goto block100 0.00 0.00 300.00 0.00 0.00 0.00"
    assert first[3] == "Goto block100 0.00 0.00 -10.00 0.00 0.00 0.00"  # block centre, 10 mm under the marker
    x, y, z = layout.centres_m[0] * 1000
    yaw = np.degrees(layout.yaw_rad[0])
    assert first[7] == f"Goto building {x:.2f} {y:.2f} {z:.2f} {yaw:.2f} 0.00 0.00"


def test_sequence_is_bottom_course_first_along_each_course(paper_plan):
    _, layout, _, _ = paper_plan
    order = assembly_sequence(layout)
    assert np.all(np.diff(layout.course[order]) >= 0)
    for k in range(layout.courses):
        assert np.all(np.diff(layout.arc_m[order][layout.course[order] == k]) > 0)


def test_comments_blank_lines_and_trailing_comments_are_kept():
    text = "# header\n\nGripper 1  # close\n#\n"
    plan = parse(text)
    assert plan.entries == (Comment("header", 1), Blank(2), Gripper(True, 3, "close"), Comment("", 4))
    assert emit(plan) == text
    assert parse("Gripper 0\r\nGripper 1\r\n").steps == [Gripper(False, 1), Gripper(True, 2)]


def test_malformed_plans_report_every_error_at_its_line_and_column():
    text = (
        "Gripper 0\n"
        "goto block0 0 0 500 0 0 0\n"  # keyword case
        "Goto block0 0 0 5OO 0 0 0\n"  # not a number, at column 17
        "Gripper 2\n"
        "Shift 0 0 500\n"  # three of six numbers: the error is where the rest should be
        "   Jump 1 2 3\n"
        "Goto 9lives 0 0 0 0 0 0\n"
        "Goto building 0 0 0 0 0 0 7\n"
        "Shift 1e999 0 0 0 0 0\n"
    )
    got = errors(text)
    assert [(line, col) for line, col, _ in got] == [(2, 1), (3, 17), (4, 9), (5, 14), (6, 4), (7, 6), (8, 27), (9, 7)]
    assert "write 'Goto'" in got[0][2]
    assert "'5OO'" in got[1][2]
    assert "6 argument(s), got 3" in got[3][2]


def test_a_plan_without_an_instruction_is_refused_at_its_first_line():
    for text in ("", "\n\n", "# staging only\n   # and a note\n"):
        got = errors(text)
        assert [(line, col) for line, col, _ in got] == [(1, 1)] and "no instruction" in got[0][2], text
    assert len(parse("# the first block\nGripper 0\n").steps) == 1


def test_simulation_of_the_paper_wall_plan_passes_from_the_building_origin(paper_plan):
    design, layout, plan, staged = paper_plan
    report = check_plan(parse(emit(plan)), np.eye(4), staged, block=design.block)
    assert report.ok, report.failures[:3]
    assert report.placed == len(layout) and report.steps_checked == 9 * len(layout)


def test_an_out_of_reach_base_fails_every_motion_step(paper_plan):
    design, _, plan, staged = paper_plan
    parsed = parse(emit(plan))
    report = check_plan(parsed, T_from_xyzabc([-3.0, 0.0, 0.0], [0, 0, 0]), staged, block=design.block)
    motions = [i for i, s in enumerate(parsed.steps) if not isinstance(s, Gripper)]
    assert [f.index for f in report.failures] == motions
    assert {f.reason for f in report.failures} == {"unreachable"}
    first = report.failures[0]
    assert first.line == 3 and first.instruction == "Goto block100 0.00 0.00 300.00 0.00 0.00 0.00"
    assert "out of reach" in first.detail


def test_a_target_far_beyond_the_wall_is_reported_alone(paper_plan):
    design, _, plan, staged = paper_plan
    text = emit(plan).replace("Goto building 1890.46 -652.82 310.00", "Goto building 4890.46 -652.82 310.00", 1)
    parsed = parse(text)
    report = check_plan(parsed, np.eye(4), staged, block=design.block)
    assert [(f.index, f.reason) for f in report.failures] == [(5, "unreachable")]
    assert report.failures[0].line == 7


def test_placing_a_block_on_top_of_a_placed_one_is_a_collision(paper_plan):
    design, _, plan, staged = paper_plan
    lines = emit(plan).splitlines(keepends=True)
    # Send the second block down onto the first block's place: the check names the first contact.
    text = "".join([*lines[:17], lines[7], *lines[18:20]])
    report = check_plan(parse(text), np.eye(4), staged, block=design.block)
    (failure,) = report.failures
    assert failure.reason == "collision" and failure.line == 18
    assert failure.detail.startswith("carried block101 overlaps placed block100 by ")
    assert failure.detail.endswith("% into the move")


def test_a_low_traverse_through_a_placed_block_is_caught_on_the_way(paper_plan):
    design, layout, plan, staged = paper_plan
    lines = emit(plan).splitlines(keepends=True)
    centre, yaw = layout.centres_m[0], float(layout.yaw_rad[0])
    along = 0.3 * np.array([np.cos(yaw), np.sin(yaw), 0.0])

    def goto(p):  # tcp 15 mm up, fingers in line with the move: their tips run below the block's top
        x, y, _ = p * 1000
        return f"Goto building {x:.2f} {y:.2f} 15.00 {np.degrees(yaw) + 90:.2f} 0.00 0.00\n"

    text = "".join(lines[:10]) + goto(centre - along) + goto(centre + along)
    report = check_plan(parse(text), np.eye(4), staged, block=design.block)
    (failure,) = report.failures  # both ends are clear of the block: only the sweep sees it
    assert (failure.line, failure.reason) == (12, "collision")
    assert "finger reaches into placed block100" in failure.detail and "on the way" in failure.detail


def test_fingers_lowered_across_a_placed_block_collide_with_it(paper_plan):
    design, layout, plan, staged = paper_plan
    lines = emit(plan).splitlines(keepends=True)
    x, y, z = layout.centres_m[0] * 1000
    yaw = np.degrees(layout.yaw_rad[0]) + 90  # fingers now close along the block's length
    text = "".join(lines[:10]) + f"Goto building {x:.2f} {y:.2f} {z + 5:.2f} {yaw:.2f} 0.00 0.00\n"
    report = check_plan(parse(text), np.eye(4), staged, block=design.block)
    (failure,) = report.failures
    assert failure.reason == "collision" and failure.line == 11
    # Turning as they descend, both fingers enter the block's top just before the end of the move.
    assert failure.detail.count("finger reaches into placed block100") == 2 and "on the way" in failure.detail


def test_unknown_frames_shift_without_pose_and_empty_grasps_are_named():
    text = "Shift 0 0 10 0 0 0\nGoto block7 0 0 0 0 0 0\nGoto building 1800 0 300 0 0 0\nGripper 1\n"
    report = check_plan(parse(text), np.eye(4), {}, block=PAPER_BLOCK_SIZE)
    assert [(f.line, f.reason) for f in report.failures] == [
        (1, "no_pose"),
        (2, "unknown_frame"),
        (4, "nothing_to_grasp"),
    ]


def test_the_swept_wrist_capsule_is_the_arms_wrist_capsule():
    from app.assembly.plan_check import _swept_capsules
    from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER

    q = np.radians([20, -70, 110, 30, 50, -40])
    T_base_tcp = KR_ARM.fk(q) @ KR_GRIPPER.T_flange_tcp
    wrist_tcp = _swept_capsules(KR_ARM, KR_GRIPPER)[-1]
    wrist_base = KR_ARM.forearm_capsules(q)[2]
    for end in (0, 1):
        np.testing.assert_allclose(T_base_tcp[:3, :3] @ wrist_tcp[end] + T_base_tcp[:3, 3], wrist_base[end], atol=1e-12)
    assert wrist_tcp[2] == wrist_base[2]


def test_a_shift_moves_and_turns_the_tcp_along_the_last_goto_frames_axes():
    T_ref_frame = T_from_xyzabc([1.0, -0.5, 0.2], [40.0, 10.0, -5.0])
    T_ref_tcp = T_from_xyzabc([1.3, -0.2, 0.6], [-20.0, 5.0, 170.0])
    step = Shift((10.0, -20.0, 500.0), (15.0, -3.0, 2.0))
    # The tcp in the frame: moved by x y z along its axes, turned by a b c about them.
    T_frame_tcp = inv(T_ref_frame) @ T_ref_tcp
    moved = make_T(euler_zyx_deg_to_R(15.0, -3.0, 2.0) @ T_frame_tcp[:3, :3], T_frame_tcp[:3, 3] + [0.01, -0.02, 0.5])
    assert np.allclose(shifted_pose(T_ref_frame[:3, :3], T_ref_tcp, step), T_ref_frame @ moved, atol=1e-12)
    assert np.allclose(shifted_pose(T_ref_frame[:3, :3], T_ref_tcp, Shift((0, 0, 0), (0, 0, 0))), T_ref_tcp)
