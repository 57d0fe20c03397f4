"""The robot gateway's KUKA side: the RSI sensor loop that drives the arm to commanded poses.

The gateway is the only thing that talks to a robot. It listens on a UDP port as the RSI "sensor": for
each ``<Rob>`` datagram the controller sends (every 4 or 12 ms) it answers at once with a ``<Sen>`` that
echoes the ``IPOC`` and carries the cycle's correction from :class:`PosePid`, plus the gripper's digital
output. The correction is the one the controller's RSI configuration reads (``GatewayConfig.correction_mode``):
a Cartesian ``RKorr`` step, or axis corrections ``AK`` from the setpoint ``ASPos`` (absolute, as the public
peers configure RSI), the PID's step turned into axis steps by the arm model's damped least squares. In
joint mode the tool pose is the arm model's forward kinematics of the reported axes (``AIPos``), so a
controller that reports no Cartesian pose (the public simulators send zeros) is driven all the same; a
controller that reports no ``ASPos`` is corrected from the axes of its first datagram. Commands come from
the plan achiever through :meth:`KukaRsiGateway.move_to` and
:meth:`KukaRsiGateway.set_gripper`; each gets an id whose :class:`CommandStatus` says when it is done.
A move is refused (``InputError``) outside the workspace or speed limits; it is complete once the tool
stays within tolerance for :data:`SETTLE_CYCLES` cycles, and stopped when it takes longer than
``move_timeout_s``. The emergency stop holds the robot where it is (zero corrections) and refuses commands
until it is reset. A gateway (re)started while the robot holds a block adopts the digital outputs the
robot reports, so a restart never opens the gripper.

Time is counted in RSI cycles (``cycle_s`` each), so the loop is the same at any simulated time scale.
"""

from __future__ import annotations

import itertools
import logging
import math
import socket
import threading
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from app.core.problems import ConflictError, InputError
from app.geometry.transforms import R_to_euler_zyx_deg
from app.robots.arm.axis_step import ForwardKinematics, damped_axis_step
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from app.robots.arm.rsi import Correction, CorrectionMode, RobotState, decode_robot_state, encode_correction
from workers.gateway.control import MotionLimits, PidGains, PosePid, pose_error, rotation_matrix

log = logging.getLogger(__name__)

GRIPPER_OUTPUT = 1
"""The digital output (1-based) wired to the two-finger gripper: on = closed."""


SETTLE_CYCLES = 3
"""A move is complete when the tool has been within tolerance for this many cycles in a row."""

COMMAND_HISTORY = 1024
"""Commands whose status a gateway remembers, the newest (its service reports the latest 64): a gateway
building a wall of ten thousand blocks does not keep a hundred thousand of them."""


class CommandStatus(StrEnum):
    """Where one gateway command is."""

    running = "running"
    done = "done"
    stopped = "stopped"  # emergency stop, or the robot stopped the motion


@dataclass
class _Command:
    id: int
    T_base_tcp: np.ndarray | None  # a move; None for a gripper command
    gripper_closed: bool | None
    status: CommandStatus = CommandStatus.running
    settle_cycles: int = 0
    cycles_left: int = 0


@dataclass
class GatewayConfig:
    """``cycle_s``: the controller's RSI cycle; ``gripper_settle_s``: how long the fingers take to
    close or open once the output is switched; ``move_timeout_s``: a move not complete by then is
    stopped (the robot cannot get there); ``host``/``port``: where the gateway listens (port 0 picks a
    free one); ``correction_mode``: what the controller's RSI configuration reads, ``RKorr`` or ``AK``;
    ``arm``/``T_flange_tcp``/``ik_damping``: the arm model that turns tool steps into axis steps (AK)."""

    cycle_s: float = 0.012
    gripper_settle_s: float = 0.3
    move_timeout_s: float = 60.0
    host: str = "127.0.0.1"
    port: int = 0
    limits: MotionLimits = field(default_factory=MotionLimits)
    gains: PidGains = field(default_factory=PidGains)
    correction_mode: CorrectionMode = CorrectionMode.cartesian
    arm: ForwardKinematics = field(default_factory=lambda: KR_ARM)
    T_flange_tcp: np.ndarray = field(default_factory=lambda: KR_GRIPPER.T_flange_tcp.copy())
    ik_damping: float = 0.05


