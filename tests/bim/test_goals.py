"""Goal points: the paper's equations on hand-computed cases, then the checked, moved, shared and ordered goals."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.bim import goals as goals_module
from app.bim.building import Building, Component, Storey
from app.bim.cli import goal_line
from app.bim.goals import (
    BASE_CANNOT_REACH,
    LIES_FLAT,
    NO_FREE_POSE,
    NO_ROOM,
    NOT_REACHABLE,
    OCCLUDED,
    OPENING_MAX_OFF_NORMAL_RAD,
    Goal,
    GoalPlan,
    ViewingCamera,
    alpha_rad,
    base_pose_space,
    coplanar_groups,
    default_start,
    goal_points,
    items_to_inspect,
    paper_goal_points,
    paper_viewing_distance_m,
    start_components,
    storey_regions,
    straight_lengths,
    visit_order,
)
from app.bim.ifc import read_ifc
from app.bim.maps import occupancy_grid
from app.bim.sample_flat import write_sample_flat
from app.bim.schemas import GoalRequest
from app.bim.visibility import fills_opening
from app.cli import main
from app.core.problems import InputError
from app.inspection.bim_filter import FilterThresholds
from app.inspection.mission import goal_of_json
from app.navigation.costmap import inflate, reachable_from
from app.robots.scout.drive import Pose2D, T_from_pose
from app.robots.scout.ptz import PtzMount
from app.vision.camera import Camera
from sim.bim_world import bim_world, project_components
from sim.inspection_mission import SimulatedDetector
from tests.bim.imported import imported
from tests.bim.synthetic import box, wall_with_door
from tests.conftest import shared_data

# fx = fy = 500 px and the principal point in the middle: phi_h = atan(500 / 500) = 45 deg, phi_v = atan(0.8).
CAMERA = ViewingCamera(Camera.from_intrinsics(500, 500, 499.5, 399.5, 1000, 800), height_m=1.0)
TAN_V, TAN_H = 0.8, 1.0


def switch(guid: str, x: float, y: float, normal=(1.0, 0.0), z: float = 1.1) -> Component:
    return Component(guid, "IfcSwitchingDevice", guid, "Ground", np.array([x, y, z]), 0.08, 0.08, 0.02,
                     np.array([*normal, 0.0]))  # fmt: skip


def angle_error(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# --- the paper ------------------------------------------------------------------------------------------------


def test_a_door_facing_plus_x_gets_its_goal_on_the_normal_at_eq_3s_distance_heading_alpha_minus_180() -> None:
    door = Component("door", "IfcDoor", "door", "Ground", np.array([2.0, 3.0, 0.0]), 0.9, 2.1, 0.1,
                     np.array([1.0, 0.0, 0.0]))  # fmt: skip
    assert alpha_rad(door.normal) == 0.0  # eq. 1
    # eq. 3: H = 2.1 > 2 d0; d_v = 1.1 (2.1 - 1.0) / 0.8 = 1.5125; d_h = 1.1 * 0.45 / 1 = 0.495
    (goal,) = paper_goal_points([door], CAMERA, floor_z_m=0.0)
    assert goal.viewing_distance_m == pytest.approx(1.5125)
    assert goal.pose[:2] == pytest.approx((2.0 + 1.5125, 3.0))  # eq. 2
    assert angle_error(goal.pose[2], math.radians(0 - 180)) < 1e-12  # eq. 4
    assert goal.items == ("door",)


def test_a_wide_item_is_limited_by_the_horizontal_field_of_view() -> None:
    # d_h = 1.1 * (3.0 / 2) / 1 = 1.65 > d_v = 1.1 (2.1 - 1.0) / 0.8 = 1.5125
    assert paper_viewing_distance_m(2.1, 3.0, CAMERA) == pytest.approx(1.65)


def test_an_item_below_twice_the_camera_height_is_viewed_from_the_minimum_distance() -> None:
    # H = 1.2 <= 2 d0 = 2.0, so H = 2.0: d = 1.1 (2.0 - 1.0) / 0.8 = 1.375 (not 1.1 * 0.2 / 0.8 = 0.275)
    assert paper_viewing_distance_m(1.2, 0.08, CAMERA) == pytest.approx(1.375)
    assert paper_viewing_distance_m(0.3, 0.08, CAMERA) == pytest.approx(1.375)
    assert paper_viewing_distance_m(2.0, 0.08, CAMERA) == pytest.approx(1.375)
    assert paper_viewing_distance_m(2.4, 0.08, CAMERA) == pytest.approx(1.1 * 1.4 / TAN_V)


def test_two_coplanar_switches_1_m_apart_share_one_goal_and_2_m_apart_do_not() -> None:
    a, b = switch("a", 0.0, 0.0), switch("b", 0.0, 1.0)
    (shared,) = paper_goal_points([a, b], CAMERA, 0.0)
    # eq. 5: middle (0, 0.5), H_o = 1.18 -> 2 d0, W_o = 0.04 + 1 + 0.04 = 1.08: d = max(1.375, 1.1 * 0.54 / 1)
    assert shared.items == ("a", "b")
    assert shared.pose[:2] == pytest.approx((1.375, 0.5))
    far = switch("c", 0.0, 2.0)
    goals = paper_goal_points([a, far], CAMERA, 0.0)
    assert [g.items for g in goals] == [("a",), ("c",)]
    assert [g.pose[:2] for g in goals] == [pytest.approx((1.375, 0.0)), pytest.approx((1.375, 2.0))]


def test_close_items_facing_different_ways_do_not_share_and_pairs_follow_the_checklist() -> None:
    a, b = switch("a", 0.0, 0.0), switch("b", 0.5, 0.5, normal=(0.0, -1.0))
    assert [g.items for g in paper_goal_points([a, b], CAMERA, 0.0)] == [("a",), ("b",)]
    # Algorithm 1 looks at i and i + 1 only: a, c share, then b is alone, even though b and d could share.
    c, d = switch("c", 0.0, 0.5), switch("d", 1.0, 0.5, normal=(0.0, -1.0))
    assert [g.items for g in paper_goal_points([a, c, b, d], CAMERA, 0.0)] == [("a", "c"), ("b", "d")]


def test_heights_count_from_the_storey_floor() -> None:
    upper = switch("a", 0.0, 0.0, z=3.0 + 1.1)
    assert paper_goal_points([upper], CAMERA, 3.0)[0].viewing_distance_m == pytest.approx(1.375)


def test_coplanar_groups_chain_close_items_of_one_plane_and_keep_parallel_walls_apart() -> None:
    row = [switch(f"s{k}", 0.0, 1.2 * k) for k in range(3)]  # 1.2 m gaps: a chain, 2.4 m end to end
    other_wall = switch("w", 0.5, 0.6)  # same normal, 0.5 m in front of the row's plane
    facing_away = switch("x", 0.0, 0.3, normal=(-1.0, 0.0))
    lone = switch("far", 0.0, 4.0)
    assert coplanar_groups([*row, other_wall, facing_away, lone], 1.5) == [[0, 1, 2]]


# --- the camera -----------------------------------------------------------------------------------------------


def test_the_goal_camera_is_the_simulated_scouts_ptz_camera_at_pan_and_tilt_0() -> None:
    pose = (1.0, 2.0, 0.7)
    T_building_base = T_from_pose(Pose2D(*pose), 3.0)
    expected = T_building_base @ PtzMount((CAMERA.forward_m, 0.0, CAMERA.height_m)).T_base_camera()
    assert np.allclose(CAMERA.T_building_camera(np.array(pose), 3.0), expected)
    assert np.allclose(CAMERA.T_building_camera(np.array([pose, pose]), 3.0), [expected, expected])


def test_a_tilted_goal_camera_is_the_ptz_camera_at_that_tilt() -> None:
    pose = (1.0, 2.0, 0.7, math.radians(-20.0))
    expected = T_from_pose(Pose2D(*pose[:3]), 3.0) @ PtzMount((0.25, 0.0, 1.0)).T_base_camera(0.0, pose[3])
    assert np.allclose(CAMERA.T_building_camera(np.array(pose), 3.0), expected)
    assert np.allclose(CAMERA.T_building_camera(np.array([pose, pose]), 3.0), [expected, expected])
    assert expected[2, 2] == pytest.approx(math.sin(math.radians(20.0)))  # looking up


def test_the_viewing_camera_reads_the_camera_json_with_scout_defaults_and_refuses_bad_fields() -> None:
    source = Camera.from_intrinsics(500, 500, 499.5, 399.5, 1000, 800).to_json()
    camera = ViewingCamera.from_json(source)
    assert (camera.height_m, camera.forward_m, camera.scaling_factor, camera.sharing_radius_m) == (1.0, 0.25, 0.1, 1.5)
    assert camera.footprint_radius_m == pytest.approx(0.699 / 2)
    assert math.degrees(camera.half_fov_h_rad) == pytest.approx(45.0)
    assert math.tan(camera.half_fov_v_rad) == pytest.approx(0.8)
    assert ViewingCamera.from_json({**source, "height_m": 1.2}).height_m == 1.2
    with pytest.raises(InputError) as error:
        ViewingCamera.from_json({**source, "height_m": -1, "min_coverage": 2, "opening_min_coverage": 1.5})
    assert {tuple(p.loc) for p in error.value.problems} == {("height_m",), ("min_coverage",), ("opening_min_coverage",)}
    assert (
        camera.opening_min_coverage,
        ViewingCamera.from_json({**source, "opening_min_coverage": 0.9}).opening_min_coverage,
    ) == (0.8, 0.9)
    assert (camera.tilt_min_deg, camera.tilt_max_deg) == (-30.0, 30.0)
    assert ViewingCamera.from_json({**source, "tilt_min_deg": -45, "tilt_max_deg": 0}).tilt_range_rad == (
        pytest.approx(math.radians(-45.0)),
        0.0,
    )
    with pytest.raises(InputError) as error:
        ViewingCamera.from_json({**source, "tilt_min_deg": 10, "tilt_max_deg": 95})
    assert {tuple(p.loc) for p in error.value.problems} == {("tilt_min_deg",), ("tilt_max_deg",)}
    example = json.loads((EXAMPLES / "camera.json").read_text())
    assert (example["tilt_min_deg"], example["tilt_max_deg"]) == (-30.0, 30.0)


# --- better than the paper: checked goals ---------------------------------------------------------------------


def face_corners(c: Component) -> np.ndarray:
    """The four corners of the face the robot looks at, from the component's own numbers: a door's or
    window's midway through its depth (its leaf or pane), another item's front."""
    n = np.array([c.normal[0], c.normal[1], 0.0])
    along = np.array([-n[1], n[0], 0.0])
    base = c.position + (0.0 if c.ifc_class in ("IfcDoor", "IfcWindow") else n * c.depth_m / 2)
    return np.array([base + s * c.width_m / 2 * along + np.array([0, 0, h]) for s in (-1, 1) for h in (0, c.height_m)])


def pinhole_pixels(points: np.ndarray, pose, camera: ViewingCamera, floor_z_m: float, tilt_rad: float = 0.0):
    """Pixels of building points from the camera `forward_m` ahead of the robot at the goal, tilted down by
    `tilt_rad` about its x axis (optical frame: x right, y down, z forward)."""
    x, y, yaw = pose
    level = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    c, s = math.cos(tilt_rad), math.sin(tilt_rad)
    forward = c * level + s * np.array([0.0, 0.0, -1.0])
    down = c * np.array([0.0, 0.0, -1.0]) - s * level
    rel = points - (np.array([x, y, floor_z_m + camera.height_m]) + camera.forward_m * level)
    p = np.stack([rel @ right, rel @ down, rel @ forward], axis=1)
    assert (p[:, 2] > 0).all()
    return (p @ camera.camera.K.T)[:, :2] / p[:, 2:]


def assert_goals_frame_their_items(plan: GoalPlan, building: Building, camera: ViewingCamera, storey: str) -> None:
    floor = next(s.elevation_m for s in building.storeys if s.name == storey)
    components = {c.guid: c for c in building.components}
    w, h = camera.camera.width, camera.camera.height
    for goal in plan.goals:
        for guid in goal.items:
            if fills_opening(components[guid]) and goal.coverage[guid] < camera.opening_min_coverage:
                assert goal.coverage[guid] >= camera.partial_min_share, (guid, goal.coverage[guid])  # seen in part
                continue
            uv = pinhole_pixels(face_corners(components[guid]), goal.pose, camera, floor, goal.tilt_rad)
            assert (uv >= -0.5).all() and (uv[:, 0] <= w - 0.5).all() and (uv[:, 1] <= h - 0.5).all(), (guid, uv)
            least = camera.opening_min_coverage if fills_opening(components[guid]) else camera.min_coverage
            assert goal.coverage[guid] >= least, (guid, goal.coverage[guid])
            assert goal.height_px[guid] == pytest.approx(np.ptp(uv[:, 1]), abs=1.0)


def assert_free_on_the_inflated_map(plan: GoalPlan, grid, camera: ViewingCamera) -> None:
    """Each goal's centre is free on the inflated map and the robot's rectangle there covers no obstacle."""
    inflated = inflate(grid, camera.footprint_radius_m)
    along, across = np.meshgrid(np.linspace(-0.5, 0.5, 40), np.linspace(-0.5, 0.5, 30))
    local = np.stack([along.ravel() * camera.footprint_length_m, across.ravel() * camera.footprint_width_m], 1)
    for goal in plan.goals:
        x, y, yaw = goal.pose
        i, j = inflated.cell_of(np.array([x, y]))
        assert not inflated.occupied[i, j], goal.pose
        c, s = math.cos(yaw), math.sin(yaw)
        body = np.array([x, y]) + local @ np.array([[c, s], [-s, c]])
        ij = grid.cell_of(body)
        assert grid.inside(ij).all() and not grid.occupied[ij[:, 0], ij[:, 1]].any(), goal.pose


def plan_for(
    building: Building, guids: list[str], start=(3.0, 0.5), travel="path", camera: ViewingCamera = CAMERA
) -> GoalPlan:
    grid = occupancy_grid(building, "Ground")
    items = [c for c in building.components if c.guid in guids]
    plan = goal_points(building, items, grid, camera, start_xy=start, storey="Ground", travel=travel)
    assert_goals_frame_their_items(plan, building, camera, "Ground")
    assert_free_on_the_inflated_map(plan, grid, camera)
    return plan


def test_a_door_and_a_switch_beside_it_share_one_goal_as_close_as_their_faces_fit() -> None:
    plan = plan_for(wall_with_door(), ["door", "switch"])
    (goal,) = plan.goals
    assert sorted(goal.items) == ["door", "switch"] and plan.unreachable == []
    # The door's own goal: on its normal (x = 2.45) as close as the level camera at 1 m fits its top with the
    # margin s, (1 + s)(2.1 - 1.0) / 0.8 = 1.5125 m before its leaf (mid-wall, y = 3.1); it frames the switch
    # beside the door too, with larger images than the pair's goal (aimed at x = 2.64 from the switch's plane).
    # The robot's centre is 0.25 m behind its camera.
    assert goal.pose[:2] == pytest.approx((2.45, 3.1 - 1.5125 - 0.25), abs=1e-9)
    assert angle_error(goal.pose[2], math.pi / 2) < 1e-9  # facing +y, alpha - 180 with alpha = -90
    # The paper's goal for the pair (eq. 5) is as far from their positions (mid-wall, 0.1 m behind the face),
    # but it places the robot, not its camera, which stands 0.25 m nearer: the door's top is cut off.
    (paper,) = plan.paper_goals
    assert paper.goal.items == ("door", "switch") and paper.goal.viewing_distance_m == pytest.approx(1.5125)
    assert paper.reachable and not paper.passes and paper.framed == {"door": False, "switch": True}
    assert paper.height_px["door"] > CAMERA.camera.height / (1 + CAMERA.scaling_factor)


def test_the_detectors_least_height_is_its_input_height_in_the_frames_pixels() -> None:
    # The Scout's 1280 x 960 frame scaled to the installation model's 416 px: 64 px there, 197 px here.
    scout = ViewingCamera(Camera.from_intrinsics(1040, 1040, 639.5, 479.5, 1280, 960))
    assert (scout.detector_input_px, scout.detector_min_input_px) == (416, 64.0)
    assert scout.detector_min_height_px == pytest.approx(64 * 1280 / 416)
    assert CAMERA.detector_min_height_px == pytest.approx(64 * 1000 / 416)
    source = CAMERA.camera.to_json()
    assert ViewingCamera.from_json({**source, "detector_min_input_px": 0}).detector_min_height_px == 0.0
    assert ViewingCamera.from_json({**source, "detector_input_px": 640}).detector_min_height_px == 100.0
    with pytest.raises(InputError) as error:
        ViewingCamera.from_json({**source, "detector_input_px": 0, "detector_min_input_px": -1})
    assert {tuple(p.loc) for p in error.value.problems} == {("detector_input_px",), ("detector_min_input_px",)}


def test_an_item_shown_too_small_for_the_detector_from_a_shared_goal_gets_a_closer_one_where_there_is() -> None:
    # The switch beside the door is 28.7 px tall from the door's goal; 0.28 m before it, 143.5 px.
    shared = plan_for(wall_with_door(), ["door", "switch"], camera=replace(CAMERA, detector_min_input_px=0.0))
    assert [g.items for g in shared.goals] == [["door", "switch"]]
    assert shared.goals[0].height_px["switch"] == pytest.approx(28.7, abs=0.1)
    for least_px in (60.0, 143.0):  # in the frame: the detector's input here is the frame's 1000 px
        camera = replace(CAMERA, detector_input_px=1000, detector_min_input_px=least_px)
        plan = plan_for(wall_with_door(), ["door", "switch"], camera=camera)
        (own,) = [g for g in plan.goals if "switch" in g.items]
        assert own.items == ["switch"] and own.height_px["switch"] == pytest.approx(143.5, abs=0.1)
        assert own.pose[:2] == pytest.approx((3.24, 2.451), abs=1e-3)  # on its normal, its front at the wall
        (door,) = [g for g in plan.goals if "door" in g.items]  # from its other face: as close, as tall
        assert door.items == ["door"] and door.height_px["door"] == pytest.approx(shared.goals[0].height_px["door"])


def test_an_item_no_goal_shows_large_enough_for_the_detector_keeps_its_shared_goal() -> None:
    shared = plan_for(wall_with_door(), ["door", "switch"], camera=replace(CAMERA, detector_min_input_px=0.0))
    # Nowhere 150 px tall: the robot's front stops the camera 0.28 m before the wall (143.5 px at most).
    unreachable_size = replace(CAMERA, detector_input_px=1000, detector_min_input_px=150.0)
    assert plan_for(wall_with_door(), ["door", "switch"], camera=unreachable_size).to_json() == shared.to_json()
    # A low crate before the switch keeps the robot 1 m off its wall, where the switch is under 60 px tall.
    building = wall_with_door()
    building.elements.append(box("crate", (2.95, 2.0, 0.0), (4.5, 3.0, 0.4), "IfcFurnishingElement"))
    crate_free = replace(CAMERA, detector_input_px=1000, detector_min_input_px=60.0)
    plan = plan_for(building, ["door", "switch"], camera=crate_free)
    assert [(g.items, g.pose) for g in plan.goals] == [(["door", "switch"], shared.goals[0].pose)]


def test_an_item_keeps_its_shared_goal_where_the_base_gets_closer_only_sliding_sideways(monkeypatch) -> None:
    # A low kerb 1.1 m before the wall: the 0.93 x 0.70 m base fits across the strip facing the wall, but
    # cannot turn in it (1.16 m across its corners), so it gets before the switch only by sliding sideways.
    building = wall_with_door()
    building.elements.append(box("kerb", (3.0, 1.8, 0.0), (6.5, 1.9, 0.4)))
    camera = replace(CAMERA, detector_input_px=1000, detector_min_input_px=100.0)
    shared = plan_for(building, ["door", "switch"], camera=camera)
    assert [(g.items, g.height_px["switch"]) for g in shared.goals] == [
        (["door", "switch"], pytest.approx(28.7, abs=0.1))
    ]
    monkeypatch.setattr(goals_module, "SLIDE_FREE_STEP_DEG", None)  # the pose space's 8-connected steps
    sliding = plan_for(building, ["door", "switch"], camera=camera)
    assert [g.pose[:2] for g in sliding.goals if g.items == ["switch"]] == [pytest.approx((3.24, 2.451), abs=1e-3)]


def closed_behind(building: Building) -> Building:
    """`building` with a wall 0.2 m behind its door's leaf: the door can be seen from its front only."""
    building.elements.append(box("behind", (0.0, 3.3, 0.0), (6.0, 3.5, 2.7)))
    return building


