"""What the pose worker stores and sends back for one frame, from the estimator's ``FramePoses``.

Tag and bundle poses in the camera frame; in the robot base frame when the camera's pose on the robot,
``T_base_camera``, is known (from calibration, or the frame header for a moving camera); and, when surveyed
site markers are in view, the robot's pose in the building, ``T_building_base`` (the first paper's eq. 3),
fused over every marker seen and weighted by its uncertainty (``app.vision.building``), with the markers'
disagreement.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.vision.building import SurveyedMarker, fuse_building_pose, surveyed_sightings
from app.vision.pipeline import FramePoses


def pose_result_body(
    poses: FramePoses,
    T_base_camera: np.ndarray | None,
    surveyed: Sequence[SurveyedMarker],
    captured_at_s: float,
) -> dict[str, Any]:
    """The JSON result of one frame (4x4 transforms in metres); ``building`` when a surveyed marker is seen."""
    body = poses.to_json()
    body["captured_at_s"] = captured_at_s
    if T_base_camera is None:
        return body
    for tag, pose in zip(body["tags"], poses.tags, strict=True):
        tag["T_base_tag"] = (T_base_camera @ pose.T_camera_tag).tolist()
    for bundle, pose in zip(body["bundles"], poses.bundles, strict=True):
        bundle["T_base_bundle"] = (T_base_camera @ pose.T_camera_bundle).tolist()
    sightings = surveyed_sightings(poses.bundles, surveyed)
    if sightings:
        body["building"] = fuse_building_pose(T_base_camera, sightings).to_json()
    return body
