"""The robot base's pose in the building frame from surveyed markers (first paper, section 3.4.1, eq. 3).

Markers are tag bundles fixed on site whose poses ``T_building_marker`` were surveyed (e.g. with a total
station). Seeing one gives ``T_building_base = inv(T_base_camera @ T_camera_marker @ T_marker_building)``.
Several markers in view are fused by their information (inverse covariance): each estimate's
covariance is the camera-marker pose covariance (from the corner residuals) carried through eq. 3 to
first order, plus the survey's position uncertainty; how far the single-marker estimates disagree is
reported, since a marker that was moved or mis-surveyed shows up there first.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from app.core.problems import InputError
from app.geometry.transforms import inv, make_T, rotation_angle_rad
from app.vision.poses import BundlePose


@dataclass(frozen=True)
class MarkerSighting:
    """One surveyed marker seen in a frame: ``T_camera_marker`` with its 6 x 6 covariance of
    ``(rvec (rad), t (m))`` (as ``BundlePose.covariance``), and the survey's 1-sigma position error."""

    name: str
    T_building_marker: np.ndarray
    T_camera_marker: np.ndarray
    covariance: np.ndarray
    survey_sigma_m: float = 0.001


@dataclass(frozen=True)
class MarkerEstimate:
    """What one marker alone says: ``T_building_base``, and how far it is from the fused pose."""

    name: str
    T_building_base: np.ndarray
    offset_m: float
    offset_deg: float


@dataclass(frozen=True)
class BuildingFix:
    """The fused ``T_building_base``; ``covariance`` (6 x 6) is of ``(rotation vector (rad), position (m))``
    in the building frame; ``disagreement_m`` / ``disagreement_deg`` are the largest distance and angle
    between any two single-marker estimates (0 with one marker)."""

    T_building_base: np.ndarray
    covariance: np.ndarray
    estimates: list[MarkerEstimate]
    disagreement_m: float
    disagreement_deg: float

    def to_json(self) -> dict:
        return {
            "T_building_base": self.T_building_base.tolist(),
            "position_sigma_m": float(np.sqrt(np.trace(self.covariance[3:, 3:]))),
            "markers": [
                {
                    "name": e.name,
                    "T_building_base": e.T_building_base.tolist(),
                    "offset_m": e.offset_m,
                    "offset_deg": e.offset_deg,
                }
                for e in self.estimates
            ],
            "disagreement_m": self.disagreement_m,
            "disagreement_deg": self.disagreement_deg,
        }


@dataclass(frozen=True)
class SurveyedMarker:
    """A marker fixed on site: its bundle's name, surveyed ``T_building_marker`` (metres) and the survey's
    1-sigma position error (metres)."""

    name: str
    T_building_marker: np.ndarray
    survey_sigma_m: float = 0.001


def surveyed_sightings(bundle_poses: Sequence[BundlePose], surveyed: Sequence[SurveyedMarker]) -> list[MarkerSighting]:
    """The surveyed markers among a frame's bundle poses (matched by bundle name)."""
    by_name = {m.name: m for m in surveyed}
    return [
        MarkerSighting(
            p.name, by_name[p.name].T_building_marker, p.T_camera_bundle, p.covariance, by_name[p.name].survey_sigma_m
        )
        for p in bundle_poses
        if p.name in by_name
    ]


def building_pose_of_base(
    T_base_camera: np.ndarray, T_camera_marker: np.ndarray, T_building_marker: np.ndarray
) -> np.ndarray:
    """Eq. 3: ``T_building_base = inv(T_base_camera @ T_camera_marker @ T_marker_building)``."""
    return inv(T_base_camera @ T_camera_marker @ inv(T_building_marker))


def _tangent(T: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """``(rotation vector of R R_ref^T, position)`` of a pose: coordinates near ``R_ref``."""
    return np.concatenate((Rotation.from_matrix(T[:3, :3] @ R_ref.T).as_rotvec(), T[:3, 3]))


def _estimate_covariance(T_base_camera: np.ndarray, sighting: MarkerSighting, R_ref: np.ndarray) -> np.ndarray:
    """First-order covariance of one marker's ``T_building_base`` tangent coordinates."""
    rvec = cv2.Rodrigues(sighting.T_camera_marker[:3, :3])[0].ravel()
    p0 = np.concatenate((rvec, sighting.T_camera_marker[:3, 3]))

    def f(p: np.ndarray) -> np.ndarray:
        T_camera_marker = make_T(cv2.Rodrigues(p[:3])[0], p[3:])
        return _tangent(building_pose_of_base(T_base_camera, T_camera_marker, sighting.T_building_marker), R_ref)

    h = 1e-6
    J = np.column_stack([(f(p0 + h * e) - f(p0 - h * e)) / (2 * h) for e in np.eye(6)])
    covariance = J @ sighting.covariance @ J.T
    covariance[3:, 3:] += sighting.survey_sigma_m**2 * np.eye(3)
    return covariance


def fuse_building_pose(T_base_camera: np.ndarray, sightings: Sequence[MarkerSighting]) -> BuildingFix:
    """``T_building_base`` from every surveyed marker in view, weighted by its uncertainty."""
    if not sightings:
        raise InputError.at("Cannot locate the robot", "no surveyed marker is in view", "markers")
    singles = [building_pose_of_base(T_base_camera, s.T_camera_marker, s.T_building_marker) for s in sightings]
    R_ref = singles[0][:3, :3]
    for _ in range(2):  # the second pass linearizes about the fused rotation
        information = np.zeros((6, 6))
        weighted = np.zeros(6)
        for sighting, T in zip(sightings, singles, strict=True):
            W = np.linalg.inv(_estimate_covariance(T_base_camera, sighting, R_ref))
            information += W
            weighted += W @ _tangent(T, R_ref)
        covariance = np.linalg.inv(information)
        x = covariance @ weighted
        R_ref = Rotation.from_rotvec(x[:3]).as_matrix() @ R_ref
    fused = make_T(R_ref, x[3:])
    estimates = [
        MarkerEstimate(
            s.name,
            T,
            float(np.linalg.norm(T[:3, 3] - fused[:3, 3])),
            float(np.degrees(rotation_angle_rad(T[:3, :3], fused[:3, :3]))),
        )
        for s, T in zip(sightings, singles, strict=True)
    ]
    pairs = [(a, b) for i, a in enumerate(singles) for b in singles[i + 1 :]]
    return BuildingFix(
        fused,
        covariance,
        estimates,
        max((float(np.linalg.norm(a[:3, 3] - b[:3, 3])) for a, b in pairs), default=0.0),
        max((float(np.degrees(rotation_angle_rad(a[:3, :3], b[:3, :3]))) for a, b in pairs), default=0.0),
    )
