"""``insitu sim inspect``: a whole inspection mission headless on the simulated sample flat."""

from __future__ import annotations

import json
import math
from typing import ClassVar

import numpy as np
import pytest
import yaml

from app.bim.building import Component
from app.bim.goals import LIES_FLAT, Goal
from app.cli import main
from app.core.problems import InputError
from app.detection.detector import Box
from app.detection.registry import REGISTRY_PATH, parse_registry
from app.inspection.bim_filter import expected_view
from app.inspection.findings import Finding
from app.inspection.mission import visit_goal
from app.robots.scout.drive import Pose2D
from sim.bim_world import ComponentView, SiteTruth, bim_world, site_truth
from sim.inspection_data import SAMPLE_FLAT, scout_camera
from sim.inspection_mission import (
    DETECTOR_CLASSES,
    SimulatedDetector,
    SimulatedInspectionSite,
    YoloDetector,
    frontal_range_m,
    inspect_mission,
    judge_cracks,
)
from tests.bim.synthetic import box, wall_with_door
from tests.bim.test_goals import closed_room, switch


def test_yolo_without_trained_weights_is_refused_with_the_registrys_error(tmp_path):
    source = yaml.safe_load(REGISTRY_PATH.read_text())
    source["models"][source["tasks"]["installation"]["model"]].update(checkpoint=None, card=None)
    untrained = parse_registry(source, REGISTRY_PATH.parent, tmp_path / "registry.yaml")
    with pytest.raises(InputError, match="no trained weights") as refused:
        YoloDetector.of_task("installation", untrained)
    assert "installation" in str(refused.value.problems)


def test_the_installation_model_is_augmented_and_the_wall_defects_model_is_not():
    assert YoloDetector.of_task("installation").augment  # it boxes doors and windows (app.detection.tta)
    assert not YoloDetector.of_task("wall_defects").augment  # cracks only: a single pass


class _Recording:
    """A stand-in model: one box in the middle of whatever it is given, and what that was."""

    def __init__(self, class_name: str) -> None:
        self.class_name, self.images = class_name, []

    def detect(self, image: np.ndarray) -> list[Box]:
        self.images.append(image)
        h, w = image.shape[:2]
        return [Box(self.class_name, 0.8, (w / 4, h / 4, w / 2, h / 2))]

    def detect_batch(self, images: list[np.ndarray]) -> list[list[Box]]:
        return [self.detect(image) for image in images]


def test_a_window_runs_each_yolo_model_on_the_same_rendered_frames_at_half_resolution():
    world = bim_world(wall_with_door(), "Ground", SiteTruth({"door": True, "switch": True}))
    doors, cracks = _Recording("door"), _Recording("wall_crack")
    camera = scout_camera(1.0)
    site = SimulatedInspectionSite(
        world, Pose2D(2.45, 1.5, math.pi / 2), camera, YoloDetector(doors, "yolo:doors"),  # type: ignore[arg-type]
        navigation="placed", task_detectors={"wall_defects": YoloDetector(cracks, "yolo:cracks")},  # type: ignore[arg-type]
    )  # fmt: skip
    window = site.take_window(2)
    assert [i.shape for i in doors.images] == [(480, 640, 3)] * 2  # the 1280 x 960 camera at half
    assert all(a is b for a, b in zip(doors.images, cracks.images, strict=True))  # one render for both models
    assert not np.array_equal(doors.images[0], doors.images[1])  # each frame its own sensor noise
    assert doors.images[0].std() > 10  # the wall and the door, not a blank frame
    # Boxes come back in the camera's pixels; the other task's are the window's task frames.
    assert [f.boxes[0].box_px for f in window.frames] == [pytest.approx((320.0, 240.0, 640.0, 480.0))] * 2
    assert [len(f.boxes) for f in window.task_frames["wall_defects"]] == [1, 1]
    assert window.task_frames["wall_defects"][0].boxes[0].class_name == "wall_crack"


