"""The pose worker's result body: poses in the camera, the robot base and (through surveyed markers, fused)
the building frame, against a known truth."""

from __future__ import annotations

import numpy as np

from app.geometry.transforms import T_from_xyzabc, inv
from app.robots.pose_results import pose_result_body
from app.vision.building import SurveyedMarker
from app.vision.pipeline import FramePoses
from app.vision.poses import BundlePose, TagPose

T_BUILDING_BASE = T_from_xyzabc([10.0, 1.0, 0.0], [30.0, 0.0, 0.0])
T_BASE_CAMERA = T_from_xyzabc([0.2, 0.0, 0.5], [-90.0, 0.0, -100.0])
COVARIANCE = np.diag([1e-6] * 3 + [1e-6] * 3)  # (rad^2, m^2): 1 mrad, 1 mm


def _marker_pose(name: str, T_building_marker: np.ndarray, T_error: np.ndarray = np.eye(4)) -> BundlePose:
    T_camera_marker = inv(T_BASE_CAMERA) @ inv(T_BUILDING_BASE) @ T_building_marker @ T_error
    return BundlePose(name, T_camera_marker, 0.3, (0, 1), 8, False, COVARIANCE)


def test_the_robot_is_located_in_the_building_through_a_surveyed_marker() -> None:
    T_building_marker = T_from_xyzabc([12.0, 3.5, 1.2], [90.0, 0.0, -90.0])
    T_camera_tag = T_from_xyzabc([0.1, -0.2, 1.5], [5.0, 10.0, 0.0])
    tag = TagPose(3, 0.1, T_camera_tag, 0.2, False, T_camera_tag, 0.9)
    poses = FramePoses([], [tag], [_marker_pose("site-marker", T_building_marker)], 12.5, (1280, 960))
    body = pose_result_body(poses, T_BASE_CAMERA, [SurveyedMarker("site-marker", T_building_marker)], 1765500000.5)
    [tag_json], [bundle] = body["tags"], body["bundles"]
    np.testing.assert_allclose(tag_json["T_base_tag"], T_BASE_CAMERA @ T_camera_tag, atol=1e-12)
    np.testing.assert_allclose(body["building"]["T_building_base"], T_BUILDING_BASE, atol=1e-9)
    assert body["building"]["disagreement_m"] == 0.0
    np.testing.assert_allclose(bundle["T_base_bundle"], T_BASE_CAMERA @ poses.bundles[0].T_camera_bundle, atol=1e-12)
    assert (body["captured_at_s"], body["elapsed_ms"], bundle["tag_ids"]) == (1765500000.5, 12.5, [0, 1])


def test_two_markers_are_fused_and_their_disagreement_reported() -> None:
    a = T_from_xyzabc([12.0, 3.5, 1.2], [90.0, 0.0, -90.0])
    b = T_from_xyzabc([8.0, 4.0, 1.0], [90.0, 0.0, -90.0])
    shifted = T_from_xyzabc([0.004, 0.0, 0.0], [0.0, 0.0, 0.0])  # marker b seen 4 mm off its survey
    poses = FramePoses([], [], [_marker_pose("a", a), _marker_pose("b", b, shifted)], 10.0, (1280, 960))
    surveyed = [SurveyedMarker("a", a, 0.001), SurveyedMarker("b", b, 0.001)]
    fix = pose_result_body(poses, T_BASE_CAMERA, surveyed, 0.0)["building"]
    assert abs(fix["disagreement_m"] - 0.004) < 1e-6
    position_error = np.linalg.norm(np.asarray(fix["T_building_base"])[:3, 3] - T_BUILDING_BASE[:3, 3])
    assert 0.001 < position_error < 0.003  # pulled towards b, by b's weight
    offsets = [m["offset_m"] for m in fix["markers"]]
    assert all(0.001 < offset < 0.004 for offset in offsets)  # closer to each estimate than they are apart


def test_without_the_cameras_pose_on_the_robot_only_camera_frame_poses() -> None:
    poses = FramePoses([], [], [_marker_pose("m", np.eye(4))], 1.0, (1280, 960))
    body = pose_result_body(poses, None, [SurveyedMarker("m", np.eye(4))], 0.0)
    assert "building" not in body and "T_base_bundle" not in body["bundles"][0]
