"""The axis step that moves a tool by a small pose error, and the axes that hold a commanded tool pose.

:func:`damped_axis_step` is one damped least-squares step on the Jacobian: the gateway turns its PID's
Cartesian step into axis corrections (``AK``) with it. The Jacobian is the geometric one of the arm's DH
frames at the current axes; the damping keeps the wrist from spinning near its
singularity (A5 near 0, common when the gripper points straight down close to the robot), where an
undamped step asks A4 and A6 for half a turn.

:func:`follow_pose` is what the simulated controller does each cycle with its commanded tool pose
(``RKorr``): one least-squares step whose damping grows as the Jacobian's smallest singular value falls
(none away from singularities). At the wrist singularity (A5 = 0) the Jacobian has no column for the
rotation about the axis normal to A5's and A4's, so no such step turns the tool about it. There, while
the step would leave most of the error, A4 also turns against A6 (which leaves the tool where it is)
toward the A4 of the analytic solution in the arm's configuration (nearest the current axes: no wrist
flip), until A5's axis lies across the turn the tool lacks and A5 makes it. A KR C4 likewise turns A4 and A6
at their speed limits near the singularity and slows the tool meanwhile; the controller bounds how far its
command runs ahead of a lagging tool (``sim.kuka``).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

WRIST_SINGULAR_DEG = 2.0  # |A5| under this: A4 and A6 turn about nearly one axis
STEP_RESIDUAL_SHARE = 0.5  # a damped step leaving more of the pose error than this is at a singularity
ROTATION_SCALE_M = 0.3  # a radian of tool rotation weighs as much as this many metres of travel
SINGULAR_VALUE_ZONE = 0.05  # the Jacobian's smallest singular value under which the fallback step is damped


class ForwardKinematics(Protocol):
    """An arm model's forward kinematics (``app.robots.arm.kinematics.ArmModel`` provides it): the flange pose,
    every axis's DH frame, and the sign that maps each axis value onto its DH angle."""

    joint_signs: np.ndarray  # (6,) +1 or -1

    def fk(self, q_rad: np.ndarray) -> np.ndarray: ...

    def fk_frames(self, q_rad: np.ndarray) -> list[np.ndarray]: ...


class InverseKinematics(ForwardKinematics, Protocol):
    """An arm model with an analytic inverse (``app.robots.arm.kinematics.ArmModel`` provides it)."""

    def ik(self, T_base_flange: np.ndarray, q_seed_rad: np.ndarray | None = None) -> np.ndarray | None: ...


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


def follow_pose(
    arm: InverseKinematics,
    q_rad: np.ndarray,
    T_flange_tcp: np.ndarray,
    T_base_tcp: np.ndarray,
    T_base_tcp_command: np.ndarray,
    pose_error: np.ndarray,
    damping_max: float,
    wrist_turn_max_rad: float,
) -> np.ndarray:
    """The axes (radians) the controller commands this cycle toward the tool pose ``T_base_tcp_command``
    from ``q_rad`` (tool at ``T_base_tcp``; ``pose_error`` the command's error from it, ``[dx, dy, dz, rx,
    ry, rz]``): one adaptively damped least-squares step, and with the wrist singular (|A5| under
    :data:`WRIST_SINGULAR_DEG`) while that step leaves most of the error, A4 turned against A6 (at most
    ``wrist_turn_max_rad``) toward the A4 of the analytic solution in the arm's configuration."""
    q = np.asarray(q_rad, dtype=float)
    error = np.asarray(pose_error, dtype=float)
    if np.linalg.norm(error) <= 1e-9:
        return q.copy()
    J = tool_jacobian(arm, q, T_flange_tcp, T_base_tcp)
    damping = adaptive_damping(J, damping_max)
    q_next = q + J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), error)
    if abs(math.degrees(q[4])) >= WRIST_SINGULAR_DEG:
        return q_next
    scale = np.concatenate([np.ones(3), np.full(3, ROTATION_SCALE_M)])  # a radian weighs as this many metres
    if np.linalg.norm((error - J @ (q_next - q)) * scale) <= STEP_RESIDUAL_SHARE * np.linalg.norm(error * scale):
        return q_next
    q_goal = arm.ik(T_base_tcp_command @ np.linalg.inv(T_flange_tcp), q)
    if q_goal is None:
        return q_next
    turn = float(np.clip(q_goal[3] - q[3], -wrist_turn_max_rad, wrist_turn_max_rad))
    q_next[3] += turn  # A4 and A6 turn about one axis at A5 = 0: the tool stays where it is
    q_next[5] -= turn
    return q_next
