"""The axis step that moves a tool by a small pose error: one damped least-squares step on the Jacobian.

Both ends of RSI need it: the simulated controller turns its commanded tool pose (``RKorr``) into axis
setpoints with it, and the gateway turns its PID's Cartesian step into axis corrections (``AK``). The
Jacobian is taken by forward differences of the arm's forward kinematics at the current axes; the damping
keeps the wrist from spinning near its singularity (A5 near 0, common when the gripper points straight
down close to the robot), where an undamped step asks A4 and A6 for half a turn.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class ForwardKinematics(Protocol):
    """An arm model's forward kinematics (``app.robots.arm.kinematics.ArmModel`` provides it)."""

    def fk(self, q_rad: np.ndarray) -> np.ndarray: ...


def tool_jacobian(
    arm: ForwardKinematics, q_rad: np.ndarray, T_flange_tcp: np.ndarray, T_base_tcp: np.ndarray
) -> np.ndarray:
    """6 x 6 Jacobian of the tool pose (position; base-frame rotation vector) at ``q_rad`` by forward
    differences; ``T_base_tcp`` is the tool pose at ``q_rad``."""
    J = np.empty((6, 6))
    h = 1e-7
    for i in range(6):
        dq = np.array(q_rad, dtype=float)
        dq[i] += h
        T_h = arm.fk(dq) @ T_flange_tcp
        M = T_h[:3, :3] @ T_base_tcp[:3, :3].T  # a rotation by h * (column i): its skew part is the rotation vector
        J[:3, i] = (T_h[:3, 3] - T_base_tcp[:3, 3]) / h
        J[3:, i] = np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]]) / (2.0 * h)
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
