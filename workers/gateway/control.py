"""The gateway's motion control, pure: the first paper's 6-DOF PID that drives the tool to a commanded pose.

Every RSI cycle the gateway knows the actual tool pose ``T_base_tcp`` and a target; :class:`PosePid` turns
the pose error (position in the base frame, rotation as a base-frame rotation vector) into a tool twist,
bounded by linear and angular speed and acceleration limits and slowed so it can stop within the
remaining distance; the gateway sends the twist times the cycle as the RSI correction. A move is complete
when the tool is within the completion tolerance (0.5 mm and 0.1 degrees by default).
:class:`MotionLimits` also says which targets and speeds a command may ask for at all (workspace box);
:class:`ObeyedLatch` which emergency stop or release the gateway obeys, of those it hears.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.core.problems import InputError, InputProblem


@dataclass(frozen=True)
class MotionLimits:
    """What the gateway lets a robot do.

    ``workspace_min_m``/``workspace_max_m``: the box in the robot base frame the tool point must stay in;
    ``max_linear_speed_m_s``/``max_angular_speed_deg_s``: tool speed bounds (a command asking for more is
    refused); ``max_linear_accel_m_s2``/``max_angular_accel_deg_s2``: how fast the twist may change;
    ``position_tolerance_m``/``angle_tolerance_deg``: when a move counts as complete.
    """

    workspace_min_m: tuple[float, float, float] = (-2.5, -2.5, -0.5)
    workspace_max_m: tuple[float, float, float] = (2.5, 2.5, 2.5)
    max_linear_speed_m_s: float = 1.0
    max_angular_speed_deg_s: float = 90.0
    max_linear_accel_m_s2: float = 2.0
    max_angular_accel_deg_s2: float = 180.0
    position_tolerance_m: float = 0.0005
    angle_tolerance_deg: float = 0.1

    def check_target(self, T_base_tcp: np.ndarray, speed_m_s: float | None = None) -> None:
        """Raise :class:`InputError` when a move to ``T_base_tcp`` at ``speed_m_s`` is not allowed."""
        problems = []
        p = np.asarray(T_base_tcp, dtype=float)[:3, 3]
        if not np.all(np.isfinite(T_base_tcp)):
            problems.append(InputProblem("target pose is not finite", ("T_base_tcp",)))
        else:
            for axis, value, lo, hi in zip("xyz", p, self.workspace_min_m, self.workspace_max_m, strict=True):
                if not lo <= value <= hi:
                    problems.append(
                        InputProblem(f"{axis} = {value:.4f} m is outside the workspace [{lo}, {hi}] m", (axis,))
                    )
        if speed_m_s is not None and not 0.0 < speed_m_s <= self.max_linear_speed_m_s:
            problems.append(
                InputProblem(f"speed {speed_m_s} m/s is outside (0, {self.max_linear_speed_m_s}] m/s", ("speed_m_s",))
            )
        if problems:
            raise InputError("Motion command refused", problems)


@dataclass
class ObeyedLatch:
    """The event of its robot's emergency-stop latch (``app.robots.estop_latch``) a gateway obeys now.

    The gateway learns the latch twice over: from the database (when it starts, and again now and then)
    and from the control topic. The two may arrive in any order, so it obeys an event only when it is
    newer than the one it obeys (a higher ``event_id``); a message that names no event is obeyed as it
    comes. ``event_id`` -1: none obeyed yet.
    """

    event_id: int = -1

    def take(self, event_id: int | None) -> bool:
        """Whether to obey a message carrying latch event ``event_id`` (then it is the one obeyed)."""
        if event_id is None:
            return True
        if event_id <= self.event_id:
            return False
        self.event_id = event_id
        return True


@dataclass(frozen=True)
class PidGains:
    """Gains of the pose PID, per unit of error: ``kp`` in 1/s, ``ki`` in 1/s^2, ``kd`` unitless.

    ``integral_zone_m``/``integral_zone_deg``: the integral only accumulates this close to the target,
    so a long move does not wind it up.
    """

    kp: float = 8.0
    ki: float = 2.0
    kd: float = 0.02
    integral_zone_m: float = 0.005
    integral_zone_deg: float = 0.5


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector (axis times angle, radians) of the rotation matrix ``R``: through its unit
    quaternion (Shepperd's choice of the largest component, so it holds up to half a turn), in closed form
    (the controller and the gateway take one every RSI cycle: scipy's ``Rotation`` costs ten times as much)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    trace = r00 + r11 + r22
    if trace >= max(r00, r11, r22):
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        w, x, y, z = s / 4.0, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        w, x, y, z = (r21 - r12) / s, s / 4.0, (r01 + r10) / s, (r02 + r20) / s
    elif r11 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r11 - r00 - r22, 0.0))
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, s / 4.0, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + r22 - r00 - r11, 0.0))
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, s / 4.0
    if w < 0.0:  # the same rotation, the short way round
        w, x, y, z = -w, -x, -y, -z
    sine = math.sqrt(x * x + y * y + z * z)
    if sine < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    angle = 2.0 * math.atan2(sine, w)
    return np.array([x, y, z]) * (angle / sine)


def rotation_matrix(rotation_vector_rad: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (radians): Rodrigues' formula, in closed form."""
    x, y, z = (float(v) for v in rotation_vector_rad)
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return np.array([[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]])
    x, y, z = x / angle, y / angle, z / angle
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return np.array(
        [
            [c + t * x * x, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, c + t * y * y, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, c + t * z * z],
        ]
    )


