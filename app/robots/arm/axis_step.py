"""The axis step that moves a tool by a small pose error, and the axes that hold a commanded tool pose.

:func:`damped_axis_step` is one damped least-squares step on the Jacobian: the gateway turns its PID's
Cartesian step into axis corrections (``AK``) with it. The Jacobian is the geometric one of the arm's DH
frames at the current axes; the damping keeps the wrist from spinning near its
singularity (A5 near 0, common when the gripper points straight down close to the robot), where an
undamped step asks A4 and A6 for half a turn.

:func:`follow_pose` is what the simulated controller does each cycle with its commanded tool pose
(``RKorr``): one least-squares step whose damping grows as the Jacobian's smallest singular value falls
(none away from singularities). At the wrist singularity (A5 = 0) the axes' Jacobian has no column for
the rotation about the axis normal to A5's and A4's: A5 and A4 are the polar coordinates (radius, angle)
of the tool's tilt from A4's axis, singular at the origin as polar coordinates are, and A4 and A6 turn
the tool about one axis there (only A4 + A6 counts). Near it (|A5| under :data:`WRIST_ZONE_DEG`) the step
is taken in coordinates that are not singular there: A1 to A3, the tilt ``(A5 cos A4, A5 sin A4)`` and
A4 + A6. Back in axes, A4 turns toward the tilt's direction (or the opposite one, A5 negative: whichever
is nearer), A6 against it, at most a bounded angle a cycle, and A5 takes the tilt's share along A4's new
direction; a tilt too small to matter leaves A4 where it is. While A4 lags so, A1 to A3 and A4 + A6 are
solved again for the tilt the wrist does make, and the step says the wrist lags: the controller's path
then waits for it (``sim.kuka``), as a KR C4 slows the tool near the singularity while A4 and A6 turn.
A target exactly at A5 = 0 (the tilt's origin, any A4) is reached like any other.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

WRIST_SINGULAR_DEG = 2.0  # |A5| under this: A4 and A6 turn about nearly one axis
WRIST_ZONE_DEG = 10.0  # |A5| under this: the controller's step is taken in the wrist's tilt coordinates
TILT_TOLERANCE_RAD = 1e-5  # a tool tilt left over by holding A4 that is smaller than this is none
SINGULAR_VALUE_ZONE = 0.05  # the Jacobian's smallest singular value under which the fallback step is damped


class ForwardKinematics(Protocol):
    """An arm model's forward kinematics (``app.robots.arm.kinematics.ArmModel`` provides it): the flange pose,
    every axis's DH frame, and the sign that maps each axis value onto its DH angle."""

    joint_signs: np.ndarray  # (6,) +1 or -1

    def fk(self, q_rad: np.ndarray) -> np.ndarray: ...

    def fk_frames(self, q_rad: np.ndarray) -> list[np.ndarray]: ...


def tool_jacobian(
    arm: ForwardKinematics, q_rad: np.ndarray, T_flange_tcp: np.ndarray, T_base_tcp: np.ndarray
) -> np.ndarray:
    """6 x 6 Jacobian of the tool pose (position; base-frame rotation vector) at ``q_rad``; ``T_base_tcp`` is
    the tool pose at ``q_rad``. Geometric, from one pass of the DH frames: axis ``i`` turns about the z of
    frame ``i - 1`` (through its origin ``o``), so it moves the tool point ``p`` by ``z x (p - o)`` and turns
    the tool about ``z``, times the axis's sign (the controller steps with it every cycle)."""
    frames = arm.fk_frames(q_rad)[:6]
    z = np.array([T[:3, 2] for T in frames])  # (6, 3): each axis's direction in the base frame
    origins = np.array([T[:3, 3] for T in frames])
    signs = np.asarray(arm.joint_signs, dtype=float)[:, None]
    J = np.empty((6, 6))
    J[:3] = (np.cross(z, T_base_tcp[:3, 3] - origins) * signs).T
    J[3:] = (z * signs).T
    return J


def damped_axis_step(
    arm: ForwardKinematics,
    q_rad: np.ndarray,
    T_flange_tcp: np.ndarray,
    T_base_tcp: np.ndarray,
    pose_error: np.ndarray,
    damping: float,
) -> np.ndarray:
    """The axis step (radians) that moves the tool at ``T_base_tcp`` (the pose of ``q_rad``) by
    ``pose_error`` = ``[dx, dy, dz, rx, ry, rz]`` (metres; base-frame rotation vector, radians)."""
    if np.linalg.norm(pose_error) <= 1e-9:
        return np.zeros(6)
    J = tool_jacobian(arm, q_rad, T_flange_tcp, T_base_tcp)
    return J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), np.asarray(pose_error, dtype=float))


def adaptive_damping(J: np.ndarray, damping_max: float) -> float:
    """Damping for a least-squares step on ``J``: none while its smallest singular value is above
    :data:`SINGULAR_VALUE_ZONE`, growing to ``damping_max`` as it falls to 0 (Nakamura and Hanafusa's
    scheme, as Chiaverini bounds it)."""
    sigma = float(np.linalg.svd(J, compute_uv=False)[-1])
    if sigma >= SINGULAR_VALUE_ZONE:
        return 0.0
    return damping_max * math.sqrt(1.0 - (sigma / SINGULAR_VALUE_ZONE) ** 2)


