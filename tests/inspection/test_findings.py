"""Defects and materials merged across frames and visits; workers' PPE per person."""

from __future__ import annotations

import numpy as np
import pytest

from app.detection.detector import Box
from app.geometry.transforms import inv
from app.inspection.findings import Sighting, merge_findings
from app.inspection.localise import T_base_lidar, depth_from_frontal_range_m, localise
from app.inspection.ppe import locate_worker, workers_ppe
from app.robots.scout.drive import Pose2D
from tests.inspection import wall_site
from tests.inspection.wall_site import CAMERA, LIDAR, PTZ, box_px, frontal_range_m, on_wall

T_LIDAR_CAMERA = inv(T_base_lidar(LIDAR)) @ PTZ.T_base_camera()


def _sightings(thing, class_name, pose, rng, times):
    depth = depth_from_frontal_range_m([frontal_range_m(pose, rng) for _ in range(5)], T_LIDAR_CAMERA)
    T = wall_site.T_building_camera(pose)
    return [
        Sighting(localise(class_name, 0.6 + 0.01 * k, box_px(thing, pose, rng, 1.5), depth, CAMERA, T, k), t)
        for k, t in enumerate(times)
    ]


def test_two_cracks_merge_across_frames_and_a_second_visit_keeps_first_time():
    """Table I's two cracks (0.9 m apart on one wall, 0.8 m up): ten frames each on the first visit, five
    from another pose on the second; two findings, each within 3 cm of the truth."""
    rng = np.random.default_rng(5)
    crack1, crack2 = on_wall("c1", -0.45, 0.7, 0.2, 0.2), on_wall("c2", 0.45, 0.7, 0.2, 0.2)
    first = _sightings(crack1, "crack", Pose2D(2.5, 0.0, 0.0), rng, range(1000, 1010))
    first += _sightings(crack2, "crack", Pose2D(2.5, 0.0, 0.0), rng, range(1000, 1010))
    findings = merge_findings([], first)
    assert len(findings) == 2 and [f.sightings for f in findings] == [10, 10]
    second = _sightings(crack1, "crack", Pose2D(3.0, -0.3, 0.0), rng, range(5000, 5005))
    findings = merge_findings(findings, second)
    assert [f.sightings for f in findings] == [15, 10]
    assert findings[0].first_seen_s == 1000 and findings[0].last_seen_s == 5004
    assert findings[0].confidence == pytest.approx(0.69) and findings[0].frame_seq == 9
    for finding, crack in ((findings[0], crack1), (findings[1], crack2)):
        truth = crack.position + np.array([-crack.depth_m / 2, 0.0, crack.height_m / 2])
        assert np.linalg.norm(np.asarray(finding.position_building_m) - truth) < 0.03
        assert finding.width_m == pytest.approx(0.2, abs=0.01)


def test_different_classes_at_one_place_stay_apart():
    rng = np.random.default_rng(6)
    patch = on_wall("p", 0.0, 0.7, 0.3, 0.3)
    sightings = _sightings(patch, "crack", Pose2D(2.5, 0.0, 0.0), rng, [1, 2])
    sightings += _sightings(patch, "cement_bag", Pose2D(2.5, 0.0, 0.0), rng, [3])
    assert [(f.class_name, f.sightings) for f in merge_findings([], sightings)] == [("crack", 2), ("cement_bag", 1)]


def test_ppe_per_worker_helmet_and_vest_present_or_missing():
    boxes = [
        Box("helmet", 0.9, (100, 100, 160, 160)),  # worker 1: helmet on a vest
        Box("wear", 0.8, (80, 150, 190, 400)),
        Box("no_helmet", 0.7, (500, 90, 560, 150)),  # worker 2: bare head over a body without a vest
        Box("no_wear", 0.6, (470, 145, 590, 420)),
        Box("helmet", 0.85, (900, 300, 950, 350)),  # worker 3: only the head seen
        Box("door", 0.9, (0, 0, 50, 50)),
    ]
    workers = workers_ppe(boxes)
    assert [(w.helmet, w.vest) for w in workers] == [(True, True), (False, False), (True, None)]
    assert workers[0].box_px == (80, 100, 190, 400) and workers[0].confidence == 0.8
    assert [w.fully_equipped for w in workers] == [True, False, False]
    located = locate_worker(workers[0], 3.0, CAMERA, wall_site.T_building_camera(Pose2D(1.0, 0.0, 0.0)))
    assert located.position_building_m[0] == pytest.approx(1.0 + 0.25 + 3.0)  # 3 m ahead of the camera
    assert located.position_building_m[1] > 0  # left of the image centre: to the robot's left
