"""BIM filtering against a simulated wall: the paper's Table II (five switches and a thermostat taken for one)."""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import pytest

from app.bim.building import Component
from app.bim.visibility import VisiblePart, face_of
from app.geometry.transforms import inv
from app.inspection.bim_filter import (
    FilterThresholds,
    at_its_face,
    face_recess_m,
    filter_by_bim,
    rectangle_iou,
    stacks,
    unreachable,
)
from app.inspection.localise import FrontalFan, T_base_lidar, depth_from_frontal_range_m, localise
from app.inspection.verdicts import ITEM_STATUSES, ItemStatus
from app.robots.scout.drive import Pose2D, T_from_pose
from tests.bim.synthetic import box
from tests.inspection import wall_site
from tests.inspection.wall_site import CAMERA, LIDAR, PTZ, box_px, frontal_range_m, on_wall

T_LIDAR_CAMERA = inv(T_base_lidar(LIDAR)) @ PTZ.T_base_camera()
POSE = Pose2D(3.2, 0.0, 0.0)
# Table II's switches (x along the wall, z up; cm in the paper), 8.6 cm square, and a 9 x 12 cm thermostat
SWITCHES = [
    on_wall(f"sw{k}", y, z, 0.086, 0.086)
    for k, (y, z) in enumerate([(0.0, 1.42), (-0.04, 1.30), (0.07, 1.30), (0.18, 1.30), (0.29, 1.30)], 1)
]
THERMOSTAT = on_wall("thermostat", 0.18, 1.47, 0.09, 0.12)


def _observed(item, rng, class_name="switch", confidence=0.9):
    ranges = [frontal_range_m(POSE, rng) for _ in range(15)]  # one per frame of the window
    depth = depth_from_frontal_range_m(ranges, T_LIDAR_CAMERA)
    box = box_px(item, POSE, rng, 1.0)
    return localise(class_name, confidence, box, depth, CAMERA, wall_site.T_building_camera(POSE), frame_seq=7)


def test_status_vocabulary_is_the_reports():
    assert typing.get_args(ItemStatus) == ITEM_STATUSES
    assert ITEM_STATUSES == ("installed", "not_installed", "false_detection", "needs_review", "unreachable")


def test_table_ii_switches_installed_and_the_thermostat_a_false_detection():
    rng = np.random.default_rng(2)
    boxes = [_observed(s, rng) for s in SWITCHES] + [_observed(THERMOSTAT, rng, confidence=0.7)]
    verdicts = filter_by_bim(boxes, SWITCHES, CAMERA, wall_site.T_building_camera(POSE))
    assert [v.status for v in verdicts] == ["installed"] * 5 + ["false_detection"]
    for verdict, switch in zip(verdicts[:5], SWITCHES, strict=True):
        assert verdict.guid == switch.guid
        assert verdict.localisation_error_m < 0.03
        assert verdict.frame_seq == 7
        assert 0 < verdict.coverage < 0.01
    assert verdicts[5].guid == "false:switch:0" and verdicts[5].confidence == 0.7
    # the thermostat overlaps no switch's rectangle: IoU 0, as in Table II
    assert max(rectangle_iou(boxes[5], s) for s in SWITCHES) == 0.0
    assert all(rectangle_iou(b, s) > 0.5 for b, s in zip(boxes, SWITCHES, strict=False))


def test_missing_item_not_installed_a_poor_view_needs_review_and_unreachable():
    rng = np.random.default_rng(3)
    far_left = on_wall("tiny", 2.6, 1.0, 0.086, 0.086)  # mostly outside the image from POSE
    small = on_wall("small", 0.5, 1.0, 0.02, 0.02)  # 0.02 m square at 1.8 m: ~12 px, under the coverage
    door = on_wall("door", -0.8, 0.0, 0.9, 2.0, "IfcDoor")
    boxes = [_observed(SWITCHES[0], rng)]
    verdicts = filter_by_bim(
        boxes, [SWITCHES[0], SWITCHES[1], far_left, small, door], CAMERA, wall_site.T_building_camera(POSE)
    )
    status = {v.guid: v.status for v in verdicts}
    assert status == {
        "sw1": "installed",
        "sw2": "not_installed",
        "tiny": "needs_review",
        "small": "needs_review",
        "door": "needs_review",  # its top is above the image: under 80 % of its face in view
    }
    # the switch seen where a door is expected: the wrong class never confirms an item
    as_door = filter_by_bim(
        [_observed(SWITCHES[1], rng, "door")], [SWITCHES[1]], CAMERA, wall_site.T_building_camera(POSE)
    )
    assert [v.status for v in as_door] == ["not_installed", "false_detection"]
    assert [v.status for v in unreachable([door], "not reachable from start")] == ["unreachable"]


