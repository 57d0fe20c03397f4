"""What the pose worker stores and sends back for one frame, from the estimator's ``FramePoses``.

Tag and bundle poses in the camera frame; in the robot base frame when the camera's pose on the robot,
``T_base_camera``, is known (from calibration, or the frame header for a moving camera); and for a bundle
that is a surveyed site marker, the robot's pose in the building, ``T_building_base =
T_building_marker @ inv(T_camera_marker) @ inv(T_base_camera)`` (the first paper's eq. 3).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from app.geometry.transforms import inv
from app.vision.pipeline import FramePoses


def pose_result_body(
    poses: FramePoses,
    T_base_camera: np.ndarray | None,
    T_building_markers: Mapping[str, np.ndarray],
    captured_at_s: float,
) -> dict[str, Any]:
    """The JSON result of one frame (4x4 transforms in metres)."""
    body = poses.to_json()
    body["captured_at_s"] = captured_at_s
    if T_base_camera is None:
        return body
    for tag, pose in zip(body["tags"], poses.tags, strict=True):
        tag["T_base_tag"] = (T_base_camera @ pose.T_camera_tag).tolist()
    for bundle, pose in zip(body["bundles"], poses.bundles, strict=True):
        bundle["T_base_bundle"] = (T_base_camera @ pose.T_camera_bundle).tolist()
        T_building_marker = T_building_markers.get(pose.name)
        if T_building_marker is not None:
            T_building_base = T_building_marker @ inv(pose.T_camera_bundle) @ inv(T_base_camera)
            bundle["T_building_base"] = T_building_base.tolist()
    return body
