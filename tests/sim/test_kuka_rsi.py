"""Simulated KUKA controller and the RSI gateway: PID moves to 0.5 mm / 0.1 deg, limits, late replies, e-stop.

The first tests step controller and gateway cycle by cycle through the RSI codec (no sockets, no clock);
the last ones run both over UDP on loopback with a scaled simulated clock.
"""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.core.problems import ConflictError, InputError
from app.geometry.transforms import T_from_xyzabc, rotation_angle_rad
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from app.robots.arm.rsi import decode_correction, decode_robot_state, encode_correction, encode_robot_state
from sim.kuka import ControllerConfig, SimulatedKukaController
from sim.world import SimClock
from workers.gateway.control import MotionLimits
from workers.gateway.kuka import COMMAND_HISTORY, CommandStatus, GatewayConfig, KukaRsiGateway

T_START = T_from_xyzabc([1.5, 0.0, 0.8], [0.0, 0.0, 0.0])  # gripper straight down, 1.5 m out


def start_angles() -> np.ndarray:
    return KR_ARM.ik(T_START @ np.linalg.inv(KR_GRIPPER.T_flange_tcp))


def make_pair(
    limits: MotionLimits | None = None,
    cycle_s: float = 0.012,
    clock: SimClock | None = None,
    q0_rad: np.ndarray | None = None,
) -> tuple[SimulatedKukaController, KukaRsiGateway]:
    gateway = KukaRsiGateway(GatewayConfig(cycle_s=cycle_s, limits=limits or MotionLimits()))
    controller = SimulatedKukaController(
        KR_ARM,
        KR_GRIPPER.T_flange_tcp,
        start_angles() if q0_rad is None else q0_rad,
        gateway.address,
        clock or SimClock(1.0),
        ControllerConfig(cycle_s=cycle_s),
    )
    return controller, gateway


@pytest.fixture
def pairs():
    """``make_pair`` whose controllers and gateways are closed after the test."""
    made = []

    def make(*args, **kwargs):
        pair = make_pair(*args, **kwargs)
        made.append(pair)
        return pair

    yield make
    for controller, gateway in made:
        gateway.close()
        controller.close()


def step(controller: SimulatedKukaController, gateway: KukaRsiGateway, cycles: int, reply: bool = True) -> None:
    """Run ``cycles`` RSI cycles through the codec, without sockets."""
    for _ in range(cycles):
        ipoc = controller.cycles + 1
        state = decode_robot_state(encode_robot_state(controller.state(ipoc)))
        correction = decode_correction(encode_correction(gateway.handle(state))) if reply else None
        controller.receive(correction)


def errors(T_target: np.ndarray, T_actual: np.ndarray) -> tuple[float, float]:
    return (
        float(np.linalg.norm(T_target[:3, 3] - T_actual[:3, 3])),
        math.degrees(rotation_angle_rad(T_target[:3, :3], T_actual[:3, :3])),
    )


def test_pid_move_completes_within_tolerance_and_speed_limit(pairs):
    controller, gateway = pairs(MotionLimits(max_linear_speed_m_s=0.5))
    target = T_from_xyzabc([1.2, 0.4, 0.5], [20.0, 0.0, 0.0])
    command = gateway.move_to(target)
    positions = []
    for _ in range(600):  # 7.2 s of 12 ms cycles
        step(controller, gateway, 1)
        positions.append(controller.T_base_tcp()[:3, 3].copy())
        if gateway.status(command) == CommandStatus.done:
            break
    assert gateway.status(command) == CommandStatus.done
    position_error_m, angle_error_deg = errors(target, controller.T_base_tcp())
    assert position_error_m <= 0.0005 and angle_error_deg <= 0.1
    speeds = np.linalg.norm(np.diff(positions, axis=0), axis=1) / 0.012
    assert speeds.max() <= 0.5 * 1.05  # the gateway's bound (5 % for the arm's one-cycle lag)
    assert speeds.max() >= 0.4  # and it did use it on a 0.6 m move
    # After completion the gateway holds: the arm stays put.
    before = controller.T_base_tcp()
    step(controller, gateway, 50)
    assert errors(before, controller.T_base_tcp())[0] < 1e-5


def test_gripper_command_sets_output_one_and_waits_for_the_fingers(pairs):
    controller, gateway = pairs()
    command = gateway.set_gripper(True)
    step(controller, gateway, 5)
    assert controller.digital_outputs[1] is True
    assert gateway.status(command) == CommandStatus.running  # 0.3 s of finger travel not over yet
    step(controller, gateway, 30)
    assert gateway.status(command) == CommandStatus.done
    opened = gateway.set_gripper(False)
    step(controller, gateway, 30)
    assert controller.digital_outputs[1] is False and gateway.status(opened) == CommandStatus.done


