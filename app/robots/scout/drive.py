"""The Scout 2.0's skid-steer base as a differential drive: its body, its limits and how it moves.

The Scout 2.0 (Ilyas et al. 2021, III-B: four 200 W hub motors, zero turning radius, 6 km/h) steers by
driving its left and right wheel pairs at different speeds. Seen from above it is a differential drive
whose effective track is wider than the wheels' (the wheels slip sideways when it turns). Its numbers are
AgileX's (user manual v1.2.8, as in their ``scout_params.hpp``): 930 x 699 mm body, 498 mm wheel base,
583 mm track, 165 mm wheels, 1.5 m/s and 0.785 rad/s. AgileX gives no acceleration limits; 1 m/s^2 and
2 rad/s^2 are what ROS navigation stacks for robots of its class are tuned to, and this module takes them.

A pose here is ``(x_m, y_m, yaw_rad)`` of the base frame (x forward, y left, z up) in the plane of the
frame it is given in (``building`` for the truth, ``odom`` for wheel odometry).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class Pose2D(NamedTuple):
    """A planar pose: position in metres, heading in radians (counter-clockwise from x)."""

    x_m: float
    y_m: float
    yaw_rad: float


def wrap_angle_rad(angle_rad: float) -> float:
    """``angle_rad`` folded into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class ScoutBody:
    """The robot's size and limits. ``length_m``/``width_m``: the footprint, a rectangle centred on the
    base frame; ``wheel_base_m``: front to rear axle; ``track_m``: left to right wheel centres;
    ``slip_track_factor``: the skid-steer effective track over ``track_m`` (how much farther the wheels
    must roll to turn than an ideal differential drive's); speeds and accelerations bound the base's
    forward and yaw motion (each on its own, as the Scout's controller clamps them)."""

    length_m: float = 0.930
    width_m: float = 0.699
    height_m: float = 0.348
    wheel_base_m: float = 0.498
    track_m: float = 0.583
    wheel_radius_m: float = 0.165
    slip_track_factor: float = 1.5
    max_linear_speed_m_s: float = 1.5
    max_angular_speed_rad_s: float = 0.7853
    max_linear_accel_m_s2: float = 1.0
    max_angular_accel_rad_s2: float = 2.0

    @property
    def effective_track_m(self) -> float:
        """The track of the differential drive that turns like this skid-steer base."""
        return self.track_m * self.slip_track_factor

    @property
    def inscribed_radius_m(self) -> float:
        """Radius of the largest circle inside the footprint: the inflation that keeps the base's sides clear."""
        return min(self.length_m, self.width_m) / 2.0

    @property
    def circumscribed_radius_m(self) -> float:
        """Radius of the smallest circle around the footprint: what the corners sweep turning in place."""
        return math.hypot(self.length_m, self.width_m) / 2.0

    def footprint_xy(self, pose: Pose2D, per_side: int = 8) -> np.ndarray:
        """Points on the footprint's outline at ``pose`` (``4 * per_side`` x 2, metres): corners and edges."""
        half_l, half_w = self.length_m / 2.0, self.width_m / 2.0
        s = np.linspace(-1.0, 1.0, per_side, endpoint=False)
        local = np.concatenate(
            [
                np.stack([s * half_l, np.full_like(s, -half_w)], 1),
                np.stack([np.full_like(s, half_l), s * half_w], 1),
                np.stack([-s * half_l, np.full_like(s, half_w)], 1),
                np.stack([np.full_like(s, -half_l), -s * half_w], 1),
            ]
        )
        c, si = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        return local @ np.array([[c, si], [-si, c]]) + np.array([pose.x_m, pose.y_m])

    def clamp(self, linear_m_s: float, angular_rad_s: float) -> tuple[float, float]:
        """A velocity command bounded by the base's speed limits."""
        v_max, w_max = self.max_linear_speed_m_s, self.max_angular_speed_rad_s
        return float(np.clip(linear_m_s, -v_max, v_max)), float(np.clip(angular_rad_s, -w_max, w_max))

    def accelerate(
        self, velocity: tuple[float, float], command: tuple[float, float], dt_s: float
    ) -> tuple[float, float]:
        """The velocity ``(v_m_s, w_rad_s)`` after ``dt_s`` of driving from ``velocity`` toward the
        (clamped) ``command`` as fast as the acceleration limits allow."""
        v_cmd, w_cmd = self.clamp(*command)
        dv_max, dw_max = self.max_linear_accel_m_s2 * dt_s, self.max_angular_accel_rad_s2 * dt_s
        v = velocity[0] + float(np.clip(v_cmd - velocity[0], -dv_max, dv_max))
        w = velocity[1] + float(np.clip(w_cmd - velocity[1], -dw_max, dw_max))
        return v, w

    def wheel_speeds(self, linear_m_s: float, angular_rad_s: float) -> tuple[float, float]:
        """Left and right wheel surface speeds (m/s) that drive the base at ``(v, w)``."""
        half = angular_rad_s * self.effective_track_m / 2.0
        return linear_m_s - half, linear_m_s + half

    def body_velocity(self, left_m_s: float, right_m_s: float) -> tuple[float, float]:
        """The base's ``(v, w)`` from its wheel speeds (the inverse of :meth:`wheel_speeds`)."""
        return (left_m_s + right_m_s) / 2.0, (right_m_s - left_m_s) / self.effective_track_m


SCOUT_2 = ScoutBody()
"""The AgileX Scout 2.0 of the paper."""


def integrate_arc(pose: Pose2D, linear_m_s: float, angular_rad_s: float, dt_s: float) -> Pose2D:
    """Where a differential drive at constant ``(v, w)`` for ``dt_s`` takes ``pose``: exactly, along the
    circular arc (a straight line when ``w`` is zero)."""
    x, y, yaw = pose
    dyaw = angular_rad_s * dt_s
    if abs(dyaw) < 1e-9:
        # sin(dyaw)/dyaw -> 1: the chord along the mean heading
        dx, dy = linear_m_s * dt_s * math.cos(yaw + dyaw / 2.0), linear_m_s * dt_s * math.sin(yaw + dyaw / 2.0)
    else:
        radius = linear_m_s / angular_rad_s
        dx = radius * (math.sin(yaw + dyaw) - math.sin(yaw))
        dy = -radius * (math.cos(yaw + dyaw) - math.cos(yaw))
    return Pose2D(x + dx, y + dy, wrap_angle_rad(yaw + dyaw))


def T_from_pose(pose: Pose2D, z_m: float = 0.0) -> np.ndarray:
    """The 4x4 ``T_frame_base`` of a planar pose (base z up, at height ``z_m``)."""
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = (pose.x_m, pose.y_m, z_m)
    return T