def test_a_goal_inside_an_obstacle_moves_back_along_the_normal() -> None:
    building = closed_behind(wall_with_door())
    building.elements.append(box("crate", (2.4, 1.2, 0.0), (2.9, 1.7, 0.4), "IfcFurnishingElement"))
    (goal,) = plan_for(building, ["door"]).goals
    assert goal.pose[0] == pytest.approx(2.45)  # still on the door's normal
    # The robot's front (half its 0.93 m length ahead of its centre) just short of the crate, in 0.1 m steps.
    front_m = goal.pose[1] + CAMERA.footprint_length_m / 2
    assert 1.2 - 0.15 < front_m < 1.2
    assert goal.coverage["door"] == 1.0  # the crate is low: the camera sees the whole door over it


def test_a_goal_where_the_robots_rear_would_hit_a_wall_moves_to_where_the_whole_robot_fits() -> None:
    building = wall_with_door()
    # A wall behind: the door's own goal (centre y = 1.3375, 0.39 m from it, free on the inflated map) would
    # put the robot's rear (0.465 m behind its centre) into it.
    building.elements.append(box("back", (0.0, 0.75, 0.0), (6.0, 0.95, 2.7)))
    (goal,) = plan_for(building, ["door"], start=(4.5, 2.0)).goals  # asserts the rectangle is clear
    assert goal.pose[:2] != pytest.approx((2.45, 3.1 - 1.5125 - 0.25))
    assert goal.coverage["door"] >= 0.95