class AxisGoal(NamedTuple):
    """The axes a controller's step commands (radians), and whether A4 turned as far as it may in one cycle
    and still lags the tilt the step asked for (the tool then waits for the wrist)."""

    q_rad: np.ndarray
    wrist_lags: bool


def _damped_step(J: np.ndarray, error: np.ndarray, damping_max: float) -> np.ndarray:
    """The least-squares step on ``J`` toward ``error``, damped as :func:`adaptive_damping` says."""
    damping = adaptive_damping(J, damping_max)
    return J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), error)


def wrist_tilt_step(
    arm: ForwardKinematics,
    q_rad: np.ndarray,
    T_flange_tcp: np.ndarray,
    pose_error: np.ndarray,
    damping_max: float,
    wrist_turn_max_rad: float,
) -> AxisGoal:
    """The axes after one damped least-squares step toward ``pose_error`` from ``q_rad`` taken in A1 to A3,
    the tilt ``(u, v) = (A5 cos A4, A5 sin A4)`` and ``w = A4 + A6``, whose Jacobian is regular at A5 = 0;
    A4 then turns toward the new tilt's direction at most ``wrist_turn_max_rad``, A6 against it."""
    q = np.asarray(q_rad, dtype=float)
    a4, a5 = float(q[3]), float(q[4])
    q_at = q.copy()  # the tilt coordinates' Jacobian is smooth: where A5 = 0 take it a hair off
    q_at[4] = a5 if abs(a5) >= 1e-6 else math.copysign(1e-6, a5)
    J = tool_jacobian(arm, q_at, T_flange_tcp, arm.fk(q_at) @ T_flange_tcp)
    c, s = math.cos(a4), math.sin(a4)
    turn = (J[:, 3] - J[:, 5]) / q_at[4]  # A4 against A6 per radian of A5: the tilt's sideways column
    J_tilt = np.column_stack([J[:, :3], c * J[:, 4] - s * turn, s * J[:, 4] + c * turn, J[:, 5]])
    step = _damped_step(J_tilt, pose_error, damping_max)
    u, v, w = a5 * c + step[3], a5 * s + step[4], a4 + q[5] + step[5]
    off = math.remainder(math.atan2(v, u) - a4, math.tau)
    if abs(off) > math.pi / 2:  # the opposite direction, A5 negative, is nearer
        off = math.remainder(off - math.pi, math.tau)
    if math.hypot(u, v) * abs(math.sin(off)) <= TILT_TOLERANCE_RAD:
        off = 0.0
    lags = abs(off) > wrist_turn_max_rad
    a4_next = a4 + float(np.clip(off, -wrist_turn_max_rad, wrist_turn_max_rad))
    a5_next = u * math.cos(a4_next) + v * math.sin(a4_next)  # the tilt's share along A4's direction
    if lags:  # A1 to A3 and A4 + A6 redone for the tilt the wrist makes: the tool goes where they put it
        made = np.array([a5_next * math.cos(a4_next) - a5 * c, a5_next * math.sin(a4_next) - a5 * s])
        rest = np.linalg.lstsq(J_tilt[:, [0, 1, 2, 5]], pose_error - J_tilt[:, 3:5] @ made, rcond=None)[0]
        step[[0, 1, 2, 5]] = rest
        w = a4 + q[5] + rest[3]
    q_next = q.copy()
    q_next[:3] += step[:3]
    q_next[3] = a4_next
    q_next[4] = a5_next
    q_next[5] = w - a4_next
    return AxisGoal(q_next, lags)


def follow_pose(
    arm: ForwardKinematics,
    q_rad: np.ndarray,
    T_flange_tcp: np.ndarray,
    T_base_tcp: np.ndarray,
    pose_error: np.ndarray,
    damping_max: float,
    wrist_turn_max_rad: float,
) -> AxisGoal:
    """The axes (radians) the controller commands this cycle from ``q_rad`` (tool at ``T_base_tcp``) to
    move the tool by ``pose_error`` (``[dx, dy, dz, rx, ry, rz]``, the command's error from it): one
    adaptively damped least-squares step, with the wrist near its singularity (|A5| under
    :data:`WRIST_ZONE_DEG`) in the wrist's tilt coordinates (:func:`wrist_tilt_step`; A4 turning at most
    ``wrist_turn_max_rad``, the step saying when the wrist lags)."""
    q = np.asarray(q_rad, dtype=float)
    error = np.asarray(pose_error, dtype=float)
    if np.linalg.norm(error) <= 1e-9:
        return AxisGoal(q.copy(), False)
    if abs(math.degrees(q[4])) < WRIST_ZONE_DEG:
        return wrist_tilt_step(arm, q, T_flange_tcp, error, damping_max, wrist_turn_max_rad)
    return AxisGoal(q + _damped_step(tool_jacobian(arm, q, T_flange_tcp, T_base_tcp), error, damping_max), False)
