"""A simulated KUKA KR C4 controller running RSI: a 6-axis arm that follows a sensor's corrections over UDP.

Like a real KR C4 with an RSI ``ETHERNET`` object, every interpolation cycle (``cycle_s``: 0.004 or 0.012)
it sends its state (``<Rob>``: actual tool pose and axes, the path's setpoint ``RSol``/``ASPos``, digital
outputs, ``Delay``, ``IPOC``) to the sensor's UDP address and takes the ``<Sen>`` reply with the same
``IPOC`` that arrives before the next cycle starts. The cycle is a fixed clock: cycle ``k`` starts at
``k * cycle_s`` whatever the sensor does, so a late reply never stretches a cycle and the clock never
catches up in bursts; ``max_late_replies`` (the ETHERNET object's ``Timeout``, 100) missed in a row stop
RSI after exactly that many cycles.

The RSI configuration (:class:`ControllerConfig`) chooses the correction: ``RKorr`` shifts the commanded
tool pose (relative, base frame; ``RSI_ON(#RELATIVE)``), ``AK`` sets each axis's correction from the
setpoint ``ASPos``, the axes where the session started (``RSI_ON(#ABSOLUTE)``, as both public peers
configure it). On a missed reply the correction is zero, or with ``holdon`` the last one repeated (the
``HOLDON="1"`` of the configuration's receive elements); in absolute mode a zero correction means back to
``ASPos``, which the step limit below refuses once the arm has moved. A reply's ``DiO`` sets the digital
outputs (output 1 drives the gripper).

RSI stops, the arm braking to a halt, on ``max_late_replies`` late replies in a row, on a correction
larger than the configured limit per cycle (``max_step_m``/``max_step_deg``: translation and rotation of
an ``RKorr``, or the change of any axis's ``AK``), or on the sensor's ``Stop``. It stays stopped with the
reason in :attr:`SimulatedKukaController.fault` until it is restarted (:meth:`SimulatedKukaController.rsi_on`:
the operator starts the RSI program again), which begins a new session: the late-reply count from 0, the
setpoint where the arm stands.

The commanded pose becomes joint angles through the arm's kinematics
(``app.robots.arm.axis_step.follow_pose``: an adaptively damped least-squares step per cycle,
warm-started at the current angles; near the wrist singularity taken in the wrist's tilt coordinates, A4
turning toward the tilt's direction, A6 against it); the joints then move within their speed and
acceleration limits and joint limits. When the axes lag, the commanded pose runs no further ahead of the
tool than ``max_lead_m`` and ``max_lead_deg`` (the path slows, as a KR C4 slows the tool at a singularity),
and while A4 still turns toward a tilt the step asks for, the command is where the step's axes put the
tool (the path waits for the wrist), so corrections do not pile up for the arm to chase. The tool pose is
computed once per move of the joints: the cycle's report, correction and listeners all use it. The arm is
``app.robots.arm.kinematics.KR_ARM`` (KUKA KR 120 R2500 pro, a KR 100-class arm) with the two-finger
gripper's ``T_flange_tcp``.

The controller drives the simulation's :class:`sim.world.SimClock`, one cycle at a time; at time scale 1
the cycle is the real one.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import threading
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from app.core.problems import InputError
from app.robots.arm.axis_step import follow_pose
from app.robots.arm.rsi import (
    RSI_RESTART,
    Correction,
    CorrectionMode,
    RobotState,
    apply_correction,
    decode_correction,
    encode_robot_state,
    output_on,
)
from workers.gateway.control import pose_error, rotation_matrix

log = logging.getLogger(__name__)


def _trace_zyx(a_deg: float, b_deg: float, c_deg: float) -> float:
    """The trace of the rotation of KUKA angles A, B, C (Z-Y'-X''), in closed form (once a cycle)."""
    a, b, c = math.radians(a_deg), math.radians(b_deg), math.radians(c_deg)
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return ca * cb + (sa * sb * sc + ca * cc) + cb * cc


class Arm(Protocol):
    """What the controller needs of an arm model (``app.robots.arm.kinematics.ArmModel`` provides it)."""

    joint_limits_rad: np.ndarray  # 6 x 2: lower, upper
    joint_speed_limits_rad_s: np.ndarray  # 6

    def fk(self, q_rad: np.ndarray) -> np.ndarray: ...

    def ik(self, T_base_flange: np.ndarray, q_seed_rad: np.ndarray | None = None) -> np.ndarray | None: ...


class ToolListener(Protocol):
    """The world around the robot: told where the tool is and when the gripper switches."""

    def tool_moved(self, T_base_tcp: np.ndarray) -> None: ...

    def gripper_switched(self, closed: bool, T_base_tcp: np.ndarray) -> None: ...


class CycleClock(Protocol):
    """The clock the controller paces its cycles by (``sim.world.SimClock``; tests give a simulated one)."""

    def now_s(self) -> float: ...

    def advance_to(self, t_s: float, max_lag_s: float) -> None: ...

    def wall_now_s(self) -> float: ...

    def wall_time_s(self, t_s: float) -> float: ...


class RsiLink(Protocol):
    """The controller's side of the RSI network: one datagram out, replies in until a wall-clock deadline."""

    def send(self, datagram: bytes) -> None: ...

    def receive(self, timeout_s: float) -> bytes | None: ...

    def close(self) -> None: ...


class UdpLink:
    """RSI over UDP to the sensor at ``sensor_address``, from a free port on the loopback."""

    def __init__(self, sensor_address: tuple[str, int]) -> None:
        self.sensor_address = sensor_address
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))

    def send(self, datagram: bytes) -> None:
        self._sock.sendto(datagram, self.sensor_address)

    def receive(self, timeout_s: float) -> bytes | None:
        """The next datagram within ``timeout_s`` wall seconds, or None."""
        self._sock.settimeout(timeout_s)
        try:
            return self._sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            return None

    def close(self) -> None:
        self._sock.close()