def segment_meets_box(a: np.ndarray, b: np.ndarray, lo, hi) -> bool:
    """Slab test of the segment a -> b against an axis-aligned box."""
    d = b - a
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if not lo[k] <= a[k] <= hi[k]:
                return False
            continue
        ta, tb = sorted(((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]))
        t0, t1 = max(t0, ta), min(t1, tb)
    return t0 <= t1


def test_a_goal_behind_a_pillar_moves_around_the_item_to_a_pose_that_sees_it() -> None:
    building = wall_with_door()
    pillar = ((3.09, 2.2, 0.0), (3.39, 2.5, 2.7))
    building.elements.append(box("pillar", *pillar, "IfcColumn"))
    (goal,) = plan_for(building, ["switch"]).goals
    assert abs(goal.pose[0] - 3.24) > 0.3  # off the switch's normal, which the pillar blocks
    camera_at = goal.T_building_camera(CAMERA, 0.0)[:3, 3]
    corners = face_corners(building.components[1])
    assert not any(segment_meets_box(camera_at, c, *pillar) for c in corners)
    assert goal.coverage["switch"] == 1.0


def closed_room(door: bool) -> Building:
    """A 3 x 3 m room (walls 0.2 m thick, x 4..7, y 4..7) with a switch inside on its west wall, and a big
    floor around it; with `door`, a 1 m opening in its south wall."""
    south = [box("south", (4.0, 4.0, 0.0), (7.0, 4.2, 2.7))]
    if door:
        south = [box("south-a", (4.0, 4.0, 0.0), (5.0, 4.2, 2.7)), box("south-b", (6.0, 4.0, 0.0), (7.0, 4.2, 2.7))]
    elements = [
        *south,
        box("north", (4.0, 6.8, 0.0), (7.0, 7.0, 2.7)),
        box("west", (4.0, 4.0, 0.0), (4.2, 7.0, 2.7)),
        box("east", (6.8, 4.0, 0.0), (7.0, 7.0, 2.7)),
        box("slab", (0.0, 0.0, -0.2), (10.0, 10.0, 0.0), "IfcSlab"),
        box("switch", (4.2, 5.46, 1.1), (4.22, 5.54, 1.18), "IfcSwitchingDevice"),
    ]
    item = switch("switch", 4.21, 5.5)
    return Building("IFC4", 1.0, [Storey("g", "Ground", 0.0)], elements, [item])