def test_augmented_the_pipelines_door_is_fused_with_its_twins_and_plain_yolo_keeps_the_single_pass():
    world = bim_world(wall_with_door(), "Ground", SiteTruth({"door": True, "switch": True}))
    doors = _Recording("door")  # its box at (w/4, h/4, w/2, h/2) of whatever it is given
    site = SimulatedInspectionSite(
        world, Pose2D(2.45, 1.5, math.pi / 2), scout_camera(1.0), YoloDetector(doors, "yolo:doors", augment=True),  # type: ignore[arg-type]
        navigation="placed",
    )  # fmt: skip
    window = site.take_window(2)
    assert len(doors.images) == 8  # each frame, mirrored, shrunk, shrunk and mirrored
    assert doors.images[1] == pytest.approx(doors.images[0][:, ::-1])
    (_, _, plain) = site.looks[-1]
    assert [f.boxes[0].box_px for f in plain] == [pytest.approx((320.0, 240.0, 640.0, 480.0))] * 2
    # The mirrored frame's box maps back right of the frame's (no twin); the shrunk frame's, 0.8 times the
    # frame in its middle, maps back to (240, 180, 640, 480): the twin, averaged in at equal confidence.
    assert [f.boxes[0].box_px for f in window.frames] == [pytest.approx((280.0, 210.0, 640.0, 480.0))] * 2


class _RecordingRoi(_Recording):
    """A stand-in ROI model: one switch in the middle of each crop it is given."""

    names: ClassVar[dict[int, str]] = {0: "switch", 1: "outlet", 2: "board"}
    image_size_px = 224

    def detect(self, image: np.ndarray) -> list[Box]:
        self.images.append(image)
        return [Box(self.class_name, 0.9, (100.0, 100.0, 124.0, 124.0))]


def test_the_roi_model_looks_again_where_the_bim_expects_a_small_switch_and_its_box_comes_back_there():
    building = wall_with_door()
    world = bim_world(building, "Ground", SiteTruth({"door": True, "switch": True}))
    frames, roi = _Recording("door"), _RecordingRoi("switch")
    frames.image_size_px, frames.names = 416, dict(enumerate(DETECTOR_CLASSES))  # type: ignore[attr-defined]
    camera = scout_camera(1.0)
    site = SimulatedInspectionSite(
        world, Pose2D(3.1, 1.5, math.pi / 2), camera, YoloDetector(frames, "yolo:doors", roi),  # type: ignore[arg-type]
        navigation="placed",
    )  # fmt: skip
    door, switch_item = building.components
    expected = expected_view(switch_item, camera, site.take_window(1).T_building_camera).box_px
    assert expected is not None and expected[3] - expected[1] < 197  # under 64 px of the model's 416
    assert roi.images == []  # nothing to look at again without the goal's items
    window = site.take_window(2, look_at=[door, switch_item])
    assert [c.shape for c in roi.images] == [(224, 224, 3)] * 2  # the switch's region in each frame, not the door's
    for frame in window.frames:
        (found,) = [b for b in frame.boxes if b.class_name == "switch"]
        centre = ((found.box_px[0] + found.box_px[2]) / 2, (found.box_px[1] + found.box_px[3]) / 2)
        assert centre == pytest.approx(((expected[0] + expected[2]) / 2, (expected[1] + expected[3]) / 2), abs=2.0)
        assert [b.class_name for b in frame.boxes] == ["door", "switch"]  # the frame model's door is kept


def test_the_frontal_range_is_the_wall_beside_an_open_doorway():
    angles = np.arange(360) * (2 * math.pi / 360)
    ranges = 2.0 / np.maximum(np.cos(angles), 1e-9)  # a wall 2 m ahead
    ranges[np.abs(np.angle(np.exp(1j * angles))) > math.pi / 2] = np.inf
    doorway = np.abs(np.angle(np.exp(1j * angles))) <= math.radians(10)
    ranges[doorway] = 6.0 / np.cos(angles[doorway])  # through the doorway: the next room's wall
    assert ranges[0] == pytest.approx(6.0)
    assert frontal_range_m(ranges, angles) == pytest.approx(2.0, abs=1e-6)