def test_low_confidence_or_occluded_needs_review_and_threshold_is_a_parameter():
    rng = np.random.default_rng(4)
    box = _observed(SWITCHES[0], rng, confidence=0.1)
    (verdict,) = filter_by_bim([box], SWITCHES[:1], CAMERA, wall_site.T_building_camera(POSE))
    assert verdict.status == "needs_review" and "confidence 0.10" in verdict.reason
    occluded = filter_by_bim([], SWITCHES[:1], CAMERA, wall_site.T_building_camera(POSE), visible_share={"sw1": 0.3})
    assert occluded[0].status == "needs_review"
    strict = filter_by_bim(
        [_observed(SWITCHES[0], rng)],
        SWITCHES[:1],
        CAMERA,
        wall_site.T_building_camera(POSE),
        thresholds=FilterThresholds(iou_threshold=0.99),
    )
    assert [v.status for v in strict] == ["needs_review", "false_detection"]


def test_a_box_another_goals_item_explains_is_neither_doubt_nor_a_false_detection():
    # IfcOpenHouse: a missing window's goal sees its installed neighbour cut by the image's edge, boxed, its box
    # overlapping the missing one's rectangle a little (IoU 0.03-0.04)
    rng = np.random.default_rng(5)
    missing = on_wall("missing", 0.0, 1.30, 0.086, 0.086)
    beside = on_wall("beside", 0.07, 1.30, 0.086, 0.086)  # 7 cm along: its box overlaps the missing switch's
    T = wall_site.T_building_camera(POSE)
    boxes = [_observed(beside, rng)]
    assert 0 < rectangle_iou(boxes[0], missing) < 0.5
    alone = filter_by_bim(boxes, [missing], CAMERA, T)
    assert [v.status for v in alone] == ["needs_review", "false_detection"]
    judged = filter_by_bim(boxes, [missing], CAMERA, T, neighbours=[missing, beside])
    assert [(v.guid, v.status) for v in judged] == [("missing", "not_installed")]
    # an item of another class explains nothing: the box stays doubt about the missing switch
    as_window = dataclasses.replace(beside, ifc_class="IfcWindow")
    judged = filter_by_bim(boxes, [missing], CAMERA, T, neighbours=[as_window])
    assert [v.status for v in judged] == ["needs_review", "false_detection"]


def _window_in_wall(recess_m: float, thickness_m: float = 0.36):
    """A 1.2 x 1.0 m window whose pane stands ``recess_m`` behind the face of a wall ``thickness_m`` thick
    (its face at x = WALL_X_M, facing -x), the wall one element around the opening."""
    x = wall_site.WALL_X_M
    wall = box("wall", (x, -3.0, 0.0), (x + thickness_m, 3.0, 2.7))
    pane = Component("win", "IfcWindow", "win", "Level 1", np.array([x + recess_m, 0.4, 0.9]), 1.2, 1.0, 0.06,
                     np.array([-1.0, 0.0, 0.0]), "wall")  # fmt: skip
    return pane, wall


def test_face_recess_from_the_host_wall_and_without_one():
    pane, wall = _window_in_wall(0.18)
    assert face_recess_m(pane, wall) == pytest.approx(0.18)
    assert face_recess_m(pane, None) == pytest.approx(0.03)  # no host: its own depth's middle
    switch = on_wall("sw", 0.0, 1.1, 0.086, 0.086)  # 1 cm deep, on the face
    assert face_recess_m(switch, wall) == pytest.approx(-0.01) == face_recess_m(switch, None)
    facing_away = Component("back", "IfcWindow", "back", "Level 1", pane.position, 1.2, 1.0, 0.06,
                            np.array([1.0, 0.0, 0.0]), "wall")  # fmt: skip
    assert face_recess_m(facing_away, wall) == pytest.approx(0.36 - 0.18)  # the wall's other face