def test_an_item_in_a_closed_room_is_unreachable_from_outside_and_reachable_through_a_door() -> None:
    plan = plan_for(closed_room(door=False), ["switch"], start=(1.0, 1.0))
    assert plan.goals == [] and plan.unreachable == [{"guid": "switch", "reason": NOT_REACHABLE}]
    (goal,) = plan_for(closed_room(door=True), ["switch"], start=(1.0, 1.0)).goals
    assert 4.2 < goal.pose[0] < 6.8 and 4.2 < goal.pose[1] < 6.8


def test_an_item_in_a_pocket_too_narrow_for_the_robot_has_no_free_pose_in_front() -> None:
    building = wall_with_door()
    building.elements.append(box("screen", (3.0, 2.5, 0.0), (3.6, 2.6, 2.7)))  # 0.4 m before the switch
    building.elements.append(box("screen-left", (3.0, 2.6, 0.0), (3.05, 3.0, 2.7)))
    building.elements.append(box("screen-right", (3.55, 2.6, 0.0), (3.6, 3.0, 2.7)))
    plan = plan_for(building, ["switch"])
    assert plan.goals == [] and plan.unreachable == [{"guid": "switch", "reason": NO_FREE_POSE}]


def test_an_item_behind_a_counter_taller_than_the_camera_is_occluded() -> None:
    building = wall_with_door()
    building.elements.append(box("counter", (2.9, 2.45, 0.0), (3.6, 2.95, 1.3), "IfcFurnishingElement"))
    plan = plan_for(building, ["switch"])
    assert plan.goals == [] and plan.unreachable == [{"guid": "switch", "reason": OCCLUDED}]