@dataclass
class ControllerConfig:
    """The controller's RSI configuration.

                ``cycle_s``: RSI cycle (4 or 12 ms); ``max_late_replies``: late replies in a row that stop RSI (the
                ETHERNET object's ``Timeout``); ``correction_mode``: ``RKorr`` or ``AK``; ``holdon``: a missed reply
                repeats the last correction (else zero); ``max_step_m``/``max_step_deg``: the largest correction per
                cycle (an ``RKorr``'s translation and rotation; the change of an ``AK`` axis), larger ones stop RSI
                (by default 24 mm and 3 degrees, 2 m/s and 250 deg/s at 12 ms); ``joint_accel_rad_s2``: every axis's
                acceleration bound; ``ik_damping``: the largest damping of the fallback least-squares step (near a
            singularity, for a command beyond the joint limits); ``wrist_turn_deg_s``: how fast A4 turns against A6
        near the wrist singularity to bring A5's axis round to a tilt the tool lacks; ``max_lead_m``/``max_lead_deg``:
    how far the commanded pose may run ahead of the tool when the axes lag (the path slows there, as a KR C4
    slows the tool at a singularity, instead of piling up corrections the arm then chases).
    """

    cycle_s: float = 0.012
    max_late_replies: int = 100
    correction_mode: CorrectionMode = CorrectionMode.cartesian
    holdon: bool = False
    max_step_m: float = 0.024
    max_step_deg: float = 3.0
    joint_accel_rad_s2: float = 6.0
    ik_damping: float = 0.05
    wrist_turn_deg_s: float = 120.0
    max_lead_m: float = 0.05
    max_lead_deg: float = 5.0


