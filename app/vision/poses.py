"""Poses from detected tag corners: one tag at a time (IPPE + Levenberg-Marquardt) and whole bundles.

Corners are undistorted first (points, not the image) to ideal pixels of the same ``K``, so that every
solver works on a distortion-free pinhole and reprojection errors stay in pixels. A single square has two
poses that explain its corners almost equally well when it is small or seen head-on (IPPE returns both);
a pose is flagged ``ambiguous`` when the other one's error is within ``AMBIGUITY_RATIO`` times the best's
or below ``AMBIGUITY_MIN_PX``. A bundle's pose uses every visible corner of its tags at once, which
removes that ambiguity as soon as its tags span some depth or area.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from app.geometry.transforms import inv, make_T, rotation_angle_rad
from app.vision.bundles import TagBundle
from app.vision.camera import Camera
from app.vision.tags import TagDetection, tag_corners

AMBIGUITY_RATIO = 3.0
AMBIGUITY_MIN_PX = 1.0
# Corner noise assumed at least this large when estimating a pose's covariance from its residuals.
CORNER_SIGMA_FLOOR_PX = 0.1
_DISTINCT_ROTATION_RAD = np.radians(5.0)


@dataclass(frozen=True)
class TagPose:
    """One tag's pose: ``T_camera_tag`` (metres), the RMS reprojection error of its 4 corners (pixels),
    whether the other IPPE solution ``T_camera_tag_alternative`` (error ``alternative_rms_px``) is
    about as good (``ambiguous``)."""

    id: int
    size_m: float
    T_camera_tag: np.ndarray
    reprojection_rms_px: float
    ambiguous: bool
    T_camera_tag_alternative: np.ndarray
    alternative_rms_px: float


@dataclass(frozen=True)
class BundlePose:
    """A bundle's pose from all its visible tags: ``T_camera_bundle`` (metres), RMS reprojection error
    over ``corner_count`` corners (pixels), the tags used, and the 6 x 6 covariance of
    ``(rvec (rad), t (m))`` of ``T_camera_bundle`` (OpenCV's Rodrigues vector) from the corner residuals."""

    name: str
    T_camera_bundle: np.ndarray
    reprojection_rms_px: float
    tag_ids: tuple[int, ...]
    corner_count: int
    ambiguous: bool
    covariance: np.ndarray


def ideal_corners(detections: Sequence[TagDetection], camera: Camera) -> np.ndarray:
    """Every detection's corners undistorted to ideal pixels of ``camera.K`` (N x 4 x 2)."""
    if not detections:
        return np.zeros((0, 4, 2))
    observed = np.concatenate([d.corners_px for d in detections])
    return camera.undistort_pixels(observed).reshape(-1, 4, 2)


def _T(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    return make_T(cv2.Rodrigues(rvec)[0], tvec.ravel())


def _rvec_tvec(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return cv2.Rodrigues(T[:3, :3])[0], T[:3, 3].reshape(3, 1).copy()


def reprojection_rms(object_points: np.ndarray, image_points: np.ndarray, K: np.ndarray, T: np.ndarray) -> float:
    """RMS distance (pixels) between the points seen (ideal pixels of ``K``) and projected at pose ``T``."""
    rvec, tvec = _rvec_tvec(T)
    projected = cv2.projectPoints(object_points, rvec, tvec, K, None)[0].reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum((projected - image_points) ** 2, axis=1))))


def refine_pose(
    object_points: np.ndarray,
    image_points: np.ndarray,
    K: np.ndarray,
    T_camera_object: np.ndarray,
    dist: np.ndarray | None = None,
) -> np.ndarray:
    """``T_camera_object`` refined by Levenberg-Marquardt on the reprojection error of the points
    (ideal pixels when ``dist`` is None, observed pixels through the distortion otherwise)."""
    rvec, tvec = _rvec_tvec(T_camera_object)
    rvec, tvec = cv2.solvePnPRefineLM(object_points, image_points, K, dist, rvec, tvec)
    return _T(rvec, tvec)


def is_ambiguous(best_rms_px: float, alternative_rms_px: float) -> bool:
    """Whether a second pose explains the corners about as well as the best one."""
    return alternative_rms_px < max(AMBIGUITY_RATIO * best_rms_px, AMBIGUITY_MIN_PX)