def test_a_tall_door_facing_a_shallow_room_is_seen_from_its_other_side_unless_that_is_shallow_too() -> None:
    building = wall_with_door()
    # 1.2 m before the door's leaf: the level camera needs 1.5125 m to fit the door's top.
    building.elements.append(box("front", (0.0, 1.7, 0.0), (6.0, 1.9, 2.7)))
    plan = plan_for(building, ["door", "switch"], start=(4.5, 2.45))
    door_goal = next(g for g in plan.goals if "door" in g.items)
    assert door_goal.pose[1] > 3.2 and angle_error(door_goal.pose[2], -math.pi / 2) < math.radians(1)  # behind
    assert plan.unreachable == [] and door_goal.coverage["door"] >= 0.95
    plan = plan_for(closed_behind(building), ["door", "switch"], start=(4.5, 2.45))
    assert plan.unreachable == [{"guid": "door", "reason": NO_ROOM}]  # on both sides
    assert [g.items for g in plan.goals] == [["switch"]]  # the switch is small enough


def tall_door_over_a_long_shallow_room(post: bool = False, front_y_m: float = 1.1) -> Building:
    """`wall_with_door` closed behind, a wall 1.7 m before the wall's face (y 1.1..1.3; `front_y_m` .. + 0.2)
    all along it: the level camera needs 1.51 m before the leaf (0.1 m into the wall) for the door's top,
    which leaves the robot's rear (0.715 m behind its camera) in that wall; along the room's diagonal the
    distance is there, and the side of the door's opening hides a strip of it. `post`: a 2.5 m post (0.1 x
    0.1 m) just before the door's west edge, which hides a strip of it from every pose."""
    building = closed_behind(wall_with_door())
    building.elements.append(box("front", (0.0, front_y_m, 0.0), (6.0, front_y_m + 0.2, 2.7)))
    if post:
        building.elements.append(box("post", (2.0, 2.8, 0.0), (2.1, 2.9, 2.5), "IfcFurnishingElement"))
    return building


def test_a_tall_door_over_a_shallow_room_is_framed_from_its_diagonal_past_the_side_of_its_opening() -> None:
    building = tall_door_over_a_long_shallow_room()
    (door,) = [c for c in building.components if c.guid == "door"]
    whole = replace(CAMERA, opening_min_coverage=CAMERA.min_coverage, partial_min_share=0.0)
    grid = occupancy_grid(building, "Ground")
    plan = goal_points(building, [door], grid, whole, start_xy=(4.5, 2.0), storey="Ground")
    (unreachable,) = plan.unreachable
    assert plan.goals == [] and reason_parts(unreachable["reason"]) <= {NO_ROOM, NO_FREE_POSE}  # seen whole: none
    plan = plan_for(building, ["door"], start=(4.5, 2.0))  # asserts the frame with the margin s, the robot's fit
    (goal,) = plan.goals
    assert plan.unreachable == [] and goal.tilt_rad == 0.0
    assert CAMERA.opening_min_coverage == goal.coverage["door"] < CAMERA.min_coverage  # one column of samples hid
    x, y, yaw = goal.pose
    camera_xy = np.array([x, y]) + CAMERA.forward_m * np.array([math.cos(yaw), math.sin(yaw)])
    off_normal = math.degrees(math.atan2(abs(camera_xy[0] - 2.45), 3.1 - camera_xy[1]))
    assert 45.0 < off_normal <= math.degrees(OPENING_MAX_OFF_NORMAL_RAD) + 0.1
    assert np.linalg.norm(camera_xy - [2.45, 3.1]) > 1.5125  # farther than the level camera needs head-on
    # by the pinhole, the strip the opening's side hides (0.1 m of wall before the leaf) is under 0.3 of its width
    assert 0.1 * math.tan(math.radians(off_normal)) / 0.9 < 0.3
    behind_a_post = tall_door_over_a_long_shallow_room(post=True)
    grid = occupancy_grid(behind_a_post, "Ground")
    whole = replace(CAMERA, partial_min_share=0.0)
    plan = goal_points(behind_a_post, [door], grid, whole, start_xy=(4.5, 2.0), storey="Ground")
    assert plan.goals == [] and [u["guid"] for u in plan.unreachable] == ["door"]  # only its opening may hide it
    (goal,) = plan_for(behind_a_post, ["door"], start=(4.5, 2.0)).goals  # seen in part, past the post
    assert CAMERA.partial_min_share <= goal.coverage["door"] < CAMERA.opening_min_coverage


def test_a_tall_door_over_a_shallower_room_is_framed_from_70_degrees_off_its_normal() -> None:
    """The room 1.5 m deep (the front wall at y 1.3..1.5): no pose within 60 degrees of the door's normal frames
    it, one at 70 does (the candidates' farthest arc), past the side of its opening, within the BIM filter's
    75 degrees for the line of sight (before: the filter's 60, and the door unreachable)."""
    plan = plan_for(tall_door_over_a_long_shallow_room(front_y_m=1.3), ["door"], start=(4.5, 2.2))
    (goal,) = plan.goals
    assert plan.unreachable == [] and goal.coverage["door"] == CAMERA.opening_min_coverage
    x, y, yaw = goal.pose
    camera_xy = np.array([x, y]) + CAMERA.forward_m * np.array([math.cos(yaw), math.sin(yaw)])
    off_normal = math.degrees(math.atan2(abs(camera_xy[0] - 2.45), 3.1 - camera_xy[1]))
    assert 60.0 < off_normal <= math.degrees(OPENING_MAX_OFF_NORMAL_RAD) + 0.1
    assert math.degrees(OPENING_MAX_OFF_NORMAL_RAD) == pytest.approx(70.0)
    assert math.degrees(OPENING_MAX_OFF_NORMAL_RAD) < FilterThresholds().max_normal_angle_deg


def high_window_in_a_shallow_room() -> Building:
    """A 0.8 x 0.76 m window 1.75 m up in the wall of `wall_with_door` (closed behind), a room 2.4 m deep in
    front of it (y 0.6..3.0): the level camera (phi_v = atan 0.8) needs its top, 1.59 m above the camera
    with the margin s, 2.19 m from its pane (midway through the wall, 0.1 m in); the robot's camera gets no
    farther than about 1.7 m from it. Looking up steeply from nearer, the wall's face below hides the pane's
    bottom."""
    building = closed_behind(wall_with_door())
    building.elements.append(box("front", (0.0, 0.4, 0.0), (6.0, 0.6, 2.7)))
    window = Component("window", "IfcWindow", "window", "Ground", np.array([4.4, 3.1, 1.75]), 0.8, 0.76, 0.2,
                       np.array([0.0, -1.0, 0.0]), "wall-right")  # fmt: skip
    building.components.append(window)
    return building


