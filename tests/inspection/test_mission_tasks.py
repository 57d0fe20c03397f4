"""Defects and PPE at a mission's goals: the checklist's other tasks' boxes localised, merged across goals and
carried into the report's sections (second paper, V-B.1 and V-B.4)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.bim.goals import Goal, goal_points
from app.bim.visibility import face_of
from app.detection.detector import Box
from app.inspection.mission import MissionPlanner, finding_reports, merged_findings, visit_goal, worker_reports
from app.robots.scout.drive import Pose2D
from sim.inspection_data import scout_camera
from tests.bim.synthetic import wall_with_door
from tests.inspection.wall_site import WALL_X_M, WallInspectionSite, box_px, on_wall

SWITCH = on_wall("sw", 0.0, 1.1, 0.086, 0.086)
CRACK = on_wall("crack", 0.5, 0.6, 0.3, 0.05)  # a 30 x 5 cm crack on the wall, 0.6 m up
CRACK_CENTRE = face_of(CRACK, samples_per_side=1).centre - np.array([-1.0, 0.0, 0.0]) * 0.01  # on the face


def _seen(pose: Pose2D) -> dict[str, list[Box]]:
    """What the wall-defect and PPE models see from ``pose``: the crack, and a worker left of the switch
    with a helmet and no vest."""
    return {
        "wall_defects": [Box("crack", 0.8, box_px(CRACK, pose))],
        "ppe": [Box("helmet", 0.9, (300.0, 200.0, 360.0, 260.0)), Box("no_wear", 0.85, (280.0, 262.0, 380.0, 420.0))],
    }


def _goal(pose: Pose2D) -> Goal:
    _, top, _, bottom = box_px(SWITCH, pose)
    return Goal(tuple(pose), ["sw"], {"sw": 1.0}, {"sw": bottom - top})


def test_defects_and_ppe_found_at_goals_are_merged_and_reported_when_the_checklist_asks():
    tasks = frozenset({"wall_defects", "ppe"})
    first, second = Pose2D(WALL_X_M - 2.0, 0.0, 0.0), Pose2D(WALL_X_M - 2.3, 0.3, math.radians(-5.0))
    outcomes = []
    for k, pose in enumerate((first, second)):
        site = WallInspectionSite(SWITCH, np.random.default_rng(k), _seen)
        outcomes.append(visit_goal(site, k, _goal(pose), [SWITCH], tasks=tasks))
    assert all(o.verdicts[0].status == "installed" for o in outcomes)
    (sighting,) = outcomes[0].found.sightings["defects"]
    assert np.linalg.norm(sighting.box.centre_building_m - CRACK_CENTRE) < 0.03  # eqs. 6-7 at the wall's range
    assert sighting.time_s == outcomes[0].window.captured_at.timestamp()
    findings = {}
    for outcome in outcomes:
        findings = merged_findings(findings, outcome)
    (crack,) = findings["defects"]  # seen from both goals: one crack
    assert crack.sightings == 2 and crack.class_name == "crack"
    sections = finding_reports(findings)
    assert [d.key for d in sections["defects"]] == ["crack:0"] and sections["materials"] == ()
    (worker,) = worker_reports(outcomes[0], 1)
    assert (worker.person, worker.helmet, worker.vest) == (1, True, False)
    assert worker.position_building_m[0] == pytest.approx(WALL_X_M, abs=0.05)  # at the wall the lidar sees

    site = WallInspectionSite(SWITCH, np.random.default_rng(0), _seen)
    installation_only = visit_goal(site, 0, _goal(first), [SWITCH])
    assert installation_only.found is None and worker_reports(installation_only, 1) == []
    assert finding_reports(merged_findings({}, installation_only)) == {"defects": (), "materials": ()}


def test_an_item_a_shared_goal_frames_too_small_gets_its_own_goal_right_after():
    """A 5 cm switch beside a door: the goal that frames the door from 2.8 m shows the switch 20 px tall, its
    expected box under the BIM filter's coverage (needs_review, and a second drive to decide it); the mission
    plan gives it its own goal instead, right after the door's, framing it at least min_height_px tall. (Goal
    points sized for the detector give it one already: here their preference is off, to plan the shared goal.)"""
    building = wall_with_door()
    building.components[1] = dataclasses.replace(building.components[1], width_m=0.05, height_m=0.05)
    sized = MissionPlanner.of(building, "Ground", scout_camera(1.0))
    start = sized.start_xy(building.components)
    own = goal_points(building, building.components, sized.grid, sized.viewing, start_xy=start, storey="Ground")
    assert sorted(g.items for g in own.goals) == [["door"], ["switch"]]
    assert own.goals[[g.items for g in own.goals].index(["switch"])].height_px["switch"] >= (
        sized.viewing.detector_min_height_px
    )
    planner = dataclasses.replace(sized, viewing=dataclasses.replace(sized.viewing, detector_min_input_px=0.0))
    shared = goal_points(building, building.components, planner.grid, planner.viewing, start_xy=start, storey="Ground")
    assert [g.items for g in shared.goals] == [["door", "switch"]]
    assert shared.goals[0].height_px["switch"] < planner.viewing.min_height_px
    plan = planner.plan(building.components, start)
    assert [g.items for g in plan.goals] == [["door"], ["switch"]]
    assert plan.goals[0].pose == shared.goals[0].pose and plan.goals[0].height_px == {
        "door": shared.goals[0].height_px["door"]
    }
    assert plan.goals[1].height_px["switch"] >= planner.viewing.min_height_px
