"""Localisation (eqs. 6-7) against a simulated wall: the Scout's real mounts, ray-cast range, projected boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.bim.visibility import face_of
from app.core.problems import InputError
from app.geometry.transforms import inv
from app.inspection.localise import (
    T_base_lidar,
    T_building_camera,
    depth_from_frontal_range_m,
    localise,
    undistorted_box,
)
from app.robots.scout.drive import Pose2D, T_from_pose
from tests.inspection import wall_site
from tests.inspection.wall_site import CAMERA, LIDAR, PTZ, WALL_X_M, box_px, frontal_range_m, on_wall

T_LIDAR_CAMERA = inv(T_base_lidar(LIDAR)) @ PTZ.T_base_camera()


def test_eq7_chain_is_the_camera_pose_and_depth_is_measured_from_the_camera():
    pose = Pose2D(2.0, 0.3, 0.0)
    T = T_building_camera(np.eye(4), T_from_pose(pose), T_base_lidar(LIDAR), T_LIDAR_CAMERA)
    np.testing.assert_allclose(T, wall_site.T_building_camera(pose), atol=1e-12)
    D = frontal_range_m(pose)  # lidar 0.1 m ahead of the base centre: 5 - 2.1
    assert pytest.approx(2.9, abs=1e-9) == D
    # the camera is 0.25 m ahead of the base centre, 0.15 m ahead of the lidar: the wall is 2.75 m before it
    assert depth_from_frontal_range_m(D, T_LIDAR_CAMERA) == pytest.approx(2.75, abs=1e-9)


def test_switch_straight_ahead_is_localised_at_its_bim_face_with_its_size():
    switch = on_wall("sw", 0.3, 1.1, 0.086, 0.086)
    pose = Pose2D(2.5, 0.2, 0.0)
    depth = depth_from_frontal_range_m(frontal_range_m(pose), T_LIDAR_CAMERA)
    box = localise("switch", 0.9, box_px(switch, pose), depth, CAMERA, wall_site.T_building_camera(pose))
    face = face_of(switch, samples_per_side=1)
    # without noise, only the face standing its 1 cm depth in front of the wall separates the two
    assert np.linalg.norm(box.centre_building_m - face.centre) < 0.012
    assert box.width_m == pytest.approx(0.086, abs=0.002)
    assert box.height_m == pytest.approx(0.086, abs=0.002)
    np.testing.assert_allclose(box.normal_building, [-1.0, 0.0, 0.0], atol=1e-12)


def test_mean_localisation_error_under_3_cm_over_seeded_poses_with_noise():
    """The issue's target (the paper: 5.3 cm at most): boxes with 1.5 px noise, the lidar's 2 cm range noise,
    the robot 1.5-3.5 m from the wall, turned by up to 2 degrees, items across the view."""
    rng = np.random.default_rng(11)
    errors = []
    for _ in range(60):
        pose = Pose2D(WALL_X_M - rng.uniform(1.5, 3.5), rng.uniform(-0.5, 0.5), math.radians(rng.uniform(-2, 2)))
        item = on_wall(
            "it",
            pose.y_m + rng.uniform(-0.5, 0.5),
            rng.uniform(0.4, 1.4),
            rng.uniform(0.08, 0.6),
            rng.uniform(0.08, 0.6),
        )
        depth = depth_from_frontal_range_m(frontal_range_m(pose, rng), T_LIDAR_CAMERA)
        box = localise("switch", 0.9, box_px(item, pose, rng, 1.5), depth, CAMERA, wall_site.T_building_camera(pose))
        errors.append(np.linalg.norm(box.centre_building_m - face_of(item, samples_per_side=1).centre))
    assert np.mean(errors) < 0.03
    assert np.max(errors) < 0.08


def test_bad_boxes_and_ranges_are_refused():
    with pytest.raises(InputError):
        localise("switch", 0.9, (10, 10, 5, 20), 2.0, CAMERA, np.eye(4))
    with pytest.raises(InputError):
        depth_from_frontal_range_m(math.inf, T_LIDAR_CAMERA)


def test_undistorted_box_recovers_the_face_behind_a_box_round_a_distorted_outline():
    """A 1 x 2 m face 2 m ahead reaching into the image's corner, where the camera's barrel distortion bends
    its edges most: the face's normalized rectangle within 1e-4 (a fifth of a millimetre at 2 m)."""
    x1, y1, x2, y2 = -0.1, -0.9, 0.9, 1.1  # metres at depth 2 m
    t = np.linspace(0.0, 1.0, 201)
    outline = np.vstack(
        [np.column_stack([x1 + (x2 - x1) * t, np.full_like(t, y)]) for y in (y1, y2)]
        + [np.column_stack([np.full_like(t, x), y1 + (y2 - y1) * t]) for x in (x1, x2)]
    )
    uv = CAMERA.project(np.column_stack([outline, np.full(len(outline), 2.0)]))
    box = (*uv.min(axis=0), *uv.max(axis=0))
    np.testing.assert_allclose(undistorted_box(box, CAMERA), np.array([x1, y1, x2, y2]) / 2.0, atol=1e-4)
    corners_only = CAMERA.undistort_normalized(np.array([box[:2], box[2:]])).ravel()
    assert np.abs(corners_only - np.array([x1, y1, x2, y2]) / 2.0).max() > 5e-3  # what undistorting corners gives