def test_a_high_window_in_a_shallow_room_gets_a_goal_looking_up_that_frames_it_with_the_margin() -> None:
    building = high_window_in_a_shallow_room()
    # level and seen whole: an oblique view past the side of its opening (`opening_min_coverage`) not taken
    level = replace(
        CAMERA, tilt_min_deg=0.0, tilt_max_deg=0.0, opening_min_coverage=CAMERA.min_coverage, partial_min_share=0.0
    )
    grid = occupancy_grid(building, "Ground")
    (window,) = [c for c in building.components if c.guid == "window"]
    plan = goal_points(building, [window], grid, level, start_xy=(4.5, 1.9), storey="Ground")
    (unreachable,) = plan.unreachable
    assert plan.goals == [] and reason_parts(unreachable["reason"]) <= {NO_ROOM, NO_FREE_POSE}
    plan = plan_for(building, ["window"], start=(4.5, 1.9))  # the default range: -30 .. 30 degrees
    (goal,) = plan.goals
    assert plan.unreachable == [] and goal.items == ["window"]
    assert math.radians(-30.0) <= goal.tilt_rad < math.radians(-5.0)  # looking up
    assert goal.tilt_rad == pytest.approx(math.radians(round(math.degrees(goal.tilt_rad), 1)), abs=1e-12)
    assert 0.6 + CAMERA.footprint_length_m / 2 < goal.pose[1] < 3.0 and angle_error(goal.pose[2], math.pi / 2) < 0.01
    # The face enlarged by s about its centre, projected by the pinhole at the goal's tilt: inside the image.
    corners = face_corners(window)
    enlarged = corners.mean(axis=0) + (corners - corners.mean(axis=0)) * (1 + CAMERA.scaling_factor)
    uv = pinhole_pixels(enlarged, goal.pose, CAMERA, 0.0, goal.tilt_rad)
    w, h = CAMERA.camera.width, CAMERA.camera.height
    assert (uv >= -0.5).all() and (uv[:, 0] <= w - 0.5).all() and (uv[:, 1] <= h - 0.5).all(), uv
    level_uv = pinhole_pixels(enlarged, goal.pose, CAMERA, 0.0)
    assert (level_uv[:, 1] < -0.5).any()  # the same pose, level: its top is out of the image


def test_a_goal_round_trips_through_json_with_its_tilt_and_a_stored_goal_without_one_is_level() -> None:
    goal = Goal((1.25, -2.5, 1.5708), ["window"], {"window": 0.96}, {"window": 212.5}, math.radians(-25.5))
    written = json.loads(json.dumps(goal.to_json()))
    assert written["tilt_deg"] == -25.5
    again = goal_of_json(written)
    assert again == replace(goal, tilt_rad=again.tilt_rad) and again.tilt_rad == pytest.approx(goal.tilt_rad, abs=1e-12)
    del written["tilt_deg"]
    assert goal_of_json(written).tilt_rad == 0.0


def test_level_goals_are_unchanged_where_the_level_camera_frames_every_item() -> None:
    building = closed_behind(wall_with_door())
    items = building.components
    grid = occupancy_grid(building, "Ground")
    with_tilt = goal_points(building, items, grid, CAMERA, start_xy=(3.0, 0.5), storey="Ground")
    level = replace(CAMERA, tilt_min_deg=0.0, tilt_max_deg=0.0)
    without = goal_points(building, items, grid, level, start_xy=(3.0, 0.5), storey="Ground")
    assert with_tilt.to_json() == without.to_json() and with_tilt.goals
    assert all(g.tilt_rad == 0.0 for g in with_tilt.goals)


def test_a_window_facing_out_is_seen_from_inside_and_a_skylight_is_unreachable_lying_flat() -> None:
    building = closed_room(door=True)
    building.elements.append(box("bank", (4.0, 7.0, 0.0), (7.0, 7.6, 2.7)))  # nowhere to stand outside it
    # A window in the room's north wall (y 6.8..7.0), its normal out of the room.
    window = Component("window", "IfcWindow", "window", "Ground", np.array([5.5, 6.9, 0.9]), 1.0, 0.8, 0.2,
                       np.array([0.0, 1.0, 0.0]), "north")  # fmt: skip
    skylight = Component("skylight", "IfcWindow", "skylight", "Ground", np.array([5.5, 5.5, 2.6]), 1.0, 0.1, 1.0,
                         np.array([1.0, 0.0, 0.0]))  # fmt: skip
    building.components += [window, skylight]
    plan = plan_for(building, ["window", "skylight"], start=(1.0, 1.0))
    (goal,) = plan.goals
    assert goal.items == ["window"] and 4.2 < goal.pose[1] < 6.8  # inside the room, facing north
    assert angle_error(goal.pose[2], math.pi / 2) < math.radians(1)
    assert plan.unreachable == [{"guid": "skylight", "reason": LIES_FLAT}]
    building = closed_room(door=False)
    building.components.append(window)
    # Set down in each room the items face: the closed room is a region of its own, with a start inside it.
    grid = occupancy_grid(building, "Ground")
    building.components.append(switch("out", 4.0 - 0.01, 5.5, normal=(-1.0, 0.0)))
    regions = storey_regions(grid, CAMERA, building.components)
    assert [[c.guid for c in items] for _, items in regions] == [["switch", "window"], ["out"]]
    (inside_xy, _), (outside_xy, _) = regions
    assert 4.2 < inside_xy[0] < 6.8 and 4.2 < inside_xy[1] < 6.8 and outside_xy[0] < 4.0
    assert default_start(grid, CAMERA, building.components) == pytest.approx(inside_xy)


def test_three_switches_in_a_row_share_one_goal_where_the_paper_needs_two() -> None:
    building = closed_room(door=False)
    building.components = [switch(f"s{k}", 0.01, 2.0 + k, z=1.1) for k in range(3)]
    building.elements += [box(f"s{k}", (0.0, 1.96 + k, 1.1), (0.02, 2.04 + k, 1.18), "IfcSwitchingDevice")
                          for k in range(3)]  # fmt: skip
    sharing = replace(CAMERA, detector_min_input_px=0.0)
    plan = plan_for(building, ["s0", "s1", "s2"], start=(2.0, 8.0), camera=sharing)
    assert [sorted(g.items) for g in plan.goals] == [["s0", "s1", "s2"]]
    assert [g.goal.items for g in plan.paper_goals] == [("s0", "s1"), ("s2",)]
    # The detector's 64 px at its 416 px input (154 px here) are the shared goal's 8 cm switches seen from
    # close up, one goal each.
    close = plan_for(building, ["s0", "s1", "s2"], start=(2.0, 8.0))
    assert sorted(g.items[0] for g in close.goals) == ["s0", "s1", "s2"] and len(close.goals) == 3
    assert min(g.height_px[g.items[0]] for g in close.goals) >= CAMERA.detector_min_height_px