def test_commands_outside_workspace_or_speed_are_refused(pairs):
    _, gateway = pairs(MotionLimits(workspace_min_m=(0.5, -1.0, 0.0), workspace_max_m=(2.0, 1.0, 1.5)))
    with pytest.raises(InputError) as err:
        gateway.move_to(T_from_xyzabc([0.2, 0.0, 0.5], [0, 0, 0]))
    assert err.value.problems[0].loc == ("x",)
    with pytest.raises(InputError) as err:
        gateway.move_to(T_from_xyzabc([1.0, 0.0, 0.5], [0, 0, 0]), speed_m_s=5.0)
    assert err.value.problems[0].loc == ("speed_m_s",)


def test_emergency_stop_holds_the_robot_and_refuses_commands_until_reset(pairs):
    controller, gateway = pairs()
    command = gateway.move_to(T_from_xyzabc([1.5, 0.0, 0.3], [0, 0, 0]))
    step(controller, gateway, 40)
    gateway.emergency_stop()
    assert gateway.status(command) == CommandStatus.stopped
    step(controller, gateway, 20)  # the arm brakes from its speed (joint acceleration bound) ...
    held = controller.T_base_tcp()
    step(controller, gateway, 100)  # ... then stays
    assert errors(held, controller.T_base_tcp())[0] < 1e-4
    with pytest.raises(ConflictError):
        gateway.move_to(T_START)
    gateway.reset_emergency_stop()
    again = gateway.move_to(T_START)
    step(controller, gateway, 400)
    assert gateway.status(again) == CommandStatus.done


def test_late_replies_are_counted_and_n_in_a_row_stop_the_motion(pairs):
    controller, gateway = pairs()
    controller.config = ControllerConfig(max_late_replies=5)
    gateway.move_to(T_from_xyzabc([1.5, 0.0, 0.3], [0, 0, 0]))
    step(controller, gateway, 20)
    step(controller, gateway, 3, reply=False)
    assert controller.late_replies == 3 and controller.fault is None
    step(controller, gateway, 10)
    assert controller.late_in_a_row == 0
    step(controller, gateway, 5, reply=False)
    assert controller.fault is not None and "5 late replies" in controller.fault
    stopped = controller.T_base_tcp()
    step(controller, gateway, 20)  # replies again, but the RSI session is over
    assert errors(stopped, controller.T_base_tcp())[0] == 0.0


@pytest.mark.parametrize(("cycle_s", "scale"), [(0.012, 4.0), (0.004, 1.0)])
def test_over_udp_with_scaled_clock(cycle_s, scale, pairs):
    """The real loop: datagrams on loopback, the controller paced by the simulated clock (12 ms cycles 4x
    faster than real time; 4 ms cycles in real time)."""
    controller, gateway = pairs(cycle_s=cycle_s, clock=SimClock(scale))
    gateway.start()
    controller.start()
    target = T_from_xyzabc([1.4, -0.2, 0.6], [-30.0, 0.0, 0.0])
    command = gateway.move_to(target)
    deadline = time.monotonic() + 20.0
    while gateway.status(command) != CommandStatus.done and time.monotonic() < deadline:
        time.sleep(0.02)
    assert gateway.status(command) == CommandStatus.done
    assert controller.fault is None
    assert controller.clock.now_s() == pytest.approx(controller.cycles * cycle_s, abs=2 * cycle_s)
    assert errors(target, controller.T_base_tcp())[0] <= 0.0005
    state = gateway.robot_state()
    assert state is not None and np.allclose(state.T_base_tcp[:3, 3], target[:3, 3], atol=0.001)


def test_silent_sensor_stops_the_session_over_udp():
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    controller = SimulatedKukaController(
        KR_ARM,
        KR_GRIPPER.T_flange_tcp,
        start_angles(),
        silent.getsockname(),
        SimClock(2.0),
        ControllerConfig(max_late_replies=10),
    )
    try:
        controller.start()
        deadline = time.monotonic() + 5.0
        while controller.fault is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert controller.fault is not None
        assert silent.recv(65536).startswith(b"<Rob")  # it did send its state
        assert controller.late_replies == 10
    finally:
        controller.close()
        silent.close()


