"""Tag and bundle poses on rendered frames with known truth, and the per-frame pipeline."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc, inv, rotation_angle_rad
from app.vision.bundles import building_marker, calibration_rig
from app.vision.camera import Camera
from app.vision.pipeline import FramePoseEstimator
from app.vision.poses import estimate_bundle_pose, estimate_tag_poses
from app.vision.tags import TagDetector
from sim.fiducials import bundle_quads, plain_quad, tag_quad
from sim.render import Imaging, Renderer, Scene

IMAGING = Imaging(noise_sigma=1.5, defocus_sigma_px=0.6)


def _errors(T: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Translation error relative to range, and rotation error in degrees."""
    relative = np.linalg.norm(T[:3, 3] - truth[:3, 3]) / np.linalg.norm(truth[:3, 3])
    return float(relative), float(np.degrees(rotation_angle_rad(T[:3, :3], truth[:3, :3])))


@pytest.mark.parametrize(
    ("xyz", "abc"),
    [((0.05, -0.03, 0.7), (0, 30, 0)), ((-0.2, 0.1, 1.0), (10, 25, 15)), ((0.25, 0.2, 0.9), (30, -35, 10))],
)
def test_single_tag_pose_within_tolerance(camera: Camera, renderer: Renderer, xyz: tuple, abc: tuple) -> None:
    T_camera_tag = T_from_xyzabc(xyz, abc)
    image = renderer.render(Scene([tag_quad(3, 0.1, T_camera_tag)], 120), np.eye(4), IMAGING)
    (pose,) = estimate_tag_poses(TagDetector().detect(image), camera, 0.1)
    relative, degrees = _errors(pose.T_camera_tag, T_camera_tag)
    assert relative < 0.005 and degrees < 1.0
    assert pose.reprojection_rms_px < 0.3
    assert not pose.ambiguous and pose.alternative_rms_px > 1.0


def test_small_head_on_tag_is_flagged_ambiguous(camera: Camera, renderer: Renderer) -> None:
    T_camera_tag = T_from_xyzabc((0.0, 0.0, 3.0), (0, 5, 0))
    image = renderer.render(Scene([tag_quad(3, 0.1, T_camera_tag)], 120), np.eye(4), IMAGING)
    (pose,) = estimate_tag_poses(TagDetector().detect(image), camera, 0.1)
    assert pose.ambiguous
    # Either solution is a valid explanation; the translation is still right to 2% of range.
    assert _errors(pose.T_camera_tag, T_camera_tag)[0] < 0.02


@pytest.fixture(scope="module")
def marker_view(renderer: Renderer) -> tuple[np.ndarray, np.ndarray]:
    """The building marker at 2.5 m, tilted; returns (T_camera_marker, T_world_camera)."""
    T_camera_marker = T_from_xyzabc((0.15, 0.1, 2.5), (5, 25, -10))
    return T_camera_marker, inv(T_camera_marker)


def test_building_marker_bundle_pose_beats_its_tags(camera: Camera, renderer: Renderer, marker_view) -> None:
    T_camera_marker, T_world_camera = marker_view
    marker = building_marker()
    image = renderer.render(Scene(bundle_quads(marker, np.eye(4)), 90), inv(T_world_camera), IMAGING)
    detections = TagDetector().detect(image)
    pose = estimate_bundle_pose(detections, camera, marker)
    assert pose is not None and pose.tag_ids == (0, 1, 2, 3) and pose.corner_count == 16
    relative, degrees = _errors(pose.T_camera_bundle, T_camera_marker)
    assert relative < 0.001 and degrees < 0.2 and not pose.ambiguous
    # The covariance is of the right size: the depth error is within 4 of its sigmas (or 1 mm).
    depth_sigma = np.sqrt(pose.covariance[5, 5])
    assert abs(pose.T_camera_bundle[2, 3] - T_camera_marker[2, 3]) < max(4 * depth_sigma, 1e-3)
    tag_errors = [
        _errors(p.T_camera_tag @ inv(marker.by_id[p.id].T_bundle_tag), T_camera_marker)[1]
        for p in estimate_tag_poses(detections, camera, 0.276)
    ]
    assert degrees < np.median(tag_errors)


