"""Intrinsic camera calibration as the first paper does it (section 3.2.1), plus OpenCV's planar method.

Intrinsics from a 3D rig (tags on two planes at 90 degrees, a ``TagBundle``): every detected tag corner
is a 2D-3D correspondence; a Direct Linear Transform of one image gives the initial ``K`` and pose, then a
bundle adjustment over all images (``scipy.optimize.least_squares``, Huber loss) refines fx, fy, cx, cy,
k1, k2, p1, p2, k3 and every image's pose. Standard deviations come from the Gauss-Newton covariance.
Extrinsics and validation are in ``app.vision.extrinsics``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy.linalg
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from app.core.problems import InputError
from app.geometry.transforms import make_T
from app.vision.bundles import TagBundle
from app.vision.camera import Camera, pixels_of_normalized
from app.vision.tags import TagDetector

INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
MIN_IMAGES = 3  # views of the rig (or the board) a calibration needs
MIN_TAGS_PER_IMAGE = 4
DLT_MIN_POINTS = 6
HUBER_SCALE_PX = 1.0
# Points spread less than this fraction across the best-fitting plane count as coplanar (DLT fails on them).
COPLANAR_RATIO = 0.02

Progress = Callable[[float], None]


@dataclass(frozen=True)
class Correspondences:
    """One image's tag corners: ``object_points`` (N x 3, metres, bundle frame) seen at ``image_points``
    (N x 2, observed pixels)."""

    object_points: np.ndarray
    image_points: np.ndarray
    tag_ids: tuple[int, ...]
    image_name: str = ""


@dataclass(frozen=True)
class IntrinsicCalibration:
    """Calibrated intrinsics, RMS reprojection error (pixels, per point), each parameter's standard
    deviation, which images were used and each one's ``T_camera_bundle``."""

    camera: Camera
    rms_px: float
    std: dict[str, float]
    images_used: list[str]
    T_camera_bundle: list[np.ndarray] = field(default_factory=list)

    def to_json(self) -> dict:
        """The report of ``insitu calibrate intrinsics`` (CONVENTIONS.md)."""
        return {
            "K": self.camera.K.tolist(),
            "dist": self.camera.dist.tolist(),
            "rms_px": self.rms_px,
            "std": self.std,
            "images_used": self.images_used,
        }


def find_correspondences(
    gray: np.ndarray, bundle: TagBundle, detector: TagDetector, image_name: str = ""
) -> Correspondences | None:
    """The corners of ``bundle``'s tags found in ``gray``; None when fewer than ``MIN_TAGS_PER_IMAGE``."""
    found = [d for d in detector.detect(gray) if d.id in bundle.by_id]
    if len(found) < MIN_TAGS_PER_IMAGE:
        return None
    return Correspondences(
        np.concatenate([bundle.by_id[d.id].corners_bundle() for d in found]),
        np.concatenate([d.corners_px for d in found]),
        tuple(d.id for d in found),
        image_name,
    )


def is_coplanar(points: np.ndarray) -> bool:
    """Whether 3D points (N x 3) lie (nearly) in one plane."""
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return bool(spread[2] < COPLANAR_RATIO * spread[0])


def _normalizing(points: np.ndarray) -> np.ndarray:
    """Hartley's similarity: centroid to the origin, mean distance sqrt(dim)."""
    dim = points.shape[1]
    centre = points.mean(axis=0)
    scale = np.sqrt(dim) / np.mean(np.linalg.norm(points - centre, axis=1))
    T = np.eye(dim + 1)
    T[:dim, :dim] *= scale
    T[:dim, dim] = -scale * centre
    return T


