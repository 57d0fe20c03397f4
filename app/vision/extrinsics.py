"""Extrinsic calibration and its validation, as the first paper does them (sections 3.2.2 and 3.2.3).

Extrinsics (eq. 1): the robot pinpoints >= 4 non-collinear points of the marker, so rigid registration of
``X_base`` to ``X_marker`` gives ``T_marker_base``; the marker's homography with ``K`` gives
``T_camera_marker``, refined on the reprojection error of its corners; ``T_base_camera =
inv(T_camera_marker @ T_marker_base)``. Given several placements of the marker, one registration of all
their points fixes ``T_base_camera`` over the workspace they span. Validation (eq. 2) is the RMS distance
between pinpointed points and the same points seen by the camera and mapped to the base. The corners
the camera sees come from the tags' detection refined by aligning the tags' known images to the image
(``app.vision.marker_alignment``), unless ``align=False`` (the detector's corners, as the paper).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from app.core.problems import InputError, InputProblem
from app.geometry.registration import Registration, point_pairs, register_points
from app.geometry.transforms import apply, inv, is_rigid, make_T
from app.vision.bundles import TagBundle
from app.vision.camera import Camera
from app.vision.marker_alignment import PlaneTag, align_marker
from app.vision.poses import refine_pose, reprojection_rms
from app.vision.tags import TagDetection, TagDetector

# Noise floors of the placements' adjustment: pinpointing is never better than this per axis, nor corners
# better than this per image axis.
MIN_PINPOINT_SIGMA_M = 5e-5
MIN_CORNER_SIGMA_PX = 0.02


@dataclass(frozen=True)
class MarkerView:
    """The marker's pose in one image from its visible corners, and the reprojection RMS (pixels) of the
    corners as detected; the corners as ``object_points`` (N x 3, marker frame) seen at ``ideal_points``
    (N x 2, ideal pixels: where the alignment of the tags' edges puts them, if it did)."""

    T_camera_marker: np.ndarray
    reprojection_rms_px: float
    object_points: np.ndarray
    ideal_points: np.ndarray

    @property
    def corner_count(self) -> int:
        return len(self.object_points)


def homography_pose(object_points: np.ndarray, ideal_points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``T_camera_marker`` of a planar marker (object points at z = 0) from its homography with ``K``:
    ``H ~ K [r1 r2 t]``, the rotation made orthonormal by polar decomposition (SVD)."""
    H, _ = cv2.findHomography(object_points[:, :2], ideal_points, 0)
    if H is None:
        raise InputError.at("Cannot calibrate", "the marker's homography is degenerate")
    B = np.linalg.solve(K, H)
    scale = 2.0 / (np.linalg.norm(B[:, 0]) + np.linalg.norm(B[:, 1]))
    if B[2, 2] < 0:  # the marker is in front of the camera
        scale = -scale
    r1, r2, t = scale * B[:, 0], scale * B[:, 1], scale * B[:, 2]
    U, _, Vt = np.linalg.svd(np.column_stack((r1, r2, np.cross(r1, r2))))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return make_T(R, t)


def observe_marker(
    gray: np.ndarray, camera: Camera, marker: TagBundle, detector: TagDetector, align: bool = True
) -> MarkerView:
    """The marker's pose: homography with ``K``, then refined on the reprojection error of all its
    visible corners (the paper's eq. 1). With ``align``, the corners are first moved to where the
    homography of every edge of the found tags puts them (``app.vision.marker_alignment``): on a 140 mm
    marker at 1.1 m (``bench.calibration``) the corners are then 0.003-0.008 px off instead of 0.02-0.03,
    and the pose's error moves points 0.35-0.6 m from the marker by 0.08 mm RMS instead of 0.6 (at most
    0.16 mm instead of 2.5, at a 61 degree tilt).

    Calibration is offline and wants every tenth of a millimetre, so the whole image is undistorted
    before detection: the detector fits straight lines to tag edges, and a distorted lens bends them
    (on a 276 mm tag at 2 m with k1 = -0.2 that moves the marker by ~1 mm in depth).
    """
    if not marker.is_planar:
        raise InputError.at("Cannot calibrate", f"marker {marker.name!r} is not planar", "marker")
    ideal_image = cv2.undistort(gray, camera.K, camera.dist) if camera.has_distortion else gray
    found = [d for d in detector.detect(ideal_image) if d.id in marker.by_id]
    if not found:
        raise InputError.at("Cannot calibrate", f"marker {marker.name!r} is not seen in the image", "image")
    object_points = np.concatenate([marker.by_id[d.id].corners_bundle() for d in found])
    detected = ideal_points = np.concatenate([d.corners_px for d in found])
    # Express the marker's points in its own plane (z = 0) for the homography, whatever its frame.
    T_marker_plane = _plane_frame(object_points)
    in_plane = apply(inv(T_marker_plane), object_points)
    if align:
        ideal_points = _aligned_corners(ideal_image, marker, found, T_marker_plane, in_plane, ideal_points)
    T_camera_plane = homography_pose(in_plane, ideal_points, camera.K)
    T_camera_plane = refine_pose(in_plane, ideal_points, camera.K, T_camera_plane)
    T_camera_marker = T_camera_plane @ inv(T_marker_plane)
    rms = reprojection_rms(object_points, detected, camera.K, T_camera_marker)
    return MarkerView(T_camera_marker, rms, object_points, ideal_points)


def _aligned_corners(
    ideal_image: np.ndarray,
    marker: TagBundle,
    found: Sequence[TagDetection],
    T_marker_plane: np.ndarray,
    in_plane: np.ndarray,
    ideal_points: np.ndarray,
) -> np.ndarray:
    """The corners (ideal pixels) where the homography of every edge of the found tags puts them
    (``app.vision.marker_alignment``); the detected ``ideal_points`` if that alignment fails."""
    H, _ = cv2.findHomography(in_plane[:, :2], ideal_points, 0)
    if H is None:
        return ideal_points
    in_marker = [marker.by_id[d.id] for d in found]
    tags = [PlaneTag(t.id, t.size_m, (inv(T_marker_plane) @ t.T_bundle_tag)[:2, [0, 1, 3]]) for t in in_marker]
    H_aligned = align_marker(ideal_image, tags, H, in_plane[:, :2])
    if H_aligned is None:
        return ideal_points
    return cv2.perspectiveTransform(in_plane[None, :, :2], H_aligned)[0]


def _plane_frame(points: np.ndarray) -> np.ndarray:
    """A frame whose x-y plane is the plane of ``points`` (which must be coplanar), origin at their centroid."""
    centre = points.mean(axis=0)
    U = np.linalg.svd((points - centre).T)[0]
    R = U if np.linalg.det(U) > 0 else U @ np.diag([1.0, 1.0, -1.0])
    return make_T(R, centre)


@dataclass(frozen=True)
class MarkerPlacement:
    """One placement of the marker: an image of it (8-bit gray, observed pixels) and the points the robot
    pinpointed on it, ``X_base`` <-> ``X_marker`` (N x 3, metres)."""

    gray: np.ndarray
    X_base: np.ndarray
    X_marker: np.ndarray


@dataclass(frozen=True)
class ExtrinsicCalibration:
    """``T_base_camera`` and how well it fits, over ``placements`` marker placements: the marker's corners'
    reprojection RMS (pixels, over every image) and the RMS distance (millimetres) between the pinpointed
    points and the same points seen by the camera, mapped to the base (with one placement: the registration
    RMS of the pinpointed points)."""

    T_base_camera: np.ndarray
    reprojection_rms_px: float
    registration_rms_mm: float
    placements: int = 1

    def to_json(self) -> dict:
        return {
            "T_base_camera": self.T_base_camera.tolist(),
            "reprojection_rms_px": self.reprojection_rms_px,
            "registration_rms_mm": self.registration_rms_mm,
        }


def calibrate_extrinsics(
    gray: np.ndarray,
    camera: Camera,
    marker: TagBundle,
    X_base: np.ndarray,
    X_marker: np.ndarray,
    detector: TagDetector | None = None,
    align: bool = True,
) -> ExtrinsicCalibration:
    """``T_base_camera`` from pinpointed points (``X_base`` <-> ``X_marker``, N x 3 metres) and one image
    of the marker."""
    placements = [MarkerPlacement(gray, X_base, X_marker)]
    return calibrate_extrinsics_placements(placements, camera, marker, detector, align)


def calibrate_extrinsics_placements(
    placements: Sequence[MarkerPlacement],
    camera: Camera,
    marker: TagBundle,
    detector: TagDetector | None = None,
    align: bool = True,
) -> ExtrinsicCalibration:
    """``T_base_camera`` from one or more placements of the marker.

    Each image gives ``T_camera_marker``, hence that placement's pinpointed marker points in the camera
    frame; one rigid registration of every placement's camera-frame points onto their pinpointed ``X_base``
    gives ``T_base_camera``. With one placement that is the paper's ``inv(T_camera_marker @
    T_marker_base)`` exactly. With one small marker, the pinpoint noise tilts ``T_marker_base`` (0.2 mm
    over a 140 mm marker: about 1 mrad, a millimetre at a metre from it), and no image can fix that:
    pinpointing each point several times can (the registration averages them), and placements spread
    over the workspace fix the rotation over their whole spread. ``align``: see ``observe_marker``.
    """
    if not placements:
        raise InputError.at("Cannot calibrate", "at least one marker placement is needed", "placements")
    detector = detector or TagDetector()
    views, pairs = [], []
    for placement in placements:
        pairs.append(point_pairs(placement.X_marker, placement.X_base, min_points=1))
        views.append(observe_marker(placement.gray, camera, marker, detector, align))
    X_camera = [apply(view.T_camera_marker, X_marker) for view, (X_marker, _) in zip(views, pairs, strict=True)]
    X_base = np.concatenate([X_base for _, X_base in pairs])
    T_base_camera = register_points(np.concatenate(X_camera), X_base).T_to_from
    if len(placements) > 1:
        T_base_camera = _adjust_placements(T_base_camera, views, pairs, camera.K)
    registration = Registration.of(T_base_camera, np.concatenate(X_camera), X_base)
    corner_count = sum(view.corner_count for view in views)
    reprojection = np.sqrt(sum(view.reprojection_rms_px**2 * view.corner_count for view in views) / corner_count)
    return ExtrinsicCalibration(T_base_camera, float(reprojection), registration.rms_m * 1e3, len(placements))


def _adjust_placements(
    T_base_camera: np.ndarray,
    views: Sequence[MarkerView],
    pairs: Sequence[tuple[np.ndarray, np.ndarray]],
    K: np.ndarray,
) -> np.ndarray:
    """``T_base_camera`` by maximum likelihood over several placements: unknowns ``T_base_camera`` and each
    placement's ``T_base_marker``; residuals each pinpointed point in the base frame and each corner in
    the image, each over its own noise (estimated from that placement's registration and reprojection
    RMS). A camera sees a small marker's depth far less well than its direction; the image residuals
    weigh that in, where a registration of the camera-frame points would take depth errors at face value."""
    marker_poses = [register_points(X_marker, X_base) for X_marker, X_base in pairs]
    pinpoint_sigma_m = [max(r.rms_m / np.sqrt(3.0), MIN_PINPOINT_SIGMA_M) for r in marker_poses]
    corner_sigma_px = [max(view.reprojection_rms_px / np.sqrt(2.0), MIN_CORNER_SIGMA_PX) for view in views]
    start = np.concatenate([_pose_vector(T_base_camera), *(_pose_vector(r.T_to_from) for r in marker_poses)])

    def residuals(x: np.ndarray) -> np.ndarray:
        T_camera_base = inv(_pose_matrix(x[:6]))
        out = []
        for i, (view, (X_marker, X_base)) in enumerate(zip(views, pairs, strict=True)):
            T_base_marker = _pose_matrix(x[6 + 6 * i : 12 + 6 * i])
            out.append(((apply(T_base_marker, X_marker) - X_base) / pinpoint_sigma_m[i]).ravel())
            seen = apply(T_camera_base @ T_base_marker, view.object_points)
            projected = (seen @ K.T)[:, :2] / seen[:, 2:3]
            out.append(((projected - view.ideal_points) / corner_sigma_px[i]).ravel())
        return np.concatenate(out)

    with threadpool_limits(1):
        result = least_squares(residuals, start, method="lm", x_scale="jac")
    return _pose_matrix(result.x[:6])


def _pose_vector(T: np.ndarray) -> np.ndarray:
    """(rotation vector (rad), translation (m)) of a rigid transform."""
    return np.concatenate((Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]))


def _pose_matrix(x: np.ndarray) -> np.ndarray:
    return make_T(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6])


def validation_residual_mm(
    gray: np.ndarray,
    camera: Camera,
    T_base_camera: np.ndarray,
    marker: TagBundle,
    X_base: np.ndarray,
    X_marker: np.ndarray,
    detector: TagDetector | None = None,
    align: bool = True,
) -> float:
    """The paper's eq. 2 at a new marker pose: RMS (mm) of ``X_base - T_base_camera @ X_camera``, where
    ``X_camera`` are the marker points ``X_marker`` as the camera sees them (``align``: see
    ``observe_marker``)."""
    X_marker, X_base = point_pairs(X_marker, X_base, min_points=1)
    view = observe_marker(gray, camera, marker, detector or TagDetector(), align)
    return Registration.of(T_base_camera @ view.T_camera_marker, X_marker, X_base).rms_m * 1e3


def parse_point_pairs(source: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(X_base, X_marker)`` (N x 3, metres) from ``{"points": [{"X_base_m", "X_marker_m"}]}``."""
    points = source.get("points") if isinstance(source, dict) else None
    if not isinstance(points, list):
        raise InputError.at("Invalid points", 'expected {"points": [{"X_base_m", "X_marker_m"}]}', "points")
    problems: list[InputProblem] = []
    pairs: dict[str, list[np.ndarray]] = {"X_base_m": [], "X_marker_m": []}
    for i, point in enumerate(points):
        for name, column in pairs.items():
            try:
                value = np.asarray(point.get(name) if isinstance(point, dict) else None, dtype=float)
            except (TypeError, ValueError):
                value = np.zeros(0)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                problems.append(InputProblem("must be [x, y, z] in metres", ("points", i, name)))
            else:
                column.append(value)
    if problems:
        raise InputError("Invalid points", problems)
    return np.array(pairs["X_base_m"]).reshape(-1, 3), np.array(pairs["X_marker_m"]).reshape(-1, 3)


def parse_extrinsics(source: Any) -> np.ndarray:
    """``T_base_camera`` from ``{"T_base_camera": 4x4}``."""
    try:
        T = np.asarray(source.get("T_base_camera") if isinstance(source, dict) else None, dtype=float)
    except (TypeError, ValueError):
        T = np.zeros(0)
    if not is_rigid(T, tol=1e-5):
        raise InputError.at("Invalid extrinsics", "must be a 4x4 rigid transform", "T_base_camera")
    return T