def pose_error(T_target: np.ndarray, T_actual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (metres) and rotation error (base-frame rotation vector, radians) of a pose."""
    e_p = T_target[:3, 3] - T_actual[:3, 3]
    return e_p, rotation_vector(T_target[:3, :3] @ T_actual[:3, :3].T)


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= limit else v * (limit / n)


@dataclass
class PosePid:
    """6-DOF PID from the tool pose error to a base-frame tool twist ``(v_m_s, w_rad_s)``."""

    limits: MotionLimits = field(default_factory=MotionLimits)
    gains: PidGains = field(default_factory=PidGains)
    speed_m_s: float | None = None
    _integral: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _last_error: np.ndarray | None = None
    _last_twist: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def reset(self) -> None:
        """Forget integral, derivative and the last twist (a new move starts from rest)."""
        self._integral = np.zeros(6)
        self._last_error = None
        self._last_twist = np.zeros(6)

    def within_tolerance(self, e_p: np.ndarray, e_r: np.ndarray) -> bool:
        """True when the tool's :func:`pose_error` is within the completion tolerance of the target."""
        return bool(
            np.linalg.norm(e_p) <= self.limits.position_tolerance_m
            and math.degrees(np.linalg.norm(e_r)) <= self.limits.angle_tolerance_deg
        )

    def twist(self, e_p: np.ndarray, e_r: np.ndarray, dt_s: float) -> np.ndarray:
        """The bounded twist ``[vx, vy, vz, wx, wy, wz]`` (m/s, rad/s) for this cycle, from the tool's
        :func:`pose_error` to its target."""
        error = np.concatenate([e_p, e_r])
        g, lim = self.gains, self.limits
        near = np.linalg.norm(e_p) < g.integral_zone_m and np.linalg.norm(e_r) < math.radians(g.integral_zone_deg)
        self._integral = self._integral + error * dt_s if near else np.zeros(6)
        derivative = np.zeros(6) if self._last_error is None else (error - self._last_error) / dt_s
        self._last_error = error
        raw = g.kp * error + g.ki * self._integral + g.kd * derivative

        v_max = min(self.speed_m_s or lim.max_linear_speed_m_s, lim.max_linear_speed_m_s)
        w_max = math.radians(lim.max_angular_speed_deg_s)
        a_lin, a_ang = lim.max_linear_accel_m_s2, math.radians(lim.max_angular_accel_deg_s2)
        # Slow down in time: never faster than what the acceleration limit can stop within the error left.
        v_stop = math.sqrt(2.0 * a_lin * float(np.linalg.norm(e_p)))
        w_stop = math.sqrt(2.0 * a_ang * float(np.linalg.norm(e_r)))
        v = _clip_norm(raw[:3], min(v_max, max(v_stop, g.kp * lim.position_tolerance_m)))
        w = _clip_norm(raw[3:], min(w_max, max(w_stop, g.kp * math.radians(lim.angle_tolerance_deg))))
        # Acceleration bound on the change of twist.
        v = self._last_twist[:3] + _clip_norm(v - self._last_twist[:3], a_lin * dt_s)
        w = self._last_twist[3:] + _clip_norm(w - self._last_twist[3:], a_ang * dt_s)
        self._last_twist = np.concatenate([v, w])
        return self._last_twist.copy()