def test_a_recessed_window_seen_obliquely_is_localised_on_its_pane():
    """A pane 18 cm into a 36 cm wall, the Scout 2.5 m away turned 15 degrees and off to one side: the lidar
    measures the wall's face; placed on the pane by the BIM's recess the box is within 1 cm (noise-free),
    where the host-less rule (3 cm behind the face) leaves it over 10 cm off and matching at a lower IoU."""
    pane, wall = _window_in_wall(0.18)
    pose = Pose2D(wall_site.WALL_X_M - 2.5, -0.3, np.radians(15.0))
    T = wall_site.T_building_camera(pose)
    depth = depth_from_frontal_range_m(frontal_range_m(pose), T_LIDAR_CAMERA)
    seen = localise("window", 0.9, box_px(pane, pose), depth, CAMERA, T)
    face = face_of(pane, samples_per_side=1).centre
    on_pane = at_its_face(seen, pane, face_recess_m(pane, wall), CAMERA, T)
    assert np.linalg.norm(on_pane.centre_building_m - face) < 0.01
    assert on_pane.width_m == pytest.approx(1.2, abs=0.005)  # each vertical edge at its own depth
    assert on_pane.height_m == pytest.approx(1.0, abs=0.02)  # the box's top and bottom: the nearer edge's
    flush = at_its_face(seen, pane, face_recess_m(pane, None), CAMERA, T)
    assert np.linalg.norm(flush.centre_building_m - face) > 0.10
    (verdict,) = filter_by_bim([seen], [pane], CAMERA, T, recess_m={"win": face_recess_m(pane, wall)})
    (host_less,) = filter_by_bim([seen], [pane], CAMERA, T)
    assert verdict.status == "installed" and verdict.localisation_error_m < 0.01
    assert host_less.localisation_error_m > 0.10


def _fan_to(plane_x_m: float, pose: Pose2D) -> FrontalFan:
    """The lidar's fan (+-25 degrees, 1 degree apart) at ``pose``, every ray ending on the plane x = ``plane_x_m``."""
    T_building_lidar = T_from_pose(pose) @ T_base_lidar(LIDAR)
    angles = np.radians(np.arange(-25.0, 26.0))
    heading = pose.yaw_rad + angles
    ranges = (plane_x_m - T_building_lidar[0, 3]) / np.cos(heading)
    return FrontalFan.of(angles, [ranges, ranges + 0.004], T_building_lidar)


def test_the_lidar_ray_toward_a_floor_length_window_hits_its_pane_and_under_a_high_one_the_wall():
    """Through a floor-length pane 18 cm into its wall the ray toward it ends on the pane itself (no recess
    to add); toward a window above the lidar it ends on the wall's face below it (the recess added). Either
    way the box is placed on its pane within 1.5 cm, though the frontal fan's D is off by 18 cm for one."""
    pose = Pose2D(wall_site.WALL_X_M - 2.5, 0.2, np.radians(8.0))
    T = wall_site.T_building_camera(pose)
    for bottom_m, ray_ends_x in [(0.0, wall_site.WALL_X_M + 0.18), (0.9, wall_site.WALL_X_M)]:
        pane, wall = _window_in_wall(0.18)
        pane = dataclasses.replace(pane, position=np.array([pane.position[0], 0.4, bottom_m]))
        depth = depth_from_frontal_range_m(frontal_range_m(pose), T_LIDAR_CAMERA)  # the wall's face
        seen = localise("window", 0.9, box_px(pane, pose), depth, CAMERA, T)
        placed = at_its_face(seen, pane, face_recess_m(pane, wall), CAMERA, T, _fan_to(ray_ends_x, pose))
        assert np.linalg.norm(placed.centre_building_m - face_of(pane, samples_per_side=1).centre) < 0.015
    outside = _fan_to(wall_site.WALL_X_M, pose).return_toward(np.array([0.0, 1.0, 0.0]))  # 82 degrees off
    assert outside is None


