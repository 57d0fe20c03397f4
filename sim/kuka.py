"""A simulated KUKA controller running RSI: a 6-axis arm that follows Cartesian corrections over UDP.

Like a real KR C4 with an RSI ``ETHERNET`` object, every interpolation cycle (``cycle_s``: 0.004 or 0.012)
it sends its state (``<Rob>``: actual tool pose, axis angles, digital outputs, ``IPOC``) to the sensor's
UDP address and waits, for at most one cycle, for the ``<Sen>`` reply with the same ``IPOC``. A reply's
``RKorr`` shifts the commanded tool pose (relative, base frame); its ``DiO`` sets the digital outputs
(output 1 drives the gripper). A late or missing reply is counted (``Delay``); after
``max_late_replies`` in a row the controller stops the motion and ends the RSI session, as the real one does.

The commanded pose becomes joint angles through the arm's kinematics: one damped least-squares step on a
numeric Jacobian per cycle, warm-started at the current angles, which is what a small per-cycle
correction needs; the damping keeps the wrist from spinning near its singularity (A5 near 0, common
when the gripper points straight down close to the robot). The joints then move within their speed and
acceleration limits and joint limits. The tool pose is computed once per move of the joints (the
Jacobian's differences aside): the cycle's report, correction and listeners all use it. The arm is
``app.robots.arm.kinematics.KR_ARM`` (KUKA KR 120 R2500 pro, a KR 100-class arm) with the two-finger gripper's
``T_flange_tcp``.

The controller drives the simulation's :class:`sim.world.SimClock`, one cycle at a time; at time scale 1
the cycle is the real one.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from app.core.problems import InputError
from app.robots.arm.rsi import (
    Correction,
    RobotState,
    apply_correction,
    decode_correction,
    encode_robot_state,
    output_on,
)
from sim.world import SimClock
from workers.gateway.control import pose_error

log = logging.getLogger(__name__)


class Arm(Protocol):
    """What the controller needs of an arm model (``app.robots.arm.kinematics.ArmModel`` provides it)."""

    joint_limits_rad: np.ndarray  # 6 x 2: lower, upper
    joint_speed_limits_rad_s: np.ndarray  # 6

    def fk(self, q_rad: np.ndarray) -> np.ndarray: ...


class ToolListener(Protocol):
    """The world around the robot: told where the tool is and when the gripper switches."""

    def tool_moved(self, T_base_tcp: np.ndarray) -> None: ...

    def gripper_switched(self, closed: bool, T_base_tcp: np.ndarray) -> None: ...


@dataclass
class ControllerConfig:
    """``cycle_s``: RSI cycle (4 or 12 ms); ``max_late_replies``: late replies in a row that stop the
    motion; ``joint_accel_rad_s2``: every axis's acceleration bound; ``ik_damping``: damping of the
    per-cycle least-squares step (near singularities)."""

    cycle_s: float = 0.012
    max_late_replies: int = 100
    joint_accel_rad_s2: float = 6.0
    ik_damping: float = 0.05


def _numeric_jacobian(arm: Arm, q: np.ndarray, T_flange_tcp: np.ndarray, T: np.ndarray) -> np.ndarray:
    """6 x 6 Jacobian of the tool pose (position; base-frame rotation vector) by forward differences."""
    J = np.empty((6, 6))
    h = 1e-7
    for i in range(6):
        dq = q.copy()
        dq[i] += h
        T_h = arm.fk(dq) @ T_flange_tcp
        M = T_h[:3, :3] @ T[:3, :3].T  # a rotation by h * (column i): its skew part is the rotation vector
        J[:3, i] = (T_h[:3, 3] - T[:3, 3]) / h
        J[3:, i] = np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]]) / (2.0 * h)
    return J


class SimulatedKukaController:
    """One simulated KUKA controller, its RSI session and its arm; the loop runs on a thread."""

    def __init__(
        self,
        arm: Arm,
        T_flange_tcp: np.ndarray,
        q0_rad: np.ndarray,
        sensor_address: tuple[str, int],
        clock: SimClock,
        config: ControllerConfig | None = None,
        listener: ToolListener | None = None,
    ) -> None:
        self.arm = arm
        self.T_flange_tcp = np.asarray(T_flange_tcp, dtype=float)
        self.config = config or ControllerConfig()
        self.clock = clock
        self.listener = listener
        self.sensor_address = sensor_address
        self._lock = threading.Lock()
        self.q = np.asarray(q0_rad, dtype=float).copy()  # sets the tool pose too
        self.qd = np.zeros(6)
        self.T_command = self.T_base_tcp()
        self.digital_outputs = {1: False}
        self.late_replies = 0
        self.late_in_a_row = 0
        self.cycles = 0
        self.fault: str | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def q(self) -> np.ndarray:
        """The axis angles (radians)."""
        return self._q

    @q.setter
    def q(self, q_rad: np.ndarray) -> None:
        self._q = q_rad
        self._T_base_tcp = self.arm.fk(q_rad) @ self.T_flange_tcp

    def T_base_tcp(self) -> np.ndarray:
        """The actual tool pose in the robot base frame (a copy of the one of the current angles)."""
        return self._T_base_tcp.copy()

    # ---- one cycle, without the network ------------------------------------------------------------
    def state(self, ipoc: int) -> RobotState:
        """What the controller reports this cycle."""
        with self._lock:
            return RobotState(ipoc, self.T_base_tcp(), tuple(self.q), dict(self.digital_outputs), self.late_replies)

    def receive(self, correction: Correction | None) -> None:
        """Apply this cycle's reply (None: late or missing) and advance the arm by one cycle; after a
        fault the arm no longer moves."""
        with self._lock:
            if self.fault is not None:
                return
            if correction is None:
                self.late_replies += 1
                self.late_in_a_row += 1
                if self.late_in_a_row >= self.config.max_late_replies:
                    self.fault = f"RSI stopped: {self.late_in_a_row} late replies in a row"
                    self.T_command = self.T_base_tcp()
                    self.qd[:] = 0.0
                    return
            else:
                self.late_in_a_row = 0
                self.T_command = apply_correction(self.T_command, correction)
                self._switch_gripper(output_on(correction.digital_outputs, 1))
            self._move_joints()
            self.cycles += 1
            if self.listener is not None:
                self.listener.tool_moved(self.T_base_tcp())

    def _switch_gripper(self, closed: bool) -> None:
        if closed != self.digital_outputs[1]:
            self.digital_outputs[1] = closed
            if self.listener is not None:
                self.listener.gripper_switched(closed, self.T_base_tcp())

    def _move_joints(self) -> None:
        """One damped least-squares step toward the commanded pose, bounded by the joint limits."""
        dt = self.config.cycle_s
        T = self._T_base_tcp
        e_p, e_r = pose_error(self.T_command, T)
        error = np.concatenate([e_p, e_r])
        if np.linalg.norm(error) > 1e-9:
            J = _numeric_jacobian(self.arm, self.q, self.T_flange_tcp, T)
            lam2 = self.config.ik_damping**2
            q_goal = self.q + J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), error)
        else:
            q_goal = self.q
        limits = np.asarray(self.arm.joint_limits_rad, dtype=float)
        q_goal = np.clip(q_goal, limits[:, 0], limits[:, 1])
        v_max = np.asarray(self.arm.joint_speed_limits_rad_s, dtype=float)
        a_max = self.config.joint_accel_rad_s2
        e = q_goal - self.q
        v_wanted = np.sign(e) * np.minimum.reduce([v_max, np.sqrt(2.0 * a_max * np.abs(e)), np.abs(e) / dt])
        self.qd = self.qd + np.clip(v_wanted - self.qd, -a_max * dt, a_max * dt)
        self.q = np.clip(self.q + self.qd * dt, limits[:, 0], limits[:, 1])

    # ---- the RSI session over UDP ------------------------------------------------------------------
    def run(self) -> None:
        """One datagram pair per cycle with the sensor until :meth:`close`; the cycles (and simulated
        time) go on after a fault, without datagrams, until the session is started again."""
        cycle = self.config.cycle_s
        k = math.ceil(self.clock.now_s() / cycle)
        while not self._stop.is_set():
            k += 1
            self.clock.advance_to(k * cycle)
            if self.fault is not None:
                continue
            ipoc = round(k * cycle * 1000.0)
            self._sock.sendto(encode_robot_state(self.state(ipoc)), self.sensor_address)
            self.receive(self._await_reply(ipoc, self.clock.wall_duration_s(cycle)))

    def _await_reply(self, ipoc: int, wait_s: float) -> Correction | None:
        """The reply for ``ipoc`` if it comes within ``wait_s`` wall seconds (stale or bad ones dropped)."""
        deadline = self.clock.wall_now_s() + wait_s
        while True:
            remaining = deadline - self.clock.wall_now_s()
            if remaining <= 0:
                return None
            self._sock.settimeout(remaining)
            try:
                datagram = self._sock.recv(65536)
            except (TimeoutError, BlockingIOError):
                return None
            try:
                correction = decode_correction(datagram)
            except InputError as exc:
                log.warning("RSI reply refused: %s", exc)
                continue
            if correction.ipoc == ipoc:
                return correction

    def start(self) -> SimulatedKukaController:
        """Start (or, after a fault, restart) the RSI session; the loop runs on a daemon thread."""
        with self._lock:
            self.fault = None
            self.late_in_a_row = 0
            self.T_command = self.T_base_tcp()
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self.run, name="sim-kuka-rsi", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """End the RSI session (the arm stays where it is)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        """End the session and release the socket."""
        self.stop()
        self._sock.close()
