"""A tilted PTZ camera at a goal: localisation from the level lidar (eq. 6 on the wall's plane), the item placed
on its BIM face, the fine manoeuvre (eqs. 8-10 with the tilt), and a whole visit on the simulated wall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.bim.goals import Goal
from app.bim.visibility import face_of, pixels_of
from app.geometry.transforms import inv
from app.inspection.localise import (
    T_base_lidar,
    depth_from_frontal_range_m,
    localise,
    localise_on_plane,
    undistorted_box,
)
from app.inspection.manoeuvre import fine_goal, fine_manoeuvre, max_move_m, yaw_rad
from app.inspection.mission import visit_goal
from app.inspection.stabilise import StableBox
from app.robots.scout.drive import Pose2D
from tests.inspection import wall_site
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


def T_lidar_camera(tilt_rad: float) -> np.ndarray:
    return inv(T_base_lidar(LIDAR)) @ PTZ.T_base_camera(0.0, tilt_rad)


def looking_at(item, pose: Pose2D) -> float:
    """The tilt (positive: down) that puts ``item``'s face centre on the camera's axis from ``pose``."""
    centre = face_of(item, samples_per_side=1).centre
    eye = wall_site.T_building_camera(pose)[:3, 3]
    return math.atan2(eye[2] - centre[2], float(np.hypot(*(centre - eye)[:2])))


def high_item(rng: np.random.Generator, pose: Pose2D, tilt_rad: float):
    """An item on the wall about where the camera at ``pose``, tilted by ``tilt_rad``, looks."""
    ahead_m = WALL_X_M - 0.01 - (pose.x_m + 0.25)
    centre_z = PTZ.camera_height_m + ahead_m * math.tan(-tilt_rad) + rng.uniform(-0.1, 0.1)
    height_m = rng.uniform(0.1, 0.5)
    return on_wall("it", pose.y_m + rng.uniform(-0.3, 0.3), centre_z - height_m / 2, rng.uniform(0.1, 0.6), height_m)


def test_the_lidars_range_is_the_walls_distance_along_the_tilted_axis():
    pose = Pose2D(2.0, 0.3, 0.0)
    D = frontal_range_m(pose)  # the lidar 0.1 m ahead of the base centre: 5 - 2.1
    tilt = math.radians(-25.0)
    # the camera 0.15 m ahead of the lidar: the wall 2.75 m ahead horizontally, its axis meeting it farther
    assert depth_from_frontal_range_m(D, T_lidar_camera(tilt)) == pytest.approx(2.75 / math.cos(tilt), abs=1e-9)
    assert depth_from_frontal_range_m(D, T_lidar_camera(0.0)) == pytest.approx(2.75, abs=1e-9)


def test_tilted_localisation_is_within_3_cm_of_the_truth_where_the_level_formula_misses_by_decimetres():
    """The camera 1.4-2.4 m from the wall looking up 12-30 degrees (the PTZ's range) at items about on its
    axis (1.3-2.4 m up), boxes with 1.5 px noise, the lidar's 2 cm range noise over a window of 15 frames
    (their median, as at a goal): eq. 6 on the lidar's wall plane within 3 cm mean; on the BIM's face
    (``localise_on_plane``, what the BIM filter reports) within 1 cm, the size within 2 cm. Eq. 6 as for a
    level camera (the return's depth along the tilted axis as ``z = D``) misses by decimetres."""
    rng = np.random.default_rng(5)
    errors, on_face, sizes, level_formula = [], [], [], []
    for _ in range(40):
        pose = Pose2D(WALL_X_M - rng.uniform(1.65, 2.65), rng.uniform(-0.5, 0.5), math.radians(rng.uniform(-2, 2)))
        tilt = math.radians(rng.uniform(-30.0, -12.0))
        item = high_item(rng, pose, tilt)
        T = wall_site.T_building_camera(pose, tilt)
        box = box_px(item, pose, rng, 1.5, tilt)
        assert min(box) > 0 and box[2] < CAMERA.width - 1 and box[3] < CAMERA.height - 1
        ranges = [frontal_range_m(pose, rng) for _ in range(15)]
        located = localise("switch", 0.9, box, depth_from_frontal_range_m(ranges, T_lidar_camera(tilt)), CAMERA, T)
        face = face_of(item, samples_per_side=1)
        errors.append(np.linalg.norm(located.centre_building_m - face.centre))
        placed = localise_on_plane("switch", 0.9, box, face.centre, face.normal, CAMERA, T)
        on_face.append(np.linalg.norm(placed.centre_building_m - face.centre))
        sizes += [abs(placed.width_m - item.width_m), abs(placed.height_m - item.height_m)]
        z = (inv(T_lidar_camera(tilt)) @ np.array([np.median(ranges), 0.0, 0.0, 1.0]))[2]
        x1, y1, x2, y2 = undistorted_box(box, CAMERA) * z
        level = (T @ np.array([(x1 + x2) / 2, (y1 + y2) / 2, z, 1.0]))[:3]
        level_formula.append(np.linalg.norm(level - face.centre))
    assert np.mean(errors) < 0.03 and np.max(errors) < 0.06
    assert np.mean(on_face) < 0.01 and np.max(sizes) < 0.02
    assert np.mean(level_formula) > 0.2


def test_a_level_camera_is_localised_as_eq_6_writes_it():
    pose = Pose2D(2.5, 0.2, 0.0)
    item = on_wall("sw", 0.3, 1.1, 0.2, 0.3)
    T = wall_site.T_building_camera(pose)
    box = box_px(item, pose)
    depth = depth_from_frontal_range_m(frontal_range_m(pose), T_lidar_camera(0.0))
    located = localise("switch", 0.9, box, depth, CAMERA, T)
    x1, y1, x2, y2 = undistorted_box(box, CAMERA) * depth
    np.testing.assert_allclose(located.centre_building_m, (T @ [(x1 + x2) / 2, (y1 + y2) / 2, depth, 1.0])[:3])
    assert located.width_m == pytest.approx(x2 - x1) and located.height_m == pytest.approx(y2 - y1)


def ideal_box(item, pose: Pose2D, tilt_rad: float) -> StableBox:
    uv = pixels_of(face_of(item, samples_per_side=1).corners, wall_site.T_building_camera(pose, tilt_rad), IDEAL)[0]
    return StableBox("switch", (*uv.min(axis=0), *uv.max(axis=0)), 0.9, 1.0, 0)


def test_tilted_eq_8_turns_the_box_to_the_image_centre_and_eq_10_stops_it_at_the_images_edge():
    pose = Pose2D(3.2, 0.0, 0.0)
    item = on_wall("sw", 0.45, 2.3, 0.1, 0.1)
    tilt = math.radians(-28.0)
    box = ideal_box(item, pose, tilt)
    yaw = yaw_rad(box.centre_px[0], IDEAL, box.centre_px[1], tilt)
    turned = fine_goal(pose, yaw, 0.0, PTZ.T_base_camera(0.0, tilt))
    assert (ideal_box(item, turned, tilt).centre_px[0]) == pytest.approx(IDEAL.cx, abs=0.5)
    level = fine_goal(pose, yaw_rad(box.centre_px[0], IDEAL), 0.0, PTZ.T_base_camera(0.0, tilt))
    assert abs(ideal_box(item, level, tilt).centre_px[0] - IDEAL.cx) > 10  # the paper's eq. 8 misses
    # eq. 10: from straight before it, moving by the cap toward the wall puts the box's top row on the
    # image's top edge
    facing = Pose2D(pose.x_m, 0.45, 0.0)
    ahead_m = WALL_X_M - 0.01 - (facing.x_m + 0.25)
    centred = ideal_box(item, facing, tilt)
    cap = max_move_m([centred], IDEAL, ahead_m, tilt)
    moved = Pose2D(facing.x_m + cap, facing.y_m, 0.0)
    half_height_px = min(IDEAL.cy + 0.5, IDEAL.height - 0.5 - IDEAL.cy)
    assert ideal_box(item, moved, tilt).box_px[1] == pytest.approx(IDEAL.cy - half_height_px, abs=1.0)
    assert max_move_m([centred], IDEAL, ahead_m, 0.0) - cap > 0.1  # the paper's eq. 10 would lose it


def test_a_high_board_is_judged_and_localised_from_a_tilted_goal_with_the_fine_manoeuvre():
    """A board 2.1 m up, the goal 1.6 m before it looking up, navigation leaving the Scout 0.3 m back and
    turned 6 degrees: visit_goal tilts the camera, manoeuvres (eqs. 8-12 with the tilt), keeps it in view
    and places the board on its face within 3 cm."""
    board = on_wall("board", 0.4, 2.1, 0.3, 0.4, "IfcElectricDistributionBoard")
    ideal = Pose2D(WALL_X_M - 0.01 - 1.6 - 0.25, 0.4, 0.0)
    tilt = looking_at(board, ideal)
    _, top, _, bottom = box_px(board, ideal, tilt_rad=tilt)
    goal = Goal((ideal.x_m - 0.3, ideal.y_m + 0.1, math.radians(6.0)), ["board"], {"board": 1.0},
                {"board": bottom - top}, tilt)  # fmt: skip
    site = WallInspectionSite(board, np.random.default_rng(2))
    outcome = visit_goal(site, 0, goal, [board])
    assert site.tilt_rad == tilt and outcome.window.T_base_camera == pytest.approx(PTZ.T_base_camera(0.0, tilt))
    (verdict,) = outcome.verdicts
    assert verdict.status == "installed" and verdict.localisation_error_m < 0.03
    assert outcome.fine_steps >= 1
    u1, v1, u2, v2 = box_px(board, outcome.window.pose, tilt_rad=tilt)
    assert v1 > 0 and v2 < CAMERA.height - 1 and abs((u1 + u2) / 2 - CAMERA.cx) < CAMERA.fx * math.tan(math.radians(2))
    manoeuvre = fine_manoeuvre(
        [StableBox("board", (u1, v1, u2, v2), 0.9, 1.0, 0)],
        CAMERA,
        depth_from_frontal_range_m(frontal_range_m(outcome.window.pose), T_lidar_camera(tilt)),
        {"board": bottom - top},
        outcome.window.pose,
        PTZ.T_base_camera(0.0, tilt),
    )
    assert abs(manoeuvre.move_m) < 0.1