def test_a_window_behind_a_counter_is_confirmed_in_the_image_and_not_localised():
    """The lidar's rays stop at a counter 1 m before a floor-length window the camera sees over: no range
    reaches the pane, so the box is compared with the pane projected into the image (confirmed, IoU about
    1) and given no position; a box of its class elsewhere in the image still matches nothing."""
    pose = Pose2D(wall_site.WALL_X_M - 2.5, 0.2, 0.0)
    T = wall_site.T_building_camera(pose)
    pane, wall = _window_in_wall(0.18)
    pane = dataclasses.replace(pane, position=np.array([pane.position[0], 0.4, 0.0]))
    counter = _fan_to(wall_site.WALL_X_M - 1.0, pose)
    depth = depth_from_frontal_range_m([1.5 + 0.25 - LIDAR.mount_x_m], T_LIDAR_CAMERA)  # D on the counter
    seen = localise("window", 0.9, box_px(pane, pose), depth, CAMERA, T)
    elsewhere = localise("window", 0.9, (20.0, 20.0, 120.0, 140.0), depth, CAMERA, T)
    recess = {"win": face_recess_m(pane, wall)}
    verdict, false = filter_by_bim([seen, elsewhere], [pane], CAMERA, T, recess_m=recess, fan=counter)
    assert verdict.status == "installed" and verdict.position_building_m is None
    assert verdict.localisation_error_m is None and "stops 1.18 m before it" in verdict.reason
    assert false.status == "false_detection"
    (on_plane,) = filter_by_bim([seen], [pane], CAMERA, T, recess_m=recess, fan=_fan_to(5.18, pose))
    assert on_plane.localisation_error_m < 0.015  # with the pane in the lidar's reach: localised


def test_a_window_over_another_in_its_opening_is_not_placed_from_the_lower_pane_taken_for_the_wall():
    """A stack of three casements in one opening, panes 18 cm into a 36 cm wall: the lidar's ray toward the
    middle one ends on the lower one's pane, which is no wall face. Known as the goal's other item's pane
    (its BIM rectangle and plane), the middle box is placed on its own pane within 1.5 cm, where taking the
    return for the wall's face would put it 18 cm behind it."""
    pose = Pose2D(wall_site.WALL_X_M - 2.5, 0.2, np.radians(8.0))
    T = wall_site.T_building_camera(pose)
    pane, wall = _window_in_wall(0.18)
    lower, middle, upper = (
        dataclasses.replace(pane, guid=guid, position=np.array([pane.position[0], 0.4, bottom_m]), height_m=0.7)
        for guid, bottom_m in [("lower", 0.1), ("middle", 0.8), ("upper", 1.5)]
    )
    recess = face_recess_m(middle, wall)
    depth = depth_from_frontal_range_m(frontal_range_m(pose), T_LIDAR_CAMERA)
    seen = localise("window", 0.9, box_px(middle, pose), depth, CAMERA, T)
    fan = _fan_to(wall_site.WALL_X_M + 0.18, pose)  # every ray through the opening ends on the lower pane
    face = face_of(middle, samples_per_side=1).centre
    placed = at_its_face(seen, middle, recess, CAMERA, T, fan, others=[lower, middle, upper])
    assert np.linalg.norm(placed.centre_building_m - face) < 0.015
    taken_for_wall = at_its_face(seen, middle, recess, CAMERA, T, fan)
    assert np.linalg.norm(taken_for_wall.centre_building_m - face) == pytest.approx(0.18, abs=0.03)
    beside = at_its_face(seen, middle, recess, CAMERA, T, _fan_to(wall_site.WALL_X_M, pose), others=[lower, upper])
    assert np.linalg.norm(beside.centre_building_m - face) < 0.015  # on the wall's face: the recess added
    recesses = {c.guid: recess for c in (lower, middle, upper)}
    verdicts = filter_by_bim([seen], [lower, middle, upper], CAMERA, T, recess_m=recesses, fan=fan)
    assert verdicts[1].status == "installed" and verdicts[1].localisation_error_m < 0.015


def _two_casements():
    """Two 0.9 m casements one above the other in one opening, panes 18 cm into a 36 cm wall, and the camera
    2.5 m before it turned 8 degrees: the pose, ``T_building_camera``, the lower and upper window, the wall."""
    pose = Pose2D(wall_site.WALL_X_M - 2.5, 0.2, np.radians(8.0))
    pane, wall = _window_in_wall(0.18)
    lower, upper = (
        dataclasses.replace(pane, guid=guid, position=np.array([pane.position[0], 0.4, bottom_m]), height_m=0.9)
        for guid, bottom_m in [("lower", 0.1), ("upper", 1.0)]
    )
    return pose, wall_site.T_building_camera(pose), lower, upper, wall


