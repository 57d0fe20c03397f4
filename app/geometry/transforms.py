"""Rigid transforms in the project's notation (see ``../shared/CONVENTIONS.md``).

A pose is a 4x4 homogeneous matrix ``T_a_b`` that maps coordinates in frame ``b`` to frame ``a``;
compose by matching inner letters: ``T_a_c = T_a_b @ T_b_c``. Angles at the edges are KUKA-style Euler
``(a, b, c)`` in degrees, intrinsic Z-Y'-X''; inside, rotation matrices. SciPy's ``Rotation`` does the
rotation algebra, but for the KUKA angles of a rotation matrix and back, which are in closed form.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

Matrix = np.ndarray


def make_T(R: Matrix | None = None, t: Sequence[float] | Matrix | None = None) -> Matrix:
    """The 4x4 transform with rotation ``R`` (3x3) and translation ``t`` (metres)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def inv(T: Matrix) -> Matrix:
    """Inverse of a rigid transform, exact (no general matrix inverse)."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def apply(T: Matrix, points: Matrix) -> Matrix:
    """Map ``points`` (N x 3, or one 3-vector) from T's source frame to its target frame."""
    p = np.asarray(points, dtype=float)
    return p @ T[:3, :3].T + T[:3, 3]


def euler_zyx_deg_to_R(a_deg: float, b_deg: float, c_deg: float) -> Matrix:
    """Rotation of KUKA angles A (about z), B (about the new y), C (about the newest x), in degrees:
    ``Rz(A) @ Ry(B) @ Rx(C)``, in closed form (the RSI codec converts poses every 4 or 12 ms cycle)."""
    a, b, c = math.radians(a_deg), math.radians(b_deg), math.radians(c_deg)
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return np.array(
        [
            [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
            [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
            [-sb, cb * sc, cb * cc],
        ]
    )


ORTHONORMAL_TOLERANCE = 1e-9
"""A matrix whose ``R @ R.T`` is this close to the identity (and whose determinant is positive) is taken as
the rotation it is; another is first brought to its nearest rotation by SciPy."""


def R_to_euler_zyx_deg(R: Matrix) -> tuple[float, float, float]:
    """KUKA angles (A, B, C) in degrees of a rotation matrix, intrinsic Z-Y'-X'': A and C in (-180, 180],
    B in [-90, 90]; at B = +-90 degrees (only A - C or A + C is defined) C is 0, as SciPy has it. In closed
    form for a rotation matrix; a matrix that is not quite one goes through SciPy's nearest rotation."""
    R = np.asarray(R, dtype=float)
    if np.abs(R @ R.T - np.eye(3)).max() > ORTHONORMAL_TOLERANCE or np.linalg.det(R) <= 0.0:
        a, b, c = Rotation.from_matrix(R).as_euler("ZYX", degrees=True)
        return float(a), float(b), float(c)
    (r00, r01, _), (r10, r11, _), (r20, r21, r22) = R.tolist()
    b = math.degrees(math.asin(max(-1.0, min(1.0, -r20)))) + 0.0  # + 0.0: never -0.0, as SciPy has it
    if math.hypot(r00, r10) < GIMBAL_LOCK_COS_B:
        return math.degrees(math.atan2(-r01, r11)) + 0.0, b, 0.0
    return math.degrees(math.atan2(r10, r00)) + 0.0, b, math.degrees(math.atan2(r21, r22)) + 0.0


GIMBAL_LOCK_COS_B = 1e-7
"""cos(B) under which A and C turn about one axis: A takes the whole turn, C is 0."""


def T_from_xyzabc(xyz_m: Sequence[float], abc_deg: Sequence[float]) -> Matrix:
    """A pose from a position in metres and KUKA angles in degrees."""
    return make_T(euler_zyx_deg_to_R(*abc_deg), xyz_m)


def T_to_xyzabc(T: Matrix) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Position in metres and KUKA angles in degrees of a pose."""
    x, y, z = (float(v) for v in T[:3, 3])
    return (x, y, z), R_to_euler_zyx_deg(T[:3, :3])


def rotation_angle_rad(R_a: Matrix, R_b: Matrix) -> float:
    """The angle of the rotation that takes ``R_a`` to ``R_b``, in radians."""
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def is_rigid(T: Matrix, tol: float = 1e-6) -> bool:
    """True when ``T`` is a proper 4x4 rigid transform (orthonormal, det +1, last row 0 0 0 1)."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return (
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
        and np.allclose(T[3], [0, 0, 0, 1], atol=tol)
    )