class SimulatedKukaController:
    """One simulated KUKA controller, its RSI session and its arm; the loop runs on a thread."""

    def __init__(
        self,
        arm: Arm,
        T_flange_tcp: np.ndarray,
        q0_rad: np.ndarray,
        sensor_address: tuple[str, int],
        clock: CycleClock,
        config: ControllerConfig | None = None,
        listener: ToolListener | None = None,
        link: RsiLink | None = None,
    ) -> None:
        """``link``: the network (by default UDP to ``sensor_address``)."""
        self.arm = arm
        self.T_flange_tcp = np.asarray(T_flange_tcp, dtype=float)
        self.config = config or ControllerConfig()
        self.clock = clock
        self.listener = listener
        self.link = link or UdpLink(sensor_address)
        self._lock = threading.Lock()
        self.q = np.asarray(q0_rad, dtype=float).copy()  # sets the tool pose too
        self.qd = np.zeros(6)
        self.digital_outputs = {1: False}
        self.cycles = 0
        self._new_session()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _new_session(self) -> None:
        """RSI switched on where the arm stands: setpoint there, no correction, nothing late."""
        self.T_command = self.T_base_tcp()
        self.q_setpoint = self.q.copy()  # ASPos
        self.T_setpoint = self.T_base_tcp()  # RSol
        self.axis_correction = np.zeros(6)  # the AK applied last
        self._last_correction: Correction | None = None
        self.late_replies = 0
        self.late_in_a_row = 0
        self.fault: str | None = None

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
            return RobotState(
                ipoc,
                self.T_base_tcp(),
                tuple(self.q),
                dict(self.digital_outputs),
                self.late_replies,
                T_base_setpoint=self.T_setpoint.copy(),
                setpoint_axes_rad=tuple(self.q_setpoint),
            )

    def receive(self, correction: Correction | None) -> None:
        """Apply this cycle's reply (None: late, missing or without the configured correction) and advance
        the arm by one cycle; once RSI has stopped the arm no longer moves."""
        with self._lock:
            if self.fault is not None:
                return
            if correction is not None and correction.mode != self.config.correction_mode:
                log.warning("RSI reply without the configured %s correction: not used", self.config.correction_mode)
                correction = None
            if correction is None:
                self.late_replies += 1
                self.late_in_a_row += 1
                if self.late_in_a_row >= self.config.max_late_replies:
                    self._stop_rsi(f"RSI stopped: {self.late_in_a_row} late replies in a row")
                    return
                correction = self._missed_reply_correction()
            else:
                self.late_in_a_row = 0
                if correction.stop:
                    self._stop_rsi("RSI stopped by the sensor")
                    return
            too_large = self._too_large(correction)
            if too_large is not None:
                self._stop_rsi(f"RSI stopped: {too_large}")
                return
            self._last_correction = correction
            if correction.digital_outputs is not None:
                self._switch_gripper(output_on(correction.digital_outputs, 1))
            self._move_joints(self._axis_goal(correction))
            self.cycles += 1
            if self.listener is not None:
                self.listener.tool_moved(self.T_base_tcp())

    def _missed_reply_correction(self) -> Correction:
        """What a missed reply leaves: the last correction with HOLDON, else zero (outputs unchanged)."""
        last = self._last_correction
        if self.config.holdon and last is not None:
            return Correction(last.ipoc, last.translation_m, last.rotation_deg, None, last.axis_correction_rad)
        if self.config.correction_mode == CorrectionMode.joint:
            return Correction(0, digital_outputs=None, axis_correction_rad=(0.0,) * 6)
        return Correction(0, digital_outputs=None)

    def _too_large(self, correction: Correction) -> str | None:
        """Why ``correction`` is over the configured limit per cycle (None: it is not)."""
        limit_m, limit_deg = self.config.max_step_m, self.config.max_step_deg
        if correction.axis_correction_rad is not None:
            change_deg = np.degrees(np.abs(np.asarray(correction.axis_correction_rad) - self.axis_correction))
            axis = int(np.argmax(change_deg))
            if change_deg[axis] > limit_deg:
                return (
                    f"A{axis + 1} correction changed by {change_deg[axis]:.3f} deg in one cycle (limit {limit_deg} deg)"
                )
            return None
        step_m = float(np.linalg.norm(correction.translation_m))
        if step_m > limit_m:
            return f"correction of {step_m * 1000:.1f} mm in one cycle (limit {limit_m * 1000:.1f} mm)"
        turn_deg = math.degrees(math.acos(max(-1.0, min(1.0, (_trace_zyx(*correction.rotation_deg) - 1.0) / 2.0))))
        if turn_deg > limit_deg:
            return f"correction of {turn_deg:.3f} deg in one cycle (limit {limit_deg} deg)"
        return None

    def _axis_goal(self, correction: Correction) -> np.ndarray:
        """The axes the controller commands this cycle after ``correction``."""
        if correction.axis_correction_rad is not None:
            self.axis_correction = np.asarray(correction.axis_correction_rad, dtype=float)
            return self.q_setpoint + self.axis_correction
        self.T_command = apply_correction(self.T_command, correction)
        e_p, e_r = pose_error(self.T_command, self._T_base_tcp)
        share = min(
            1.0,
            self.config.max_lead_m / max(float(np.linalg.norm(e_p)), 1e-12),
            math.radians(self.config.max_lead_deg) / max(float(np.linalg.norm(e_r)), 1e-12),
        )
        if share < 1.0:  # the axes lag: the path slows, its command no further ahead than the lead
            e_p, e_r = e_p * share, e_r * share
            self.T_command = self._T_base_tcp.copy()
            self.T_command[:3, :3] = rotation_matrix(e_r) @ self.T_command[:3, :3]
            self.T_command[:3, 3] += e_p
        goal = follow_pose(
            self.arm,
            self.q,
            self.T_flange_tcp,
            self._T_base_tcp,
            np.concatenate([e_p, e_r]),
            self.config.ik_damping,
            self._wrist_turn_lead_rad(),
        )
        if goal.wrist_lags:  # the path waits for the wrist: what the axes cannot make this cycle is not commanded
            self.T_command = self.arm.fk(goal.q_rad) @ self.T_flange_tcp
        return goal.q_rad

    def _wrist_turn_lead_rad(self) -> float:
        """How far A4's goal may lead A4 at the wrist singularity: as far as turns it at ``wrist_turn_deg_s``
        within its acceleration bound (the distance it brakes in, and a cycle's turn)."""
        speed = math.radians(self.config.wrist_turn_deg_s)
        return speed**2 / (2.0 * self.config.joint_accel_rad_s2) + speed * self.config.cycle_s

    def _stop_rsi(self, reason: str) -> None:
        log.warning("%s", reason)
        self.fault = reason
        self.T_command = self.T_base_tcp()
        self.qd[:] = 0.0

    def _switch_gripper(self, closed: bool) -> None:
        if closed != self.digital_outputs[1]:
            self.digital_outputs[1] = closed
            if self.listener is not None:
                self.listener.gripper_switched(closed, self.T_base_tcp())

    def _move_joints(self, q_goal: np.ndarray) -> None:
        """One cycle of the axes toward ``q_goal``, bounded by the joint speed, acceleration and limits."""
        dt = self.config.cycle_s
        limits = np.asarray(self.arm.joint_limits_rad, dtype=float)
        q_goal = np.clip(q_goal, limits[:, 0], limits[:, 1])
        v_max = np.asarray(self.arm.joint_speed_limits_rad_s, dtype=float)
        a_max = self.config.joint_accel_rad_s2
        e = q_goal - self.q
        v_wanted = np.sign(e) * np.minimum.reduce([v_max, np.sqrt(2.0 * a_max * np.abs(e)), np.abs(e) / dt])
        self.qd = self.qd + np.clip(v_wanted - self.qd, -a_max * dt, a_max * dt)
        self.q = np.clip(self.q + self.qd * dt, limits[:, 0], limits[:, 1])

    # ---- the RSI session over the network ----------------------------------------------------------
    def run(self, max_cycles: int | None = None) -> None:
        """One datagram pair per cycle with the sensor until :meth:`close`. Cycle ``k`` starts at
        ``k * cycle_s`` and its reply is due by the start of cycle ``k + 1``. Faster than real time the
        sensor still gets half a real cycle of wall time after the datagram to reply (simulated time
        slows while it waits), and a host more than half a cycle behind slows simulated time rather than
        skip or bunch cycles: the cycles, IPOCs and timeouts are the same at any time scale and load, and
        at full pace a cycle never lasts longer than the cycle because its sensor was late. After RSI stopped the
        cycles (and simulated time) go on, without datagrams, until the session is started again.
        ``max_cycles``: end after that many cycles (a session on a test's clock)."""
        cycle = self.config.cycle_s
        half_cycle_wall_s = (self.clock.wall_time_s(cycle) - self.clock.wall_time_s(0.0)) / 2.0
        k = math.ceil(self.clock.now_s() / cycle)
        last = None if max_cycles is None else k + max_cycles
        while not self._stop.is_set() and (last is None or k < last):
            k += 1
            self.clock.advance_to(k * cycle, max_lag_s=half_cycle_wall_s)
            if self.fault is not None:
                continue
            ipoc = round(k * cycle * 1000.0)
            self.link.send(encode_robot_state(self.state(ipoc)))
            deadline_wall_s = max(self.clock.wall_time_s((k + 1) * cycle), self.clock.wall_now_s() + cycle / 2.0)
            self.receive(self._await_reply(ipoc, deadline_wall_s))

    def _await_reply(self, ipoc: int, deadline_wall_s: float) -> Correction | None:
        """The reply for ``ipoc`` if it comes by ``deadline_wall_s`` (stale or bad ones dropped)."""
        while True:
            remaining = deadline_wall_s - self.clock.wall_now_s()
            if remaining <= 0:
                return None
            datagram = self.link.receive(remaining)
            if datagram is None:
                return None
            try:
                correction = decode_correction(datagram)
            except InputError as exc:
                log.warning("RSI reply refused: %s", exc)
                continue
            if correction.ipoc == ipoc:
                return correction

    def rsi_on(self) -> None:
        """Switch RSI on, or on again after it stopped (the operator's act; it never restarts by itself): a
        new session where the arm stands, nothing late, no fault."""
        with self._lock:
            self._new_session()

    def start(self) -> SimulatedKukaController:
        """:meth:`rsi_on`, with the loop (:meth:`run`) on a daemon thread."""
        self.rsi_on()
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self.run, name="sim-kuka-rsi", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """End the loop (the arm stays where it is)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        """End the loop and release the network."""
        self.stop()
        self.link.close()


def obey_operator(controller: SimulatedKukaController, line: str) -> str:
    """What the operator's line (``restart``) does to ``controller``, said in a sentence."""
    if line.strip().lower() != "restart":
        return f"unknown operator command {line.strip()!r}: restart starts RSI again"
    was = controller.fault
    controller.rsi_on()
    return "RSI restarted" + (f" after: {was}" if was else " (it was running)")


async def obey_restarts(
    broker: Any, topic: str, controller: SimulatedKukaController, subscribed: asyncio.Event | None = None
) -> None:
    """Restart RSI on every ``rsi_restart`` on ``topic`` (``app.robots.arm.rsi.controller_topic``: the API's
    ``POST /api/v1/robots/{id}/rsi/restart``) until cancelled; ``subscribed`` is set once it listens."""
    async with broker.subscribe(topic) as messages:
        if subscribed is not None:
            subscribed.set()
        async for message in messages:
            if message.get("action") == RSI_RESTART:
                said = obey_operator(controller, "restart")
                log.warning("RSI restart by token %s: %s", message.get("token_id"), said)
            else:
                log.warning("ignored controller message %r", message)