def test_a_window_over_a_casement_of_another_goal_is_placed_from_that_casements_pane():
    """Two casements in one opening, panes 18 cm into a 36 cm wall, the lower one served by another goal: the
    lidar's ray toward the upper one ends on the lower one's pane. Given the storey's components as
    neighbours, the upper window is placed on its own pane within 1.5 cm; judged with its goal's items
    alone, that pane is taken for the wall's face and the window placed about 18 cm behind its own."""
    pose, T, lower, upper, wall = _two_casements()
    depth = depth_from_frontal_range_m(frontal_range_m(pose), T_LIDAR_CAMERA)
    seen = localise("window", 0.9, box_px(upper, pose), depth, CAMERA, T)
    fan = _fan_to(wall_site.WALL_X_M + 0.18, pose)  # the ray through the opening ends on the lower pane
    recess = {"upper": face_recess_m(upper, wall)}
    (verdict,) = filter_by_bim([seen], [upper], CAMERA, T, recess_m=recess, fan=fan, neighbours=[lower, upper])
    assert verdict.status == "installed" and verdict.localisation_error_m < 0.015
    (alone,) = filter_by_bim([seen], [upper], CAMERA, T, recess_m=recess, fan=fan)
    assert alone.localisation_error_m == pytest.approx(0.18, abs=0.03)


def test_a_window_over_an_empty_opening_is_placed_where_the_ray_crossed_that_opening():
    """Two casements in one opening, the lower one not installed: the lidar's rays at its height go through
    the empty opening and return from 2 m behind the wall. Toward the upper window's box (or, without a
    return that way, the frontal ray eq. 6's D came from), the ray crossed the lower one's BIM rectangle: the
    face is where it crossed, and the upper window is placed on its own pane within 1.5 cm, where the return
    taken for the wall's face puts it 2 m off."""
    pose, T, lower, upper, wall = _two_casements()
    recess = face_recess_m(upper, wall)
    beyond = _fan_to(wall_site.WALL_X_M + 2.0, pose)  # the room behind the wall, through the opening
    no_return_toward_box = FrontalFan(
        beyond.angles_rad,
        np.where(np.abs(np.degrees(beyond.angles_rad) + 3.5) < 2.0, np.inf, beyond.ranges_m),
        beyond.T_building_lidar,
    )
    face = face_of(upper, samples_per_side=1).centre
    for fan in (beyond, no_return_toward_box):
        frontal = float(fan.ranges_m[np.argmin(np.abs(fan.angles_rad))])
        depth = depth_from_frontal_range_m([frontal], T_LIDAR_CAMERA)
        seen = localise("window", 0.9, box_px(upper, pose), depth, CAMERA, T)
        placed = at_its_face(seen, upper, recess, CAMERA, T, fan, others=[lower, upper])
        assert np.linalg.norm(placed.centre_building_m - face) < 0.015
        alone = at_its_face(seen, upper, recess, CAMERA, T, fan, others=[upper])
        assert np.linalg.norm(alone.centre_building_m - face) > 1.5


def test_a_window_over_an_empty_opening_that_looks_out_is_placed_where_the_ray_left_through_it():
    """The same two casements, the lower one not installed and the opening looking outdoors: no ray through
    it returns (neither toward the upper window's box nor ahead), and eq. 6's D, the fan's fullest depth, is
    a wall beside the opening flush with the panes (duplex, Level 2, seed 1 driven: 22 cm off). The ray
    toward the box left through the lower one's BIM rectangle: the face is where it crossed, within 1.5 cm,
    where D taken for the host wall's face (its recess added) puts the window 18 cm behind its pane."""
    pose, T, lower, upper, wall = _two_casements()
    recess = face_recess_m(upper, wall)
    outdoors = _fan_to(wall_site.WALL_X_M, pose)
    outdoors = FrontalFan(outdoors.angles_rad, np.full(len(outdoors.angles_rad), np.inf), outdoors.T_building_lidar)
    beside = _fan_to(wall_site.WALL_X_M + 0.18, pose)  # a wall flush with the panes, the fullest depth
    depth = depth_from_frontal_range_m([float(beside.ranges_m[np.argmin(np.abs(beside.angles_rad))])], T_LIDAR_CAMERA)
    seen = localise("window", 0.9, box_px(upper, pose), depth, CAMERA, T)
    face = face_of(upper, samples_per_side=1).centre
    placed = at_its_face(seen, upper, recess, CAMERA, T, outdoors, others=[lower, upper])
    assert np.linalg.norm(placed.centre_building_m - face) < 0.015
    alone = at_its_face(seen, upper, recess, CAMERA, T, outdoors, others=[upper])
    assert np.linalg.norm(alone.centre_building_m - face) == pytest.approx(0.18, abs=0.03)
    (verdict,) = filter_by_bim(
        [seen], [upper], CAMERA, T, recess_m={"upper": recess}, fan=outdoors, neighbours=[lower, upper]
    )
    assert verdict.status == "installed" and verdict.localisation_error_m < 0.015