def test_a_move_that_cannot_complete_in_time_is_stopped(pairs):
    controller, gateway = pairs()
    gateway.config.move_timeout_s = 0.12  # 10 cycles for a 0.5 m move
    command = gateway.move_to(T_from_xyzabc([1.5, 0.0, 0.3], [0, 0, 0]))
    step(controller, gateway, 9)
    assert gateway.status(command) == CommandStatus.running
    step(controller, gateway, 2)
    assert gateway.status(command) == CommandStatus.stopped


def test_a_tilted_target_at_the_wrist_singularity_completes_without_spinning_the_wrist(pairs):
    """Straight down over a point near the base the wrist is singular (A5 about 0); a target tilted half a
    degree there (a block pose's tilt noise) must not send A4 and A6 around (the damped step's job)."""
    above = T_from_xyzabc([0.5542, -0.9996, 0.3104], [-1.49, 0, 0])
    q0 = KR_ARM.ik(above @ np.linalg.inv(KR_GRIPPER.T_flange_tcp))
    controller, gateway = pairs(q0_rad=q0)
    target = T_from_xyzabc([0.5542, -0.9996, 0.0104], [-1.49, 0.5, 0.4])
    command = gateway.move_to(target)
    for _ in range(400):  # 4.8 s; with too little damping it takes 8 s, A4 turning half a turn
        step(controller, gateway, 1)
        if gateway.status(command) == CommandStatus.done:
            break
    assert gateway.status(command) == CommandStatus.done
    assert abs(math.degrees(controller.q[4])) < 5.0  # it is at the singularity
    assert abs(math.degrees(controller.q[3] - q0[3])) < 30.0  # and A4 did not swing round
    assert errors(target, controller.T_base_tcp())[0] <= 0.0005


def test_a_turn_about_the_axis_the_singular_wrist_lacks_completes(pairs):
    """At A5 = 0 the tool cannot turn about the axis normal to A5's and A4's (the Jacobian has no column for
    it): the 1 m quarter arc's lift after a grasp at A5 = -0.1 deg stopped 17 mm and 10.9 deg short. The
    controller turns A4 against A6 (the tool stays put) until A5 can make that turn, and its command runs
    no further ahead of the tool than its lead bound meanwhile, so it is reached."""
    q0 = np.radians([-15.26, -54.29, 135.12, 0.0, 0.0, 164.74])
    start = KR_ARM.fk(q0) @ KR_GRIPPER.T_flange_tcp
    frames = KR_ARM.fk_frames(q0)
    lacking = np.cross(frames[4][:3, 2], frames[3][:3, 2])  # A5's axis x A4's
    lacking /= np.linalg.norm(lacking)
    target = start.copy()
    target[:3, :3] = Rotation.from_rotvec(lacking * math.radians(10.9)).as_matrix() @ start[:3, :3]
    target[2, 3] += 0.017
    controller, gateway = pairs(q0_rad=q0)
    command = gateway.move_to(target)
    config = controller.config
    for _ in range(250):  # 3 s; the plain damped step, its command piling up ahead, took 4.5 s
        step(controller, gateway, 1)
        lead_m, lead_deg = errors(controller.T_command, controller.T_base_tcp())
        assert lead_m <= config.max_lead_m + config.max_step_m and lead_deg <= config.max_lead_deg + config.max_step_deg
        if gateway.status(command) == CommandStatus.done:
            break
    assert gateway.status(command) == CommandStatus.done, errors(target, controller.T_base_tcp())
    position_error_m, angle_error_deg = errors(target, controller.T_base_tcp())
    assert position_error_m <= 0.0005 and angle_error_deg <= 0.1
    assert abs(math.degrees(controller.q[4])) > 5.0  # A5 made the turn, after A4 brought its axis round


# Grasps whose wrist is exactly singular (A5 = 0, and -0.1 deg as block15's of the 1 m quarter arc), about 1.05 m
# from A1 with the gripper down, and the tilt of the block's estimated pose (A, B, C about the tool, degrees).
SINGULAR_GRASPS = [
    ([-7.69, -48.51, 138.51, 0.0, 0.0, -109.56], [0.0, 0.6, -0.5]),
    ([39.71, -50.59, 140.69, 0.0, -0.1, -159.8], [0.0, -0.13, 0.58]),
    ([-7.69, -48.51, 138.51, 0.0, 0.0, -109.56], [0.0, -0.4, 0.3]),
]


