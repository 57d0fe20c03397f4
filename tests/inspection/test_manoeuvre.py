"""Fine manoeuvre (eqs. 8-12): hand-computed cases and a simulated approach to a switch on a wall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.bim.goals import Goal
from app.core.problems import InputError
from app.geometry.transforms import inv
from app.inspection.localise import T_base_lidar, depth_from_frontal_range_m
from app.inspection.manoeuvre import fine_goal, fine_manoeuvre, manoeuvre_done, max_move_m, move_m, yaw_rad
from app.inspection.mission import FINE_STEPS, look_closely, visit_goal
from app.inspection.stabilise import StableBox
from app.robots.scout.drive import Pose2D
from tests.inspection.wall_site import (
    CAMERA,
    IDEAL,
    LIDAR,
    PTZ,
    WALL_X_M,
    WallInspectionSite,
    box_px,
    frontal_range_m,
    on_wall,
)

T_BASE_CAMERA = PTZ.T_base_camera()  # 0.25 m ahead of the base centre, 1 m up


def _box(u: float, v: float, height_px: float, class_name: str = "switch") -> StableBox:
    return StableBox(
        class_name, (u - height_px / 2, v - height_px / 2, u + height_px / 2, v + height_px / 2), 0.9, 1.0, 0
    )


def test_eqs_8_to_10_hand_computed():
    assert yaw_rad(540.0, IDEAL) == pytest.approx(math.atan(0.1))  # box left of centre: turn left (+)
    assert move_m(100.0, 200.0, 3.0) == pytest.approx(1.5)  # half the anchor's height: halve the distance
    assert move_m(300.0, 200.0, 3.0) == pytest.approx(-1.5)  # too big: back off
    # beta = |480 - 480| + 50 = 50 px; I_h / 2 = 479.5 px, from c_y to the image's bottom edge (it ends at 959.5)
    assert max_move_m([_box(640, 480, 100)], IDEAL, 3.0) == pytest.approx(3.0 * (1 - 50 / 479.5))
    # beta = |200 - 480| + 50 = 330 px
    assert max_move_m([_box(640, 480, 100), _box(640, 200, 100)], IDEAL, 3.0) == pytest.approx(3.0 * (1 - 330 / 479.5))


def test_several_objects_mean_yaw_max_move_capped_by_eq_10():
    boxes = [_box(540, 480, 100), _box(740, 200, 100), _box(640, 480, 150, "board")]
    manoeuvre = fine_manoeuvre(boxes, IDEAL, 3.0, {"switch": 200.0, "board": 200.0}, Pose2D(0, 0, 0), T_BASE_CAMERA)
    assert manoeuvre.yaw_rad == pytest.approx((math.atan(0.1) + math.atan(-0.1) + 0.0) / 3)
    assert manoeuvre.capped  # max(1.5, 1.5, 0.75) = 1.5 m over the cap 3 (1 - 330 / 479.5) = 0.935 m
    assert manoeuvre.move_m == pytest.approx(3.0 * (1 - 330 / 479.5))


def test_eqs_11_12_fine_goal_in_the_building_frame():
    # straight ahead, facing +y: the base moves 1 m along +y
    assert fine_goal(Pose2D(2.0, 3.0, math.pi / 2), 0.0, 1.0, T_BASE_CAMERA) == pytest.approx((2.0, 4.0, math.pi / 2))
    # turning 90 degrees left on the spot: the camera stays, the base swings round it
    x, y, yaw = fine_goal(Pose2D(0.0, 0.0, 0.0), math.pi / 2, 0.0, T_BASE_CAMERA)
    assert (x, y, yaw) == pytest.approx((0.25, -0.25, math.pi / 2))
    # a pan of 90 degrees: the camera looks along the base's +y, and moves that way
    x, y, yaw = fine_goal(Pose2D(0.0, 0.0, 0.0), 0.0, 1.0, PTZ.T_base_camera(pan_rad=math.pi / 2))
    assert (x, y, yaw) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)


def test_simulated_approach_centres_the_switch_at_its_anchor_height():
    """The Scout 3.6 m from the wall and turned 12 degrees away from a distribution board 1.1 m up: after
    the loop (detect, localise the wall, manoeuvre) it is centred and as tall as its anchor in the image."""
    board = on_wall("board", 0.6, 0.75, 0.3, 0.4, "IfcElectricDistributionBoard")
    anchor = {"board": 220.0}
    T_lidar_camera = inv(T_base_lidar(LIDAR)) @ T_BASE_CAMERA
    pose = Pose2D(1.4, 0.0, math.radians(-12.0))
    for step in range(8):
        box = StableBox("board", box_px(board, pose), 0.9, 1.0, step)
        depth = depth_from_frontal_range_m(frontal_range_m(pose), T_lidar_camera)
        manoeuvre = fine_manoeuvre([box], CAMERA, depth, anchor, pose, T_BASE_CAMERA)
        if manoeuvre_done(manoeuvre):
            break
        pose = manoeuvre.goal
    assert manoeuvre_done(manoeuvre) and step <= 5
    x1, y1, x2, y2 = box_px(board, pose)
    assert abs((x1 + x2) / 2 - CAMERA.cx) < CAMERA.fx * math.tan(math.radians(2.0))
    assert y2 - y1 == pytest.approx(220.0, rel=0.05)
    assert y1 >= 0 and y2 <= CAMERA.height  # kept in view


def test_stops_under_2_degrees_and_5_cm_and_refuses_unknown_classes():
    done = fine_manoeuvre([_box(645, 480, 199)], IDEAL, 3.0, {"switch": 200.0}, Pose2D(0, 0, 0), T_BASE_CAMERA)
    assert manoeuvre_done(done)
    assert not manoeuvre_done(
        fine_manoeuvre([_box(545, 480, 199)], IDEAL, 3.0, {"switch": 200.0}, Pose2D(0, 0, 0), T_BASE_CAMERA)
    )
    with pytest.raises(InputError):
        fine_manoeuvre([_box(645, 480, 199, "door")], IDEAL, 3.0, {"switch": 200.0}, Pose2D(0, 0, 0), T_BASE_CAMERA)
    with pytest.raises(InputError):
        fine_manoeuvre([], IDEAL, 3.0, {}, Pose2D(0, 0, 0), T_BASE_CAMERA)
    np.testing.assert_allclose(T_BASE_CAMERA[:3, 3], (0.25, 0.0, 1.0))


def test_a_goal_offset_from_its_planned_view_is_corrected_by_the_fine_manoeuvre():
    """The goal planned the board 300 px tall, centred, from 1.5 m; navigation left the Scout 0.8 m further
    back, 0.3 m aside and turned 10 degrees. visit_goal's fine manoeuvres turn and move it until under
    2 degrees and 5 cm: the board centred and as tall as planned, and the item judged from there."""
    board = on_wall("board", 0.6, 0.75, 0.3, 0.4, "IfcElectricDistributionBoard")
    ideal = Pose2D(WALL_X_M - 0.01 - 1.5 - 0.25, 0.6, 0.0)  # the camera 1.5 m before the board's front
    _, top, _, bottom = box_px(board, ideal)
    planned_px = bottom - top
    assert planned_px == pytest.approx(300.0, rel=0.1)
    offset = (ideal.x_m - 0.8, ideal.y_m + 0.3, math.radians(10.0))
    goal = Goal(offset, ["board"], {"board": 1.0}, {"board": planned_px})
    site = WallInspectionSite(board, np.random.default_rng(4))
    first = look_closely(site, 0, goal, [board], max_steps=0)
    outcome = visit_goal(WallInspectionSite(board, np.random.default_rng(4)), 0, goal, [board])
    assert 1 <= outcome.fine_steps <= FINE_STEPS
    (verdict,) = outcome.verdicts
    assert verdict.status == "installed" and verdict.localisation_error_m < 0.02
    final = outcome.window.pose
    u1, v1, u2, v2 = box_px(board, final)
    assert abs((u1 + u2) / 2 - CAMERA.cx) < CAMERA.fx * math.tan(math.radians(2.0))
    assert v2 - v1 == pytest.approx(planned_px, rel=0.05)
    assert verdict.coverage > 1.5 * first.verdicts[0].coverage  # the closer view: first at 0.8 m further
    (fu1, _, fu2, _) = box_px(board, first.window.pose)
    assert abs((fu1 + fu2) / 2 - CAMERA.cx) > CAMERA.fx * math.tan(math.radians(5.0))  # off-centre before