def _casement_stack():
    """Three 0.82 x 0.66 m casements one above another in one opening, 7 cm apart (duplex's stacks), panes
    18 cm into a 36 cm wall, the camera 3 m before it: the pose, ``T_building_camera``, the three, the wall."""
    pose = Pose2D(wall_site.WALL_X_M - 3.0, 0.3, np.radians(5.0))
    pane, wall = _window_in_wall(0.18)
    casements = [
        dataclasses.replace(
            pane, guid=guid, position=np.array([pane.position[0], 0.4, bottom_m]), width_m=0.82, height_m=0.66
        )
        for guid, bottom_m in [("lower", 0.1), ("middle", 0.83), ("upper", 1.56)]
    ]
    return pose, wall_site.T_building_camera(pose), casements, wall


def _box_around(members, pose, T, wall, fan):
    """A window box around ``members`` as the camera images them (the detector boxing them as one)."""
    uv = np.array([box_px(m, pose) for m in members])
    union = (uv[:, 0].min(), uv[:, 1].min(), uv[:, 2].max(), uv[:, 3].max())
    depth = depth_from_frontal_range_m([float(fan.ranges_m[np.argmin(np.abs(fan.angles_rad))])], T_LIDAR_CAMERA)
    return localise("window", 0.8, union, depth, CAMERA, T)


def test_stacks_are_the_runs_of_adjacent_casements_of_one_opening():
    _, _, (lower, middle, upper), _ = _casement_stack()
    runs = {tuple(m.guid for m in s.members) for s in stacks([lower], [lower, middle, upper])}
    assert runs == {("lower", "middle"), ("lower", "middle", "upper")}
    (whole,) = [s for s in stacks([middle], [lower, middle, upper]) if len(s.members) == 3]
    assert whole.union.width_m == pytest.approx(0.82) and whole.union.height_m == pytest.approx(2.12)
    assert face_of(whole.union, 1).centre == pytest.approx(np.array([wall_site.WALL_X_M + 0.18, 0.4, 1.16]))
    apart = dataclasses.replace(upper, position=upper.position + np.array([0.0, 0.0, 0.2]))  # 27 cm over
    assert {len(s.members) for s in stacks([upper], [lower, middle, upper])} == {2, 3}
    assert stacks([apart], [lower, middle, apart]) == []
    beside = dataclasses.replace(middle, guid="beside", position=middle.position + np.array([0.0, 0.87, 0.0]))
    assert [m.guid for s in stacks([beside], [middle, beside]) for m in s.members] == ["middle", "beside"]