@pytest.mark.parametrize(("grasp_deg", "tilt_deg"), SINGULAR_GRASPS)
def test_a_descent_onto_a_grasp_at_the_singular_wrist_completes(pairs, grasp_deg, tilt_deg):
    """The descent from 0.3 m above onto a grasp with A5 = 0 (or -0.1 deg), the target tilted a few tenths of
    a degree as an estimated block pose is: the target's wrist then wants A4 turned 60 to 90 degrees, which
    the axes' damped step never does (it stalled 2.6 to 4 mm and 0.16 to 0.47 deg short after 1500 cycles, A4
    swinging to and fro as the command ran ahead). Stepped in the wrist's tilt coordinates, A4 turns toward
    the tilt's direction while the path waits for it, and the move completes."""
    grasp = KR_ARM.fk(np.radians(grasp_deg)) @ KR_GRIPPER.T_flange_tcp
    target = grasp @ T_from_xyzabc([0.0, 0.0, 0.0], tilt_deg)
    above = grasp @ T_from_xyzabc([0.0, 0.0, 0.0], [1.5, 0.0, 0.0])
    above[2, 3] += 0.3
    q0 = KR_ARM.ik(above @ np.linalg.inv(KR_GRIPPER.T_flange_tcp), np.radians(grasp_deg))
    controller, gateway = pairs(q0_rad=q0)
    command = gateway.move_to(target)
    for cycles in range(1, 601):  # 7.2 s; it takes 150 to 400 cycles
        state = controller.state(cycles)
        step(controller, gateway, 1)
        if gateway.status(command) != CommandStatus.running:
            break
    assert gateway.status(command) == CommandStatus.done, (cycles, errors(target, controller.T_base_tcp()))
    position_error_m, angle_error_deg = errors(target, state.T_base_tcp)  # the tool as the gateway saw it done
    assert position_error_m <= 0.0005 and angle_error_deg <= 0.1


def test_a_restarted_gateway_keeps_the_gripper_closed(pairs):
    """A gateway process restarted while the robot holds a block adopts the robot's outputs."""
    controller, gateway = pairs()
    restarted = None
    try:
        gateway.set_gripper(True)
        step(controller, gateway, 30)
        assert controller.digital_outputs[1] is True
        gateway.close()
        restarted = KukaRsiGateway(GatewayConfig())
        step(controller, restarted, 10)
        assert controller.digital_outputs[1] is True
        command = restarted.set_gripper(False)
        step(controller, restarted, 30)
        assert controller.digital_outputs[1] is False and restarted.status(command) == CommandStatus.done
    finally:
        controller.close()
        if restarted is not None:
            restarted.close()


class CountingArm:
    """KR_ARM, counting its forward kinematics: the flange poses and the passes over every DH frame."""

    joint_limits_rad = KR_ARM.joint_limits_rad
    joint_speed_limits_rad_s = KR_ARM.joint_speed_limits_rad_s
    joint_signs = KR_ARM.joint_signs

    def __init__(self) -> None:
        self.fk_calls = 0
        self.frame_passes = 0

    def fk(self, q_rad: np.ndarray) -> np.ndarray:
        self.fk_calls += 1
        return KR_ARM.fk(q_rad)

    def fk_frames(self, q_rad: np.ndarray) -> list[np.ndarray]:
        self.frame_passes += 1
        return KR_ARM.fk_frames(q_rad)


def test_one_cycle_computes_the_tool_pose_once_besides_the_jacobian(pairs, monkeypatch):
    controller, gateway = pairs()
    gateway.move_to(T_START @ T_from_xyzabc([0.0, 0.05, 0.0], [0.0, 0.0, 0.0]))
    step(controller, gateway, 5)  # moving: the Jacobian is needed every cycle
    arm = CountingArm()
    monkeypatch.setattr(controller, "arm", arm)
    before = controller.T_base_tcp()
    step(controller, gateway, 1)  # the state sent, the reply, the joints moved
    assert arm.frame_passes == 1  # the Jacobian's DH frames
    assert arm.fk_calls == 1  # then the pose of the new angles
    assert errors(before, controller.T_base_tcp())[0] > 1e-5
    assert np.allclose(controller.T_base_tcp(), KR_ARM.fk(controller.q) @ KR_GRIPPER.T_flange_tcp)


def test_the_gateway_remembers_the_latest_commands_only() -> None:
    gateway = KukaRsiGateway(GatewayConfig())
    try:
        ids = [gateway.set_gripper(closed=i % 2 == 0) for i in range(COMMAND_HISTORY + 100)]
        assert gateway.status(ids[-1]) is CommandStatus.running
        assert gateway.status(ids[-2]) is CommandStatus.stopped  # replaced by the newest
        assert gateway.status(ids[-COMMAND_HISTORY]) is CommandStatus.stopped
        with pytest.raises(KeyError):
            gateway.status(ids[-COMMAND_HISTORY - 1])
    finally:
        gateway.close()