def test_the_simulated_detector_takes_a_look_alike_for_a_switch_and_never_sees_a_missing_item():
    views = [
        ComponentView("door", "IfcDoor", "door", True, (100.0, 100.0, 300.0, 700.0), 1.0),
        ComponentView("gone", "IfcWindow", "window", False, (400.0, 100.0, 700.0, 400.0), 1.0),
        ComponentView("distractor-0", None, "thermostat", True, (800.0, 300.0, 830.0, 340.0), 1.0),
        ComponentView("crack-0", None, "wall_crack", True, (900.0, 300.0, 1000.0, 500.0), 1.0),
    ]
    detector = SimulatedDetector(false_box_rate=0.0)
    rng = np.random.default_rng(0)
    frames = [detector.detect(views, scout_camera(1.0), rng) for _ in range(200)]
    classes = [b.class_name for boxes in frames for b in boxes]
    assert "window" not in classes
    assert 0.85 < classes.count("door") / 200 < 0.95  # 10 % dropout
    assert 0.85 < classes.count("switch") / 200 < 0.95  # the thermostat, 90 % of frames; the crack never
    assert detector.kind == "simulated"


@pytest.mark.slow
def test_a_mission_on_the_sample_flat_with_the_simulated_detector(capsys):
    argv = ["sim", "inspect", "--ifc", str(SAMPLE_FLAT), "--navigation", "placed", "--seed", "0", "--json"]
    main(argv)
    result = json.loads(capsys.readouterr().out)
    assert result["detector"] == "simulated"
    assert set(result) >= {"items", "status_accuracy", "false_detections_after_filter", "misdetections",
                           "mean_localisation_error_m", "yolo_only", "pipeline"}  # fmt: skip
    table_iii = {"false_detections", "misdetections", "mean_confidence", "coverage"}
    assert set(result["yolo_only"]) == table_iii and set(result["pipeline"]) == table_iii
    items = result["items"]
    assert {k for i in items for k in i} == {"guid", "truth", "status", "localisation_error_m"}
    assert len(items) == 14 and sum(i["truth"] == "not_installed" for i in items) == 4  # 30 % of 14
    assert [i["status"] for i in items] == [i["truth"] for i in items] and result["status_accuracy"] == 1.0
    assert result["uninspectable"] == [] and result["status_accuracy_inspectable"] == 1.0
    assert result["false_detections_after_filter"] == 0 and result["misdetections"] == 0
    assert result["pipeline"]["false_detections"] == 0  # thermostats taken for switches are all rejected
    assert result["yolo_only"]["misdetections"] >= result["pipeline"]["misdetections"]
    assert result["mean_localisation_error_m"] <= 0.03  # the target


def test_crack_findings_are_judged_on_the_crack_s_wall_and_rectangle():
    truth = site_truth(wall_with_door(), "Ground", missing_share=0.0, distractors=0, obstacles=0, cracks=2, seed=3)
    first, second = truth.cracks
    centre = first.face.mean(axis=0)

    def finding(at, class_name="wall_crack"):
        return Finding(class_name, tuple(at), 0.1, 0.1, 0.7, 1, 0.0, 0.0, 3)

    near = finding(centre + np.array([0.0, 0.0, 0.01]))  # 1 cm above its centre: found
    off_wall = finding(centre + first.normal * 0.3)  # 30 cm out of the wall: not the crack
    far = finding(centre + np.array([0.0, 0.0, 1.5 + first.size_m[1]]))  # on the wall, well above it
    other = finding(centre, "tile_crack")  # another defect: not counted
    judged = judge_cracks([off_wall, near, far, other], [first, second])
    assert judged.errors_m == {first.name: pytest.approx(0.01)}
    assert judged.missed == [second.name] and judged.false_findings == 2


def test_a_storey_of_two_disconnected_regions_is_inspected_in_two_legs():
    # A closed room (no door) with a switch inside, another switch on its outer wall: two regions of one storey.
    building = closed_room(door=False)
    building.components.append(switch("out", 4.0 - 0.01, 5.5, normal=(-1.0, 0.0)))
    building.elements.append(box("out", (3.98, 5.46, 1.1), (4.0, 5.54, 1.18), "IfcSwitchingDevice"))
    result = inspect_mission(building, missing_share=0.0, distractors=0, cracks=0, navigation="placed", seed=0)
    assert result["storeys"] == ["Ground"]
    inside, outside = result["legs"]  # the Scout is set down in each: no route joins them
    assert (inside["region"], inside["items"], outside["region"], outside["items"]) == (0, 1, 1, 1)
    assert 4.2 < inside["start_xy"][0] < 6.8 and outside["start_xy"][0] < 4.0
    assert [(i["guid"], i["status"]) for i in result["items"]] == [("switch", "installed"), ("out", "installed")]