def test_a_box_around_a_stack_of_casements_confirms_the_casements_it_holds_and_places_each():
    """YOLO boxes a stack of casements as one window (duplex, Level 2, seeds 0 and 1: a box around a middle
    0.82 x 0.76 m casement and the one over it, at IoU 0.62 with the middle one, placed it 19-22 cm off).
    The box against the run's rectangle confirms all three,
    each placed by the BIM's offset from the run's centre within 1.5 cm; with the upper one missing, a box
    around the lower two fits that pair best (IoU ~1, the three 0.65): the upper one is not_installed. Boxes
    of each casement alone pair one to one as before, and a box over one casement and a quarter of the next
    confirms that one alone (IoU 0.74 with it, 0.64 with the pair: the run must fit better than any member)."""
    pose, T, (lower, middle, upper), wall = _casement_stack()
    fan = _fan_to(wall_site.WALL_X_M + 0.18, pose)  # the rays through the opening end on the lower pane
    recess = {c.guid: face_recess_m(c, wall) for c in (lower, middle, upper)}
    items = [lower, middle, upper]

    def judged(boxes):
        return filter_by_bim(boxes, items, CAMERA, T, recess_m=recess, fan=fan, neighbours=items)

    whole = judged([_box_around(items, pose, T, wall, fan)])
    assert [v.status for v in whole] == ["installed"] * 3
    assert max(v.localisation_error_m for v in whole) < 0.015
    assert "run of 3 windows" in whole[0].reason
    alone = [filter_by_bim([_box_around(items, pose, T, wall, fan)], [c], CAMERA, T, recess_m=recess, fan=fan)[0]
             for c in items]  # fmt: skip
    assert [v.status for v in alone] == ["needs_review"] * 3  # a box at IoU 0.33 with each: no stack alone
    pair = judged([_box_around([lower, middle], pose, T, wall, fan)])
    assert [v.status for v in pair] == ["installed", "installed", "not_installed"]
    assert "run of 2 windows" in pair[0].reason
    each = judged([_box_around([c], pose, T, wall, fan) for c in items])
    assert [v.status for v in each] == ["installed"] * 3
    assert all("BIM rectangle" in v.reason for v in each) and max(v.localisation_error_m for v in each) < 0.015
    uv_lower, uv_middle = box_px(lower, pose), box_px(middle, pose)
    straddling = (uv_middle[0], uv_middle[3] - (uv_middle[3] - uv_middle[1]) / 4, uv_lower[2], uv_lower[3])
    depth = depth_from_frontal_range_m([float(fan.ranges_m[np.argmin(np.abs(fan.angles_rad))])], T_LIDAR_CAMERA)
    odd = judged([localise("window", 0.8, straddling, depth, CAMERA, T)])
    assert [v.status for v in odd[:3]] == ["installed", "not_installed", "not_installed"]


def _door_in_wall() -> tuple[Component, object]:
    """A 0.91 x 2.11 m door in a 0.17 m wall (its face at x = WALL_X_M, facing -x), its leaf midway through."""
    x = wall_site.WALL_X_M
    wall = box("wall", (x, -3.0, 0.0), (x + 0.17, 3.0, 2.7))
    door = Component("door", "IfcDoor", "door", "Level 1", np.array([x + 0.085, 0.4, 0.0]), 0.91, 2.11, 0.17,
                     np.array([-1.0, 0.0, 0.0]), "wall")  # fmt: skip
    return door, wall


@pytest.mark.parametrize(
    ("off_normal_deg", "turn_deg"), [(45.0, 0.0), (65.0, 0.0), (70.0, 0.0), (72.0, 0.0), (70.0, 8.0)]
)
def test_a_door_seen_obliquely_is_judged_by_the_line_of_sight_to_its_box_not_the_cameras_heading(
    off_normal_deg, turn_deg
):
    """A door framed from its room's diagonal (goal points go up to 70 degrees off its normal, past the side
    of its opening): the camera 3.2 m from the leaf, looking at it (or turned ``turn_deg`` farther from the
    normal, the door off the image's centre). Eq. 6 gives the box the camera's heading as its normal; the
    filter takes the line of sight to the box, within 75 degrees, and places the box on the leaf, each
    vertical edge at its own depth: installed within 1 cm (at 60 degrees on the heading, as before, every view
    past 60 left the door not_installed; the heading of the turned view is 78 degrees off)."""
    door, wall = _door_in_wall()
    leaf = face_of(door, samples_per_side=1).centre
    bearing = np.radians(180.0 - off_normal_deg)  # from the leaf toward the camera, off the normal (-x)
    camera_xy = leaf[:2] + 3.2 * np.array([np.cos(bearing), np.sin(bearing)])
    yaw = float(np.arctan2(*(leaf[:2] - camera_xy)[::-1])) - np.radians(turn_deg)
    pose = Pose2D(*(camera_xy - PTZ.head_xyz_m[0] * np.array([np.cos(yaw), np.sin(yaw)])), yaw)
    T = wall_site.T_building_camera(pose)
    fan = _fan_to(wall_site.WALL_X_M + 0.085, pose)  # the rays toward the door end on its leaf
    depth = depth_from_frontal_range_m([float(fan.ranges_m[np.argmin(np.abs(fan.angles_rad))])], T_LIDAR_CAMERA)
    seen = localise("door", 0.9, box_px(door, pose), depth, CAMERA, T)
    heading_off = np.degrees(np.arccos(np.clip(seen.normal_building @ np.array([-1.0, 0.0, 0.0]), -1, 1)))
    assert heading_off == pytest.approx(off_normal_deg + turn_deg, abs=0.5)
    recess = {"door": face_recess_m(door, wall)}
    (verdict,) = filter_by_bim([seen], [door], CAMERA, T, recess_m=recess, fan=fan)
    assert verdict.status == "installed" and verdict.localisation_error_m < 0.01
    (strict,) = filter_by_bim(
        [seen], [door], CAMERA, T, recess_m=recess, fan=fan, thresholds=FilterThresholds(max_normal_angle_deg=60.0)
    )[:1]
    assert strict.status == ("installed" if off_normal_deg <= 60.0 else "not_installed")