def estimate_tag_poses(
    detections: Sequence[TagDetection],
    camera: Camera,
    tag_size_m: float,
    sizes_m: Mapping[int, float] | None = None,
    corners_ideal: np.ndarray | None = None,
) -> list[TagPose]:
    """``T_camera_tag`` of every detection: IPPE's two solutions, the better refined by LM.

    ``tag_size_m`` is the black-square edge, unless ``sizes_m`` names a tag's own; ``corners_ideal``
    may pass corners already undistorted by ``ideal_corners``.
    """
    if corners_ideal is None:
        corners_ideal = ideal_corners(detections, camera)
    poses = []
    for detection, image_points in zip(detections, corners_ideal, strict=True):
        size = (sizes_m or {}).get(detection.id, tag_size_m)
        object_points = tag_corners(size)
        _, rvecs, tvecs, errors = cv2.solvePnPGeneric(
            object_points, image_points, camera.K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
        solutions = [_T(r, t) for r, t in zip(rvecs, tvecs, strict=True)]
        errors = [float(e) for e in np.ravel(errors)]
        order = np.argsort(errors)
        best = refine_pose(object_points, image_points, camera.K, solutions[order[0]])
        best_rms = reprojection_rms(object_points, image_points, camera.K, best)
        if len(solutions) > 1:
            alternative, alternative_rms = solutions[order[1]], errors[order[1]]
        else:
            alternative, alternative_rms = best, best_rms
        poses.append(
            TagPose(
                detection.id,
                size,
                best,
                best_rms,
                is_ambiguous(best_rms, alternative_rms),
                alternative,
                alternative_rms,
            )
        )
    return poses


def estimate_bundle_pose(
    detections: Sequence[TagDetection],
    camera: Camera,
    bundle: TagBundle,
    tag_poses: Sequence[TagPose] | None = None,
    corners_ideal: np.ndarray | None = None,
) -> BundlePose | None:
    """``T_camera_bundle`` from every visible corner of ``bundle``'s tags, or None when none is seen.

    Each visible tag's two IPPE poses propose a bundle pose; the one that best explains all corners is
    refined by LM over all of them. ``tag_poses`` and ``corners_ideal`` (for the same ``detections``)
    save recomputing them.
    """
    if corners_ideal is None:
        corners_ideal = ideal_corners(detections, camera)
    picked = [i for i, d in enumerate(detections) if d.id in bundle.by_id]
    if not picked:
        return None
    tags = [bundle.by_id[detections[i].id] for i in picked]
    object_points = np.concatenate([t.corners_bundle() for t in tags])
    image_points = np.concatenate([corners_ideal[i] for i in picked])
    if tag_poses is None:
        sizes = {t.id: t.size_m for t in tags}
        picked_detections = [detections[i] for i in picked]
        tag_poses = estimate_tag_poses(picked_detections, camera, 0.0, sizes, corners_ideal[picked])
    pose_by_id = {p.id: p for p in tag_poses}
    candidates = []
    for tag in tags:
        pose = pose_by_id[tag.id]
        for T_camera_tag in (pose.T_camera_tag, pose.T_camera_tag_alternative):
            T = T_camera_tag @ inv(tag.T_bundle_tag)
            candidates.append((reprojection_rms(object_points, image_points, camera.K, T), T))
    candidates.sort(key=lambda c: c[0])
    best = refine_pose(object_points, image_points, camera.K, candidates[0][1])
    best_rms = reprojection_rms(object_points, image_points, camera.K, best)
    distinct = [rms for rms, T in candidates if rotation_angle_rad(T[:3, :3], best[:3, :3]) > _DISTINCT_ROTATION_RAD]
    ambiguous = bool(distinct) and is_ambiguous(best_rms, min(distinct))
    return BundlePose(
        bundle.name,
        best,
        best_rms,
        tuple(t.id for t in tags),
        len(object_points),
        ambiguous,
        _pose_covariance(object_points, image_points, camera.K, best),
    )


def _pose_covariance(object_points: np.ndarray, image_points: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Covariance of ``(rvec, t)`` from the Gauss-Newton normal matrix and the residual variance."""
    rvec, tvec = _rvec_tvec(T)
    projected, jacobian = cv2.projectPoints(object_points, rvec, tvec, K, None)
    J = jacobian[:, :6]
    residual = projected.reshape(-1) - image_points.reshape(-1)
    dof = max(len(residual) - 6, 1)
    sigma2 = max(float(residual @ residual) / dof, CORNER_SIGMA_FLOOR_PX**2)
    return sigma2 * np.linalg.pinv(J.T @ J)