def test_the_visit_order_never_travels_more_than_the_checklist_order() -> None:
    # Switches on the free sides of the closed room's walls, listed in a zig-zag order.
    building = closed_room(door=False)
    spots = [(4.0, 6.5, (-1.0, 0.0)), (7.0, 4.5, (1.0, 0.0)), (4.0, 4.5, (-1.0, 0.0)), (7.0, 6.5, (1.0, 0.0)),
             (5.5, 7.0, (0.0, 1.0)), (5.5, 4.0, (0.0, -1.0))]  # fmt: skip
    building.components = [switch(f"s{k}", x + 0.01 * n[0], y + 0.01 * n[1], n) for k, (x, y, n) in enumerate(spots)]
    plan = plan_for(building, [c.guid for c in building.components], start=(1.0, 5.5), travel="straight")
    assert sorted(g for goal in plan.goals for g in goal.items) == sorted(c.guid for c in building.components)
    checklist = sorted(plan.goals, key=lambda g: min(int(guid[1:]) for guid in g.items))
    stops = np.array([(1.0, 5.5)] + [g.pose[:2] for g in checklist])
    as_listed = float(np.linalg.norm(np.diff(stops, axis=0), axis=1).sum())
    assert plan.travel_m <= as_listed + 1e-9
    visited = np.array([(1.0, 5.5)] + [g.pose[:2] for g in plan.goals])
    assert plan.travel_m == pytest.approx(float(np.linalg.norm(np.diff(visited, axis=0), axis=1).sum()))


def route_length(route: list[int], lengths: np.ndarray) -> float:
    return float(sum(lengths[a, b] for a, b in itertools.pairwise(route)))


def test_visit_order_walks_a_line_in_order_and_is_mostly_optimal_on_random_stops() -> None:
    points = np.array([[0.0, 0.0], [3.0, 0.0], [1.0, 0.0], [4.0, 0.0], [2.0, 0.0]])
    assert visit_order(straight_lengths(points)) == [2, 4, 1, 3]
    rng = np.random.default_rng(7)
    optimal = 0
    for _ in range(200):
        lengths = straight_lengths(rng.uniform(0, 10, (7, 2)))
        ours = route_length([0, *visit_order(lengths)], lengths)
        best = min(route_length([0, *r], lengths) for r in itertools.permutations(range(1, 7)))
        optimal += ours <= best + 1e-9
        assert ours <= route_length(list(range(7)), lengths) + 1e-9
    assert optimal >= 170  # measured 177 of 200 (nearest neighbour alone: 73)


def test_items_of_another_storey_and_a_start_in_a_wall_are_refused_at_their_field() -> None:
    building = wall_with_door()
    grid = occupancy_grid(building, "Ground")
    other = switch("up", 1.0, 1.0)
    other.storey = "Upper"
    with pytest.raises(InputError) as error:
        goal_points(building, [building.components[0], other], grid, CAMERA, start_xy=(3, 0.5), storey="Ground")
    assert [tuple(p.loc) for p in error.value.problems] == [("items", 1)]
    door = building.components[0]
    with pytest.raises(InputError) as error:
        goal_points(building, [door, door], grid, CAMERA, start_xy=(3, 0.5), storey="Ground")
    assert [tuple(p.loc) for p in error.value.problems] == [("items", 1)]
    with pytest.raises(InputError) as error:
        goal_points(building, building.components, grid, CAMERA, start_xy=(1.0, 3.1), storey="Ground")
    with pytest.raises(InputError) as error:
        goal_points(building, building.components, grid, CAMERA, start_xy=(3, 0.5), storey="Cellar")
    assert "Ground" in str(error.value)


# --- real models ----------------------------------------------------------------------------------------------

SHARED_IFC = Path(__file__).resolve().parents[3] / "shared" / "data" / "ifc"
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
# The examples' camera without its distortion, so that the pinhole check below is the truth.
EXAMPLE_CAMERA = ViewingCamera(Camera.from_json((EXAMPLES / "camera.json").read_text()).ideal())
REASONS = {NO_FREE_POSE, NOT_REACHABLE, BASE_CANNOT_REACH, OCCLUDED, NO_ROOM, LIES_FLAT}


def reason_parts(reason: str) -> set[str]:
    """A reason's parts without their side's name (`inside: ...; outside: ...`)."""
    return {part.split(": ", 1)[1] if part.startswith(SIDES) else part for part in reason.split("; ")}


SIDES = ("inside: ", "outside: ", "front: ", "back: ")


def region_plans(building: Building, camera: ViewingCamera, travel: str = "path"):
    """Per storey with components and per region of it (`storey_regions`): (storey, grid, start, plan)."""
    for storey in sorted({c.storey for c in building.components if c.storey}):
        storey, components = items_to_inspect(building, None, storey)
        grid = occupancy_grid(building, storey)
        for start, items in storey_regions(grid, camera, components):
            yield storey, grid, start, items, goal_points(building, items, grid, camera, start_xy=start,
                                                          storey=storey, travel=travel)  # fmt: skip


@pytest.fixture(scope="module", params=["sample-flat", "duplex", "IfcOpenHouse_IFC4"])
def model(request: pytest.FixtureRequest) -> tuple[str, Building]:
    if request.param == "sample-flat":
        return request.param, imported(EXAMPLES / "sample-flat.ifc")
    return request.param, imported(shared_data(SHARED_IFC / f"{request.param}.ifc", "an IFC model"))