def twist_to_correction(ipoc: int, twist: np.ndarray, dt_s: float, digital_outputs: int) -> Correction:
    """The RSI correction that moves the tool by ``twist`` (m/s, rad/s) for one cycle of ``dt_s``."""
    rotation = R_to_euler_zyx_deg(rotation_matrix(twist[3:] * dt_s))
    t = twist[:3] * dt_s
    return Correction(ipoc, (float(t[0]), float(t[1]), float(t[2])), rotation, digital_outputs)


class KukaRsiGateway:
    """RSI sensor for one KUKA controller: PID moves, gripper, emergency stop; thread-safe."""

    def __init__(self, config: GatewayConfig | None = None) -> None:
        self.config = config or GatewayConfig()
        self._pid = PosePid(self.config.limits, self.config.gains)
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._commands: dict[int, _Command] = {}
        self._active: _Command | None = None
        self._gripper_bits: int | None = None  # None: adopt the outputs the robot reports first
        self._estopped = False
        self._state: RobotState | None = None
        self._axis_reference: np.ndarray | None = None  # AK's zero when the controller reports no ASPos
        self._axis_command: np.ndarray | None = None  # the axes commanded last: holding them holds the arm
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((self.config.host, self.config.port))
        self._sock.settimeout(0.2)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.cycles = 0
        self.bad_datagrams = 0

    @property
    def address(self) -> tuple[str, int]:
        """The UDP address the controller's RSI ETHERNET object must send to."""
        return self._sock.getsockname()

    # ---- commands (called by the achiever) -------------------------------------------------------
    def move_to(self, T_base_tcp: np.ndarray, speed_m_s: float | None = None) -> int:
        """Start a move of the tool to ``T_base_tcp`` (robot base frame); returns the command id."""
        self.config.limits.check_target(T_base_tcp, speed_m_s)
        with self._lock:
            self._refuse_when_stopped()
            command = _Command(next(self._ids), np.array(T_base_tcp, dtype=float), None)
            command.cycles_left = math.ceil(self.config.move_timeout_s / self.config.cycle_s)
            self._replace_active(command)
            self._pid.reset()
            self._pid.speed_m_s = speed_m_s
            return command.id

    def set_gripper(self, closed: bool) -> int:
        """Close (True) or open the gripper; done once the fingers have had time to move."""
        with self._lock:
            self._refuse_when_stopped()
            command = _Command(next(self._ids), None, closed)
            command.settle_cycles = math.ceil(self.config.gripper_settle_s / self.config.cycle_s)
            self._replace_active(command)
            bits = self._gripper_bits or 0
            self._gripper_bits = (bits | 1) if closed else (bits & ~1)
            return command.id

    def status(self, command_id: int) -> CommandStatus:
        """Where command ``command_id`` is; ``KeyError`` for an id this gateway never issued, or issued
        more than ``COMMAND_HISTORY`` commands ago."""
        with self._lock:
            return self._commands[command_id].status

    def robot_state(self) -> RobotState | None:
        """The last state the controller reported (None before the first datagram)."""
        with self._lock:
            return self._state

    def emergency_stop(self) -> None:
        """Hold the robot where it is now; the running command ends ``stopped``."""
        with self._lock:
            self._estopped = True
            if self._active is not None:
                self._active.status = CommandStatus.stopped
                self._active = None
            self._pid.reset()

    @property
    def estopped(self) -> bool:
        """True from an emergency stop until it is reset."""
        with self._lock:
            return self._estopped

    def reset_emergency_stop(self) -> None:
        """Accept commands again after an emergency stop."""
        with self._lock:
            self._estopped = False

    def _refuse_when_stopped(self) -> None:
        if self._estopped:
            raise ConflictError("emergency stop is active")

    def _replace_active(self, command: _Command) -> None:
        if self._active is not None:
            self._active.status = CommandStatus.stopped
        self._commands[command.id] = command
        self._active = command
        while len(self._commands) > COMMAND_HISTORY:  # the oldest first; the active one is the newest
            del self._commands[next(iter(self._commands))]

    # ---- the RSI loop -------------------------------------------------------------------------------
    def handle(self, state: RobotState) -> Correction:
        """The reply to one controller cycle: PID toward the active move, or hold."""
        dt = self.config.cycle_s
        with self._lock:
            if self.config.correction_mode == CorrectionMode.joint:
                state = replace(
                    state, T_base_tcp=self.config.arm.fk(np.asarray(state.axes_rad)) @ self.config.T_flange_tcp
                )
            self._state = state
            self.cycles += 1
            if self._gripper_bits is None:  # a (re)started gateway keeps the gripper as the robot has it
                self._gripper_bits = sum(1 << (n - 1) for n, on in state.digital_outputs.items() if on)
            command = self._active
            hold = self._hold(state)  # no motion this cycle
            if command is None or self._estopped:
                return hold
            if command.T_base_tcp is None:
                closed = state.digital_outputs.get(GRIPPER_OUTPUT, False)
                if closed == bool(command.gripper_closed):
                    command.settle_cycles -= 1
                    if command.settle_cycles <= 0:
                        self._finish(command, CommandStatus.done)
                return hold
            e_p, e_r = pose_error(command.T_base_tcp, state.T_base_tcp)
            if self._pid.within_tolerance(e_p, e_r):
                command.settle_cycles += 1  # done once it stays there: the arm may still be moving
                if command.settle_cycles >= SETTLE_CYCLES:
                    self._finish(command, CommandStatus.done)
                return hold
            command.settle_cycles = 0
            command.cycles_left -= 1
            if command.cycles_left <= 0:
                log.warning("move %s not complete after %s s: stopped", command.id, self.config.move_timeout_s)
                self._finish(command, CommandStatus.stopped)
                return hold
            twist = self._pid.twist(e_p, e_r, dt)
            if self.config.correction_mode == CorrectionMode.joint:
                return self._axis_correction_for(state, twist * dt)
            return twist_to_correction(state.ipoc, twist, dt, self._gripper_bits)

    def _reference(self, state: RobotState) -> np.ndarray:
        """The axes AK corrects from: the controller's ASPos, or the axes of the first datagram."""
        if state.setpoint_axes_rad is not None:
            return np.asarray(state.setpoint_axes_rad, dtype=float)
        if self._axis_reference is None:
            self._axis_reference = np.asarray(state.axes_rad, dtype=float)
        return self._axis_reference

    def _hold(self, state: RobotState) -> Correction:
        """The reply that leaves the commanded pose as it is: zero RKorr, or AK toward the axes commanded last
        (at first where the arm is)."""
        if self.config.correction_mode == CorrectionMode.cartesian:
            return Correction(state.ipoc, digital_outputs=self._gripper_bits)
        if self._axis_command is None:
            self._axis_command = np.asarray(state.axes_rad, dtype=float)
        return self._axis_reply(state)

    def _axis_correction_for(self, state: RobotState, tool_step: np.ndarray) -> Correction:
        """The AK reply that moves the tool by ``tool_step`` (metres; base-frame rotation vector) from where
        the arm is."""
        q = np.asarray(state.axes_rad, dtype=float)
        step = damped_axis_step(
            self.config.arm, q, self.config.T_flange_tcp, state.T_base_tcp, tool_step, self.config.ik_damping
        )
        self._axis_command = q + step
        return self._axis_reply(state)

    def _axis_reply(self, state: RobotState) -> Correction:
        """AK toward the commanded axes from this session's reference (a restarted RSI session has a new one)."""
        assert self._axis_command is not None
        correction = tuple(self._axis_command - self._reference(state))
        return Correction(state.ipoc, digital_outputs=self._gripper_bits, axis_correction_rad=correction)

    def _finish(self, command: _Command, status: CommandStatus) -> None:
        command.status = status
        self._active = None
        self._pid.reset()

    def serve_forever(self) -> None:
        """Answer the controller's datagrams until :meth:`close`."""
        while not self._stop.is_set():
            try:
                datagram, sender = self._sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            try:
                state = decode_robot_state(datagram)
            except InputError as exc:
                self.bad_datagrams += 1
                log.warning("ignored RSI datagram from %s: %s", sender, exc)
                continue
            self._sock.sendto(encode_correction(self.handle(state)), sender)

    def start(self) -> KukaRsiGateway:
        """Run :meth:`serve_forever` on a daemon thread."""
        self._thread = threading.Thread(target=self.serve_forever, name="rsi-gateway", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the loop and release the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._sock.close()