def test_bundle_found_with_tags_hidden(camera: Camera, renderer: Renderer, marker_view) -> None:
    T_camera_marker, T_world_camera = marker_view
    marker = building_marker()
    # A board in front of the marker hides its two left tags (ids 0 and 2).
    T_world_board = T_world_camera @ T_from_xyzabc((0, 0, 1.5), (0, 0, 0))
    hide = plain_quad(
        (T_world_board @ np.array([[-1, -1, 0, 1], [0.08, -1, 0, 1], [0.08, 1, 0, 1], [-1, 1, 0, 1]]).T).T[:, :3],
        40,
    )
    image = renderer.render(Scene([*bundle_quads(marker, np.eye(4)), hide], 90), inv(T_world_camera), IMAGING)
    pose = estimate_bundle_pose(TagDetector().detect(image), camera, marker)
    assert pose is not None and pose.tag_ids == (1, 3)
    relative, degrees = _errors(pose.T_camera_bundle, T_camera_marker)
    assert relative < 0.002 and degrees < 0.5


def test_bundle_not_seen_is_none(camera: Camera, renderer: Renderer) -> None:
    image = renderer.render(Scene([tag_quad(50, 0.1, T_from_xyzabc((0, 0, 1), (0, 0, 0)))], 90), np.eye(4))
    assert estimate_bundle_pose(TagDetector().detect(image), camera, building_marker()) is None


def test_pipeline_on_png_bytes_gives_rig_and_tag_poses(camera: Camera, renderer: Renderer) -> None:
    rig = calibration_rig()
    T_camera_rig = T_from_xyzabc((-0.03, 0.02, 0.95), (3, 12, -4))
    scene = Scene([*bundle_quads(rig, np.eye(4)), tag_quad(7, 0.05, T_from_xyzabc((0.35, -0.3, 0.0), (0, 0, 0)))])
    image = renderer.render(scene, T_camera_rig, IMAGING)
    estimator = FramePoseEstimator(camera, 0.05, [rig, building_marker()])
    frame = estimator.process(cv2.imencode(".png", image)[1].tobytes())
    assert [b.name for b in frame.bundles] == ["calibration-rig"]
    (rig_pose,) = frame.bundles
    assert len(rig_pose.tag_ids) == 18
    relative, degrees = _errors(rig_pose.T_camera_bundle, T_camera_rig)
    assert relative < 0.001 and degrees < 0.2
    tag7 = next(t for t in frame.tags if t.id == 7)
    assert (
        tag7.size_m == 0.05
        and _errors(tag7.T_camera_tag, T_camera_rig @ T_from_xyzabc((0.35, -0.3, 0), (0, 0, 0)))[0] < 0.01
    )
    assert {t["id"] for t in frame.to_json()["tags"]} == {7, *range(200, 218)}


def test_pipeline_rejects_wrong_size_and_garbage(camera: Camera) -> None:
    estimator = FramePoseEstimator(camera, 0.1)
    with pytest.raises(InputError):
        estimator.process(np.zeros((480, 640), np.uint8))
    with pytest.raises(InputError):
        estimator.process(b"not an image")


def test_undistorting_the_image_removes_the_bent_edge_bias(camera: Camera, renderer: Renderer) -> None:
    marker = building_marker()
    T_camera_marker = T_from_xyzabc((0.35, 0.25, 1.6), (5, 25, -10))  # large tags towards the image corner
    image = renderer.render(Scene(bundle_quads(marker, np.eye(4)), 90), T_camera_marker, IMAGING)
    errors = {}
    for undistort in (False, True):
        frame = FramePoseEstimator(camera, 0.1, [marker], undistort_image=undistort).process(image)
        errors[undistort] = np.linalg.norm(frame.bundles[0].T_camera_bundle[:3, 3] - T_camera_marker[:3, 3])
    assert errors[True] < 0.5e-3 and errors[True] < errors[False]
