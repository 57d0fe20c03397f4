"""The pose worker's result body: poses in the camera, the robot base and (through a surveyed marker) the
building frame, against a known truth."""

from __future__ import annotations

import numpy as np

from app.geometry.transforms import T_from_xyzabc, inv
from app.robots.pose_results import pose_result_body
from app.vision.pipeline import FramePoses
from app.vision.poses import BundlePose, TagPose


def _poses(T_camera_tag: np.ndarray, T_camera_marker: np.ndarray) -> FramePoses:
    tag = TagPose(3, 0.1, T_camera_tag, 0.2, False, T_camera_tag, 0.9)
    bundle = BundlePose("site-marker", T_camera_marker, 0.3, (0, 1), 8, False, np.eye(6))
    return FramePoses([], [tag], [bundle], 12.5, (1280, 960))


def test_the_robot_is_located_in_the_building_through_a_surveyed_marker() -> None:
    T_building_marker = T_from_xyzabc([12.0, 3.5, 1.2], [90.0, 0.0, -90.0])
    T_building_base = T_from_xyzabc([10.0, 1.0, 0.0], [30.0, 0.0, 0.0])
    T_base_camera = T_from_xyzabc([0.2, 0.0, 0.5], [-90.0, 0.0, -100.0])
    T_camera_marker = inv(T_base_camera) @ inv(T_building_base) @ T_building_marker
    T_camera_tag = T_from_xyzabc([0.1, -0.2, 1.5], [5.0, 10.0, 0.0])
    body = pose_result_body(
        _poses(T_camera_tag, T_camera_marker), T_base_camera, {"site-marker": T_building_marker}, 1765500000.5
    )
    [tag], [bundle] = body["tags"], body["bundles"]
    np.testing.assert_allclose(tag["T_base_tag"], T_base_camera @ T_camera_tag, atol=1e-12)
    np.testing.assert_allclose(bundle["T_building_base"], T_building_base, atol=1e-9)
    np.testing.assert_allclose(bundle["T_base_bundle"], T_base_camera @ T_camera_marker, atol=1e-12)
    assert (body["captured_at_s"], body["elapsed_ms"], bundle["tag_ids"]) == (1765500000.5, 12.5, [0, 1])


def test_without_the_cameras_pose_on_the_robot_only_camera_frame_poses() -> None:
    body = pose_result_body(_poses(np.eye(4), np.eye(4)), None, {"site-marker": np.eye(4)}, 0.0)
    assert "T_base_tag" not in body["tags"][0] and "T_building_base" not in body["bundles"][0]
    np.testing.assert_allclose(body["tags"][0]["T_camera_tag"], np.eye(4))
