"""Rigid registration of corresponding 3D points (Kabsch / Umeyama without scale).

Used for the first paper's extrinsic calibration: points pinpointed by the robot (``X_base``) and the same
points on the marker (``X_marker``) give ``T_marker_base``. At least 4 non-collinear pairs are required;
fewer, or collinear ones, leave the rotation about their line undetermined and are refused. The checks of
point pairs (:func:`point_pairs`) and the residuals of a transform on them (:meth:`Registration.of`) also
serve the calibration's validation, which maps the pairs with a transform found elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.core.problems import InputError
from app.geometry.transforms import apply, make_T

MIN_POINTS = 4
# Points whose spread across their main direction is below this fraction of the spread along it are
# treated as collinear.
COLLINEAR_RATIO = 1e-3


@dataclass(frozen=True)
class Registration:
    """``T_to_from`` maps the "from" points onto the "to" points; ``rms_m`` is the RMS residual distance."""

    T_to_from: np.ndarray
    rms_m: float
    residuals_m: np.ndarray

    @classmethod
    def of(cls, T_to_from: np.ndarray, points_from: np.ndarray, points_to: np.ndarray) -> Registration:
        """How well ``T_to_from`` maps ``points_from`` onto ``points_to`` (checked pairs)."""
        residuals = np.linalg.norm(apply(T_to_from, points_from) - points_to, axis=1)
        return cls(T_to_from, float(np.sqrt(np.mean(residuals**2))), residuals)


def point_pairs(points_from: np.ndarray, points_to: np.ndarray, min_points: int) -> tuple[np.ndarray, np.ndarray]:
    """The pairs as two N x 3 float arrays; :class:`InputError` unless they correspond (same shape), are
    finite and number at least ``min_points``."""
    a = np.asarray(points_from, dtype=float)
    b = np.asarray(points_to, dtype=float)
    if a.ndim != 2 or a.shape[1:] != (3,) or a.shape != b.shape:
        raise InputError.at("Invalid point pairs", "expected two N x 3 arrays of corresponding points", "points")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError.at("Invalid point pairs", "coordinates must be finite", "points")
    if len(a) < min_points:
        raise InputError.at("Invalid point pairs", f"need at least {min_points} points, got {len(a)}", "points")
    return a, b


def register_points(points_from: np.ndarray, points_to: np.ndarray, min_points: int = MIN_POINTS) -> Registration:
    """The rigid transform that best maps ``points_from`` (N x 3) onto ``points_to`` (N x 3), least squares."""
    a, b = point_pairs(points_from, points_to, min_points)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    for name, centred in (("from", a - ca), ("to", b - cb)):
        spread = np.linalg.svd(centred, compute_uv=False)
        if spread[0] == 0 or spread[1] / spread[0] < COLLINEAR_RATIO:
            raise InputError.at("Invalid point pairs", f"the {name} points are collinear (or all the same)", "points")
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return Registration.of(make_T(R, cb - R @ ca), a, b)