def with_skylight():
    building = closed_room(door=True)
    building.components.append(Component("skylight", "IfcWindow", "skylight", "Ground", np.array([5.5, 5.5, 2.6]),
                                         1.0, 0.1, 1.0, np.array([1.0, 0.0, 0.0])))  # fmt: skip
    return building


def test_a_skylight_named_in_the_checklist_is_unreachable_with_its_reason_and_apart_from_the_inspectable():
    result = inspect_mission(with_skylight(), ["switch", "skylight"], missing_share=0.0, distractors=0, cracks=0,
                             navigation="placed", seed=0)  # fmt: skip
    assert [(i["guid"], i["status"], i.get("reason")) for i in result["items"]] == [
        ("switch", "installed", None),
        ("skylight", "unreachable", LIES_FLAT),
    ]
    assert result["uninspectable"] == ["skylight"]
    assert (result["status_accuracy"], result["status_accuracy_inspectable"]) == (0.5, 1.0)


def test_without_a_checklist_a_skylight_is_left_out_of_the_scouts_and_listed_apart():
    result = inspect_mission(with_skylight(), missing_share=0.0, distractors=0, cracks=0, navigation="placed", seed=0)
    assert [(i["guid"], i["status"]) for i in result["items"]] == [("switch", "installed")]
    assert result["uninspectable"] == ["skylight"]
    assert (result["status_accuracy"], result["status_accuracy_inspectable"], result["misdetections"]) == (1.0, 1.0, 0)


def test_a_storey_of_skylights_alone_is_refused():
    building = with_skylight()
    building.components = [c for c in building.components if c.guid == "skylight"]
    with pytest.raises(InputError) as refused:
        inspect_mission(building, missing_share=0.0, distractors=0, cracks=0, navigation="placed", seed=0)
    assert refused.value.problems[0].loc == ("items",)


def test_a_high_board_is_inspected_from_a_tilted_goal_on_the_simulated_site_within_3_cm():
    """A distribution board 1.8-2.2 m up, the goal 1.9 m before it with the PTZ tilted up at it: the site
    tilts the Scout's camera (kept when the fine manoeuvre sets the Scout down again), renders and ranges
    from there, and the mission places the board within 3 cm, its window's camera at the goal's tilt."""
    building = wall_with_door()
    board = Component("board", "IfcElectricDistributionBoard", "board", "Ground", np.array([4.4, 2.99, 1.8]), 0.4,
                      0.4, 0.02, np.array([0.0, -1.0, 0.0]), "wall-right")  # fmt: skip
    building.components.append(board)
    world = bim_world(building, "Ground", SiteTruth({"door": True, "switch": True, "board": True}))
    camera = scout_camera(1.0)
    tilt = -math.atan2(2.0 - 1.0, 1.88)  # the board's centre 1 m above the camera, 1.88 m ahead
    pose = (4.4, 2.98 - 1.88 - 0.25, math.pi / 2)
    site = SimulatedInspectionSite(world, Pose2D(4.4, 0.5, math.pi / 2), camera, SimulatedDetector(), seed=3,
                                   navigation="placed")  # fmt: skip
    level_px = camera.fy * 0.4 / 1.88
    outcome = visit_goal(site, 0, Goal(pose, ["board"], {"board": 1.0}, {"board": level_px}, tilt), [board])
    (verdict,) = outcome.verdicts
    assert verdict.status == "installed" and verdict.localisation_error_m < 0.03
    assert site.scout.tilt_rad == tilt
    axis = outcome.window.T_building_camera[:3, 2]
    assert math.atan2(axis[2], math.hypot(axis[0], axis[1])) == pytest.approx(-tilt, abs=1e-9)  # looking up
    lidar = outcome.window.T_building_camera @ np.linalg.inv(outcome.window.T_lidar_camera)
    assert lidar[2, 2] == pytest.approx(1.0)  # the lidar stays level