def dlt(object_points: np.ndarray, image_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(K, T_camera_object)`` from >= 6 non-coplanar 2D-3D correspondences (normalized DLT, then RQ).

    ``K`` keeps no skew. Coplanar points leave the projection matrix undetermined: ``InputError``.
    """
    X = np.asarray(object_points, dtype=float)
    u = np.asarray(image_points, dtype=float)
    if len(X) < DLT_MIN_POINTS:
        raise InputError.at("Cannot calibrate", f"DLT needs at least {DLT_MIN_POINTS} points, got {len(X)}")
    if is_coplanar(X):
        raise InputError.at("Cannot calibrate", "the rig's points seen are coplanar: DLT needs a 3D rig")
    T3, T2 = _normalizing(X), _normalizing(u)
    Xn = (T3 @ np.column_stack((X, np.ones(len(X)))).T).T
    un = (T2 @ np.column_stack((u, np.ones(len(u)))).T).T
    rows = []
    for Xh, (x, y, _) in zip(Xn, un, strict=True):
        rows.append(np.concatenate((Xh, np.zeros(4), -x * Xh)))
        rows.append(np.concatenate((np.zeros(4), Xh, -y * Xh)))
    P = np.linalg.svd(np.array(rows))[2][-1].reshape(3, 4)
    P = np.linalg.inv(T2) @ P @ T3
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    K, R = scipy.linalg.rq(P[:, :3])
    signs = np.diag(np.sign(np.diag(K)))
    K, R = K @ signs, signs @ R
    t = np.linalg.solve(K, P[:, 3])
    K = K / K[2, 2]
    K[0, 1] = 0.0
    return K, make_T(R, t)


def _project_views(params: np.ndarray, views: Sequence[Correspondences]) -> np.ndarray:
    """Predicted pixels of every view's object points for [fx fy cx cy k1 k2 p1 p2 k3, (rvec t) per view]."""
    fx, fy, cx, cy = params[:4]
    dist = params[4:9]
    out = []
    for i, view in enumerate(views):
        pose = params[9 + 6 * i : 15 + 6 * i]
        p = Rotation.from_rotvec(pose[:3]).apply(view.object_points) + pose[3:]
        out.append(pixels_of_normalized(p[:, :2] / p[:, 2:3], fx, fy, cx, cy, dist))
    return np.concatenate(out)


def _usable(views: Sequence[Correspondences | None], target: str) -> list[Correspondences]:
    """The views in which the target was found; ``InputError`` when fewer than ``MIN_IMAGES``."""
    found = [v for v in views if v is not None]
    if len(found) < MIN_IMAGES:
        raise InputError.at(
            "Cannot calibrate", f"the {target} was found in {len(found)} image(s); at least {MIN_IMAGES} are needed"
        )
    return found


def calibrate_rig(
    views: Sequence[Correspondences | None], width: int, height: int, progress: Progress | None = None
) -> IntrinsicCalibration:
    """Intrinsics from views of a 3D rig: DLT on the richest non-coplanar view, then bundle adjustment."""
    views = _usable(views, "rig")
    spatial = [v for v in views if not is_coplanar(v.object_points)]
    if not spatial:
        raise InputError.at("Cannot calibrate", "no image shows both planes of the rig: DLT needs a 3D rig")
    richest = max(spatial, key=lambda v: len(v.object_points))
    K0, _ = dlt(richest.object_points, richest.image_points)
    if progress:
        progress(0.1)
    params = [K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2], 0.0, 0.0, 0.0, 0.0, 0.0]
    for view in views:
        _, rvec, tvec = cv2.solvePnP(view.object_points, view.image_points, K0, None, flags=cv2.SOLVEPNP_SQPNP)
        rvec, tvec = cv2.solvePnPRefineLM(view.object_points, view.image_points, K0, None, rvec, tvec)
        params.extend([*rvec.ravel(), *tvec.ravel()])
    observed = np.concatenate([v.image_points for v in views]).ravel()

    def residual(x: np.ndarray) -> np.ndarray:
        return _project_views(x, views).ravel() - observed

    # The normal-equation SVDs are small: BLAS threads only contend with each other (100x slower on a
    # busy machine), so the adjustment runs on one.
    with threadpool_limits(1):
        result = least_squares(
            residual,
            np.array(params),
            jac=lambda x: _jacobian(residual, x, views),
            loss="huber",
            f_scale=HUBER_SCALE_PX,
            x_scale="jac",
            method="trf",
            tr_solver="exact",
        )
        if progress:
            progress(0.9)
        return _intrinsic_result(result.x, result.fun, result.jac, views, width, height)


def _jacobian(residual: Callable[[np.ndarray], np.ndarray], x: np.ndarray, views: Sequence[Correspondences]):
    """Central-difference Jacobian that uses the problem's structure: each view's residuals depend on the
    9 intrinsics and its own 6 pose parameters only, so one pose parameter of every view moves at once."""
    rows = np.cumsum([0] + [2 * len(v.object_points) for v in views])
    J = np.zeros((rows[-1], len(x)))
    for j in range(9):
        h = 1e-6 * max(1.0, abs(x[j]))
        step = np.zeros_like(x)
        step[j] = h
        J[:, j] = (residual(x + step) - residual(x - step)) / (2 * h)
    for k in range(6):
        h = 1e-7
        step = np.zeros_like(x)
        step[9 + k :: 6] = h
        diff = (residual(x + step) - residual(x - step)) / (2 * h)
        for i in range(len(views)):
            J[rows[i] : rows[i + 1], 9 + 6 * i + k] = diff[rows[i] : rows[i + 1]]
    return J


def _intrinsic_result(
    x: np.ndarray, residual: np.ndarray, jac, views: Sequence[Correspondences], width: int, height: int
) -> IntrinsicCalibration:
    J = np.asarray(jac)
    dof = max(len(residual) - len(x), 1)
    sigma2 = float(residual @ residual) / dof
    covariance = sigma2 * np.linalg.pinv(J.T @ J)
    std = {name: float(np.sqrt(covariance[i, i])) for i, name in enumerate(INTRINSIC_NAMES)}
    camera = Camera.from_intrinsics(*x[:4], width, height, dist=x[4:9])
    poses = [
        make_T(Rotation.from_rotvec(x[9 + 6 * i : 12 + 6 * i]).as_matrix(), x[12 + 6 * i : 15 + 6 * i])
        for i in range(len(views))
    ]
    rms = float(np.sqrt(np.mean(residual.reshape(-1, 2) ** 2) * 2))
    return IntrinsicCalibration(camera, rms, std, [v.image_name for v in views], poses)


def calibrate_planar(
    views: Sequence[Correspondences | None], width: int, height: int, progress: Progress | None = None
) -> IntrinsicCalibration:
    """Zhang's planar calibration (``cv2.calibrateCamera``) on views of a flat tag board, to compare."""
    views = _usable(views, "board")
    if not all(np.allclose(v.object_points[:, 2], 0.0, atol=1e-9) for v in views):
        raise InputError.at("Cannot calibrate", "planar calibration needs a board with every tag at z = 0")
    rms, K, dist, rvecs, tvecs, std_intrinsics, _, _ = cv2.calibrateCameraExtended(
        [v.object_points.astype(np.float32) for v in views],
        [v.image_points.astype(np.float32) for v in views],
        (width, height),
        None,
        None,
    )
    if progress:
        progress(0.9)
    std_values = np.ravel(std_intrinsics)
    std = {name: float(std_values[i]) for i, name in enumerate(INTRINSIC_NAMES)}
    poses = [make_T(cv2.Rodrigues(r)[0], t.ravel()) for r, t in zip(rvecs, tvecs, strict=True)]
    camera = Camera(K, np.ravel(dist)[:5], width, height)
    return IntrinsicCalibration(camera, float(rms), std, [v.image_name for v in views], poses)