# A 0.9 x 2 m door seen over a guard rail from 3.25 m: only its upper 1.1 m, full width (55 %), is in view, and
# the detector boxes that part.
PARTIAL_POSE = Pose2D(1.5, 0.0, 0.0)
PARTIAL_DOOR = on_wall("door", 0.0, 0.0, 0.9, 2.0, "IfcDoor")
DOOR_IN_VIEW = VisiblePart((-0.45, 0.45), (-0.1, 1.0), 0.55)


def _door_part_box(rng):
    ranges = [frontal_range_m(PARTIAL_POSE, rng) for _ in range(15)]
    depth = depth_from_frontal_range_m(ranges, T_LIDAR_CAMERA)
    part = on_wall("door-part", 0.0, 0.9, 0.9, 1.1, "IfcDoor")
    box = box_px(part, PARTIAL_POSE, rng, 1.0)
    return localise("door", 0.9, box, depth, CAMERA, wall_site.T_building_camera(PARTIAL_POSE), frame_seq=3)


def test_a_box_of_the_part_in_view_confirms_a_door_seen_in_part():
    boxes = [_door_part_box(np.random.default_rng(5))]
    T = wall_site.T_building_camera(PARTIAL_POSE)
    assert rectangle_iou(boxes[0], PARTIAL_DOOR) == pytest.approx(0.55, abs=0.02)
    assert rectangle_iou(boxes[0], PARTIAL_DOOR, DOOR_IN_VIEW) > 0.9
    (judged,) = filter_by_bim(boxes, [PARTIAL_DOOR], CAMERA, T, visible_part={"door": DOOR_IN_VIEW})
    assert judged.status == "installed" and "part of the BIM rectangle in view (0.90 x 1.10 m, 55%)" in judged.reason
    # its position is the box's shifted by the part's offset from the door's centre: the door's centre
    assert judged.localisation_error_m < 0.03
    (whole,) = filter_by_bim(boxes, [PARTIAL_DOOR], CAMERA, T, visible_share={"door": 0.55})
    assert whole.status == "installed" and whole.localisation_error_m > 0.4  # against the whole: the part's centre


def test_nothing_at_the_part_in_view_is_not_installed_a_smaller_part_needs_review():
    T = wall_site.T_building_camera(PARTIAL_POSE)
    (judged,) = filter_by_bim([], [PARTIAL_DOOR], CAMERA, T, visible_part={"door": DOOR_IN_VIEW})
    assert judged.status == "not_installed"
    (judged,) = filter_by_bim([], [PARTIAL_DOOR], CAMERA, T, visible_share={"door": 0.55})
    assert judged.status == "needs_review"  # 55 % of the whole face, under min_visible_share
    # over a landing's guard rail (duplex: 48.5-51 % of a 1.02 m door): judged from that part, down to 40 %
    assert FilterThresholds().min_partial_share == 0.4
    over_a_rail = VisiblePart((-0.45, 0.45), (0.1, 1.0), 0.45)
    (judged,) = filter_by_bim([], [PARTIAL_DOOR], CAMERA, T, visible_part={"door": over_a_rail})
    assert judged.status == "not_installed"
    sliver = VisiblePart((-0.45, 0.45), (0.3, 1.0), 0.35)
    (judged,) = filter_by_bim([], [PARTIAL_DOOR], CAMERA, T, visible_part={"door": sliver})
    assert judged.status == "needs_review" and "35% of its face in view" in judged.reason