def test_every_goal_on_the_sample_flat_duplex_and_ifcopenhouse_frames_its_items(model) -> None:
    name, building = model
    served = total = 0
    for storey, grid, start, components, plan in region_plans(building, EXAMPLE_CAMERA):
        assert_goals_frame_their_items(plan, building, EXAMPLE_CAMERA, storey)
        assert_free_on_the_inflated_map(plan, grid, EXAMPLE_CAMERA)
        reachable = reachable_from(inflate(grid, EXAMPLE_CAMERA.footprint_radius_m), start)
        base = base_pose_space(grid, EXAMPLE_CAMERA)
        for goal in plan.goals:
            assert reachable[tuple(grid.cell_of(np.array(goal.pose[:2])))]
            assert base.label_at(np.array(goal.pose)) in start_components(base, start)  # the rectangle gets there
        assert set().union(*(reason_parts(u["reason"]) for u in plan.unreachable)) <= REASONS
        seen = [g for goal in plan.goals for g in goal.items]
        assert sorted(seen + [u["guid"] for u in plan.unreachable]) == sorted(c.guid for c in components)
        served, total = served + len(seen), total + len(components)
        assert len(plan.goals) <= len(plan.paper_goals)
    if name == "sample-flat":
        assert served == total == 14  # the project's own flat: every item can be seen from its hall and rooms
    else:
        # Measured: duplex 24 of 38 with this camera level (the Scout's: 26), the robot set down in each flat of
        # Level 2 (the others: tall doors and high windows facing rooms too shallow for a level camera to frame
        # them, and two skylights; before both faces of doors and windows and the flats: 16); with the PTZ's
        # tilt the two high windows too; three items of Level 1 whose poses only a disc of the Scout's half width
        # reaches, not its 0.93 x 0.70 m base (corners it cannot turn through), once it is set down in that part
        # of Level 1 too (`storey_regions`); and four tall doors seen from their rooms' diagonals, 60 and 70
        # degrees off their normals, past the side of their openings (`opening_min_coverage`): 32 (the other 4
        # doors: at most 36 % of the face seen; 2 skylights); and one 0.91 m door whose upper part, 60 % of
        # its face and its whole width, a goal sees (`partial_min_share`): 33; with `partial_min_share` 0.45
        # the two 1.02 m doors seen 48.5 and 51 % over a landing's guard rail: 35; and the 0.91 m door ...$i,
        # seen in part from the landing before it, a part of Level 2 of its own (`_base_parts`): 36.
        # IfcOpenHouse 6 of 6.
        assert served >= min(total, 36), (served, total)


def test_the_goals_command_prints_the_plan_and_refuses_an_unknown_item(capsys: pytest.CaptureFixture[str]) -> None:
    flat, camera = str(EXAMPLES / "sample-flat.ifc"), str(EXAMPLES / "camera.json")
    assert main(["bim", "goals", flat, "--camera", camera, "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["storey"] == "Flat" and printed["unreachable"] == []
    assert sum(len(g["items"]) for g in printed["goals"]) == 14
    guids = printed["goals"][0]["items"]
    assert main(["bim", "goals", flat, "--camera", camera, "--items", ",".join(guids), "--start", "2", "4"]) == 0
    first, *lines = capsys.readouterr().out.splitlines()
    assert first.startswith("1 goals on Flat") and len(lines) == 1
    assert " deg, tilt 0.0 deg: " in lines[0] and all(g in lines[0] for g in guids)  # the sample flat's: level
    assert main(["bim", "goals", flat, "--camera", camera, "--items", f"{guids[0]},nope", "--json"]) == 2
    assert "items.1: no component 'nope'" in capsys.readouterr().err


def test_the_simulated_camera_at_each_goal_shows_its_items_whole(model) -> None:
    """`sim.bim_world.project_components` (the simulated site's own projection and ray casts, distortion
    included) finds every item of every goal inside the image and at least 95 % visible (a door or window
    planned past the side of its opening: its `opening_min_coverage`)."""
    name, building = model
    camera = ViewingCamera.from_json((EXAMPLES / "camera.json").read_text())  # with its distortion
    checked = 0
    for storey, _, _, _, plan in region_plans(building, camera, travel="straight"):
        world = bim_world(building, storey)
        for goal in plan.goals:
            T = goal.T_building_camera(camera, world.storey.elevation_m)
            views = {v.guid: v for v in project_components(world, camera.camera, T)}
            for guid in goal.items:
                if goal.coverage[guid] < camera.opening_min_coverage:  # seen in part: as the detector needs it
                    assert views[guid].visible_share >= SimulatedDetector.min_visible_share, guid  # it is boxed
                    checked += 1
                    continue
                u0, v0, u1, v1 = views[guid].box_px  # clipped to the image: touching its edge means cut off
                assert 0 < u0 < u1 < camera.camera.width - 1 and 0 < v0 < v1 < camera.camera.height - 1, guid
                least = camera.opening_min_coverage if goal.coverage[guid] < camera.min_coverage else 0.95
                assert views[guid].visible_share >= least, (guid, views[guid].visible_share)
                checked += 1
    # duplex: 26 with a level camera, and two windows 1.75 m up facing shallow landings with the PTZ tilted up,
    # and two tall doors seen past the side of their openings (80 % of their faces), two more from 70 degrees,
    # four more in part (`partial_min_share`)
    assert checked == {"sample-flat": 14, "duplex": 36, "IfcOpenHouse_IFC4": 6}[name]


def test_the_sample_flat_in_feet_gets_the_goals_it_gets_in_millimetres(tmp_path: Path) -> None:
    plans = []
    for unit in ("MILLIMETRE", "FOOT"):
        write_sample_flat(tmp_path / f"{unit}.ifc", length_unit=unit)
        building = read_ifc(tmp_path / f"{unit}.ifc")
        storey, components = items_to_inspect(building, None, "Flat")
        grid = occupancy_grid(building, storey)
        plan = goal_points(building, components, grid, EXAMPLE_CAMERA, start_xy=(2.0, 4.0), storey=storey)
        plans.append({frozenset(g.items): g.pose for g in plan.goals})
    in_mm, in_feet = plans
    assert in_mm.keys() == in_feet.keys() and sum(len(items) for items in in_mm) == 14
    for items, pose in in_mm.items():
        assert in_feet[items][:2] == pytest.approx(pose[:2], abs=0.01)
        assert angle_error(in_feet[items][2], pose[2]) < math.radians(1)


def test_the_goals_command_prints_a_goals_tilt() -> None:
    goal = Goal((1.25, -2.5, math.pi / 2), ["window"], {"window": 0.96}, {"window": 212.5}, math.radians(-25.5))
    assert goal_line(goal) == "(1.25, -2.50) m facing 90 deg, tilt -25.5 deg (looking up): window (96%, 212 px)"
    down = replace(goal, tilt_rad=math.radians(12.0))
    assert goal_line(down).endswith("tilt 12.0 deg (looking down): window (96%, 212 px)")


def test_the_goal_requests_camera_names_every_optional_field_of_the_viewing_camera() -> None:
    described = GoalRequest.model_fields["camera"].description
    optional = [f.name for f in dataclasses.fields(ViewingCamera) if f.name != "camera"]
    assert "tilt_min_deg" in optional and [name for name in optional if name not in described] == []
